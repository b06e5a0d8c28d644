"""Start values from GNSS antenna positions and IMU attitudes (no chaining needed).

* GNSS and IMU: every photo with both starts from them directly,
  ``R = R_imu R_b0`` (the a-priori boresight) and ``C = A - R l`` (the lever arm); the
  points follow by multi-ray intersection, other photos by resection
  (:func:`aerotri.chaining.grow.grow_block` with these photos as its seed);
* GNSS only: the models that solved are merged into pieces (as block growing does) and
  each piece with three or more GNSS photos not on a line is put on the ground by a
  similarity of its projection centres to the antenna positions (and its control points,
  with their weights); the rest grows from there.

The corrections (shift, drift) are not known yet: start values are off by them, which the
adjustment's first iterations take out.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from aerotri.chaining.grow import GrownBlock, _merge_pieces, _pieces, grow_block
from aerotri.chaining.orient import control_of
from aerotri.diagnostics import note
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.geometry.similarity import fit_similarity
from aerotri.model import StereoModel
from aerotri.network import Network

MIN_GNSS_PHOTOS = 3
"""Fewest GNSS photos (not on a line) that put a piece on the ground."""


def _seed(photos, R, C):
    return Network(tuple(photos), np.asarray(R).reshape(-1, 3, 3), np.asarray(C).reshape(-1, 3),
                   (), np.zeros((0, 3)), frame="ground")


def imu_seed(block) -> Network | None:
    """Photos with a GNSS position and an IMU attitude, oriented from them directly."""
    nav = block.navigation
    if nav is None or nav.imu is None:
        return None
    g, imu, s = nav.gnss, nav.imu, nav.settings
    photos = [p for p in dict.fromkeys(block.photos)
              if g.get(p) is not None and imu.get(p) is not None]
    if not photos:
        return None
    o = imu.opk_rad[[imu.get(p) for p in photos]]
    R = opk_to_matrix(o[:, 0], o[:, 1], o[:, 2]) @ opk_to_matrix(*s.boresight_rad)
    A = g.XYZ_m[[g.get(p) for p in photos]]
    C = A - R @ np.asarray(s.lever_arm_m)
    return _seed(photos, R, C)


def gnss_pieces(block, models: Sequence[StereoModel]) -> list[Network]:
    """The merged model pieces put on the ground by their GNSS centres (and control)."""
    g = block.navigation.gnss
    sig_xy, sig_z = block.navigation.settings.sigma_xy_m, block.navigation.settings.sigma_z_m
    out = []
    for pc in _merge_pieces(_pieces(models)):
        phs = [p for p in pc.photos if g.get(p) is not None]
        if len(phs) < MIN_GNSS_PHOTOS:
            continue
        src = [pc.photos[p][1] for p in phs]
        dst = [g.XYZ_m[g.get(p)] for p in phs]
        W = [[1 / sig_xy ** 2, 1 / sig_xy ** 2, 1 / sig_z ** 2]] * len(phs)
        ids = list(pc.points)
        rows, known, Wc = control_of(ids, block.ground)
        if len(rows):
            src += [pc.points[ids[r]] for r in rows]
            dst += list(known)
            W += list(np.asarray(Wc, float).reshape(len(rows), -1)
                      * np.ones((len(rows), 3)))
        fit = fit_similarity(np.array(src), np.array(dst), np.array(W),
                             robust="huber" if len(src) >= 5 else "none")
        if not fit.ok:
            continue
        pc.transform(fit.transform)
        photos = list(pc.photos)
        R = np.array([pc.photos[p][0] for p in photos])
        C = np.array([pc.photos[p][1] for p in photos])
        # a piece chained without control bends (hundreds of metres over a block): its
        # photos take their centres from the GNSS, keeping the piece's rotations
        lever = np.asarray(block.navigation.settings.lever_arm_m)
        for k, p in enumerate(photos):
            if g.get(p) is not None:
                C[k] = g.XYZ_m[g.get(p)] - R[k] @ lever
        out.append(_seed(photos, R, C))
    return sorted(out, key=lambda n: -len(n.photo_ids))


def navigation_start(block, models: Sequence[StereoModel] = ()) -> GrownBlock:
    """Start values of a block with ``block.navigation`` (module docstring).

    Raises
    ------
    DegenerateGeometryError
        When no photo can be put on the ground from the GNSS/IMU data.
    """
    seeds = []
    seed = imu_seed(block)
    if seed is not None:
        seeds.append(seed)
    if seed is None or len(seed.photo_ids) < len(set(block.photos)):
        seeds += gnss_pieces(block, models)
    if not seeds:
        raise DegenerateGeometryError(
            "no start values from gnss.csv: no piece of chained models holds "
            f"{MIN_GNSS_PHOTOS} photos with GNSS positions not on a line (and no imu.csv); "
            "check that gnss.csv names the block's photos", code="gnss.no_start_values")
    g = grow_block(block, seeds=seeds)
    n_imu = len(seed.photo_ids) if seed is not None else 0
    said = (note("start.gnss_imu", f"start values from GNSS/IMU: {n_imu} photo(s) from their "
                 "antenna positions and attitudes", figures={"imu_photos": n_imu}) if n_imu
            else note("start.gnss", "start values from GNSS: model pieces fitted to the "
                      "antenna positions"))
    return GrownBlock(g.network, g.how, (said,) + g.warnings)
