"""Regenerate the figures the docs quote, so that a change that moves them shows in the diff.

A figure lives in a document between two markers (inline or around a block)::

    <!-- figures: NAME -->generated text<!-- /figures -->

    python tests/data/doc_figures.py                 # rewrite the fast figures in place
    python tests/data/doc_figures.py --check         # exit 1 when a doc differs from them
    python tests/data/doc_figures.py --slow          # also the GNSS study (about 9 minutes)
    python tests/data/doc_figures.py --slow --gnss-json out.json   # ... from its --json

``tests/test_docs_commands.py`` runs ``--check`` on the fast figures (the slow ones under
``-m slow``).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[2]
MARKER = re.compile(r"(<!-- figures: ([\w-]+) -->)(.*?)(<!-- /figures -->)", re.S)


def study_gnss_bundles(ctx) -> str:
    from aerotri.study import gnss as G

    return (f"{len(G.LAYOUTS) * len(G.VARIANTS)} bundles per area: {len(G.LAYOUTS)} control "
            f"layouts x {len(G.VARIANTS)} variants")


def plan_measured_demo(ctx) -> str:
    """``aerotri plan`` on the demo block with its true exterior orientation and its
    measured image points (docs/design-studies.md)."""
    from aerotri.design.plan import plan_block
    from aerotri.design.planned import read_planned_block
    from aerotri.diagnostics import with_code
    from aerotri.io.reader import read_block
    from aerotri.pipeline.block import run_block

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "demo"
        shutil.copytree(ROOT / "sample_blocks" / "demo", d)
        shutil.copy(d / "truth" / "exterior.csv", d / "exterior.csv")
        pb = read_planned_block(d)
        res = plan_block(pb)
    n_int = dict(with_code(pb.warnings, "plan.ties_intersected")[0].figures)["n_points"]
    rep = res.report()
    run = run_block(read_block(ROOT / "sample_blocks" / "demo"), covariance="check")
    pred = run.result.predicted()
    ratio = max(abs(rep["predicted"]["check"][f"sigma_{a}_m"] / pred[f"sigma_{a}"] - 1)
                for a in "XYZ")
    unc = sum(p["uncontrolled"] for p in rep["points"])
    return (f"plans the demo's {len(res.point_ids)} points and {len(res.obs_photo)} image "
            f"points ({n_int:.0f} tie points intersected; {unc} points with an uncontrolled "
            f"observation, the two-ray ones) and predicts check-point sigmas within "
            f"{100 * ratio:.2g} % of those `aerotri block sample_blocks/demo` predicts")


def output_options(ctx) -> str:
    """Which sub-commands offer --json and --csv (README.md's command table), from the
    click group."""
    import click

    from aerotri.cli.main import cli

    c = click.Context(cli)
    offers = {"--json": [], "--csv": []}
    for name in cli.list_commands(c):
        cmd = cli.get_command(c, name)
        subs = ([(f"{name} {n}", s) for n, s in cmd.commands.items()]
                if isinstance(cmd, click.Group) else [(name, cmd)])
        for label, sub in subs:
            for flag, lst in offers.items():
                if any(flag in p.opts for p in sub.params):
                    lst.append(f"`{label}`")
    return (f"`--json PATH|-`: {', '.join(offers['--json'])}; `--csv PATH|-`: "
            f"{', '.join(offers['--csv'])}")


def gnss_auto_example(ctx) -> str:
    """docs/gnss.md: ``aerotri block B --gnss shift`` and ``aerotri block B`` (auto) on the
    drifting corners-chains area5, as the terminal shows them."""
    from click.testing import CliRunner

    from aerotri.cli.main import cli

    def run(args):
        r = CliRunner().invoke(cli, ["-q", *args])
        assert r.exit_code == 0, r.output
        return r.stdout

    def figures(out):
        s0 = re.search(r"sigma0 = ([0-9.]+)", out).group(1)
        row = next(ln for ln in out.splitlines() if ln.startswith("area5 "))
        cells = row.split("|")
        rej = cells[0].split()[1]
        m = " ".join(cells[2].split()[1:4])
        return s0, m, rej

    with tempfile.TemporaryDirectory() as tmp:
        b = str(Path(tmp) / "B")
        run(["simulate", "--preset", "area5", "--control", "corners-chains", "--gnss",
             "--gnss-drift", "0.02", "--imu", b])
        s0s, ms, rs = figures(run(["block", b, "--gnss", "shift"]))
        out = run(["block", b])
    s0a, ma, ra = figures(out)
    chosen = next(ln for ln in out.splitlines() if "shift-drift chosen" in ln)
    return (f"The shift solution has sigma0 {s0s} and check m_x m_y m_z {ms} cm ({rs} "
            f"rejections); `auto` prints \"{chosen}\" and lands at sigma0 {s0a}, {ma} cm "
            f"({ra} rejections).")


def _gnss_cells(ctx):
    if ctx.get("cells") is None:
        from aerotri.study import gnss as G

        if ctx.get("gnss_json"):
            rows = json.loads(Path(ctx["gnss_json"]).read_text())["gnss"]
            ctx["cells"] = [SimpleNamespace(
                area=r["area"], layout=r["control"], variant=r["gnss"],
                m_x=_nan(r["m_x_m"]), m_y=_nan(r["m_y_m"]), m_z=_nan(r["m_z_m"]),
                n_check=r["n_check"], warned=r["weak_corrections_warned"],
                refused=r["refused"] or "") for r in rows]
        else:
            ctx["cells"] = G.gnss_study(("area1", "area5"))
    return ctx["cells"]


def _nan(v):
    return float("nan") if v is None else v


def gnss_table(ctx) -> str:
    from aerotri.study import gnss as G

    return "\n```\n" + G.format_gnss_study(_gnss_cells(ctx)) + "```\n"


def gnss_reading(ctx) -> str:
    """The first reading of the table: corners and chains with shift-drift against the
    dense control without GNSS."""
    cells = {(c.area, c.layout, c.variant): c for c in _gnss_cells(ctx)}

    def v(area, layout, variant):
        c = cells[(area, layout, variant)]
        return [100 * c.m_x, 100 * c.m_y, 100 * c.m_z]

    def txt(vals):
        return " / ".join(f"{x:.1f}" for x in vals)

    def ratios(a, b):
        return ", ".join(f"{x / y:.2f}" for x, y in zip(a, b))

    out = []
    for area in ("area1", "area5"):
        cc, st, bl = (v(area, lay, var) for lay, var in
                      (("corners-chains", "shift-drift"), ("strip", "no GNSS"),
                       ("block", "no GNSS")))
        out.append(f"{area} {txt(cc)} against {txt(st)} cm (ratios {ratios(cc, st)}; against "
                   f"the perimeter `block` control {ratios(cc, bl)})")
    return "; ".join(out)


FIGURES = {"study-gnss-bundles": (study_gnss_bundles, False),
           "output-options": (output_options, False),
           "gnss-auto-example": (gnss_auto_example, False),
           "plan-measured-demo": (plan_measured_demo, False),
           "gnss-table": (gnss_table, True),
           "gnss-reading": (gnss_reading, True)}
"""Name -> (function of the context, slow)."""


def regenerate(*, slow: bool = False, check: bool = False, gnss_json=None) -> list[str]:
    """Rewrite (or with ``check`` compare) every figure; the documents that differ."""
    ctx = {"gnss_json": gnss_json}
    values: dict[str, str] = {}
    differ = []
    for doc in [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md")):
        text = doc.read_text()

        def sub(m, doc=doc):
            name = m.group(2)
            if name not in FIGURES:
                raise SystemExit(f"{doc.name}: unknown figure {name!r}")
            fn, is_slow = FIGURES[name]
            if is_slow and not slow:
                return m.group(0)
            if name not in values:
                values[name] = fn(ctx)
            return m.group(1) + values[name] + m.group(4)

        new = MARKER.sub(sub, text)
        if new != text:
            differ.append(doc.name)
            if not check:
                doc.write_text(new)
    return differ


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 on a change")
    ap.add_argument("--slow", action="store_true", help="also the slow figures")
    ap.add_argument("--gnss-json", default=None, help="aerotri study --table gnss --json")
    a = ap.parse_args(argv)
    differ = regenerate(slow=a.slow, check=a.check, gnss_json=a.gnss_json)
    for d in differ:
        print(f"{d}: figures {'differ' if a.check else 'rewritten'}")
    return 1 if (a.check and differ) else 0


if __name__ == "__main__":
    sys.exit(main())
