"""Shared test helpers: the public test logs and small synthetic logs."""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.testing.synthetic import comanipulation_like

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "realdata"


def real(*parts: str) -> Path:
    """A file of the public test logs; the test skips, saying why, when they are absent."""
    p = REAL.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"public test logs not found at {REAL} (CI always has them)")
    return p


@pytest.fixture(scope="session")
def small_log():
    """Two seconds of two 1 kHz wrench streams and a 100 Hz pose stream, with events and segments."""
    return comanipulation_like(2.0, seed=7)
