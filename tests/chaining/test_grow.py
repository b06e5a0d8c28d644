"""Start values where strip chaining fails: block growing (chaining/grow.py) on simulated
blocks with faults, against the bundle started at the truth (fixed seeds)."""

from __future__ import annotations

import numpy as np
import pytest

from aerotri.block import Block, Exterior, ImageObservations
from aerotri.chaining.grow import MIN_EIGENVALUE, _strip_pieces, grow_block, resect
from aerotri.diagnostics import codes, with_code
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix
from aerotri.model import intersect_rays
from aerotri.pipeline.block import run_block, start_values
from aerotri.simulation import SimulationConfig, simulate
from tests.chaining.synth import make_block
from tests.chaining.truth_reference import bundle_from_truth

FAULTS = {
    "triple gaps": dict(triple_gaps=2),
    "corner control": dict(control="corners"),
    "5 % blunders": dict(blunder_rate=0.05, blunder_mm=0.2),
}


def _sim(seed, **kw):
    return simulate(SimulationConfig(n_strips=3, photos_per_strip=8, sigma_mm=0.005,
                                     seed=seed, **kw))


def _rms(a):
    return np.array([a.m_x, a.m_y, a.m_z])


@pytest.mark.parametrize("fault", list(FAULTS))
def test_fault_block_adjusts_like_the_bundle_from_truth(fault):
    sim = _sim(2, **FAULTS[fault])
    run = run_block(sim.block)
    _, ref = bundle_from_truth(sim.block, sim.truth)
    got, want = _rms(run.accuracy), _rms(ref)
    # the same least-squares minimum: the check RMS per axis within 5 % of the reference
    # (two-sided: a start value that lands elsewhere is worse or, by luck, better)
    np.testing.assert_array_less(got, 1.05 * want)
    np.testing.assert_array_less(0.95 * want, got)
    assert run.accuracy.n == ref.n


@pytest.mark.parametrize("fault", ["triple gaps", "corner control"])
def test_fault_block_says_how_it_started(fault):
    sim = _sim(1, **FAULTS[fault])
    warnings = start_values(sim.block).warnings
    assert "start.chaining_failed" in codes(warnings)


def test_grown_start_values_near_truth():
    sim = _sim(1, control="corners")
    net = start_values(sim.block).network
    t = sim.truth
    idx = [t.photo_ids.index(p) for p in net.photo_ids]
    dC = np.linalg.norm(net.C_m - t.C_m[idx], axis=1)
    H = float(np.median(t.C_m[:, 2]) - np.median(t.XYZ_m[:, 2]))
    # start values, not a solution: each strip chained in its own frame, the strips merged
    # through their side overlaps and put on 4 corner points (measured: 0.2-1.4 m; 17-37 m,
    # up to 4.6 % of H, when every model was a piece of its own)
    assert dC.max() < 0.005 * H
    assert np.median(dC) > 0.05           # honest: not the truth fed back (metres)


def test_strip_pieces_cut_a_strip_at_its_failing_connections_only():
    from aerotri.chaining.strip import connect_strips
    from aerotri.model import form_models
    from aerotri.relative.block import orient_block

    sim = _sim(1, triple_gaps=2)
    models = form_models(orient_block(sim.block))
    pieces = _strip_pieces(models)
    # where a connection fails on its own, its strip is cut there and nowhere else
    by_strip = {}
    for m in models:
        by_strip.setdefault(m.strip, []).append(m)
    runs = [(sid, sorted(ms, key=lambda m: m.index)) for sid, ms in by_strip.items()]
    pairs = [(sid, ms[k - 1:k + 1]) for sid, ms in runs for k in range(1, len(ms))]
    n_fail = sum(isinstance(r, Exception) for r in connect_strips(pairs))
    assert n_fail >= 1
    assert len(pieces) == len(runs) + n_fail
    photos = [p for m in models for p in (m.left, m.right)]
    assert sorted({p for pc in pieces for p in pc.photos}) == sorted(set(photos))
    order = {p: (st.id, k) for st in sim.block.strips for k, p in enumerate(st.photos)}
    for pc in pieces:            # one strip's consecutive photos each
        where = sorted(order[p] for p in pc.photos)
        assert len({sid for sid, _ in where}) == 1 and len(where) >= 2
        assert [k for _, k in where] == list(range(where[0][1], where[0][1] + len(where)))


