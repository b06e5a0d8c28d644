"""The block-level RO rejection policy of orient_block: a tolerance from the observed
y-parallax scale when the a-priori sigma is optimistic, and control never all rejected."""

from __future__ import annotations

from dataclasses import replace

import pytest

from aerotri.block import Block
from aerotri.diagnostics import with_code
from aerotri.relative import ROOptions
from aerotri.relative.block import OPTIMISTIC, TOLERANCE_K, observed_scale_mm, orient_block
from aerotri.simulation import SimulationConfig, simulate


def _block(sigma_mm=0.01, apriori_mm=None, seed=1, **kw):
    """A 3 x 8 simulated block; ``apriori_mm`` replaces the cameras' image sigma."""
    b = simulate(SimulationConfig(n_strips=3, photos_per_strip=8, sigma_mm=sigma_mm,
                                  seed=seed, **kw)).block
    if apriori_mm is None:
        return b
    cams = {k: replace(c, sigma_mm=apriori_mm) for k, c in b.cameras.items()}
    return Block(b.name, cams, b.photo_camera, b.strips, b.image, b.ground)


def test_observed_scale_matches_the_simulated_noise():
    b = _block(0.01)
    s = observed_scale_mm([m.result for m in orient_block(b, ROOptions(reject="none"))])
    # y-parallax sigma sqrt(2) * 10 um; measured 13.8-15.7 um over seeds 1-5
    assert 0.85 * 14.1e-3 < s < 1.2 * 14.1e-3


@pytest.mark.parametrize("rate", [0.0, 0.05])
def test_clean_or_blundered_block_keeps_the_a_priori_tolerance(rate):
    ro = orient_block(_block(0.01, blunder_rate=rate, blunder_mm=0.2))
    # blunders smear into a model's residuals; the scale after rejection is the noise
    assert not ro.warnings
    if rate == 0:
        assert sum(len(m.result.rejected) for m in ro) <= 2


def test_optimistic_sigma_is_named_and_the_tolerance_follows_the_data():
    b = _block(0.01, apriori_mm=0.0025)
    ro = orient_block(b)
    (w,) = with_code(ro.warnings, "ro.sigma_optimistic")
    assert w.figure("sigma_um") == pytest.approx(2.5) and "3.5 um" in w.message
    assert 0.85 * 14.1 < w.figure("observed_um") < 1.2 * 14.1
    assert w.figure("tolerance_um") == pytest.approx(TOLERANCE_K * w.figure("observed_um"))
    # with the a-priori tolerance (3 x 3.5 um) the rejection runs to the floor of points
    literal = orient_block(b, ROOptions(tolerance_k=None, tolerance_mm=3 * 0.0035))
    assert (sum(len(m.result.rejected) for m in ro)
            < 0.2 * sum(len(m.result.rejected) for m in literal))


def test_an_explicit_tolerance_is_left_alone():
    b = _block(0.01, apriori_mm=0.0025)
    ro = orient_block(b, ROOptions(tolerance_mm=0.05))
    assert not with_code(ro.warnings, "ro.sigma_optimistic")


def test_optimistic_factor_is_clearly_above_the_scatter():
    assert OPTIMISTIC >= 1.5


@pytest.mark.parametrize("reject", ["tolerance", "snooping"])
def test_rejection_never_removes_all_control_of_a_model(reject):
    b = _block(0.005, seed=3)
    g = b.ground
    # make every control point of the block a y-parallax blunder on its right photos
    ctrl = {p for p, r in zip(g.ids, g.roles) if r == "control"}
    img = b.image
    xy = img.xy_mm.copy()
    for r in range(len(img)):
        odd = int(img.photo_ids[img.photo_idx[r]][-1]) % 2
        if img.point_ids[img.point_idx[r]] in ctrl and odd:
            xy[r, 1] += 0.08
    img2 = replace(img, xy_mm=xy)
    b2 = Block(b.name, b.cameras, b.photo_camera, b.strips, img2, b.ground)
    ro = orient_block(b2, ROOptions(reject=reject))
    for m in ro:
        here = [i for i, p in enumerate(m.point_ids) if p in ctrl]
        if here and m.ok:
            assert m.result.used[here].any(), m
    kept = with_code(ro.warnings, "ro.control_kept")
    assert kept and all(set(w.points) <= ctrl and len(w.models) == 1 for w in kept)
