"""The observation equation of the self-calibrating bundle (:mod:`aerotri.adjust.selfcal`)
and its ``gtsam.CustomFactor``: batched numpy formulas (one observation is a batch of one)
with analytic Jacobians.

In gtsam's image coordinates (u, v) = (x, -y), mm::

    e = (f + dc) (qx / qz, qy / qz) - (xc, -yc)
    (xc, yc) = w - D(w; k, p, b | e1..e12),   w = (x, y) - (dx0, dy0)

q the ground point in the camera frame, (x, y) the measurement reduced to the camera's
a-priori principal point, D the model's displacement without dc, dx0, dy0 (the correction
form: D at the measured point; docs/camera.md).  BAL's form (``APModel.at_projection``,
``--calibrate bal``) distorts the projection instead and leaves the measurement as it is::

    e = (f + dc) s p - (x, -y),   s = 1 + k1 |p|^2 + k2 |p|^4 + k3 |p|^6,   p = (qx, qy) / qz
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from aerotri.adjust.calibration import APFamily, APModel, jacobian
from aerotri.geometry.rotations import skew

AP_KEY_BASE = ord("c") << 56
"""gtsam keys of the additional parameters start here (``symbol('c', 0)``); the bundle's
point keys are plain integers below it."""
POINT_KEY_LIMIT = 1 << 53
"""Point keys are below this (they pass through doubles: aerotri.adjust.bundle.point_key);
every other key (photos, additional parameters, GNSS corrections, boresight) is a
``gtsam.symbol`` far above."""
EXACT = ("dc", "dx0", "dy0")
"""Brown's parameters that enter the observation exactly (principal distance and point)."""


@dataclass(frozen=True)
class Layout:
    """Where each parameter of a camera's vector enters the observation.

    Attributes
    ----------
    model : APModel
        The selected parameters (their order is the vector's).
    f_mm : float
        The camera's a-priori principal distance.
    i_dc, i_dx0, i_dy0 : int
        Index of dc, dx0, dy0 in the vector (-1 where not selected).
    d_model : APModel
        The parameters of the displacement D (all but dc, dx0, dy0).
    d_index : ndarray of int
        Their indices in the vector.
    i_k : tuple of int
        Index of k1, k2, k3 in the vector (-1 where not selected); used by BAL's form
        (``model.at_projection``), where they distort the projection.
    """

    model: APModel
    f_mm: float
    i_dc: int
    i_dx0: int
    i_dy0: int
    d_model: APModel
    d_index: np.ndarray
    i_k: tuple = (-1, -1, -1)

    @classmethod
    def of(cls, model: APModel, f_mm: float) -> Layout:
        names = model.names
        brown = model.family is APFamily.BROWN
        idx = {n: (names.index(n) if brown and n in names else -1) for n in EXACT}
        rest = tuple(n for n in names if not (brown and n in EXACT))
        i_k = tuple(names.index(n) if n in names else -1 for n in ("k1", "k2", "k3"))
        return cls(model, float(f_mm), idx["dc"], idx["dx0"], idx["dy0"],
                   replace(model, names=rest),
                   np.array([names.index(n) for n in rest], int), i_k)

    def __len__(self):
        return len(self.model)


