"""One output contract for every command (docs/outputs.md, "The output contract").

The sub-commands are enumerated from the click group, so a new one is walked too; each
runs on a small block (``sample_blocks/demo``, or data an earlier step makes) with
``--json -`` and ``--csv -`` where it offers them.  Held to: JSON on stdout alone that
parses, with a versioned ``schema`` and a ``provenance``; every number with a unit in its
key (or a documented dimensionless name); CSV on stdout alone with unit-suffixed columns;
``-q`` and ``-v`` after the sub-command; a bad numeric value exits 2.
"""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.cli.output import DIMENSIONLESS, UNIT_SUFFIXES

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "sample_blocks" / "demo"
SCHEMA = re.compile(r"^aerotri\.[a-z0-9_]+/\d+$")


def _commands(group=cli, ctx=None, prefix=()):
    ctx = ctx or click.Context(cli)
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        if isinstance(cmd, click.Group):
            yield from _commands(cmd, ctx, prefix + (name,))
        else:
            yield prefix + (name,), cmd


COMMANDS = {" ".join(path): cmd for path, cmd in _commands()}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """The inputs: the demo block, a planned block (the demo with its true exterior
    orientation), an oriented report, a design file."""
    d = tmp_path_factory.mktemp("contract")
    planned = d / "planned"
    shutil.copytree(DEMO, planned)
    shutil.copy(planned / "truth" / "exterior.csv", planned / "exterior.csv")
    r = CliRunner().invoke(cli, ["-q", "block", str(DEMO), "--report", str(d / "rep")])
    assert r.exit_code == 0, r.output
    (d / "design.toml").write_text('preset = "demo"\n')
    return d


def _args(name: str, d: Path) -> list[str] | None:
    """A run of each command on small data (None: the command is not known here, so the
    test fails and asks for a case)."""
    demo = str(DEMO)
    return {
        "info": ["info", demo],
        "simulate": ["simulate", "--preset", "demo", "--force", str(d / "sim")],
        "ro": ["ro", demo],
        "strip": ["strip", demo],
        "block": ["block", demo],
        "report table4": ["report", "table4", demo],
        "study": ["study", "--table", "1", "--pairs", "4"],
        "import": ["import", "colmap", str(d / "colmap"), str(d / "imported")],
        "export": ["export", "colmap", str(d / "rep"), str(d / "colmap")],
        "plan": ["plan", str(d / "planned")],
        "montecarlo": ["montecarlo", "--preset", "demo", "--runs", "1", "--serial",
                       "--block-only", "--out", str(d / "mc")],
        "batch": ["batch", demo],
    }.get(name)


ORDER = ["info", "simulate", "ro", "strip", "block", "report table4", "study", "export",
         "import", "plan", "montecarlo", "batch"]


def _ordered():
    known = [n for n in ORDER if n in COMMANDS]
    return known + sorted(set(COMMANDS) - set(known))


def _offers(cmd, flag):
    return any(flag in p.opts for p in cmd.params)


def unitless_keys(doc) -> list[str]:
    """Paths of the keys holding a non-integer number (or a list of them) whose name has no
    unit suffix and is no documented dimensionless name; a key with a unit, or a
    dimensionless one, covers everything under it."""
    bad = []

    def covered(k):
        return str(k).endswith(UNIT_SUFFIXES) or k in DIMENSIONLESS

    def walk(v, path):
        if isinstance(v, dict):
            for k, x in v.items():
                if covered(k):
                    continue
                nums = x if isinstance(x, list) else [x]
                if nums and all(isinstance(e, float) for e in nums):
                    bad.append(f"{path}/{k}")
                walk(x, f"{path}/{k}")
        elif isinstance(v, list):
            for x in v[:20]:
                walk(x, path + "[]")

    walk(doc, "")
    return sorted(set(bad))


def test_every_command_is_walked():
    missing = [n for n in COMMANDS if _args(n, Path(".")) is None]
    assert not missing, f"add a case to tests/test_contract.py for: {missing}"


@pytest.mark.parametrize("name", _ordered())
def test_output_contract(name, data):
    cmd = COMMANDS[name]
    args = _args(name, data)
    runner = CliRunner()
    # -q and -v after the sub-command (and -q silences stderr but for errors)
    r = runner.invoke(cli, args + ["-q"])
    assert r.exit_code == 0, r.output
    assert r.stderr == "", r.stderr
    r = runner.invoke(cli, args + ["-v"])
    assert r.exit_code == 0, r.output
    if _offers(cmd, "--json"):
        r = runner.invoke(cli, ["-q"] + args + ["--json", "-"])
        assert r.exit_code == 0, r.output
        doc = json.loads(r.stdout)               # stdout holds the document alone
        assert SCHEMA.match(doc.get("schema", "")), doc.get("schema")
        prov = doc["provenance"]
        assert prov["tool"] == "aerotri" and prov["version"] and "command" in prov
        assert "options" in prov and ("input" in prov and "inputs" in prov)
        assert not unitless_keys(doc), unitless_keys(doc)
    if _offers(cmd, "--csv"):
        r = runner.invoke(cli, ["-q"] + args + ["--csv", "-"])
        assert r.exit_code == 0, r.output
        rows = list(csv.reader(io.StringIO(r.stdout)))
        assert len(rows) >= 2 and all(len(x) == len(rows[0]) for x in rows)
        head = rows[0]
        for j, col in enumerate(head):
            vals = [x[j] for x in rows[1:] if x[j] not in ("", "True", "False")]
            try:
                floats = [float(v) for v in vals]
            except ValueError:
                continue
            if any(not f.is_integer() for f in floats):
                assert col.endswith(UNIT_SUFFIXES) or col in DIMENSIONLESS, \
                    f"{name} --csv: column {col!r} has no unit"
        assert not Path("-").exists()


