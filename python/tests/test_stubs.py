"""The type stubs of the native module match the module (mypy's stubtest)."""

from __future__ import annotations

import subprocess
import sys


def test_stubtest() -> None:
    r = subprocess.run([sys.executable, "-m", "mypy.stubtest", "hoiprior._native"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
