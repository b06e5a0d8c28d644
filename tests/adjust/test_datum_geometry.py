"""The datum judged by geometry (issue 26): a GNSS/IMU block with one control point and
strips flown in opposite directions is solvable with a shift per strip (the IMU and the
opposite headings fix the roll the shifts would absorb); without the IMU it is refused,
naming the free motion and the GNSS model that fixes it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aerotri.adjust.datum import datum_information, undetermined_motions
from aerotri.block import GroundPoints
from aerotri.errors import DegenerateGeometryError
from aerotri.pipeline.block import run_block
from aerotri.simulation import SimulationConfig, simulate


def _one_control_point(block):
    g = block.ground
    ctrl = [i for i, r in enumerate(g.roles) if r == "control"]
    roles = tuple("check" if (r == "control" and i != ctrl[0]) else r
                  for i, r in enumerate(g.roles))
    return dataclasses.replace(block, ground=GroundPoints(g.ids, roles, g.XYZ_m, g.sigma_m))


@pytest.fixture(scope="module")
def one_point():
    sim = simulate(SimulationConfig(control="corners", gnss=True, imu=True, alternate=True,
                                    n_strips=3, photos_per_strip=8, n_check=20, seed=5,
                                    gnss_shift_m=0.3))
    return sim, _one_control_point(sim.block)


def test_gnss_imu_block_with_one_control_point_adjusts(one_point):
    _, blk = one_point
    assert sum(r == "control" for r in blk.ground.roles) == 1
    run = run_block(blk, gnss="shift")
    assert run.verdict.ok
    a = run.accuracy
    # the roll rests on the IMU alone (its weakest gauge sigma 0.39 m at the 4 km extent;
    # the strips' shift sigmas 0.35-0.5 m): measured m_x 0.08, m_y 0.26, m_z 1.33 m
    # (--gnss none: 0.24, 0.27, 0.15; four corners and shift: 0.07, 0.11, 0.11)
    assert max(a.m_x, a.m_y) < 0.5 and a.m_z < 2.0, a
    # the default (--gnss auto: shift, one point in plan and height) is accepted too
    assert run_block(blk).verdict.ok


def test_without_imu_the_roll_is_free_and_refused_naming_the_way_out(one_point):
    _, blk = one_point
    nav = dataclasses.replace(blk.navigation, imu=None)
    with pytest.raises(DegenerateGeometryError) as e:
        run_block(dataclasses.replace(blk, navigation=nav), gnss="shift")
    assert e.value.code == "datum.gnss_undetermined"
    assert "rotation about" in str(e.value) and "--gnss none" in str(e.value)


def test_information_of_minimal_control_is_regular_and_of_none_singular():
    rng = np.random.default_rng(0)
    X = rng.uniform(-500, 500, (30, 3))
    rows = [(0, "control", X[0], np.full(3, 0.01)), (1, "control", X[1], np.full(3, 0.01)),
            (2, "vertical", X[2], np.full(3, 0.01))]
    assert undetermined_motions(datum_information(X, 1000.0, rows), 1000.0) == []
    free = undetermined_motions(datum_information(X, 1000.0, rows[:2]), 1000.0)
    assert len(free) == 1 and "rotation" in free[0][0]        # the roll about the line
    assert len(undetermined_motions(datum_information(X, 1000.0), 1000.0)) == 7
