"""Image residuals where they were measured: the reprojection of aerotri.report.imagespace
against the adjustment's own residuals, the mean field against a loop, the photos drawn."""

from pathlib import Path

import numpy as np
import pytest

from aerotri.adjust.selfcal import Select, SelfCalOptions
from aerotri.io.reader import read_block
from aerotri.pipeline.block import run_block
from aerotri.report.image_plot import photos_to_draw, significant_cells
from aerotri.report.imagespace import ImageResiduals, image_residuals, mean_field, reprojection_mm
from aerotri.report.plot import nice_length

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def area5():
    b = read_block(ROOT / "sample_blocks" / "area5")
    return b, run_block(b)


def _kept_reprojection(run, block):
    res = image_residuals(run, block)
    ok = ~res.rejected
    photos = [res.photo_ids[i] for i in res.photo[ok]]
    points = [p for p, k in zip(res.point, ok) if k]
    return res, ok, reprojection_mm(run.result, block, photos, points, res.xy_mm[ok])


def test_reprojection_reproduces_the_adjustments_residuals(area5):
    block, run = area5
    res, ok, v = _kept_reprojection(run, block)
    assert len(res) == len(block.image) and res.rejected.sum() == len(run.result.rejected) == 2
    assert np.max(np.abs(v - res.v_mm[ok])) < 1e-9
    # a rejected observation gets a residual too, larger than the kept ones' spread
    rej = res.v_mm[res.rejected]
    assert np.all(np.isfinite(rej))
    assert np.min(np.hypot(*rej.T)) > 3 * np.sqrt(np.mean(res.v_mm[ok] ** 2))
    assert np.all(res.w[res.rejected] == [r.w for r in run.result.rejected])


def test_reprojection_with_self_calibration():
    block = read_block(ROOT / "sample_blocks" / "area1")
    spec = "brown:dc,dx0,dy0,k1,p1,b1"        # exact and displacement parameters, all kept
    run = run_block(block, calibrate=SelfCalOptions(spec, select=Select.FLAG))
    assert run.result.calibration and len(run.result.calibration[0].model) == 6
    res, ok, v = _kept_reprojection(run, block)
    assert np.max(np.abs(v - res.v_mm[ok])) < 1e-8


def test_mean_field_against_a_loop():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-90, 90, (500, 2))
    v = rng.normal(0, 0.01, (500, 2)) + 1e-4 * xy       # a scale error shows as a field
    centres, mean, count = mean_field(xy, v, (180.0, 180.0), bins=3, min_count=1)
    assert count.sum() == 500 and len(centres) == 9
    for c, m, n in zip(centres, mean, count):
        sel = (np.abs(xy[:, 0] - c[0]) <= 30) & (np.abs(xy[:, 1] - c[1]) <= 30)
        assert sel.sum() == n
        assert np.allclose(v[sel].mean(axis=0), m, atol=1e-15)
    # the corner cells point outwards (the scale error), and are significant
    sig = significant_cells(mean, count, v)
    corners = np.all(np.abs(centres) > 1, axis=1)
    assert np.all(np.sign(mean[corners]) == np.sign(centres[corners])) and sig[corners].all()
    assert not significant_cells(np.zeros((2, 2)), [10, 10], v).any()


def test_the_worst_photos_are_drawn():
    n = 40
    photo = np.repeat(np.arange(n), 5)
    v = np.zeros((len(photo), 2))
    v[:, 0] = 0.001 * (photo + 1)          # photo k has RMS (k+1) um
    res = ImageResiduals(tuple(f"p{i}" for i in range(n)), photo, ("q",) * len(photo),
                         ("c",) * len(photo), np.zeros_like(v), v,
                         np.zeros(len(photo), bool), np.zeros(len(photo)), {"c": (230, 230)})
    assert np.allclose(res.photo_rms_um(), np.arange(1, n + 1))
    assert list(photos_to_draw(res, 5)) == [39, 38, 37, 36, 35]
    assert list(photos_to_draw(res, 50)) == list(range(n))


def test_nice_length():
    assert nice_length(0.034) == 0.05 and nice_length(0.034, down=True) == 0.02
    assert nice_length(730, down=True) == 500 and nice_length(1000, down=True) == 1000
    assert nice_length(float("nan")) == 1.0


def test_control_plot_labels_the_largest_residuals_of_a_large_block(monkeypatch):
    # thousands of labels are unreadable (and took 24 s at 5,000 photos): beyond
    # MAX_CONTROL_LABELS the largest residuals and the suspects are labelled
    pytest.importorskip("matplotlib")
    import matplotlib.axes

    from aerotri.report import plot

    rng = np.random.default_rng(3)
    n = 400
    d = rng.normal(0, 0.02, (n, 3))
    d[7] = [0.5, 0.0, 0.3]                            # the largest residual
    suspect = np.zeros(n, bool)
    suspect[11] = True                                # a suspect with a small residual
    d[11] = 0.0
    labels = []
    orig = matplotlib.axes.Axes.annotate
    monkeypatch.setattr(matplotlib.axes.Axes, "annotate",
                        lambda self, text, *a, **k: labels.append(text) or orig(self, text,
                                                                                 *a, **k))
    png = plot.control_residuals_png(XY=rng.uniform(0, 1000, (n, 2)), dXYZ=d,
                                     points=[f"p{k}" for k in range(n)], suspect=suspect)
    assert png[:4] == b"\x89PNG"
    names = {t.split("\n")[0] for t in labels}
    assert len(names) == plot.MAX_CONTROL_LABELS + 1
    assert {"p7", "p11"} <= names
    labels.clear()
    plot.control_residuals_png(XY=rng.uniform(0, 1000, (20, 2)), dXYZ=d[:20],
                               points=[f"p{k}" for k in range(20)])
    assert len(labels) == 20                          # a small block: every point