def brown_gradient(params_d, xy_mm, model: APModel) -> np.ndarray:
    """Derivative of Brown's displacement D (k, p, b terms) by the image coordinates.

    Parameters
    ----------
    params_d : array_like, shape (k,)
        Values of ``model.names`` (dc, dx0, dy0 must not be among them).
    xy_mm : array_like, shape (n, 2)
    model : APModel

    Returns
    -------
    G : ndarray, shape (n, 2, 2)
        ``G[i, a, b] = d D_a / d xy_b``, dimensionless.
    """
    xy = np.asarray(xy_mm, float).reshape(-1, 2)
    p = dict(zip(model.names, np.asarray(params_d, float)))
    r0 = model.r0_mm
    x, y = xy[:, 0], xy[:, 1]
    rho2 = (x * x + y * y) / r0 ** 2
    k1, k2, k3 = (p.get(n, 0.0) for n in ("k1", "k2", "k3"))
    p1, p2, b1, b2 = (p.get(n, 0.0) for n in ("p1", "p2", "b1", "b2"))
    R = k1 * rho2 + k2 * rho2 ** 2 + k3 * rho2 ** 3
    dR = (k1 + 2 * k2 * rho2 + 3 * k3 * rho2 ** 2) * 2.0 / r0 ** 2   # dR/d(x^2 + y^2) * 2
    G = np.empty((len(xy), 2, 2))
    G[:, 0, 0] = R + x * dR * x + (6 * p1 * x + 2 * p2 * y) / r0 + b1
    G[:, 0, 1] = x * dR * y + (2 * p1 * y + 2 * p2 * x) / r0 + b2
    G[:, 1, 0] = y * dR * x + (2 * p1 * y + 2 * p2 * x) / r0
    G[:, 1, 1] = R + y * dR * y + (2 * p1 * x + 6 * p2 * y) / r0
    return G


def corrected(xy_mm, params, layout: Layout):
    """The corrected measurement ``w - D(w)`` and its derivative by the parameters.

    Parameters
    ----------
    xy_mm : array_like, shape (n, 2)
        Measurements reduced to the a-priori principal point, mm (aerotri's x, y).
    params : array_like, shape (k,)
    layout : Layout

    Returns
    -------
    xy_c : ndarray, shape (n, 2), mm
    d_xy_c : ndarray, shape (n, 2, k)
        Derivative of ``xy_c`` by the parameters (the dc column is zero: dc enters the
        projection).
    """
    xy = np.asarray(xy_mm, float).reshape(-1, 2)
    a = np.asarray(params, float)
    w = xy.copy()
    if layout.i_dx0 >= 0:
        w[:, 0] -= a[layout.i_dx0]
    if layout.i_dy0 >= 0:
        w[:, 1] -= a[layout.i_dy0]
    ad = a[layout.d_index]
    Jd = jacobian(None, w, layout.d_model)                   # (n, 2, kd)
    out = np.zeros((len(xy), 2, len(a)))
    out[:, :, layout.d_index] = -Jd
    xy_c = w - np.einsum("nik,k->ni", Jd, ad)
    if layout.i_dx0 >= 0 or layout.i_dy0 >= 0:
        G = brown_gradient(ad, w, layout.d_model) if layout.d_model.family is \
            APFamily.BROWN else np.zeros((len(xy), 2, 2))
        IG = np.eye(2) - G                                   # d xy_c / d w
        for i, col in ((layout.i_dx0, 0), (layout.i_dy0, 1)):
            if i >= 0:
                out[:, :, i] = -IG[:, :, col]
    return xy_c, out


def residual_uv(q_cam, xy_mm, params, layout: Layout):
    """gtsam error of the observations and its derivatives (batched).

    Parameters
    ----------
    q_cam : array_like, shape (n, 3)
        Ground point in gtsam's camera frame.
    xy_mm : array_like, shape (n, 2)
    params : array_like, shape (k,)
    layout : Layout

    Returns
    -------
    e : ndarray, shape (n, 2)
        Projection minus corrected measurement in gtsam's (u, v), mm.
    de_dq : ndarray, shape (n, 2, 3)
    de_dparams : ndarray, shape (n, 2, k)
    """
    q = np.asarray(q_cam, float).reshape(-1, 3)
    a = np.asarray(params, float)
    f = layout.f_mm + (a[layout.i_dc] if layout.i_dc >= 0 else 0.0)
    ray = q[:, :2] / q[:, 2:3]
    if layout.model.at_projection:
        return _residual_bal(q, ray, f, xy_mm, a, layout)
    xy_c, d = corrected(xy_mm, a, layout)
    e = f * ray - np.column_stack([xy_c[:, 0], -xy_c[:, 1]])
    dq = np.zeros((len(q), 2, 3))
    dq[:, 0, 0] = dq[:, 1, 1] = f / q[:, 2]
    dq[:, :, 2] = -f * ray / q[:, 2:3]
    dp = -d
    dp[:, 1, :] *= -1.0
    if layout.i_dc >= 0:
        dp[:, :, layout.i_dc] = ray
    return e, dq, dp


