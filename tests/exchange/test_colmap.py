"""COLMAP: the axis flip checked by reprojection; pycolmap reads what we write and we read
what pycolmap writes (text and binary)."""

from __future__ import annotations

import numpy as np
import pytest
from exchange_blocks import demo_with_truth, synthetic

from aerotri.exchange import load_oriented, write_imported
from aerotri.exchange.colmap import export_colmap, import_colmap, read_colmap_text
from aerotri.geometry.rotations import matrix_to_quat, opk_to_matrix, quat_to_matrix, wrap_angle
from aerotri.io import read_block


def test_quaternion_roundtrip():
    rng = np.random.default_rng(1)
    R = opk_to_matrix(*rng.uniform(-np.pi, np.pi, (3, 200)))
    R[0] = np.diag([1.0, -1.0, -1.0])  # w = 0: the branch without cancellation
    q = matrix_to_quat(R)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-15)


def test_reprojection_in_colmap_convention(tmp_path):
    """Project the 3-D points with the numbers of our files in COLMAP's own convention
    (X_cam = R(q) X + t, u = f X_cam/Z_cam + cx, v = f Y_cam/Z_cam + cy, Z_cam > 0 in
    front): the noise-free synthetic block reprojects onto its POINTS2D."""
    src = synthetic(tmp_path)
    export_colmap(load_oriented(src), tmp_path / "m", pixel_size_um=10.0)
    m = read_colmap_text(tmp_path / "m")
    pos = {int(i): k for k, i in enumerate(m.point3d_ids)}
    X = m.XYZ[[pos[int(i)] for i in m.obs_point3d]]
    Xc = np.einsum("nij,nj->ni", quat_to_matrix(m.q_wc)[m.obs_image], X) + m.t_wc[m.obs_image]
    assert np.all(Xc[:, 2] > 0)
    prm = np.array([m.cameras[int(c)][3] for c in m.camera_ids])[m.obs_image]
    uv = prm[:, :1] * Xc[:, :2] / Xc[:, 2:] + prm[:, 1:3]
    assert np.max(np.abs(uv - m.obs_uv_px)) < 1e-6
    # a photo of the westward strip (kappa near pi) sees the image upside down in COLMAP:
    # its camera x axis points west
    blk = read_block(src)
    i = m.names.index(blk.strips[1].photos[0])
    assert quat_to_matrix(m.q_wc[i])[0, 0] < -0.99


pycolmap = pytest.importorskip("pycolmap", reason="pycolmap is not installed "
                                                  "(pip install -e '.[test]')")


def _compare(blk_a, blk_b, tol=1e-9):
    ea, eb = blk_a.exterior, blk_b.exterior
    idx = [ea.get(p) for p in eb.photo_ids]
    np.testing.assert_allclose(eb.XYZ_m, ea.XYZ_m[idx], atol=tol, rtol=0)
    assert np.max(np.abs(wrap_angle(eb.opk_rad - ea.opk_rad[idx]))) < 1e-9


@pytest.mark.parametrize("make", [demo_with_truth, synthetic])
def test_pycolmap_reads_our_model(make, tmp_path):
    src = make(tmp_path)
    export_colmap(load_oriented(src), tmp_path / "m")
    rec = pycolmap.Reconstruction(str(tmp_path / "m"))
    ext = read_block(src).exterior
    assert rec.num_images() == len(ext.photo_ids)
    for im in rec.images.values():
        i = ext.get(im.name)
        np.testing.assert_allclose(im.projection_center(), ext.XYZ_m[i], atol=1e-8, rtol=0)
        R_wc = im.cam_from_world().rotation.matrix()
        np.testing.assert_allclose(R_wc.T @ np.diag([1.0, -1.0, -1.0]),
                                   opk_to_matrix(*ext.opk_rad[i]), atol=1e-12)
    # pycolmap's own reprojection of our points: 0 for the noise-free block; the demo's
    # image noise (5 um = 0.5 px) otherwise
    err = rec.compute_mean_reprojection_error()
    assert err < 1e-6 if make is synthetic else 0.3 < err < 0.7


