"""Run every command a user runs on the sample blocks and the real blocks, and keep what
they print and write, so that a refactoring can be shown to move no printed digit.

    python tests/data/snapshot_outputs.py OUTDIR            # take a snapshot
    python tests/data/snapshot_outputs.py --diff OLD NEW     # compare two snapshots

Per case OUTDIR holds ``CASE.out`` (stdout, stderr and the exit code) and, where the
command writes one, ``CASE.json`` (the JSON report without its provenance and timings) and
the files of a ``--report`` directory (CSVs, report.json, summary text; not the PNGs and
report.html, whose bytes hold the run's time).  Timings (``[   1.2 s]`` progress lines,
``elapsed_s``) are masked.  The real blocks are read from ``../shared/realdata`` beside
the repository root; cases whose data are absent are left out.
"""

from __future__ import annotations

import difflib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(os.environ.get("AEROTRI_SNAPSHOT_ROOT", Path(__file__).resolve().parents[2]))
REAL = ROOT.parent / "shared" / "realdata"
AREAS = ("area1", "area2", "area3", "area4", "area5", "area6", "demo")
TIMING = re.compile(r"\[\s*\d+\.\d+ s\]|\b\d+\.\d+ s\b")
VOLATILE_KEYS = {"provenance", "elapsed_s", "timings", "elapsed", "wall_s", "created",
                 "seconds"}


def cases(tmp: Path) -> list[tuple[str, list[str], bool]]:
    """(name, aerotri arguments, writes --json) of every case; ``tmp`` holds made data."""
    out = []
    for a in AREAS:
        b = str(ROOT / "sample_blocks" / a)
        out += [(f"{a}.info", ["info", b], True),
                (f"{a}.ro", ["ro", b], True),
                (f"{a}.strip", ["strip", b], True),
                (f"{a}.block", ["block", b], True),
                (f"{a}.im", ["block", b, "--method", "independent-models"], True)]
    out += [("area1.report", ["block", str(ROOT / "sample_blocks" / "area1"), "--report",
                              str(tmp / "report_area1")], False),
            ("area2.table4", ["report", "table4", str(ROOT / "sample_blocks" / "area2")], True),
            ("demo.plan", ["plan", str(ROOT / "sample_blocks" / "demo")], True),
            ("area1.calibrate", ["block", str(ROOT / "sample_blocks" / "area1"),
                                 "--calibrate", "brown:k1,b1"], True),
            ("study.table1", ["study", "--table", "1"], True)]
    real = {"lps": REAL / "lps_addis_rmk_strip" / "block",
            "whu": REAL / "whu_strip_method_4photo" / "block",
            "thai": REAL / "thai_rc30_62_63" / "block_6tp",
            "engo": REAL / "engo431_ro_testdata" / "block",
            "wolf": REAL / "wolf_dewitt_samples" / "block_relor_sample",
            "wolfB": REAL / "wolf_dewitt_samples" / "block_relor_variantB"}
    for name, b in real.items():
        if not b.is_dir():
            continue
        out += [(f"{name}.info", ["info", str(b)], True), (f"{name}.ro", ["ro", str(b)], True)]
        if name in ("lps", "whu", "thai"):
            out += [(f"{name}.strip", ["strip", str(b)], True),
                    (f"{name}.block", ["block", str(b)], True),
                    (f"{name}.im", ["block", str(b), "--method", "independent-models"], True)]
    if real["lps"].is_dir():
        out.append(("lps.report", ["block", str(real["lps"]), "--report",
                                   str(tmp / "report_lps")], False))
    pm = REAL / "dbat_camcal" / "source" / "dbat"
    if pm.is_dir():
        cam = tmp / "camcal"
        out += [("dbat.import", ["import", "photomodeler",
                                 str(pm / "pmexports" / "camcal-pmexport.txt"),
                                 str(pm / "ref" / "camcal-fixed.txt"), str(cam)], False),
                ("dbat.block", ["block", str(cam)], True),
                ("dbat.calibrate", ["block", str(cam), "--calibrate",
                                    "brown:dc,dx0,dy0,k1,k2,k3,p1,p2"], True)]
    bal = REAL / "bal_trafalgar_ladybug"
    if bal.is_dir():
        for n, f in (("trafalgar", "problem-21-11315-pre.txt"),
                     ("ladybug", "problem-49-7776-pre.txt")):
            out += [(f"{n}.import", ["import", "bal", str(bal / f), str(tmp / n)], False),
                    (f"{n}.info", ["info", str(tmp / n)], True)]
    return out


def clean(obj):
    """A JSON value without the keys that change from run to run."""
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items() if k not in VOLATILE_KEYS}
    if isinstance(obj, list):
        return [clean(v) for v in obj]
    return obj


def mask(text: str, tmp: Path) -> str:
    text = re.sub(r"/tmp/tmp\w+", "TMP", text.replace(str(tmp), "TMP"))
    return TIMING.sub("[ t s]", text.replace(str(ROOT), "ROOT"))


def snapshot(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    exe = shutil.which("aerotri", path=str(Path(sys.executable).parent)) or "aerotri"
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        for name, args, js in cases(tmp):
            cmd = [exe, *args] + (["--json", str(tmp / "out.json")] if js else [])
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT,
                               env={**os.environ, "COLUMNS": "120"})
            (outdir / f"{name}.out").write_text(mask(
                f"$ aerotri {' '.join(args)}\nexit {p.returncode}\n--- stdout\n"
                + p.stdout + "\n--- stderr\n" + p.stderr, tmp))
            if js and (tmp / "out.json").is_file():
                data = clean(json.loads((tmp / "out.json").read_text()))
                (outdir / f"{name}.json").write_text(
                    mask(json.dumps(data, indent=1, sort_keys=True), tmp) + "\n")
                (tmp / "out.json").unlink()
            print(f"{name}: exit {p.returncode}", file=sys.stderr)
        for rep in sorted(tmp.glob("report_*")):
            for f in sorted(rep.iterdir()):
                if f.suffix in (".png", ".html") or f.is_dir():
                    continue
                text = f.read_text()
                if f.suffix == ".json":
                    text = json.dumps(clean(json.loads(text)), indent=1, sort_keys=True)
                (outdir / f"{rep.name}.{f.name}").write_text(mask(text, tmp))


def diff(old: Path, new: Path) -> int:
    names = sorted({p.name for p in old.iterdir()} | {p.name for p in new.iterdir()})
    moved = 0
    for n in names:
        a, b = old / n, new / n
        if not a.exists() or not b.exists():
            print(f"only in {'new' if b.exists() else 'old'}: {n}")
            moved += 1
            continue
        if a.read_text() != b.read_text():
            moved += 1
            print(f"=== {n}")
            sys.stdout.writelines(list(difflib.unified_diff(
                a.read_text().splitlines(True), b.read_text().splitlines(True), n, n, n=1))[:60])
    print(f"{moved} of {len(names)} files differ")
    return 1 if moved else 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--diff"]:
        sys.exit(diff(Path(sys.argv[2]), Path(sys.argv[3])))
    snapshot(Path(sys.argv[1]))