def _residual_bal(q, ray, f, xy_mm, a, layout: Layout):
    """BAL's observation (``APModel.at_projection``): the projection distorted in
    normalised coordinates minus the measurement, ``e = f s(|p|^2) p - (x, -y)`` with
    ``s = 1 + k1 r^2 + k2 r^4 + k3 r^6``, ``r^2 = |p|^2``, ``p`` the ray: Snavely's camera
    as Ceres' BAL example computes it, in gtsam's (u, v)."""
    xy = np.asarray(xy_mm, float).reshape(-1, 2)
    k = [a[i] if i >= 0 else 0.0 for i in layout.i_k]
    r2 = np.einsum("ni,ni->n", ray, ray)
    s = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[2]))
    ds = k[0] + r2 * (2.0 * k[1] + 3.0 * r2 * k[2])            # ds / d(r^2)
    e = (f * s)[:, None] * ray - np.column_stack([xy[:, 0], -xy[:, 1]])
    # de/dp = f (s I + 2 ds p p^T);  dp/dq = [I / z, -p / z]
    de_dp = f * (s[:, None, None] * np.eye(2) + 2.0 * ds[:, None, None]
                 * np.einsum("ni,nj->nij", ray, ray))
    dp_dq = np.zeros((len(q), 2, 3))
    dp_dq[:, 0, 0] = dp_dq[:, 1, 1] = 1.0 / q[:, 2]
    dp_dq[:, :, 2] = -ray / q[:, 2:3]
    dp = np.zeros((len(q), 2, len(a)))
    if layout.i_dc >= 0:
        dp[:, :, layout.i_dc] = s[:, None] * ray
    for m, i in enumerate(layout.i_k):
        if i >= 0:
            dp[:, :, i] = (f * r2 ** (m + 1))[:, None] * ray
    return e, de_dp @ dp_dq, dp


def pose_jacobians(R_cam_to_ground, q_cam):
    """Derivatives of ``Pose3.transformTo`` (the camera-frame point ``q = R^T (X - t)``) by
    gtsam's pose tangent (rotation, then translation, both in the camera frame) and by the
    point: ``[skew(q), -I]`` and ``R^T`` (batched).

    Returns dq_dpose (n, 3, 6), dq_dpoint (n, 3, 3).
    """
    q = np.asarray(q_cam, float).reshape(-1, 3)
    n = len(q)
    dpose = np.zeros((n, 3, 6))
    dpose[:, :, :3] = skew(q)
    dpose[:, :, 3:] = -np.eye(3)
    return dpose, np.swapaxes(np.asarray(R_cam_to_ground, float).reshape(n, 3, 3), 1, 2)


class RowCache:
    """Errors and Jacobians of many ``gtsam.CustomFactor``s, computed for all of them at
    once (numpy, batched) whenever a factor meets variables its last batch did not see.

    A factor's error depends only on its variables: when those equal the ones the batch
    was computed from, the batch's row is the factor's exact answer, so the per-factor
    callback only compares and copies (a few us instead of the ~0.2 ms of the numpy
    formulas on one row).  Any caller (an optimiser, ``linearize``, ``Marginals``) gets
    the exact answer: a factor whose variables changed recomputes the batch.

    Subclasses implement :meth:`evaluate` (the batch at ``values``), :meth:`fresh` (the
    batch saw this factor's variables) and :meth:`row` (the factor's error and Jacobians).
    """

    def evaluate(self, values) -> None:
        raise NotImplementedError

    def fresh(self, k: int, values, keys) -> bool:
        raise NotImplementedError

    def row(self, k: int):
        """Error (d,) and Jacobians (one (d, dim) per key) of factor ``k``."""
        raise NotImplementedError

    def custom_factor(self, k: int, keys, noise_model):
        """The ``gtsam.CustomFactor`` of batch row ``k`` on ``keys``."""
        import gtsam

        keys = [int(x) for x in keys]

        def error(this, values, H):
            if not self.fresh(k, values, keys):
                self.evaluate(values)
            e, J = self.row(k)
            if H is not None:
                for i, Ji in enumerate(J):
                    H[i] = Ji
            return e

        return gtsam.CustomFactor(noise_model, gtsam.KeyVector(keys), error)


