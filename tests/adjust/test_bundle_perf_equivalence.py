"""The fast paths of the block pipeline against straightforward references on small blocks.

Each speed-up keeps the estimate: the batched similarity against one call per problem, the
chained model connections against fitting each model onto the previous one in the strip
frame, the batched model formation against one model at a time, the pair index against
``Block.pair``, the C++ partial control prior against the ``CustomFactor`` one, the
joint-marginal covariances against ``gtsam.Marginals``, and the bundle's COLAMD photo
ordering against the natural points-first one.  (The reader's fast CSV path is tested in
``tests/blockio/test_reader_fast_path.py``.)
"""

import numpy as np
import pytest
from scipy.linalg import solve_triangular

from aerotri.adjust import adjust_bundle
from aerotri.adjust import bundle as bundle_mod
from aerotri.adjust import noise as adj_noise
from aerotri.adjust.covariance import _inv_upper, marginal_sigmas
from aerotri.chaining.strip import PC_WEIGHT, connect_models, strip_models
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.geometry.similarity import Similarity, fit_similarity, fit_similarity_batch
from aerotri.model import form_models, intersect_models
from aerotri.pipeline import ro_options_for, start_values
from aerotri.relative.block import orient_block
from aerotri.simulation import SimulationConfig, simulate


@pytest.fixture(scope="module")
def sim():
    # block control: full, horizontal and vertical points (the partial priors), 3 strips
    cfg = SimulationConfig(seed=3, n_strips=3, photos_per_strip=6, tie_points=16,
                           control="block", n_check=8, sigma_mm=0.005)
    return simulate(cfg)


@pytest.fixture(scope="module")
def initial(sim):
    return start_values(sim.block, ro_options_for(sim.block)).network


def _problems(seed, k=60, n=9):
    rng = np.random.default_rng(seed)
    cnt = rng.integers(3, n + 1, k)
    mask = np.arange(n)[None, :] < cnt[:, None]
    x = rng.normal(size=(k, n, 3))
    R = opk_to_matrix(*rng.normal(0, 0.3, (3, k)))
    s = rng.uniform(0.5, 2.0, k)
    T = rng.normal(0, 10, (k, 3))
    X = T[:, None] + s[:, None, None] * x @ np.swapaxes(R, 1, 2) \
        + 0.01 * rng.normal(size=(k, n, 3))
    X[::7, 1] += 0.5                                  # blunders for the Huber weights
    x[~mask] = np.nan                                 # padding: never read
    w = np.where(mask, 1.0, 0.0)
    w[:, 0] = 4.0
    x[5, :3] = [[0, 0, 0], [1, 1, 1], [2, 2, 2]]      # collinear: undetermined
    cnt[5] = 3
    mask[5] = np.arange(n) < 3
    robust = np.where(cnt >= 4, "huber", "none")
    return x, X, w, mask, robust


