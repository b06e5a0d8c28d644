
import numpy as np
import pytest
from conftest import REALDATA
from hypothesis import given, settings
from hypothesis import strategies as st

from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix
from aerotri.geometry.similarity import Similarity, fit_similarity

REAL = REALDATA
ARCSEC = np.pi / 180 / 3600


def _truth(seed=0, n=8, kappa=2.9):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 3)) * [3.0, 1.0, 0.1]
    t = Similarity.from_opk(812.3, 0.02, -0.015, kappa, [5.4e5, 6.1e6, 812.0])
    return x, t


def test_noise_free_recovery():
    x, t = _truth()
    f = fit_similarity(x, t.apply(x))
    assert f.ok
    assert f.transform.scale == pytest.approx(t.scale, rel=1e-12)
    np.testing.assert_allclose(f.transform.R, t.R, atol=1e-11)
    np.testing.assert_allclose(f.transform.T, t.T, atol=1e-6)   # metres at 6e6 m
    assert np.nanmax(np.abs(f.residuals)) < 1e-8


def test_horizontal_and_vertical_control_only():
    """No full point: 3 horizontal + 4 vertical points determine the 7 parameters."""
    x, t = _truth(n=7, kappa=-3.1)
    X = t.apply(x)
    W = np.zeros((7, 3))
    W[:3, :2] = 1.0          # horizontal
    W[3:, 2] = 1.0           # vertical
    X = np.where(W > 0, X, np.nan)
    f = fit_similarity(x, X, W)
    assert f.ok, f.reason
    assert np.abs(matrix_to_opk(f.transform.R.T @ t.R)).max() < 1e-9
    assert f.transform.scale == pytest.approx(t.scale, rel=1e-10)
    np.testing.assert_allclose(f.transform.apply(x), t.apply(x), atol=1e-6)
    assert np.all(np.isnan(f.residuals[:3, 2])) and np.all(np.isnan(f.residuals[3:, :2]))


def test_too_little_control_fails_with_reason():
    x, t = _truth(n=4)
    X = t.apply(x)
    W = np.zeros((4, 3))
    W[:1, :2] = 1.0
    W[1:, 2] = 1.0
    f = fit_similarity(x, X, W)
    assert not f.ok and "too little control" in f.reason
    # three full points on a line
    xl = np.outer(np.linspace(0, 1, 3), [1.0, 2.0, 0.5])
    f = fit_similarity(xl, t.apply(xl))
    assert not f.ok and "determine" in f.reason


@settings(max_examples=25, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5),
       st.floats(0.01, 100.0), st.integers(0, 10_000))
def test_invariance_to_similarity_of_target_and_point_order(kappa, omega, phi, scale, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(6, 3))
    X = rng.normal(size=(6, 3)) * 5 + x * 3          # noisy correspondence
    f1 = fit_similarity(x, X)
    g = Similarity.from_opk(scale, omega, phi, kappa, rng.normal(size=3) * 100)
    f2 = fit_similarity(x, g.apply(X))
    assert f1.ok and f2.ok
    # fitted transformation follows the target similarity; residuals scale with it
    np.testing.assert_allclose(g.compose(f1.transform).apply(x), f2.transform.apply(x),
                               atol=1e-7 * scale * (1 + np.abs(X).max()))
    assert f2.sigma0 == pytest.approx(scale * f1.sigma0, rel=1e-7)
    perm = rng.permutation(6)
    f3 = fit_similarity(x[perm], X[perm])
    np.testing.assert_allclose(f3.transform.apply(x), f1.transform.apply(x), atol=1e-8)


def test_weights_and_robust_downweighting_of_a_blunder():
    x, t = _truth(n=10, seed=3)
    rng = np.random.default_rng(1)
    X = t.apply(x) + rng.normal(scale=0.05, size=(10, 3))
    X[4] += [3.0, -2.0, 4.0]
    plain = fit_similarity(x, X)
    rob = fit_similarity(x, X, robust="huber")

    def err(f):
        return np.abs(f.transform.apply(x) - t.apply(x)).max()

    assert rob.robust_weights[4] < 0.2
    assert np.all(np.delete(rob.robust_weights, 4) > 0.5)
    assert err(rob) < err(plain) / 3
    # a zero weight removes the point entirely
    W = np.ones((10, 3))
    W[4] = 0
    f = fit_similarity(x, X, W)
    assert err(f) < 0.2 and np.all(np.isnan(f.residuals[4]))