class Batch(RowCache):
    """Errors and Jacobians of every calibrated observation (a :class:`RowCache` on
    pose, point and additional parameters)."""

    def __init__(self, cal, rows, obs_photo, obs_point, obs_cam, xy_mm, n_points):
        self.cal = cal
        self.rows = np.asarray(rows, int)              # observation rows (block order)
        self.photo = np.asarray(obs_photo, int)[self.rows]
        self.point = np.asarray(obs_point, int)[self.rows]
        self.cam = np.asarray(obs_cam)[self.rows]
        self.xy = np.asarray(xy_mm, float)[self.rows]
        self.n_points = int(n_points)
        self.local = np.zeros(len(self.rows), int)
        for c in cal.cameras:
            m = self.cam == c
            self.local[m] = np.arange(int(m.sum()))
        self.index = {int(r): k for k, r in enumerate(self.rows)}
        self.P = None

    def evaluate(self, values):
        import gtsam

        P = gtsam.utilities.extractPose3(values).reshape(-1, 12)
        keys = np.array(list(values.keys()), dtype=np.uint64)
        # point keys are the plain integers below 2**53 (bundle.point_key); photos,
        # additional parameters and GNSS corrections/boresight are symbol keys far above
        pts = np.sort(keys[keys < np.uint64(POINT_KEY_LIMIT)]).astype(int)
        X = np.full((self.n_points, 3), np.nan)
        X[pts] = gtsam.utilities.extractPoint3(values).reshape(-1, 3)[:len(pts)]
        A = {c: np.array(values.atVector(self.cal.key[c]), float) for c in self.cal.cameras}
        R = P[:, :9].reshape(-1, 3, 3)[self.photo]
        t = P[:, 9:][self.photo]
        q = np.einsum("nji,nj->ni", R, X[self.point] - t)
        dq_pose, dq_pt = pose_jacobians(R, q)
        self.e = np.zeros((len(q), 2))
        self.J_pose = np.zeros((len(q), 2, 6))
        self.J_pt = np.zeros((len(q), 2, 3))
        self.J_ap = {}
        for c in self.cal.cameras:
            m = np.flatnonzero(self.cam == c)
            e, dq, dp = residual_uv(q[m], self.xy[m], A[c], self.cal.layouts[c])
            self.e[m] = e
            self.J_pose[m] = dq @ dq_pose[m]
            self.J_pt[m] = dq @ dq_pt[m]
            self.J_ap[c] = dp
        self.P = P
        # what the factors compare their variables with (numpy's C-order float64 bytes,
        # as gtsam hands them over)
        self.snap_P = [np.ascontiguousarray(p[:9].reshape(3, 3)).tobytes()
                       + np.ascontiguousarray(p[9:]).tobytes() for p in P]
        Xp = X[self.point]
        self.snap_X = [np.ascontiguousarray(x).tobytes() for x in Xp]
        self.snap_A = {c: a.tobytes() for c, a in A.items()}

    def fresh(self, k, values, keys) -> bool:
        """Whether the batch saw this factor's pose, point and parameters (bytes compared:
        numpy's comparisons cost more than the formulas they save)."""
        if self.P is None:
            return False
        pose = values.atPose3(keys[0])
        return (self.snap_X[k] == values.atPoint3(keys[1]).tobytes()
                and self.snap_A[self.cam[k]] == values.atVector(keys[2]).tobytes()
                and self.snap_P[self.photo[k]] == pose.rotation().matrix().tobytes()
                + pose.translation().tobytes())

    def row(self, k: int):
        return self.e[k], (self.J_pose[k], self.J_pt[k], self.J_ap[self.cam[k]][self.local[k]])

    def factor(self, row, pose_k, point_k, ap_k, noise_model):
        """The ``gtsam.CustomFactor`` of observation ``row`` on (pose, point, parameters)."""
        return self.custom_factor(self.index[int(row)], [pose_k, point_k, ap_k], noise_model)
