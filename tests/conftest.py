"""Shared test configuration: where the real data sets live."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def realdata_dir() -> Path:
    """The ``shared/realdata`` folder: $AEROTRI_REALDATA, else ``../shared/realdata`` beside
    the repository (as CI lays it out), else ``/work/shared/realdata``."""
    env = os.environ.get("AEROTRI_REALDATA")
    for cand in ([Path(env)] if env else []) + [REPO.parent / "shared" / "realdata",
                                                 Path("/work/shared/realdata")]:
        if cand.is_dir():
            return cand
    return REPO.parent / "shared" / "realdata"


REALDATA = realdata_dir()


@pytest.fixture
def realdata() -> Path:
    if not REALDATA.is_dir():
        pytest.skip(f"real data not found at {REALDATA} (set AEROTRI_REALDATA)")
    return REALDATA
