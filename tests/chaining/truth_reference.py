"""The bundle started at the truth: the reference a start-value path must reach.

A block adjusted from its true exterior orientation and true point coordinates ends in
the least-squares solution nearest the truth; the check-point RMS of aerotri's own start
values is compared with it.
"""

from __future__ import annotations

from aerotri.accuracy import CHECK_ROLES, accuracy, point_differences
from aerotri.adjust.bundle import adjust_bundle
from aerotri.network import Network


def truth_network(truth) -> Network:
    """A Network of a simulation's truth (photos and every true point)."""
    return Network(truth.photo_ids, truth.R_photo_to_ground, truth.C_m, truth.point_ids,
                   truth.XYZ_m, frame="ground")


def bundle_from_truth(block, truth, reject_threshold: float | None = 4.0):
    """(AdjustmentResult, check-point Accuracy) of the bundle started at the truth, with
    the default rejection threshold of ``aerotri block``."""
    res = adjust_bundle(block, truth_network(truth), reject_threshold=reject_threshold,
                        robust="none")
    net = res.network
    return res, accuracy(point_differences(net.point_ids, net.XYZ_m, block.ground,
                                           roles=CHECK_ROLES))
