"""Shared test configuration: where the real data sets live; the hypothesis profile.

The real data are ``../shared/realdata`` beside the repository root (as CI and every
developer's checkout lay it out), found from this file's location, never through a machine
path.  Tests that need them skip cleanly when the folder is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# the property tests draw the same examples on every run (fixed seeds, like the statistical
# tests), so a red run is reproducible; HYPOTHESIS_PROFILE=explore draws new ones
settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))

REPO = Path(__file__).resolve().parents[1]
REALDATA = REPO.parent / "shared" / "realdata"

requires_realdata = pytest.mark.skipif(not REALDATA.is_dir(),
                                       reason=f"real data not found at {REALDATA}")


@pytest.fixture
def realdata() -> Path:
    if not REALDATA.is_dir():
        pytest.skip(f"real data not found at {REALDATA}")
    return REALDATA
