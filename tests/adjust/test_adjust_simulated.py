"""End to end on the project's simulator: RO, chaining initial values, both adjustments."""

import numpy as np
import pytest
from adjust_synth import normalised_differences

from aerotri.pipeline import ro_options_for
from aerotri.pipeline.block import run_block
from aerotri.simulation import SimulationConfig, simulate


def _sim(seed, sigma_mm, n_strips=3, photos=6, control="strip"):
    cfg = SimulationConfig(seed=seed, n_strips=n_strips, photos_per_strip=photos,
                           sigma_mm=sigma_mm, n_check=20, control_sigma_xy_m=0.01,
                           control_sigma_z_m=0.01, control=control)
    return simulate(cfg)


@pytest.mark.parametrize("control", ["strip", "block"])
@pytest.mark.parametrize("method", ["bundle", "independent-models"])
def test_noise_free_simulated_block_recovered_to_1mm(method, control):
    # "block" control: horizontal points on the perimeter, vertical chains across strips
    sim = _sim(3, 0.0, n_strips=4 if control == "block" else 3,
               photos=8 if control == "block" else 6, control=control)
    if control == "block":
        assert {"horizontal", "vertical"} <= set(sim.block.ground.roles)
    run = run_block(sim.block, method=method, ro=ro_options_for(sim.block), covariance="none",
                    reject_threshold=None)
    net = run.result.network
    assert len(net.point_ids) == len(sim.truth.point_ids)
    assert np.abs(net.XYZ_m - sim.truth.point_xyz(net.point_ids)).max() < 1e-3
    pos = {p: i for i, p in enumerate(sim.truth.photo_ids)}
    C = sim.truth.C_m[[pos[p] for p in net.photo_ids]]
    assert np.abs(net.C_m - C).max() < 1e-3
    assert run.check.dXYZ_m.shape[0] == 20


def _ratio(seeds, method, model_covariance="intersection", **kw):
    d2, s2 = [], []
    for seed in seeds:
        sim = _sim(seed, 0.005, **kw)
        b = sim.block
        ties = [p for p in b.image.point_ids if b.point_role(p) in ("tie", "check")]
        run = run_block(b, method=method, ro=ro_options_for(b), covariance=ties,
                        reject_threshold=None,
                        model_covariance=model_covariance)
        net, ids = run.result.network, run.result.predicted_ids
        d = net.XYZ_m[[net.point_index(p) for p in ids]] - sim.truth.point_xyz(ids)
        d2.append(d ** 2)
        s2.append(run.result.predicted_sigma_m ** 2)
    return np.sqrt(np.mean(np.vstack(d2), 0)) / np.sqrt(np.mean(np.vstack(s2), 0))


def test_empirical_rms_matches_predicted_bundle_small():
    r = _ratio((1, 2), "bundle")
    assert np.all(np.abs(r - 1) < 0.35), r


@pytest.mark.slow
@pytest.mark.parametrize("method,model_covariance", [
    ("bundle", "intersection"), ("independent-models", "intersection"),
    ("independent-models", "propagated")])
def test_empirical_rms_matches_predicted_within_25_percent(method, model_covariance):
    r = _ratio(range(1, 7), method, model_covariance, n_strips=3, photos=8)
    assert np.all(np.abs(r - 1) < 0.25), r


def test_bundle_and_independent_models_agree_on_simulated_block():
    sim = _sim(5, 0.005)
    b = sim.block
    ties = [p for p in b.image.point_ids if b.point_role(p) in ("tie", "check")]
    runs = {m: run_block(b, method=m, ro=ro_options_for(b), covariance=ties, reject_threshold=None)
            for m in ("bundle", "independent-models")}
    rb, ri = runs["bundle"].result, runs["independent-models"].result
    common, z = normalised_differences(rb, ri)
    assert len(common) > 40
    # both use the same image noise, so the difference is well inside either precision
    assert np.sqrt(np.mean(z ** 2)) < 1.0
    assert np.abs(z).max() < 4.0
