"""Track building (consistency checks) and the choice of the standard positions."""

import numpy as np
import pytest

from aerotri.measure.gruber import (
    LAYOUTS,
    layout_tracks,
    positions_px,
    select_model,
    spread_tracks,
)
from aerotri.measure.tracks import Tracks, build_tracks


def test_matches_chain_into_multi_image_tracks():
    kp = [np.array([[10.0, 10], [20, 20]]), np.array([[11.0, 10], [21, 20]]),
          np.array([[12.0, 10], [99, 99]])]
    # point A: 0.0 - 1.0 - 2.0 (three rays); point B: 0.1 - 1.1 (two)
    t = build_tracks(kp, {(0, 1): np.array([[0, 0], [1, 1]]), (1, 2): np.array([[0, 0]])})
    assert t.n_tracks == 2 and t.n_inconsistent == 0
    assert sorted(t.rays.tolist()) == [2, 3]
    a = t.track[np.all(t.xy_px == [12.0, 10], axis=1)][0]
    assert sorted(t.photo[t.track == a].tolist()) == [0, 1, 2]


def test_a_track_through_two_points_of_one_photo_is_dropped_whole():
    kp = [np.array([[10.0, 10], [50, 50]]), np.array([[11.0, 10]]), np.array([[12.0, 10]]),
          np.array([[5.0, 5]]), np.array([[6.0, 5]])]
    m = {(0, 1): np.array([[0, 0]]), (1, 2): np.array([[0, 0]]),
         (0, 2): np.array([[1, 0]]),  # a wrong match: the chain closes on photo 0's 2nd point
         (3, 4): np.array([[0, 0]])}
    t = build_tracks(kp, m)
    assert t.n_inconsistent == 1 and t.n_tracks == 1
    assert sorted(t.photo.tolist()) == [3, 4]
    # never two observations of one photo in a track
    key = t.track * 10 + t.photo
    assert len(np.unique(key)) == len(key)


def test_features_at_one_position_are_one_point():
    # SIFT gives a keypoint twice (two orientations): both matched, still one point per photo
    kp = [np.array([[10.0, 10], [10.0, 10]]), np.array([[11.0, 10], [30, 30]])]
    t = build_tracks(kp, {(0, 1): np.array([[0, 0], [1, 0]])})
    assert t.n_inconsistent == 0 and t.n_tracks == 1 and len(t.track) == 2


def test_no_matches_no_tracks():
    t = build_tracks([np.zeros((0, 2))], {})
    assert t.n_tracks == 0 and len(t.track) == 0


def test_standard_positions_follow_the_base_in_the_left_photo():
    xy, sub = positions_px(np.array([400.0, 0.0]), (2400, 1800), band=1.0)
    six = xy[sub[6]]
    # columns at the left centre (1200) and the right photo's centre (1600); rows at +-900
    assert sorted(set(np.round(six[:, 0]).tolist())) == [1200, 1600]
    assert sorted(set(np.round(six[:, 1]).tolist())) == [0, 900, 1800]
    # a base along the rows turns the layout: columns along image rows now
    xy2, sub2 = positions_px(np.array([0.0, -300.0]), (2400, 1800), band=1.0)
    assert sorted(set(np.round(xy2[sub2[6]][:, 1]).tolist())) == [600, 900]
    assert sorted(set(np.round(xy2[sub2[6]][:, 0]).tolist())) == [0, 1200, 2400]


def _grid_model(noise=0.0, seed=1):
    """Two photos 400 px apart along x sharing a dense grid of points; every third point
    also seen on a third photo."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(700, 2300, 40.0), np.arange(60, 1740, 40.0)), -1)
    left = g.reshape(-1, 2) + rng.uniform(-noise, noise, (g.size // 2, 2))
    right = left - [400.0, 0.0]
    n = len(left)
    track = np.concatenate([np.arange(n), np.arange(n), np.arange(0, n, 3)])
    photo = np.concatenate([np.zeros(n, int), np.ones(n, int), np.full(len(range(0, n, 3)), 2)])
    xy = np.concatenate([left, right, left[::3] - [800.0, 0]])
    o = np.lexsort((photo, track))
    return Tracks(track[o], photo[o], xy[o], n, 0), left


def test_every_layout_is_filled_near_its_positions_and_multi_ray_points_win():
    t, left = _grid_model()
    m = select_model(t, t.rays, 0, 1, (2400, 1800))
    assert m.base_px == pytest.approx([400.0, 0.0])
    assert all(m.complete(k) for k in LAYOUTS)
    pos, sub = positions_px(m.base_px, (2400, 1800))
    for k in LAYOUTS:
        chosen = layout_tracks(m, k)
        assert len(chosen) == k == len(np.unique(chosen))
        d = np.linalg.norm(left[chosen] - pos[sub[k]], axis=1)
        assert d.max() < 60  # within a grid step or so of the position
    # a third of the tracks have three rays; they win far more often than a third
    three = np.isin(m.chosen[m.chosen >= 0], np.arange(0, t.n_tracks, 3)).mean()
    assert three > 0.6


def test_a_three_ray_track_wins_within_a_quarter_radius_only():
    # positions of a 400 px base: radius max(0.45 * min(133, 2 * 0.85 * 900 / 3), 0.1 *
    # 1800) = 180 px; a two-ray track on the 6-point position (1200, 900), a three-ray one
    # dx px away wins when dx < 180 / 4
    for dx, winner in ((40.0, 1), (50.0, 0)):
        left = np.array([[1200.0, 900.0], [1200.0 + dx, 900.0]])
        track = np.array([0, 0, 1, 1, 1])
        photo = np.array([0, 1, 0, 1, 2])
        xy = np.array([left[0], left[0] - [400, 0], left[1], left[1] - [400, 0], [0, 0]])
        t = Tracks(track, photo, xy, 2, 0)
        m = select_model(t, t.rays, 0, 1, (2400, 1800))
        pos, sub = positions_px(m.base_px, (2400, 1800))
        centre = np.argmin(np.linalg.norm(pos - [1200, 900], axis=1))
        assert m.chosen[centre] == winner


def test_a_model_without_common_points_fills_nothing():
    t = Tracks(np.array([0, 0]), np.array([0, 2]), np.zeros((2, 2)), 1, 0)
    m = select_model(t, t.rays, 0, 1, (2400, 1800))
    assert m.common == 0 and not m.complete(6) and m.filled[6] == 0
    assert len(layout_tracks(m, 6)) == 0


def test_spread_tracks_covers_the_overlap():
    t, left = _grid_model()
    picked = spread_tracks(t, t.rays, 0, 1, (2400, 1800), 9)
    assert len(picked) == 9 == len(np.unique(picked))
    xy = left[picked]
    assert np.ptp(xy[:, 0]) > 900 and np.ptp(xy[:, 1]) > 1000
