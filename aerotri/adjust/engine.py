"""The Schur engine: the bundle's least squares solved with the structure of photogrammetry.

The same problem as the gtsam graph of :mod:`aerotri.adjust.bundle` (its factors: one
collinearity observation per image point in mm with the camera's isotropic sigma, under the
same robust kernel; the control priors by role; the projection-centre priors), the same
Levenberg-Marquardt iteration as :mod:`aerotri.adjust.lm` (gtsam's schedule and stopping
rules), and the same tangent spaces as gtsam's ``Pose3`` (``Expmap`` retraction, right
perturbation) so that the damping ``lambda I`` acts on the same unknowns -- but solved as a
photogrammetrist would:

* the whitened residuals and Jacobians of every observation in one batched numpy
  computation (:func:`aerotri.geometry.collinearity.jacobian_pose` and ``jacobian_point``,
  a robust kernel as IRLS weights on the whitened 2-vector, as gtsam's ``Robust`` noise);
* the normal equations in blocks: 6 x 6 per photo (``U``), 3 x 3 per point (``V``), 6 x 3
  per observation (``W``);
* the points eliminated in closed form (batched 3 x 3 inverses) leave the reduced camera
  system ``S = U - W V^-1 W^T`` (6 x 6 blocks, sparse), solved by a dense Cholesky when it
  is small and by a sparse factorisation (SuperLU in symmetric mode with a minimum-degree
  ordering of ``S + S^T``: a Cholesky without pivoting) when it is not; the points follow
  by back-substitution;
* covariances from the same system: ``Sigma_jj = V_j^-1 + V_j^-1 W_j^T S^-1 W_j V_j^-1``
  with only the blocks of ``S^-1`` that the wanted points' photos need.

Photo tangent space: gtsam's ``Pose3`` is camera-to-ground with the camera frame
``P = diag(1, -1, -1)`` from aerotri's photo frame (:mod:`aerotri.adjust.frames`); its
retraction ``R_cam Exp(w)``, ``t + R_cam V(w) v`` becomes, with ``w_p = P w`` and the
centre step ``dC = R_cam v`` (both orthogonal maps, so ``lambda |delta|^2`` is unchanged),
``R' = R Exp(w_p)`` and ``C' = C + R V(w_p) R^T dC`` in aerotri's frames.

The engine refuses what it does not model (GNSS/IMU observations, self-calibration):
:func:`engine_refusal` names it and the bundle falls back to gtsam with a note.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from aerotri.adjust.lm import LAMBDA_FACTOR, LAMBDA_INITIAL, LAMBDA_UPPER, MIN_MODEL_FIDELITY
from aerotri.adjust.noise import AXES_OF_ROLE
from aerotri.adjust.robust import KERNEL_K
from aerotri.geometry.rotations import rotvec_to_matrix, skew

try:
    from aerotri.adjust import _schur
except ImportError:              # built without a C compiler: the numpy formulas only
    _schur = None

KERNEL_CODE = {"none": 0, "huber": 1, "cauchy": 2}

DENSE_MAX = 360
"""Largest reduced camera system (6 per photo) solved by a dense Cholesky where the
compiled kernel is absent (with it, every size goes to its block Cholesky: no BLAS
threads to contend on a shared machine, 2-3 ms for 50 photos)."""
UPDATE_MAX = 40_000_000
"""Most 6 x 6 block updates of the compiled block Cholesky (its update list: 24 bytes
each); a larger factor goes to SuperLU."""
PAIR_CHUNK = 262144
"""Observation pairs per batched product of the reduction (memory: 288 bytes a pair)."""
COV_DENSE_MAX = 2400
"""Largest reduced camera system whose dense inverse gives the covariances (above it the
bundle takes gtsam's selected inversion of its Bayes tree)."""


def engine_refusal(gnss, cal, free=None) -> str | None:
    """Why the Schur engine cannot adjust this problem (None: it can): GNSS/IMU,
    self-calibration, or ``free`` (a free network: its working datum is gtsam factors)."""
    parts = []
    if gnss is not None:
        parts.append("GNSS/IMU observations")
    if cal:
        parts.append("self-calibration")
    if free:
        parts.append("a free network's working datum")
    return " and ".join(parts) or None


@dataclass(frozen=True)
class EngineRun:
    """One Levenberg-Marquardt run: the solution, iterations taken (steps), the cost
    (gtsam's graph error: half the whitened sum of squares, the kernel's loss under a
    robust kernel) before and after."""

    R: np.ndarray
    C: np.ndarray
    X: np.ndarray
    iterations: int
    initial_error: float
    final_error: float


def _v_matrix(w):
    """The left Jacobian ``V(w)`` of SO(3) (Pose3's Expmap translation), (n, 3, 3)."""
    th2 = np.einsum("ni,ni->n", w, w)
    th = np.sqrt(th2)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / ths ** 2)
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (ths - np.sin(ths)) / ths ** 3)
    K = skew(w)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def _weights(e, kernel):
    """IRLS weight and loss of the whitened norms ``e`` (gtsam's mEstimator, block
    reweighting)."""
    if kernel == "none":
        return np.ones_like(e), 0.5 * e * e
    k = KERNEL_K[kernel]
    if kernel == "huber":
        inside = e <= k
        w = np.where(inside, 1.0, k / np.where(inside, 1.0, e))
        return w, np.where(inside, 0.5 * e * e, k * e - 0.5 * k * k)
    if kernel == "cauchy":
        return k * k / (k * k + e * e), 0.5 * k * k * np.log1p(e * e / (k * k))
    raise ValueError(f"unknown robust kernel {kernel!r}")


