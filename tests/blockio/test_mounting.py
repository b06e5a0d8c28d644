"""The camera's mounting rotation (block.toml ``mounting_kappa_deg``, issue 26 item 4):
pixels go in as measured by a camera turned in its mount, and the block adjusts as the
unturned one."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from aerotri.block import Block, ImageObservations
from aerotri.cli.main import cli
from aerotri.io import read_block, write_block
from aerotri.pipeline.block import run_block
from aerotri.simulation import SimulationConfig, simulate

PP_MM = (0.012, -0.021)        # a principal point off the origin: the turn is about it


def _rot(deg):
    k = math.radians(deg)
    return np.array([[math.cos(k), -math.sin(k)], [math.sin(k), math.cos(k)]])


@pytest.fixture(scope="module")
def sim():
    # a non-square frame: the long side along x, the flight along x
    return simulate(SimulationConfig(seed=3, n_strips=3, photos_per_strip=5, n_check=6,
                                     format_mm=(180.0, 160.0)))


def _as_mounted(blk: Block, deg: float) -> Block:
    """The block as a camera turned by ``deg`` in its mount measures it: the coordinates
    in the camera's frame, ``R(deg)^T`` of the photo frame's, plus the principal point."""
    cam = blk.cameras["camera"]
    turned = replace(cam, x0_mm=PP_MM[0], y0_mm=PP_MM[1],
                     format_mm=cam.format_mm if deg % 180 == 0 else cam.format_mm[::-1],
                     mounting_kappa_rad=math.radians(deg))
    xy = blk.image_xy_reduced() @ _rot(deg) + np.array(PP_MM)   # row-wise R^T xy
    img = blk.image
    obs = ImageObservations(img.photo_ids, img.point_ids, img.photo_idx, img.point_idx, xy)
    return replace(blk, cameras={"camera": turned}, image=obs)


@pytest.mark.parametrize("deg", [90.0, 180.0, 270.0, -90.0, 33.0])
def test_turned_coordinates_read_back_as_the_photo_frame(tmp_path, sim, deg):
    write_block(_as_mounted(sim.block, deg), tmp_path)
    text = (tmp_path / "block.toml").read_text()
    assert f"mounting_kappa_deg = {deg!r}" in text
    blk = read_block(tmp_path)
    assert blk.cameras["camera"].mounting_kappa_rad == pytest.approx(math.radians(deg),
                                                                     abs=1e-15)
    # as measured in the file: not the photo frame (the test can fail)
    assert np.abs(blk.image.xy_mm - sim.block.image.xy_mm).max() > 1.0
    # equal but for the rounding of adding and subtracting the principal point
    np.testing.assert_allclose(blk.image_xy_reduced(), sim.block.image_xy_reduced(),
                               rtol=0, atol=1e-13)
    # written back as read: the key and the coordinates as measured
    write_block(blk, tmp_path / "again")
    assert (tmp_path / "again" / "block.toml").read_text() == text
    assert read_block(tmp_path / "again").equals(blk)


def test_a_mounting_rotation_must_be_a_number(tmp_path, sim):
    write_block(_as_mounted(sim.block, 90.0), tmp_path)
    toml = tmp_path / "block.toml"
    toml.write_text(toml.read_text().replace("mounting_kappa_deg = 90.0",
                                             'mounting_kappa_deg = "90"'))
    with pytest.raises(ValueError, match="mounting_kappa_deg"):
        read_block(tmp_path)


def test_info_accepts_a_turned_camera_and_refuses_it_unturned(tmp_path, sim):
    """Without the key, the strips run along image y and info refuses them (x and y
    swapped); with it, the same pixels pass."""
    write_block(_as_mounted(sim.block, 90.0), tmp_path / "turned")
    res = CliRunner().invoke(cli, ["info", str(tmp_path / "turned")])
    assert res.exit_code == 0, res.output
    assert "along image y" not in res.output
    assert "mounted turned 90 deg" in res.output
    toml = tmp_path / "turned" / "block.toml"
    toml.write_text(toml.read_text().replace("mounting_kappa_deg = 90.0\n", ""))
    res = CliRunner().invoke(cli, ["info", str(tmp_path / "turned")])
    assert res.exit_code == 1
    assert "runs along image y" in res.output


def test_turned_block_adjusts_as_the_unturned(tmp_path, sim):
    """The whole pipeline (relative orientation, chaining, bundle) on the pixels of a
    camera turned 90 degrees gives the unturned block's result."""
    write_block(sim.block, tmp_path / "plain")
    write_block(_as_mounted(sim.block, 90.0), tmp_path / "turned")
    runs = [run_block(read_block(tmp_path / d)) for d in ("plain", "turned")]
    a, b = (r.result for r in runs)
    assert all(r.verdict.ok for r in runs)
    assert a.n_observations == b.n_observations
    assert a.sigma0 == pytest.approx(b.sigma0, rel=1e-6)
    na, nb = a.network, b.network
    assert na.point_ids == nb.point_ids and na.photo_ids == nb.photo_ids
    np.testing.assert_allclose(na.XYZ_m, nb.XYZ_m, rtol=0, atol=1e-6)
    np.testing.assert_allclose(na.C_m, nb.C_m, rtol=0, atol=1e-6)
    np.testing.assert_allclose(na.R_photo_to_frame, nb.R_photo_to_frame, rtol=0, atol=1e-9)
    # the residuals are in the photo frame in both
    np.testing.assert_allclose(a.residuals, b.residuals, rtol=0, atol=1e-9)
    np.testing.assert_allclose(runs[0].check.dXYZ_m, runs[1].check.dXYZ_m, rtol=0, atol=1e-6)


