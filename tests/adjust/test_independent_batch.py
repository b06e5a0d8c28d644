"""The independent models' batched point factors (aerotri.adjust.apfactor.RowCache) and
the Python-driven Levenberg-Marquardt (aerotri.adjust.lm): the batch's Jacobians against
finite differences and against the single factor, the iteration against gtsam's own, and
noise-free recovery."""

import json

import gtsam
import numpy as np
import pytest
from adjust_synth import make_block, perturb, truth_models
from click.testing import CliRunner
from test_adjust_independent import _central_differences

from aerotri.adjust import adjust_independent_models
from aerotri.adjust import independent as ind
from aerotri.adjust.lm import levenberg_marquardt
from aerotri.cli.main import cli
from aerotri.diagnostics import with_code
from aerotri.geometry.rotations import opk_to_matrix


def _random_similarities(rng, n):
    R = np.array([opk_to_matrix(*rng.uniform(-np.pi, np.pi, 3)) for _ in range(n)])
    return R, rng.normal(0, 100, (n, 3)), rng.uniform(1e-3, 2.0, n)


def test_batched_error_is_the_single_error_and_its_finite_differences():
    rng = np.random.default_rng(7)
    R, t, s = _random_similarities(rng, 5)
    X, m = rng.normal(0, 500, (5, 3)), rng.normal(0, 1, (5, 3))
    e, JS, JX = ind.similarity_point_error(R, t, s, X, m)
    assert e.shape == (5, 3) and JS.shape == (5, 3, 7) and JX.shape == (5, 3, 3)
    for i in range(5):
        e1, JS1, JX1 = ind.similarity_point_error(R[i], t[i], s[i], X[i], m[i])
        np.testing.assert_array_equal(e[i], e1)
        np.testing.assert_allclose(JS[i], JS1, rtol=1e-15, atol=1e-12)
        S = gtsam.Similarity3(gtsam.Rot3(R[i]), t[i], s[i])
        nJS, nJX = _central_differences(S, X[i], m[i])
        np.testing.assert_allclose(JS[i], nJS, rtol=1e-6, atol=1e-6 * np.abs(nJS).max())
        np.testing.assert_allclose(JX[i], nJX, rtol=1e-9, atol=1e-10)


def _rows_case(rng):
    """3 similarities, 4 points, 8 rows: the batch's graph, the single factors' graph and
    their values."""
    R, t, s = _random_similarities(rng, 3)
    X = rng.normal(0, 500, (4, 3))
    model = np.array([0, 0, 1, 1, 2, 2, 0, 1])
    point = np.array([0, 1, 1, 2, 2, 3, 3, 0])
    m = rng.normal(0, 1, (8, 3))
    sim_keys = [ind._S + k for k in range(3)]
    keys = [ind._L + int(j) for j in point]
    batch = ind._PointRows(sim_keys, model, keys, m)
    unit = gtsam.noiseModel.Unit.Create(3)
    batched = [batch.custom_factor(q, [sim_keys[model[q]], keys[q]], unit) for q in range(8)]
    single = [ind.similarity_factor(sim_keys[model[q]], keys[q], m[q], unit) for q in range(8)]
    values = gtsam.Values()
    for k in range(3):
        values.insert(sim_keys[k], gtsam.Similarity3(gtsam.Rot3(R[k]), t[k], s[k]))
    for j in range(4):
        values.insertPoint3(ind._L + j, X[j])
    return batched, single, values


