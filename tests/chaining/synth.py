"""Seeded synthetic strips and blocks with truth for the chaining tests.

Independent of aerotri.simulation: vertical photos (small random tilts) along +X, or
westward along -X with kappa near pi; points on a grid every half base along the strip
and every half strip spacing across it (so neighbouring strips share a row of tie points
in the side overlap), ground relief; image coordinates by collinearity with
``ray = R^T (X - C)``, ``x = -f ray_x / ray_z``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.block import Block, Camera, GroundPoints, ImageObservations, Strip
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.model import StereoModel
from aerotri.network import Network


@dataclass
class Synthetic:
    block: Block
    truth: Network
    sigma_mm: float
    scale_number: float
    base_m: float
    gap_m: float


def make_block(n_strips=1, n_photos=7, f_mm=100.0, H_m=800.0, sigma_mm=0.0, seed=0,
               tilt_rad=0.02, relief_m=20.0, westward=(), control_photos=None,
               no_control=(), sigma_ctrl_m=0.01, half_frame_mm=88.0):
    """A block of ``n_strips`` strips of ``n_photos`` photos (60 % / 30 % overlap).

    westward : container of int
        Strip numbers (0-based) flown toward -X (kappa near pi).
    control_photos : sequence of int, optional
        Positions of the photos (0-based, default first and last) under whose nadir the
        three grid points of each strip are full control; every other measured point is
        ``check``.
    no_control : container of int
        Strips (0-based) without control of their own.
    """
    rng = np.random.default_rng(seed)
    m_b = H_m / (f_mm / 1000.0)
    cover = 0.18 * m_b
    base = 0.4 * cover
    gap = 0.7 * cover
    photo_ids, R, C, strips = [], [], [], []
    for s in range(n_strips):
        ids = []
        west = s in westward
        for k in range(n_photos):
            x = (n_photos - 1 - k) * base if west else k * base
            pid = f"{s + 1}{k + 1:02d}"
            ids.append(pid)
            photo_ids.append(pid)
            C.append([x + rng.normal(0, 5), s * gap + rng.normal(0, 5), H_m + rng.normal(0, 5)])
            kap = (np.pi if west else 0.0) + rng.normal(0, tilt_rad)
            R.append(opk_to_matrix(rng.normal(0, tilt_rad), rng.normal(0, tilt_rad), kap))
        strips.append(Strip(str(s + 1), tuple(ids)))
    R, C = np.array(R), np.array(C)
    cols = np.arange(-1, 2 * (n_photos - 1) + 2) * base / 2
    rows = np.arange(-1, 2 * (n_strips - 1) + 2) * gap / 2
    P, pids, col_of, row_of = [], [], [], []
    for i, y in enumerate(rows):
        for j, x in enumerate(cols):
            P.append([x + rng.uniform(-20, 20), y + rng.uniform(-20, 20),
                      rng.uniform(-relief_m, relief_m)])
            pids.append(f"p{i:02d}{j:02d}")
            row_of.append(i)
            col_of.append(j)
    P = np.array(P)
    obs_photo, obs_point, xy = [], [], []
    for a in range(len(photo_ids)):
        ray = (P - C[a]) @ R[a]
        x = -f_mm * ray[:, 0] / ray[:, 2]
        y = -f_mm * ray[:, 1] / ray[:, 2]
        vis = (np.abs(x) < half_frame_mm) & (np.abs(y) < half_frame_mm)
        for q in np.flatnonzero(vis):
            obs_photo.append(a)
            obs_point.append(q)
            xy.append([x[q], y[q]])
    xy = np.array(xy) + rng.normal(0, sigma_mm, (len(xy), 2)) if sigma_mm else np.array(xy)
    measured = np.unique(obs_point)
    # control per strip: grid columns under the first/last (and middle) photo
    ctrl = set()
    cp = (0, n_photos - 1) if control_photos is None else control_photos
    for s in range(n_strips):
        if s in no_control:
            continue
        cs = [2 * k + 1 for k in cp]
        for i in (2 * s, 2 * s + 1, 2 * s + 2):
            for j in cs:
                ctrl.add(i * len(cols) + j)
    # a strip without control sees none, not even its neighbours' in the side overlap
    strip_of = np.repeat(np.arange(n_strips), n_photos)
    for q in list(ctrl):
        if any(strip_of[a] in no_control for a, qq in zip(obs_photo, obs_point) if qq == q):
            ctrl.discard(q)
    roles = ["control" if q in ctrl else "check" for q in measured]
    gp = GroundPoints([pids[q] for q in measured], roles, P[measured],
                      np.full((len(measured), 3), sigma_ctrl_m))
    img = ImageObservations(photo_ids, pids, obs_photo, obs_point, xy)
    cam = Camera("c", f_mm, format_mm=(180.0, 180.0), sigma_mm=max(sigma_mm, 1e-4))
    block = Block("synthetic", {"c": cam}, {p: "c" for p in photo_ids}, strips, img, gp,
                  sigma_xy_m=sigma_ctrl_m, sigma_z_m=sigma_ctrl_m)
    truth = Network(photo_ids, R, C, pids, P)
    return Synthetic(block, truth, sigma_mm, m_b, base, gap)


def truth_models(syn: Synthetic, strip_id: str, noise_model=0.0, seed=1):
    """Models of a strip made from the truth: each in its model frame (left centre at the
    origin, x along the base, z up, base length 1), optionally with noise (model units)
    on the point coordinates.  Only points seen on both photos of a model are in it."""
    rng = np.random.default_rng(seed)
    blk, tr = syn.block, syn.truth
    out = []
    for m in blk.strip(strip_id).models:
        il, ir = tr.photo_index(m.left), tr.photo_index(m.right)
        Cl, Cr = tr.C_m[il], tr.C_m[ir]
        bvec = Cr - Cl
        blen = np.linalg.norm(bvec)
        e1 = bvec / blen
        e2 = np.cross([0.0, 0.0, 1.0], e1)
        e2 /= np.linalg.norm(e2)
        e3 = np.cross(e1, e2)
        Rgm = np.array([e1, e2, e3])            # ground -> model
        ids, _, _ = blk.pair(m.left, m.right)
        rows = [tr.point_index(p) for p in ids]
        X = (tr.XYZ_m[rows] - Cl) @ Rgm.T / blen
        if noise_model:
            X = X + rng.normal(0, noise_model, X.shape)
        out.append(StereoModel(strip_id, m.index, m.left, m.right, ids, X, np.zeros(3),
                               Rgm @ (Cr - Cl) / blen, Rgm @ tr.R_photo_to_frame[il],
                               Rgm @ tr.R_photo_to_frame[ir]))
    return out
