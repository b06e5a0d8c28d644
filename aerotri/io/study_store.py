"""The directory of a study: one result file per task, written atomically, so that an
interrupted study resumes where it stopped.

Layout::

    DIR/study.json            what the study is (design, first seed, pipeline)
    DIR/results/000000.json   task 0's result (byte-identical for the same seed)
    DIR/results/000001.json   ...
    DIR/summary.json, DIR/summary.csv
    DIR/timings.json          seconds per task and in all (varies from run to run)

A result file exists whole or not at all (:func:`aerotri.io.atomic.atomic_write_text`):
a task killed half-way leaves no file and is recomputed.  A directory holding another
study is refused rather than mixed.
"""

from __future__ import annotations

import json
from pathlib import Path

from aerotri.errors import AerotriError
from aerotri.io.atomic import atomic_write_text


def _json(obj) -> str:
    return json.dumps(obj, indent=1, allow_nan=False) + "\n"


class StudyDir:
    """A study directory (created on :meth:`open`).

    Parameters
    ----------
    root : str or Path
    identity : dict
        JSON-ready description of the study; an existing ``study.json`` must equal it.
    provenance : dict, optional
        Written beside the identity in a new ``study.json`` (the run that started the
        study); not compared on a resume.
    """

    def __init__(self, root, identity: dict, provenance: dict | None = None):
        self.root = Path(root)
        self.identity = identity
        self.provenance = provenance

    def open(self) -> StudyDir:
        f = self.root / "study.json"
        if f.exists():
            try:
                old = json.loads(f.read_text(encoding="utf-8"))
            except (OSError, ValueError) as e:
                raise AerotriError(f"{f}: unreadable ({e}); remove it or use another "
                                   "--out") from None
            old.pop("provenance", None)
            if old != json.loads(_json(self.identity)):
                raise AerotriError(f"{self.root} holds a different study (its study.json "
                                   "differs: design, first seed or pipeline); use another "
                                   "--out or remove it")
        else:
            atomic_write_text(f, _json(self.identity if self.provenance is None else
                                       {**self.identity, "provenance": self.provenance}))
        return self

    def path(self, index: int) -> Path:
        return self.root / "results" / f"{index:06d}.json"

    def load(self, index: int) -> dict | None:
        """The result of task ``index``, or None when it is missing or unreadable."""
        p = self.path(index)
        try:
            r = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return r if isinstance(r, dict) and r.get("index") == index else None

    def save(self, index: int, text: str) -> None:
        atomic_write_text(self.path(index), text)

    def write(self, name: str, text: str) -> Path:
        p = self.root / name
        atomic_write_text(p, text)
        return p