def _segment_sum(values, starts, present, n):
    """Sums of ``values`` (sorted by group) over the groups starting at ``starts`` (only
    groups ``present`` are non-empty), shape (n, ...)."""
    out = np.zeros((n,) + values.shape[1:])
    if len(values):
        out[present] = np.add.reduceat(values, starts, axis=0)
    return out


class _Segments:
    """Rows grouped by an index: the order, the group starts and which groups occur."""

    def __init__(self, idx, n):
        self.order = np.argsort(idx, kind="stable")
        s = idx[self.order]
        self.present = np.unique(s)
        self.starts = np.searchsorted(s, self.present)
        self.n = n
        self.sorted = s

    def sum(self, values, presorted=False):
        v = values if presorted else values[self.order]
        return _segment_sum(v, self.starts, self.present, self.n)


@dataclass
class _Blocks:
    """The reduced camera system as its upper 6 x 6 blocks (the block-Cholesky path)."""

    blocks: np.ndarray


@dataclass
class _Linear:
    """The whitened linear system at a solution (the rows of the active observations in
    photo order)."""

    r: np.ndarray            # (m, 2) weighted, whitened residuals
    Jp: np.ndarray           # (m, 2, 6) pose Jacobians
    Jx: np.ndarray           # (m, 2, 3) point Jacobians
    U: np.ndarray            # (n_ph, 6, 6)
    V: np.ndarray            # (n_pt, 3, 3)
    W: np.ndarray            # (m, 6, 3)
    gc: np.ndarray           # (n_ph, 6)
    gx: np.ndarray           # (n_pt, 3)
    rp: np.ndarray           # (k, 3) whitened point-prior residuals (0 off the role)
    rc: np.ndarray           # (c, 3) whitened centre-prior residuals
    error0: float            # 0.5 |b|^2 of the system