def _assert_same_linearisation(batched, single, values):
    for fb, fs in zip(batched, single):
        Ab, bb = fb.linearize(values).jacobian()
        As, bs = fs.linearize(values).jacobian()
        np.testing.assert_allclose(Ab, As, rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(bb, bs, rtol=1e-14, atol=1e-12)
        assert fb.error(values) == pytest.approx(fs.error(values), rel=1e-14)


def test_row_cache_linearises_as_the_single_factors_and_follows_the_values():
    rng = np.random.default_rng(3)
    batched, single, values = _rows_case(rng)
    _assert_same_linearisation(batched, single, values)
    # new values (as an optimiser's trial step): every factor sees them, in any order
    moved = values.retract(gtsam.VectorValues(_delta(values, rng)))
    _assert_same_linearisation(batched[::-1], single[::-1], moved)
    _assert_same_linearisation(batched, single, values)


def _delta(values, rng):
    zero = values.zeroVectors()
    out = {}
    for k in values.keys():
        out[k] = rng.normal(0, 1e-3, len(zero.at(k)))
    vv = gtsam.VectorValues()
    for k, d in out.items():
        vv.insert(k, d)
    return vv


def _model_graph(seed=4):
    """The independent-model graph of a small noisy block, as adjust_independent_models
    builds it, with its start values and points-first ordering."""
    syn = make_block(n_strips=3, n_photos=5, sigma_mm=0.005, seed=seed, sigma_ctrl_m=0.01)
    models = truth_models(syn, noisy=True)
    init = perturb(syn.truth)
    obs = ind._Observations.of(syn.block, models, init, [])
    priors = ind._priors(syn.block, obs, None)
    sims, U = ind._initial_unknowns(models, obs, init)
    adj = ind._ModelProblem(models, obs, priors, False, sims, U, 50)
    graph = adj._graph("none")
    values = gtsam.Values()
    for k, (R, t, s) in enumerate(sims):
        values.insert(ind._S + k, gtsam.Similarity3(gtsam.Rot3(R), t, s))
    for u in range(adj.n_unknowns):
        values.insertPoint3(adj._key(u), U[u])
    order = gtsam.Ordering()
    for u in range(adj.n_unknowns):
        order.push_back(adj._key(u))
    for k in range(len(models)):
        order.push_back(ind._S + k)
    return adj, graph, values, order


def test_python_driven_lm_is_gtsams_iteration():
    adj, graph, values, order = _model_graph()
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    params.setOrdering(order)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    ref = opt.optimize()
    run = levenberg_marquardt(graph, values, order, rel_tol=1e-10, abs_tol=1e-12)
    assert run.iterations == opt.iterations()
    assert run.final_error == pytest.approx(opt.error(), rel=1e-12)
    assert run.initial_error == pytest.approx(graph.error(values), rel=1e-15)
    for u in range(adj.n_unknowns):
        k = adj._key(u)
        np.testing.assert_allclose(run.values.atPoint3(k), ref.atPoint3(k), rtol=0, atol=1e-8)
    for k in range(len(adj.models)):
        a, b = run.values.atSimilarity3(ind._S + k), ref.atSimilarity3(ind._S + k)
        np.testing.assert_allclose(a.matrix(), b.matrix(), rtol=1e-9, atol=1e-12)


def test_python_driven_lm_stops_at_its_iteration_limit():
    _, graph, values, order = _model_graph()
    run = levenberg_marquardt(graph, values, order, max_iter=1)
    assert run.iterations == 1 and run.final_error < run.initial_error


def test_noise_free_block_recovered_to_1e_8():
    syn = make_block(n_strips=3, n_photos=5, west_east=True, sigma_ctrl_m=0.01)
    res = adjust_independent_models(syn.block, truth_models(syn), perturb(syn.truth),
                                    covariance="none", reject_threshold=None)
    t = syn.truth
    X = np.array([t.XYZ_m[t.point_index(p)] for p in res.network.point_ids])
    C = np.array([t.C_m[t.photo_index(p)] for p in res.network.photo_ids])
    assert res.converged
    assert np.abs(res.network.XYZ_m - X).max() < 1e-8
    assert np.abs(res.network.C_m - C).max() < 1e-8


def _control_blunder_case(dz_m=2.0, seed=5):
    syn = make_block(n_strips=3, n_photos=6, sigma_mm=0.005, seed=seed, sigma_ctrl_m=0.01)
    g = syn.block.ground
    ctrl = [i for i, r in enumerate(g.roles) if r == "control"]
    # a control point inside the block's outline (seen in several models)
    count = {}
    for m in truth_models(syn):
        for p in m.point_ids:
            count[p] = count.get(p, 0) + 1
    i = max(ctrl, key=lambda i: count.get(g.ids[i], 0))
    XYZ = g.XYZ_m.copy()
    XYZ[i, 2] += dz_m
    from dataclasses import replace
    block = replace(syn.block, ground=replace(g, XYZ_m=XYZ))
    return syn, block, g.ids[i]


def test_a_control_blunder_is_named_and_its_height_rejected():
    syn, block, name = _control_blunder_case()
    res = adjust_independent_models(block, truth_models(syn, noisy=True), perturb(syn.truth),
                                    reject_threshold=4.0, covariance="none")
    suspects = [t for t in res.control_tests if t.suspect]
    assert [t.point for t in suspects] == [name]
    t = suspects[0]
    # its height; its plan too where the bent block had pushed it over (the test values
    # are those at the rejection, the residuals those of the end)
    assert t.rejected in ("Z", "XYZ") and t.kept
    assert t.w[2] > 4.0 and 0.0 < t.redundancy[2] < 1.0
    assert t.residual_m[2] == pytest.approx(-2.0, abs=0.2)
    # its model points are not blamed, and the point lands at its true height
    assert not any(r.point == name for r in res.rejected)
    truth = syn.truth.XYZ_m[syn.truth.point_index(name)]
    assert abs(res.network.XYZ_m[res.network.point_index(name), 2] - truth[2]) < 0.2
    msg = [w for w in with_code(res.warnings, "adjust.control_rejected") if w.points == (name,)]
    assert msg and msg[0].figure("kept_as_tie") is True
    assert msg[0].message.endswith(f"its {t.rejected} rejected, the point kept as a tie point")
    assert [s["point"] for s in res.summary()["control_suspects"]] == [name]
    # every control point is tested, and w has a row per observation
    g = block.ground
    in_adjustment = {p for p in res.network.point_ids
                     if g.get(p) is not None and g.roles[g.get(p)] == "control"}
    assert {t.point for t in res.control_tests} == in_adjustment
    assert res.w.shape == (len(res.residuals),) and np.isfinite(res.sigma0_test)


def test_a_clean_block_has_no_control_suspect():
    syn, block, _ = _control_blunder_case(dz_m=0.0)
    res = adjust_independent_models(block, truth_models(syn, noisy=True), perturb(syn.truth),
                                    reject_threshold=4.0, covariance="none")
    assert not [t for t in res.control_tests if t.suspect]
    w = np.concatenate([t.w for t in res.control_tests])
    assert np.nanmax(w) < 4.0


def test_the_json_report_lists_the_control_suspects(tmp_path):
    # a block with one control point 2 m off (the simulator's fault), through the CLI
    area = tmp_path / "b"
    made = CliRunner().invoke(cli, ["-q", "simulate", "--preset", "area5", "--control",
                                    "block", "--control-blunders", "1", str(area)],
                              catch_exceptions=False)
    assert made.exit_code == 0, made.output
    res = CliRunner().invoke(cli, ["-q", "block", str(area), "--method", "independent-models",
                                   "--json", "-"], catch_exceptions=False)
    assert res.exit_code == 0
    adj = json.loads(res.stdout)["adjustment"]
    sus = adj["control_suspects"]
    assert sus and all(s["suspect"] and s["kept"] for s in sus)
    bad = (area / "truth" / "control_blunders.csv").read_text().splitlines()[1].split(",")[0]
    assert bad in {s["point"] for s in sus}
    assert all(any(w["code"].startswith("adjust.control_") and w.get("points") == [s["point"]]
                   for w in adj["warnings"]) for s in sus)
