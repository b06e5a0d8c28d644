"""Self-calibration parameters in the conventional units, beside the normalised ones.

The bundle estimates Brown's parameters normalised by the reference radius r0
(:mod:`aerotri.adjust.calibration`: ``u = x / r0``, ``rho = r / r0``), which keeps the
normal equations well scaled but cannot be compared with PhotoModeler, Australis or DBAT.
Their model, with x, y, r in mm::

    dx = x (K1 r^2 + K2 r^4 + K3 r^6) + P1 (r^2 + 2 x^2) + 2 P2 x y + b1 x + b2 y
    dy = y (K1 r^2 + K2 r^4 + K3 r^6) + 2 P1 x y + P2 (r^2 + 2 y^2)

is the same displacement when ``K1 = k1 / r0^2`` (mm^-2), ``K2 = k2 / r0^4`` (mm^-4),
``K3 = k3 / r0^6`` (mm^-6), ``P1 = p1 / r0``, ``P2 = p2 / r0`` (mm^-1); b1 (affinity) and
b2 (shear) are dimensionless in both; ``dc``, ``dx0``, ``dy0`` give the principal
distance ``c = f + dc`` and the principal point ``x0 + dx0``, ``y0 + dy0`` (mm).  Ebner's
parameters are mm already (the size of each term at one grid spacing b).  Sigmas scale
with their values; t and the correlations do not change.  Only the reporting converts:
the estimation is untouched.
"""

from __future__ import annotations

import math

CONVENTIONAL = {"k1": ("K1", "mm^-2", 2), "k2": ("K2", "mm^-4", 4), "k3": ("K3", "mm^-6", 6),
                "p1": ("P1", "mm^-1", 1), "p2": ("P2", "mm^-1", 1),
                "b1": ("b1", "dimensionless", 0), "b2": ("b2", "dimensionless", 0)}
"""Normalised Brown parameter -> (conventional name, unit, power of r0 it is divided by)."""

NORMALISED_UNIT = {"k1": "normalised by r0", "k2": "normalised by r0",
                   "k3": "normalised by r0", "p1": "normalised by r0",
                   "p2": "normalised by r0", "b1": "dimensionless", "b2": "dimensionless"}
"""Unit shown for the normalised value of each (aerotri.adjust.calibration.UNITS says "1")."""

STRONG_CORRELATION = 0.9
"""|rho| above which a correlation is listed among the strong ones."""


def conventional(name: str, value, sigma, *, r0_mm: float, f_mm: float,
                 principal_point_mm=(0.0, 0.0)) -> dict:
    """The conventional form of one parameter: ``{"name", "unit", "value", "sigma"}``.

    ``dc`` becomes the principal distance c (f + dc), ``dx0``/``dy0`` the principal point
    (a priori + shift); Ebner's e1..e12 stay (mm at one grid spacing)."""
    def num(x):
        return None if x is None or not math.isfinite(float(x)) else float(x)

    v, s = num(value), num(sigma)
    if name in CONVENTIONAL:
        conv, unit, power = CONVENTIONAL[name]
        k = float(r0_mm) ** power
        return {"name": conv, "unit": unit, "value": None if v is None else v / k,
                "sigma": None if s is None else s / k}
    base = {"dc": ("c", f_mm), "dx0": ("x0", principal_point_mm[0]),
            "dy0": ("y0", principal_point_mm[1])}
    if name in base:
        conv, a_priori = base[name]
        return {"name": conv, "unit": "mm", "value": None if v is None else a_priori + v,
                "sigma": s}
    return {"name": name, "unit": "mm", "value": v, "sigma": s}


def strong_correlations(names, correlation, limit: float = STRONG_CORRELATION) -> list[dict]:
    """Pairs of parameters with |rho| > ``limit``: ``[{"a", "b", "rho"}]``, strongest
    first."""
    out = []
    for i, a in enumerate(names):
        for j in range(i + 1, len(names)):
            rho = correlation[i][j]
            if rho is not None and math.isfinite(rho) and abs(rho) > limit:
                out.append({"a": a, "b": names[j], "rho": float(rho)})
    return sorted(out, key=lambda d: -abs(d["rho"]))


def with_conventional_units(entry: dict, principal_point_mm=(0.0, 0.0)) -> dict:
    """A camera's calibration entry (``CameraCalibration.as_dict``) with, per parameter
    and per dropped parameter, its ``conventional`` form, the normalised unit named (not
    "1"), and the camera's ``strong_correlations`` (|rho| > 0.9 between parameters; a
    parameter's largest with the exterior orientation is ``max_corr_eo``)."""
    out = dict(entry)
    kw = {"r0_mm": entry["r0_mm"], "f_mm": entry["f_apriori_mm"],
          "principal_point_mm": principal_point_mm}
    params = []
    for p in entry["parameters"]:
        q = dict(p, unit=NORMALISED_UNIT.get(p["name"], p["unit"]))
        q["conventional"] = conventional(p["name"], p["value"], p["sigma"], **kw)
        params.append(q)
    out["parameters"] = params
    out["dropped"] = [dict(d, unit=NORMALISED_UNIT.get(d["name"], d.get("unit")),
                           conventional=conventional(d["name"], d.get("value"),
                                                     d.get("sigma"), **kw))
                      for d in entry.get("dropped", ())]
    out["strong_correlations"] = strong_correlations([p["name"] for p in entry["parameters"]],
                                                     entry.get("correlation") or [])
    out["principal_point_apriori_mm"] = [float(principal_point_mm[0]),
                                         float(principal_point_mm[1])]
    return out
