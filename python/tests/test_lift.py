"""The ``lift`` stage from Python, with a built-in and a Python mask provider."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hoiprior
from hoiprior import _native


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("lift") / "can.mcap"
    truth = json.loads(_native.write_rendered_synth_fixture(path, seed=7, index=4))
    return path, truth


def test_lift_writes_meshes_and_a_summary(rendered: tuple[Path, dict], tmp_path: Path) -> None:
    path, truth = rendered
    frame = truth["transitions"]["right"][0]
    summary = hoiprior.lift(path, tmp_path, transitions=[("right", frame)], mesh="tsdf")
    (obj,) = summary["objects"]
    assert obj["method"] == "tsdf_revolve"
    assert obj["quality"]["watertight"]
    assert (tmp_path / obj["mesh"]).read_text().startswith("ply")
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    t = np.array(obj["T_world_from_object"]["translation"])
    true_t = np.array(truth["object_poses"][truth["target"]][frame]["translation"])
    assert np.linalg.norm(t[:2] - true_t[:2]) < 0.01


def test_detected_transitions_and_catalog_registration(rendered: tuple[Path, dict], tmp_path: Path) -> None:
    path, truth = rendered
    summary = hoiprior.lift(path, tmp_path)
    assert [o["hand"] for o in summary["objects"]] == ["right"]
    assert summary["objects"][0]["method"] == "catalog"
    assert summary["objects"][0]["uid"] == truth["target"]


def test_a_python_mask_provider_runs_in_a_worker(rendered: tuple[Path, dict], tmp_path: Path) -> None:
    path, truth = rendered
    frame = truth["transitions"]["right"][0]
    summary = hoiprior.lift(
        path, tmp_path, transitions=[("right", frame)], mesh="tsdf", mask="python:hoiprior.providers.examples:height_mask"
    )
    q = summary["objects"][0]["quality"]
    assert q["object_points"] > 1000 and q["watertight"]


def test_bad_config_and_bad_provider_raise_clear_errors(rendered: tuple[Path, dict], tmp_path: Path) -> None:
    path, _ = rendered
    with pytest.raises(hoiprior.InvalidInputError, match="voxels"):
        hoiprior.lift(path, tmp_path, voxels=3)
    with pytest.raises(hoiprior.InvalidInputError, match="no_such_module"):
        hoiprior.lift(path, tmp_path, mask="python:no_such_module:f")
