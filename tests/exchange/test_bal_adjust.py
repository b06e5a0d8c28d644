"""An imported BAL problem adjusted end to end as a free network (issue 26): ``aerotri
import bal`` then ``aerotri block OUT --datum free``, with no invented control, reaches
Ceres' minimum on the same observations (f and k held at the file's values)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REALDATA

from aerotri.adjust.selfcal import SelfCalOptions
from aerotri.cli.main import cli
from aerotri.io import read_block
from aerotri.pipeline.block import run_block, start_values

BAL = REALDATA / "bal_trafalgar_ladybug"
PIXEL_MM = 0.01          # the importer's default pixel (10 um)
SIGMA_PX = 0.5           # its default image sigma (5 um)

pytestmark = pytest.mark.skipif(not BAL.is_dir(), reason=f"no {BAL}")


def _import(tmp_path, name):
    out = tmp_path / name
    res = CliRunner().invoke(cli, ["-q", "import", "bal", str(BAL / name), str(out)])
    assert res.exit_code == 0, res.output
    assert not (out / "ground_points.csv").exists()          # no invented control
    return out


def _block_json(tmp_path, blk, *args):
    js = tmp_path / "out.json"
    res = CliRunner().invoke(cli, ["-q", "block", str(blk), "--datum", "free", "--json",
                                   str(js), *args])
    assert res.exit_code == 0, res.output
    return json.loads(js.read_text())


def _cost_px2(report) -> float:
    """Ceres' cost (1/2 sum of squared pixel residuals) of the adjustment: gtsam's cost
    is 1/2 the whitened sum, whitened by the image sigma."""
    return report["adjustment"]["gtsam_cost_final"] * SIGMA_PX ** 2


@pytest.mark.slow
def test_trafalgar_free_network_reaches_ceres(tmp_path):
    """README: Ceres (pycolmap 4.2.1), f, k1, k2 held, all 36,455 observations (none
    behind its camera): final cost 151,703.65 px^2 (RMS 2.885 px)."""
    blk = _import(tmp_path, "problem-21-11315-pre.txt")
    rep = _block_json(tmp_path, blk, "--robust", "none", "--reject-threshold", "0")
    assert rep["verdict"]["status"] == "accepted"
    assert rep["adjustment"]["observations"] == 36455
    cost = _cost_px2(rep)
    assert abs(cost / 151703.65 - 1) < 1e-3, cost
    rms = np.sqrt(2 * cost / 36455)
    assert abs(rms / 2.885 - 1) < 1e-3
    codes = {w["code"] for w in rep.get("warnings", [])}
    # a Y-up world: no Z-up aerial datum checks ("centres nearly on one line in plan")
    assert not {c for c in codes if c.startswith("datum.") and "collinear" in c}


def _ceres_cost(block_dir, result, start, calibrate=False) -> tuple[float, int]:
    """Ceres through pycolmap on exactly the observations the bundle kept, from the same
    start values, pinhole with the file's f (the importer removed k1, k2), no loss; with
    ``calibrate`` BAL's problem: COLMAP's RADIAL camera (f, k1, k2 of each camera refined,
    k from 0: the importer divided the file's out)."""
    pycolmap = pytest.importorskip("pycolmap")
    blk = read_block(block_dir)
    ok = np.flatnonzero(np.isfinite(result.residuals[:, 0]))
    ph = np.array(result.residual_photo)[ok]
    pt = np.array(result.residual_point)[ok]
    img = blk.image
    row = {(img.photo_ids[a], img.point_ids[b]): k
           for k, (a, b) in enumerate(zip(img.photo_idx, img.point_idx))}
    xy = blk.image_xy_reduced(np.array([row[(a, b)] for a, b in zip(ph, pt)]))
    rec = pycolmap.Reconstruction()
    flip = np.diag([1.0, -1.0, -1.0])        # aerotri photo (y up, looks -z) -> COLMAP
    where = {}
    for k, p in enumerate(start.photo_ids):
        f_px = blk.camera_of(p).f_mm / PIXEL_MM
        model, params = (("RADIAL", [f_px, 0.0, 0.0, 0.0, 0.0]) if calibrate else
                         ("SIMPLE_PINHOLE", [f_px, 0.0, 0.0]))
        rec.add_camera_with_trivial_rig(pycolmap.Camera(
            model=model, width=4000, height=4000, params=params, camera_id=k + 1))
        Rcw = flip @ start.R_photo_to_frame[k].T
        sel = np.flatnonzero(ph == p)
        pts = [pycolmap.Point2D(np.array([x / PIXEL_MM, -y / PIXEL_MM])) for x, y in xy[sel]]
        rec.add_image_with_trivial_frame(
            pycolmap.Image(name=p, points2D=pts, camera_id=k + 1, image_id=k + 1),
            pycolmap.Rigid3d(pycolmap.Rotation3d(Rcw), -Rcw @ start.C_m[k]))
        where.update({int(r): (k + 1, n) for n, r in enumerate(sel)})
    for q in dict.fromkeys(pt):
        track = pycolmap.Track()
        for r in np.flatnonzero(pt == q):
            track.add_element(*where[int(r)])
        rec.add_point3D(start.XYZ_m[start.point_index(q)], track)
    opt = pycolmap.BundleAdjustmentOptions()
    opt.refine_principal_point = False
    opt.refine_focal_length = opt.refine_extra_params = calibrate
    so = opt.ceres.solver_options
    so.function_tolerance, so.gradient_tolerance, so.parameter_tolerance = 1e-10, 1e-12, 1e-12
    so.max_num_iterations = 500
    cfg = pycolmap.BundleAdjustmentConfig()
    for i in range(len(start.photo_ids)):
        cfg.add_image(i + 1)
    cfg.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    summary = pycolmap.create_default_ceres_bundle_adjuster(opt, cfg, rec).solve()
    ceres = getattr(summary, "ceres_summary", summary)
    return float(ceres.final_cost), rec.compute_num_observations()


@pytest.mark.slow
def test_ladybug_behind_camera_named_and_ceres_reached(tmp_path):
    """Ladybug: the observations whose point lies behind its camera in the start values
    are left out before the adjustment and named; the rest reach Ceres' minimum on the
    same observations.  (Kept, the least-squares bundle ends at 19.95e6 px^2 with 31
    observations behind their camera, refused by the verdict; left out, 15,929.8 px^2.)"""
    blk_dir = _import(tmp_path, "problem-49-7776-pre.txt")
    blk = read_block(blk_dir)
    start = start_values(blk).network
    run = run_block(blk, datum="free", robust="none", reject_threshold=0,
                    covariance="none", initial=start)
    assert run.verdict.ok
    (w,) = [d for d in run.result.warnings if d.code == "adjust.behind_camera_start"]
    assert w.figure("n_behind") >= 31 and "188 on 0" in w.message
    cost = run.result.final_error * SIGMA_PX ** 2
    ceres, n_obs = _ceres_cost(blk_dir, run.result, start)
    assert n_obs == run.result.n_observations
    assert abs(cost / ceres - 1) < 1e-3, (cost, ceres)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["problem-21-11315-pre.txt", "problem-49-7776-pre.txt"])
