"""Additional-parameter models of self-calibration: Brown's physical model and Ebner's 12
orthogonal parameters, as pure batched functions, and the ``--calibrate`` spec parser.

Both models give the *displacement* of an image point by the systematic errors, the same
direction as :mod:`aerotri.camera.distortion`: ``x_measured = x_ideal + dxy(x_ideal)``, with
``x`` photo coordinates reduced to the principal point, mm.  A bundle adds
:func:`corrections` to the projected point (or subtracts them from the measurement, to
first order the same) and takes :func:`jacobian` as the derivative of the observation with
respect to the parameters.  Both models are linear in their parameters; the Jacobian does
not depend on ``params`` (the argument is kept so that a non-linear model fits the same
signature).

Brown (normalised with r0; ``u = x / r0``, ``v = y / r0``, ``rho^2 = u^2 + v^2``, f the
principal distance)::

    dx = dx0 + x dc / f + x (k1 rho^2 + k2 rho^4 + k3 rho^6)
         + r0 [p1 (rho^2 + 2 u^2) + 2 p2 u v] + b1 x + b2 y
    dy = dy0 + y dc / f + y (k1 rho^2 + k2 rho^4 + k3 rho^6)
         + r0 [2 p1 u v + p2 (rho^2 + 2 v^2)]

``dc``, ``dx0``, ``dy0`` in mm (a principal distance longer by ``dc`` images a point at
``x (1 + dc / f)``; a principal point at ``x0 + dx0`` shifts every reduced coordinate by
``dx0``); k, p as :class:`aerotri.camera.LensDistortion`; b1 (affinity, scale of x against
y) and b2 (shear, non-orthogonality) dimensionless, both on x only (the y scale is the
principal distance's).

Ebner (grid spacing b of the standard 3 x 3 positions, ``s = x / b``, ``t = y / b``,
``q(s) = s^2 - 2/3``, every parameter in mm: the size of its term at one grid spacing)::

    dx =  e1 s + e2 t - 2 e3 q(s) + e4 s t + e5 q(t) + e7 s q(t) + e9 t q(s)
          + e11 q(s) q(t)
    dy = -e1 t + e2 s + e3 s t - 2 e4 q(t) + e6 q(s) + e8 t q(s) + e10 s q(t)
          + e12 q(s) q(t)

This is Ebner's (1976) set with the coordinates divided by b (the classical coefficient of
a term of degree d is ``e / b^d``); its 12 columns are orthogonal over the nine positions
``(s, t) in {-1, 0, 1}^2``.

``bal`` (BAL's and Snavely's camera, per camera f, k1, k2): Brown's ``dc``, ``k1``, ``k2``
with the normalisation radius ``r0 = f``, in BAL's own form (``APModel.at_projection``):
the radial terms distort the projected point in normalised image coordinates,
``x_measured = (f + dc) p (1 + k1 |p|^2 + k2 |p|^4)``, ``p = (X/Z, Y/Z)`` the ray, and the
residual is that of the measured coordinates, as Bundle Adjustment in the Large and Ceres
pose it: the estimated f, k1, k2 are BAL's, and the cost is Ceres'.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from aerotri.errors import AerotriError


class CalibrationSpecError(AerotriError, ValueError):
    """A ``--calibrate`` text that names an unknown model or parameter (lists the valid)."""

    code = "selfcal.spec_invalid"


class APFamily(enum.Enum):
    """The additional-parameter models."""

    BROWN = "brown"
    EBNER = "ebner"


PROJECTION_PARAMS = ("dc", "k1", "k2", "k3")
"""Brown's parameters that BAL's form (``APModel.at_projection``) can take."""
BROWN_PARAMS = ("dc", "dx0", "dy0", "k1", "k2", "k3", "p1", "p2", "b1", "b2")
EBNER_PARAMS = tuple(f"e{i}" for i in range(1, 13))
PARAMS = {APFamily.BROWN: BROWN_PARAMS, APFamily.EBNER: EBNER_PARAMS}
UNITS = {"dc": "mm", "dx0": "mm", "dy0": "mm", "k1": "1", "k2": "1", "k3": "1", "p1": "1",
         "p2": "1", "b1": "1", "b2": "1", **{n: "mm" for n in EBNER_PARAMS}}
"""Unit of every parameter ("1": dimensionless)."""


@dataclass(frozen=True)
class APModel:
    """A selection of additional parameters of one family.

    Attributes
    ----------
    family : APFamily
    names : tuple of str
        Selected parameters, in the family's order; ``params`` and the Jacobian's columns
        follow it.
    f_mm : float
        Principal distance (Brown's dc), mm.
    r0_mm : float
        Normalisation radius (Brown), mm.
    b_mm : float
        Grid spacing of the standard positions (Ebner), mm: about a third of the frame
        (the base in the image at 60 % overlap, 92 mm for a 23 cm frame, 72 mm for 18 cm).
    at_projection : bool
        BAL's form (``--calibrate bal``; Brown's dc and radial k only): the radial terms
        distort the *projected* point in normalised coordinates, ``x = (f + dc) p (1 + k1
        |p|^2 + k2 |p|^4 + k3 |p|^6)`` with ``p`` the ray ``(X/Z, Y/Z)``, and the residual
        is in the measured coordinates (Ceres' BAL cost).  False: the correction form
        (the displacement at the measured point, as PhotoModeler and DBAT).
    """

    family: APFamily
    names: tuple[str, ...]
    f_mm: float = 153.0
    r0_mm: float = 100.0
    b_mm: float = 92.0
    at_projection: bool = False

    def __post_init__(self):
        object.__setattr__(self, "family", APFamily(self.family))
        valid = PARAMS[self.family]
        bad = [n for n in self.names if n not in valid]
        if bad:
            raise CalibrationSpecError(f"unknown {self.family.value} parameter(s) "
                                       f"{', '.join(bad)}; valid: {', '.join(valid)}")
        object.__setattr__(self, "names", tuple(n for n in valid if n in set(self.names)))
        if self.at_projection and not set(self.names) <= set(PROJECTION_PARAMS):
            raise CalibrationSpecError(
                "BAL's form (the distortion at the projected point) takes "
                f"{', '.join(PROJECTION_PARAMS)} only, got {', '.join(self.names)}")
        for name in ("f_mm", "r0_mm", "b_mm"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")
            object.__setattr__(self, name, v)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(UNITS[n] for n in self.names)

    def __len__(self):
        return len(self.names)


def _brown_columns(xy: np.ndarray, model: APModel) -> dict[str, np.ndarray]:
    x, y = xy[..., 0], xy[..., 1]
    u, v = x / model.r0_mm, y / model.r0_mm
    rho2 = u * u + v * v
    one, zero = np.ones_like(x), np.zeros_like(x)
    r0 = model.r0_mm
    return {
        "dc": (x / model.f_mm, y / model.f_mm),
        "dx0": (one, zero),
        "dy0": (zero, one),
        "k1": (x * rho2, y * rho2),
        "k2": (x * rho2**2, y * rho2**2),
        "k3": (x * rho2**3, y * rho2**3),
        "p1": (r0 * (rho2 + 2 * u * u), r0 * 2 * u * v),
        "p2": (r0 * 2 * u * v, r0 * (rho2 + 2 * v * v)),
        "b1": (x, zero),
        "b2": (y, zero),
    }


def _ebner_columns(xy: np.ndarray, model: APModel) -> dict[str, np.ndarray]:
    s, t = xy[..., 0] / model.b_mm, xy[..., 1] / model.b_mm
    qs, qt = s * s - 2.0 / 3.0, t * t - 2.0 / 3.0
    zero = np.zeros_like(s)
    return {
        "e1": (s, -t), "e2": (t, s), "e3": (-2 * qs, s * t), "e4": (s * t, -2 * qt),
        "e5": (qt, zero), "e6": (zero, qs), "e7": (s * qt, zero), "e8": (zero, t * qs),
        "e9": (t * qs, zero), "e10": (zero, s * qt), "e11": (qs * qt, zero),
        "e12": (zero, qs * qt),
    }


def jacobian(params, xy_mm, model: APModel) -> np.ndarray:
    """Derivative of :func:`corrections` with respect to the selected parameters.

    Parameters
    ----------
    params : array_like, shape (k,) or (n, k)
        Unused (the models are linear); kept for the common signature.
    xy_mm : array_like, shape (n, 2)
        Photo coordinates reduced to the principal point, mm.
    model : APModel

    Returns
    -------
    J : ndarray, shape (n, 2, k)
        ``J[i, j, m] = d dxy[i, j] / d params[m]``, mm per unit of the parameter.
    """
    del params
    xy = np.asarray(xy_mm, dtype=float).reshape(-1, 2)
    cols = (_brown_columns if model.family is APFamily.BROWN else _ebner_columns)(xy, model)
    if not model.names:
        return np.zeros((len(xy), 2, 0))
    return np.stack([np.stack(np.broadcast_arrays(*cols[n]), -1) for n in model.names], -1)


def corrections(params, xy_mm, model: APModel) -> np.ndarray:
    """Displacement of image points by the additional parameters, shape (n, 2), mm.

    Parameters
    ----------
    params : array_like, shape (k,) or (n, k)
        Values of ``model.names`` (one set for all points, or one per point, e.g. the
        camera of each observation), in :data:`UNITS`.
    xy_mm : array_like, shape (n, 2)
        Photo coordinates reduced to the principal point, mm.
    model : APModel
    """
    J = jacobian(params, xy_mm, model)
    p = np.asarray(params, dtype=float)
    if p.shape[-1:] != (len(model),):
        raise ValueError(f"params must have {len(model)} values ({', '.join(model.names)}) "
                         f"per set, got shape {p.shape}")
    return np.einsum("nik,nk->ni", J, np.broadcast_to(p, (len(J), len(model))))


BAL_SPEC = "bal"
"""``--calibrate bal``: Brown's dc, k1, k2 normalised by the principal distance (BAL's
camera model; :func:`model_for_camera` sets ``r0 = f``)."""
BAL_PARAMS = ("dc", "k1", "k2")


def _is_bal(spec) -> bool:
    return str(spec).strip().lower() == BAL_SPEC


def parse_calibrate(spec: str) -> tuple[APFamily, tuple[str, ...]] | None:
    """Parse a ``--calibrate`` value: ``none``, ``brown``, ``ebner`` (every parameter of the
    family), ``family:name,name,...`` (those only, e.g. ``brown:k1,k2,p1``) or ``bal``
    (Brown's dc, k1, k2 in BAL's normalisation, ``r0 = f``).

    Returns
    -------
    (family, names) or None for ``none``.

    Raises
    ------
    CalibrationSpecError
        Naming the unknown family or parameters and listing the valid ones.
    """
    text = str(spec).strip().lower()
    if text in ("", "none"):
        return None
    if text == BAL_SPEC:
        return APFamily.BROWN, BAL_PARAMS
    family_text, _, names_text = text.partition(":")
    try:
        family = APFamily(family_text.strip())
    except ValueError:
        valid = ", ".join(["none"] + [f.value for f in APFamily] + [BAL_SPEC])
        raise CalibrationSpecError(f"unknown calibration model {family_text.strip()!r}; "
                                   f"valid: {valid} (optionally ':' and parameter names, "
                                   "e.g. brown:k1,k2,p1)") from None
    valid = PARAMS[family]
    if not _:
        return family, valid
    names = [n.strip() for n in names_text.split(",")]
    bad = [n or "(empty)" for n in names if n not in valid]
    if bad:
        raise CalibrationSpecError(f"unknown {family.value} parameter(s) {', '.join(bad)}; "
                                   f"valid: {', '.join(valid)}")
    if len(set(names)) != len(names):
        raise CalibrationSpecError(f"a {family.value} parameter is named twice in {spec!r}")
    return family, tuple(n for n in valid if n in names)


def model_for_camera(spec: str, f_mm: float, format_mm=None, r0_mm: float | None = None,
                     b_mm: float | None = None) -> APModel | None:
    """The :class:`APModel` of a ``--calibrate`` text for one camera (None for ``none``).

    Defaults where not given: r0 = half the longer side of the format (115 mm for a 23 cm
    frame; 100 mm without a format), the largest radius of the points in the standard
    positions; b = 0.4 times the format along x, the image base at 60 % overlap, i.e. the
    spacing of the standard positions (92 mm for 23 cm; 72 mm for 18 cm; 92 mm without a
    format).  Pass the distortion's r0 to keep its coefficients comparable.  ``bal``:
    r0 = f (BAL's normalised coordinates), whatever is passed.
    """
    parsed = parse_calibrate(spec)
    if parsed is None:
        return None
    family, names = parsed
    bal = _is_bal(spec)
    if bal:
        r0_mm = f_mm
    if r0_mm is None:
        r0_mm = 0.5 * max(format_mm) if format_mm else 100.0
    if b_mm is None:
        b_mm = 0.4 * format_mm[0] if format_mm else 92.0
    return APModel(family, names, f_mm=f_mm, r0_mm=r0_mm, b_mm=b_mm, at_projection=bal)


def parse_ap_values(text: str) -> tuple[APFamily, tuple[str, ...], np.ndarray] | None:
    """Parse named parameter values, ``family:name=value,...`` (e.g.
    ``brown:k2=-2e-5,p1=1e-5`` or ``ebner:e3=0.004``), in :data:`UNITS`; the simulator's
    named systematic errors.  Returns (family, names in the family's order, values) or
    None for an empty text.

    Raises
    ------
    CalibrationSpecError
        An unknown family or parameter, a missing or non-numeric value.
    """
    text = str(text).strip()
    if not text:
        return None
    family_text, sep, body = text.partition(":")
    pairs = [p.strip() for p in body.split(",") if p.strip()]
    if not sep or not pairs or any("=" not in p for p in pairs):
        raise CalibrationSpecError(f"systematic errors {text!r}: expected family:name=value,"
                                   "... (e.g. brown:k2=-2e-5,p1=1e-5 or ebner:e3=0.004)")
    vals = {}
    for p in pairs:
        name, _, v = (s.strip() for s in p.partition("="))
        try:
            vals[name.lower()] = float(v)
        except ValueError:
            raise CalibrationSpecError(f"systematic error {name}: {v!r} is not a number") \
                from None
    family, names = parse_calibrate(f"{family_text}:{','.join(vals)}")
    return family, names, np.array([vals[n] for n in names], float)
