"""Options of a block adjustment: :class:`AdjustOptions`, built once, validated once.

Every entry point that adjusts (``aerotri block``, :func:`aerotri.adjust_block`, the
bundle and independent-model functions, batch, Monte Carlo, Table 4) takes one
``AdjustOptions``; the defaults below are the only ones, the CLI reads its choices and
defaults from here, and a report's provenance is :meth:`AdjustOptions.as_dict`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from aerotri.adjust.robust import ROBUST_KERNELS
from aerotri.adjust.selfcal import AUTO_CALIBRATE, SelfCalOptions

METHODS = ("bundle", "independent-models")
"""Block adjustment: the bundle (collinearity of every image ray) or independent models
(a 7-parameter similarity per model)."""

DEFAULT_ROBUST = {"bundle": "huber", "independent-models": "none"}
"""Default robust kernel by method: the bundle's first round under Huber, then data
snooping (measured best, docs/reliability.md); independent models without (a kernel would
need one factor per point and drop the joint model covariances)."""

COVARIANCES = ("check", "all", "none")
"""Points whose marginal covariances give predicted sigmas: the check points, all points,
none."""

MODEL_COVARIANCES = ("intersection", "propagated")
"""Independent models: per-point intersection covariances, or each model's joint covariance
propagated through its relative orientation."""

GNSS_MODES = ("auto", "none", "shift", "shift-drift")
"""Per-strip corrections of the gnss.csv antenna positions (bundle); ``auto``:
:func:`aerotri.adjust.gnss_mode.resolve_gnss_mode`."""

ROBUST_ROUNDS = ("first", "all")

DATUMS = ("auto", "control", "centres", "free", "free-centres")
FREE_DATUMS = ("free", "free-centres")
"""Datums by inner constraints: over every point, over the projection centres."""
"""Datum of a bundle adjustment: ``control`` (control-point priors), ``centres``
(projection-centre priors from exterior.csv, ``centre_sigma_m``, or GNSS antenna
positions), ``free`` (inner constraints, the minimum-norm solution over all points: the
7-parameter gauge of a similarity), ``free-centres`` (inner constraints over the photo
centres); ``auto``: :func:`aerotri.adjust.datum.choose_datum` (control when the block has
control, else centres when it has centre priors or GNSS, else free)."""

ENGINES = ("auto", "gtsam", "schur")
"""The bundle's solver: ``gtsam`` (the factor graph and gtsam's Levenberg-Marquardt, the
reference), ``schur`` (:mod:`aerotri.adjust.engine`: points eliminated in closed form, the
reduced camera system factored; refused with a note, gtsam running instead, for GNSS/IMU and
self-calibration), ``auto`` (``schur`` where it models the problem, else gtsam)."""

REJECT_THRESHOLD = 4.0
"""Observations whose normalised residual |w| exceeds this are rejected, one per point and
photo per round."""


@dataclass(frozen=True)
class AdjustOptions:
    """Options of a block adjustment.

    Attributes
    ----------
    method : {"bundle", "independent-models"}
    robust : {"none", "huber", "cauchy"} or None
        Robust kernel of the first round before data snooping; None: the method's default
        (:data:`DEFAULT_ROBUST`, :attr:`robust_kernel` resolves it).
    reject_threshold : float or None
        Normalised-residual threshold of the adjust-test-reject loop; None (or 0 given):
        no rejection.
    covariance : {"check", "all", "none"} or sequence of point ids
        Points whose sigmas are computed.
    model_covariance : {"intersection", "propagated"}
        Independent models only.
    centre_sigma_m : float or None
        Sigma of projection-centre priors from exterior.csv, metres (None: no such priors).
    gnss : {"auto", "none", "shift", "shift-drift"} or None
        Per-strip corrections of gnss.csv positions (bundle; ignored without gnss.csv);
        None: GNSS/IMU not used at all.
    calibrate : SelfCalOptions or None
        Self-calibration of the bundle (None, or spec ``none``: the plain bundle); default
        ``auto`` (:data:`aerotri.adjust.selfcal.AUTO_CALIBRATE`): the cameras the block
        marks uncalibrated are self-calibrated, a block of calibrated cameras gets the
        plain bundle (:func:`aerotri.adjust.selfcal.resolve_calibration`).
    crs : str or None
        Overrides the block's ground CRS.
    max_iter : int
        Levenberg-Marquardt iterations per adjustment.
    max_reject_rounds : int
        Rounds of the adjust-test-reject loop.
    robust_rounds : {"first", "all"}
        Rounds under the robust kernel.
    datum : {"auto", "control", "centres", "free", "free-centres"}
        How the datum is fixed (:data:`DATUMS`); a free network's covariances are those of
        its minimum-trace datum (over the points, or over the photo centres).
    engine : {"auto", "gtsam", "schur"}
        The bundle's solver (:data:`ENGINES`; independent models always use gtsam).
    """

    method: str = "bundle"
    robust: str | None = None
    reject_threshold: float | None = REJECT_THRESHOLD
    covariance: object = "check"
    model_covariance: str = "intersection"
    centre_sigma_m: float | None = None
    gnss: str | None = "auto"
    calibrate: SelfCalOptions | None = AUTO_CALIBRATE
    crs: str | None = None
    max_iter: int = 50
    max_reject_rounds: int = 10
    robust_rounds: str = "first"
    datum: str = "auto"
    engine: str = "auto"

    def __post_init__(self):
        for name, valid in (("method", METHODS), ("model_covariance", MODEL_COVARIANCES),
                            ("robust_rounds", ROBUST_ROUNDS), ("datum", DATUMS),
                            ("engine", ENGINES)):
            _check_choice(name, getattr(self, name), valid)
        if self.robust is not None:
            _check_choice("robust", self.robust, ROBUST_KERNELS)
        if self.gnss is not None:
            _check_choice("gnss", self.gnss, GNSS_MODES)
        if isinstance(self.covariance, str):
            _check_choice("covariance", self.covariance, COVARIANCES)
        elif self.covariance is not None:
            object.__setattr__(self, "covariance", tuple(str(p) for p in self.covariance))
        t = self.reject_threshold
        if t is not None:
            if not (math.isfinite(t) and t >= 0):
                raise ValueError(f"reject_threshold must be >= 0 (0: no rejection), got {t}")
            if t == 0:
                object.__setattr__(self, "reject_threshold", None)
        if self.centre_sigma_m is not None and not (math.isfinite(self.centre_sigma_m)
                                                    and self.centre_sigma_m > 0):
            raise ValueError(f"centre_sigma_m must be > 0 m, got {self.centre_sigma_m}")
        if self.max_iter < 1 or self.max_reject_rounds < 0:
            raise ValueError("max_iter must be >= 1 and max_reject_rounds >= 0")
        cal = self.calibrate
        if cal is not None and cal.spec.strip().lower() in ("", "none"):
            object.__setattr__(self, "calibrate", None)
        if self.datum in FREE_DATUMS and self.method != "bundle":
            raise ValueError(f"datum {self.datum} (a free network) needs the bundle method")
        if self.calibrate is not None and not self.calibrate.auto and self.method != "bundle":
            raise ValueError("self-calibration (--calibrate) needs the bundle method")

    @property
    def robust_kernel(self) -> str:
        """The robust kernel in use: :attr:`robust`, or the method's default."""
        return self.robust if self.robust is not None else DEFAULT_ROBUST[self.method]

    @classmethod
    def of(cls, options: AdjustOptions | None = None, **changes) -> AdjustOptions:
        """``options`` (default ``AdjustOptions()``) with ``changes`` to its fields: the one
        way every entry point turns its ``options`` and keyword changes into options
        (an unknown name is a TypeError naming the valid ones)."""
        bad = sorted(set(changes) - {f.name for f in fields(cls)})
        if bad:
            raise TypeError(f"unknown adjustment option(s) {', '.join(bad)}; valid: "
                            + ", ".join(f.name for f in fields(cls)))
        base = options if options is not None else cls()
        return replace(base, **changes) if changes else base

    def as_dict(self) -> dict:
        """Every option as JSON-ready values (the provenance of a report): the robust kernel
        resolved, the self-calibration as its fields (None without one)."""
        d = asdict(self)
        d["robust"] = self.robust_kernel
        if self.calibrate is not None:
            c = self.calibrate
            d["calibrate"] = {"spec": c.spec, "prior_mm": c.prior_mm, "select": c.select.value,
                              "per": c.per.value, "t_min": c.t_min, "corr_max": c.corr_max}
            if c.cameras is not None:
                d["calibrate"]["cameras"] = list(c.cameras)
        if isinstance(self.covariance, tuple):
            d["covariance"] = list(self.covariance)
        return d


def _check_choice(name: str, value, valid) -> None:
    if value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
