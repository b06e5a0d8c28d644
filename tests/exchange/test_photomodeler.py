"""PhotoModeler's export (DBAT's camera-calibration project) read as a block, and its Brown
self-calibration against DBAT's published one (PROVENANCE.md, case A)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REALDATA, requires_realdata

from aerotri.adjust.selfcal import SelfCalOptions, adjust_selfcal
from aerotri.cli.main import cli
from aerotri.errors import BlockFormatError
from aerotri.exchange.photomodeler import import_photomodeler, photomodeler_camera
from aerotri.pipeline.block import start_values

CAMCAL = REALDATA / "dbat_camcal"
EXPORT = CAMCAL / "source" / "dbat" / "pmexports" / "camcal-pmexport.txt"
CONTROL = CAMCAL / "source" / "dbat" / "ref" / "camcal-fixed.txt"
DBAT_MODEL1 = "brown:dc,dx0,dy0,k1,k2,k3,p1,p2"


@pytest.fixture(scope="module")
def camcal():
    if not CAMCAL.is_dir():
        pytest.skip("real data not found")
    return import_photomodeler(EXPORT, CONTROL, name="camcal")


@requires_realdata
def test_import_reads_the_project(camcal):
    b = camcal.block
    assert len(b.photos) == 21 and len(b.image) == 2074
    assert len(b.image.point_ids) == 100 and len(b.ground) == 4
    cam = b.cameras["camera"]
    assert cam.sigma_mm == pytest.approx(0.1 * 5.43764 / 1704)
    # PhotoModeler's angles are aerotri's (kappa first in the file): photo 1
    assert np.degrees(b.exterior.opk_rad[0]) == pytest.approx([-39.42, -1.181, -179.839])


@requires_realdata
def test_brown_selfcalibration_reproduces_dbat(camcal):
    want = json.loads((CAMCAL / "expected.json").read_text())["dbat"][
        "model1_backward_K1K2K3P1P2"]
    b = camcal.block
    init = start_values(b).network
    res = adjust_selfcal(b, init, calibrate=SelfCalOptions(DBAT_MODEL1, select="flag"),
                         reject_threshold=None, robust="none")
    got = photomodeler_camera(res.calibration[0], b.cameras["camera"])
    for name, (v, s) in got.items():
        ref = want["camera"][name]
        # within a hundredth of DBAT's sigma (and its printed digits), the sigmas to 2 %
        assert abs(v - ref["value"]) < max(0.01 * ref["std"], 5e-5 * abs(ref["value"])), \
            (name, v, ref)
        assert s == pytest.approx(ref["std"], rel=0.02), (name, s, ref)
    assert res.redundancy == want["redundancy"]
    assert res.sigma0 == pytest.approx(want["sigma0"], abs=0.002)   # sigma(sigma0) ~ 0.02


def test_bad_export_names_file_and_line(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("title\n 0.0005 20 2272 1704\n defaults\n 7.4 3.6 2.6 x\n" + "\n" * 3)
    with pytest.raises(BlockFormatError, match="line 4"):
        import_photomodeler(p)


@requires_realdata
def test_cli_import_photomodeler(tmp_path):
    out = tmp_path / "camcal"
    res = CliRunner().invoke(cli, ["import", "photomodeler", str(EXPORT), str(CONTROL),
                                   str(out)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert (out / "block.toml").is_file() and (out / "exterior.csv").is_file()
