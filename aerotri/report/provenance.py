"""Where a report came from: tool version, command line, options and an input checksum.

Every JSON report of aerotri carries a ``provenance`` entry, so that a number in it can be
traced to the input files and the options that produced it::

    {"tool": "aerotri", "version": "0.1.0", "ro_engine": "c",
     "command": "aerotri block sample_blocks/area1 --json out.json",
     "created_utc": "2026-12-17T04:30:00Z",
     "input": {"path": "sample_blocks/area1",
               "files": {"block.toml": "<sha256>", "image_points.csv": "<sha256>", ...},
               "sha256": "<sha256 over the file names and their checksums>"},
     "options": {...}}

A command that reads several inputs (``batch``, ``report table4``) or a file (a Monte
Carlo design) lists them in ``inputs`` (``input`` is then None); a command that reads
nothing (``study``, ``montecarlo --preset``) has ``input`` None and ``inputs`` [].
"""

from __future__ import annotations

import hashlib
import shlex
import sys
from datetime import datetime, timezone
from pathlib import Path

from aerotri import __version__
from aerotri.relative import kernel

BLOCK_FILES = ("block.toml", "image_points.csv", "ground_points.csv", "exterior.csv")
"""The files of a block directory that an adjustment reads (``truth/`` never is)."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def input_checksum(block_dir) -> dict:
    """SHA-256 of every block file present in ``block_dir`` and one over all of them (of a
    file: ``{"path": str, "sha256": hex}``).

    Returns
    -------
    dict
        ``{"path": str, "files": {name: hex}, "sha256": hex}``; the total hashes the
        names and the per-file digests in :data:`BLOCK_FILES` order, so a renamed or
        missing optional file changes it too.
    """
    root = Path(block_dir)
    if root.is_file():
        return {"path": str(root), "sha256": _sha256(root)}
    files = {name: _sha256(root / name) for name in BLOCK_FILES if (root / name).is_file()}
    total = hashlib.sha256("".join(f"{n}\0{d}\n" for n, d in files.items()).encode())
    return {"path": str(root), "files": files, "sha256": total.hexdigest()}


def provenance(block_dir=None, options: dict | None = None, argv=None,
               inputs=None) -> dict:
    """The ``provenance`` entry of a report.

    Parameters
    ----------
    block_dir : str or Path, optional
        The block directory read (None for a block made in memory, e.g. simulated).
    options : dict, optional
        The options in force, JSON-ready (units in the keys).
    argv : sequence of str, optional
        The command line (default: the arguments of the running ``aerotri`` command, else
        ``sys.argv``; the program shown as ``aerotri``).
    inputs : sequence of str or Path, optional
        Several inputs (block directories or files), each with :func:`input_checksum`.
    """
    if argv is None:
        import click

        ctx = click.get_current_context(silent=True)
        argv = ctx.meta.get("aerotri.argv") if ctx is not None else None
    args = list(sys.argv if argv is None else argv)
    if args:
        args[0] = "aerotri"
    return {"tool": "aerotri", "version": __version__, "ro_engine": kernel.engine(),
            "command": shlex.join(args),
            "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "input": None if block_dir is None else input_checksum(block_dir),
            "inputs": [input_checksum(p) for p in (inputs or ())],
            "options": dict(options or {})}
