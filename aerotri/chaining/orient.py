"""Orientation of a strip to ground control: similarity, then optional polynomials.

The control enters per axis: a ``control`` point with X, Y and Z, a ``horizontal`` one
with X and Y, a ``vertical`` one with Z, each weighted by the inverse variance of its
ground coordinates.  ``check`` points never enter an estimate; they are only compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.accuracy import CHECK_ROLES, CONTROL_ROLES, PointDifferences, point_differences
from aerotri.chaining.polynomial import StripPolynomial, fit_polynomial, strip_axis
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.similarity import Similarity, fit_similarity
from aerotri.network import Network

METHODS = ("similarity", "polynomial2", "polynomial3")


@dataclass(frozen=True, eq=False)
class OrientedStrip:
    """A strip in the ground frame.

    Attributes
    ----------
    strip : str
    method : str
    network : Network
        Photos and points in the ground frame.
    similarity : Similarity
        Strip frame -> ground.
    polynomial : StripPolynomial or None
        Applied after the similarity (``polynomial2`` / ``polynomial3``).
    control : PointDifferences
        Control residuals, adjusted minus known (NaN in the axes a role does not know).
    check : PointDifferences
        Check-point differences, adjusted minus known.
    """

    strip: str
    method: str
    network: Network
    similarity: Similarity
    polynomial: StripPolynomial | None
    control: PointDifferences
    check: PointDifferences


def control_of(point_ids, ground, roles=CONTROL_ROLES):
    """Rows of ``point_ids`` that are control, their known coordinates and weights.

    Returns
    -------
    rows : ndarray of int, shape (k,)
        Positions in ``point_ids``.
    known : ndarray, shape (k, 3)
        NaN where the role does not know the coordinate.
    W : ndarray, shape (k, 3)
        ``1 / sigma**2`` of the known coordinates, 0 elsewhere.
    """
    rows, known, W = [], [], []
    if ground is not None:
        mask = ground.used_mask()
        for i, p in enumerate(point_ids):
            g = ground.get(p)
            if g is None or ground.roles[g] not in roles:
                continue
            m = mask[g]
            rows.append(i)
            known.append(np.where(m, ground.XYZ_m[g], np.nan))
            W.append(np.where(m, 1.0 / ground.sigma_m[g] ** 2, 0.0))
    return (np.array(rows, int), np.array(known, float).reshape(-1, 3),
            np.array(W, float).reshape(-1, 3))


def _where_control(strip_net, ids):
    """'model 1 (a-b): c1, c2; model 3 (...): c7' for error messages."""
    ids = set(ids)
    parts = [f"{m.label}: {', '.join(p for p in m.point_ids if p in ids)}"
             for m in strip_net.models if ids & set(m.point_ids)]
    return "; ".join(parts) if parts else "none in any model"


def orient_strip(strip_net, ground, method: str = "similarity") -> OrientedStrip:
    """Bring a strip (its own frame) onto its ground control.

    Parameters
    ----------
    strip_net : StripNetwork
    ground : aerotri.block.GroundPoints or None
    method : {"similarity", "polynomial2", "polynomial3"}

    Raises
    ------
    DegenerateGeometryError
        Naming the strip and the models where its control is, when the control does not
        determine the transformation.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    net = strip_net.network
    sid = strip_net.strip
    nm = len(strip_net.models)
    rows, known, W = control_of(net.point_ids, ground)
    ctrl_ids = [net.point_ids[i] for i in rows]
    fit = fit_similarity(net.XYZ_m[rows], known, W)
    if not fit.ok:
        raise DegenerateGeometryError(
            f"strip {sid} ({nm} model{'' if nm == 1 else 's'}, photos "
            f"{net.photo_ids[0]}-{net.photo_ids[-1]}): "
            f"cannot orient to the ground: {fit.reason}. Control found: "
            f"{_where_control(strip_net, ctrl_ids)}", code="chaining.strip_not_on_control",
            strips=[sid], points=ctrl_ids)
    sim = fit.transform
    XYZ = sim.apply(net.XYZ_m)
    C = sim.apply(net.C_m)
    poly = None
    if method.startswith("polynomial"):
        deg = int(method[-1])
        o, ax, half = strip_axis(C)
        try:
            poly = fit_polynomial(XYZ[rows], known - XYZ[rows], W, deg, o, ax, half,
                                  what=f"strip {sid} ({nm} model{'' if nm == 1 else 's'})")
        except DegenerateGeometryError as e:
            raise DegenerateGeometryError(
                f"{e}. Control found: {_where_control(strip_net, ctrl_ids)}", code=e.code,
                strips=[sid], points=ctrl_ids, figures=e.figures) from None
        XYZ = poly.apply(XYZ)
        C = poly.apply(C)
    # rotations follow the similarity only (the polynomial's local rotation is small)
    gnet = Network(net.photo_ids, sim.rotate(net.R_photo_to_frame), C, net.point_ids, XYZ,
                   frame="ground")
    return OrientedStrip(sid, method, gnet, sim, poly,
                         point_differences(net.point_ids, XYZ, ground, CONTROL_ROLES),
                         point_differences(net.point_ids, XYZ, ground, CHECK_ROLES))
