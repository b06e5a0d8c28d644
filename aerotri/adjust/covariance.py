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
* many points: one factorisation as a Bayes tree in the same ordering, then a selected
  inversion down the tree (:func:`_tree_route`): each clique's joint covariance from its
  conditional ``R x_F + S x_S = d`` and its separator's covariance (a block of its
  parent's), ``Sigma_FF = R^-1 R^-T + G Sigma_SS G^T``, ``Sigma_FS = G Sigma_SS`` with
  ``G = -R^-1 S``, only on the paths from the root to the wanted points.  A point's own
  clique costs a few 3 x 3 products; the camera cliques on the paths are shared.
  ``gtsam.Marginals`` (``method="marginals"``), which walks the tree from each point to
  the root again, took 2.2 ms per point at 1,000 photos and about 0.4 s at 5,000.
"""

from __future__ import annotations

import numpy as np

from aerotri.geometry.rotations import matrix_to_opk, wrap_angle

try:                      # optional: one BLAS thread for the many small products
    from threadpoolctl import threadpool_limits
except ImportError:       # pragma: no cover - without it, numpy's default threads
    threadpool_limits = None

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


def _tree_cliques(bt, keys, dim):
    """The cliques of ``keys`` and of all their ancestors: dict first frontal key ->
    (keys, number of frontal keys, R, S, parent's first frontal key or None), and the
    clique of each wanted key."""
    info, own = {}, []
    for k in keys:
        c, first = bt[k], True
        while c is not None:
            cond = c.conditional()
            fid = cond.firstFrontalKey()
            if first:
                own.append(fid)
                first = False
            if fid in info:
                break
            parent = None if c.isRoot() else c.parent()
            ks = list(cond.keys())
            R = cond.R()
            nf, nd = 0, 0
            while nd < R.shape[0]:
                nd += dim(ks[nf])
                nf += 1
            model = cond.get_model()
            if model is not None and not np.allclose(model.sigmas(), 1.0):
                raise RuntimeError("Bayes tree conditional with a non-unit noise model")
            info[fid] = (ks, nf, np.triu(R), cond.S(),
                         None if parent is None else parent.conditional().firstFrontalKey())
            c = parent
    return info, own


def _inv_upper(R):
    """``scipy.linalg.solve_triangular(R, I)`` for an upper triangular float64 ``R`` by
    the LAPACK call it makes (the same bits), without its per-call validation: the tree
    route inverts one R per clique, thousands of small ones."""
    from scipy.linalg.lapack import dtrtrs

    if not np.isfinite(R).all():
        raise ValueError("array must not contain infs or NaNs")
    eye = np.eye(len(R))
    if R.flags.f_contiguous:
        x, info = dtrtrs(R, eye, lower=0, trans=0)
    else:                            # as solve_triangular: the transposed system
        x, info = dtrtrs(R.T, eye, lower=1, trans=1)
    if info > 0:
        raise np.linalg.LinAlgError(f"singular matrix: resolution failed at diagonal {info - 1}")
    return x


def _tree_route(graph, values, keys, ordering):
    """3x3 covariances of Point3 ``keys`` by selected inversion of the Bayes tree (see the
    module docstring), shape (k, 3, 3)."""
    lin = graph.linearize(values)
    bt = lin.eliminateMultifrontal() if ordering is None else lin.eliminateMultifrontal(ordering)
    grad = lin.gradientAtZero()              # a vector per variable: its dimension
    dim_of: dict = {}

    def dim(k):
        if k not in dim_of:
            dim_of[k] = int(np.size(grad.at(k)))
        return dim_of[k]

    info, own = _tree_cliques(bt, keys, dim)
    children: dict = {}
    roots = []
    for fid, (*_, pid) in info.items():
        (roots if pid is None else children.setdefault(pid, [])).append(fid)
    wanted: dict = {}
    for k, fid in zip(keys, own):
        wanted.setdefault(fid, []).append(k)
    out = {}
    # depth first: a clique's joint covariance is kept only while its children need it
    stack = [(r, None) for r in roots]
    while stack:
        fid, parent = stack.pop()
        ks, nf, R, S, _ = info[fid]
        dims = [dim(k) for k in ks]
        off = np.concatenate([[0], np.cumsum(dims)]).astype(int)
        nF = off[nf]
        Rinv = _inv_upper(R)
        leaf = fid not in children
        if nf == len(ks):
            cov = Rinv @ Rinv.T
        else:
            p_off, p_cov = parent
            idx = np.concatenate([np.arange(p_off[k], p_off[k] + dim(k)) for k in ks[nf:]])
            Sss = p_cov[np.ix_(idx, idx)]
            G = -Rinv @ S
            GS = G @ Sss
            if leaf:                     # a point's clique: its own block is enough
                cov = Rinv @ Rinv.T + GS @ G.T
            else:
                cov = np.empty((off[-1], off[-1]))
                cov[:nF, :nF] = Rinv @ Rinv.T + GS @ G.T
                cov[:nF, nF:] = GS
                cov[nF:, :nF] = GS.T
                cov[nF:, nF:] = Sss
        offs = {k: int(off[i]) for i, k in enumerate(ks)}
        for k in wanted.get(fid, ()):
            o = offs[k]
            out[k] = cov[o:o + 3, o:o + 3]
        for ch in children.get(fid, ()):
            stack.append((ch, (offs, cov)))
    return np.array([out[k] for k in keys]).reshape(-1, 3, 3)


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
    method : {"auto", "joint", "tree", "marginals"}
        ``auto``: the joint marginal for up to :data:`JOINT_MAX` keys, else the selected
        inversion of the Bayes tree (``tree``); ``marginals``: ``gtsam.Marginals``.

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
    if method not in ("auto", "joint", "tree", "marginals"):
        raise ValueError(f"unknown method {method!r}; valid: auto, joint, tree, marginals")
    if method == "auto":
        method = "joint" if len(keys) <= JOINT_MAX else "tree"
    try:
        if method == "joint":
            cov = _joint_route(graph, values, keys, ordering)
        elif method == "marginals":
            cov = _marginals_route(graph, values, keys)
        elif threadpool_limits is not None:
            # hundreds of small products: BLAS threads only contend on a shared machine
            with threadpool_limits(1):
                cov = _tree_route(graph, values, keys, ordering)
        else:
            cov = _tree_route(graph, values, keys, ordering)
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


def photo_sigmas(graph, values, pose_keys, to_photo_rotation, step_rad: float = 1e-6,
                 cov=None):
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
    cov : ndarray, shape (k, 6, 6), optional
        The poses' covariances in their tangent space (a free network's, S-transformed);
        default: gtsam's marginals.
    """
    import gtsam

    keys = list(pose_keys)
    out = np.full((len(keys), 6), np.nan)
    if not keys:
        return out
    if cov is None:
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
