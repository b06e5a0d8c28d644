"""Self-calibration parameters in the conventional units: the closed form of
aerotri.report.calibration against the normalised model the bundle estimates."""

import numpy as np
import pytest

from aerotri.adjust.calibration import APFamily, APModel, corrections
from aerotri.report.calibration import (
    conventional,
    strong_correlations,
    with_conventional_units,
)
from aerotri.report.tables import format_calibration

NAMES = ("k1", "k2", "k3", "p1", "p2", "b1", "b2")


def _conventional_displacement(xy, K1, K2, K3, P1, P2, b1, b2):
    """Brown as PhotoModeler, Australis and DBAT write it (x, y, r in mm), written out
    here independently of aerotri.adjust.calibration."""
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = K1 * r2 + K2 * r2 ** 2 + K3 * r2 ** 3
    dx = x * radial + P1 * (r2 + 2 * x * x) + 2 * P2 * x * y + b1 * x + b2 * y
    dy = y * radial + 2 * P1 * x * y + P2 * (r2 + 2 * y * y)
    return np.column_stack([dx, dy])


@pytest.mark.parametrize("r0", [90.0, 100.0, 127.3])
def test_both_distortion_formulas_agree_on_sample_radii(r0):
    rng = np.random.default_rng(7)
    model = APModel(APFamily.BROWN, NAMES, f_mm=153.0, r0_mm=r0)
    value = rng.normal(0, 1, len(NAMES)) * np.array([1e-4, 1e-4, 1e-5, 1e-5, 1e-5,
                                                     1e-4, 1e-4])
    conv = {n: conventional(n, v, abs(v) / 3, r0_mm=r0, f_mm=153.0) for n, v in
            zip(NAMES, value)}
    assert [conv[n]["name"] for n in NAMES] == ["K1", "K2", "K3", "P1", "P2", "b1", "b2"]
    assert [conv[n]["unit"] for n in NAMES] == ["mm^-2", "mm^-4", "mm^-6", "mm^-1",
                                                "mm^-1", "dimensionless", "dimensionless"]
    # points on radii 0..150 mm in every direction
    radii = np.linspace(0.0, 150.0, 16)
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    xy = np.array([[r * np.cos(a), r * np.sin(a)] for r in radii for a in ang])
    normalised = corrections(value, xy, model)
    mm = _conventional_displacement(xy, *(conv[n]["value"] for n in NAMES))
    assert np.max(np.abs(normalised - mm)) < 1e-12 * max(1.0, np.max(np.abs(normalised)))
    # the sigmas scale as the values
    for n in NAMES:
        assert conv[n]["sigma"] == pytest.approx(abs(conv[n]["value"]) / 3, rel=1e-12)
    assert conv["k1"]["value"] == pytest.approx(value[0] / r0 ** 2, rel=1e-15)
    assert conv["k3"]["value"] == pytest.approx(value[2] / r0 ** 6, rel=1e-15)
    assert conv["p2"]["value"] == pytest.approx(value[4] / r0, rel=1e-15)


def test_principal_distance_and_point_in_mm():
    c = conventional("dc", 0.012, 0.003, r0_mm=100, f_mm=152.8, principal_point_mm=(0.01, -0.02))
    assert c == {"name": "c", "unit": "mm", "value": pytest.approx(152.812), "sigma": 0.003}
    x0 = conventional("dx0", -0.004, 0.001, r0_mm=100, f_mm=152.8,
                      principal_point_mm=(0.01, -0.02))
    y0 = conventional("dy0", 0.005, 0.001, r0_mm=100, f_mm=152.8,
                      principal_point_mm=(0.01, -0.02))
    assert (x0["name"], x0["value"]) == ("x0", pytest.approx(0.006))
    assert (y0["name"], y0["value"]) == ("y0", pytest.approx(-0.015))
    e = conventional("e3", 0.002, 0.001, r0_mm=100, f_mm=152.8)
    assert e == {"name": "e3", "unit": "mm", "value": 0.002, "sigma": 0.001}
    assert conventional("k1", None, None, r0_mm=100, f_mm=1)["value"] is None


def _entry():
    corr = [[1.0, 0.95, 0.1], [0.95, 1.0, -0.2], [0.1, -0.2, 1.0]]
    params = [{"name": n, "unit": u, "value": v, "sigma": s, "t": v / s, "prior_sigma": 1.0,
               "max_corr_ap": 0.95, "max_corr_ap_with": "k2", "max_corr_eo": 0.3,
               "max_corr_eo_with": "Z0 1001", "flag": ""}
              for n, u, v, s in (("k1", "1", 1.719e-05, 3.9e-06), ("k2", "1", 2e-6, 1e-6),
                                 ("b1", "1", 9e-5, 2e-5))]
    return {"camera": "rmk", "model": "brown", "f_apriori_mm": 153.0, "r0_mm": 90.0,
            "b_mm": 72.0, "principal_distance_mm": 153.0, "principal_distance_sigma_mm": None,
            "parameters": params, "correlation": corr,
            "dropped": [{"name": "p1", "unit": "1", "value": 1e-6, "sigma": 1e-5, "t": 0.1,
                         "reason": "insignificant"}]}


def test_the_unit_1_is_gone_and_strong_correlations_are_listed():
    e = with_conventional_units(_entry())
    assert all(p["unit"] != "1" for p in e["parameters"] + e["dropped"])
    k1 = e["parameters"][0]
    assert k1["conventional"]["unit"] == "mm^-2"
    assert k1["conventional"]["value"] == pytest.approx(1.719e-05 / 90 ** 2)
    assert e["dropped"][0]["conventional"]["name"] == "P1"
    assert e["strong_correlations"] == [{"a": "k1", "b": "k2", "rho": 0.95}]
    assert strong_correlations(["a", "b"], [[1, -0.93], [-0.93, 1]])[0]["rho"] == -0.93
    assert strong_correlations(["a", "b"], [[1, 0.9], [0.9, 1]]) == []
    text = format_calibration([e])
    assert " 1 " not in text and "mm^-2" in text and "k1/k2 +0.95" in text