def test_autogeokt_model_space_residuals():
    """Residuals in model space: fit ground -> model, invert (see PROVENANCE.md)."""
    d = np.loadtxt(REAL / "autogeokt_3d_similarity/common_points.txt")
    e = np.loadtxt(REAL / "autogeokt_3d_similarity/expected.txt")
    f = fit_similarity(d[:, :3], d[:, 3:])
    assert f.ok
    t = f.transform.inverse()
    # their X = T + s M x with M the Wolf ground-to-image matrix = our R transposed
    opk = matrix_to_opk(t.R.T)
    assert np.abs(opk - e[:3]).max() < 0.01 * ARCSEC
    np.testing.assert_allclose(t.T, e[3:6], atol=1e-5)
    assert t.scale == pytest.approx(e[6], abs=1e-9)
    np.testing.assert_allclose(t.R, opk_to_matrix(*e[:3]).T, atol=1e-7)


def _dewitt():
    sec, cur = [], []
    for line in (REAL / "wolf_dewitt_samples/3DCONF_sample.dat").read_text().splitlines():
        if line.strip().startswith("#"):
            sec.append(cur)
            cur = []
        elif line.strip():
            cur.append([float(v) for v in line.split()[1:]])
    return np.array(sec[0]), np.array(sec[1])


def test_dewitt_3dconf_reference_output():
    """reference_output_dewitt_programs/3DCONF_sample.out, unit weights, X = s M^T x + T."""
    common, other = _dewitt()
    f = fit_similarity(common[:, :3], common[:, 3:])
    assert f.ok and f.redundancy == 11
    t = f.transform
    assert t.scale == pytest.approx(0.99674, abs=5e-6)
    np.testing.assert_allclose(np.degrees(t.opk_rad), [0.0540, -0.1318, -0.0002], atol=5e-5)
    np.testing.assert_allclose(t.T, [219.620, 3.687, -0.060], atol=5e-4)
    assert f.sigma0 == pytest.approx(0.24755, abs=5e-6)
    sd = f.sigmas
    assert sd["scale"] == pytest.approx(0.00051, abs=5e-6)
    np.testing.assert_allclose(np.degrees([sd["omega"], sd["phi"], sd["kappa"]]),
                               [0.0295, 0.0404, 0.0417], atol=5e-5)
    np.testing.assert_allclose([sd["T_x"], sd["T_y"], sd["T_z"]], [0.442, 0.414, 0.420],
                               atol=5e-4)
    np.testing.assert_allclose(f.residuals[0], [0.083, -0.385, 0.112], atol=5e-4)
    np.testing.assert_allclose(f.residuals[4], [-0.115, 0.298, 0.426], atol=5e-4)
    np.testing.assert_allclose(
        t.apply(other),
        [[827.919, 500.595, 470.725], [854.835, 326.217, 87.096], [790.878, 403.805, 85.836],
         [864.319, 376.355, 85.261], [751.191, 287.683, 88.276]], atol=5e-4)


def test_inverse_and_compose():
    x, t = _truth()
    u = Similarity.from_opk(0.5, 0.3, -0.2, 1.0, [1, 2, 3])
    np.testing.assert_allclose(t.inverse().apply(t.apply(x)), x, atol=1e-9)
    np.testing.assert_allclose(t.compose(u).apply(x), t.apply(u.apply(x)), atol=1e-6)


def test_jacobian_against_finite_differences():
    from aerotri.geometry.similarity import _jacobian

    rng = np.random.default_rng(5)
    x = rng.normal(size=(4, 3))
    p = np.array([1.0, -2.0, 3.0, 0.3, -0.2, 2.5, 1.7])

    def f(q):
        return Similarity.from_opk(q[6], q[3], q[4], q[5], q[:3]).apply(x)

    J, R = _jacobian(x[None], p[6:7], p[None, 3:6])
    J, R = J[0], R[0]
    np.testing.assert_allclose(R, opk_to_matrix(*p[3:6]), atol=1e-15)
    h = 1e-6
    num = np.stack([(f(p + h * e) - f(p - h * e)) / (2 * h) for e in np.eye(7)], axis=-1)
    np.testing.assert_allclose(J, num, atol=1e-8)


