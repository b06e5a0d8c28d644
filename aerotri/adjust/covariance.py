"""Predicted precision from the information matrix of the graph at the solution.

The noise models are a-priori, so the sigmas are a-priori predictions (sigma0 = 1); a
robust kernel enters with its weights at the solution.  The datum is defined by the control
priors, so the covariances are those of the ground coordinates under that datum (no
free-network gauge).

Two routes, the same numbers (tested against each other):

* a few points (the check points, up to :data:`JOINT_MAX` of them): the joint marginal of
  just those points.  The linearised graph is eliminated once with every other variable
  first (``GaussianFactorGraph.marginalMultifrontalBayesNet``, in the caller's
  elimination ordering: points first, then photos -- the Schur complement), which leaves a
  small dense Bayes net on the wanted points; its information matrix is inverted.  One
  elimination, about the cost of one Levenberg-Marquardt iteration;
* many points: ``gtsam.Marginals`` (one factorisation as a Bayes tree, then each marginal
  from it).  Per point it walks the tree from the point's clique to the root, which is
  slow for a point deep in a large block (about 0.4 s per point at 5,000 photos): the
  first route avoids it.
"""

from __future__ import annotations

import numpy as np

from aerotri.rotations import matrix_to_opk, wrap_angle

JOINT_MAX = 300
"""Most points whose covariances come from one joint marginal (a dense 3k x 3k matrix)."""


def joint_covariance(graph, values, keys, ordering=None):
    """Joint marginal covariance of some variables of any dimension, eliminating every
    other variable first (in ``ordering`` less the wanted keys; default COLAMD).

    Returns
    -------
    cov : ndarray, shape (d, d)
        In the order of ``keys``, each in its tangent space (a ``Point3``: metres; a
        ``Rot3``: radians, right perturbation).
    """
    import gtsam

    lin = graph.linearize(values)
    wanted = gtsam.Ordering()
    for k in keys:
        wanted.push_back(k)
    if ordering is None:
        bn = lin.marginalMultifrontalBayesNet(wanted)
    else:
        ks = set(keys)
        rest = gtsam.Ordering()
        for i in range(ordering.size()):
            if ordering.at(i) not in ks:
                rest.push_back(ordering.at(i))
        bn = lin.marginalMultifrontalBayesNet(wanted, rest)
    fg = gtsam.GaussianFactorGraph()
    for i in range(bn.size()):
        fg.push_back(bn.at(i))
    info, _ = fg.hessian(wanted)
    return np.linalg.inv(info)


def _joint_route(graph, values, keys, ordering):
    full = joint_covariance(graph, values, keys, ordering)
    idx = np.arange(len(keys))[:, None] * 3 + np.arange(3)
    return full[idx[:, :, None], idx[:, None, :]]


def _marginals_route(graph, values, keys):
    import gtsam

    marg = gtsam.Marginals(graph, values)
    return np.array([marg.marginalCovariance(k) for k in keys]).reshape(-1, 3, 3)


def marginal_sigmas(graph, values, keys, ordering=None, method: str = "auto"):
    """Standard deviations of ``Point3`` variables, shape (k, 3), metres.

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph
    values : gtsam.Values
        The solution.
    keys : sequence of int
        Point3 keys (distinct).
    ordering : gtsam.Ordering, optional
        Elimination ordering of the whole graph (e.g. the adjustment's points-first one);
        the wanted keys are taken out of it and eliminated last.  Default: COLAMD.
    method : {"auto", "joint", "marginals"}
        ``auto``: the joint marginal for up to :data:`JOINT_MAX` keys, else
        ``gtsam.Marginals``.

    Returns
    -------
    sigma : ndarray, shape (k, 3)
        sqrt of the diagonal of each 3x3 marginal covariance; NaN for all when gtsam cannot
        factor the system (indeterminate).
    cov : ndarray, shape (k, 3, 3)
    """
    keys = list(keys)
    cov = np.full((len(keys), 3, 3), np.nan)
    if not keys:
        return np.zeros((0, 3)), cov
    if method not in ("auto", "joint", "marginals"):
        raise ValueError(f"unknown method {method!r}; valid: auto, joint, marginals")
    joint = method == "joint" or (method == "auto" and len(keys) <= JOINT_MAX)
    try:
        cov = (_joint_route(graph, values, keys, ordering) if joint
               else _marginals_route(graph, values, keys))
    except (RuntimeError, np.linalg.LinAlgError):
        return np.full((len(keys), 3), np.nan), cov
    if not np.all(np.isfinite(cov)):
        return np.full((len(keys), 3), np.nan), np.full((len(keys), 3, 3), np.nan)
    sig = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))
    return sig, cov


