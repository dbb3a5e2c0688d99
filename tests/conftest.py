"""Shared fixtures. Real recordings live in ../shared/data/real (absent in a user's clone)."""

from __future__ import annotations

from pathlib import Path

import pytest

import crossdomain  # noqa: F401  first, before any test module loads torch: OpenMP's wait policy (crossdomain/__init__.py)

REAL_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"


@pytest.fixture
def real_data() -> Path:
    """Folder of the shared real recordings; the test is skipped (with the reason) when absent."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"real data folder {REAL_DATA} not present (it is not shipped with the project)")
    return REAL_DATA
