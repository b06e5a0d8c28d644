"""aerotri measure and aerotri block on rendered photographs with known orientations.

Ten 480 x 360 photos of a textured terrain (two strips, :mod:`synthetic_images`), their
EXIF GPS exact with a declared 5 cm accuracy: the measured image points must agree with
the true orientations to a fraction of a pixel, and the block adjusted with the defaults
(GNSS datum, the uncalibrated camera self-calibrated and its parameters dropped as
insignificant) must recover the true photo centres and put the tie points on the true
terrain within the sigmas it predicts.
"""

from __future__ import annotations

import numpy as np
import pytest

PIL = pytest.importorskip("PIL")
pycolmap = pytest.importorskip("pycolmap")
if not all(hasattr(pycolmap, n) for n in ("extract_features", "match_image_pairs")):
    pytest.skip("pycolmap lacks extract_features / match_image_pairs", allow_module_level=True)

from synthetic_images import make_scene, write_photos  # noqa: E402

from aerotri.io.reader import read_block  # noqa: E402
from aerotri.measure.options import MeasureOptions  # noqa: E402
from aerotri.measure.run import measure  # noqa: E402
from aerotri.pipeline.block import run_block  # noqa: E402


@pytest.fixture(scope="module")
def adjusted(tmp_path_factory):
    scene = make_scene()
    photos = tmp_path_factory.mktemp("photos")
    write_photos(scene, photos)
    out = tmp_path_factory.mktemp("out") / "block"
    res = measure(photos, out, MeasureOptions(points="gruber:9"))
    block = read_block(out)
    run = run_block(block, covariance="all")
    return scene, res, block, run, run.report(block)


def _triangulate(scene, block, rows):
    """Each point of ``rows`` (observation indices) intersected with the TRUE poses:
    (point indices, XYZ (m, 3)); least squares of the ray distances, one solve a point."""
    img = block.image
    index = {p: i for i, p in enumerate(scene.photo_ids)}
    ph = np.array([index[img.photo_ids[k]] for k in img.photo_idx[rows]])
    xy = block.image_xy_reduced(rows)
    d = np.einsum("nij,nj->ni", scene.R[ph], np.column_stack([xy, np.full(len(xy),
                                                                         -scene.f_mm)]))
    d /= np.linalg.norm(d, axis=1)[:, None]
    P = np.eye(3) - d[:, :, None] * d[:, None, :]             # projector off each ray
    pts, inv = np.unique(img.point_idx[rows], return_inverse=True)
    A = np.zeros((len(pts), 3, 3))
    b = np.zeros((len(pts), 3))
    np.add.at(A, inv, P)
    np.add.at(b, inv, np.einsum("nij,nj->ni", P, scene.C_m[ph]))
    return pts, np.linalg.solve(A, b[..., None])[..., 0], inv, ph, xy


def test_the_photos_form_one_block_with_every_model_filled(adjusted):
    scene, res, block, run, _ = adjusted
    assert sorted(block.image.photo_ids) == sorted(scene.photo_ids)
    assert res.components == 1 and res.models == 8
    assert [sorted(s.photos) for s in block.strips] == [sorted(s) for s in scene.strips]
    assert res.models_complete["9"] == 8
    cam = next(iter(block.cameras.values()))
    assert not cam.calibrated and cam.f_mm == pytest.approx(8.0)
    assert cam.model.pixel_size_mm == pytest.approx(0.01)


def test_measured_points_fit_the_true_orientations_to_a_tenth_of_a_pixel(adjusted):
    scene, _, block, run, _ = adjusted
    rejected = {(r.photo, r.point) for r in run.result.rejected}
    img = block.image
    kept = np.array([(img.photo_ids[a], img.point_ids[b]) not in rejected
                     and img.point_ids[b] in set(run.result.network.point_ids)
                     for a, b in zip(img.photo_idx, img.point_idx)])
    pts, X, inv, ph, xy = _triangulate(scene, block, np.flatnonzero(kept))
    v = np.einsum("nji,nj->ni", scene.R[ph], X[inv] - scene.C_m[ph])   # photo frame
    xy_true = -scene.f_mm * v[:, :2] / v[:, 2:3]
    e_px = (xy - xy_true) / scene.pixel_mm
    rms = float(np.sqrt(np.mean(e_px ** 2)))
    # SIFT on these textures: about 0.05 px; a half-pixel convention error would be 0.5
    assert rms < 0.15, rms
    assert np.percentile(np.abs(e_px), 99) < 0.5
    # and the truth-intersected points lie on the rendered terrain (to a few cm)
    dz = X[:, 2] - scene.terrain_z(X[:, 0], X[:, 1])
    assert abs(float(np.median(dz))) < 0.03 and np.percentile(np.abs(dz), 90) < 0.15


def test_the_adjusted_block_recovers_the_truth_within_its_sigmas(adjusted):
    scene, _, _, run, rep = adjusted
    assert run.verdict.ok and run.result.converged
    assert "selfcal.auto" in [w.code for w in run.initial_warnings]
    # the measurement is better than the 0.5 px the block declares
    assert 0.1 < run.result.sigma0 < 0.6
    truth = dict(zip(scene.photo_ids, scene.C_m))
    d = np.array([[p["X_m"], p["Y_m"], p["Z_m"]] - truth[p["photo"]] for p in rep["photos"]])
    s = np.array([[p["sX_m"], p["sY_m"], p["sZ_m"]] for p in rep["photos"]])
    assert len(d) == 10 and np.all(np.abs(d) < 3.5 * s), np.abs(d / s).max()
    assert np.all(s < 0.05)                  # the GNSS datum of 5 cm, at most
    pts = [p for p in rep["points"] if p["rays"] >= 2]
    X = np.array([[p["X_m"], p["Y_m"], p["Z_m"]] for p in pts])
    sz = np.array([p["sZ_m"] for p in pts], float)
    dz = X[:, 2] - scene.terrain_z(X[:, 0], X[:, 1])
    z = dz / sz
    assert len(pts) > 60
    assert np.mean(np.abs(z) < 3.0) > 0.95, np.sort(np.abs(z))[-5:]
    # the sigmas are not inflated: the errors use a good share of them
    assert 0.3 < float(np.sqrt(np.mean(z ** 2))) < 1.5
