"""Cross strips in the simulator (SimulationConfig.cross_strips, --cross-strips)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.diagnostics import with_code
from aerotri.io.reader import read_block
from aerotri.pipeline.block import run_block
from aerotri.simulation import SimulationConfig, SimulationError, simulate
from aerotri.study.gnss import GNSS_ERRORS

SMALL = dict(n_strips=4, photos_per_strip=10, n_check=20)


def _obs(block):
    img = block.image
    return (np.array(img.photo_ids, object)[img.photo_idx],
            np.array(img.point_ids, object)[img.point_idx])


def test_cross_strips_geometry():
    cfg = SimulationConfig(control="corners", cross_strips=2, seed=3, **SMALL)
    sim = simulate(cfg)
    b = sim.block
    assert [s.id for s in b.strips] == ["1", "2", "3", "4", "5", "6"]
    C = dict(zip(sim.truth.photo_ids, sim.truth.C_m))
    kappa = dict(zip(sim.truth.photo_ids, np.degrees(sim.truth.opk_rad[:, 2])))
    X0, Y0 = cfg.origin_m
    # 4 strips at A = 1008 m, base 576 m: ceil(4 A / B) + 1 = 8 photos over the grid's width
    for st, X in zip(b.strips[4:], (X0, X0 + 9 * cfg.base_m)):
        assert len(st.photos) == 8
        c = np.array([C[p] for p in st.photos])
        assert np.all(np.abs(c[:, 0] - X) < 4 * cfg.position_sigma_m)
        assert np.all(np.diff(c[:, 1]) > 0.5 * cfg.base_m)          # northward
        assert all(abs(kappa[p] - 90.0) < 5.0 for p in st.photos)
    ph, pt = _obs(b)
    for st in b.strips[:4]:
        xs = [C[p][0] for p in st.photos]
        ends = st.photos[int(np.argmin(xs))], st.photos[int(np.argmax(xs))]
        for end, cross in zip(ends, b.strips[4:]):
            common = set(pt[ph == end]) & set(pt[np.isin(ph, cross.photos)])
            assert len(common) >= 6, (st.id, end, cross.id)
    # their own tie points (six-character ids) are ties, never control or check
    own = {p for p in b.image.point_ids if len(p) == 6}
    assert len(own) > 40 and not own & set(b.ground.ids)


def test_cross_strips_keep_the_normal_strips():
    base = dict(control="corners", seed=5, **SMALL, **GNSS_ERRORS, imu=True)
    plain, cross = (simulate(SimulationConfig(cross_strips=k, **base)) for k in (0, 2))
    n = len(plain.truth.photo_ids)
    assert cross.truth.photo_ids[:n] == plain.truth.photo_ids
    np.testing.assert_array_equal(cross.truth.C_m[:n], plain.truth.C_m)
    np.testing.assert_array_equal(cross.truth.opk_rad[:n], plain.truth.opk_rad)
    np.testing.assert_array_equal(cross.block.navigation.gnss.XYZ_m[:n],
                                  plain.block.navigation.gnss.XYZ_m)
    np.testing.assert_array_equal(cross.navigation_truth.shift_m[:4],
                                  plain.navigation_truth.shift_m)
    assert cross.block.ground.ids == plain.block.ground.ids
    assert cross.block.navigation.gnss.photo_ids == cross.truth.photo_ids
    assert "cross_strips" not in plain.readme() and "cross_strips = 2" in cross.readme()


def test_cross_strips_validated():
    with pytest.raises(SimulationError, match="cross_strips must be 0 or 2"):
        SimulationConfig(cross_strips=1)


def test_cli_writes_cross_strips(tmp_path):
    out = tmp_path / "x"
    res = CliRunner().invoke(cli, ["simulate", "--strips", "2", "--photos", "5",
                                   "--cross-strips", "2", "--check", "4", str(out)])
    assert res.exit_code == 0, res.output
    b = read_block(out)
    assert [s.id for s in b.strips] == ["1", "2", "3", "4"]
    assert "--cross-strips 2" in (out / "truth" / "README").read_text()


def test_corners_and_cross_strips_determine_the_drifts():
    base = dict(seed=0, control="corners", cross_strips=2, **SMALL, **GNSS_ERRORS)
    run = run_block(simulate(SimulationConfig(**base)).block, gnss="shift-drift")
    assert run.result.gnss.mode == "shift-drift"
    assert not with_code(run.result.warnings, "gnss.weak_correction")
    without = run_block(simulate(SimulationConfig(**{**base, "cross_strips": 0})).block,
                        gnss="shift-drift")
    assert with_code(without.result.warnings, "gnss.weak_correction")


@pytest.mark.slow
def test_corners_and_cross_strips_near_dense_control():
    """4 corners + 2 cross strips + GNSS shift-drift against the dense strip control
    without GNSS, same realisations (seeds 0-3 of the 4 x 10 block, 20 check points each;
    pooled RMS).  Measured: ratios X 1.37, Y 0.87, Z 0.98 (single seeds scatter 0.7-2.5 in
    X: 20 check points, 5 cm GNSS noise against 4 cm of image noise on the ground)."""
    sq = np.zeros((2, 3))
    for seed in range(4):
        base = dict(seed=seed, **SMALL, **GNSS_ERRORS)
        dense = simulate(SimulationConfig(control="strip", **base)).block
        ref = run_block(dataclasses.replace(dense, navigation=None), gnss=None).accuracy
        run = run_block(simulate(SimulationConfig(control="corners", cross_strips=2,
                                                  **base)).block, gnss="shift-drift")
        assert not with_code(run.result.warnings, "gnss.weak_correction")
        a = run.accuracy
        sq += np.square([[ref.m_x, ref.m_y, ref.m_z], [a.m_x, a.m_y, a.m_z]])
    ratio = np.sqrt(sq[1] / sq[0])
    assert 1.1 < ratio[0] < 1.6, ratio
    assert np.all((0.7 < ratio[1:]) & (ratio[1:] < 1.2)), ratio
