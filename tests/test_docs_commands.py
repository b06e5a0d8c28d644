"""Every ``aerotri ...`` command and Python block of README.md and docs/*.md runs (the doc
harness, :mod:`tests.doc_harness`): one test per document, its fences in order in one
temporary directory holding a copy of ``sample_blocks`` (and ``../shared`` beside it when
the real data are there), so that a command may use what an earlier one of the same
document made.  Fences marked ``<!-- doc-harness: slow -->`` run under ``-m slow``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

sys.path.insert(0, str(Path(__file__).parent))

from doc_harness import DOCS, ROOT, expand, extract, output_matches, run_python  # noqa: E402

from aerotri.cli.main import cli  # noqa: E402

FENCES = {doc: extract(doc) for doc in DOCS}


def _workdir(tmp_path: Path) -> Path:
    work = tmp_path / "work"
    work.mkdir()
    shutil.copytree(ROOT / "sample_blocks", work / "sample_blocks")
    shared = ROOT.parent / "shared"
    if shared.is_dir():
        (tmp_path / "shared").symlink_to(shared)
    return work


def _run_fence(fence, work: Path, namespace: dict) -> list[str]:
    """Run one fence in ``work``; the problems found (empty: it ran as documented)."""
    problems = []
    env = {**os.environ, "PYTHONPATH": str(ROOT),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    for step in fence.steps:
        where = f"{fence.doc.name}:{step.line}"
        if step.kind == "python":
            problems += run_python(step.text, namespace, where)
        elif step.kind == "shell":
            r = subprocess.run(["bash", "-c", step.text], cwd=work, env=env,
                               capture_output=True, text=True, timeout=3600)
            if r.returncode:
                problems.append(f"{where}: {step.text}\n  exit {r.returncode}: {r.stderr}")
        else:
            r = CliRunner().invoke(cli, expand(step.args, work))
            if r.exit_code != 0:
                problems.append(f"{where}: {step.text}\n  exit {r.exit_code}: "
                                f"{r.output[-2000:]}")
            elif step.expected is not None and not output_matches(step.expected, r.stdout):
                problems.append(f"{where}: {step.text}: the output shown in the doc "
                                "differs:\n" + r.stdout)
    return problems


def _run_doc(doc, tmp_path, monkeypatch, slow: bool):
    fences = [f for f in FENCES[doc] if "skip" not in f.marks]
    work = _workdir(tmp_path)
    monkeypatch.chdir(work)
    namespace: dict = {"__name__": "__doc__"}
    problems, ran = [], 0
    for f in fences:
        missing = f.missing_data(work)
        if missing:
            continue               # the real data are not here: the fence is skipped
        if ("slow" in f.marks) != slow:
            if slow:
                # a fast fence the slow one builds on
                _run_fence(f, work, namespace)
            continue
        problems += _run_fence(f, work, namespace)
        ran += 1
    if not ran:
        pytest.skip(f"{doc.name}: nothing to run here")
    assert not problems, "\n\n".join(problems)


DOC_IDS = [d.name for d in DOCS]


@pytest.mark.parametrize("doc", DOCS, ids=DOC_IDS)
def test_doc_commands_run(doc, tmp_path, monkeypatch):
    _run_doc(doc, tmp_path, monkeypatch, slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("doc", [d for d in DOCS if any("slow" in f.marks for f in FENCES[d])],
                         ids=lambda d: d.name)
def test_slow_doc_commands_run(doc, tmp_path, monkeypatch):
    _run_doc(doc, tmp_path, monkeypatch, slow=True)


def test_the_harness_finds_the_commands():
    """The extractor sees the fences the docs hold (a fence that stops being found would
    silently stop being tested)."""
    found = {d.name: [s for f in FENCES[d] for s in f.steps] for d in DOCS}
    assert any(s.kind == "aerotri" and s.args[:2] == ["block", "sample_blocks/area1"]
               for s in found["README.md"])
    assert any(s.expected for s in found["relative-orientation.md"])
    assert any(s.kind == "python" for s in found["python-api.md"])
    n = sum(len(v) for v in found.values())
    assert n > 40, n


def test_doc_figures_are_current():
    """The figures the docs quote are those ``tests/data/doc_figures.py`` computes now
    (rerun it without ``--check`` to update them)."""
    sys.path.insert(0, str(ROOT / "tests" / "data"))
    import doc_figures

    assert doc_figures.regenerate(check=True) == []


@pytest.mark.slow
def test_slow_doc_figures_are_current():
    sys.path.insert(0, str(ROOT / "tests" / "data"))
    import doc_figures

    assert doc_figures.regenerate(check=True, slow=True) == []
