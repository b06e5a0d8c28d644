"""A small seeded synthetic block with truth, for the adjustment tests (independent of the
project's simulator, so that the tests do not depend on its conventions being right)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.block import Block, Camera, GroundPoints, ImageObservations, Strip
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.model import StereoModel, intersection_covariance
from aerotri.network import Network


@dataclass
class Synthetic:
    block: Block
    truth: Network
    sigma_mm: float


def make_block(n_strips=3, n_photos=5, f_mm=100.0, H_m=800.0, spacing_m=160.0,
               sigma_mm=0.0, seed=0, tilt_rad=0.02, relief_m=20.0, control="perimeter",
               roles_extra=(), sigma_ctrl_m=0.01, west_east=False, tie_between=True):
    """Strips flown along +X (every other one westward when ``west_east``), 60 % forward
    and 30 % side overlap with a 180 mm format.  Points on a grid every ``spacing_m``.

    control: "perimeter" (full control on the block corners and every 2nd point of the
    edges' grid spacing) -- all other points alternate check / tie.
    """
    rng = np.random.default_rng(seed)
    scale = H_m / (f_mm / 1000.0)
    cover = 0.18 * scale
    base = 0.4 * cover
    gap = 0.7 * cover
    photo_ids, R, C, strips = [], [], [], []
    for s in range(n_strips):
        ids = []
        westward = west_east and s % 2 == 1
        for k in range(n_photos):
            pid = f"{s + 1}{k + 1:03d}"
            x = (n_photos - 1 - k) * base if westward else k * base
            om, ph = rng.normal(0, tilt_rad, 2)
            ka = rng.normal(0, tilt_rad) + (np.pi if westward else 0.0)
            photo_ids.append(pid)
            ids.append(pid)
            R.append(opk_to_matrix(om, ph, ka))
            C.append([x + rng.normal(0, 5), s * gap + rng.normal(0, 5), H_m + rng.normal(0, 5)])
        strips.append(Strip(str(s + 1), ids))
    R, C = np.array(R), np.array(C)
    if not tie_between:
        # move the last strip away so that it shares no point with the others
        C[-n_photos:, 1] += 2 * cover
    xs = np.arange(-0.3 * cover, (n_photos - 1) * base + 0.3 * cover + 1, spacing_m)
    ys = np.arange(-0.3 * cover, C[:, 1].max() + 0.3 * cover + 1, spacing_m)
    gx, gy = np.meshgrid(xs, ys)
    XYZ = np.column_stack([gx.ravel(), gy.ravel(), rng.uniform(-relief_m, relief_m, gx.size)])
    XYZ[:, :2] += rng.uniform(-0.2, 0.2, (len(XYZ), 2)) * spacing_m
    # image coordinates of every point on every photo it falls on (within +-85 mm)
    v = np.einsum("pji,qpj->qpi", R, XYZ[:, None, :] - C[None, :, :])
    xy = -f_mm * v[..., :2] / v[..., 2:3]
    inside = np.all(np.abs(xy) < 85.0, axis=-1)
    rays = inside.sum(1)
    keep = rays >= 2
    XYZ, xy, inside = XYZ[keep], xy[keep], inside[keep]
    point_ids = [f"p{i}" for i in range(len(XYZ))]
    q, p = np.nonzero(inside)
    order = np.lexsort((q, p))
    q, p = q[order], p[order]
    xy_obs = xy[q, p] + rng.normal(0, sigma_mm, (len(q), 2)) if sigma_mm > 0 else xy[q, p]
    image = ImageObservations(tuple(photo_ids), tuple(point_ids), p, q, xy_obs)
    # roles: control near the block outline, the rest alternately check and tie
    lo, hi = XYZ[:, :2].min(0), XYZ[:, :2].max(0)
    edge = np.any((XYZ[:, :2] - lo < 0.6 * spacing_m) | (hi - XYZ[:, :2] < 0.6 * spacing_m), 1)
    roles = np.where(np.arange(len(XYZ)) % 2 == 0, "check", "tie").astype(object)
    ctrl = np.flatnonzero(edge)[::3]
    roles[ctrl] = "control"
    for j, r in roles_extra:
        roles[j] = r
    g = np.flatnonzero(roles != "tie")
    known = XYZ[g].copy()
    r_g = roles[g]
    known[r_g == "horizontal", 2] = np.nan
    known[r_g == "vertical", :2] = np.nan
    ground = GroundPoints(tuple(point_ids[i] for i in g), tuple(r_g), known,
                          np.full((len(g), 3), sigma_ctrl_m))
    block = Block("synthetic", {"c": Camera("c", f_mm, sigma_mm=sigma_mm or 0.005,
                                            format_mm=(180.0, 180.0))},
                  {pid: "c" for pid in photo_ids}, tuple(strips), image, ground,
                  sigma_xy_m=sigma_ctrl_m, sigma_z_m=sigma_ctrl_m)
    truth = Network(photo_ids, R, C, point_ids, XYZ)
    return Synthetic(block, truth, sigma_mm)


def perturb(net: Network, seed=1, angle_rad=0.01, centre_m=5.0, point_m=3.0) -> Network:
    """Initial values: the truth with seeded errors."""
    from aerotri.geometry.rotations import rot_x, rot_y, rot_z

    rng = np.random.default_rng(seed)
    n = len(net.photo_ids)
    a = rng.normal(0, angle_rad, (n, 3))
    dR = rot_x(a[:, 0]) @ rot_y(a[:, 1]) @ rot_z(a[:, 2])
    return Network(net.photo_ids, dR @ net.R_photo_to_frame,
                   net.C_m + rng.normal(0, centre_m, (n, 3)), net.point_ids,
                   net.XYZ_m + rng.normal(0, point_m, net.XYZ_m.shape))


def truth_models(syn: Synthetic, seed=2, noisy=False):
    """Model coordinates of every model of the synthetic block, made from the truth by an
    arbitrary similarity per model (base length 1).  With ``noisy``, the points are
    re-intersected from the noisy image coordinates with the true orientations."""
    rng = np.random.default_rng(seed)
    b, t = syn.block, syn.truth
    cam = next(iter(b.cameras.values()))
    out = []
    for mdl in b.models:
        pids, xl, xr = b.pair(mdl.left, mdl.right)
        il, ir = t.photo_index(mdl.left), t.photo_index(mdl.right)
        Cl, Cr = t.C_m[il], t.C_m[ir]
        Rl, Rr = t.R_photo_to_frame[il], t.R_photo_to_frame[ir]
        X = np.array([t.XYZ_m[t.point_index(p)] for p in pids])
        if noisy:
            X = _intersect(Rl, Rr, Cl, Cr, xl, xr, cam.f_mm)
        # arbitrary ground -> model similarity, base length 1
        Rm = opk_to_matrix(*rng.normal(0, 0.05, 3))
        s = 1.0 / np.linalg.norm(Cr - Cl)
        tm = -s * Rm @ Cl
        m = (s * (Rm @ X.T)).T + tm
        cov = intersection_covariance(Rm @ Rl, Rm @ Rr, np.zeros(3), s * Rm @ (Cr - Cl), m,
                                      cam.f_mm, cam.sigma_mm)
        out.append(StereoModel(mdl.strip, mdl.index, mdl.left, mdl.right, tuple(pids), m,
                               np.zeros(3), s * Rm @ (Cr - Cl), Rm @ Rl, Rm @ Rr,
                               f_mm=cam.f_mm, sigma_mm=cam.sigma_mm, cov=cov))
    return out


def _intersect(Rl, Rr, Cl, Cr, xl, xr, f):
    """Least-squares intersection of two rays per point (midpoint), shape (n, 3)."""
    out = []
    for a, b in zip(xl, xr):
        dl = Rl @ np.array([a[0], a[1], -f])
        dr = Rr @ np.array([b[0], b[1], -f])
        A = np.column_stack([dl, -dr])
        lam = np.linalg.lstsq(A, Cr - Cl, rcond=None)[0]
        out.append(0.5 * (Cl + lam[0] * dl + Cr + lam[1] * dr))
    return np.array(out)


def normalised_differences(rb, ri):
    """Differences of the points two adjustments share, over their joint predicted sigma.

    rb, ri : AdjustmentResult with predicted sigmas.  Returns (common ids, z (k, 3)).
    """
    common = [p for p in rb.predicted_ids if p in set(ri.predicted_ids)]
    xb = rb.network.XYZ_m[[rb.network.point_index(p) for p in common]]
    xi = ri.network.XYZ_m[[ri.network.point_index(p) for p in common]]
    sb = rb.predicted_sigma_m[[rb.predicted_ids.index(p) for p in common]]
    si = ri.predicted_sigma_m[[ri.predicted_ids.index(p) for p in common]]
    return common, (xb - xi) / np.sqrt(sb ** 2 + si ** 2)


def without_control(syn):
    """The synthetic block with its control removed (check points only) and the true
    projection centres as exterior.csv: the datum must come from centre priors."""
    from aerotri.block import Block, Exterior, GroundPoints
    from aerotri.geometry.rotations import matrix_to_opk

    b, t = syn.block, syn.truth
    ext = Exterior(t.photo_ids, t.C_m, matrix_to_opk(t.R_photo_to_frame))
    chk = b.ground.with_role("check")
    g = GroundPoints(tuple(b.ground.ids[i] for i in chk), tuple(b.ground.roles[i] for i in chk),
                     b.ground.XYZ_m[chk], b.ground.sigma_m[chk])
    return Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, g, ext)
