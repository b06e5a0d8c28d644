"""BAL: the real Dubrovnik cut-outs (counts, the file's own reprojection, the frame
conversion) and the Rodrigues conversions."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REALDATA

from aerotri.cli.main import cli
from aerotri.exchange.bal import import_bal, read_bal, residuals_px
from aerotri.geometry.rotations import matrix_to_rotvec, opk_to_matrix, rotvec_to_matrix
from aerotri.io import read_block

BAL = REALDATA / "gtsam_bal_dubrovnik"
needs_bal = pytest.mark.skipif(not BAL.is_dir(), reason=f"BAL data not found at {BAL}")

# (file, cameras, points, observations, initial cost 1/2 sum r^2 px^2 from PROVENANCE.md)
CASES = [("dubrovnik-1-1-pre.txt", 1, 1, 1, 63.3164),
         ("dubrovnik-3-7-pre.txt", 3, 7, 19, 2764.2199844),
         ("dubrovnik-3-7-18-pre.txt", 3, 7, 18, 2753.1739468)]


def test_rodrigues_roundtrip():
    rng = np.random.default_rng(2)
    R = opk_to_matrix(*rng.uniform(-np.pi, np.pi, (3, 100)))
    np.testing.assert_allclose(rotvec_to_matrix(matrix_to_rotvec(R)), R, atol=1e-14)
    r = np.array([[np.pi, 0, 0], [0, 0, 0], [1e-9, -2e-9, 0], [0.3, -2.0, 1.0]])
    np.testing.assert_allclose(matrix_to_rotvec(rotvec_to_matrix(r)), r, atol=1e-14)
    # Rodrigues r = angle * axis: a quarter turn about z maps x to y
    np.testing.assert_allclose(rotvec_to_matrix([0, 0, np.pi / 2]) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-15)


@needs_bal
@pytest.mark.parametrize("name,n_cam,n_pts,n_obs,cost", CASES)
def test_dubrovnik_counts_and_cost(name, n_cam, n_pts, n_obs, cost):
    prob = read_bal(BAL / name)
    assert (len(prob.cameras), len(prob.points), len(prob.camera_idx)) == (n_cam, n_pts, n_obs)
    r = residuals_px(prob)
    assert 0.5 * np.sum(r ** 2) == pytest.approx(cost, rel=1e-6)


@needs_bal
def test_dubrovnik_residuals_band_and_sign():
    """"pre" means before the adjustment: the stored parameters reproject to 12 px RMS
    (34.5 px at most) on dubrovnik-3-7, not to the noise; the published single residual of
    dubrovnik-1-1 pins the signs of the convention."""
    r = residuals_px(read_bal(BAL / "dubrovnik-1-1-pre.txt"))
    np.testing.assert_allclose(r[0], [-8.0134, 7.9005], atol=1e-4)
    r = residuals_px(read_bal(BAL / "dubrovnik-3-7-pre.txt"))
    rms = np.sqrt(np.mean(r ** 2))
    assert 11.5 < rms < 12.5 and np.abs(r).max() < 35.0


@needs_bal
def test_dubrovnik_import_in_aerotri_frames(tmp_path):
    """The imported block reprojects in aerotri's collinearity exactly as BAL's camera does
    without distortion, and its image coordinates are the observations undistorted."""
    prob = read_bal(BAL / "dubrovnik-3-7-pre.txt")
    res = CliRunner().invoke(cli, ["import", "bal", str(BAL / "dubrovnik-3-7-pre.txt"),
                                   str(tmp_path / "b"), "--pixel-size-um", "5"])
    assert res.exit_code == 0, res.output
    blk = read_block(tmp_path / "b")
    assert len(blk.photos) == 3 and len(blk.image) == 19 and len(blk.cameras) == 3
    pix = 0.005
    e = blk.exterior
    for i in range(3):
        k = e.get(str(i))
        R, C = opk_to_matrix(*e.opk_rad[k]), e.XYZ_m[k]
        rows = blk.image.rows_of_photo(str(i))
        pts = np.array([int(blk.image.point_ids[j]) for j in blk.image.point_idx[rows]])
        v = (prob.points[pts] - C) @ R
        f_mm = blk.camera_of(str(i)).f_mm
        xy = -f_mm * v[:, :2] / v[:, 2:]
        cam = prob.cameras[i]
        P = prob.points[pts] @ rotvec_to_matrix(cam[:3]).T + cam[3:6]
        np.testing.assert_allclose(xy, -cam[6] * pix * P[:, :2] / P[:, 2:], atol=1e-9)
        # distorting the imported coordinates gives the observations back
        p = blk.image.xy_mm[rows] / f_mm
        r2 = np.sum(p ** 2, axis=1, keepdims=True)
        uv = cam[6] * (1 + cam[7] * r2 + cam[8] * r2 ** 2) * p
        sel = prob.camera_idx == i
        obs = {int(j): u for j, u in zip(prob.point_idx[sel], prob.xy_px[sel])}
        np.testing.assert_allclose(uv, [obs[j] for j in pts], atol=1e-9)


@needs_bal
def test_dubrovnik_reexport_keeps_residuals(tmp_path):
    """import then export: the BAL written has no distortion, the same cameras and points,
    and the residuals of the file's own parameters change only by the distortion model."""
    imp = import_bal(BAL / "dubrovnik-3-7-pre.txt")
    assert len(imp.point_ids) == 7
    runner = CliRunner()
    assert runner.invoke(cli, ["import", "bal", str(BAL / "dubrovnik-3-7-pre.txt"),
                               str(tmp_path / "b")]).exit_code == 0
    res = runner.invoke(cli, ["export", "bal", str(tmp_path / "b"), str(tmp_path / "x.bal")])
    assert res.exit_code == 0, res.output
    a, b = read_bal(BAL / "dubrovnik-3-7-pre.txt"), read_bal(tmp_path / "x.bal")
    assert (len(b.cameras), len(b.points), len(b.camera_idx)) == (3, 7, 19)
    np.testing.assert_allclose(b.cameras[:, :7], a.cameras[:, :7], rtol=1e-12, atol=1e-12)
    assert np.all(b.cameras[:, 7:] == 0)
    ra, rb = residuals_px(a), residuals_px(b)
    assert np.sqrt(np.mean(rb ** 2)) == pytest.approx(np.sqrt(np.mean(ra ** 2)), rel=0.05)


def test_cameras_grouped_by_f_k1_k2_not_f_alone(tmp_path):
    """Two of Dubrovnik's three cameras given one f and k1, k2: they share a camera; the
    third with that f but its own k1 is another lens (grouping by f alone merged it)."""
    tok = (BAL / "dubrovnik-3-7-pre.txt").read_text().split()
    n_cam, n_pts, n_obs = map(int, tok[:3])
    c0 = 3 + 4 * n_obs                                 # 9 parameters per camera from here
    f, k1, k2 = tok[c0 + 6:c0 + 9]
    tok[c0 + 15:c0 + 18] = [f, k1, k2]
    tok[c0 + 24:c0 + 27] = [f, repr(float(k1) * 1.5 + 1e-3), k2]
    out = [" ".join(tok[:3])] + [" ".join(tok[3 + 4 * i:7 + 4 * i]) for i in range(n_obs)]
    out += tok[c0:]
    path = tmp_path / "three.txt"
    path.write_text("\n".join(out))
    blk = import_bal(path).block
    cam = [blk.photo_camera[p] for p in blk.photos]
    assert cam[0] == cam[1] != cam[2] and len(blk.cameras) == 2
