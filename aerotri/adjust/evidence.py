"""Do the residuals of a bundle show a camera's systematic image errors?  The test behind
the advice to self-calibrate.

After a least-squares bundle the residuals ``v`` are orthogonal to every column of its
design (poses and points).  Adding additional parameters with columns ``A`` (Brown's,
:mod:`aerotri.adjust.calibration`) would lower the weighted sum of squares by

    delta = g^T (A^T Q A)^-1 g,    g = A^T v,

``Q`` the projector off the bundle's design (``A^T Q v = A^T v`` since ``v = Q l``).  Here
``Q`` projects off each photo's own six pose columns only, not the points': that
overstates ``A^T Q A`` and so understates ``delta``.  The test is conservative: parameters
it calls significant would take up at least this much in a self-calibrating bundle.
Parameters are chosen forward, each while its partial t (its share of ``delta`` against
the residual variance) exceeds :data:`T_SIGNIFICANT`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import f as f_dist

from aerotri.adjust.calibration import jacobian, model_for_camera
from aerotri.geometry.collinearity import jacobian_pose

CANDIDATES = "brown:dc,dx0,dy0,k1,k2,k3,p1,p2,b1,b2"
"""The parameters tested: Brown's physical set."""
T_SIGNIFICANT = 3.0
"""Partial t above which a parameter is significant (about 0.3 % two-sided)."""
MIN_SHARE = 0.05
"""Share of the residual sum of squares the significant parameters must take up before a
self-calibration is suggested (a significant but tiny effect does not explain a sigma0)."""
MIN_OBSERVATIONS = 30
P_PHOTO = 1e-3
"""Significance level of the per-photo affinities' F test."""


@dataclass(frozen=True)
class SystematicTest:
    """The test of one camera's residuals.

    Attributes
    ----------
    camera : str
    n_observations : int
        Image points tested.
    share : float
        Share of the residual sum of squares the significant parameters take up (0..1).
    significant : tuple of (str, float)
        The parameters chosen, with their partial t, in the order chosen.
    share_all : float
        The share all candidates together take up.
    share_photo : float
        The share an affinity of each photo of its own (b1, b2 per photo: a film's
        deformation) takes up.
    f_photo : float
        Its F statistic (per photo parameter against the residual variance).
    p_photo : float
        The probability of an F this large from random residuals.
    """

    camera: str
    n_observations: int
    share: float
    significant: tuple
    share_all: float
    share_photo: float = 0.0
    f_photo: float = 0.0
    p_photo: float = 1.0

    @property
    def supports_photo_affinity(self) -> bool:
        """Each photo's own affinity is significant (``p_photo`` under :data:`P_PHOTO`) and
        takes up :data:`MIN_SHARE` more than all the camera's parameters."""
        return self.p_photo < P_PHOTO and self.share_photo - self.share_all >= MIN_SHARE

    @property
    def supports_calibration(self) -> bool:
        return bool(self.significant) and self.share >= MIN_SHARE

    def spec(self) -> str:
        """The ``--calibrate`` text of the significant parameters (Brown's order)."""
        order = CANDIDATES.split(":")[1].split(",")
        names = sorted((n for n, _ in self.significant), key=order.index)
        return "brown:" + ",".join(names)


