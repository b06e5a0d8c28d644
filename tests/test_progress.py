"""Progress of a long adjustment: each rejection round is told to the person waiting
(the CLI's stage lines), and nothing is said without a reporter."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.io import read_block
from aerotri.pipeline.block import run_block
from aerotri.progress import report, reporting

ROOT = Path(__file__).resolve().parents[1]


def test_rounds_are_reported_and_match_the_result():
    said = []
    run = run_block(read_block(ROOT / "sample_blocks" / "area5"), progress=said.append)
    rounds = [m for m in said if m.startswith("  round ")]
    assert rounds[0].startswith("  round 1 (huber): ")
    assert rounds[-1].endswith("no observation fails the test")
    told = sum(int(m.split("; ")[1].split()[0]) for m in rounds
               if m.endswith("fail it: rejected"))
    # every rejection of the result was told; more only where some were put back
    assert told >= len(run.result.rejected) > 0
    assert told == len(run.result.rejected) or any("put back" in m for m in said)


def test_silent_without_a_reporter_and_restored_after():
    said = []
    report("nobody hears this")
    with reporting(said.append):
        report("a")
        with reporting(None):
            report("b")
        report("c")
    report("d")
    assert said == ["a", "c"]


def test_the_cli_prints_the_rounds_unless_quiet():
    blk = str(ROOT / "sample_blocks" / "area1")
    res = CliRunner().invoke(cli, ["block", blk])
    assert res.exit_code == 0 and "  round 1 (huber): " in res.output
    res = CliRunner().invoke(cli, ["-q", "block", blk])
    assert res.exit_code == 0 and "  round 1 (huber)" not in res.output