@pytest.mark.parametrize("seed", [0, 1])
def test_similarity_batch_equals_one_call_per_problem(seed):
    x, X, w, mask, robust = _problems(seed)
    fits = fit_similarity_batch(x, X, w, robust, mask)
    downweighted = 0
    for i, b in enumerate(fits):
        r = mask[i]
        ref = fit_similarity(x[i][r], X[i][r], w[i][r], robust=robust[i])
        assert b.ok == ref.ok
        if not ref.ok:
            assert b.reason == ref.reason
            continue
        np.testing.assert_allclose(b.transform.R, ref.transform.R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.transform.T, ref.transform.T, rtol=1e-12, atol=1e-11)
        assert b.transform.scale == pytest.approx(ref.transform.scale, rel=1e-12)
        np.testing.assert_allclose(b.residuals, ref.residuals, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(b.robust_weights, ref.robust_weights, atol=1e-9)
        np.testing.assert_allclose(b.covariance, ref.covariance, rtol=1e-8,
                                   atol=1e-12 * np.abs(ref.covariance).max())
        assert b.sigma0 == pytest.approx(ref.sigma0, rel=1e-9)
        assert b.redundancy == ref.redundancy
        downweighted += bool((b.robust_weights < 1).any())
    assert not fits[5].ok and downweighted >= 3


def _connect_reference(models, pc_weight=PC_WEIGHT):
    """The straightforward chaining: model k fitted onto model k-1 already in the strip
    frame, one fit_similarity per connection."""
    transforms = [Similarity.identity()]
    prev = dict(zip(models[0].point_ids, models[0].XYZ))
    residuals = []
    for k in range(1, len(models)):
        a, b = models[k - 1], models[k]
        pos_b = {p: i for i, p in enumerate(b.point_ids)}
        common = [p for p in a.point_ids if p in pos_b]
        src = np.vstack([b.XYZ[[pos_b[p] for p in common]], b.C_left])
        dst = np.vstack([np.array([prev[p] for p in common]),
                         transforms[k - 1].apply(a.C_right)])
        w = np.r_[np.ones(len(common)), pc_weight]
        fit = fit_similarity(src, dst, w, robust="huber" if len(common) >= 4 else "none")
        transforms.append(fit.transform)
        residuals.append(fit.residuals[:-1])
        prev = dict(zip(b.point_ids, fit.transform.apply(b.XYZ)))
    return transforms, residuals


def test_chained_connections_equal_sequential_fits(sim):
    block = sim.block
    for strip in block.strips:
        models = strip_models(orient_block(block, ro_options_for(block)), strip.id)
        sn = connect_models(strip.id, models)
        ref_t, ref_res = _connect_reference(models)
        for t, r in zip(sn.transforms, ref_t):
            np.testing.assert_allclose(t.R, r.R, atol=1e-11)
            np.testing.assert_allclose(t.T, r.T, atol=1e-10)
            assert t.scale == pytest.approx(r.scale, rel=1e-10)
        for c, r in zip(sn.connections, ref_res):
            np.testing.assert_allclose(c.residuals, r, atol=1e-11)


def test_batched_model_formation_equals_one_model_at_a_time(sim):
    """form_models intersects every model of the block in one padded batch: each model
    must come out as the batch of one of its own points (padding and the base-sign choice
    of the other models do not leak in)."""
    block_ro = orient_block(sim.block, ro_options_for(sim.block))
    models = form_models(block_ro)
    assert len(models) == len(block_ro)
    for mr, m in zip(block_ro, models):
        XYZ, C_r, ypar, _ = intersect_models(mr.xy_left_mm[None], mr.xy_right_mm[None],
                                             [mr.f_mm], [mr.result])
        used = mr.result.used & np.all(np.isfinite(XYZ[0]), axis=1)
        assert m.point_ids == tuple(p for p, u in zip(mr.point_ids, used) if u)
        np.testing.assert_allclose(m.XYZ, XYZ[0][used], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(m.C_right, C_r[0], rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(m.y_parallax_mm, ypar[0][used], rtol=1e-12, atol=1e-15)


def test_block_pair_index_equals_a_scan_of_every_observation(sim):
    """Block.pair uses a per-photo index built from one sort; a plain scan of all rows
    must give the same points and coordinates."""
    block = sim.block
    img = block.image
    for m in block.models:
        rl = np.flatnonzero(img.photo_idx == img.photo_index(m.left))
        rr = np.flatnonzero(img.photo_idx == img.photo_index(m.right))
        common = sorted(set(img.point_idx[rl]) & set(img.point_idx[rr]))
        row = {(img.photo_idx[i], img.point_idx[i]): i for i in np.concatenate([rl, rr])}
        xl0 = img.xy_mm[[row[img.photo_index(m.left), q] for q in common]]
        xr0 = img.xy_mm[[row[img.photo_index(m.right), q] for q in common]]
        ids, xl, xr = block.pair(m.left, m.right)
        assert ids == tuple(img.point_ids[q] for q in common)
        np.testing.assert_array_equal(xl, xl0)
        np.testing.assert_array_equal(xr, xr0)
    assert block.pair(block.photos[0], "no-such-photo")[0] == ()


@pytest.mark.parametrize("axes", [(0, 1), (2,)])
def test_fast_partial_prior_equals_custom_factor(axes):
    import gtsam

    known = np.array([1.0, 2.0, 3.0])[list(axes)]
    sigma = np.array([0.1, 0.2, 0.05])[list(axes)]
    ref = adj_noise.partial_point_prior(7, axes, known, sigma)
    fast = adj_noise.partial_point_prior_fast(7, axes, known, sigma)
    rng = np.random.default_rng(0)
    for _ in range(5):
        v = gtsam.Values()
        v.insertPoint3(7, rng.normal(2.0, 1.0, 3))
        assert fast.error(v) == pytest.approx(ref.error(v), rel=1e-13)
        A0, b0 = ref.linearize(v).jacobian()
        A1, b1 = fast.linearize(v).jacobian()
        # same information matrix and information vector (the fast one has a zero row)
        np.testing.assert_allclose(A1.T @ A1, A0.T @ A0, rtol=1e-13)
        np.testing.assert_allclose(A1.T @ b1, A0.T @ b0, rtol=1e-13, atol=1e-12)


def test_bundle_with_custom_factor_priors_same_minimum(sim, initial, monkeypatch):
    block = sim.block
    assert {"horizontal", "vertical"} <= set(block.ground.roles)
    fast = adjust_bundle(block, initial, reject_threshold=None, covariance="check", robust="none")

    original = adj_noise.control_prior

    def reference_prior(key, role, known_m, sigma_m):
        axes = adj_noise.AXES_OF_ROLE[role]
        if len(axes) == 3:
            return original(key, role, known_m, sigma_m)
        return adj_noise.partial_point_prior(key, axes, np.asarray(known_m)[list(axes)],
                                             np.asarray(sigma_m)[list(axes)])

    monkeypatch.setattr(adj_noise, "control_prior", reference_prior)

    def natural_ordering(graph, n_photos):
        # the straightforward points-first ordering: points, then photos in their order
        import gtsam

        o = gtsam.Ordering()
        pts = sorted(k for k in graph.keyVector() if k < bundle_mod.pose_key(0))
        for k in pts:
            o.push_back(k)
        for i in range(n_photos):
            o.push_back(bundle_mod.pose_key(i))
        return o

    def loop_graph(prob, active, robust, centre_priors, centre_sigma_m):
        # the straightforward graph: one factor constructed per observation in Python
        import gtsam

        graph = gtsam.NonlinearFactorGraph()
        for r in np.flatnonzero(active):
            i = int(prob.obs_photo[r])
            f = float(prob.photo_f[i])
            x, y = prob.xy_mm[r]
            graph.add(gtsam.GenericProjectionFactorCal3_S2(
                np.array([x, -y]), adj_noise.image_noise(prob.photo_sigma[i]),
                bundle_mod.pose_key(i), bundle_mod.point_key(int(prob.obs_point[r])),
                gtsam.Cal3_S2(f, f, 0.0, 0.0, 0.0)))
        for j, role, known, sigma in prob.control:
            graph.add(adj_noise.control_prior(bundle_mod.point_key(j), role, known, sigma))
        assert not centre_priors and robust == "none"
        return graph

    monkeypatch.setattr(bundle_mod, "_ordering", natural_ordering)
    monkeypatch.setattr(bundle_mod, "_build_graph", loop_graph)
    ref = adjust_bundle(block, initial, reject_threshold=None, covariance="check", robust="none")
    assert ref.network.point_ids == fast.network.point_ids
    np.testing.assert_allclose(fast.network.XYZ_m, ref.network.XYZ_m, atol=1e-7)
    np.testing.assert_allclose(fast.network.C_m, ref.network.C_m, atol=1e-7)
    assert fast.sigma0 == pytest.approx(ref.sigma0, rel=1e-9)
    assert fast.final_error == pytest.approx(ref.final_error, rel=1e-9)
    assert fast.predicted_ids == ref.predicted_ids and len(fast.predicted_ids) >= 5
    np.testing.assert_allclose(fast.predicted_sigma_m, ref.predicted_sigma_m, rtol=1e-7)


def _marginals_case(sim, initial, step):
    """The solved graph of the block, every ``step``-th point's key and gtsam.Marginals'
    covariance of it: the reference of the covariance routes."""
    import gtsam

    block = sim.block
    prob = bundle_mod._Problem(block, initial, tuple(dict.fromkeys(block.photos)), [])
    active = np.ones(len(prob.rows), bool)
    alive = np.ones(len(prob.point_ids), bool)
    graph = bundle_mod._build_graph(prob, active, "none", [], None)
    values, *_ = bundle_mod._optimise(graph, bundle_mod._values(prob.R0, prob.C0, prob.X0,
                                                                alive),
                                      len(prob.photo_ids), alive, 50)
    keys = [bundle_mod.point_key(j) for j in range(0, len(prob.point_ids), step)]
    marg = gtsam.Marginals(graph, values)
    ref = np.array([marg.marginalCovariance(k) for k in keys])
    return graph, values, keys, ref, len(prob.photo_ids)


def _assert_route_equals(graph, values, keys, ref, n_photos, method):
    for ordering in (None, bundle_mod._ordering(graph, n_photos)):
        sig, cov = marginal_sigmas(graph, values, keys, ordering=ordering, method=method)
        np.testing.assert_allclose(cov, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
        np.testing.assert_allclose(sig, np.sqrt(np.diagonal(ref, axis1=1, axis2=2)),
                                   rtol=1e-8)


def test_joint_marginal_equals_gtsam_marginals(sim, initial):
    graph, values, keys, ref, n_photos = _marginals_case(sim, initial, 5)
    _assert_route_equals(graph, values, keys, ref, n_photos, "joint")
    _, cov_m = marginal_sigmas(graph, values, keys, method="marginals")
    np.testing.assert_allclose(cov_m, ref, rtol=1e-12)


def test_tree_route_equals_gtsam_marginals(sim, initial):
    """The selected inversion of the Bayes tree gives gtsam.Marginals' covariances, in the
    adjustment's points-first ordering and in COLAMD's, for points and control alike."""
    graph, values, keys, ref, n_photos = _marginals_case(sim, initial, 2)
    _assert_route_equals(graph, values, keys, ref, n_photos, "tree")


def test_inv_upper_is_solve_triangular_bit_for_bit():
    # the tree route's per-clique inverse: the LAPACK call solve_triangular makes, either
    # memory order, the same bits; a NaN is refused as solve_triangular refuses it
    rng = np.random.default_rng(0)
    for n in (3, 6, 9, 30):
        for order in ("C", "F"):
            R = np.array(np.triu(rng.standard_normal((n, n)) + 5 * np.eye(n)), order=order)
            assert np.array_equal(_inv_upper(R), solve_triangular(R, np.eye(n)))
    with pytest.raises(ValueError):
        _inv_upper(np.array([[np.nan]]))
    with pytest.raises(np.linalg.LinAlgError):
        _inv_upper(np.zeros((3, 3)))
