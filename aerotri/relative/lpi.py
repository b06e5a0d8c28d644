"""The LPI (rigorous y-parallax) condition, formulas (2), (4), (7)-(10) of the method: the
one evaluation of the condition, its Jacobian and its observation partials that the numpy
engine runs (the compiled kernel, ``_lpi.c``, implements the same in C).

Condition (2): ``phi = y_t,l - y_t,r = 0`` with (x_t, y_t) the rectified coordinates (4).

* 1st system: each image rectified by (4) (:func:`aerotri.relative.rectify.rectify`); the
  partial derivatives are formulas (7)-(9) (:func:`partials_7_9`; left-image partials with
  +, right-image partials with -, free term (10) ``l = y_t,l - y_t,r``).
* 2nd system: the ideal case is the frame ``T`` with the base along x
  (:func:`aerotri.relative.elements.base_frame`), so that
  ``phi = y_t(T r_l) - y_t(T R_r r_r)``; the partials are the chain rule through T and
  R_r (analytic, no differencing): with ``U = R (x, y, -f)`` the model vector in the
  ideal frame, ``y_t = -f U_y / U_z``, the gradient ``g = dy_t/dU = (0, -f / U_z,
  -y_t / U_z)`` and ``c = U x g``, the partial of y_t by a rotation about the axis a
  (``dU = a x U dq``) is ``a . c``; ``c = (f - U_y n, U_x n, -f U_x / U_z)`` with
  ``n = y_t / U_z``.  phi is then the same function of the model as in the 1st system,
  so both systems give the same LPI solution.
* Observation partials (for the propagated weights): ``dy_t/dx = (-f R_10 - y_t R_20) /
  U_z``, ``dy_t/dy = (-f R_11 - y_t R_21) / U_z``; their squares summed over the four
  coordinates, ``q = sum (dphi/dobs)^2``, expanded in y_t with per-model coefficients.

Arrays: ``X`` (m, n, 4) = (x_l, y_l, x_r, y_r) mm, best in Fortran order (the model axis
contiguous, see :mod:`.common`); ``f`` (m, 1) mm; ``theta`` (m, 5).  :func:`terms` gives
the Jacobian as five (m, n) columns, :func:`residual_jacobian` stacked (m, n, 5).
"""

from __future__ import annotations

import numpy as np

from aerotri.geometry.rotations import rot_y, rot_z, soviet_axis, soviet_matrix
from aerotri.relative.common import coefficients, dot, stack_last, vectors
from aerotri.relative.elements import base_angles
from aerotri.relative.rectify import Rectified, rectify_parts, trig


def partials_7_9(rec: Rectified, f_mm, alpha_rad, omega_rad):
    """Formulas (7), (8), (9): dy_t/dalpha, dy_t/domega, dy_t/dkappa of one image.

    Parameters
    ----------
    rec : aerotri.relative.rectify.Rectified
    f_mm, alpha_rad, omega_rad : broadcasting to rec arrays (shape (m, 1) usually)

    Returns three arrays of the shape of ``rec.y_t``.
    """
    ifa = f_mm / rec.f_alpha
    return _partials(rec, f_mm, trig(alpha_rad), trig(omega_rad), ifa)


def _partials(rec, f, alpha_cs, omega_cs, ifa, sign=1.0, reuse=False):
    """:func:`partials_7_9` times ``sign`` from the (cos, sin) of the angles and
    ``ifa = f / f_alpha`` (:func:`aerotri.relative.rectify.rectify_parts`), in place over
    the (m, n) arrays with the per-model factors folded together; ``omega_cs`` None for an
    image without transverse tilt (then f_omega = f, (8) is not needed and (9) reduces to
    ``(f x1 - y_t y1 sin alpha) / f_alpha``).  ``reuse``: the partials may overwrite
    ``rec``'s x_t, x1, y1 and f_omega (a smaller working set)."""
    ca, sa = alpha_cs
    xt, yt = rec.x_t, rec.y_t
    d_alpha = np.multiply(xt, yt, out=xt if reuse else None)          # (7) x_t y_t / f
    d_alpha *= sign / f
    if omega_cs is None:
        d_kappa = np.multiply(yt, rec.y1, out=rec.y1 if reuse else None)  # (9), omega = 0
        d_kappa *= -sa / f
        d_kappa += rec.x1
        d_kappa *= ifa if sign == 1.0 else sign * ifa
        return d_alpha, None, d_kappa
    cw, sw = omega_cs
    d_omega = yt * yt                                 # (8) f^2 / f_alpha + y_t^2 cos a / f
    d_omega *= sign * ca / f
    d_omega += ifa * (sign * f)
    # (9) (x1 (f cos w + y_t cos a sin w) - y_t y1 sin a) / (f_omega cos a - x1 sin a)
    d_kappa = yt * (sign * ca * sw)
    d_kappa += sign * f * cw
    d_kappa *= rec.x1
    t = np.multiply(yt, rec.y1, out=rec.y1 if reuse else None)
    t *= sign * sa
    d_kappa -= t
    den = np.multiply(rec.x1, -sa, out=rec.x1 if reuse else None)
    den += np.multiply(rec.f_omega, ca, out=rec.f_omega if reuse else None)
    d_kappa /= den
    return d_alpha, d_omega, d_kappa


