"""aerotri: aerial triangulation from measured image coordinates.

Relative orientation by A. L. Dorozhinsky's rigorous y-parallax method (LPI) and
Lobanov's coplanarity method, model chaining into strips and blocks, and a gtsam
factor-graph adjustment to ground control with check-point accuracy reports.
"""

__version__ = "0.1.0"
