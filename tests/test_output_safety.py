"""Outputs are written as a whole and never over inputs (issue 23).

A report directory is built beside its target and swapped in at once; two writers leave
one whole report; temporary entries die with their run (SIGINT, SIGTERM, an exception) or
with the next run after a SIGKILL; a failed write is one line and exit 1; an output over
an input is refused before any work (exit 2)."""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.errors import BlockIOError, OutputPathError
from aerotri.io.atomic import atomic_dir, atomic_write_text, check_not_input

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "sample_blocks" / "demo"


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _old_report(d: Path) -> dict:
    """An old report: its files and what they hold."""
    d.mkdir(parents=True)
    files = {"report.json": '{"schema": "aerotri.block/2"}', "exterior.csv": "old\n",
             "gnss_corrections.csv": "old\n", "report.html": "old"}
    for name, text in files.items():
        (d / name).write_text(text)
    return files


def _contents(d: Path) -> dict:
    return {p.name: p.read_text() for p in d.iterdir()}


# --- a report directory is replaced whole --------------------------------------------

def test_atomic_dir_replaces_the_old_report_whole(tmp_path):
    _old_report(tmp_path / "r")
    with atomic_dir(tmp_path / "r") as d:
        assert d.parent == tmp_path and d.name.startswith(f".r.{os.getpid()}.")
        atomic_write_text(d / "report.json", "new")
        atomic_write_text(d / "report.html", "new")
    assert _contents(tmp_path / "r") == {"report.json": "new", "report.html": "new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no temporary, no lock


def test_atomic_dir_failure_leaves_the_old_report(tmp_path):
    old = _old_report(tmp_path / "r")
    with pytest.raises(RuntimeError), atomic_dir(tmp_path / "r") as d:
        atomic_write_text(d / "report.json", "new")
        raise RuntimeError("drawing failed")
    assert _contents(tmp_path / "r") == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_atomic_dir_new_directory_and_files_follow_umask(tmp_path):
    old = os.umask(0o027)
    try:
        with atomic_dir(tmp_path / "r") as d:
            atomic_write_text(d / "report.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "r").stat().st_mode) == 0o750
    assert stat.S_IMODE((tmp_path / "r" / "report.json").stat().st_mode) == 0o640


@pytest.mark.parametrize("content", [{"block.toml": ""}, {"notes.md": "mine"},
                                     {"exterior.csv": "no report.json"}])
def test_atomic_dir_refuses_a_directory_that_is_no_report(tmp_path, content):
    d = tmp_path / "r"
    d.mkdir()
    for name, text in content.items():
        (d / name).write_text(text)
    with pytest.raises(OutputPathError, match="is not an aerotri report"), atomic_dir(d):
        pass
    assert _contents(d) == content


def test_block_report_over_an_old_report_keeps_none_of_it(tmp_path):
    """The tester's case: the old report's files were left beside the new report."""
    _old_report(tmp_path / "r")
    res = CliRunner().invoke(cli, ["block", str(DEMO), "--report", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    names = {p.name for p in (tmp_path / "r").iterdir()}
    assert "gnss_corrections.csv" not in names and {"report.html", "report.json"} <= names
    assert (tmp_path / "r" / "exterior.csv").read_text() != "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


# --- interrupted, killed and concurrent writers (real processes) ----------------------

_WRITER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import click
    from aerotri.cli import main
    from aerotri.io.atomic import atomic_dir, atomic_open, atomic_write_text

    @click.command()
    @click.argument("target")
    @click.argument("kind")
    @click.argument("tag", default="x")
    def slow(target, kind, tag):
        if kind == "file":
            with atomic_open(target) as fh:
                fh.write("partial")
                print("ready", flush=True)
                time.sleep(30)
            return
        with atomic_dir(target) as d:
            for i in range(6):
                atomic_write_text(d / f"part{i}.csv", tag)
                if kind == "dir":
                    print("ready", flush=True)
                    time.sleep(30)
                time.sleep(0.02)
            atomic_write_text(d / "report.json", tag)

    mod = type(sys)("slowcmd")
    mod.slow = slow
    sys.modules["slowcmd"] = mod
    main.COMMANDS["slow"] = ("slowcmd", "slow", "a slow writer")
    main.cli(["slow"] + sys.argv[1:], prog_name="aerotri")
""")


def _writer(tmp_path, *args):
    script = tmp_path / "writer.py"
    script.write_text(_WRITER)
    return subprocess.Popen([sys.executable, str(script), *map(str, args)], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_ready(p):
    line = p.stdout.readline()
    assert line.strip() == "ready", (line, p.stderr.read())


@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"),
                                             (signal.SIGTERM, 143, "terminated")])
def test_signal_mid_write_leaves_the_old_report_and_no_temporary(tmp_path, sig, code, word):
    out = tmp_path / "out"
    old = _old_report(out / "r")
    p = _writer(tmp_path, out / "r", "dir")
    _wait_ready(p)
    p.send_signal(sig)
    _, err = p.communicate(timeout=20)
    assert p.returncode == code and err.strip() == f"aerotri: {word}", err
    assert _contents(out / "r") == old
    assert sorted(q.name for q in out.iterdir()) == ["r"]


@pytest.mark.parametrize("kind", ["dir", "file"])
def test_leftovers_of_a_killed_run_are_removed_by_the_next_run(tmp_path, kind):
    out = tmp_path / "out"
    out.mkdir()
    target = out / ("r" if kind == "dir" else "r.json")
    p = _writer(tmp_path, target, kind)
    _wait_ready(p)
    p.kill()
    p.wait()
    left = [q.name for q in out.iterdir()]
    assert len(left) == 1 and left[0].startswith(f".{target.name}.{p.pid}."), left
    if kind == "dir":
        with atomic_dir(target) as d:
            atomic_write_text(d / "report.json", "new")
    else:
        atomic_write_text(target, "new")
    assert sorted(q.name for q in out.iterdir()) == [target.name]


def test_two_writers_leave_one_whole_report(tmp_path):
    """Two processes writing one directory at once, three times over: the result is
    always one run's report, whole (before: files of both runs in 2 of 9 trials)."""
    out = tmp_path / "out"
    out.mkdir()
    for trial in range(3):
        ps = [_writer(tmp_path, out / "r", "whole", f"{tag}{trial}") for tag in "ab"]
        for p in ps:
            _, err = p.communicate(timeout=30)
            assert p.returncode == 0, err
        tags = set(_contents(out / "r").values())
        assert len(tags) == 1 and len(_contents(out / "r")) == 7, _contents(out / "r")
        assert sorted(q.name for q in out.iterdir()) == ["r"]


# --- write errors: one line, exit 1 ----------------------------------------------------

def test_file_size_limit_is_one_line_and_exit_1(tmp_path):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    res = subprocess.run([sys.executable, "-m", "aerotri", "info", str(DEMO), "--json",
                          str(tmp_path / "s.json")], env=_env(), cwd=tmp_path,
                         capture_output=True, text=True, preexec_fn=limit, timeout=60)
    assert res.returncode == 1, res.stderr
    assert res.stderr.strip().splitlines() == [
        f"aerotri: error: {tmp_path / 's.json'}: cannot write: File too large; "
        f"the file-size limit (ulimit -f) is reached"]
    assert list(tmp_path.iterdir()) == []


def test_disk_full_in_a_report_names_the_file_and_keeps_the_old_report(tmp_path,
                                                                       monkeypatch):
    old = _old_report(tmp_path / "r")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(BlockIOError) as e, atomic_dir(tmp_path / "r") as d:
        atomic_write_text(d / "report.html", "new")
    assert str(e.value) == (f"{tmp_path / 'r' / 'report.html'}: cannot write: "
                            f"{os.strerror(errno.ENOSPC)}; the disk is full; "
                            f"{tmp_path / 'r'} is left as it was")
    assert _contents(tmp_path / "r") == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_unwritable_report_parent_is_one_line(tmp_path):
    (tmp_path / "f").write_text("a file where a directory is needed")
    with pytest.raises(BlockIOError, match=r"f/r: cannot write: .*not a directory"):
        with atomic_dir(tmp_path / "f" / "r"):
            pass


def test_an_unexpected_oserror_in_a_command_is_one_line(monkeypatch):
    import aerotri.cli.info as info_cmd

    def broken(*a, **k):
        raise OSError(errno.EIO, "Input/output error", "/dev/sdz")

    monkeypatch.setattr(info_cmd, "summarize", broken)
    res = CliRunner().invoke(cli, ["info", str(DEMO)])
    assert res.exit_code == 1 and res.exception.__class__ is SystemExit
    assert res.output.strip() == "aerotri: error: /dev/sdz: failed: Input/output error"


# --- an output over an input is refused before any work --------------------------------

@pytest.fixture
def blk(tmp_path):
    d = tmp_path / "d"
    shutil.copytree(DEMO, d)
    return d


def _snapshot(d: Path) -> dict:
    return {p.relative_to(d): p.read_bytes() for p in d.rglob("*") if p.is_file()}


@pytest.mark.parametrize("args", [
    ["block", "{d}", "--report", "{d}"],
    ["block", "{d}", "--report", "{d}/../d/./sub"],
    ["block", "{d}", "--report", "{d}/.."],
    ["block", "{d}", "--json", "{d}/image_points.csv"],
    ["block", "{d}", "--csv", "{d}/exterior.csv"],
    ["info", "{d}", "--json", "{d}/image_points.csv"],
    ["ro", "{d}", "--json", "{d}/block.toml"],
    ["strip", "{d}", "--csv", "{d}/ground.csv"],
    ["plan", "{d}", "--json", "{d}/plan.json"],
    ["batch", "{d}", "--out", "{d}"],
    ["report", "table4", "{d}", "--json", "{d}/t4.json"],
    ["import", "bal", "{d}/image_points.csv", "{d}/.."],
    ["import", "colmap", "{d}", "{d}"],
    ["export", "colmap", "{d}", "{d}/colmap"],
    ["export", "bal", "{d}", "{d}/exterior.csv"],
])
def test_output_over_input_is_refused_before_any_work(blk, args):
    before = _snapshot(blk.parent)
    argv = [a.format(d=blk) for a in args]
    res = CliRunner().invoke(cli, argv)
    assert res.exit_code == 2, res.output
    out = argv[-1] if args[0] in ("import", "export") else argv[argv.index(args[-2]) + 1]
    msg = " ".join(res.output.split())
    assert out in msg and str(blk) in msg and "write the output elsewhere" in msg, msg
    assert _snapshot(blk.parent) == before


def test_montecarlo_json_over_its_design_is_refused(tmp_path):
    design = tmp_path / "design.toml"
    design.write_text("[design]\n")
    res = CliRunner().invoke(cli, ["montecarlo", "--design", str(design), "--runs", "1",
                                   "--json", str(design)])
    assert res.exit_code == 2 and f"is the input --design {design}" in res.output
    assert design.read_text() == "[design]\n"


def test_output_through_a_link_into_the_block_is_refused(blk, tmp_path):
    (tmp_path / "link.csv").symlink_to(blk / "image_points.csv")
    res = CliRunner().invoke(cli, ["info", str(blk), "--json", str(tmp_path / "link.csv")])
    assert res.exit_code == 2 and "inside the input BLOCK" in res.output


def test_output_over_a_file_a_block_links_to_is_refused(blk, tmp_path):
    elsewhere = tmp_path / "measured.csv"
    (blk / "image_points.csv").rename(elsewhere)
    (blk / "image_points.csv").symlink_to(elsewhere)
    with pytest.raises(OutputPathError, match="through a link"):
        check_not_input(elsewhere, "--json", [("BLOCK", blk)])


def test_output_that_is_a_hard_link_to_a_block_file_is_refused(blk, tmp_path):
    # the atomic rename would spare the block's file, but the user named it as the output
    os.link(blk / "image_points.csv", tmp_path / "same.csv")
    res = CliRunner().invoke(cli, ["info", str(blk), "--json", str(tmp_path / "same.csv")])
    assert res.exit_code == 2 and "is (a hard link to) the input BLOCK" in res.output
    assert (tmp_path / "same.csv").read_bytes() == (blk / "image_points.csv").read_bytes()


def test_outputs_beside_the_block_are_accepted(blk, tmp_path):
    check_not_input(tmp_path / "r", "--report", [("BLOCK", blk)], whole=True)
    check_not_input(tmp_path / "d.json", "--json", [("BLOCK", blk)])
    check_not_input("-", "--json", [("BLOCK", blk)])
    check_not_input(tmp_path / "dd", "--report", [("BLOCK", blk)], whole=True)  # prefix only


def test_a_signal_inside_an_extension_import_is_still_a_signal(monkeypatch):
    """SIGTERM while gtsam's module initialises comes back as its ImportError: still exit
    143 and one line, not a traceback (seen killing 'aerotri block' at random moments)."""
    import aerotri.cli.info as info_cmd
    from aerotri.cli.main import Terminated

    def importing(*a, **k):
        try:
            raise Terminated()
        except Terminated as e:
            raise ImportError("initialization failed") from e

    monkeypatch.setattr(info_cmd, "summarize", importing)
    res = CliRunner().invoke(cli, ["info", str(DEMO)])
    assert res.exit_code == 143 and res.output.strip() == "aerotri: terminated"


def test_an_output_inside_the_report_it_would_be_deleted_with_is_refused(tmp_path):
    _old_report(tmp_path / "r")
    res = CliRunner().invoke(cli, ["block", str(DEMO), "--report", str(tmp_path / "r"),
                                   "--json", str(tmp_path / "r" / "mine.json")])
    assert res.exit_code == 2 and "replaced as a whole" in res.output


# --- batch --out and simulate --force: written whole, never over other data ------------

def test_batch_out_is_replaced_whole_and_marks_a_failed_verdict(tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(DEMO, bad)
    shutil.copy(bad / "truth" / "exterior.csv", bad / "exterior.csv")
    text = (bad / "image_points.csv").read_text().splitlines()
    keep = [ln for ln in text if not ln.startswith("1006,")]
    keep += [ln for ln in text if ln.startswith("1006,")][:2]    # 1006 left with 2 points
    (bad / "image_points.csv").write_text("\n".join(keep) + "\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    (out / "old-block.json").write_text("{}")                    # of an older batch
    r = CliRunner().invoke(cli, ["batch", str(DEMO), str(bad), "--out", str(out)])
    assert r.exit_code == 1, r.output
    assert sorted(p.name for p in out.iterdir()) == ["demo.json", "summary.csv",
                                                      "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed"] == ["bad"]
    (row,) = [b for b in summary["blocks"] if b["block"] == "bad"]
    assert "verdict.photo_undetermined" in row["error"]
    (out / "mine").mkdir()                                       # not a batch output now
    r = CliRunner().invoke(cli, ["batch", str(DEMO), "--out", str(out)])
    assert r.exit_code == 2 and "not an aerotri batch output (mine/)" in r.output
    assert (out / "mine").is_dir()


def test_simulate_force_replaces_only_a_simulation(tmp_path):
    sim = tmp_path / "sim"
    assert CliRunner().invoke(cli, ["simulate", "--preset", "demo", str(sim)]).exit_code == 0
    (sim / "stale.csv").write_text("x\n")
    r = CliRunner().invoke(cli, ["simulate", "--preset", "demo", "--seed", "2", str(sim),
                                 "--force"])
    assert r.exit_code == 0, r.output
    assert not (sim / "stale.csv").exists() and (sim / "truth" / "README").is_file()
    real = tmp_path / "measured"
    shutil.copytree(DEMO, real)
    shutil.rmtree(real / "truth")
    before = {p.name: p.read_bytes() for p in real.iterdir()}
    r = CliRunner().invoke(cli, ["simulate", "--preset", "demo", str(real), "--force"])
    assert r.exit_code == 1 and "is not an earlier simulation" in r.stderr
    assert {p.name: p.read_bytes() for p in real.iterdir()} == before


def test_an_output_that_is_a_pipe_is_written_into_not_replaced(tmp_path):
    """A rename over a device or a named pipe would replace it (``--json /dev/full`` left a
    regular file in /dev): such an output is written directly."""
    import threading

    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    atomic_write_text(fifo, '{"a": 1}\n')
    reader.join(10)
    assert got == [b'{"a": 1}\n'] and stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_a_linked_output_replaces_the_file_the_link_points_to(tmp_path):
    target = tmp_path / "target.json"
    target.write_text("old\n")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    atomic_write_text(link, "new\n")
    assert link.is_symlink() and target.read_text() == "new\n"


def test_two_outputs_to_one_file_are_refused(tmp_path):
    out = tmp_path / "same.out"
    r = CliRunner().invoke(cli, ["block", str(DEMO), "--json", str(out), "--csv", str(out)])
    assert r.exit_code == 2 and "is also the path of --json" in r.output
    assert not out.exists()
