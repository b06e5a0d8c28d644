"""Rotation conversions of the exchange formats, as properties (Hypothesis), and the
format details a foreign file may use."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner
from exchange_blocks import demo_with_truth
from hypothesis import given, settings
from hypothesis import strategies as st

from aerotri.cli.main import cli
from aerotri.exchange.colmap import P_PHOTO_TO_CAM, read_colmap_text
from aerotri.geometry.rotations import (
    matrix_to_opk,
    matrix_to_quat,
    matrix_to_rotvec,
    nearest_rotation,
    opk_to_matrix,
    quat_to_matrix,
    rotvec_to_matrix,
    wrap_angle,
)
from aerotri.io import read_block

angle = st.floats(-np.pi, np.pi, allow_nan=False)
tilt = st.floats(-1.5, 1.5, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(angle, tilt, angle)
def test_opk_through_colmap_quaternion(omega, phi, kappa):
    R = opk_to_matrix(omega, phi, kappa)
    q = matrix_to_quat(P_PHOTO_TO_CAM @ R.T)
    assert abs(np.linalg.norm(q) - 1) < 1e-15 and q[0] >= 0
    back = quat_to_matrix(q).T @ P_PHOTO_TO_CAM
    np.testing.assert_allclose(back, R, atol=1e-14)
    assert np.max(np.abs(wrap_angle(matrix_to_opk(back) - [omega, phi, kappa]))) < 1e-9


@settings(max_examples=200, deadline=None)
@given(angle, tilt, angle)
def test_opk_through_bal_rodrigues(omega, phi, kappa):
    R = opk_to_matrix(omega, phi, kappa)
    r = matrix_to_rotvec(R.T)
    assert np.linalg.norm(r) <= np.pi + 1e-12
    np.testing.assert_allclose(rotvec_to_matrix(r).T, R, atol=1e-14)


@settings(max_examples=100, deadline=None)
@given(angle, tilt, angle, st.integers(0, 2 ** 31))
def test_nearest_rotation_undoes_rounding(omega, phi, kappa, seed):
    R = opk_to_matrix(omega, phi, kappa)
    A = np.round(R, 12) + np.random.default_rng(seed).uniform(-5e-13, 5e-13, (3, 3))
    np.testing.assert_allclose(nearest_rotation(A), R, atol=2e-12)


def test_patb_photo_record_without_camera_constant(tmp_path):
    src = demo_with_truth(tmp_path)
    runner = CliRunner()
    assert runner.invoke(cli, ["export", "patb", str(src), str(tmp_path / "p")]).exit_code == 0
    im = tmp_path / "p" / "image.im"
    im.write_text(im.read_text().replace("   100.000000000\n", "\n"))
    res = runner.invoke(cli, ["import", "patb", str(tmp_path / "p"), str(tmp_path / "a")])
    assert res.exit_code == 1 and "--camera-constant-mm" in res.output
    res = runner.invoke(cli, ["import", "patb", str(tmp_path / "p"), str(tmp_path / "a"),
                              "--camera-constant-mm", "100"])
    assert res.exit_code == 0, res.output
    assert read_block(tmp_path / "a").cameras["camera"].f_mm == 100.0


def test_patb_micrometres(tmp_path):
    src = demo_with_truth(tmp_path)
    runner = CliRunner()
    runner.invoke(cli, ["export", "patb", str(src), str(tmp_path / "p")])
    im = tmp_path / "p" / "image.im"
    out = []
    for ln in im.read_text().splitlines():
        t = ln.split()
        out.append(f"{t[0]} {float(t[1]) * 1000!r} {float(t[2]) * 1000!r}" if len(t) == 3
                   else ln)
    im.write_text("\n".join(out) + "\n")
    res = runner.invoke(cli, ["import", "patb", str(tmp_path / "p"), str(tmp_path / "a"),
                              "--units", "um"])
    assert res.exit_code == 0, res.output
    a, b = read_block(src).image, read_block(tmp_path / "a").image
    ta = {(a.photo_ids[i], a.point_ids[j]): v for i, j, v in zip(a.photo_idx, a.point_idx,
                                                                 a.xy_mm)}
    for i, j, v in zip(b.photo_idx, b.point_idx, b.xy_mm):
        np.testing.assert_allclose(v, ta[(b.photo_ids[i], b.point_ids[j])], atol=1e-9)


def test_colmap_image_name_with_blanks(tmp_path):
    m = tmp_path / "m"
    m.mkdir()
    (m / "cameras.txt").write_text("1 PINHOLE 100 100 50 50 50 50\n")
    (m / "images.txt").write_text("1 1 0 0 0 0 0 5 1 my photo 01.tif\n10 10 1\n"
                                  "2 1 0 0 0 1 0 5 1 b.tif\n20 10 1\n")
    (m / "points3D.txt").write_text("1 0 0 0 0 0 0 0 1 0 2 0\n")
    assert read_colmap_text(m).names == ("my photo 01.tif", "b.tif")
