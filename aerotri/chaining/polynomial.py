"""Polynomial correction of strip deformation (2nd and 3rd degree), the classical form.

After a strip has been brought onto its control by a spatial similarity, the remaining
differences known minus transformed at the control points show the systematic
deformation of the strip (accumulated errors of the successive connection): a bend and
a scale/azimuth drift along the strip, a twist about its axis.  They are modelled by
polynomials in strip-axis coordinates, ``u`` along the strip and ``v`` across it
(ground units divided by half the strip length ``L``, origin at the strip centre):

Horizontal (conformal: the first-order-in-v part of ``sum (a_k + i b_k)(u + i v)^k``,
the strip being long and narrow)::

    du = sum_{k=0}^{n} a_k u^k  -  v sum_{k=1}^{n} k b_k u^(k-1)
    dv = sum_{k=0}^{n} b_k u^k  +  v sum_{k=1}^{n} k a_k u^(k-1)

Vertical (bend along the strip plus a transverse tilt varying along it)::

    dZ = sum_{k=0}^{n} c_k u^k  +  v sum_{k=0}^{n-1} d_k u^k

For n = 2 this is 6 horizontal and 5 vertical coefficients, for n = 3 8 and 7.  The
corrected coordinates are ``similarity(x) + d``, with (du, dv) turned back into
(dX, dY).  The horizontal and vertical parts are fitted separately by weighted least
squares, each on the control points that know those coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.errors import DegenerateGeometryError


@dataclass(frozen=True)
class StripPolynomial:
    """Deformation correction of one strip.

    Attributes
    ----------
    degree : int
        2 or 3.
    origin : ndarray, shape (2,)
        Strip centre (X, Y), ground units.
    axis : ndarray, shape (2,)
        Unit vector along the strip (u direction) in (X, Y).
    half_length : float
        L, ground units.
    a, b, c : ndarray, shape (degree + 1,)
    d : ndarray, shape (degree,)
    """

    degree: int
    origin: np.ndarray
    axis: np.ndarray
    half_length: float
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    def uv(self, XY) -> tuple[np.ndarray, np.ndarray]:
        """Normalised strip-axis coordinates of ground points, each shape (k,)."""
        D = (np.asarray(XY, float)[:, :2] - self.origin) / self.half_length
        ax = self.axis
        return D @ ax, D @ np.array([-ax[1], ax[0]])

    def correction(self, XYZ) -> np.ndarray:
        """(dX, dY, dZ) at points, shape (k, 3)."""
        u, v = self.uv(XYZ)
        Ph, Pz = _design(u, v, self.degree)
        coef_h = np.r_[self.a, self.b]
        du, dv = Ph[0] @ coef_h, Ph[1] @ coef_h
        dz = Pz @ np.r_[self.c, self.d]
        ax, ay = self.axis
        return np.column_stack([du * ax - dv * ay, du * ay + dv * ax, dz])

    def apply(self, XYZ) -> np.ndarray:
        XYZ = np.asarray(XYZ, float)
        return XYZ + self.correction(XYZ)


def _design(u, v, n):
    """Design matrices: horizontal (2, k, 2n+2) for (du, dv) over (a, b); vertical (k, 2n+1)."""
    k = len(u)
    pw = np.stack([u ** j for j in range(n + 1)], 1)                     # u^j
    dpw = np.column_stack([np.zeros(k)] + [j * u ** (j - 1) for j in range(1, n + 1)])
    Hu = np.hstack([pw, -v[:, None] * dpw])
    Hv = np.hstack([v[:, None] * dpw, pw])
    Pz = np.hstack([pw, v[:, None] * pw[:, :n]])
    return np.stack([Hu, Hv]), Pz


def strip_axis(C_XY):
    """Origin, unit axis and half length of a strip from its projection centres (k, 2)."""
    C = np.asarray(C_XY, float)[:, :2]
    o = C.mean(0)
    if len(C) >= 2 and np.ptp(C, axis=0).max() > 0:
        _, _, Vt = np.linalg.svd(C - o)
        ax = Vt[0]
        if (C[-1] - C[0]) @ ax < 0:
            ax = -ax
        half = max(float(np.abs((C - o) @ ax).max()), 1e-9)
    else:
        ax, half = np.array([1.0, 0.0]), 1.0
    return o, ax, half


def fit_polynomial(XYZ_m, e_m, W, degree: int, origin, axis, half_length,
                   what: str = "strip") -> StripPolynomial:
    """Fit the correction polynomial to differences at control points.

    Parameters
    ----------
    XYZ_m : array_like, shape (k, 3)
        Control points after the similarity, ground units.
    e_m : array_like, shape (k, 3)
        Known minus similarity-transformed (NaN where unknown).
    W : array_like, shape (k, 3)
        Weights of the known coordinates (0 = unknown).
    degree : {2, 3}
    origin, axis, half_length
        Strip-axis frame (see :func:`strip_axis`).
    what : str
        Name for error messages (e.g. ``"strip 3"``).

    Raises
    ------
    DegenerateGeometryError
        When the control does not determine the coefficients (too few points, or not
        spread along and across the strip).
    """
    if degree not in (2, 3):
        raise ValueError("degree must be 2 or 3")
    XYZ = np.asarray(XYZ_m, float).reshape(-1, 3)
    e = np.asarray(e_m, float).reshape(-1, 3)
    W = np.where(np.isfinite(e), np.asarray(W, float), 0.0)
    poly = StripPolynomial(degree, np.asarray(origin, float), np.asarray(axis, float),
                           float(half_length), np.zeros(degree + 1), np.zeros(degree + 1),
                           np.zeros(degree + 1), np.zeros(degree))
    u, v = poly.uv(np.where(np.isfinite(XYZ), XYZ, 0.0))
    Ph, Pz = _design(u, v, degree)
    hor = (W[:, 0] > 0) & (W[:, 1] > 0)
    ver = W[:, 2] > 0
    ax, ay = poly.axis
    eu = e[:, 0] * ax + e[:, 1] * ay
    ev = -e[:, 0] * ay + e[:, 1] * ax
    wh = np.minimum(W[:, 0], W[:, 1])
    nh, nz = 2 * degree + 2, 2 * degree + 1
    A = np.vstack([Ph[0][hor], Ph[1][hor]])
    y = np.r_[eu[hor], ev[hor]]
    w = np.r_[wh[hor], wh[hor]]
    coef_h = _solve(A, y, w, nh, f"{what}: polynomial{degree} horizontal part",
                    int(hor.sum()), "horizontally")
    coef_z = _solve(Pz[ver], e[ver, 2], W[ver, 2], nz,
                    f"{what}: polynomial{degree} vertical part", int(ver.sum()), "vertically")
    return StripPolynomial(degree, poly.origin, poly.axis, poly.half_length,
                           coef_h[:degree + 1], coef_h[degree + 1:],
                           coef_z[:degree + 1], coef_z[degree + 1:])


def _solve(A, y, w, n_unknown, what, n_points, how):
    need = (n_unknown + 1) // 2 if how == "horizontally" else n_unknown
    if len(y) < n_unknown:
        raise DegenerateGeometryError(
            f"{what}: {n_points} {how} known control point(s), need at least {need} "
            "spread along the strip (and across it); use a lower degree or add control",
            code="polynomial.too_few_control", figures={"points": n_points, "need": need})
    sw = np.sqrt(w)
    As = A * sw[:, None]
    sv = np.linalg.svd(As, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise DegenerateGeometryError(
            f"{what}: the {n_points} {how} known control points do not determine the "
            f"{n_unknown} coefficients (not spread along and across the strip); use a "
            "lower degree or add control", code="polynomial.undetermined",
            figures={"points": n_points, "coefficients": n_unknown})
    return np.linalg.lstsq(As, y * sw, rcond=None)[0]
