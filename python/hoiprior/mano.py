"""MANO model files: read the official ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` without chumpy or scipy.

The official MANO model files are Python-2 pickles of a ``dict``. Most values are numpy arrays,
but some are objects of libraries this package does not depend on: ``shapedirs`` (and in some
releases other arrays) is a ``chumpy.ch.Ch`` and ``J_regressor`` is a ``scipy.sparse.csc_matrix``.
:func:`load_mano_pkl` reads such a file with :class:`ManoUnpickler`, a restricted
:class:`pickle.Unpickler` (``encoding="latin1"``, as Python-2 pickles need) whose
:meth:`~ManoUnpickler.find_class` resolves only:

* any class of a module whose name starts with ``chumpy`` → a stand-in (:class:`ChumpyStandIn`)
  that keeps the pickled state. Its :meth:`~ChumpyStandIn.to_array` returns the value: the state's
  ``'x'`` for plain ``Ch`` objects; ``a.ravel()[idxs]`` (reshaped to ``preferred_shape``) for
  ``chumpy.reordering.Select``; ``a.reshape(newshape)`` for ``Reshape``; ``a.transpose(axes)`` for
  ``transpose``; otherwise the state's ``'x'`` or, failing that, its ``'a'`` operand;
* ``csc_matrix`` / ``csr_matrix`` (and ``csc_array`` / ``csr_array``) of ``scipy.sparse`` and its
  submodules (``scipy.sparse.csc``, ``scipy.sparse._csc``, ``scipy.sparse.csr``,
  ``scipy.sparse._csr``, ...) → :class:`SparseStandIn`, whose ``to_array`` rebuilds the dense
  matrix from ``data`` / ``indices`` / ``indptr`` / ``_shape`` (or ``shape``);
* numpy's array reconstruction globals (``numpy.core.multiarray._reconstruct``,
  ``numpy._core.multiarray._reconstruct``, ``numpy.ndarray``, ``numpy.dtype``,
  ``numpy.core.multiarray.scalar``, ``numpy._core.multiarray.scalar``, and the protocol-5
  ``numpy.core.numeric._frombuffer`` / ``numpy._core.numeric._frombuffer``);
* plain builtins that pickles of such objects use: ``object``, ``set``, ``frozenset`` and
  ``bytes`` / ``bytearray`` (``__builtin__`` or ``builtins``; the latter two only from bytes or a
  latin-1 string, never from a count), ``copy_reg._reconstructor`` / ``copyreg._reconstructor``
  (restricted to the stand-ins above) and ``_codecs.encode`` (restricted to ``str`` → latin-1
  bytes, which Python-3 protocol-2 pickles use for ``bytes``).

numpy's ``_reconstruct`` is itself wrapped: only plain ``numpy.ndarray`` may be rebuilt, and it
starts empty (the real shape and data come from the pickled state), so a crafted pickle cannot make
numpy allocate memory by shape alone.

Any other global raises :class:`pickle.UnpicklingError` naming it, before anything is called:
a MANO file never gets to run code. Stand-ins never call into chumpy or scipy (neither needs to be
installed, and neither is imported).

:func:`load_mano_pkl` returns plain arrays with exactly these keys (other keys of the pickle, such
as ``hands_coeffs``, ``J``, ``bs_style`` and ``bs_type``, are dropped):

====================== ========= =================
key                    dtype     shape
====================== ========= =================
``v_template``         float64   (778, 3)
``f``                  int32     (1538, 3)
``shapedirs``          float64   (778, 3, 10)
``posedirs``           float64   (778, 3, 135)
``J_regressor``        float64   (16, 778), dense
``weights``            float64   (778, 16)
``kintree_table``      int64     (2, 16)
``hands_components``   float64   (45, 45)
``hands_mean``         float64   (45,)
====================== ========= =================

Every key is validated: a missing key, a wrong shape, a non-numeric value, NaN/inf, a face index
outside the 778 vertices or a joint index outside the 16 joints raises :class:`ValueError` naming
the file and the key. ``kintree_table[0, 0]`` (the root's parent) is stored by MANO as
``4294967295`` (``uint32(-1)``); it is normalised to ``-1``. The same function accepts an
already-converted ``.npz`` (recognised by its zip signature, not its name) and validates it the
same way.

:func:`convert_mano` writes those arrays to an uncompressed ``.npz`` (temp file in the destination
folder, then :func:`os.replace`, so a reader never sees a partial file).
Command line: ``python -m hoiprior.mano MANO_RIGHT.pkl MANO_RIGHT.npz``.
"""

