"""``aerotri montecarlo`` with 1 and with 2 (or more) workers: wall time of the whole command,
its CPU time (the command and the worker processes it forks), the study's own wall time
(``timings.json``, without the interpreter's start and imports) and the ratio of medians;
every run's result files are checked byte-identical to the first.

The runs of the worker counts are interleaved (1, 2, 1, 2, ...) so that the load of other
processes on the machine falls on both alike; the CPU time shows the overhead of a back end
whatever that load (a perfect split of the same work has the same CPU time).

    PYTHONPATH=. python benchmarks/bench_montecarlo_workers.py [--runs 8] [--repeat 5]
    PYTHONPATH=. python benchmarks/bench_montecarlo_workers.py --tree /tmp/old-aerotri,.

``--floor`` adds what no back end can beat: the same realisations split over plain
``os.fork`` children of a process that imported what the command imports (no Dask, no
files written), two children for two workers, timed the same way.  The serial start (the
interpreter, the imports, the first task's lazy imports) is in it, so with short
realisations its ratio is above one half too.

``--tree`` runs the command from other source trees (e.g. an older commit exported with
``git archive`` and the compiled kernel copied in), interleaved with this one, to time
before and after a change under the same conditions.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import header, ratio, table


def _files(d: Path) -> dict:
    """The result files of a study directory (not its timings), as bytes."""
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file() and p.name != "timings.json"}


def _spin(n: int = 3_000_000) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - t0


def burn_speedup() -> float:
    """What two processes gain over one right now: two identical CPU burns run at once
    against one alone (2.0 on an idle 2-core machine, 1.0 with one core free; with many
    other runnable processes two get two shares of the CPU, so it can exceed 1 on a busy
    machine).  A rough figure: the two burns may not overlap exactly."""
    import multiprocessing

    one, two = [], []
    with multiprocessing.get_context("fork").Pool(2) as pool:
        for _ in range(3):
            one.append(_spin())
            # each burn timed where it runs: the pool's start-up is not counted
            two.append(max(pool.map(_spin, [3_000_000, 3_000_000], chunksize=1)))
    return 2 * statistics.median(one) / statistics.median(two)


def _timed(tree: Path, cmd: list) -> tuple[float, float]:
    """Run ``cmd`` with aerotri from ``tree``: its wall s and CPU s (with its children)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def run_once(tree: Path, preset: str, runs: int, workers: int, out: Path) -> dict:
    """One ``aerotri montecarlo`` in a fresh process: wall s, CPU s (with its children),
    the study's wall s."""
    wall, cpu = _timed(tree, [sys.executable, "-m", "aerotri", "-q", "montecarlo", "--preset",
                              preset, "--runs", str(runs), "--workers", str(workers),
                              "--out", str(out)])
    study = json.loads((out / "timings.json").read_text())["wall_s"]
    return {"wall": wall, "cpu": cpu, "study": study}


def floor_child(preset: str, runs: int, children: int) -> None:
    """Run in a fresh interpreter (``--floor-child``): the realisations split over
    ``children`` forked processes, realisation i in child i % children."""
    import aerotri.cli.montecarlo  # noqa: F401  (what the command imports before its work)
    from aerotri.design.montecarlo import Study, timed_realisation
    from aerotri.design.runner import single_threaded_blas
    from aerotri.simulation import preset as preset_config

    design = preset_config(preset)
    study = Study(design, runs, design.seed, False)
    pids = []
    with single_threaded_blas():
        for k in range(children):
            pid = os.fork()
            if pid == 0:
                code = 0
                try:
                    for i in range(k, runs, children):
                        timed_realisation(study.task(i))
                except BaseException:   # noqa: BLE001  (a child must not return)
                    code = 1
                os._exit(code)
            pids.append(pid)
    failed = [pid for pid in pids if os.waitpid(pid, 0)[1] != 0]
    if failed:
        raise SystemExit(f"{len(failed)} floor child(ren) failed")


def run_floor(tree: Path, preset: str, runs: int, children: int) -> dict:
    """:func:`floor_child` in a fresh process: wall s, CPU s with its children."""
    wall, cpu = _timed(tree, [sys.executable, str(Path(__file__).resolve()), "--floor-child",
                              "--preset", preset, "--runs", str(runs), "--workers",
                              str(children)])
    return {"wall": wall, "cpu": cpu, "study": float("nan")}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="area5")
    ap.add_argument("--runs", type=int, default=8, help="realisations per command")
    ap.add_argument("--workers", default="1,2", help="worker counts, comma-separated")
    ap.add_argument("--repeat", type=int, default=5, help="commands per worker count")
    ap.add_argument("--tree", default=str(Path(__file__).resolve().parents[1]),
                    help="source tree(s) to run aerotri from, comma-separated (default: "
                         "this one); several trees are interleaved with the worker counts")
    ap.add_argument("--floor", action="store_true",
                    help="also time plain os.fork children (no Dask): the best any back "
                         "end could do")
    ap.add_argument("--floor-child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.floor_child:
        floor_child(a.preset, a.runs, int(a.workers))
        return
    counts = [int(w) for w in a.workers.split(",")]
    trees = [Path(t) for t in a.tree.split(",")]
    header(f"aerotri montecarlo --preset {a.preset} --runs {a.runs}, workers {counts}, "
           f"{a.repeat} interleaved runs each, trees {', '.join(map(str, trees))}")
    print(f"# speed-up of two CPU burns over one, before: {burn_speedup():.2f}")
    tmp = Path(tempfile.mkdtemp(prefix="bench-mc-"))
    keys = [(t, w) for t in trees for w in counts]
    floors = [w for w in counts if w > 1] if a.floor else []
    res: dict = {k: [] for k in keys}
    ref = None
    try:
        for k in range(a.repeat):
            for tree, w in keys:
                out = tmp / f"w{w}-{k}"
                res[tree, w].append(run_once(tree, a.preset, a.runs, w, out))
                files = _files(out)
                if ref is None:
                    ref = files
                elif files != ref:
                    raise SystemExit(f"results of {tree} with {w} workers differ from the "
                                     "first run's")
                shutil.rmtree(out)
            for w in floors:
                res.setdefault(("floor", w), []).append(run_floor(trees[0], a.preset,
                                                                   a.runs, w))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def med(key, what):
        return statistics.median(r[what] for r in res[key])

    rows = []
    for tree, w in keys:
        rs, base = res[tree, w], (tree, counts[0])
        walls = [r["wall"] for r in rs]
        rows.append([str(tree), w, f"{med((tree, w), 'wall'):.2f} [{min(walls):.2f}-"
                                   f"{max(walls):.2f}]",
                     f"{med((tree, w), 'study'):.2f}", f"{med((tree, w), 'cpu'):.2f}",
                     ratio(med((tree, w), "wall"), med(base, "wall")),
                     ratio(med((tree, w), "study"), med(base, "study"))])
    base = (trees[0], counts[0])
    for w in floors:
        walls = [r["wall"] for r in res["floor", w]]
        rows.append([f"{w} plain forks, no Dask (floor)", w,
                     f"{med(('floor', w), 'wall'):.2f} [{min(walls):.2f}-{max(walls):.2f}]",
                     "", f"{med(('floor', w), 'cpu'):.2f}",
                     ratio(med(("floor", w), "wall"), med(base, "wall")), ""])
    print(table(rows, ["tree", "workers", "command wall s (median [min-max])", "study wall s",
                       "CPU s", "wall ratio", "study ratio"]))
    print("# result files byte-identical across all runs: yes")
    print(f"# speed-up of two CPU burns over one, after: {burn_speedup():.2f}")


if __name__ == "__main__":
    main()
