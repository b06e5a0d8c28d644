"""The two systems of relative-orientation elements and the conversion between them.

1st system ("independent" pair): ``alpha_l, kappa_l, alpha_r, omega_r, kappa_r``;
omega_l = 0, the base is the model x axis.  Model vectors:
``R_l = Ry(-alpha_l) Rz(kappa_l)``, ``R_r = Ry(-alpha_r) Rx(omega_r) Rz(kappa_r)``.

2nd system ("dependent" pair): ``alpha_r, omega_r, kappa_r, b_y, b_z``; the left image is
fixed (``R_l = I``, the model frame is the left photo frame) and the base is
``(1, b_y, b_z) * b_x`` (b_y, b_z fractions of b_x).

Conversion (exact, both ways; :func:`dependent_to_independent`,
:func:`independent_to_dependent`): the 1st-system model frame is the 2nd-system frame
turned by ``T = Ry(-alpha_b) Rz(kappa_b)`` that takes the base onto x, with
``kappa_b = -atan(b_y)``, ``alpha_b = atan2(-b_z, sqrt(1 + b_y^2))``.  Hence
``alpha_l = alpha_b``, ``kappa_l = kappa_b`` and the right image's matrix becomes
``T R_r``.  Backwards: ``R_r(2nd) = R_l^T R_r(1st)``, ``b = R_l^T e_x`` scaled to b_x = 1
(needs the base not perpendicular to the left photo's x axis).
"""

from __future__ import annotations

import numpy as np

from aerotri.geometry.rotations import matrix_to_opk, matrix_to_soviet, rot_y, rot_z, soviet_matrix

SYSTEMS = ("independent", "dependent")
NAMES = {
    "independent": ("alpha_l", "kappa_l", "alpha_r", "omega_r", "kappa_r"),
    "dependent": ("alpha_r", "omega_r", "kappa_r", "b_y", "b_z"),
}
"""Element names, in the order of the element vectors (shape (..., 5))."""

ANGLE_MASK = {
    "independent": np.array([True] * 5),
    "dependent": np.array([True, True, True, False, False]),
}
"""Which elements are angles (radians); b_y, b_z are fractions of b_x."""


def check_system(system: str) -> str:
    if system not in SYSTEMS:
        raise ValueError(f"unknown system {system!r}; valid: {', '.join(SYSTEMS)}")
    return system


def base_angles(b_y, b_z):
    """Angles (alpha_b, kappa_b) of ``T = Ry(-alpha_b) Rz(kappa_b)`` that turns the base
    (1, b_y, b_z) onto the x axis, with their partial derivatives.

    Returns
    -------
    alpha_b, kappa_b, da_dby, da_dbz, dk_dby : ndarray, shape (...,)
    """
    b_y = np.asarray(b_y, float)
    b_z = np.asarray(b_z, float)
    s2 = 1.0 + b_y * b_y
    s = np.sqrt(s2)
    q = s2 + b_z * b_z
    kappa_b = -np.arctan(b_y)
    alpha_b = np.arctan2(-b_z, s)
    dk_dby = -1.0 / s2
    da_dby = b_z * b_y / (s * q)
    da_dbz = -s / q
    return alpha_b, kappa_b, da_dby, da_dbz, dk_dby


def base_frame(b_y, b_z):
    """``T`` (shape (..., 3, 3)) with ``T @ (1, b_y, b_z)`` along +x."""
    alpha_b, kappa_b = base_angles(b_y, b_z)[:2]
    return rot_y(-alpha_b) @ rot_z(kappa_b)


def geometry(theta, system: str):
    """Rotations and base of a model from its elements.

    Parameters
    ----------
    theta : ndarray, shape (..., 5)
    system : "independent" | "dependent"

    Returns
    -------
    R_l, R_r : ndarray, shape (..., 3, 3)
        Model vector = R @ (x, y, -f); in the dependent system the model frame is the
        left photo frame (R_l = I).
    b : ndarray, shape (..., 3)
        Base direction with b_x = 1 (not normalised).
    """
    theta = np.asarray(theta, float)
    z = np.zeros(theta.shape[:-1])
    if check_system(system) == "independent":
        R_l = soviet_matrix(theta[..., 0], z, theta[..., 1])
        R_r = soviet_matrix(theta[..., 2], theta[..., 3], theta[..., 4])
        b = np.stack([np.ones_like(z), z, z], -1)
    else:
        R_l = np.broadcast_to(np.eye(3), theta.shape[:-1] + (3, 3)).copy()
        R_r = soviet_matrix(theta[..., 0], theta[..., 1], theta[..., 2])
        b = np.stack([np.ones_like(z), theta[..., 3], theta[..., 4]], -1)
    return R_l, R_r, b


