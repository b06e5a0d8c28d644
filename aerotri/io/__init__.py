"""Block and study files: the block directory reader and writer (FORMAT v1 and v2),
truth/, gnss.csv and imu.csv, DEMs, planned blocks, study stores, the CSV text of them all
(:mod:`aerotri.io.text`) and atomic writes (:mod:`aerotri.io.atomic`).

The data model they read into and write from is :mod:`aerotri.block`.  Reports are built
and rendered in :mod:`aerotri.report`, foreign formats in :mod:`aerotri.exchange`; both
write through this package, which imports neither.
"""

from aerotri.io.reader import read_block
from aerotri.io.writer import write_block

__all__ = ["read_block", "write_block"]