from __future__ import annotations

import abc
import importlib
import os
import pickle
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import IO, Any, ClassVar, Final

import numpy as np
import numpy.typing as npt

__all__ = [
    "MANO_KEYS",
    "ManoUnpickler",
    "ChumpyStandIn",
    "SparseStandIn",
    "load_mano_pkl",
    "convert_mano",
    "main",
]

NUM_VERTS: Final = 778
NUM_FACES: Final = 1538
NUM_JOINTS: Final = 16

# key -> (shape, dtype of the returned array)
_SPEC: Final[dict[str, tuple[tuple[int, ...], type[np.generic]]]] = {
    "v_template": ((NUM_VERTS, 3), np.float64),
    "f": ((NUM_FACES, 3), np.int32),
    "shapedirs": ((NUM_VERTS, 3, 10), np.float64),
    "posedirs": ((NUM_VERTS, 3, 135), np.float64),
    "J_regressor": ((NUM_JOINTS, NUM_VERTS), np.float64),
    "weights": ((NUM_VERTS, NUM_JOINTS), np.float64),
    "kintree_table": ((2, NUM_JOINTS), np.int64),
    "hands_components": ((45, 45), np.float64),
    "hands_mean": ((45,), np.float64),
}

#: The keys (in this order) of the dict :func:`load_mano_pkl` returns.
MANO_KEYS: Final[tuple[str, ...]] = tuple(_SPEC)

# Sentinels MANO/SMPL use for "no parent" in kintree_table[0, 0].
_ROOT_SENTINELS: Final = frozenset({-1, 2**32 - 1, 2**64 - 1})

_MAX_DEPTH: Final = 64  # nesting of chumpy operands (guards against cycles)

_ZIP_MAGIC: Final = b"PK\x03\x04"

Array = npt.NDArray[Any]
FloatArray = npt.NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# Stand-ins for chumpy and scipy.sparse objects


def _state_dict(state: object) -> dict[str, Any]:
    """The pickled state as one dict (``__dict__`` state, or a ``(dict, slots)`` tuple)."""
    if state is None:
        return {}
    if isinstance(state, dict):
        return {str(k): v for k, v in state.items()}
    if isinstance(state, tuple):
        out: dict[str, Any] = {}
        for part in state:
            if isinstance(part, dict):
                out.update((str(k), v) for k, v in part.items())
            elif part is not None:
                raise pickle.UnpicklingError(f"unsupported pickled state element of type {type(part).__name__}")
        return out
    raise pickle.UnpicklingError(f"unsupported pickled state of type {type(state).__name__}")


class _StandIn(abc.ABC):
    """Base of the stand-ins: an object that only stores the state it was unpickled with.
    Subclasses say how their state becomes a dense array (`to_array`)."""

    pickled_module: ClassVar[str] = ""
    pickled_name: ClassVar[str] = ""

    state: dict[str, Any]

    def __new__(cls, *args: object, **kwargs: object) -> _StandIn:  # NEWOBJ args are ignored
        obj = super().__new__(cls)
        obj.state = {}
        return obj

    def __setstate__(self, state: object) -> None:
        self.state = _state_dict(state)

    @property
    def pickled_class(self) -> str:
        """``module.name`` of the class this object stands in for."""
        return f"{self.pickled_module}.{self.pickled_name}"

    def __repr__(self) -> str:
        return f"<stand-in for {self.pickled_class}, state keys {sorted(self.state)}>"

    @abc.abstractmethod
    def to_array(self, _depth: int = 0) -> FloatArray:
        """The value as a dense float64 numpy array."""


def _dense(value: object, what: str, depth: int) -> FloatArray:
    """A chumpy operand / term as a float64 array."""
    if depth > _MAX_DEPTH:
        raise ValueError(f"{what}: chumpy objects nested more than {_MAX_DEPTH} deep")
    if isinstance(value, _StandIn):
        return value.to_array(depth + 1)
    arr = _numeric(value, what)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{what}: expected a real numeric array, got dtype {arr.dtype}")
    return np.asarray(arr, dtype=np.float64)