@pytest.mark.parametrize("name", _ordered())
def test_bad_numbers_exit_2(name, data):
    """Every numeric option with a range refuses a value outside it (exit 2, naming the
    option)."""
    cmd = COMMANDS[name]
    args = _args(name, data)
    tried = 0
    for p in cmd.params:
        t = p.type
        if not isinstance(p, click.Option) or p.count or \
                not isinstance(t, (click.IntRange, click.FloatRange)):
            continue
        if t.min is not None:
            bad = t.min - 1
        elif t.max is not None:
            bad = t.max + 1
        else:
            continue
        opt = next(o for o in p.opts if o.startswith("--"))
        r = CliRunner().invoke(cli, args + [f"{opt}={bad}"])
        assert r.exit_code == 2, (p.opts, r.output)
        assert opt in r.output, r.output
        tried += 1
    numeric = [p for p in cmd.params if isinstance(p, click.Option)
               and p.type in (click.INT, click.FLOAT) and p.name not in UNBOUNDED]
    assert not numeric, f"{name}: numeric options without a range: " \
                        f"{[p.opts[0] for p in numeric]}"


UNBOUNDED = {"terrain_z_m", "opt_k1_per_mm2", "opt_film_affinity", "opt_film_shear",
             "opt_terrain_Z_m"}
"""Numeric options any finite value of which is valid (a height, a signed coefficient)."""


AREA5 = ROOT / "sample_blocks" / "area5"


def test_export_of_a_report_finds_its_block_and_leaves_rejected_out(tmp_path):
    """report.json names its block (no --block needed); the observations the adjustment
    rejected (observations.csv) are not exported, and the summary line says so."""
    r = CliRunner().invoke(cli, ["-q", "block", str(AREA5), "--report", str(tmp_path / "r")])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(open(tmp_path / "r" / "observations.csv")))
    rejected = [x for x in rows if x["rejected"] == "1"]
    assert rejected                       # area5: the data snooping removes some
    r = CliRunner().invoke(cli, ["export", "colmap", str(tmp_path / "r"), str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    assert f"{len(rejected)} observation(s) rejected by the adjustment left out" in r.stdout
    lines = (tmp_path / "c" / "images.txt").read_text().splitlines()
    data = [ln for ln in lines if not ln.startswith("#")]
    names = {ln.split()[-1]: k for k, ln in enumerate(data) if k % 2 == 0}
    for x in rejected:
        ids = data[names[x["photo"]] + 1].split()[2::3]
        assert str(int(x["point"])) not in ids, x
    n_obs = sum(len(data[k + 1].split()) // 3 for k in names.values())
    assert n_obs == len(rows) - len(rejected)


def test_independent_models_name_their_models_and_the_redundancy_its_unit():
    r = CliRunner().invoke(cli, ["-q", "block", str(AREA5), "--method", "independent-models"])
    assert r.exit_code == 0, r.output
    assert "rejected: point 11003 in model 5:0 (photos 5001-5002)" in r.stdout
    assert "rejections by model:" in r.stdout
    assert "(coordinates), 718 model points (X, Y, Z)" in r.stdout
    r = CliRunner().invoke(cli, ["-q", "block", str(DEMO)])
    assert "redundancy 102 (coordinates), 156 image points (x, y)" in r.stdout


def test_table4_shows_the_columns_of_the_method():
    """The bundle: one block column (weights reach it only through its start values);
    independent models: the block with and without weights."""
    for method, cols in (("bundle", ["block"]), ("independent-models",
                                                  ["block, with weights", "block, without"])):
        r = CliRunner().invoke(cli, ["-q", "report", "table4", str(DEMO), "--block-method",
                                     method, "--json", "-"])
        assert r.exit_code == 0, r.output
        doc = json.loads(r.stdout)
        assert doc["columns"] == ["single, with weights", "single, without", *cols]
        assert set(doc["rows"][0]["cells"]) == set(doc["columns"])
        assert "m_x_m" in doc["rows"][0]["cells"][cols[0]]


def test_montecarlo_says_each_realisation(tmp_path):
    r = CliRunner().invoke(cli, ["montecarlo", "--preset", "demo", "--runs", "2", "--serial",
                                 "--block-only", "--out", str(tmp_path / "mc")])
    assert r.exit_code == 0, r.output
    assert "[1/2] demo (serial): realisation done" in r.stderr
    assert "[2/2] demo (serial): realisation done" in r.stderr


def test_csv_dash_writes_no_file_named_dash(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for args in (["batch", str(DEMO)], ["plan", str(ROOT / "sample_blocks" / "demo")]):
        CliRunner().invoke(cli, ["-q", *args, "--csv", "-"])
        assert not (tmp_path / "-").exists()
