"""Block assembly from strips (real RO, synthetic blocks)."""

from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from aerotri.block import GroundPoints, ImageObservations
from aerotri.chaining import assemble_block_detailed
from aerotri.chaining.block import Attachment
from aerotri.cli.main import cli
from aerotri.diagnostics import with_code
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.rotations import matrix_to_opk
from aerotri.io.writer import write_block
from aerotri.model import form_models
from aerotri.pipeline import ro_options_for
from aerotri.pipeline.block import run_block
from aerotri.relative import ROOptions
from aerotri.relative.block import orient_block

from .synth import make_block


def _assemble(block, ro=None):
    """The block's strips chained into the ground frame from its own relative orientations
    (what the pipeline hands to chaining)."""
    block_ro = orient_block(block, ro if ro is not None else ROOptions())
    return assemble_block_detailed(block, block_ro=block_ro, models=form_models(block_ro))

def _truth_errors(syn, net):
    tr = syn.truth
    X = tr.XYZ_m[[tr.point_index(p) for p in net.point_ids]]
    idx = [tr.photo_index(p) for p in net.photo_ids]
    dR = np.einsum("nji,njk->nik", tr.R_photo_to_frame[idx], net.R_photo_to_frame)
    return (np.abs(net.XYZ_m - X).max(), np.abs(net.C_m - tr.C_m[idx]).max(),
            np.abs(matrix_to_opk(dR)).max())


def test_noise_free_block_with_an_uncontrolled_strip_attached_by_ties():
    syn = make_block(n_strips=3, n_photos=5, westward=(1,), no_control=(1,))
    a = _assemble(syn.block)
    assert a.attached["1"].kind is a.attached["3"].kind is Attachment.CONTROL
    assert a.attached["2"].kind is Attachment.TIES and a.attached["2"].neighbours
    assert str(a.attached["2"]).startswith("ties to") and not a.attached["2"].left_out
    net = a.network
    assert set(net.photo_ids) == set(syn.block.photos)
    in_models = {p for m in syn.block.models for p in syn.block.pair(m.left, m.right)[0]}
    assert set(net.point_ids) == in_models
    dx, dc, dr = _truth_errors(syn, net)
    assert dx < 1e-6 and dc < 1e-6 and dr < 1e-9


def test_noisy_block_initial_values_are_close():
    syn = make_block(n_strips=2, n_photos=6, sigma_mm=0.005, no_control=(0,), seed=3)
    net = _assemble(syn.block).network
    dx, dc, dr = _truth_errors(syn, net)
    # inside the convergence basin of a Gauss-Newton bundle: a few per cent of the flying
    # height in position, a few hundredths of a radian in rotation.  (Strip 1 hangs on one
    # row of ties, nearly a line: its roll about that row is weakly determined.)
    H = 800.0
    assert dx < 0.02 * H and dc < 0.02 * H and dr < 0.02


def test_strip_without_control_or_ties_is_named():
    syn = make_block(n_strips=2, n_photos=4, no_control=(1,))
    blk = syn.block
    g = blk.ground
    # strip 2 keeps only points that strip 1 does not see: drop the shared row's points
    s1 = {blk.image.point_ids[q] for p in blk.strip("1").photos
          for q in blk.image.point_idx[blk.image.rows_of_photo(p)]}
    keep = np.array([not (blk.image.point_ids[q] in s1 and
                          blk.image.photo_ids[ph] in blk.strip("2").photos)
                     for ph, q in zip(blk.image.photo_idx, blk.image.point_idx)])
    from dataclasses import replace

    from aerotri.block import ImageObservations
    img = ImageObservations(blk.image.photo_ids, blk.image.point_ids,
                            blk.image.photo_idx[keep], blk.image.point_idx[keep],
                            blk.image.xy_mm[keep])
    blk2 = replace(blk, image=img, ground=GroundPoints(g.ids, g.roles, g.XYZ_m, g.sigma_m))
    with pytest.raises(DegenerateGeometryError) as e:
        _assemble(blk2)
    msg = str(e.value)
    assert "strip 2" in msg and "0 tie point" in msg and "model 1 (201-202)" in msg


def test_camera_precision_replaces_the_options_sigma():
    """orient_block solves every model with its camera's sigma_mm, so default options and
    ro_options_for (which sets the camera's sigma) give the same network."""
    syn = make_block(n_strips=2, n_photos=4, sigma_mm=0.004, seed=6)
    a = _assemble(syn.block, ROOptions(weights="equal", reject="none", sigma_mm=0.05)).network
    b = _assemble(syn.block, ro_options_for(syn.block, weights="equal", reject="none")).network
    np.testing.assert_allclose(a.XYZ_m, b.XYZ_m, atol=1e-9)
    assert a.photo_ids == tuple(dict.fromkeys(syn.block.photos))


def test_chaining_warnings_reach_aerotri_block(tmp_path):
    """An x-parallax blunder (invisible to the RO) on one photo of a triple-overlap point
    spoils the point's height in one model only: its connection stands out, and the
    warning reaches the assembly, run_block and the printed summary of ``aerotri block``."""
    syn = make_block(n_strips=2, n_photos=5, sigma_mm=0.003, seed=6)
    b, img = syn.block, syn.block.image
    photos = b.strips[0].photos[1:4]

    def on(photo):
        return {img.point_ids[q] for q in img.point_idx[img.rows_of_photo(photo)]}

    point = sorted(on(photos[0]) & on(photos[1]) & on(photos[2]))[0]
    xy = np.array(img.xy_mm)
    row = [i for i in img.rows_of_photo(photos[2]) if img.point_ids[img.point_idx[i]] == point]
    xy[row[0], 0] += 0.2
    bad = replace(b, image=ImageObservations(img.photo_ids, img.point_ids, img.photo_idx,
                                             img.point_idx, xy))
    want = f"strip 1: connection of model 3 ({photos[1]}-{photos[2]})"
    codes = ("chaining.connection_downweighted", "chaining.connection_outlier")
    got = with_code(_assemble(bad).warnings, *codes)
    assert any(w.models == ("1:2",) and point in w.points for w in got)
    assert all(w.message.startswith(want) for w in got if w.models == ("1:2",))
    assert not _assemble(b).warnings
    assert any(w.models == ("1:2",) for w in with_code(run_block(bad).initial_warnings,
                                                       *codes))
    path = write_block(bad, tmp_path / "bad")
    res = CliRunner().invoke(cli, ["block", str(path)])
    assert res.exit_code == 0, res.output
    assert f"warning: {want}" in res.output