def _obs_sum(yt, g, axis, f, g_is_f_over_uz):
    """The summed squared partials of y_t by (x, y) of one image,
    ``((f R_10 + y_t R_20)^2 + (f R_11 + y_t R_21)^2) / U_z^2`` with R the image's
    rotation into the ideal frame, expanded in y_t with per-model coefficients:
    ``(alpha + beta y_t + gamma y_t^2) g^2``, g = f / U_z (``g_is_f_over_uz``) or 1 / U_z,
    up to sign.  The rows of R are orthonormal, so the coefficients depend on its third
    column (the camera axis R e_z) only: ``R_10^2 + R_11^2 = 1 - R_12^2``,
    ``R_20^2 + R_21^2 = 1 - R_22^2``, ``R_10 R_20 + R_11 R_21 = -R_12 R_22``; ``axis``
    = (R_12, R_22), per-model arrays."""
    r12, r22 = axis
    alpha = 1.0 - r12 * r12
    beta = -2.0 * (r12 * r22)
    gamma = 1.0 - r22 * r22
    if g_is_f_over_uz:
        beta, gamma = beta / f, gamma / (f * f)
    else:
        alpha, beta = alpha * (f * f), beta * f
    q = yt * gamma
    q += beta
    q *= yt
    q += alpha
    q *= g
    q *= g
    return q


def _image_1st(x, y, f, cs, need_jac, need_obs, sign):
    """One image of the 1st system: y_t by the rectification (4), ``sign`` times its
    partials (7)-(9) (alpha, omega (None for the left image), kappa) and the summed
    squared partials of y_t by (x, y).  cs: (cos, sin) of alpha, omega (None on the
    left: omega_l = 0) and kappa.  One image at a time, so that only y_t and the
    partials outlive it (a smaller working set over the (m, n) arrays)."""
    rec, ifo, ifa = rectify_parts(x, y, f, cs[0], cs[1], cs[2], need_x_t=need_jac,
                                  keep_stages=False)
    d = None
    if need_jac:
        d = _partials(rec, f, cs[0], cs[1], ifa, sign, reuse=True)
    q = None
    if need_obs:
        # f / U_z = -f^2 / (f_omega f_alpha) = -ifo ifa (ifo = 1 without omega)
        g = ifa if cs[1] is None or np.isscalar(ifo) else np.multiply(ifo, ifa, out=ifo)
        q = _obs_sum(rec.y_t, g, soviet_axis(cs[0], cs[1])[1:], f, True)
    return rec.y_t, d, q


def _terms_1st(theta, X, f, need_jac, need_obs):
    """:func:`terms` in the 1st system: rectification (4), partials (7)-(9); the right
    image's partials enter with -."""
    cs = [trig(theta[:, i:i + 1]) for i in range(5)]
    yl, dl, ql = _image_1st(X[..., 0], X[..., 1], f, (cs[0], None, cs[1]), need_jac,
                            need_obs, 1.0)
    yr, dr, qr = _image_1st(X[..., 2], X[..., 3], f, (cs[2], cs[3], cs[4]), need_jac,
                            need_obs, -1.0)
    phi = yl
    phi -= yr                                                                # (2), (10)
    cols = [dl[0], dl[2], dr[0], dr[1], dr[2]] if need_jac else None
    q = None
    if need_obs:
        q = ql
        q += qr
    return phi, cols, q


def ideal_matrices(theta, system):
    """R_l, R_r (m, 3, 3) taking each photo ray into the ideal-case frame (the base along
    x), and in the 2nd system the rotation axes of the five elements in that frame (list of
    (m, 3) arrays) and on which image each acts ("r" or "lr"); None, None in the 1st
    system (its partials are (7)-(9))."""
    m = theta.shape[0]
    if system == "independent":
        return (soviet_matrix(theta[:, 0], np.zeros(m), theta[:, 1]),
                soviet_matrix(theta[:, 2], theta[:, 3], theta[:, 4]), None, None)
    alpha_b, kappa_b, da_dby, da_dbz, dk_dby = base_angles(theta[:, 3], theta[:, 4])
    T = rot_y(-alpha_b) @ rot_z(kappa_b)
    R_r = T @ soviet_matrix(theta[:, 0], theta[:, 1], theta[:, 2])
    a = theta[:, 0]
    a_omega = np.einsum("mij,mj->mi", T,
                        np.stack([np.cos(a), np.zeros(m), np.sin(a)], -1))
    Tz = T[:, :, 2]
    a_by = Tz * dk_dby[:, None]
    a_by[:, 1] -= da_dby
    a_bz = np.zeros((m, 3))
    a_bz[:, 1] = -da_dbz
    axes = [-T[:, :, 1], a_omega, R_r[:, :, 2], a_by, a_bz]
    return T, R_r, axes, ("r", "r", "r", "lr", "lr")


_IDENTITY = np.eye(3)[:, :, None, None]