def test_umeyama_recovers_a_known_similarity():
    """Noise-free: the closed form is exact (Umeyama 1991), batched and one by one."""
    from aerotri.geometry.similarity import umeyama

    rng = np.random.default_rng(0)
    k = 6
    truth = [Similarity.from_opk(rng.uniform(0.1, 10), *rng.uniform(-3, 3, 3),
                                 rng.normal(0, 100, 3)) for _ in range(k)]
    src = rng.normal(0, 10, (k, 9, 3))
    dst = np.stack([t.apply(x) for t, x in zip(truth, src)])
    w = rng.uniform(0.5, 2.0, (k, 9))
    s, R, T = umeyama(src, dst, w)
    for i, t in enumerate(truth):
        assert s[i] == pytest.approx(t.scale, rel=1e-10)
        np.testing.assert_allclose(R[i], t.R, atol=1e-10)
        np.testing.assert_allclose(T[i], t.T, atol=1e-10 * 100)
        s1, R1, T1 = umeyama(src[i], dst[i], w[i])
        assert s1 == pytest.approx(s[i], rel=1e-14)
        np.testing.assert_allclose(R1, R[i], atol=1e-14)
    # a mirror image is not a rotation: det +1 kept
    s, R, _ = umeyama(src[0], dst[0] * [1, 1, -1])
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_batch_equals_one_by_one_including_failures_and_plane_starts():
    """Every problem of a padded batch is the single fit of its own rows, bit for bit in
    the parameters: full control, robust with a blunder, horizontal-and-vertical control
    only (the plane start), too little control, points on a line."""
    from aerotri.geometry.similarity import fit_similarity_batch

    rng = np.random.default_rng(8)
    probs = []
    for i in range(8):
        n = 5 + i
        x, t = _truth(seed=i, n=n, kappa=0.4 * i)
        X = t.apply(x) + rng.normal(0, 0.01, (n, 3))
        W = np.ones((n, 3))
        if i == 1:
            X[2] += 3.0
        if i == 2:
            W[:] = 0.0
            W[:3, :2] = 1.0
            W[3:, 2] = 1.0
        if i == 3:
            W[:] = 0.0
            W[0, :2] = 1.0
            W[1:, 2] = 1.0
        if i == 4:
            x = np.outer(np.linspace(0, 1, n), [1.0, 2.0, 0.5])
            X = t.apply(x)
        probs.append((x, X, W, "huber" if i % 2 else "none"))
    n = max(len(p[0]) for p in probs)
    src, dst = np.zeros((8, n, 3)), np.full((8, n, 3), np.nan)
    W, mask = np.zeros((8, n, 3)), np.zeros((8, n), bool)
    for i, (x, X, w, _) in enumerate(probs):
        src[i, :len(x)], dst[i, :len(x)], W[i, :len(x)], mask[i, :len(x)] = x, X, w, True
    fits = fit_similarity_batch(src, dst, W, [p[3] for p in probs], mask)
    assert [f.ok for f in fits] == [True, True, True, False, False, True, True, True]
    for f, (x, X, w, rob) in zip(fits, probs):
        one = fit_similarity(x, X, w, robust=rob)
        assert f.ok == one.ok and f.reason == one.reason
        assert f.residuals.shape == (len(x), 3) and f.robust_weights.shape == (len(x),)
        if f.ok:
            np.testing.assert_array_equal(f.transform.R, one.transform.R)
            assert f.transform.scale == one.transform.scale
            np.testing.assert_array_equal(f.transform.T, one.transform.T)
            np.testing.assert_array_equal(f.robust_weights, one.robust_weights)
            assert f.iterations == one.iterations
    assert fits[1].robust_weights[2] < 0.1
    assert "too little control" in fits[3].reason and "determine" in fits[4].reason
