from __future__ import annotations

import os
from pathlib import Path

import pytest

from hoiprior import _native

# Real fixtures: ../shared/data relative to the repository root (read-only, never copied).
SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"


@pytest.fixture
def egodex_file(tmp_path: Path) -> Path:
    d = tmp_path / "basic_pick_place"
    d.mkdir()
    p = d / "3.hdf5"
    _native.write_egodex_fixture(p, frames=60)
    return p


def _clip(*parts: str) -> Path:
    p = SHARED.joinpath("hot3d", *parts)
    if not p.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{p}: shared fixtures missing under CI")
        pytest.skip("shared HOT3D fixtures not present")
    return p


@pytest.fixture
def quest3_clip() -> Path:
    return _clip("Quest3", "P0002_273c2819")


@pytest.fixture
def aria_clip() -> Path:
    return _clip("Aria", "P0003_c701bd11")
