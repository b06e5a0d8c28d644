"""Interior orientation: measured pixels (or comparator units) to photo coordinates.

The chain for one measured point of a photo::

    (column, row) as measured          camera.pixel_axes
      -> scan frame (u, v) = (column, -row)                         PixelAxes.to_scan
      -> fiducial (film) system, mm      2-D transformation fitted on the fiducials (film)
                                         or pixel size and image centre (digital)
      -> reduced to the principal point  x - x0, y - y0
      -> corrected for lens distortion   undistort (Newton inverse of the lens model)

The fiducial transformation (:class:`Transformation`) is estimated per photo by least
squares, batched over all photos that measured the same fiducials.  Residuals are in the
destination of the fit (:class:`FitDirection`): in photo mm (the measured marks are mapped
into the calibrated system, as ERDAS LPS does) or in pixels (the calibrated marks are mapped
onto the measurements, the measured quantities, as the RC-30 pair's source did).  Both are
solved in coordinates normalised per photo to zero mean and unit RMS per coordinate, so
that a 15 000-pixel scan and a 113 mm certificate give a well-conditioned system
(Hartley's normalisation; the least-squares solution does not depend on it).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from aerotri.camera.distortion import undistort
from aerotri.camera.model import CameraModel, PixelAxes
from aerotri.errors import BlockFormatError, DegenerateGeometryError, NotConvergedError

FIDUCIAL_TOLERANCE_PX = 1.5
"""Default tolerance of a fiducial residual, in pixels of the scan (see
:func:`interior_orientation`)."""

_MAX_CONDITION = 1e10  # of the normalised design matrix; a sound geometry gives 1..10
_PROJECTIVE_MAX_ITER = 50
_PROJECTIVE_TOL = 1e-14  # max parameter step in normalised coordinates


class Transformation(enum.Enum):
    """Plane transformation from the scan frame (u, v) to the fiducial system (x, y), mm.

    ``SIMILARITY`` (4 parameters a, b, c, d): ``x = a u - b v + c``, ``y = b u + a v + d``.
    ``AFFINE`` (6: a1, a2, a0, b1, b2, b0): ``x = a1 u + a2 v + a0``, ``y = b1 u + b2 v + b0``.
    ``PROJECTIVE`` (8: the affine six, c1, c2): both numerators over ``c1 u + c2 v + 1``.
    """

    SIMILARITY = "similarity"
    AFFINE = "affine"
    PROJECTIVE = "projective"

    @property
    def n_params(self) -> int:
        return {"similarity": 4, "affine": 6, "projective": 8}[self.value]

    @property
    def min_points(self) -> int:
        """Fiducials needed to determine the parameters (each gives two equations)."""
        return self.n_params // 2


class FitDirection(enum.Enum):
    """Which side of the transformation carries the least-squares residuals."""

    PIXEL_TO_PHOTO = "pixel_to_photo"
    PHOTO_TO_PIXEL = "photo_to_pixel"


# -- transformations on stacks of photos ---------------------------------------------------

def params_to_matrix(kind: Transformation, params) -> np.ndarray:
    """Homogeneous matrices of transformations, shape (..., 3, 3).

    params : array_like, shape (..., kind.n_params), in the order of :class:`Transformation`.
    """
    p = np.asarray(params, dtype=float)
    H = np.zeros(p.shape[:-1] + (3, 3))
    H[..., 2, 2] = 1.0
    if kind is Transformation.SIMILARITY:
        a, b, c, d = np.moveaxis(p, -1, 0)
        H[..., 0, 0], H[..., 0, 1], H[..., 0, 2] = a, -b, c
        H[..., 1, 0], H[..., 1, 1], H[..., 1, 2] = b, a, d
    else:
        H[..., 0, :] = p[..., 0:3]
        H[..., 1, :] = p[..., 3:6]
        if kind is Transformation.PROJECTIVE:
            H[..., 2, :2] = p[..., 6:8]
    return H


def matrix_to_params(kind: Transformation, H) -> np.ndarray:
    """Inverse of :func:`params_to_matrix` (H scaled so that ``H[2, 2] = 1``)."""
    H = np.asarray(H, dtype=float)
    H = H / H[..., 2:3, 2:3]
    if kind is Transformation.SIMILARITY:
        return np.stack([H[..., 0, 0], H[..., 1, 0], H[..., 0, 2], H[..., 1, 2]], -1)
    p = np.concatenate([H[..., 0, :], H[..., 1, :]], -1)
    if kind is Transformation.PROJECTIVE:
        p = np.concatenate([p, H[..., 2, :2]], -1)
    return p


def apply_matrix(H, xy) -> np.ndarray:
    """Apply homogeneous transformations: H shape (..., 3, 3), xy shape (..., n, 2)."""
    H = np.asarray(H, dtype=float)
    xy = np.asarray(xy, dtype=float)
    w = xy @ np.swapaxes(H[..., 2:3, :2], -1, -2) + H[..., None, 2:3, 2]
    return (xy @ np.swapaxes(H[..., :2, :2], -1, -2) + H[..., None, :2, 2]) / w


def transformation_jacobian(kind: Transformation, params, xy) -> np.ndarray:
    """Derivative of the transformed points with respect to the parameters.

    Parameters
    ----------
    kind : Transformation
    params : array_like, shape (..., kind.n_params)
    xy : array_like, shape (..., n, 2)
        Source points.

    Returns
    -------
    J : ndarray, shape (..., n, 2, kind.n_params)
        ``J[..., i, j, k] = d x'_ij / d p_k``.  Similarity and affine are linear in their
        parameters, so J is also their design matrix (independent of ``params``).
    """
    xy = np.asarray(xy, dtype=float)
    u, v = xy[..., 0], xy[..., 1]
    one, zero = np.ones_like(u), np.zeros_like(u)
    if kind is Transformation.SIMILARITY:
        jx = [u, -v, one, zero]
        jy = [v, u, zero, one]
    else:
        p = np.asarray(params, dtype=float)
        if kind is Transformation.AFFINE:
            den = one
            xp = yp = None
        else:
            H = params_to_matrix(kind, p)
            den = u * H[..., None, 2, 0] + v * H[..., None, 2, 1] + 1.0
            xp, yp = np.moveaxis(apply_matrix(H, xy), -1, 0)
        jx = [u / den, v / den, one / den, zero, zero, zero]
        jy = [zero, zero, zero, u / den, v / den, one / den]
        if kind is Transformation.PROJECTIVE:
            jx += [-u * xp / den, -v * xp / den]
            jy += [-u * yp / den, -v * yp / den]
    J = np.stack([np.stack(np.broadcast_arrays(*jx), -1),
                  np.stack(np.broadcast_arrays(*jy), -1)], -2)
    return J


def _normaliser(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Similarity per photo moving the centroid to 0 and the RMS radius to sqrt(2):
    matrices T (m, 3, 3) and the scale (m,) (0 where all points coincide)."""
    c = xy.mean(axis=-2)
    s = np.sqrt(np.mean(np.sum((xy - c[:, None]) ** 2, -1), -1) / 2.0)
    inv = np.where(s > 0, 1.0 / np.where(s > 0, s, 1.0), 0.0)
    T = np.zeros((len(xy), 3, 3))
    T[:, 0, 0] = T[:, 1, 1] = inv
    T[:, :2, 2] = -c * inv[:, None]
    T[:, 2, 2] = 1.0
    return T, s


