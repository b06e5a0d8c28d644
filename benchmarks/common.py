"""Timing helpers shared by the benchmark scripts (no aerotri arithmetic here).

Every measurement is repeated; the scripts print the median and the min-max of the runs,
ratios of medians, and the peak memory of the run (``tracemalloc`` for Python/numpy
allocations of one call, ``resource.getrusage`` for the process high-water mark, which also
sees C++ allocations of gtsam, Ceres and OpenCV).
"""

from __future__ import annotations

import gc
import importlib
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Timing:
    """Wall-clock seconds of repeated runs of one thing.

    Attributes
    ----------
    runs : tuple of float
        Seconds of every run.
    """

    runs: tuple

    @property
    def median(self) -> float:
        return statistics.median(self.runs)

    @property
    def min(self) -> float:
        return min(self.runs)

    @property
    def max(self) -> float:
        return max(self.runs)

    def fmt(self, unit: str = "s", scale: float | None = None, digits: int = 3) -> str:
        """``median [min-max] unit`` with the runs scaled to ``unit``."""
        k = scale if scale is not None else {"s": 1.0, "ms": 1e3, "us": 1e6}[unit]
        return (f"{self.median * k:.{digits}g} [{self.min * k:.{digits}g}-"
                f"{self.max * k:.{digits}g}] {unit}")


def time_runs(fn, repeat: int = 5, warmup: int = 1) -> tuple[Timing, object]:
    """Run ``fn()`` ``warmup`` times untimed, then ``repeat`` times timed.

    Returns (Timing, the value of the last call).
    """
    out = None
    for _ in range(warmup):
        out = fn()
    runs = []
    for _ in range(repeat):
        gc.collect()
        t0 = time.perf_counter()
        out = fn()
        runs.append(time.perf_counter() - t0)
    return Timing(tuple(runs)), out


def per_call(fn, n_calls: int, repeat: int = 5, warmup: int = 1) -> Timing:
    """Seconds per call of ``fn(i)`` for i in range(n_calls), measured ``repeat`` times
    over the whole loop (median of loops, so one slow call does not dominate)."""
    def loop():
        for i in range(n_calls):
            fn(i)
    t, _ = time_runs(loop, repeat=repeat, warmup=warmup)
    return Timing(tuple(r / n_calls for r in t.runs))


def peak_traced_mb(fn) -> tuple[float, object]:
    """Peak of Python/numpy allocations during one ``fn()`` call, MB (tracemalloc; C++
    allocations of extension modules are not seen)."""
    gc.collect()
    tracemalloc.start()
    try:
        out = fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 1e6, out


def max_rss_mb() -> float:
    """High-water mark of the resident set of this process, MB (Linux: ru_maxrss in kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def rss_mb() -> float:
    """Current resident set of this process, MB (from /proc; NaN elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except OSError:
        return float("nan")


def ratio(a: float, b: float) -> str:
    """``a / b`` to 3 significant digits, or '-' when either is missing."""
    if a is None or b is None or not np.isfinite(a) or not np.isfinite(b) or b == 0:
        return "-"
    return f"{a / b:.3g}"


def fit_exponent(sizes, seconds) -> float:
    """Least-squares slope of log(seconds) on log(size): cost ~ size**slope."""
    x = np.log(np.asarray(sizes, float))
    y = np.log(np.asarray(seconds, float))
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(x[ok], y[ok], 1)[0])


def optional(module: str):
    """Import an optional peer tool; None (and a message on stderr) when it is missing."""
    try:
        return importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - ImportError, or a broken binary wheel
        print(f"[skip] {module} is not installed ({type(exc).__name__}: {exc}); "
              f"install the peers with: pip install 'aerotri[bench]'", file=sys.stderr)
        return None


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        for line in out.splitlines():
            if line.strip().lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> str:
    """One line describing the machine, the load and the library versions."""
    try:
        load = "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    except OSError:
        load = "load unknown"
    from importlib import metadata

    vers = []
    for mod, dist in (("numpy", "numpy"), ("scipy", "scipy"), ("gtsam", "gtsam"),
                      ("cv2", "opencv-python-headless"), ("poselib", "poselib"),
                      ("pycolmap", "pycolmap")):
        try:
            vers.append(f"{mod} {metadata.version(dist)}")
        except metadata.PackageNotFoundError:
            pass
    mem = ""
    try:
        with open("/proc/meminfo") as fh:
            kb = int(fh.readline().split()[1])
        mem = f", {kb / 1e6:.1f} GB RAM"
    except OSError:
        pass
    return (f"{cpu_model()}, {os.cpu_count()} cores{mem}, Python {platform.python_version()}, "
            f"{load}; " + ", ".join(vers))


def header(title: str) -> None:
    print(f"# {title}")
    print(f"# machine: {machine()}")
    print(f"# date: {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}")
    print(f"# command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    import aerotri
    from aerotri.relative import kernel

    print(f"# aerotri {aerotri.__version__} from {os.path.dirname(aerotri.__file__)}; RO engine: "
          f"{kernel.engine()} (compiled LPI kernel built: {kernel.available()})")
    if not kernel.available():
        print("# WARNING: the compiled LPI kernel is not built in this aerotri: the RO runs "
              "on the numpy engine (install with `pip install -e .` where a C compiler is "
              "present)")


def table(rows, head) -> str:
    """Plain-text table; rows are sequences of str (or numbers), head names the columns."""
    cells = [[str(c) for c in head]] + [[str(c) for c in r] for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r))
             for r in cells]
    lines.insert(1, "  ".join("-" * x for x in w))
    return "\n".join(lines)


def peak_rss_during(fn, interval_s: float = 0.005) -> tuple[float, float, object]:
    """Run ``fn()`` while a thread samples the resident set (sees C++ allocations too).

    Returns (peak RSS MB during the call, RSS MB before it, value of the call).  The
    increase over the RSS before the call is the memory the call needed (roughly: freed
    numpy memory may be reused without showing).
    """
    import threading

    gc.collect()
    before = rss_mb()
    peak = [before]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            peak[0] = max(peak[0], rss_mb())
            stop.wait(interval_s)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    try:
        out = fn()
    finally:
        stop.set()
        th.join()
    peak[0] = max(peak[0], rss_mb())
    return peak[0], before, out
