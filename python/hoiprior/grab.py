"""GRAB sequences: flatten GRAB's pickled npz into the layout the Rust adapter reads.

GRAB stores each part (``rhand``, ``lhand``, ``object``, ``body``, ``table``, ``contact``) as a
pickled Python dict inside the npz. :func:`flatten` writes every numeric leaf as
``part.key.subkey`` (float arrays kept, strings as UTF-8 ``uint8``), which Rust reads without a
pickle parser. Usage: ``python -m hoiprior.grab IN.npz OUT.npz``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np


def is_original_grab(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` holds pickled object arrays (GRAB's own layout)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            for k in z.files:
                z[k]
    except ValueError:
        return True
    except (OSError, zipfile.BadZipFile):
        return False
    return False


def _leaves(prefix: str, value: Any, out: dict[str, np.ndarray]) -> None:
    if isinstance(value, np.ndarray) and value.dtype == object and value.shape == ():
        value = value.item()
    if isinstance(value, dict):
        for k, v in value.items():
            _leaves(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, str):
        out[prefix] = np.frombuffer(value.encode("utf-8"), dtype=np.uint8)
    elif isinstance(value, (int, float, np.integer, np.floating)):
        out[prefix] = np.asarray([value], dtype=np.float64)
    elif isinstance(value, np.ndarray) and value.dtype.kind in "fiub":
        out[prefix] = value.astype(np.float32) if value.dtype.kind in "iub" and value.dtype != np.uint8 else value
    elif isinstance(value, np.ndarray) and value.dtype.kind == "U":
        out[prefix] = np.frombuffer(str(value).encode("utf-8"), dtype=np.uint8)


def flatten(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
    """Flatten a GRAB npz (trusted input: it is unpickled) into ``dst`` (temp file + rename)."""
    src, dst = Path(src), Path(dst)
    with np.load(src, allow_pickle=True) as z:
        out: dict[str, np.ndarray] = {}
        for k in z.files:
            _leaves(k, z[k], out)
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=dst.parent, suffix=".npz")
    os.close(fd)
    try:
        np.savez(tmp, **out)  # type: ignore[arg-type]
        os.replace(tmp, dst)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m hoiprior.grab IN.npz OUT.npz", file=sys.stderr)
        return 2
    flatten(args[0], args[1])
    print(f"wrote {args[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