def systematic_tests(block, res) -> tuple[SystematicTest, ...]:
    """:class:`SystematicTest` of every camera of bundle result ``res`` of ``block`` (in
    the adjustment's frame) with :data:`MIN_OBSERVATIONS` active image points or more."""
    v = np.asarray(res.residuals, float).reshape(len(res.residual_photo), -1)
    act = np.all(np.isfinite(v), axis=1)
    img = block.image
    row_of = {(img.photo_ids[a], img.point_ids[b]): k
              for k, (a, b) in enumerate(zip(img.photo_idx, img.point_idx))}
    net = res.network
    ph_i = {p: i for i, p in enumerate(net.photo_ids)}
    pt_i = {p: i for i, p in enumerate(net.point_ids)}
    keep = np.array([bool(a) and (p, q) in row_of and p in ph_i and q in pt_i
                     for a, p, q in zip(act, res.residual_photo, res.residual_point)], bool)
    idx = np.flatnonzero(keep)
    photo = np.array([res.residual_photo[i] for i in idx], dtype=object)
    cams = np.array([block.photo_camera.get(p, "") for p in photo], dtype=object)
    rows = np.array([row_of[(res.residual_photo[i], res.residual_point[i])] for i in idx],
                    np.int64)
    out = []
    for cid in dict.fromkeys(cams):
        sel = np.flatnonzero(cams == cid)
        if len(sel) < MIN_OBSERVATIONS or cid not in block.cameras:
            continue
        cam = block.cameras[cid]
        pi = np.array([ph_i[p] for p in photo[sel]])
        qi = np.array([pt_i[res.residual_point[i]] for i in idx[sel]])
        out.append(_test(cid, cam, block.image_xy_reduced(rows[sel]), v[idx[sel]], pi,
                         net.R_photo_to_frame[pi], net.C_m[pi], net.XYZ_m[qi],
                         int(res.redundancy)))
    return tuple(out)


def _test(cid, cam, xy, v, pi, R, C, X, redundancy) -> SystematicTest:
    model = model_for_camera(CANDIDATES, cam.f_mm, cam.format_mm)
    s = cam.sigma_mm
    A = jacobian(None, xy, model) / s                      # (n, 2, k), whitened
    J = jacobian_pose(R, C, X, cam.f_mm) / s               # (n, 2, 6)
    vw = v / s
    k = A.shape[2]
    g = np.einsum("nik,ni->k", A, vw)
    M = np.zeros((k, k))
    order = np.argsort(pi, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(pi[order]) != 0])
    aff = [names_index(model, "b1"), names_index(model, "b2")]
    red_photo, n_photo = 0.0, 0
    for a, b in zip(starts, np.r_[starts[1:], len(order)]):   # one small solve per photo
        r = order[a:b]
        Ap = A[r].reshape(-1, k)
        Jp = J[r].reshape(-1, 6)
        QA = Ap - Jp @ np.linalg.lstsq(Jp, Ap, rcond=None)[0]
        M += QA.T @ QA
        if len(r) >= 6:             # the photo's own affinity: two more than its pose
            Qa = QA[:, aff]
            ga = Ap[:, aff].T @ vw[r].reshape(-1)
            red_photo += reduction(Qa.T @ Qa, ga, range(2))
            n_photo += 1
    ss0 = float(np.sum(vw ** 2))
    dof = max(redundancy - k, 1)
    names = model.names
    full = reduction(M, g, range(k))
    s2 = max(ss0 - full, 1e-300) / dof
    chosen: list[int] = []
    ts: list[float] = []
    base = 0.0
    while len(chosen) < k:
        gains = [(reduction(M, g, chosen + [j]) - base, j) for j in range(k) if j not in chosen]
        gain, j = max(gains)
        t = float(np.sqrt(max(gain, 0.0) / s2))
        if t < T_SIGNIFICANT:
            break
        chosen.append(j)
        ts.append(t)
        base += gain
    dof_photo = max(redundancy - 2 * n_photo, 1)
    s2_photo = max(ss0 - red_photo, 1e-300) / dof_photo
    f_photo = red_photo / max(2 * n_photo, 1) / s2_photo

    def share(x):
        return x / ss0 if ss0 > 0 else 0.0

    p_photo = float(f_dist.sf(f_photo, max(2 * n_photo, 1), dof_photo))
    return SystematicTest(cid, len(v), share(base),
                          tuple((names[j], t) for j, t in zip(chosen, ts)), share(full),
                          share(red_photo), float(f_photo), p_photo)


def names_index(model, name: str) -> int:
    return model.names.index(name)


def reduction(M, g, cols) -> float:
    """``g_S^T M_SS^-1 g_S`` of the columns ``cols`` (0 where singular)."""
    c = list(cols)
    if not c:
        return 0.0
    Ms = M[np.ix_(c, c)]
    gs = g[c]
    sol = np.linalg.lstsq(Ms, gs, rcond=1e-12)[0]
    return float(gs @ sol)