class ChumpyStandIn(_StandIn):
    """Stand-in for any ``chumpy`` class (``Ch``, ``reordering.Select``, ``ch_ops.*``, ...)."""

    def to_array(self, _depth: int = 0) -> FloatArray:
        st = self.state
        name = self.pickled_name
        what = self.pickled_class
        if name == "Select" and "a" in st and "idxs" in st:
            a = _dense(st["a"], f"{what}.a", _depth)
            idxs = _numeric(st["idxs"], f"{what}.idxs")
            if idxs.dtype.kind not in "iu":
                raise ValueError(f"{what}.idxs: expected integer indices, got dtype {idxs.dtype}")
            flat = a.ravel()
            if idxs.size and (int(idxs.min()) < -flat.size or int(idxs.max()) >= flat.size):
                raise ValueError(f"{what}.idxs: index out of range for {flat.size} elements")
            out = flat[idxs.astype(np.intp)]
            if st.get("preferred_shape") is not None:
                out = out.reshape(_shape_tuple(st["preferred_shape"], f"{what}.preferred_shape"))
            return np.ascontiguousarray(out)
        if name == "Reshape" and "a" in st and "newshape" in st:
            a = _dense(st["a"], f"{what}.a", _depth)
            return np.ascontiguousarray(a.reshape(_shape_tuple(st["newshape"], f"{what}.newshape")))
        if name == "transpose" and "a" in st:
            a = _dense(st["a"], f"{what}.a", _depth)
            axes = st.get("axes")
            return np.ascontiguousarray(
                np.transpose(a) if axes is None else np.transpose(a, _shape_tuple(axes, f"{what}.axes"))
            )
        for term in ("x", "a"):
            if term in st and st[term] is not None:
                return _dense(st[term], f"{what}.{term}", _depth)
        raise ValueError(f"{what}: no numeric array in its pickled state (keys {sorted(st)})")


def _shape_tuple(value: object, what: str) -> tuple[int, ...]:
    try:
        if isinstance(value, (int, np.integer)):
            return (int(value),)
        if isinstance(value, (tuple, list)) and all(isinstance(v, (int, np.integer)) for v in value):
            return tuple(int(v) for v in value)
        arr = np.asarray(value)
        if arr.dtype.kind not in "iu" or arr.ndim > 1:
            raise TypeError
        return tuple(int(v) for v in arr.ravel())
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a tuple of integers, got {value!r}") from None


class SparseStandIn(_StandIn):
    """Stand-in for ``scipy.sparse`` CSC/CSR matrices; ``to_array`` gives the dense matrix."""

    sparse_format: ClassVar[str] = "csc"

    def to_array(self, _depth: int = 0) -> FloatArray:
        st = self.state
        what = self.pickled_class
        missing = [k for k in ("data", "indices", "indptr") if k not in st]
        shape_value = st.get("_shape", st.get("shape"))
        if shape_value is None:
            missing.append("_shape")
        if missing:
            raise ValueError(f"{what}: pickled state lacks {', '.join(missing)} (keys {sorted(st)})")
        shape = _shape_tuple(shape_value, f"{what}.shape")
        if len(shape) != 2 or min(shape) < 0:
            raise ValueError(f"{what}: expected a 2-D shape, got {shape}")
        n_rows, n_cols = shape
        n_major, n_minor = (n_cols, n_rows) if self.sparse_format == "csc" else (n_rows, n_cols)
        data = _numeric(st["data"], f"{what}.data").ravel()
        indices = _numeric(st["indices"], f"{what}.indices").ravel()
        indptr = _numeric(st["indptr"], f"{what}.indptr").ravel()
        if data.dtype.kind not in "biuf":
            raise ValueError(f"{what}.data: expected real numbers, got dtype {data.dtype}")
        if indices.dtype.kind not in "iu" or indptr.dtype.kind not in "iu":
            raise ValueError(f"{what}: indices/indptr must be integers ({indices.dtype}, {indptr.dtype})")
        if indptr.size != n_major + 1:
            raise ValueError(f"{what}.indptr: {indptr.size} entries, expected {n_major + 1} for shape {shape}")
        indptr = indptr.astype(np.int64)
        nnz = int(indptr[-1])
        if int(indptr[0]) != 0 or np.any(np.diff(indptr) < 0) or nnz > min(indices.size, data.size):
            raise ValueError(f"{what}.indptr: not a valid index pointer for {indices.size} stored entries")
        minor = indices[:nnz].astype(np.int64)
        if nnz and (int(minor.min()) < 0 or int(minor.max()) >= n_minor):
            raise ValueError(f"{what}.indices: index out of range for {n_minor}")
        major = np.repeat(np.arange(n_major, dtype=np.int64), np.diff(indptr))
        rows, cols = (minor, major) if self.sparse_format == "csc" else (major, minor)
        dense = np.zeros(shape, dtype=np.float64)
        np.add.at(dense, (rows, cols), data[:nnz].astype(np.float64))  # duplicates sum, as in scipy
        return dense


