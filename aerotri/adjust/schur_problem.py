"""The bundle of :mod:`aerotri.adjust.bundle` solved by the Schur engine.

:class:`SchurBundleProblem` is the bundle's :class:`aerotri.adjust.loop.Problem` with the
same observations, rounds, rejections and tests as the gtsam one; only the solver differs
(:class:`aerotri.adjust.engine.SchurEngine`: no factor graph, no gtsam Values).  Its
covariances (the check points' sigmas, the photos' sigmas, the redundancy numbers of the
control coordinates) come from the engine's reduced camera system at the solution.
"""

from __future__ import annotations

import numpy as np

from aerotri.adjust import noise
from aerotri.adjust.bundle import (
    EXACT_MAX_UNKNOWNS,
    REL_ERROR_TOL,
    _build_graph,
    _BundleProblem,
    _values,
)
from aerotri.adjust.covariance import JOINT_MAX
from aerotri.adjust.engine import SchurEngine, photo_sigmas_from_tangent
from aerotri.adjust.loop import Solve


class SchurBundleProblem(_BundleProblem):
    """The bundle problem adjusted by :class:`aerotri.adjust.engine.SchurEngine`."""

    def __init__(self, prob, cpriors, centre_sigma_m, max_iter, warnings, robust_rounds="all",
                 gnss=None, cal=None, gauge=()):
        if gnss is not None or cal or gauge:
            raise ValueError("the Schur engine models neither GNSS/IMU, self-calibration "
                             "nor a free network's working datum")
        super().__init__(prob, cpriors, centre_sigma_m, max_iter, warnings, robust_rounds)
        self.engine = SchurEngine(prob.obs_photo, prob.obs_point, prob.xy_mm, prob.photo_f,
                                  prob.photo_sigma, len(prob.point_ids))
        self.kernel = "none"

    def factors_fast(self) -> bool:
        """Whether the engine's compiled block Cholesky takes this block (``auto`` hands
        it to gtsam otherwise: :meth:`SchurEngine.block_cholesky_fits`)."""
        self._set(self.kernel)
        return self.engine.block_cholesky_fits()

    def _start_values(self):
        return None                   # no gtsam Values: the engine holds R, C, X

    def _set(self, kernel: str) -> None:
        self.kernel = kernel
        self.engine.set_problem(self.active, self.prob.control, self.cpriors,
                                self.centre_sigma_m, kernel)

    def optimise(self, kernel: str, max_iter: int | None = None) -> Solve:
        self._set(kernel)
        self._hat = None
        self._jacobians = None
        run = self.engine.adjust(self.R, self.C, self.X,
                                 max_iter=self._round_max_iter(kernel, max_iter),
                                 rel_tol=REL_ERROR_TOL, abs_tol=1e-12)
        # points no longer in the adjustment keep their last values (as gtsam's unpack)
        X = np.array(self.X, float, copy=True)
        X[self.alive] = run.X[self.alive]
        self.R, self.C, self.X = run.R, run.C, X
        return Solve(run.iterations, run.initial_error, run.final_error)

    def _exact(self):
        """Exact redundancy numbers of the active rows and of the control coordinates from
        the dense normal equations (None above :data:`EXACT_MAX_UNKNOWNS` unknowns)."""
        if self._hat is not None:
            return self._hat if self._hat != () else None
        self._hat = ()
        n_ph, alive = len(self.prob.photo_ids), np.flatnonzero(self.alive)
        if 6 * n_ph + 3 * len(alive) > EXACT_MAX_UNKNOWNS:
            return None
        out = self.engine.exact_redundancy(self.R, self.C, self.X, alive)
        if out is None:
            return None
        r_rows, r_pts = out
        eng = self.engine
        r_obs = np.full((len(self.prob.rows), 2), np.nan)
        r_obs[eng.rows] = r_rows
        r_pri = np.full((self.n_unknowns, 3), np.nan)
        for k, (j, role, _, _) in enumerate(self.prob.control):
            ax = list(noise.AXES_OF_ROLE[role])
            r_pri[j, ax] = r_pts[k, ax]
        self._hat = (r_obs, r_pri)
        return self._hat

    def exact_prior_redundancy(self):
        e = self._exact()
        if e is not None:
            return e[1]
        ctrl = self.prob.control
        if not ctrl or len(ctrl) > JOINT_MAX:
            return None
        cov = self.engine.point_covariances(self.R, self.C, self.X, [j for j, *_ in ctrl])
        if cov is None:                     # no engine route at this size: gtsam's
            self._gtsam_graph()
            return super().exact_prior_redundancy()
        if not np.all(np.isfinite(cov)):
            return None
        r = np.full((self.n_unknowns, 3), np.nan)
        for (j, role, _, sigma), c in zip(ctrl, cov):
            ax = list(noise.AXES_OF_ROLE[role])
            r[j, ax] = 1.0 - np.diagonal(c)[ax] / sigma[ax] ** 2
        return r

    def point_sigmas(self, idx):
        idx = list(idx)
        self._set(self.kernel)
        cov = self.engine.point_covariances(self.R, self.C, self.X, idx)
        if cov is None:                     # too large for the dense inverse: gtsam's route
            self._gtsam_graph()
            return super().point_sigmas(idx)
        if not np.all(np.isfinite(cov)):
            return np.full((len(idx), 3), np.nan), cov
        return np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None)), cov

    def photo_sigmas(self) -> np.ndarray:
        self._set(self.kernel)
        cov = self.engine.photo_covariances(self.R, self.C, self.X)
        if cov is None:
            self._gtsam_graph()
            return super().photo_sigmas()
        return photo_sigmas_from_tangent(self.R, cov)

    def _gtsam_graph(self) -> None:
        """The gtsam graph and Values at the engine's solution (for gtsam's covariance
        routes on systems too large for the engine's dense inverse)."""
        self.graph = _build_graph(self.prob, self.active, self.kernel, self.cpriors,
                                  self.centre_sigma_m)
        self.values = _values(self.R, self.C, self.X, self.alive)
        self._ordering = None
        self._ordering_alive = -1

    def ordering(self):
        return None if self.graph is None else super().ordering()
