"""MANO converter: synthetic pickles laid out like the official ``MANO_RIGHT.pkl``.

No MANO data is used. The pickles are built with throwaway classes registered as ``chumpy.ch``,
``chumpy.reordering`` and ``scipy.sparse.*`` in ``sys.modules``; those fake modules are removed
(and imports of the real names blocked) before loading, so the tests show the loader needs
neither chumpy nor scipy.
"""

from __future__ import annotations

import contextlib
import io
import os
import pickle
import struct
import subprocess
import sys
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from hoiprior import mano

NV, NF, NJ = 778, 1538, 16
KINTREE_PARENTS = [2**32 - 1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]

BLOCKED = (
    "chumpy",
    "chumpy.ch",
    "chumpy.reordering",
    "scipy",
    "scipy.sparse",
    "scipy.sparse.csc",
    "scipy.sparse._csc",
    "scipy.sparse.csr",
    "scipy.sparse._csr",
)

_MISSING = object()


# ---------------------------------------------------------------------------------------------
# Fake chumpy / scipy.sparse classes (only while pickling)


class FakeLibs:
    """The throwaway classes of one :func:`fake_libs` block."""

    def __init__(self, sparse_module: str, sparse_name: str) -> None:
        def chumpy_state(obj: Any) -> dict[str, Any]:
            # Like chumpy's Ch.__getstate__: __dict__ minus its weak dictionaries.
            return {k: v for k, v in obj.__dict__.items() if k not in ("_parents", "_cache")}

        class Ch:
            def __init__(self, x: Any) -> None:
                self.x = np.asarray(x, dtype=np.float64)
                self._dirty_vars: set[str] = {"x"}
                self._itr = None
                self._depends_on_deps: dict[str, Any] = {}
                self._make_dense = False
                self._make_sparse = False
                self._parents = object()  # unpicklable on purpose: __getstate__ drops it
                self._cache = object()

            __getstate__ = chumpy_state

        class Select:
            def __init__(self, a: Any, idxs: Any, preferred_shape: tuple[int, ...]) -> None:
                self.a = a
                self.idxs = np.asarray(idxs)
                self.preferred_shape = preferred_shape
                self._dirty_vars: set[str] = {"a", "idxs"}
                self._itr = None
                self._depends_on_deps: dict[str, Any] = {}
                self._make_dense = False
                self._make_sparse = False

            __getstate__ = chumpy_state

        fmt = "csc" if "csc" in sparse_name else "csr"

        class Sparse:
            def __init__(self, dense: np.ndarray) -> None:
                major = dense.T if fmt == "csc" else dense
                indptr, indices, data = [0], [], []
                for line in major:
                    nz = np.flatnonzero(line)
                    indices.extend(nz.tolist())
                    data.extend(line[nz].tolist())
                    indptr.append(len(indices))
                self.data = np.asarray(data, dtype=np.float64)
                self.indices = np.asarray(indices, dtype=np.int32)
                self.indptr = np.asarray(indptr, dtype=np.int32)
                self._shape = tuple(dense.shape)
                self.maxprint = 50

            def __getstate__(self) -> dict[str, Any]:
                return dict(self.__dict__)

        for cls, module, name in (
            (Ch, "chumpy.ch", "Ch"),
            (Select, "chumpy.reordering", "Select"),
            (Sparse, sparse_module, sparse_name),
        ):
            cls.__module__ = module
            cls.__name__ = cls.__qualname__ = name
        self.Ch, self.Select, self.Sparse = Ch, Select, Sparse
        self.modules: dict[str, types.ModuleType] = {}
        for name in ("chumpy", "chumpy.ch", "chumpy.reordering", "scipy", "scipy.sparse", sparse_module):
            self.modules[name] = types.ModuleType(name)
        self.modules["chumpy.ch"].Ch = Ch  # type: ignore[attr-defined]
        self.modules["chumpy.reordering"].Select = Select  # type: ignore[attr-defined]
        setattr(self.modules[sparse_module], sparse_name, Sparse)


@contextlib.contextmanager
def fake_libs(sparse_module: str = "scipy.sparse.csc", sparse_name: str = "csc_matrix") -> Iterator[FakeLibs]:
    libs = FakeLibs(sparse_module, sparse_name)
    saved = {name: sys.modules.get(name, _MISSING) for name in libs.modules}
    sys.modules.update(libs.modules)
    try:
        yield libs
    finally:
        for name, old in saved.items():
            if old is _MISSING:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = old  # type: ignore[assignment]


