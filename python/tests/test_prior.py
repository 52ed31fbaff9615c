"""The prior dataset from Python: export a generated episode, read it with PriorDataset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hoiprior
from hoiprior import _native


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("prior")
    src = d / "synth-2-0000.mcap"
    _native.write_synth_fixture(src, seed=2, index=0)
    r = hoiprior.export(src, d / "prior")
    assert Path(r["file"]).exists()
    assert r["row"]["grasps"][0]["hand"] == "right"
    return d / "prior"


def test_dataset_samples_have_the_window_and_the_object(dataset: Path) -> None:
    ds = hoiprior.PriorDataset(dataset)
    assert len(ds) == 1
    s = ds[0]
    w = ds.info["window"]
    assert s["root_translation"].shape == (w, 3) and s["root_translation"].dtype == np.float32
    assert s["global_orient_6d"].shape == (w, 6)
    assert s["joint_sdf_vectors"].shape == (w, 21, 3)
    assert s["pose"].shape == (w, ds.info["hand"]["articulation"])
    assert s["fingerpad_contact"].shape == (w, len(ds.info["hand"]["fingerpads"]))
    # The window ends at the transition: its last frame is the transition frame.
    assert s["phase"][-1] == 2 and s["valid"].all()
    assert s["object"]["bps"].shape == (ds.info["bps"]["points"],)
    assert np.array_equal(s["object"]["bps_basis"], ds.bps_basis)
    assert isinstance(s["instruction"], str) and s["split"] in ("train", "val", "test")


def test_fields_and_full_part_are_selectable(dataset: Path) -> None:
    ds = hoiprior.PriorDataset(dataset, part="full", fields=["keypoints", "object_translation"], with_object=False)
    s = ds[0]
    assert set(s) >= {"keypoints", "object_translation"} and "pose" not in s and "object" not in s
    row = json.loads((dataset / "manifest.jsonl").read_text().splitlines()[0])
    assert s["keypoints"].shape == (row["frames"], 21, 3)
    with pytest.raises(ValueError, match="unknown fields"):
        hoiprior.PriorDataset(dataset, fields=["nope"])
    other = {"train": "val", "val": "test", "test": "train"}[row["split"]]
    assert len(hoiprior.PriorDataset(dataset, split=other)) == 0


def test_bad_files_raise_clear_errors(dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="meta/info.json"):
        hoiprior.PriorDataset(tmp_path)
    f = next(dataset.rglob("*.hdf5"))
    cut = tmp_path / "cut.hdf5"
    cut.write_bytes(f.read_bytes()[:1000])
    with pytest.raises(hoiprior.CorruptFileError, match="cut.hdf5"):
        _native.read_prior_grasp(cut)
    with pytest.raises(hoiprior.InvalidInputError, match="unknown section"):
        hoiprior.export(f, tmp_path / "x", nope={})
