"""The prior dataset from Python: build it (``export``) and read it (``PriorDataset``).

A prior dataset is a folder: ``task/N.hdf5`` per episode (EgoDex-style layout plus the FlowHOI
fields of each grasp), ``manifest.jsonl`` (one row per episode: id, task, instruction, frames,
quality figures, split) and ``meta/info.json`` (schema version, hand model, window, basis, the
field table). Reading goes through the Rust reader (no h5py needed); ``torch`` is never
imported: samples are dicts of numpy arrays, and ``torch.utils.data.DataLoader`` accepts the
dataset as it is (map-style: ``__len__`` and ``__getitem__``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import _native


def export(
    path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    object: str | os.PathLike[str] = "episode",
    model: str = "open",
    window: int | None = None,
    **sections: dict[str, Any],
) -> dict[str, Any]:
    """Build the prior of one episode and add it to the dataset at ``out_dir`` (transitions,
    align, propagate, export). ``object`` is ``"episode"`` (the episode's own meshes and poses)
    or a ``hoi lift`` folder. ``sections``: optional stage configs by name (``align={...}``,
    ``propagate={...}``, ``export={...}``, ``transitions={...}``); an unknown name or field raises
    :class:`hoiprior.InvalidInputError`. Returns ``{"file", "row", "propagate", "warnings"}``.
    """
    config = dict(sections)
    if window is not None:
        config.setdefault("export", {})["window_frames"] = int(window)
    text = _native.export_episode(os.fspath(path), os.fspath(out_dir), os.fspath(object), model, json.dumps(config))
    result: dict[str, Any] = json.loads(text)
    return result


class PriorDataset:
    """Map-style dataset over a prior folder: one sample per (episode, grasping hand).

    ``part``: ``"grasp"`` (the grasp window, ``meta/info.json`` ``window`` frames ending at the
    transition; padded frames have ``valid == 0``) or ``"full"`` (the whole sequence; lengths
    differ between samples). ``fields``: names from ``meta/info.json`` ``fields`` to read (all
    when ``None``). ``split``: ``"train"``, ``"val"``, ``"test"`` or ``None`` for all.
    ``with_object``: also return the object's ``bps``, ``vertices``, ``faces``.

    A sample is ``{"id", "hand", "object_uid", "instruction", "transition_frame",
    "window_start", <field>: np.ndarray, ..., "object": {...}}``.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str | None = None,
        part: str = "grasp",
        fields: Sequence[str] | None = None,
        with_object: bool = True,
    ) -> None:
        self.root = Path(root)
        if part not in ("grasp", "full"):
            raise ValueError(f"part {part!r}: expected 'grasp' or 'full'")
        if split not in (None, "train", "val", "test"):
            raise ValueError(f"split {split!r}: expected 'train', 'val', 'test' or None")
        info_path = self.root / "meta" / "info.json"
        try:
            self.info: dict[str, Any] = json.loads(info_path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"{info_path}: not a prior dataset (no meta/info.json)") from None
        if str(self.info.get("schema_version", "")).split(".")[0] != _native.SCHEMA_VERSION.split(".")[0]:
            raise _native.CorruptFileError(
                f"{info_path}: dataset schema {self.info.get('schema_version')}, this hoiprior reads {_native.SCHEMA_VERSION.split('.')[0]}.x"
            )
        known = {f["name"] for f in self.info["fields"]}
        if fields is not None:
            unknown = [f for f in fields if f not in known]
            if unknown:
                raise ValueError(f"unknown fields {unknown}; the dataset has {sorted(known)}")
        self.part = part
        self.fields = None if fields is None else list(fields)
        self.with_object = with_object
        self.rows: list[dict[str, Any]] = []
        manifest = self.root / "manifest.jsonl"
        for line in manifest.read_text().splitlines():
            if line.strip():
                self.rows.append(json.loads(line))
        self.samples: list[tuple[dict[str, Any], str]] = [
            (row, g["hand"]) for row in self.rows if split is None or row["split"] == split for g in row["grasps"]
        ]

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample {i} of {len(self)}")
        row, hand = self.samples[i]
        d = _native.read_prior_grasp(os.fspath(self.root / row["file"]), hand, self.part, self.fields)
        sample: dict[str, Any] = {k: d[k] for k in ("id", "hand", "object_uid", "instruction", "transition_frame", "window_start")}
        sample.update(d["fields"])
        if self.with_object:
            sample["object"] = d["object"]
        sample["split"] = row["split"]
        return sample

    @property
    def bps_basis(self) -> np.ndarray:
        """The dataset's basis points (B×3, metres), shared by every file."""
        return np.asarray(json.loads((self.root / self.info["bps"]["file"]).read_text()), dtype=np.float32)
