"""Monte Carlo studies: reproducible bytes on every back end, resuming, the summary, and
predicted against Monte Carlo sigmas on a correctly modelled simulation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.stats import chi2

from aerotri.cli.main import cli
from aerotri.design.montecarlo import (
    BLOCK_COLUMN,
    Study,
    format_summary,
    read_design,
    run_realisation,
    run_study,
    summary_csv,
)
from aerotri.design.runner import dask_available
from aerotri.errors import AerotriError
from aerotri.pipeline.table4 import COLUMNS
from aerotri.simulation import SimulationConfig, preset
from tests.design.conftest import small_design

needs_dask = pytest.mark.skipif(not dask_available(), reason="dask.distributed not installed")


def _files(d):
    """Every file of a study directory except the timings, as bytes."""
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file() and p.name != "timings.json"}


def _without_provenance(d):
    """:func:`_files`, the JSON files without their ``provenance`` (command, time, options
    as given: what differs between two runs of one study by design)."""
    out = {}
    for name, data in _files(d).items():
        if name.endswith(".json"):
            doc = json.loads(data)
            if isinstance(doc, dict):
                doc.pop("provenance", None)
            data = json.dumps(doc, sort_keys=True).encode()
        out[name] = data
    return out


def test_realisation_i_uses_first_seed_plus_i(small):
    st = Study(small, runs=3, seed=40)
    assert [st.task(i).config.seed for i in range(3)] == [40, 41, 42]
    assert st.task(2).config == small.__class__(**{**small.__dict__, "seed": 42})


def test_realisation_runs_every_table4_column(small):
    r = run_realisation(Study(small, 1, 5).task(0))
    assert r["index"] == 0 and r["seed"] == 5
    assert set(r["cells"]) == set(COLUMNS)
    for col in COLUMNS:
        c = r["cells"][col]
        assert "error" not in c, c
        # a few centimetres at 1:8000 with 5 um image noise
        assert 0.001 < c["m_x"] < 0.5 and 0.001 < c["m_z"] < 1.0
    assert r["predicted"]["n"] == len(r["check_points"]) == small.n_check
    assert 0.5 < r["cells"][BLOCK_COLUMN]["sigma0"] < 1.6


def test_serial_results_and_summary(tmp_path, small):
    st = Study(small, runs=3, seed=1, block_only=True)
    out = run_study(st, tmp_path / "s", workers=0)
    assert (out.computed, out.skipped, out.backend) == (3, 0, "serial")
    s = out.summary
    assert s["runs"] == 3 and s["seeds"] == [1, 3]
    col = s["columns"][BLOCK_COLUMN]
    vals = [json.loads((tmp_path / "s" / "results" / f"{i:06d}.json").read_text())
            ["cells"][BLOCK_COLUMN]["m_z"] for i in range(3)]
    assert col["m_z"]["median_m"] == pytest.approx(np.median(vals))
    assert col["m_z"]["p5_m"] <= col["m_z"]["median_m"] <= col["m_z"]["p95_m"]
    assert set(s["columns"]) == {BLOCK_COLUMN}
    text = format_summary(s)
    assert "predicted (a priori)" in text and BLOCK_COLUMN in text
    csv_lines = summary_csv(s).splitlines()
    assert csv_lines[0].startswith("column,axis,n,median_m")
    assert len(csv_lines) == 1 + 3 + 6


def test_paper_values_beside_a_preset_area():
    st = Study(preset("area5"), runs=1, seed=105)
    from aerotri.design.montecarlo import summarise

    fake = {"index": 0, "seed": 105, "cells": {c: {"m_x": 0.1, "m_y": 0.1, "m_z": 0.1}
                                                for c in COLUMNS},
            "predicted": None, "check_points": []}
    s = summarise(st, [fake])
    assert s["paper_cm"]["columns"]["block, without"] == {"m_x": 12, "m_y": 12, "m_z": 6.5}
    assert "paper" in format_summary(s)
    # a variant of the area is not the paper's design
    variant = Study(preset("area5", control="corners"), runs=1, seed=105)
    assert "paper_cm" not in summarise(variant, [fake])


def test_resume_recomputes_only_the_missing_realisation(tmp_path, small):
    st = Study(small, runs=3, seed=7, block_only=True)
    d = tmp_path / "study"
    run_study(st, d, workers=0)
    before = _files(d)
    (d / "results" / "000001.json").unlink()
    mtimes = {i: (d / "results" / f"{i:06d}.json").stat().st_mtime_ns for i in (0, 2)}
    out = run_study(st, d, workers=0)
    assert (out.computed, out.skipped) == (1, 2)
    assert _files(d) == before
    assert {i: (d / "results" / f"{i:06d}.json").stat().st_mtime_ns
            for i in (0, 2)} == mtimes
    timings = json.loads((d / "timings.json").read_text())
    assert list(timings["task_s"]) == ["1"]
    # more runs extend the study
    out = run_study(Study(small, runs=4, seed=7, block_only=True), d, workers=0)
    assert (out.computed, out.skipped) == (1, 3)


def test_a_directory_of_another_study_is_refused(tmp_path, small):
    run_study(Study(small, 1, 7, block_only=True), tmp_path, workers=0)
    with pytest.raises(AerotriError, match="different study"):
        run_study(Study(small, 1, 8, block_only=True), tmp_path, workers=0)


def test_design_file(tmp_path):
    f = tmp_path / "d.toml"
    f.write_text('preset = "area5"\ncontrol = "corners-chains"\nsigma_mm = 0.008\n')
    cfg = read_design(f)
    assert (cfg.name, cfg.control, cfg.sigma_mm, cfg.n_strips) == ("area5", "corners-chains",
                                                                   0.008, 6)
    f.write_text('n_strips = 3\nformat_mm = [230.0, 230.0]\n')
    assert read_design(f).format_mm == (230.0, 230.0)
    f.write_text('preset = "area5"\nsigma = 1\n')
    with pytest.raises(AerotriError, match="unknown design field.*sigma_mm"):
        read_design(f)
    f.write_text('n_strips = 0\n')
    with pytest.raises(AerotriError, match="n_strips must be >= 1"):
        read_design(f)


def test_cli_needs_one_design(tmp_path):
    r = CliRunner().invoke(cli, ["montecarlo", "--runs", "1"])
    assert r.exit_code == 2 and "exactly one of --preset and --design" in r.output


def test_cli_serial_json_and_csv(tmp_path):
    f = tmp_path / "d.toml"
    f.write_text('name = "tiny"\nn_strips = 2\nphotos_per_strip = 4\nn_check = 4\n')
    r = CliRunner().invoke(cli, ["-q", "montecarlo", "--design", str(f), "--runs", "2",
                                 "--serial", "--block-only", "--out", str(tmp_path / "o"),
                                 "--json", str(tmp_path / "s.json"),
                                 "--csv", str(tmp_path / "s.csv")])
    assert r.exit_code == 0, r.output
    assert "tiny: 2 realisations (seeds 0..1)" in r.output
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["columns"][BLOCK_COLUMN]["n_ok"] == 2
    assert (tmp_path / "s.json").read_bytes() == (tmp_path / "o" / "summary.json").read_bytes()
    assert (tmp_path / "s.csv").read_bytes() == (tmp_path / "o" / "summary.csv").read_bytes()


@needs_dask
def test_serial_one_and_two_workers_byte_identical(tmp_path):
    st = Study(small_design(name="ident"), runs=4, seed=3)
    for name, workers in (("serial", 0), ("w1", 1), ("w2", 2)):
        out = run_study(st, tmp_path / name, workers=workers)
        # one worker runs in this process: a cluster of one would only add its start-up
        assert out.computed == 4 and out.backend == ("local" if workers == 2 else "serial")
    ref = _files(tmp_path / "serial")
    assert len(ref) == 4 + 3
    assert _files(tmp_path / "w1") == ref
    assert _files(tmp_path / "w2") == ref


def test_predicted_and_monte_carlo_sigmas_agree_on_a_correct_model(tmp_path):
    """No systematic errors, no blunders, control noise matching its sigma: the check-point
    errors d of the block bundle are N(0, sigma) with sigma its predicted marginal sigmas,
    so sum (d / sigma)^2 over the n pooled coordinates of an axis is chi-square with n
    degrees of freedom (to the linearisation), and the Monte Carlo RMS matches the RMS
    predicted sigma within the same band."""
    cfg = SimulationConfig(name="clean", n_strips=3, photos_per_strip=6, n_check=12,
                           sigma_mm=0.005, relief_m=30.0, blunder_rate=0.0, k1_per_mm2=0.0,
                           film_affinity=0.0, film_shear=0.0, film_sigma=0.0,
                           control_noise=True, control_sigma_xy_m=0.02,
                           control_sigma_z_m=0.02)
    runs = 60
    out = run_study(Study(cfg, runs, 1000, block_only=True), tmp_path, workers=0)
    rows = []
    for i in range(runs):
        r = json.loads((tmp_path / "results" / f"{i:06d}.json").read_text())
        assert r["cells"][BLOCK_COLUMN]["rejected"] <= 2
        rows += [p[1:] for p in r["check_points"]]
    a = np.array(rows, float)
    d, s = a[:, :3], a[:, 3:]
    n = len(d)
    assert n == runs * cfg.n_check
    lo, hi = chi2.ppf([0.0005, 0.9995], n)  # two-sided, 99.9 %
    for k, ax in enumerate("xyz"):
        q = float(np.sum((d[:, k] / s[:, k]) ** 2))
        assert lo < q < hi, (ax, q, lo, hi)
        # the same band on the ratio of Monte Carlo RMS to RMS predicted sigma
        ratio = out.summary["columns"][BLOCK_COLUMN][f"m_{ax}"]["rms_m"] \
            / np.sqrt(np.mean(s[:, k] ** 2))
        assert np.sqrt(lo / n) * 0.95 < ratio < np.sqrt(hi / n) * 1.05, (ax, ratio)
    s0 = out.summary["predicted"]["sigma0"]["median"]
    assert 0.9 < s0 < 1.1


@needs_dask
@pytest.mark.slow
def test_area5_eight_runs_one_and_two_workers_byte_identical(tmp_path):
    """The issue's check: ``aerotri montecarlo --preset area5 --runs 8`` with 1 and 2
    workers."""
    for w in ("1", "2"):
        r = CliRunner().invoke(cli, ["-q", "montecarlo", "--preset", "area5", "--runs", "8",
                                     "--workers", w, "--out", str(tmp_path / w)])
        assert r.exit_code == 0, r.output
    # the same to the byte but for the provenance: the command, its time and --workers
    assert _without_provenance(tmp_path / "1") == _without_provenance(tmp_path / "2")


def test_serial_path_and_one_worker_never_import_dask(tmp_path):
    import subprocess
    import sys

    code = ("import sys\n"
            "from aerotri.design.montecarlo import Study, run_study\n"
            "from tests.design.conftest import small_design\n"
            f"run_study(Study(small_design(), 1, 0, True), {str(tmp_path / 'w0')!r}, "
            "workers=0)\n"
            f"run_study(Study(small_design(), 1, 0, True), {str(tmp_path / 'w1')!r}, "
            "workers=1)\n"
            "assert not any(m == 'dask' or m.startswith(('dask.', 'distributed'))\n"
            "               for m in sys.modules), 'dask imported'\n")
    repo = Path(__file__).resolve().parents[2]
    r = subprocess.run([sys.executable, "-c", code], cwd=repo, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_without_dask_the_workers_option_runs_serially(tmp_path, small, monkeypatch):
    import aerotri.design.runner as runner

    monkeypatch.setattr(runner, "dask_available", lambda: False)
    out = run_study(Study(small, 1, 0, block_only=True), tmp_path, workers=2)
    assert out.backend == "serial"
    with pytest.raises(AerotriError, match="pip install"):
        run_study(Study(small, 1, 0, block_only=True), tmp_path, scheduler="tcp://x:1")