def test_corners_and_height_chains_under_heavy_blunders_start_near_the_solution():
    # area5 with 4 corner points and height chains, 5 % blunders of 0.5 mm: relative
    # orientation's rejection leaves 5 of the 6 strips a triple overlap of one point.
    # Every model a piece of its own merged into a start 1.5 km off (median; the bundle
    # was refused); runs of chained models per strip start within metres, and the bundle
    # reaches the minimum the truth-started bundle with the same options reaches
    # (21.2 / 14.0 / 41.4 cm; 21.7 / 10.0 / 42.0 cm when this test was written, 20.9 /
    # 13.7 / 41.2 before the masking rules of docs/reliability.md: at 5 % x 0.5 mm
    # blunders on corner control the y check RMS moves by cm with single decisions)
    from aerotri.simulation import preset

    sim = simulate(preset("area5", control="corners-chains", blunder_rate=0.05,
                          blunder_mm=0.5))
    start = start_values(sim.block)
    assert start.chaining_failure is not None and start.chaining_failure.strips
    t = sim.truth
    idx = [t.photo_ids.index(p) for p in start.network.photo_ids]
    dC = np.linalg.norm(start.network.C_m - t.C_m[idx], axis=1)
    assert np.median(dC) < 50.0
    acc = run_block(sim.block, initial=start.network).accuracy
    from tests.chaining.truth_reference import truth_network
    ref = run_block(sim.block, initial=truth_network(t)).accuracy
    np.testing.assert_array_less(_rms(acc), 1.1 * _rms(ref))
    np.testing.assert_array_less(_rms(ref), np.array([0.25, 0.16, 0.46]))


def test_resection_of_a_tilted_photo_recovers_it():
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(-400, 400, 30), rng.uniform(-400, 400, 30),
                         rng.uniform(0, 40, 30)])
    R = opk_to_matrix(0.03, -0.02, 2.5)
    C = np.array([20.0, -35.0, 1500.0])
    ray = (X - C) @ R
    xy = -150.0 * ray[:, :2] / ray[:, 2:3]
    xy[4] += 0.3                                   # one blunder, mm
    R_hat, C_hat, rms = resect(xy, X, 150.0)
    assert np.linalg.norm(C_hat - C) < 0.05
    np.testing.assert_allclose(matrix_to_opk(R_hat), [0.03, -0.02, 2.5], atol=2e-5)
    assert rms < 1e-3


def test_intersection_of_many_points_at_once():
    X = np.array([[0.0, 0.0, 10.0], [50.0, 20.0, -5.0]])
    C = np.array([[-100.0, 0.0, 1000.0], [100.0, 0.0, 1000.0], [0.0, 150.0, 1000.0]])
    R = np.repeat(np.eye(3)[None], 3, 0)
    rows = [(k, i) for i in range(2) for k in range(3)]
    xy = np.array([-100.0 * (X[i] - C[k])[:2] / (X[i] - C[k])[2] for k, i in rows])
    got = intersect_rays(R[[k for k, _ in rows]], C[[k for k, _ in rows]], xy,
                         np.full(len(rows), 100.0), np.array([i for _, i in rows]), 3,
                         min_eigenvalue=MIN_EIGENVALUE)
    np.testing.assert_allclose(got[:2], X, atol=1e-9)
    assert np.all(np.isnan(got[2]))


