"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

#: The real range scans (Stanford bunny), beside the repository: ../shared/data/bunny/.
BUNNY_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bunny"


@pytest.fixture
def bunny_dir() -> Path:
    """Folder of the real bunny range scans; the test is skipped where it is absent."""
    if not (BUNNY_DIR / "bun000.ply").is_file():
        pytest.skip(f"real scan data not found at {BUNNY_DIR}")
    return BUNNY_DIR