def _identity_vectors(x, y, f):
    """:func:`aerotri.relative.common.vectors` for R = I (every model at zero elements:
    the first iteration from the zero start), the same numbers (1 x + 0 y - 0 f = x
    exactly) in 3 passes, not 12."""
    Uz = np.empty(x.shape, order="F")
    Uz[...] = -f
    return [x.copy(order="F"), y.copy(order="F"), Uz]


def _image(R, x, y, f, need_jac, need_obs, sign):
    """y_t, ``sign * c`` (c = U x g, three arrays) and the summed squared partials of y_t
    by (x, y) of one image in the ideal frame (the 2nd system); R as (3, 3, m, 1)
    coefficients or None for the identity.

    With ``w = sign / U_z``: ``y_t = -sign f U_y w``, ``sign n = y_t w``,
    ``sign c = (sign f - U_y (sign n), U_x (sign n), -f U_x w)``."""
    Ux, Uy, Uz = _identity_vectors(x, y, f) if R is None else vectors(R, x, y, f)
    if R is None:
        R = _IDENTITY
    w = np.divide(sign, Uz, out=Uz)
    yt = Uy * w
    yt *= -sign * f
    c = q = None
    if need_jac:
        n = yt * w
        c0 = Uy
        c0 *= n
        np.subtract(sign * f, c0, out=c0)
        c1 = Ux * n
        c2 = Ux
        c2 *= w
        c2 *= -f
        c = (c0, c1, c2)
    if need_obs:
        q = _obs_sum(yt, w, (R[1, 2], R[2, 2]), f, False)
    return yt, c, q


def _terms_2nd(theta, X, f, need_jac, need_obs):
    """:func:`terms` in the 2nd system: the chain rule through the base frame.  Signs are
    folded into the per-model coefficients: the right image gives -c, and the base columns
    use c_l - c_r once."""
    T, R_r, axes, _ = ideal_matrices(theta, "dependent")
    zero = not theta.any()
    yl, cl, ql = _image(None if zero else coefficients(T), X[..., 0], X[..., 1], f,
                        need_jac, need_obs, 1.0)
    yr, cr, qr = _image(None if zero else coefficients(R_r), X[..., 2], X[..., 3], f,
                        need_jac, need_obs, -1.0)
    phi = yl
    phi -= yr
    cols = None
    if need_jac:
        # right-only columns -a . c_r = a . cr; base columns a . (c_l - c_r)
        ax = [coefficients(a) for a in axes]
        cols = [dot(ax[k], cr) for k in range(3)]
        d = [np.add(cl[i], cr[i], out=cl[i]) for i in range(3)]
        cols += [dot(ax[3], d), dot(ax[4], d)]
    if need_obs:
        ql += qr
    return phi, cols, ql


def terms(theta, X, f, system, need_jac=True, need_obs=True):
    """The LPI condition of every model and point.

    Parameters
    ----------
    theta : ndarray, shape (m, 5)
    X : ndarray, shape (m, n, 4), mm
    f : ndarray, shape (m, 1), mm
    system : "independent" | "dependent"
    need_jac, need_obs : bool
        Whether to evaluate the Jacobian and the observation partials.

    Returns
    -------
    phi : ndarray, shape (m, n), mm
        The y-parallax y_t,l - y_t,r.
    cols : list of five ndarrays (m, n), or None
        dphi/dtheta, one column per element.
    q : ndarray, shape (m, n), or None
        Sum of the squared partials of phi by the four image coordinates.
    """
    if system == "independent":
        return _terms_1st(theta, X, f, need_jac, need_obs)
    return _terms_2nd(theta, X, f, need_jac, need_obs)


def residual(theta, X, f, system):
    """y-parallax phi = y_t,l - y_t,r (mm), shape (m, n)."""
    return terms(theta, X, f, system, False, False)[0]


def residual_jacobian(theta, X, f, system):
    """phi (m, n) and dphi/dtheta (m, n, 5)."""
    phi, cols, _ = terms(theta, X, f, system, True, False)
    return phi, stack_last(cols)


def obs_sum_squares(theta, X, f, system):
    """Sum of the squared partials of phi by (x_l, y_l, x_r, y_r), shape (m, n)."""
    return terms(theta, X, f, system, False, True)[2]


def rectified(theta, X, f, system):
    """Rectified coordinates (4) of both images in the ideal frame: x_t,l, y_t,l, x_t,r,
    y_t,r, each (m, n) mm."""
    if system == "independent":
        cs = [trig(theta[:, i:i + 1]) for i in range(5)]
        rl = rectify_parts(X[..., 0], X[..., 1], f, cs[0], None, cs[1])[0]
        rr = rectify_parts(X[..., 2], X[..., 3], f, cs[2], cs[3], cs[4])[0]
        return rl.x_t, rl.y_t, rr.x_t, rr.y_t
    T, R_r, _, _ = ideal_matrices(theta, system)
    out = []
    for R, k in ((T, 0), (R_r, 2)):
        Ux, Uy, Uz = vectors(coefficients(R), X[..., k], X[..., k + 1], f)
        s = -f / Uz
        out += [Ux * s, Uy * s]
    return tuple(out)