def test_exterior_gives_start_values_without_chaining():
    sim = _sim(1, control="corners")
    t = sim.truth
    b = sim.block
    ext = Exterior(t.photo_ids, t.C_m + 1.0, t.opk_rad + 1e-4)
    b2 = Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, b.ground, ext)
    start = start_values(b2)
    net, warnings = start.network, start.warnings
    assert codes(warnings)[0] == "start.exterior"
    np.testing.assert_allclose(net.C_m, t.C_m + 1.0)
    assert len(net.point_ids) == len(set(b.image.point_ids))


def test_grow_block_refuses_naming_strip_and_photos():
    sim = _sim(1, control="corners")
    b = sim.block
    with pytest.raises(DegenerateGeometryError, match=r"strip 1: 1001 \(\d+\)") as e:
        grow_block(b, ())          # no model, no exterior: only control to resect from
    assert e.value.code == "grow.no_start_value" and "1001" in e.value.photos


def test_strip_tied_to_nothing_else_is_a_warning():
    blk = make_block(n_strips=2, n_photos=5, sigma_mm=0.003, seed=4).block
    img = blk.image
    strip_of = {p: st.id for st in blk.strips for p in st.photos}
    seen = {}
    for q, ph in zip(img.point_idx, img.photo_idx):
        seen.setdefault(img.point_ids[q], set()).add(strip_of[img.photo_ids[ph]])
    # strip 2 loses its observations of the points it shares with strips 1 and 3
    keep = np.array([r for r in range(len(img))
                     if not (strip_of[img.photo_ids[img.photo_idx[r]]] == "2"
                             and len(seen[img.point_ids[img.point_idx[r]]]) > 1)])
    img2 = ImageObservations(img.photo_ids, img.point_ids, img.photo_idx[keep],
                             img.point_idx[keep], img.xy_mm[keep])
    b2 = Block(blk.name, blk.cameras, blk.photo_camera, blk.strips, img2, blk.ground)
    warnings = start_values(b2).warnings
    assert any(w.strips == ("2",) and w.figure("ties") < w.figure("need")
               for w in with_code(warnings, "chaining.strip_untied"))


def test_nominal_exterior_start_reaches_the_chained_minimum():
    """exterior.csv of the flight plan (nominal centres, zero tilts): start values without
    chaining; the bundle ends where it ends from the chained start."""
    sim = simulate(SimulationConfig(n_strips=3, photos_per_strip=8, sigma_mm=0.005, seed=1,
                                    exterior="nominal"))
    b = sim.block
    no_ext = Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, b.ground)
    got, want = run_block(b), run_block(no_ext)
    assert codes(got.initial_warnings)[0] == "start.exterior"
    np.testing.assert_allclose(_rms(got.accuracy), _rms(want.accuracy), rtol=1e-6)
    assert abs(got.result.sigma0 - want.result.sigma0) < 1e-9


@pytest.mark.slow
def test_long_strips_with_a_failing_connection_grow_from_the_chained_strips():
    """12 strips of 24 photos with 5 % blunders of 0.5 mm: chaining fails in some strips;
    the strips that chain seed the growth, so the start values stay within metres of the
    truth (merging every model into one piece put this block kilometres off) and the
    default adjustment lands on the bundle from the truth."""
    sim = simulate(SimulationConfig(n_strips=12, photos_per_strip=24, sigma_mm=0.005,
                                    seed=3, tie_points=16, control="block", n_check=20,
                                    blunder_rate=0.05, blunder_mm=0.5))
    net = start_values(sim.block).network
    t = sim.truth
    idx = [t.photo_ids.index(p) for p in net.photo_ids]
    dC = np.linalg.norm(net.C_m - t.C_m[idx], axis=1)
    assert np.median(dC) < 30.0, np.median(dC)
    run = run_block(sim.block, initial=net)
    _, ref = bundle_from_truth(sim.block, sim.truth)
    np.testing.assert_array_less(_rms(run.accuracy), 1.5 * _rms(ref))