class _BlockCholesky:
    """The symbolic analysis of a sparse Cholesky of the reduced camera system in 6 x 6
    blocks, once per pattern (its rounds and iterations refactor numerically only): a
    fill-reducing order of the photos (METIS nested dissection of the photo graph), the
    pattern of the factor by the elimination tree, and the list of block updates of a
    right-looking factorisation; :meth:`factor` and :meth:`solve` run in the compiled kernel."""

    def __init__(self, n, ba, bb):
        import gtsam

        self.n = n
        off = ba != bb
        g = gtsam.SymbolicFactorGraph()
        for a, b in zip(ba[off].tolist(), bb[off].tolist()):
            g.push_factor(a, b)
        for a in range(n):
            g.push_factor(a)
        o = gtsam.Ordering.MetisSymbolicFactorGraph(g)
        self.order = np.array([o.at(i) for i in range(o.size())], np.int64)
        inv = np.empty(n, np.int64)
        inv[self.order] = np.arange(n)
        ia, ib = inv[ba], inv[bb]
        row, col = np.maximum(ia, ib), np.minimum(ia, ib)
        # the pattern of the factor, column by column (elimination tree)
        adj = [[] for _ in range(n)]
        for r, c in zip(row[off].tolist(), col[off].tolist()):
            adj[c].append(r)
        children = [[] for _ in range(n)]
        pats = []
        for k in range(n):
            p = set(adj[k])
            for c in children[k]:
                p.update(pats[c])
            p.discard(k)
            pk = np.array(sorted(p), np.int64)
            pats.append(pk)
            if len(pk):
                children[int(pk[0])].append(k)
        counts = np.array([1 + len(p) for p in pats], np.int64)
        # the right-looking update list grows with the square of the column counts: above
        # UPDATE_MAX block updates (24 bytes each) the engine factors with SuperLU instead
        self.n_updates = int(np.sum((counts - 1) * counts // 2))
        self.too_big = self.n_updates > UPDATE_MAX
        if self.too_big:
            return
        self.colptr = np.r_[0, np.cumsum(counts)].astype(np.int64)
        self.rowidx = np.concatenate([np.r_[k, p] for k, p in enumerate(pats)]).astype(np.int64)
        colof = np.repeat(np.arange(n, dtype=np.int64), counts)
        key = colof * n + self.rowidx              # sorted: by column, the diagonal first
        # right-looking updates of column k: (i, l) in its pattern, i >= l
        ui, ul, tk, ptr = [], [], [], [0]
        for k, p in enumerate(pats):
            c = len(p)
            if c:
                a, b = np.tril_indices(c)
                ui.append(self.colptr[k] + 1 + a)
                ul.append(self.colptr[k] + 1 + b)
                tk.append(p[b] * n + p[a])           # block (row p[a], column p[b])
            ptr.append(ptr[-1] + (c * (c + 1)) // 2)
        def cat(x):
            return np.concatenate(x) if x else np.zeros(0, np.int64)

        self.upd_i, self.upd_l = cat(ui).astype(np.int64), cat(ul).astype(np.int64)
        self.upd_t = np.searchsorted(key, cat(tk)).astype(np.int64)
        self.upd_ptr = np.array(ptr, np.int64)
        self._key, self._inv = key, inv
        self.nnz = int(self.colptr[-1])
        self.src_pos, self.src_transpose = self.mapping(ba, bb)

    def mapping(self, ba, bb):
        """Where the blocks S_(a, b) (a <= b) go in the factor's pattern (position, and
        whether transposed), or None when one of them is outside it (a new pattern: the
        symbolic analysis is redone)."""
        ia, ib = self._inv[ba], self._inv[bb]
        k = np.minimum(ia, ib) * self.n + np.maximum(ia, ib)
        pos = np.searchsorted(self._key, k)
        if np.any(pos >= len(self._key)) or np.any(self._key[np.minimum(pos, len(self._key) - 1)]
                                                   != k):
            return None
        return pos, ia < ib

    def rebind(self, ba, bb) -> bool:
        """Use this analysis for the blocks (ba, bb) of a changed set of observations (a
        rejection round): True when they lie in its pattern (the factor keeps explicit
        zeros where blocks left)."""
        m = self.mapping(ba, bb)
        if m is None:
            return False
        self.src_pos, self.src_transpose = m
        return True

    def factor(self, blocks):
        """The numeric factor of S given by its upper blocks (as listed at construction);
        LinAlgError when S is not positive definite."""
        L = np.zeros((self.nnz, 6, 6))
        L[self.src_pos] = np.where(self.src_transpose[:, None, None],
                                   np.swapaxes(blocks, 1, 2), blocks)
        bad = _schur.block_cholesky(self.n, self.colptr, L, self.upd_ptr, self.upd_i,
                                    self.upd_l, self.upd_t)
        if bad:
            raise np.linalg.LinAlgError("reduced camera system not positive definite")
        return L

    def inverse(self, L):
        """The blocks of S^-1 on the pattern of the factor (selected inversion), as a
        function ``(A, B) -> (k, 6, 6)`` of photo arrays (pairs in the pattern: photos
        that share a point, or a photo with itself)."""
        Z = np.empty_like(L)
        _schur.takahashi(self.n, self.colptr, L, self.upd_ptr, self.upd_i, self.upd_l,
                         self.upd_t, Z)
        inv = np.empty(self.n, np.int64)
        inv[self.order] = np.arange(self.n)
        colof = np.repeat(np.arange(self.n, dtype=np.int64), np.diff(self.colptr))
        key = colof * self.n + self.rowidx

        def blocks(A, B):
            a, b = inv[np.asarray(A)], inv[np.asarray(B)]
            lower = a >= b                     # block (row a, column b) is stored
            k = np.where(lower, b * self.n + a, a * self.n + b)
            p = np.searchsorted(key, k)
            if np.any(p >= len(key)) or np.any(key[np.minimum(p, len(key) - 1)] != k):
                raise ValueError("a block outside the pattern of the factor")
            out = Z[p]
            return np.where(lower[:, None, None], out, np.swapaxes(out, 1, 2))

        return blocks

    def solve(self, L, b):
        """(L L^T)^-1 b for b (6 n,)."""
        x = np.ascontiguousarray(b.reshape(self.n, 6)[self.order])
        _schur.block_solve(self.n, self.colptr, self.rowidx, L, x)
        out = np.empty_like(x)
        out[self.order] = x
        return out.reshape(-1)


class SchurEngine:
    """The bundle's observations, and its least squares solved by the Schur complement.

    Parameters
    ----------
    obs_photo, obs_point : ndarray of int, shape (n,)
        Photo and point of each observation.
    xy_mm : ndarray, shape (n, 2)
        Image coordinates reduced to the principal point, mm.
    f_mm, sigma_mm : ndarray, shape (n_photos,)
        Camera constant and image sigma of each photo.
    n_points : int
    """

    def __init__(self, obs_photo, obs_point, xy_mm, f_mm, sigma_mm, n_points: int):
        self.obs_photo = np.asarray(obs_photo, int)
        self.obs_point = np.asarray(obs_point, int)
        self.xy_mm = np.asarray(xy_mm, float).reshape(-1, 2)
        self.f_mm = np.asarray(f_mm, float)
        self.sigma_mm = np.asarray(sigma_mm, float)
        self.n_photos, self.n_points = len(self.f_mm), int(n_points)
        self._key = None
        self.kernel = "none"
        self.compiled = _schur is not None and os.environ.get("AEROTRI_KERNEL", "c") != "numpy"

    # -- the problem of one round ------------------------------------------------------
    def set_problem(self, active, control, centre_priors=(), centre_sigma_m=None,
                    kernel: str = "none") -> None:
        """The active observations, the control rows ``(j, role, known, sigma)``, the
        centre priors ``(photo, C)`` with their sigma (metres) and the kernel of the next
        adjustments; the structure is rebuilt only when the observations change."""
        self.kernel = kernel
        rows = np.flatnonzero(active)
        rows = rows[np.argsort(self.obs_photo[rows], kind="stable")]
        key = (len(rows), int(rows.sum()) if len(rows) else 0)
        if key != self._key or not np.array_equal(rows, self.rows):
            self._structure(rows)
            self._key = key
        ctrl = [c for c in control if AXES_OF_ROLE.get(c[1])]
        self.prior_j = np.array([c[0] for c in ctrl], int)
        self.prior_known = np.zeros((len(ctrl), 3))
        self.prior_info_sqrt = np.zeros((len(ctrl), 3))
        for k, (_, role, known, sigma) in enumerate(ctrl):
            ax = list(AXES_OF_ROLE[role])
            self.prior_known[k, ax] = np.asarray(known, float)[ax]
            self.prior_info_sqrt[k, ax] = 1.0 / np.asarray(sigma, float)[ax]
        self.centre_i = np.array([i for i, _ in centre_priors], int)
        self.centre_C = np.array([c for _, c in centre_priors], float).reshape(-1, 3)
        self.centre_w = 0.0 if centre_sigma_m is None else 1.0 / float(centre_sigma_m)

    def _structure(self, rows):
        self.rows = rows
        self.op = self.obs_photo[rows]
        self.oq = self.obs_point[rows]
        self.by_photo = _Segments(self.op, self.n_photos)      # already in photo order
        self.by_point = _Segments(self.oq, self.n_points)
        self.xy = np.ascontiguousarray(self.xy_mm[rows])
        self.f = self.f_mm[self.op]
        self.s = self.sigma_mm[self.op]
        self._op64 = self.op.astype(np.int64)
        self._oq64 = self.oq.astype(np.int64)
        self._pairs()

    def _pairs(self):
        """The pattern of the reduced camera system, once per set of observations: every
        pair (a, b) of observations of one point gives the block ``Y_a W_b^T`` of photos
        (photo_a, photo_b); the pairs sorted by block, the blocks (6 x 6) of S, the CSR
        pattern of S with the position of each block's entries in it."""
        oq, n_ph = self.oq, self.n_photos
        order = np.argsort(oq, kind="stable")
        q = oq[order]
        starts = np.flatnonzero(np.r_[True, q[1:] != q[:-1]]) if len(q) else np.zeros(0, int)
        counts = np.diff(np.r_[starts, len(q)])
        rep = np.repeat(counts, counts)                    # group size of each row of order
        ia = np.repeat(np.arange(len(q)), rep)
        base = np.repeat(np.repeat(starts, counts), rep)
        ib = base + (np.arange(len(ia)) - np.repeat(np.cumsum(rep) - rep, rep))
        pa, pb = order[ia], order[ib]
        # S is symmetric: the blocks on and above the diagonal (photo_a <= photo_b) only
        up = self.op[pa] <= self.op[pb]
        pa, pb = pa[up], pb[up]
        blk = self.op[pa].astype(np.int64) * n_ph + self.op[pb]
        srt = np.argsort(blk, kind="stable")
        self._pa, self._pb, blk = pa[srt], pb[srt], blk[srt]
        runs, self._bstart = np.unique(blk, return_index=True)
        # every photo's diagonal block, with or without observations (its U, damping)
        self._blocks = np.union1d(runs, np.arange(n_ph, dtype=np.int64) * (n_ph + 1))
        self._run_block = np.searchsorted(self._blocks, runs)
        self._pair_block = np.repeat(self._run_block, np.diff(np.r_[self._bstart, len(blk)])
                                     ).astype(np.int64)
        self._pa64, self._pb64 = self._pa.astype(np.int64), self._pb.astype(np.int64)
        ba, bb = self._blocks // n_ph, self._blocks % n_ph
        self._block_a, self._block_b = ba, bb
        self._diag_block = np.flatnonzero(ba == bb)       # in photo order
        self._off_block = np.flatnonzero(ba != bb)
        # CSR of S over the upper blocks and the mirrored lower ones (block t of the list
        # [upper, lower] at data positions perm[36 t + 6 k + l])
        nb = len(self._blocks)
        fa = np.r_[ba, bb[self._off_block]]
        fb = np.r_[bb, ba[self._off_block]]
        rows = (6 * fa[:, None, None] + np.arange(6)[None, :, None]) * np.ones((1, 1, 6), int)
        cols = (6 * fb[:, None, None] + np.arange(6)[None, None, :]) * np.ones((1, 6, 1), int)
        key = rows.reshape(-1).astype(np.int64) * (6 * n_ph) + cols.reshape(-1)
        perm = np.argsort(key, kind="stable")
        self._s_indices = (key[perm] % (6 * n_ph)).astype(np.int32)
        self._s_indptr = np.searchsorted(key[perm] // (6 * n_ph), np.arange(6 * n_ph + 1)
                                         ).astype(np.int32)
        self._s_perm = perm                     # data = blocks.reshape(-1)[perm]
        self._nb = nb
        self._chol_old = getattr(self, "_chol", None)
        self._chol = None
        self._chol_too_big = False

    def _reduction(self, W, Y):
        """sum over pairs of ``Y_a W_b^T`` per block of S, (n_blocks, 6, 6), in chunks."""
        out = np.zeros((self._nb, 6, 6))
        pa, pb, st = self._pa, self._pb, self._bstart
        n = len(pa)
        step = PAIR_CHUNK
        for c0 in range(0, n, step):
            c1 = min(n, c0 + step)
            T = Y[pa[c0:c1]] @ np.swapaxes(W[pb[c0:c1]], 1, 2)
            # the blocks starting in this chunk, and the one continuing into it
            b0 = np.searchsorted(st, c0, side="right") - 1
            b1 = np.searchsorted(st, c1, side="left")
            loc = np.r_[c0, st[b0 + 1:b1]] - c0
            out[self._run_block[b0:b1]] += np.add.reduceat(T, loc, axis=0)
        return out

    # -- residuals, cost, linear system -----------------------------------------------
    def _project(self, R, C, X):
        Ro, d = R[self.op], X[self.oq] - C[self.op]
        v = np.einsum("nji,nj->ni", Ro, d)                 # R^T (X - C)
        z = v[:, 2]
        behind = z >= 0.0          # gtsam's cheirality: the camera's depth -v_z <= 0
        zs = np.where(behind, -1.0, z)
        proj = -self.f[:, None] * v[:, :2] / zs[:, None]
        r = (proj - self.xy) / self.s[:, None]
        # gtsam's projection factor (throwCheirality false): error 2 f, zero Jacobians
        r[behind] = (2.0 * self.f[behind] / self.s[behind])[:, None]
        return r, v, zs, behind, Ro

    def _prior_residuals(self, C, X):
        rp = (X[self.prior_j] - self.prior_known) * self.prior_info_sqrt
        rc = (C[self.centre_i] - self.centre_C) * self.centre_w
        return rp, rc

    def _kernel_call(self, R, C, X, kernel, out=None):
        """The compiled evaluation: (loss, error0); with ``out`` (r, Jp, Jx, U, V, W, gc,
        gx, zeroed where accumulated) the linear system too."""
        args = (np.ascontiguousarray(R, float), np.ascontiguousarray(C, float),
                np.ascontiguousarray(X, float))
        z = np.zeros(0)
        bufs = out if out is not None else (z,) * 8
        return _schur.evaluate(len(self.op), int(out is not None), KERNEL_CODE[kernel],
                               float(KERNEL_K.get(kernel, 0.0)), self._op64, self._oq64,
                               self.xy, self.f, self.s, *args, *bufs)

    def cost(self, R, C, X, kernel: str | None = None) -> float:
        """gtsam's graph error at (R, C, X)."""
        kernel = kernel or self.kernel
        if self.compiled:
            loss, _ = self._kernel_call(R, C, X, kernel)
        else:
            r, *_ = self._project(R, C, X)
            loss = _weights(np.sqrt(np.einsum("ni,ni->n", r, r)), kernel)[1].sum()
        rp, rc = self._prior_residuals(C, X)
        return float(loss + 0.5 * (np.sum(rp * rp) + np.sum(rc * rc)))

    def linearise(self, R, C, X, kernel: str | None = None) -> _Linear:
        """The whitened (and robustly reweighted) linear system at (R, C, X)."""
        kernel = kernel or self.kernel
        if self.compiled:
            m, n_ph, n_pt = len(self.op), self.n_photos, self.n_points
            r, Jp, Jx = np.empty((m, 2)), np.empty((m, 2, 6)), np.empty((m, 2, 3))
            U, V, W = np.zeros((n_ph, 6, 6)), np.zeros((n_pt, 3, 3)), np.empty((m, 6, 3))
            gc, gx = np.zeros((n_ph, 6)), np.zeros((n_pt, 3))
            _, e_img = self._kernel_call(R, C, X, kernel, (r, Jp, Jx, U, V, W, gc, gx))
            return self._with_priors(r, Jp, Jx, U, V, W, gc, gx, C, X, e_img)
        return self._linearise_numpy(R, C, X, kernel)

    def _linearise_numpy(self, R, C, X, kernel) -> _Linear:
        r, v, z, behind, Ro = self._project(R, C, X)
        f = self.f / self.s
        Jv = np.zeros((len(r), 2, 3))
        Jv[:, 0, 0] = Jv[:, 1, 1] = -f / z
        Jv[:, 0, 2] = f * v[:, 0] / z ** 2
        Jv[:, 1, 2] = f * v[:, 1] / z ** 2
        Jv[behind] = 0.0
        Jx = Jv @ np.swapaxes(Ro, 1, 2)                   # d r / dX
        Jp = np.concatenate([Jv @ skew(v), -Jx], axis=2)  # d r / (w_p, dC)
        w, _ = _weights(np.sqrt(np.einsum("ni,ni->n", r, r)), kernel)
        if kernel != "none" and not np.all(w == 1.0):
            sw = np.sqrt(w)
            r, Jp, Jx = r * sw[:, None], Jp * sw[:, None, None], Jx * sw[:, None, None]
        U = self.by_photo.sum(np.einsum("nki,nkj->nij", Jp, Jp), presorted=True)
        gc = self.by_photo.sum(np.einsum("nki,nk->ni", Jp, r), presorted=True)
        V = self.by_point.sum(np.einsum("nki,nkj->nij", Jx, Jx))
        gx = self.by_point.sum(np.einsum("nki,nk->ni", Jx, r))
        W = np.einsum("nki,nkj->nij", Jp, Jx)
        return self._with_priors(r, Jp, Jx, U, V, W, gc, gx, C, X,
                                 0.5 * float(np.sum(r * r)))

    def _with_priors(self, r, Jp, Jx, U, V, W, gc, gx, C, X, e_img) -> _Linear:
        """The control and centre priors added to the image observations' system."""
        rp, rc = self._prior_residuals(C, X)
        info = self.prior_info_sqrt ** 2
        idx = np.arange(3)
        np.add.at(V, (self.prior_j[:, None], idx, idx), info)
        np.add.at(gx, self.prior_j, rp * self.prior_info_sqrt)
        cw = self.centre_w ** 2
        np.add.at(U, (self.centre_i[:, None], idx + 3, idx + 3), cw)
        np.add.at(gc, (self.centre_i[:, None], idx + 3), rc * self.centre_w)
        e0 = e_img + 0.5 * float(np.sum(rp * rp) + np.sum(rc * rc))
        return _Linear(r, Jp, Jx, U, V, W, gc, gx, rp, rc, e0)

    # -- the reduced camera system -----------------------------------------------------
    def _reduced(self, lin: _Linear, lam: float):
        """S (sparse or dense), the right-hand side and V^-1 of the damped system."""
        Vinv = self._inv_points(lin.V, lam)
        if self.compiled:
            Y = np.empty_like(lin.W)
            blocks = np.zeros((self._nb, 6, 6))
            _schur.reduce(len(self.op), len(self._pa64), self._nb, self._oq64, lin.W,
                          np.ascontiguousarray(Vinv), self._pa64, self._pb64,
                          self._pair_block, Y, blocks)
        else:
            Y = lin.W @ Vinv[self.oq]                       # W V^-1 per observation
            blocks = -self._reduction(lin.W, Y)             # -W V^-1 W^T by block
        blocks[self._diag_block] += lin.U + lam * np.eye(6)
        if self.compiled:
            red = np.zeros((self.n_photos, 6))
            _schur.gather(0, len(self.op), self._op64, self._oq64, Y, lin.gx, red)
        else:
            red = self.by_photo.sum((Y @ lin.gx[self.oq][:, :, None])[:, :, 0],
                                    presorted=True)
        rhs = -(lin.gc - red).reshape(-1)
        n_ph = self.n_photos
        off = self._off_block
        if self.block_cholesky_fits():
            return _Blocks(blocks), rhs, Vinv, Y
        if 6 * n_ph <= DENSE_MAX:
            return self._dense(blocks), rhs, Vinv, Y
        import scipy.sparse as sp

        full = np.concatenate([blocks.reshape(-1),
                               np.swapaxes(blocks[off], 1, 2).reshape(-1)])
        data = full[self._s_perm]
        # symmetric: the CSR arrays are those of the CSC matrix too
        S = sp.csc_matrix((data, self._s_indices, self._s_indptr), shape=(6 * n_ph,) * 2)
        return S, rhs, Vinv, Y

    def block_cholesky_fits(self) -> bool:
        """Whether the compiled block Cholesky factors the reduced camera system of the
        current observations (:meth:`set_problem`): False without the compiled kernel, or
        when its factor would need more than :data:`UPDATE_MAX` block updates (then
        SuperLU factors it, measured 1.8x slower than gtsam's whole adjustment at 20,000
        photos).  The symbolic analysis is made once per pattern and kept."""
        if not self.compiled or self._chol_too_big:
            return False
        if self._chol is None:
            old, n_ph = self._chol_old, self.n_photos
            # a rejection round keeps the symbolic analysis when its pattern holds
            if old is not None and not old.too_big and old.n == n_ph and old.rebind(
                    self._block_a, self._block_b):
                self._chol = old
            else:
                self._chol = _BlockCholesky(n_ph, self._block_a, self._block_b)
        if self._chol.too_big:
            self._chol_too_big, self._chol = True, None
            return False
        return True

    def _inv_points(self, V, lam):
        """(V + lam I)^-1 of every point, (n_pt, 3, 3); pseudo-inverses where singular (a
        point no ray determines, undamped)."""
        if self.compiled:
            Vinv = np.empty_like(V)
            if _schur.invert3(len(V), V, float(lam), Vinv) == 0:
                return Vinv
            bad = np.isnan(Vinv[:, 0, 0])
            Vinv[bad] = np.linalg.pinv(V[bad] + lam * np.eye(3))
            return Vinv
        Vd = V + lam * np.eye(3)
        try:
            return np.linalg.inv(Vd)
        except np.linalg.LinAlgError:
            return np.linalg.pinv(Vd)

    def _dense(self, blocks):
        """S as a dense matrix from its upper blocks."""
        n_ph, off = self.n_photos, self._off_block
        S = np.zeros((n_ph, 6, n_ph, 6))
        S[self._block_a, :, self._block_b, :] = blocks
        S[self._block_b[off], :, self._block_a[off], :] = np.swapaxes(blocks[off], 1, 2)
        return S.reshape(6 * n_ph, 6 * n_ph)

    def _factor(self, S):
        """A solver of S: a callable rhs -> solution, raising LinAlgError when S is not
        positive definite."""
        if isinstance(S, _Blocks):
            L = self._chol.factor(S.blocks)
            return lambda b: self._chol.solve(L, b)
        if isinstance(S, np.ndarray):
            from scipy.linalg import cho_factor, cho_solve

            c = cho_factor(S, lower=True, check_finite=False)
            return lambda b: cho_solve(c, b, check_finite=False)
        from scipy.sparse.linalg import splu

        try:
            lu = splu(S, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
        except RuntimeError as exc:          # exactly singular
            raise np.linalg.LinAlgError(str(exc)) from exc
        d = lu.U.diagonal()
        if not np.all(np.isfinite(d)) or np.any(d <= 0):
            raise np.linalg.LinAlgError("reduced camera system not positive definite")
        return lu.solve

    def solve(self, lin: _Linear, lam: float):
        """The damped step: (dpose (n_ph, 6), dX (n_pt, 3)); LinAlgError when singular."""
        S, rhs, Vinv, _ = self._reduced(lin, lam)
        dc = self._factor(S)(rhs)
        if not np.all(np.isfinite(dc)):
            raise np.linalg.LinAlgError("non-finite step")
        dc = dc.reshape(-1, 6)
        if self.compiled:
            t = np.zeros((self.n_points, 3))
            _schur.gather(1, len(self.op), self._op64, self._oq64, lin.W, dc, t)
        else:
            t = self.by_point.sum(np.einsum("nji,nj->ni", lin.W, dc[self.op]))
        dx = np.einsum("nij,nj->ni", Vinv, -lin.gx - t)
        return dc, dx

    def linear_error(self, lin: _Linear, dc, dx) -> float:
        """0.5 |b + A delta|^2 of the (undamped) linear system."""
        e = lin.r + np.einsum("nki,ni->nk", lin.Jp, dc[self.op]) \
            + np.einsum("nki,ni->nk", lin.Jx, dx[self.oq])
        ep = lin.rp + dx[self.prior_j] * self.prior_info_sqrt
        ec = lin.rc + dc[self.centre_i, 3:] * self.centre_w
        return 0.5 * float(np.sum(e * e) + np.sum(ep * ep) + np.sum(ec * ec))

    @staticmethod
    def retract(R, C, X, dc, dx):
        """gtsam's Pose3 ``Expmap`` retraction in aerotri's frames, points added."""
        w = dc[:, :3]
        R2 = R @ rotvec_to_matrix(w)
        step = np.einsum("nij,njk,nlk,nl->ni", R, _v_matrix(w), R, dc[:, 3:])
        return R2, C + step, X + dx

    # -- Levenberg-Marquardt -----------------------------------------------------------
    def adjust(self, R, C, X, *, max_iter: int = 50, rel_tol: float = 1e-8,
               abs_tol: float = 1e-12) -> EngineRun:
        """gtsam's Levenberg-Marquardt iteration (:func:`aerotri.adjust.lm.
        levenberg_marquardt`) from (R, C, X) on the problem of :meth:`set_problem`."""
        err0 = err = self.cost(R, C, X)
        lam, it = LAMBDA_INITIAL, 0
        while it < max_iter and err > 0.0:
            lin = self.linearise(R, C, X)
            new = None
            while True:
                try:
                    dc, dx = self.solve(lin, lam)
                    lin_change = lin.error0 - self.linear_error(lin, dc, dx)
                except np.linalg.LinAlgError:          # indeterminate: damp more
                    lin_change = -1.0
                if lin_change >= 0:
                    trial = self.retract(R, C, X, dc, dx)
                    trial_err = self.cost(*trial)
                    change = err - trial_err
                    if (lin_change > np.finfo(float).eps * lin.error0
                            and np.isfinite(trial_err)
                            and change / lin_change > MIN_MODEL_FIDELITY):
                        new, new_err = trial, trial_err
                        lam /= LAMBDA_FACTOR
                        break
                    if abs(change) < rel_tol * err:
                        break
                lam *= LAMBDA_FACTOR
                if lam >= LAMBDA_UPPER:
                    break
            if new is None:
                break
            it += 1
            decrease = err - new_err
            (R, C, X), err, prev = new, new_err, err
            if decrease <= abs_tol or decrease <= rel_tol * prev:
                break
        return EngineRun(R, C, X, it, err0, err)

    # -- covariances -------------------------------------------------------------------
    def _inverse_blocks(self, R, C, X, kernel, photos):
        """V^-1, W V^-1 and a function ``(A, B) -> (k, 6, 6)`` giving the blocks of the
        inverse of the undamped reduced camera system at (R, C, X) between photos A and B
        (arrays; any pair of ``photos`` that share a point): the selected inversion of the
        block Cholesky factor (compiled kernel), or a dense solve for the columns of
        ``photos``; None when neither applies (no kernel, above :data:`COV_DENSE_MAX`),
        the function None when the system is singular."""
        if not (self.compiled and not self._chol_too_big) \
                and 6 * self.n_photos > COV_DENSE_MAX:
            return None
        lin = self.linearise(R, C, X, kernel)
        S, _, Vinv, Y = self._reduced(lin, 0.0)
        if isinstance(S, _Blocks):
            try:
                L = self._chol.factor(S.blocks)
            except np.linalg.LinAlgError:
                return Vinv, Y, None
            return Vinv, Y, self._chol.inverse(L)
        S = S if isinstance(S, np.ndarray) else S.toarray()
        photos = np.asarray(photos, int)
        cols = (6 * photos[:, None] + np.arange(6)).reshape(-1)
        E = np.zeros((len(S), len(cols)))
        E[cols, np.arange(len(cols))] = 1.0
        try:
            from scipy.linalg import cho_factor, cho_solve

            c = cho_factor(S, lower=True, check_finite=False)
            Z = cho_solve(c, E, check_finite=False).reshape(self.n_photos, 6, len(photos), 6)
        except np.linalg.LinAlgError:
            return Vinv, Y, None
        col = np.full(self.n_photos, -1)
        col[photos] = np.arange(len(photos))
        return Vinv, Y, lambda A, B: Z[A, :, col[B], :]

    def point_covariances(self, R, C, X, points, kernel: str | None = None):
        """Marginal covariances of ``points`` (indices), (k, 3, 3) metres^2, from the
        undamped reduced camera system at (R, C, X): ``V_j^-1 + Y_j^T S^-1 Y_j`` with
        ``Y_j = W_j V_j^-1`` over the photos of point j; NaN when it is singular, None
        when the engine has no route for this size (the caller takes gtsam's)."""
        points = np.asarray(points, int)
        out = np.full((len(points), 3, 3), np.nan)
        if not len(points):
            return out
        pos = np.full(self.n_points, -1)
        pos[points] = np.arange(len(points))
        sel = np.flatnonzero(pos[self.oq] >= 0)
        inv = self._inverse_blocks(R, C, X, kernel, np.unique(self.op[sel]))
        if inv is None:
            return None
        Vinv, Y, blocks_of = inv
        if blocks_of is None:
            return out
        # pairs of observations of one wanted point: Y_a^T (S^-1)_ab Y_b
        order = sel[np.argsort(self.oq[sel], kind="stable")]
        q = self.oq[order]
        starts = np.flatnonzero(np.r_[True, q[1:] != q[:-1]]) if len(q) else \
            np.zeros(0, int)
        counts = np.diff(np.r_[starts, len(q)])
        grp = np.repeat(np.arange(len(starts)), counts)
        first = np.repeat(starts, counts)
        # every (a, b) within a group: index arithmetic over the group sizes
        rep = counts[grp]
        ia = np.repeat(np.arange(len(q)), rep)
        ib = first[ia] + (np.arange(len(ia)) - np.repeat(np.cumsum(rep) - rep, rep))
        oa, ob = order[ia], order[ib]
        blk = blocks_of(self.op[oa], self.op[ob])            # (pairs, 6, 6)
        terms = (np.swapaxes(Y[oa], 1, 2) @ blk) @ Y[ob]
        out = np.array(Vinv[points], copy=True)
        np.add.at(out, pos[q[ia]], terms)
        if not np.all(np.isfinite(out)):
            return np.full((len(points), 3, 3), np.nan)
        return out

    def photo_covariances(self, R, C, X, kernel: str | None = None):
        """Marginal covariances of every photo's (w_p, dC), (n_ph, 6, 6) (NaN when
        singular), None when the engine has no route for this size."""
        n = self.n_photos
        inv = self._inverse_blocks(R, C, X, kernel, np.arange(n))
        if inv is None:
            return None
        if inv[2] is None:
            return np.full((n, 6, 6), np.nan)
        d = np.arange(n)
        return np.array(inv[2](d, d))

    # -- exact redundancy numbers (small problems) -------------------------------------
    def exact_redundancy(self, R, C, X, points, kernel: str | None = None):
        """Exact redundancy numbers ``1 - diag(A N^-1 A^T)`` of the active rows (m, 2)
        and ``1 - N^-1_aa / sigma_a^2`` of the control coordinates (k, 3) from the dense
        normal equations over the photos and ``points``; None when N is singular."""
        lin = self.linearise(R, C, X, kernel)
        n_ph, m = self.n_photos, len(self.rows)
        col = np.full(self.n_points, -1)
        col[points] = 6 * n_ph + 3 * np.arange(len(points))
        A = np.zeros((m, 2, 6 * n_ph + 3 * len(points)))
        ar = np.arange(m)
        for k in range(6):
            A[ar, :, 6 * self.op + k] = lin.Jp[:, :, k]
        for k in range(3):
            A[ar, :, col[self.oq] + k] = lin.Jx[:, :, k]
        A = A.reshape(2 * m, -1)
        N = A.T @ A
        d = np.arange(3)
        pc = col[self.prior_j]
        N[(pc[:, None] + d), (pc[:, None] + d)] += self.prior_info_sqrt ** 2
        cc = 6 * self.centre_i[:, None] + 3 + d
        N[cc, cc] += self.centre_w ** 2
        try:
            L = np.linalg.cholesky(N)
        except np.linalg.LinAlgError:
            return None
        B = np.linalg.solve(L, A.T)
        r_rows = (1.0 - np.einsum("cm,cm->m", B, B)).reshape(m, 2)
        Ninv_diag = np.einsum("ci,ci->i", *(2 * [np.linalg.inv(L)]))
        r_pts = 1.0 - Ninv_diag[pc[:, None] + d] * self.prior_info_sqrt ** 2
        return r_rows, r_pts


def photo_sigmas_from_tangent(R, cov, step_rad: float = 1e-6):
    """Sigmas (n, 6) of X, Y, Z (m) and omega, phi, kappa (rad) from covariances of the
    engine's photo tangent (w_p, dC) (n, 6, 6): the angles through a central-difference
    Jacobian of ``opk(R Exp(w_p))``; NaN where not finite."""
    from aerotri.geometry.rotations import matrix_to_opk, wrap_angle

    n = len(R)
    J = np.zeros((n, 6, 6))
    J[:, :3, 3:] = np.eye(3)
    for a in range(3):
        w = np.zeros(3)
        w[a] = step_rad
        diff = wrap_angle(matrix_to_opk(R @ rotvec_to_matrix(w))
                          - matrix_to_opk(R @ rotvec_to_matrix(-w)))
        J[:, 3:, a] = np.asarray(diff).reshape(n, 3) / (2 * step_rad)
    S = J @ cov @ np.swapaxes(J, 1, 2)
    out = np.sqrt(np.clip(np.diagonal(S, axis1=1, axis2=2), 0.0, None))
    out[~np.isfinite(S).all(axis=(1, 2))] = np.nan
    return out
