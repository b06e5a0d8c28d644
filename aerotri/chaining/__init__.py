"""Model -> strip -> block connection: similarity, strip polynomials, block assembly.

The models come from :func:`aerotri.model.form_models` (one :class:`aerotri.model.StereoModel`
per model); the public API::

    from aerotri.chaining import assemble_block_detailed, connect_models, orient_strip, grow_block
"""

from aerotri.chaining.block import BlockAssembly, assemble_block_detailed
from aerotri.chaining.grow import GrownBlock, grow_block, resect
from aerotri.chaining.orient import METHODS, OrientedStrip, orient_strip
from aerotri.chaining.polynomial import StripPolynomial, fit_polynomial
from aerotri.chaining.strip import (
    Connection,
    StripNetwork,
    connect_models,
    strip_models,
)
from aerotri.geometry.similarity import Similarity, SimilarityFit, fit_similarity

__all__ = [
    "METHODS",
    "BlockAssembly",
    "Connection",
    "GrownBlock",
    "OrientedStrip",
    "Similarity",
    "SimilarityFit",
    "StripNetwork",
    "StripPolynomial",
    "assemble_block_detailed",
    "connect_models",
    "fit_polynomial",
    "fit_similarity",
    "grow_block",
    "orient_strip",
    "resect",
    "strip_models",
]