# ---------------------------------------------------------------------------------------------
# The restricted unpickler

_SPARSE_FORMATS: Final = {"csc_matrix": "csc", "csc_array": "csc", "csr_matrix": "csr", "csr_array": "csr"}


def _numpy_module(*names: str) -> ModuleType:
    """The first importable numpy module of ``names`` (``numpy._core`` in 2.x, ``numpy.core`` before)."""
    err: ImportError | None = None
    for name in names:
        try:
            return importlib.import_module(name)
        except ImportError as e:
            err = e
    assert err is not None
    raise err


def _safe_reconstructor(cls: object, base: object, state: object) -> object:
    """``copyreg._reconstructor`` for protocol-0/1 pickles, limited to the stand-ins."""
    if base is object and isinstance(cls, type) and issubclass(cls, _StandIn):
        return cls.__new__(cls)
    raise pickle.UnpicklingError(f"copyreg._reconstructor refused for {cls!r} (base {base!r})")


_LATIN1: Final = ("latin1", "latin-1", "iso-8859-1", "l1")


def _safe_codecs_encode(obj: object, encoding: str = "utf-8", errors: str = "strict") -> bytes:
    """``_codecs.encode`` as Python-3 protocol-2 pickles use it for ``bytes``: ``str`` → latin-1."""
    if isinstance(obj, str) and isinstance(encoding, str) and encoding.lower().replace("_", "-") in _LATIN1:
        return obj.encode("latin-1", errors)
    raise pickle.UnpicklingError(f"_codecs.encode refused for {type(obj).__name__} with encoding {encoding!r}")


def _safe_bytes(*args: object) -> bytes:
    """``bytes()`` / ``bytes(b)`` as pickles use them; never ``bytes(n)`` (no allocation by count)."""
    if not args:
        return b""
    if len(args) == 1 and isinstance(args[0], (bytes, bytearray)):
        return bytes(args[0])
    if len(args) == 2 and isinstance(args[0], str):
        return _safe_codecs_encode(args[0], str(args[1]))
    raise pickle.UnpicklingError(f"bytes() refused for arguments of type {[type(a).__name__ for a in args]}")


def _safe_bytearray(*args: object) -> bytearray:
    """``bytearray`` with the same limits as :func:`_safe_bytes`."""
    return bytearray(_safe_bytes(*args))


def _safe_reconstruct(subtype: object, shape: object, dtype: object) -> object:
    """numpy's ``_reconstruct`` for plain ``ndarray`` only, always with the empty shape ``(0,)``.

    Pickled arrays always pass ``(0,)`` here and get their real shape and data from
    ``__setstate__``; forcing it means a crafted pickle cannot make numpy allocate by shape alone.
    """
    if subtype is not np.ndarray:
        raise pickle.UnpicklingError(f"numpy _reconstruct refused for {subtype!r} (only numpy.ndarray)")
    reconstruct = _numpy_module("numpy._core.multiarray", "numpy.core.multiarray")._reconstruct
    return reconstruct(np.ndarray, (0,), dtype)