@pytest.mark.parametrize("binary", [False, True])
def test_we_read_what_pycolmap_writes(binary, tmp_path):
    src = synthetic(tmp_path)
    export_colmap(load_oriented(src), tmp_path / "m")
    rec = pycolmap.Reconstruction(str(tmp_path / "m"))
    out = tmp_path / "w"
    out.mkdir()
    (rec.write_binary if binary else rec.write_text)(str(out))
    assert (out / ("cameras.bin" if binary else "frames.txt")).exists()
    # pycolmap keeps no aerotri names: copy the sidecar to get them back
    (out / "aerotri_ids.csv").write_bytes((tmp_path / "m" / "aerotri_ids.csv").read_bytes())
    imp = import_colmap(out, name="synth")
    write_imported(imp, tmp_path / "b")
    a, b = read_block(src), read_block(tmp_path / "b")
    _compare(a, b)
    assert a.strips == b.strips and dict(a.photo_camera) == dict(b.photo_camera)
    ta = {(a.image.photo_ids[i], a.image.point_ids[j]): v
          for i, j, v in zip(a.image.photo_idx, a.image.point_idx, a.image.xy_mm)}
    img = b.image
    for i, j, v in zip(img.photo_idx, img.point_idx, img.xy_mm):
        np.testing.assert_allclose(v, ta[(img.photo_ids[i], img.point_ids[j])], atol=1e-9)
    assert len(img) == sum(1 for k in ta if k[1] in set(img.point_ids))


def test_pycolmap_model_from_scratch(tmp_path):
    """A model built with pycolmap's API (a RADIAL camera with distortion, images named like
    files) imports with the distortion removed: the points reproject in aerotri's frames."""
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera(model="RADIAL", width=4000, height=3000,
                          params=[3000.0, 2010.0, 1490.0, -0.05, 0.01], camera_id=1)
    rec.add_camera_with_trivial_rig(cam)
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(-40, 40, (30, 2)), rng.uniform(-5, 5, 30)])
    poses = []
    for k in range(3):
        R_wc = np.diag([1.0, -1.0, -1.0]) @ opk_to_matrix(0.02 * k, -0.01, 0.1 * k).T
        C = np.array([20.0 * k - 20, 0, 100])
        poses.append((R_wc, C))
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(R_wc), -R_wc @ C)
        pts = []
        for x in X:
            pts.append(cam.img_from_cam(R_wc @ (x - C)))
        im = pycolmap.Image(name=f"img/{k:02d}.jpg", camera_id=1, image_id=k + 1,
                            points2D=[pycolmap.Point2D(np.asarray(p, float)) for p in pts])
        rec.add_image_with_trivial_frame(im, pose)
    for j, x in enumerate(X):
        track = pycolmap.Track()
        for k in range(3):
            track.add_element(k + 1, j)
        rec.add_point3D(x, track)
    rec.write_text(str(tmp_path))
    imp = import_colmap(tmp_path, pixel_size_um=4.0)
    blk = imp.block
    assert blk.photos == ("img/00.jpg", "img/01.jpg", "img/02.jpg")
    cam_a = blk.cameras["camera"]
    assert cam_a.f_mm == pytest.approx(12.0)
    assert (cam_a.x0_mm, cam_a.y0_mm) == pytest.approx((0.04, 0.04))
    e = blk.exterior
    pos = {p: i for i, p in enumerate(imp.point_ids)}
    for i, p in enumerate(e.photo_ids):
        R = opk_to_matrix(*e.opk_rad[i])
        rows = blk.image.rows_of_photo(p)
        Xp = imp.XYZ_m[[pos[blk.image.point_ids[j]] for j in blk.image.point_idx[rows]]]
        v = (Xp - e.XYZ_m[i]) @ R
        xy = -cam_a.f_mm * v[:, :2] / v[:, 2:]
        np.testing.assert_allclose(xy, blk.image_xy_reduced(rows), atol=1e-9)