def test_bal_problem_with_its_cameras_free_reaches_ceres(tmp_path, name):
    """BAL's own problem (per-camera f, k1, k2 free, ``--calibrate bal``) with the default
    options otherwise, as a user runs it: the cost of the observations equals Ceres' on
    the same observations from the same start to 1e-3 (measured 4e-8 and 1e-6; the
    correction form of Brown's terms, a distortion at the measured point, stopped 4.9 %
    above on Trafalgar, k priors of 1 mm at r0 = f 0.8 % above, and gtsam's damping
    schedule 18.7 % above on Ladybug, with a point pulled behind two cameras)."""
    blk_dir = _import(tmp_path, name)
    blk = read_block(blk_dir)
    assert len(blk.cameras) == len(blk.photos)           # BAL: one camera per photo
    start = start_values(blk).network
    run = run_block(blk, datum="free", robust="none", reject_threshold=0,
                    initial=start, calibrate=SelfCalOptions("bal"))
    assert run.verdict.ok, run.verdict
    cal = run.result.calibration
    assert len(cal) == len(blk.cameras)
    assert all(c.model.names == ("dc", "k1", "k2") and not c.dropped for c in cal)
    # the observations' cost: gtsam's, less the additional parameters' weak priors
    res = run.result.residuals[np.isfinite(run.result.residuals[:, 0])] / PIXEL_MM
    cost = 0.5 * float(np.sum(res ** 2))
    assert cost <= run.result.final_error * SIGMA_PX ** 2
    ceres, n_obs = _ceres_cost(blk_dir, run.result, start, calibrate=True)
    assert n_obs == run.result.n_observations == len(res)
    assert abs(cost / ceres - 1) < 1e-3, (cost, ceres)


def test_default_block_of_a_bal_import_gives_one_advice_for_all_cameras(tmp_path):
    # a BAL import has a camera per photo: the sigma0 advice and the optimistic-sigma
    # warning were 21 records each on Trafalgar; one each now, naming the cameras and
    # BAL's own camera model
    from aerotri.diagnostics import with_code

    blk = read_block(_import(tmp_path, "problem-21-11315-pre.txt"))
    run = run_block(blk)
    assert run.verdict.ok
    (hint,) = with_code(run.initial_warnings, "bundle.sigma0_systematic_hint")
    assert hint.figure("n_cameras") == 21
    assert "--calibrate bal" in hint.message and "21 cameras ('1', '2'" in hint.message
    assert 0 < hint.figure("n_cameras_k1") <= 21
    (opt,) = with_code(run.result.warnings, "adjust.camera_sigma_optimistic")
    assert opt.message.startswith("21 cameras") and opt.figure("n_cameras") == 21
    assert 1.5 < opt.figure("sigma0_min") <= opt.figure("sigma0_max")