def _colmap_errors_px(tmp_path, blk, truth, name):
    """Reprojection error of every exported observation, as pycolmap computes it from the
    exported cameras, poses and points (pixels, sorted)."""
    pycolmap = pytest.importorskip("pycolmap")
    from aerotri.exchange import Oriented
    from aerotri.exchange.colmap import export_colmap

    ori = Oriented(blk, truth.photo_ids, truth.R_photo_to_ground, truth.C_m, truth.point_ids,
                   truth.XYZ_m, "sim")
    export_colmap(ori, tmp_path / name)
    rec = pycolmap.Reconstruction()
    rec.read_text(str(tmp_path / name))
    err = []
    for im in rec.images.values():
        cam = rec.cameras[im.camera_id]
        T = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world
        for p2 in im.points2D:
            if p2.has_point3D():
                uv = cam.img_from_cam(T * rec.points3D[p2.point3D_id].xyz)
                err.append(float(np.hypot(*(uv - p2.xy))))
    return np.sort(err)


def test_colmap_export_of_a_turned_camera_keeps_the_geometry(tmp_path, sim):
    """COLMAP gets the pixels as measured, so its camera rotation carries the mounting:
    the exported model reprojects as the unturned block's (a photo rotation without the
    mounting would miss by the whole image)."""
    plain = _colmap_errors_px(tmp_path, sim.block, sim.truth, "plain")
    turned = _colmap_errors_px(tmp_path, _as_mounted(sim.block, 90.0), sim.truth,
                               "turned")
    assert len(plain) == len(turned) == len(sim.block.image)
    assert plain.max() < 5.0                                     # pixels of 10 um: noise
    np.testing.assert_allclose(turned, plain, rtol=0, atol=1e-6)


def test_frame_extent_along_the_photo_axes(sim):
    cam = _as_mounted(sim.block, 90.0).cameras["camera"]
    assert cam.format_mm == (160.0, 180.0)                # the camera's own: turned
    assert cam.photo_format_mm == pytest.approx((180.0, 160.0), abs=1e-12)
    oblique = replace(cam, mounting_kappa_rad=math.radians(30.0))
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    assert oblique.photo_format_mm == pytest.approx((c * 160 + s * 180, s * 160 + c * 180))