_BUILTINS: Final[dict[str, object]] = {
    "object": object,
    "set": set,
    "frozenset": frozenset,
    "bytes": _safe_bytes,
    "bytearray": _safe_bytearray,
}


class ManoUnpickler(pickle.Unpickler):
    """Unpickler that resolves only numpy arrays, chumpy/scipy.sparse stand-ins and safe builtins.

    Anything else raises :class:`pickle.UnpicklingError` naming the global, before it is called.
    """

    def __init__(self, file: IO[bytes]) -> None:
        super().__init__(file, encoding="latin1")
        self._standins: dict[tuple[str, str], type[_StandIn]] = {}

    def _standin(self, module: str, name: str, base: type[_StandIn], **attrs: object) -> type[_StandIn]:
        key = (module, name)
        cls = self._standins.get(key)
        if cls is None:
            cls = type(name, (base,), {"pickled_module": module, "pickled_name": name, **attrs})
            self._standins[key] = cls
        return cls

    def find_class(self, module: str, name: str, /) -> Any:
        if module == "chumpy" or module.startswith("chumpy."):
            return self._standin(module, name, ChumpyStandIn)
        if (module == "scipy.sparse" or module.startswith("scipy.sparse.")) and name in _SPARSE_FORMATS:
            return self._standin(module, name, SparseStandIn, sparse_format=_SPARSE_FORMATS[name])
        if module in ("numpy.core.multiarray", "numpy._core.multiarray") and name == "_reconstruct":
            return _safe_reconstruct
        if module in ("numpy.core.multiarray", "numpy._core.multiarray") and name == "scalar":
            return _numpy_module("numpy._core.multiarray", "numpy.core.multiarray").scalar
        if module in ("numpy.core.numeric", "numpy._core.numeric") and name == "_frombuffer":
            return getattr(_numpy_module("numpy._core.numeric", "numpy.core.numeric"), name)
        if module == "numpy" and name in ("ndarray", "dtype"):
            return getattr(np, name)
        if module in ("__builtin__", "builtins") and name in _BUILTINS:
            return _BUILTINS[name]
        if module in ("copy_reg", "copyreg") and name == "_reconstructor":
            return _safe_reconstructor
        if module == "_codecs" and name == "encode":
            return _safe_codecs_encode
        raise pickle.UnpicklingError(
            f"forbidden global '{module}.{name}' in MANO pickle "
            "(only numpy arrays, chumpy and scipy.sparse stand-ins and plain builtins are allowed)"
        )


# ---------------------------------------------------------------------------------------------
# Loading and validation


def _numeric(value: object, what: str) -> Array:
    """``value`` (array, stand-in, number or nested list) as a numeric numpy array."""
    if isinstance(value, _StandIn):
        return value.to_array()
    if isinstance(value, np.ndarray) and value.dtype == object and value.shape == ():
        return _numeric(value.item(), what)
    if isinstance(value, (np.ndarray, np.generic, int, float, list, tuple)):
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{what}: not a numeric array ({e})") from None
        if arr.dtype.kind in "biufc":
            return arr
        raise ValueError(f"{what}: expected numbers, got an array of dtype {arr.dtype}")
    raise ValueError(f"{what}: expected a numeric array, got {type(value).__name__}")


def _integers(arr: Array, where: str, key: str) -> list[int]:
    if arr.dtype.kind in "iu":
        return [int(v) for v in arr.ravel()]
    if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
        return [int(v) for v in arr.ravel()]
    raise ValueError(f"{where}: key {key!r} must hold integers (dtype {arr.dtype})")


