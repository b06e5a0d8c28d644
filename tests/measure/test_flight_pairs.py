"""Strips from the track and pairs from the predicted footprints."""

import numpy as np
import pytest

from aerotri.measure.flight import project, strips_from_track, utm_crs
from aerotri.measure.pairs import footprint_radius_m, plan_pairs, predicted_overlap


def _serpentine(lines=4, per_line=6, base=40.0, spacing=60.0, turn=True):
    """Positions of a serpentine flight (east, west, east, ...) with a turn photo between
    lines, in time order."""
    xy = []
    for k in range(lines):
        xs = np.arange(per_line) * base
        xs = xs if k % 2 == 0 else xs[::-1]
        xy += [(x, k * spacing) for x in xs]
        if turn and k < lines - 1:
            xy.append((xs[-1] + (base / 2 if k % 2 == 0 else -base / 2), (k + 0.5) * spacing))
    return np.array(xy)


def test_utm_zone_and_projection():
    assert utm_crs(-83.699, 41.549) == "EPSG:32617"
    assert utm_crs(151.2, -33.9) == "EPSG:32756"
    fl = project([-83.699, -83.698], [41.549, 41.549], [120.0, 121.0])
    assert fl.crs == "EPSG:32617"
    # 0.001 deg of longitude at 41.5 N is 83.4 m, turned by the grid convergence
    # (sin(41.5 deg) * 2.7 deg from the central meridian 81 W: 1.8 deg)
    d = fl.xyz_m[1] - fl.xyz_m[0]
    assert np.hypot(d[0], d[1]) == pytest.approx(83.4, abs=0.2) and d[2] == 1.0
    assert np.degrees(np.arctan2(-d[1], d[0])) == pytest.approx(1.79, abs=0.05)


def test_a_serpentine_flight_splits_into_its_lines_and_the_turns_join_none():
    xy = _serpentine()
    strips = strips_from_track(xy, range(len(xy)))
    lines = [s for s in strips if len(s) > 1]
    assert len(lines) == 4
    for s in lines:  # each line is one y, in flight order
        assert np.ptp(xy[s, 1]) == 0 and len(s) == 6
        assert np.all(np.abs(np.diff(xy[s, 0])) == 40.0)
    turns = [s for s in strips if len(s) == 1]
    assert len(turns) == 3  # the turn photos stand alone
    assert sorted(p for s in strips for p in s) == list(range(len(xy)))


def test_a_gap_in_the_track_ends_a_strip():
    xy = np.array([[0, 0], [40, 0], [80, 0], [400, 0], [440, 0], [480, 0]], float)
    assert strips_from_track(xy, range(6)) == [[0, 1, 2], [3, 4, 5]]


def test_pairs_are_models_triples_and_a_few_cross_strip_neighbours_never_all():
    xy = _serpentine(lines=6, per_line=10, turn=False)
    strips = [list(range(k * 10, k * 10 + 10)) for k in range(6)]
    r = footprint_radius_m(2400, 1800, 0.0026, 3.61, 120.0)
    assert r == pytest.approx(0.25 * 4200 * 0.0026 * 120 / 3.61)
    radius = np.full(len(xy), 100.0)  # a 200 m footprint: 80 % forward overlap
    plan = plan_pairs(xy, radius, strips, neighbours=3, min_overlap=0.2)
    pairs = {tuple(p): k for p, k in zip(plan.pairs.tolist(), plan.kind)}
    assert plan.count("model") == 6 * 9 and plan.count("triple") == 6 * 8
    assert pairs[(0, 1)] == "model" and pairs[(0, 2)] == "triple"
    assert all(a < b for a, b in pairs)
    cross = [p for p, k in pairs.items() if k == "cross"]
    assert cross and all(p[0] // 10 != p[1] // 10 for p in cross)
    n = len(xy)
    assert len(plan.pairs) < n * (1 + 1 + 3) and len(plan.pairs) < n * (n - 1) / 2 / 5
    # every cross pair is predicted to overlap; far photos never pair
    assert np.all(plan.overlap[plan.kind == "cross"] > 0.2)
    assert predicted_overlap(xy, radius, 0, 59) == 0.0


def test_no_triple_where_the_footprints_do_not_reach():
    xy = np.array([[0, 0], [60, 0], [120, 0]], float)
    plan = plan_pairs(xy, np.full(3, 50.0), [[0, 1, 2]], neighbours=0, min_overlap=0.2)
    assert plan.pairs.tolist() == [[0, 1], [1, 2]]  # photos 0 and 2 are 120 m apart