def _lstsq(A: np.ndarray, b: np.ndarray, labels, what: str) -> np.ndarray:
    """Batched least squares ``A x = b`` (A (m, r, k), b (m, r)) by SVD; raises when a
    design matrix is rank deficient."""
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    bad = ~(S[:, -1] * _MAX_CONDITION > S[:, 0])
    if np.any(bad):
        names = ", ".join(str(labels[i]) for i in np.flatnonzero(bad))
        raise DegenerateGeometryError(f"photo {names}: the fiducials do not determine a {what} "
                                      "transformation (collinear or coincident marks); measure "
                                      "marks spread over the frame or choose a transformation "
                                      "with fewer parameters", code="interior.fiducials_degenerate",
                                      photos=[str(labels[i]) for i in np.flatnonzero(bad)])
    y = np.einsum("mrk,mr->mk", U, b) / S
    return np.einsum("mkj,mk->mj", Vt, y)


def fit_transformation(kind: Transformation, src, dst, labels=None) -> np.ndarray:
    """Least-squares transformations from ``src`` to ``dst``, residuals in ``dst``.

    Parameters
    ----------
    kind : Transformation
    src, dst : array_like, shape (m, n, 2)
        m independent problems (photos) with the same n point pairs each.
    labels : sequence of str, shape (m,), optional
        Names used in errors (photo ids).

    Returns
    -------
    H : ndarray, shape (m, 3, 3)
        ``dst ~ apply_matrix(H, src)``, ``H[:, 2, 2] = 1``.

    Raises
    ------
    DegenerateGeometryError
        Fewer than ``kind.min_points`` points, or points that do not determine the
        transformation (collinear for affine and projective, coincident for similarity).
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    if src.ndim != 3 or src.shape[-1] != 2 or src.shape != dst.shape:
        raise ValueError(f"src and dst must both have shape (m, n, 2), got {src.shape} and "
                         f"{dst.shape}")
    m, n = src.shape[:2]
    labels = [str(i) for i in range(m)] if labels is None else list(labels)
    if n < kind.min_points:
        raise DegenerateGeometryError(
            f"photo {', '.join(labels)}: {n} fiducial(s) measured, a {kind.value} "
            f"transformation needs at least {kind.min_points}",
            code="interior.too_few_fiducials", photos=labels,
            figures={"fiducials": n, "need": kind.min_points})
    Ts, _ = _normaliser(src)
    Td, sd = _normaliser(dst)
    if np.any(sd == 0):
        names = ", ".join(labels[i] for i in np.flatnonzero(sd == 0))
        raise DegenerateGeometryError(f"photo {names}: the calibrated fiducials coincide",
                                      code="interior.fiducials_coincide")
    s_n = apply_matrix(Ts, src)
    d_n = apply_matrix(Td, dst)
    if kind is Transformation.PROJECTIVE:
        p = _fit_projective(s_n, d_n, labels)
    else:
        A = transformation_jacobian(kind, None, s_n).reshape(m, 2 * n, kind.n_params)
        p = _lstsq(A, d_n.reshape(m, 2 * n), labels, kind.value)
    H = np.linalg.inv(Td) @ params_to_matrix(kind, p) @ Ts
    return H / H[:, 2:3, 2:3]


def _fit_projective(src: np.ndarray, dst: np.ndarray, labels) -> np.ndarray:
    """Projective fit in normalised coordinates: the linear (DLT) solution, then
    Gauss-Newton on the geometric residuals in ``dst`` (the DLT minimises an algebraic
    error weighted by the denominator)."""
    m, n = src.shape[:2]
    kind = Transformation.PROJECTIVE
    u, v = src[..., 0], src[..., 1]
    x, y = dst[..., 0], dst[..., 1]
    z, o = np.zeros_like(u), np.ones_like(u)
    rx = np.stack([u, v, o, z, z, z, -u * x, -v * x], -1)
    ry = np.stack([z, z, z, u, v, o, -u * y, -v * y], -1)
    A = np.stack([rx, ry], -2).reshape(m, 2 * n, 8)
    p = _lstsq(A, dst.reshape(m, 2 * n), labels, kind.value)
    for _ in range(_PROJECTIVE_MAX_ITER):
        r = (dst - apply_matrix(params_to_matrix(kind, p), src)).reshape(m, 2 * n)
        J = transformation_jacobian(kind, p, src).reshape(m, 2 * n, 8)
        step = _lstsq(J, r, labels, kind.value)
        p = p + step
        if np.max(np.abs(step)) <= _PROJECTIVE_TOL:
            return p
    raise NotConvergedError(f"photo {', '.join(map(str, labels))}: the projective fiducial "
                            f"transformation did not converge in {_PROJECTIVE_MAX_ITER} "
                            "iterations; check the fiducial measurements or use an affine",
                            code="interior.not_converged", photos=map(str, labels))


# -- per-photo interior orientation --------------------------------------------------------

@dataclass(frozen=True, eq=False, repr=False)
class InteriorOrientation:
    """The fiducial transformation of one photo and how well the fiducials fit it.

    Attributes
    ----------
    photo, camera : str
    kind : Transformation
    direction : FitDirection
    matrix : ndarray, shape (3, 3)
        Measured coordinates, as given (the camera's pixel axes), to the fiducial system, mm:
        ``(x, y, w) = matrix @ (column, row, 1)``, divided by w (1 unless projective).
    fiducial_ids : tuple of str, shape (n,)
    residuals_um : ndarray, shape (n, 2)
        Transformed measurement minus calibrated coordinate, um.  For the pixel-side fit
        these are the pixel residuals mapped through the transformation (exact for similarity
        and affine, to first order for projective).
    redundancy : int
        ``2 n - kind.n_params``.
    tolerance_um : float
        A fiducial whose residual vector is longer than this is flagged.
    pixel_axes : PixelAxes
        The axes of the measured coordinates (the camera's).
    """

    photo: str
    camera: str
    kind: Transformation
    direction: FitDirection
    matrix: np.ndarray
    fiducial_ids: tuple[str, ...]
    residuals_um: np.ndarray
    redundancy: int
    tolerance_um: float
    pixel_axes: PixelAxes = PixelAxes.ROW_DOWN

    def __post_init__(self):
        for name in ("matrix", "residuals_um"):
            a = np.array(getattr(self, name), dtype=float)
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    def __repr__(self):
        flag = f", flagged {', '.join(self.flagged)}" if self.flagged else ""
        return (f"InteriorOrientation({self.photo!r}: {self.kind.value}, "
                f"{len(self.fiducial_ids)} fiducials, RMS {self.rms_um:.2f} um{flag})")

    @property
    def params(self) -> np.ndarray:
        """Parameters of the transformation from the scan frame (column, -row) to the
        fiducial system, in the order of :class:`Transformation`, shape (n_params,)."""
        # the scan-frame matrix of PixelAxes is its own inverse
        return matrix_to_params(self.kind, self.matrix @ self.pixel_axes.to_scan_matrix)

    @property
    def rms_um(self) -> float:
        """RMS of the fiducial residual coordinates, um."""
        return float(np.sqrt(np.mean(self.residuals_um ** 2)))

    @property
    def sigma0_um(self) -> float:
        """A-posteriori sigma of one photo coordinate, ``sqrt(v'v / redundancy)`` of
        :attr:`residuals_um`, um (NaN without redundancy)."""
        if self.redundancy <= 0:
            return float("nan")
        return float(np.sqrt(np.sum(self.residuals_um ** 2) / self.redundancy))

    @property
    def flagged(self) -> tuple[str, ...]:
        """Fiducials whose residual exceeds the tolerance."""
        big = np.hypot(self.residuals_um[:, 0], self.residuals_um[:, 1]) > self.tolerance_um
        return tuple(f for f, b in zip(self.fiducial_ids, big) if b)

    @property
    def ok(self) -> bool:
        """No fiducial exceeds the tolerance."""
        return not self.flagged

    def to_fiducial_mm(self, xy_measured) -> np.ndarray:
        """Measured coordinates (the camera's pixel axes), shape (n, 2), to the fiducial
        system, mm (not yet reduced to the principal point)."""
        return apply_matrix(self.matrix, np.asarray(xy_measured, dtype=float).reshape(-1, 2))


def interior_orientation(camera: CameraModel, fiducials_measured: Mapping[str, Mapping],
                         kind: Transformation | str = Transformation.AFFINE,
                         direction: FitDirection | str = FitDirection.PIXEL_TO_PHOTO,
                         tolerance_um: float | None = None) -> dict[str, InteriorOrientation]:
    """Fiducial interior orientation of every photo of one camera.

    Parameters
    ----------
    camera : CameraModel
        Gives the calibrated fiducial coordinates and the pixel axes.
    fiducials_measured : mapping photo -> mapping fiducial id -> (column, row)
        Measured fiducial marks in the camera's pixel axes (pixels or comparator units).
    kind : Transformation or str
        Affine (the default) models the scanner's and the film's two scales and shear;
        similarity only a rotation, scale and shift; projective also a tilt of the film
        plane against the scanner's.
    direction : FitDirection or str
        Residuals in photo mm (default) or in the measured units.
    tolerance_um : float, optional
        Residual length above which a fiducial is flagged.  Default
        ``FIDUCIAL_TOLERANCE_PX`` (1.5) pixels: fiducial pointing is good to 0.3-0.5 pixel
        (the RC-30 pair's residuals reach 0.5 px, the LPS strip's RMS is 0.3 px), so 1.5
        pixels is 3-5 sigma and flags a misidentified or badly centred mark, or a film
        deformation the transformation does not model, not ordinary noise.  The pixel is
        ``camera.pixel_size_mm`` or, without one, the scale of the fitted transformation
        (for comparator units in um, pass a tolerance).

    Returns
    -------
    dict photo -> InteriorOrientation
        In the order of ``fiducials_measured``.

    Raises
    ------
    BlockFormatError
        A measured fiducial the camera does not calibrate.
    DegenerateGeometryError
        Too few or collinear fiducials on a photo (named).
    """
    kind = Transformation(kind)
    direction = FitDirection(direction)
    axes = camera.pixel_axes
    calibrated_ids = set(camera.fiducial_ids)
    groups: dict[tuple[str, ...], list[str]] = {}
    for photo, marks in fiducials_measured.items():
        unknown = [f for f in marks if str(f) not in calibrated_ids]
        if unknown:
            raise BlockFormatError(
                f"photo {photo}: fiducial(s) {', '.join(map(str, unknown))} not calibrated for "
                f"camera {camera.id}; calibrated: {', '.join(camera.fiducial_ids) or 'none'}")
        ids = tuple(f for f in camera.fiducial_ids if f in {str(k) for k in marks})
        groups.setdefault(ids, []).append(photo)
    out: dict[str, InteriorOrientation] = {}
    for ids, photos in groups.items():
        by_id = [{str(k): v for k, v in fiducials_measured[p].items()} for p in photos]
        measured = np.array([[m[f] for f in ids] for m in by_id], dtype=float).reshape(
            len(photos), len(ids), 2)
        calibrated = np.broadcast_to(camera.fiducial_xy_mm(ids), measured.shape)
        scan = axes.to_scan(measured)
        if direction is FitDirection.PIXEL_TO_PHOTO:
            H_scan = fit_transformation(kind, scan, calibrated, photos)
        else:
            H_scan = np.linalg.inv(fit_transformation(kind, calibrated, scan, photos))
        H = H_scan @ axes.to_scan_matrix
        H = H / H[:, 2:3, 2:3]
        for i, photo in enumerate(photos):
            if tolerance_um is not None:
                tol = float(tolerance_um)
            elif camera.pixel_size_mm is not None:
                tol = FIDUCIAL_TOLERANCE_PX * camera.pixel_size_mm * 1e3
            else:
                tol = FIDUCIAL_TOLERANCE_PX * np.sqrt(abs(np.linalg.det(H[i, :2, :2]))) * 1e3
            res_um = (apply_matrix(H[i], measured[i]) - calibrated[i]) * 1e3
            out[photo] = InteriorOrientation(photo, camera.id, kind, direction, H[i], ids,
                                             res_um, 2 * len(ids) - kind.n_params, tol, axes)
    return {p: out[p] for p in fiducials_measured}


def sensor_mm(camera: CameraModel, xy_measured) -> np.ndarray:
    """Pixels of a digital frame camera to the sensor system, mm (origin at the image
    centre, x right, y up; not yet reduced to the principal point).

    ``x = (column - W/2) p``, ``y = (H/2 - row) p`` with W x H = ``camera.image_size_px``
    and p = ``camera.pixel_size_mm`` (column, row as in :class:`PixelAxes`: the centre of the
    top-left pixel is (0.5, 0.5)).
    """
    if camera.pixel_size_mm is None or camera.image_size_px is None:
        raise BlockFormatError(f"camera {camera.id}: pixel coordinates without fiducials need "
                               "the pixel size and the image size (columns, rows)")
    w, h = camera.image_size_px
    uv = camera.pixel_axes.to_scan(np.asarray(xy_measured, dtype=float).reshape(-1, 2))
    return np.stack([uv[:, 0] - w / 2.0, uv[:, 1] + h / 2.0], -1) * camera.pixel_size_mm


def photo_coordinates(camera: CameraModel, xy_measured, io: InteriorOrientation | None = None,
                      correct_distortion: bool = True) -> np.ndarray:
    """Measured pixels of one photo to photo coordinates for collinearity.

    Parameters
    ----------
    camera : CameraModel
    xy_measured : array_like, shape (n, 2)
        Measured image points in the camera's pixel axes.
    io : InteriorOrientation, optional
        The photo's fiducial transformation (film); None for a digital camera
        (:func:`sensor_mm`).
    correct_distortion : bool
        Remove the camera's lens distortion (:func:`aerotri.camera.distortion.undistort`).

    Returns
    -------
    xy_mm : ndarray, shape (n, 2)
        Reduced to the principal point and corrected for distortion, mm.

    Raises
    ------
    BlockFormatError
        A digital camera without pixel size or image size.
    """
    if io is not None and io.camera != camera.id:
        raise ValueError(f"photo {io.photo}: its interior orientation is of camera {io.camera}, "
                         f"not {camera.id}")
    xy = sensor_mm(camera, xy_measured) if io is None else io.to_fiducial_mm(xy_measured)
    xy = xy - np.asarray(camera.principal_point_mm)
    if correct_distortion:
        xy = undistort(camera.distortion, xy, camera.distortion_centre_mm)
    return xy