def _validate(where: str, raw: Mapping[str, object]) -> dict[str, Array]:
    out: dict[str, Array] = {}
    for key, (shape, dtype) in _SPEC.items():
        if key not in raw:
            raise ValueError(f"{where}: missing key {key!r} (a MANO model needs {', '.join(MANO_KEYS)})")
        try:
            arr = _numeric(raw[key], key)
        except ValueError as e:
            raise ValueError(f"{where}: key {key!r}: {e}") from None
        if arr.dtype.kind == "c":
            raise ValueError(f"{where}: key {key!r} holds complex numbers")
        if arr.shape != shape:
            raise ValueError(f"{where}: key {key!r} has shape {arr.shape}, expected {shape}")
        if dtype is np.float64:
            arr = np.ascontiguousarray(arr, dtype=np.float64)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{where}: key {key!r} contains NaN or inf")
        elif key == "f":
            faces = _integers(arr, where, key)
            if min(faces) < 0 or max(faces) >= NUM_VERTS:
                raise ValueError(f"{where}: key 'f' has vertex indices outside [0, {NUM_VERTS})")
            arr = np.asarray(faces, dtype=np.int32).reshape(shape)
        else:  # kintree_table
            values = _integers(arr, where, key)
            if values[0] in _ROOT_SENTINELS:
                values[0] = -1
            parents, ids = values[1:NUM_JOINTS], values[NUM_JOINTS:]
            if values[0] != -1 or any(not 0 <= v < NUM_JOINTS for v in parents + ids):
                raise ValueError(
                    f"{where}: key 'kintree_table' has joint indices outside [0, {NUM_JOINTS}) "
                    "(or a root parent other than -1 / 4294967295)"
                )
            arr = np.asarray(values, dtype=np.int64).reshape(shape)
        out[key] = arr
    return out


def _is_zip(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(4) == _ZIP_MAGIC


def load_mano_pkl(path: str | os.PathLike[str]) -> dict[str, Array]:
    """Read a MANO model (official ``.pkl`` or a converted ``.npz``) as validated plain arrays.

    Returns exactly the keys of :data:`MANO_KEYS` (dtypes and shapes in the module docstring).
    Raises :class:`pickle.UnpicklingError` for a pickle that references any global outside the
    allow-list (nothing in it is executed), :class:`ValueError` naming the file (and the key) for
    an unreadable file, a missing key, a wrong shape or a non-finite value, and :class:`OSError`
    when the file cannot be opened.
    """
    p = Path(path)
    where = str(p)
    raw: object
    if _is_zip(p):
        try:
            with np.load(p, allow_pickle=False) as z:
                raw = {k: z[k] for k in z.files if k in _SPEC}
        except ValueError as e:  # e.g. object arrays, which would need pickle
            raise ValueError(f"{where}: not a plain MANO npz: {e}") from None
        except Exception as e:  # zipfile.BadZipFile, corrupt npy headers, ...
            raise ValueError(f"{where}: unreadable npz: {type(e).__name__}: {e}") from None
    else:
        try:
            with open(p, "rb") as fh:
                raw = ManoUnpickler(fh).load()
        except pickle.UnpicklingError as e:
            raise pickle.UnpicklingError(f"{where}: {e}") from None
        except OSError:
            raise
        except Exception as e:  # EOFError, TypeError, ... from a truncated or foreign file
            raise ValueError(f"{where}: not a readable MANO pickle: {type(e).__name__}: {e}") from None
        if not isinstance(raw, dict):
            raise ValueError(f"{where}: expected a pickled dict, got {type(raw).__name__}")
        raw = {k.decode("latin-1") if isinstance(k, bytes) else str(k): v for k, v in raw.items()}
    assert isinstance(raw, dict)
    return _validate(where, raw)


def convert_mano(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> Path:
    """Convert a MANO model file ``src`` (``.pkl`` or ``.npz``) to a plain ``.npz`` at ``dst``.

    The file is written to a temporary file next to ``dst`` and moved into place with
    :func:`os.replace`, so ``dst`` is either the old file or the complete new one. Returns ``dst``.
    """
    arrays = load_mano_pkl(src)
    out = Path(dst)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            # The stubs reject **arrays beside savez's allow_pickle keyword; passing allow_pickle=False
            # instead would be saved as an array named 'allow_pickle' by numpy < 2.1.
            np.savez(fh, **arrays)  # type: ignore[arg-type]
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


USAGE: Final = "usage: python -m hoiprior.mano MANO_RIGHT.pkl MANO_RIGHT.npz"


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m hoiprior.mano SRC DST``; returns the exit status."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) == 1 and args[0] in ("-h", "--help"):
        print(USAGE)
        return 0
    if len(args) != 2:
        print(USAGE, file=sys.stderr)
        return 2
    try:
        written = convert_mano(args[0], args[1])
    except (ValueError, OSError, pickle.UnpicklingError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {written}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