def points_for_covariance(covariance, point_ids, block) -> list[int]:
    """Rows of ``point_ids`` whose predicted sigmas an adjustment computes.

    Parameters
    ----------
    covariance : "check" | "all" | "none" | None | sequence of point ids
    point_ids : sequence of str
    block : aerotri.block.Block
        For the ground roles (``check``).
    """
    if covariance is None or covariance == "none":
        return []
    if covariance == "all":
        return list(range(len(point_ids)))
    if covariance == "check":
        if block.ground is None:
            return []
        return [j for j, p in enumerate(point_ids) if block.point_role(p) == "check"]
    wanted = set(map(str, covariance))
    return [j for j, p in enumerate(point_ids) if p in wanted]


def photo_sigmas(graph, values, pose_keys, to_photo_rotation, step_rad: float = 1e-6):
    """A-priori marginal sigmas of ``Pose3`` variables as X, Y, Z (metres) and omega, phi,
    kappa (radians), shape (k, 6); NaN where gtsam cannot factor the system.

    gtsam's marginal of a Pose3 is in its tangent space (rotation then translation, both
    in the camera frame: ``R' = R Exp(w)``, ``t' = t + R v``); it is propagated to the
    projection centre and the angles with a central-difference Jacobian of that map.
    The photos are eliminated last in the adjustment's ordering, so their marginals come
    from near the root of the Bayes tree (cheap, unlike those of points).

    Parameters
    ----------
    graph, values : gtsam.NonlinearFactorGraph, gtsam.Values
    pose_keys : sequence of int
    to_photo_rotation : callable
        Camera-to-ground rotations (k, 3, 3) -> photo-to-ground rotations (see
        :func:`aerotri.adjust.frames.cam_to_photo_rotation`).
    """
    import gtsam

    keys = list(pose_keys)
    out = np.full((len(keys), 6), np.nan)
    if not keys:
        return out
    try:
        marg = gtsam.Marginals(graph, values)
        cov = np.array([marg.marginalCovariance(k) for k in keys])
    except RuntimeError:
        return out
    poses = [values.atPose3(k) for k in keys]
    Rc = np.array([p.rotation().matrix() for p in poses])
    t = np.array([p.translation() for p in poses])
    J = np.zeros((len(keys), 6, 6))
    for a in range(6):
        xi = np.zeros(6)
        xi[a] = step_rad
        vals = []
        for sgn in (1.0, -1.0):
            d = gtsam.Rot3.Expmap(sgn * xi[:3]).matrix()
            R2 = Rc @ d
            C2 = t + np.einsum("nij,j->ni", Rc, sgn * xi[3:])
            vals.append(np.column_stack([C2, matrix_to_opk(to_photo_rotation(R2))]))
        diff = vals[0] - vals[1]
        diff[:, 3:] = wrap_angle(diff[:, 3:])
        J[:, :, a] = diff / (2 * step_rad)
    S = J @ cov @ np.swapaxes(J, 1, 2)
    if not np.all(np.isfinite(S)):
        return out
    return np.sqrt(np.clip(np.diagonal(S, axis1=1, axis2=2), 0.0, None))
