"""Block directory I/O (FORMAT v1) and reports: the only modules that touch files."""

from aerotri.io.block import Block, Camera, Exterior, GroundPoints, ImageObservations, Model, Strip  # noqa: F401
from aerotri.io.reader import read_block  # noqa: F401
from aerotri.io.writer import write_block  # noqa: F401
