"""The only orchestrator: load -> compute -> result, one module per command.

``ro`` (relative orientation of a block's models), ``strip`` (single strip networks),
``block`` (block adjustment and its accuracy), ``table4`` (strips against blocks, the
paper's Table 4), ``frame`` (a block moved into its local topocentric frame).  Stage
packages (relative, chaining, adjust) never import this package.
"""

from aerotri.pipeline.block import BlockRun, run_block, start_values
from aerotri.pipeline.ro import orient_models, ro_options_for
from aerotri.pipeline.strip import StripRun, StripsResult, run_strip, run_strips

__all__ = ["BlockRun", "StripRun", "StripsResult", "orient_models", "ro_options_for",
           "run_block", "run_strip", "run_strips", "start_values"]