@pytest.fixture(autouse=True)
def no_chumpy_no_scipy(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import chumpy`` / ``import scipy...`` fail for the whole test (outside fake_libs)."""
    for name in BLOCKED:
        monkeypatch.setitem(sys.modules, name, None)


# ---------------------------------------------------------------------------------------------
# Python-2 style pickles: str data as BINSTRING, numpy 1.x globals, no _codecs


class Py2Pickler(pickle._Pickler):
    """Writes what Python 2 + numpy 1.x wrote: byte strings as (SHORT_)BINSTRING and
    ``numpy.core.multiarray`` globals, so loading needs ``encoding="latin1"``."""

    dispatch = pickle._Pickler.dispatch.copy()

    if TYPE_CHECKING:  # pure-Python pickler internals, not in the stubs

        def write(self, data: bytes) -> None: ...

        def memoize(self, obj: object) -> None: ...

    def _save_py2_str(self, data: bytes) -> None:
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)

    def save_bytes(self, obj: bytes) -> None:
        self._save_py2_str(obj)
        self.memoize(obj)

    def save_str(self, obj: str) -> None:
        try:
            self._save_py2_str(obj.encode("ascii"))
        except UnicodeEncodeError:
            pickle._Pickler.save_str(self, obj)  # type: ignore[attr-defined]
            return
        self.memoize(obj)

    dispatch[bytes] = save_bytes  # type: ignore[assignment]
    dispatch[str] = save_str  # type: ignore[assignment]

    def save_global(self, obj: Any, name: str | None = None) -> None:
        module = getattr(obj, "__module__", None)
        if module in ("numpy._core.multiarray", "numpy.core.multiarray"):
            self.write(pickle.GLOBAL + b"numpy.core.multiarray\n" + obj.__name__.encode() + b"\n")
            self.memoize(obj)
            return
        pickle._Pickler.save_global(self, obj, name)  # type: ignore[attr-defined]


def dump(obj: object, path: Path, style: str) -> None:
    if style == "py2":
        buf = io.BytesIO()
        Py2Pickler(buf, protocol=2).dump(obj)
        data = buf.getvalue()
        assert b"_codecs" not in data and b"numpy._core" not in data
        path.write_bytes(data)
    else:
        path.write_bytes(pickle.dumps(obj, protocol=0 if style == "proto0" else 2))


# ---------------------------------------------------------------------------------------------
# The synthetic model


def expected_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    jreg = np.zeros((NJ, NV))
    for j in range(NJ):
        cols = rng.choice(NV, size=20, replace=False)
        w = rng.random(20)
        jreg[j, cols] = w / w.sum()
    weights = rng.random((NV, NJ))
    weights /= weights.sum(axis=1, keepdims=True)
    return {
        "v_template": rng.normal(scale=0.05, size=(NV, 3)),
        "f": rng.integers(0, NV, size=(NF, 3)).astype(np.int32),
        "shapedirs": rng.normal(scale=1e-3, size=(NV, 3, 10)),
        "posedirs": rng.normal(scale=1e-3, size=(NV, 3, 135)),
        "J_regressor": jreg,
        "weights": weights,
        "kintree_table": np.array([[-1, *KINTREE_PARENTS[1:]], list(range(NJ))], dtype=np.int64),
        "hands_components": rng.normal(size=(45, 45)),
        "hands_mean": rng.normal(scale=0.1, size=45),
    }


def mano_dict(libs: FakeLibs, exp: dict[str, np.ndarray], select_posedirs: bool = False) -> dict[str, Any]:
    """The official layout: Ch shapedirs, sparse J_regressor, uint32 faces/kintree, extra keys."""
    posedirs: Any = exp["posedirs"]
    if select_posedirs:  # a chumpy Select over a flat Ch, in reverse order
        flat = exp["posedirs"].ravel()[::-1].copy()
        posedirs = libs.Select(libs.Ch(flat), np.arange(flat.size)[::-1], (NV, 3, 135))
    rng = np.random.default_rng(99)
    return {
        "hands_components": exp["hands_components"],
        "f": exp["f"].astype(np.uint32),
        "J_regressor": libs.Sparse(exp["J_regressor"]),
        "kintree_table": np.array([KINTREE_PARENTS, list(range(NJ))], dtype=np.uint32),
        "J": rng.normal(size=(NJ, 3)),
        "bs_style": "lbs",
        "hands_coeffs": rng.normal(size=(12, 45)),
        "weights": exp["weights"],
        "posedirs": posedirs,
        "v_template": exp["v_template"],
        "shapedirs": libs.Ch(exp["shapedirs"]),
        "hands_mean": exp["hands_mean"],
        "bs_type": "lrotmin",
    }


def write_pkl(
    path: Path,
    edit: Callable[[FakeLibs, dict[str, Any]], None] | None = None,
    style: str = "proto2",
    sparse: tuple[str, str] = ("scipy.sparse.csc", "csc_matrix"),
    select_posedirs: bool = False,
) -> dict[str, np.ndarray]:
    exp = expected_arrays()
    with fake_libs(*sparse) as libs:
        d = mano_dict(libs, exp, select_posedirs)
        if edit is not None:
            edit(libs, d)
        dump(d, path, style)
    for name in BLOCKED:  # the fake modules are gone again
        assert sys.modules.get(name) is None
    return exp


def assert_model(got: dict[str, np.ndarray], exp: dict[str, np.ndarray]) -> None:
    assert list(got) == list(mano.MANO_KEYS)
    dtypes = {"f": np.int32, "kintree_table": np.int64}
    for key, want in exp.items():
        assert got[key].dtype == dtypes.get(key, np.float64), key
        assert got[key].shape == want.shape, key
        np.testing.assert_array_equal(got[key], want, err_msg=key)


# ---------------------------------------------------------------------------------------------
# Tests


@pytest.mark.parametrize("style", ["proto2", "py2", "proto0"])
def test_round_trip(tmp_path: Path, style: str) -> None:
    src = tmp_path / "MANO_RIGHT.pkl"
    exp = write_pkl(src, style=style)
    got = mano.load_mano_pkl(src)
    assert_model(got, exp)
    assert got["kintree_table"][0, 0] == -1  # uint32(-1) root parent normalised
    assert np.count_nonzero(got["J_regressor"]) == NJ * 20
    np.testing.assert_allclose(got["J_regressor"].sum(axis=1), 1.0)


@pytest.mark.parametrize(
    "sparse",
    [
        ("scipy.sparse.csc", "csc_matrix"),
        ("scipy.sparse._csc", "csc_matrix"),
        ("scipy.sparse.csr", "csr_matrix"),
        ("scipy.sparse._csr", "csr_matrix"),
    ],
)
def test_sparse_module_paths(tmp_path: Path, sparse: tuple[str, str]) -> None:
    src = tmp_path / "m.pkl"
    exp = write_pkl(src, sparse=sparse)
    got = mano.load_mano_pkl(src)
    np.testing.assert_array_equal(got["J_regressor"], exp["J_regressor"])


def test_chumpy_select(tmp_path: Path) -> None:
    src = tmp_path / "m.pkl"
    exp = write_pkl(src, select_posedirs=True)
    assert_model(mano.load_mano_pkl(src), exp)


def test_convert_writes_npz_atomically(tmp_path: Path) -> None:
    src = tmp_path / "MANO_RIGHT.pkl"
    exp = write_pkl(src)
    dst = tmp_path / "out" / "MANO_RIGHT.npz"
    assert mano.convert_mano(src, dst) == dst
    assert sorted(p.name for p in dst.parent.iterdir()) == ["MANO_RIGHT.npz"]  # no temp file left
    with np.load(dst, allow_pickle=False) as z:  # plain arrays, no pickle needed
        assert sorted(z.files) == sorted(mano.MANO_KEYS)
    assert_model(mano.load_mano_pkl(dst), exp)
    # Converting the npz again (npz input) gives the same arrays.
    again = tmp_path / "again.bin"  # not named .npz: recognised by content, written verbatim
    mano.convert_mano(dst, again)
    assert_model(mano.load_mano_pkl(again), exp)


def test_convert_failure_leaves_nothing(tmp_path: Path) -> None:
    src = tmp_path / "bad.pkl"
    write_pkl(src, edit=lambda libs, d: d.pop("weights"))
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="weights"):
        mano.convert_mano(src, out / "m.npz")
    assert not out.exists() or list(out.iterdir()) == []


FORBIDDEN = [
    ("os", "system"),
    ("posix", "system"),
    ("builtins", "eval"),
    ("__builtin__", "getattr"),
    ("subprocess", "Popen"),
    ("numpy", "load"),
    ("numpy.testing", "assert_equal"),
    ("scipy.sparse", "load_npz"),
    ("copyreg", "_reconstructor_evil"),
]


@pytest.mark.parametrize(("module", "name"), FORBIDDEN)
def test_forbidden_global_not_executed(tmp_path: Path, module: str, name: str) -> None:
    marker = tmp_path / "pwned"
    # Protocol 0 by hand: GLOBAL module.name, called with one string argument (REDUCE).
    payload = f"c{module}\n{name}\n(Vtouch {marker}\ntR.".encode()
    src = tmp_path / "evil.pkl"
    src.write_bytes(payload)
    with pytest.raises(pickle.UnpicklingError, match=rf"{module}\.{name}"):
        mano.load_mano_pkl(src)
    assert not marker.exists()


def test_forbidden_global_inside_model(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self) -> tuple[Any, ...]:
            return (os.system, (f"touch {marker}",))

    src = tmp_path / "evil.pkl"
    write_pkl(src, edit=lambda libs, d: d.__setitem__("bs_style", Evil()))
    with pytest.raises(pickle.UnpicklingError, match=r"forbidden global '(os|posix|nt)\.system'") as err:
        mano.load_mano_pkl(src)
    assert str(src) in str(err.value)
    assert not marker.exists()
    # The CLI refuses it as well (exit status 1, nothing written).
    proc = run_cli(tmp_path, str(src), str(tmp_path / "o.npz"))
    assert proc.returncode == 1 and "system" in proc.stderr
    assert not (tmp_path / "o.npz").exists() and not marker.exists()


def test_restricted_helpers_refuse() -> None:
    with pytest.raises(pickle.UnpicklingError):
        mano._safe_bytes(10**12)  # no allocation by count
    with pytest.raises(pickle.UnpicklingError):
        mano._safe_reconstruct(np.memmap, (0,), b"b")
    with pytest.raises(pickle.UnpicklingError):
        mano._safe_reconstructor(dict, dict, {})
    with pytest.raises(pickle.UnpicklingError):
        mano._safe_codecs_encode("x", "rot13")


def test_wrong_shape_names_key(tmp_path: Path) -> None:
    src = tmp_path / "m.pkl"
    bad = np.zeros((NV, 3, 9))
    write_pkl(src, edit=lambda libs, d: d.__setitem__("shapedirs", libs.Ch(bad)))
    with pytest.raises(ValueError, match=r"'shapedirs' has shape \(778, 3, 9\), expected \(778, 3, 10\)") as err:
        mano.load_mano_pkl(src)
    assert str(src) in str(err.value)


@pytest.mark.parametrize("key", mano.MANO_KEYS)
def test_missing_key_names_key(tmp_path: Path, key: str) -> None:
    src = tmp_path / "m.pkl"
    write_pkl(src, edit=lambda libs, d: d.pop(key))
    with pytest.raises(ValueError, match=rf"{src.name}.*missing key '{key}'"):
        mano.load_mano_pkl(src)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_names_key(tmp_path: Path, bad: float) -> None:
    def edit(libs: FakeLibs, d: dict[str, Any]) -> None:
        w = d["weights"].copy()
        w[5, 3] = bad
        d["weights"] = w

    src = tmp_path / "m.pkl"
    write_pkl(src, edit=edit)
    with pytest.raises(ValueError, match=r"'weights' contains NaN or inf"):
        mano.load_mano_pkl(src)


def test_bad_indices_name_key(tmp_path: Path) -> None:
    def bad_faces(libs: FakeLibs, d: dict[str, Any]) -> None:
        d["f"][0, 0] = NV

    def bad_kintree(libs: FakeLibs, d: dict[str, Any]) -> None:
        d["kintree_table"][0, 3] = NJ

    for edit, key in ((bad_faces, "'f'"), (bad_kintree, "'kintree_table'")):
        src = tmp_path / "m.pkl"
        write_pkl(src, edit=edit)
        with pytest.raises(ValueError, match=key):
            mano.load_mano_pkl(src)


def test_npz_validated_too(tmp_path: Path) -> None:
    arrays = expected_arrays()
    arrays["hands_mean"] = np.zeros(44)
    p = tmp_path / "m.npz"
    np.savez(p, **arrays)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"m\.npz: key 'hands_mean' has shape \(44,\)"):
        mano.load_mano_pkl(p)
    del arrays["hands_mean"]
    np.savez(p, **arrays)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="missing key 'hands_mean'"):
        mano.load_mano_pkl(p)


def test_not_a_pickle(tmp_path: Path) -> None:
    p = tmp_path / "junk.pkl"
    p.write_bytes(b"\x80\x02}q\x00(")  # truncated
    with pytest.raises(ValueError, match="junk.pkl"):
        mano.load_mano_pkl(p)
    p.write_bytes(pickle.dumps([1, 2, 3], protocol=2))
    with pytest.raises(ValueError, match="expected a pickled dict"):
        mano.load_mano_pkl(p)


def run_cli(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hoiprior.mano", *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_cli(tmp_path: Path) -> None:
    src = tmp_path / "MANO_RIGHT.pkl"
    exp = write_pkl(src, style="py2")
    dst = tmp_path / "MANO_RIGHT.npz"
    proc = run_cli(tmp_path, str(src), str(dst))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"wrote {dst}"
    assert_model(mano.load_mano_pkl(dst), exp)

    for args in ((), (str(src),), (str(src), str(dst), "extra")):
        proc = run_cli(tmp_path, *args)
        assert proc.returncode == 2
        assert proc.stderr.startswith("usage: python -m hoiprior.mano")

    proc = run_cli(tmp_path, str(tmp_path / "nope.pkl"), str(dst))
    assert proc.returncode == 1 and "nope.pkl" in proc.stderr