def dependent_to_independent(theta2):
    """2nd-system elements (..., 5) -> 1st-system elements (..., 5) of the same model."""
    theta2 = np.asarray(theta2, float)
    alpha_b, kappa_b = base_angles(theta2[..., 3], theta2[..., 4])[:2]
    T = rot_y(-alpha_b) @ rot_z(kappa_b)
    R_r = T @ soviet_matrix(theta2[..., 0], theta2[..., 1], theta2[..., 2])
    awk = matrix_to_soviet(R_r)
    return np.stack([alpha_b, kappa_b, awk[..., 0], awk[..., 1], awk[..., 2]], -1)


def independent_to_dependent(theta1):
    """1st-system elements (..., 5) -> 2nd-system elements (..., 5) of the same model.

    Raises
    ------
    ValueError
        If the base is perpendicular to the left photo's x axis (b_x = 0).
    """
    theta1 = np.asarray(theta1, float)
    z = np.zeros(theta1.shape[:-1])
    R_l = soviet_matrix(theta1[..., 0], z, theta1[..., 1])
    R_r = soviet_matrix(theta1[..., 2], theta1[..., 3], theta1[..., 4])
    Rt = np.swapaxes(R_l, -1, -2)
    awk = matrix_to_soviet(Rt @ R_r)
    b = Rt[..., :, 0]
    if np.any(np.abs(b[..., 0]) < 1e-12):
        raise ValueError("the base is perpendicular to the left photo's x axis: "
                         "no 2nd-system elements")
    return np.stack([awk[..., 0], awk[..., 1], awk[..., 2],
                     b[..., 1] / b[..., 0], b[..., 2] / b[..., 0]], -1)


def convert(theta, from_system: str, to_system: str):
    """Elements of a model in another system (identity when the systems agree)."""
    check_system(from_system)
    check_system(to_system)
    if from_system == to_system:
        return np.asarray(theta, float).copy()
    if from_system == "dependent":
        return dependent_to_independent(theta)
    return independent_to_dependent(theta)


def _opk_of(theta, system: str):
    """(omega, phi, kappa) in radians of the right photo relative to the left
    (``Rx Ry Rz``, :func:`aerotri.geometry.rotations.matrix_to_opk`) and b_y, b_z of the base in the
    left photo's frame (fractions of b_x), shape (5,)."""
    R_l, R_r, b = geometry(theta, system)
    opk = matrix_to_opk(R_l.T @ R_r)
    bl = R_l.T @ b
    return np.array([*opk, bl[1] / bl[0], bl[2] / bl[0]])


def photogrammetric_elements(result) -> tuple[dict, dict]:
    """The dependent elements as textbooks and RO test sets publish them.

    Parameters
    ----------
    result : aerotri.relative.ROResult
        An RO in either system.

    Returns
    -------
    elements, sigmas : dict
        ``omega_deg, phi_deg, kappa_deg`` of the right photo relative to the left
        (photogrammetric ``R = Rx(omega) Ry(phi) Rz(kappa)``, model vector = R (x, y, -f))
        and ``b_y_bx, b_z_bx``: the base in the left photo's frame as fractions of b_x
        (multiply by b_x for millimetres).  Sigmas by linear propagation of the RO's
        covariance (numerical Jacobian); NaN where the RO failed or has no covariance.
    """
    keys = ("omega_deg", "phi_deg", "kappa_deg", "b_y_bx", "b_z_bx")
    nan = dict.fromkeys(keys, float("nan"))
    system = result.system
    theta = (np.asarray(result.theta, float) if result.theta is not None
             else np.array([result.elements.get(k, np.nan) for k in NAMES[system]], float))
    if not result.ok or not np.all(np.isfinite(theta)):
        return nan, dict(nan)
    try:
        v = _opk_of(theta, system)
    except (ValueError, FloatingPointError):
        return nan, dict(nan)
    sig = np.full(5, np.nan)
    cov = result.covariance
    if cov is not None and np.shape(cov) == (5, 5) and np.all(np.isfinite(cov)):
        J = np.empty((5, 5))
        for j in range(5):
            h = np.zeros(5)
            h[j] = 1e-7
            J[:, j] = (_opk_of(theta + h, system) - _opk_of(theta - h, system)) / 2e-7
        sig = np.sqrt(np.maximum(np.diag(J @ np.asarray(cov, float) @ J.T), 0.0))
    scale = np.array([*(np.degrees(1.0),) * 3, 1.0, 1.0])
    return dict(zip(keys, v * scale)), dict(zip(keys, sig * scale))
