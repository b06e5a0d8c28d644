"""What an adjustment returns, and the checks both methods share (datum, connectivity)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aerotri.adjust.datum import check_control_geometry, line_spread
from aerotri.adjust.gnss import GnssCorrections
from aerotri.diagnostics import Diagnostic, as_records
from aerotri.errors import DegenerateGeometryError
from aerotri.network import Network


@dataclass(frozen=True)
class Rejection:
    """One observation removed by the adjust-then-reject loop.

    ``photo`` is the photo of an image observation (bundle) or the model ``strip:index``
    (independent models); ``w`` its normalised residual when it was removed.
    """

    photo: str
    point: str
    w: float
    round: int


@dataclass(frozen=True, eq=False)
class ControlTest:
    """The test of one control point's known coordinates (they are observations too).

    Attributes
    ----------
    point : str
    role : str
        Its role in the input (``control``, ``horizontal``, ``vertical``).
    residual_m : ndarray, shape (3,)
        Adjusted minus known X, Y, Z, metres (NaN where the role ignores the coordinate).
    w : ndarray, shape (3,)
        Normalised residual of each coordinate (Pope's tau with the estimated sigma0) as
        the last test that saw it (at its rejection for rejected coordinates).
    redundancy : ndarray, shape (3,)
        Redundancy numbers of the coordinates (same test).
    suspect : bool
        A coordinate failed the test (rejected, or above the threshold at the end).
    rejected : str
        Coordinates taken out of the adjustment: ``""``, ``"XY"``, ``"Z"`` or ``"XYZ"``;
        the point stays in the adjustment as a tie point on its rays.
    kept : bool
        The point is in the adjusted network (a rejected control point on fewer than two
        rays is not).
    """

    point: str
    role: str
    residual_m: np.ndarray
    w: np.ndarray
    redundancy: np.ndarray
    suspect: bool = False
    rejected: str = ""
    kept: bool = True

    def __repr__(self) -> str:
        return (f"ControlTest({self.point}, {self.role}, max w {np.nanmax(self.w):.1f}"
                f"{', rejected ' + self.rejected if self.rejected else ''}"
                f"{', SUSPECT' if self.suspect else ''})")

    def as_dict(self) -> dict:
        def f(a):
            return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, float)]

        return {"point": self.point, "role": self.role, "residual_m": f(self.residual_m),
                "w": f(self.w), "redundancy": f(self.redundancy),
                "suspect": bool(self.suspect), "rejected": self.rejected,
                "kept": bool(self.kept)}


@dataclass(frozen=True, eq=False)
class AdjustmentResult:
    """Result of a gtsam adjustment.

    Attributes
    ----------
    method : str
        ``"bundle"`` or ``"independent-models"``.
    network : Network
        Adjusted photos (rotation, projection centre) and points in the ground frame.
    iterations : int
        Levenberg-Marquardt iterations of the last adjustment (all rounds in
        ``iterations_total``).
    initial_error, final_error : float
        gtsam graph error (0.5 sum of squared whitened, robustified residuals) before and
        after the last adjustment.
    sigma0 : float
        A-posteriori standard deviation of unit weight, ``sqrt(chi2 / redundancy)`` with the
        plain (non-robust) squared whitened residuals of the observations kept.
    redundancy : int
        Number of observation components minus number of unknowns.
    n_observations : int
        Observations in the last adjustment (image points or model points).
    converged : bool
    robust : str
    rejected : tuple of Rejection
    predicted_ids : tuple of str
        Points whose marginal covariance was computed.
    predicted_sigma_m : ndarray, shape (k, 3)
        A-priori predicted sigma_X, sigma_Y, sigma_Z (metres) of those points, from the
        marginal covariances (multiply by sigma0 for a-posteriori values).
    residuals : ndarray, shape (n, d)
        Residuals of the observations (image mm for the bundle, model units for
        independent models), NaN for rejected ones.
    residual_photo, residual_point : tuple of str, shape (n,)
        Which photo (or model) and point each residual row belongs to.
    redundancy_numbers : ndarray, shape (n,)
        Local redundancy r_i of each residual row (0..1; the sum over the components of
        the row), NaN for rejected rows or where not computed.
    w : ndarray, shape (n,)
        Normalised residual of each row as the last test saw it (Baarda's w, or Pope's tau
        with the estimated sigma0), NaN for rejected rows or where not computed.
    photo_sigma : ndarray, shape (n_photos, 6)
        A-priori marginal sigmas of every photo of ``network`` (X, Y, Z in metres; omega,
        phi, kappa in radians; multiply by sigma0 for a-posteriori values), NaN where not
        computed.
    control_tests : tuple of ControlTest
        The test of every control point's coordinates (both methods).
    sigma0_test : float
        The robust estimate of sigma0 the last test used (NaN where not computed).
    iterations_total : int
        Levenberg-Marquardt iterations of every round (and of the least-squares start).
    warnings : tuple of aerotri.diagnostics.Diagnostic
    elapsed_s : float
    gnss : aerotri.adjust.gnss.GnssCorrections or None
        The GNSS/IMU corrections (shift, drift, boresight with sigmas and correlations)
        when the bundle used ``block.navigation``.
    calibration : tuple of aerotri.adjust.selfcal.CameraCalibration
        The additional parameters of a self-calibrating bundle, per camera (empty
        without).
    """

    method: str
    network: Network
    iterations: int
    initial_error: float
    final_error: float
    sigma0: float
    redundancy: int
    n_observations: int
    converged: bool
    robust: str = "none"
    rejected: tuple[Rejection, ...] = ()
    predicted_ids: tuple[str, ...] = ()
    predicted_sigma_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    residuals: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    residual_photo: tuple[str, ...] = ()
    residual_point: tuple[str, ...] = ()
    redundancy_numbers: np.ndarray = field(default_factory=lambda: np.zeros(0))
    w: np.ndarray = field(default_factory=lambda: np.zeros(0))
    photo_sigma: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    control_tests: tuple[ControlTest, ...] = ()
    sigma0_test: float = float("nan")
    iterations_total: int = 0
    warnings: tuple[Diagnostic, ...] = ()
    elapsed_s: float = 0.0
    gnss: GnssCorrections | None = None
    calibration: tuple = ()

    def __repr__(self) -> str:
        return (f"AdjustmentResult({self.method}, {len(self.network.photo_ids)} photos, "
                f"{len(self.network.point_ids)} points, sigma0 {self.sigma0:.3f}, "
                f"redundancy {self.redundancy}, {len(self.rejected)} rejected, "
                f"{'converged' if self.converged else 'NOT converged'})")

    def summary(self) -> dict:
        """The ``adjustment`` section of the JSON output."""
        return {
            "method": self.method,
            "iterations": int(self.iterations),
            "iterations_total": int(self.iterations_total or self.iterations),
            "initial_error": float(self.initial_error),
            "final_error": float(self.final_error),
            "sigma0": float(self.sigma0),
            "redundancy": int(self.redundancy),
            "observations": int(self.n_observations),
            "converged": bool(self.converged),
            "robust": self.robust,
            "rejected": [{"photo": r.photo, "point": r.point, "w": float(r.w), "round": r.round}
                         for r in self.rejected],
            "rejected_by_photo": _count(r.photo for r in self.rejected),
            "rejected_by_point": _count(r.point for r in self.rejected),
            "sigma0_test": float(self.sigma0_test),
            "control_suspects": [t.as_dict() for t in self.control_tests if t.suspect],
            "warnings": as_records(self.warnings),
            "elapsed_s": float(self.elapsed_s),
        }

    def predicted(self) -> dict:
        """The ``predicted`` section: a-priori sigmas of the points asked for, metres."""
        s = np.asarray(self.predicted_sigma_m, float).reshape(-1, 3)
        out = {"note": "a-priori marginal sigmas (metres); multiply by sigma0 for a-posteriori",
               "points": [{"point": p, "sigma_X": float(a), "sigma_Y": float(b),
                           "sigma_Z": float(c)} for p, (a, b, c) in zip(self.predicted_ids, s)]}
        if len(s):
            rms = np.sqrt(np.nanmean(s ** 2, axis=0))
            out.update(sigma_X=float(rms[0]), sigma_Y=float(rms[1]), sigma_Z=float(rms[2]))
        return out


def _count(items) -> dict:
    out: dict = {}
    for k in items:
        out[k] = out.get(k, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))


def components(n_photos: int, obs_photo, obs_point, n_points: int):
    """Connected components of photos linked by common points.

    Returns
    -------
    labels : ndarray of int, shape (n_photos,)
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    obs_photo = np.asarray(obs_photo, int)
    obs_point = np.asarray(obs_point, int) + n_photos
    n = n_photos + n_points
    A = coo_matrix((np.ones(len(obs_photo)), (obs_photo, obs_point)), shape=(n, n))
    _, labels = connected_components(A, directed=False)
    return labels[:n_photos]


def check_datum(photo_ids, photo_strip, obs_photo, obs_point, point_ids, control_rows,
                centre_prior_photos=(), point_xyz_m=None, centre_xyz_m=(),
                attitude_priors: bool = False):
    """Raise :class:`DegenerateGeometryError` naming the strips of a part of the block
    that control does not fix.

    Each connected part needs at least two points known in plan and three in height
    (control priors), unless projection-centre priors fix it (three photos).  With
    ``point_xyz_m`` the geometry of the control is checked too
    (:func:`aerotri.adjust.datum.check_control_geometry`).

    Parameters
    ----------
    photo_ids : sequence of str, shape (n,)
    photo_strip : sequence of str, shape (n,)
        Strip id of each photo.
    obs_photo, obs_point : ndarray of int
        Photo and point index of each observation.
    point_ids : sequence of str
    control_rows : list of (j, role, known, sigma) (see :func:`noise.control_rows`)
    centre_prior_photos : sequence of int
        Photos with a projection-centre prior.
    point_xyz_m : ndarray, shape (len(point_ids), 3), optional
        Initial coordinates of the points (the block extent of the geometry checks).
    centre_xyz_m : array_like, shape (k, 3)
        The projection-centre priors' positions.
    attitude_priors : bool
        Photo attitudes are observed (IMU).

    Returns
    -------
    warnings : list of Diagnostic
        Where the control geometry is weak.
    """
    labels = components(len(photo_ids), obs_photo, obs_point, len(point_ids))
    # component of each point: that of any photo it is seen on
    pt_label = np.full(len(point_ids), -1)
    pt_label[np.asarray(obs_point, int)] = labels[np.asarray(obs_photo, int)]
    n_comp = labels.max() + 1 if len(labels) else 0
    plan = np.zeros(n_comp, int)
    height = np.zeros(n_comp, int)
    for j, role, _, _ in control_rows:
        c = pt_label[j]
        if c < 0:
            continue
        plan[c] += role in ("control", "horizontal")
        height[c] += role in ("control", "vertical")
    centres = np.bincount(labels[list(centre_prior_photos)], minlength=n_comp) \
        if len(centre_prior_photos) else np.zeros(n_comp, int)
    strips_all = list(dict.fromkeys(photo_strip))
    for c in range(n_comp):
        if (plan[c] >= 2 and height[c] >= 3) or centres[c] >= 3:
            continue
        strips = list(dict.fromkeys(s for s, lab in zip(photo_strip, labels) if lab == c))
        others = [s for s in strips_all if s not in strips]
        what = (f"{plan[c]} point(s) known in plan and {height[c]} in height; at least 2 and 3 "
                "are needed")
        if others:
            raise DegenerateGeometryError(
                f"strip {', '.join(strips)} has no tie point with the other strips "
                f"({', '.join(others)}) and not enough control of its own ({what}); "
                "measure tie points between the strips or add control",
                code="datum.strip_untied", strips=strips,
                figures={"plan_points": int(plan[c]), "height_points": int(height[c])})
        raise DegenerateGeometryError(
            f"strip {', '.join(strips)}: not enough control to fix the datum ({what}); "
            "add control points", code="datum.too_few_control", strips=strips,
            figures={"plan_points": int(plan[c]), "height_points": int(height[c])})
    if point_xyz_m is None:
        return []
    # one strip is judged against its own width (a strip is ten times longer than wide)
    width = (line_spread(np.asarray(point_xyz_m, float)[:, :2])[0]
             if len(strips_all) == 1 and len(point_ids) >= 3 else None)
    return check_control_geometry(point_ids, control_rows, point_xyz_m, centre_xyz_m,
                                  attitude_priors, width_m=width)
