# Type stubs of the Rust extension module (python/src/lib.rs); checked by mypy.stubtest in CI.
import os
from collections.abc import Sequence
from typing import Any, final

from typing_extensions import Self

import numpy as np
import numpy.typing as npt

__all__ = ["CorruptFileError", "HoipriorError", "InvalidInputError", "JobDriver", "NeedsInputError", "POSE_NOISE_RAD", "SCHEMA_VERSION", "UnknownSourceError", "__version__", "align", "channel_schemas", "convert", "detect_transitions", "eval_align", "eval_lift", "eval_propagate", "eval_transitions", "execute_unit", "export_episode", "fit_hand", "hand_forward", "hand_model_info", "hand_object_metrics", "inspect_json", "lift", "load_episode_arrays", "qa", "read_prior_grasp", "run_job", "sample", "signed_distance", "sim_collision_pieces", "sim_protocol", "simulate_grasp", "synth_truth_grasp", "train", "validate", "write_egodex_fixture", "write_grab_fixture", "write_rendered_synth_fixture", "write_synth_fixture"]

POSE_NOISE_RAD: float
SCHEMA_VERSION: str
__version__: str

class HoipriorError(Exception): ...
class InvalidInputError(HoipriorError): ...
class CorruptFileError(HoipriorError): ...
class UnknownSourceError(HoipriorError): ...
class NeedsInputError(HoipriorError): ...

def load_episode_arrays(path: str | os.PathLike[str]) -> dict[str, Any]: ...
def inspect_json(path: str | os.PathLike[str]) -> str: ...
def convert(path: str | os.PathLike[str], out: str | os.PathLike[str]) -> None: ...
def channel_schemas() -> dict[str, str]: ...
def write_egodex_fixture(
    path: str | os.PathLike[str], frames: int = 90, confidences: bool = True, millimetres: bool = False
) -> None: ...
def write_grab_fixture(path: str | os.PathLike[str], frames: int = 240) -> None: ...
def hand_model_info(model: str = "open", side: str = "right") -> dict[str, Any]: ...
def hand_forward(
    global_rotation: Sequence[float],
    translation: Sequence[float],
    articulation: Sequence[float],
    model: str = "open",
    side: str = "right",
) -> dict[str, Any]: ...
def fit_hand(
    keypoints: npt.NDArray[np.float64],
    confidence: npt.NDArray[np.float64] | None = None,
    model: str = "open",
    side: str = "right",
    fps: float = 30.0,
    sequence: bool = True,
) -> dict[str, Any]: ...
def detect_transitions(
    episode_id: str,
    timestamps_ns: npt.NDArray[np.int64],
    fps: float,
    left_keypoints: npt.NDArray[np.float64],
    left_confidence: npt.NDArray[np.float64],
    right_keypoints: npt.NDArray[np.float64],
    right_confidence: npt.NDArray[np.float64],
    config_json: str = "{}",
) -> str: ...
def write_synth_fixture(path: str | os.PathLike[str], seed: int = 0, index: int = 0, fps: float = 30.0) -> str: ...
def write_rendered_synth_fixture(
    path: str | os.PathLike[str], seed: int = 0, index: int = 0, width: int = 240, height: int = 180
) -> str: ...
def lift(
    path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config_json: str = "{}",
    transitions: list[tuple[str, int]] | None = None,
) -> str: ...
def align(
    path: str,
    object: str,
    model: str = "open",
    config_json: str = "{}",
    out_dir: str | None = None,
    pose: str | None = None,
    frame: int | None = None,
    hand: str = "right",
) -> str: ...
def signed_distance(
    points: npt.NDArray[np.float64], object_vertices: npt.NDArray[np.float64], object_faces: npt.NDArray[np.int64]
) -> npt.NDArray[np.float64]: ...
def hand_object_metrics(
    hand_vertices: npt.NDArray[np.float64],
    hand_faces: npt.NDArray[np.int64],
    object_vertices: npt.NDArray[np.float64],
    object_faces: npt.NDArray[np.int64],
    fingerpads: dict[str, list[int]] | None = None,
    contact_threshold_m: float = 0.005,
    voxel_pitch_m: float = 0.005,
) -> str: ...
def export_episode(
    path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    object: str = "episode",
    model: str = "open",
    config_json: str = "{}",
) -> str: ...
def read_prior_grasp(
    path: str | os.PathLike[str], hand: str = "right", part: str = "grasp", fields: list[str] | None = None
) -> dict[str, Any]: ...
def execute_unit(spec_json: str, unit_json: str) -> str: ...
def run_job(job: str | os.PathLike[str], failed: bool = False, workers: int = 0) -> str: ...

@final
class JobDriver:
    def __new__(
        cls, job: str | os.PathLike[str], failed: bool = False, executor: str = "ray", workers: int = 0, progress: bool = False
    ) -> Self: ...
    @property
    def spec_json(self) -> str: ...
    def pending(self) -> list[str]: ...
    def record(self, result_json: str) -> None: ...
    def finish(self) -> str: ...
def qa(
    dataset: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config_json: str = "{}",
    against: str | os.PathLike[str] | None = None,
    fail_on: list[str] = ...,
    model: str = "open",
) -> str: ...
def train(config: str | os.PathLike[str]) -> str: ...
def validate(checkpoint: str | os.PathLike[str], data: str | os.PathLike[str], options_json: str = "{}") -> str: ...
def sample(
    checkpoint: str | os.PathLike[str],
    object: str | os.PathLike[str],
    text: str,
    model: str = "flow",
    samples: int = 4,
    seed: int = 0,
    intent: str | None = None,
    out: str | os.PathLike[str] | None = None,
) -> dict[str, Any]: ...
def eval_transitions(dir: str | os.PathLike[str], mode: str = "both", tolerance: int = 5) -> str: ...
def eval_lift(dir: str | os.PathLike[str], config_json: str = "{}") -> str: ...
def eval_align(
    dir: str | os.PathLike[str],
    config_json: str = "{}",
    max_offset_mm: float = 30.0,
    seed: int = 0,
    pose_noise_rad: float | None = None,
    true_hand: bool = False,
) -> str: ...
def eval_propagate(dir: str | os.PathLike[str], config_json: str = "{}", model: str = "open") -> str: ...
def simulate_grasp(
    hand_vertices: npt.NDArray[np.float64],
    hand_faces: npt.NDArray[np.int64],
    object_vertices: npt.NDArray[np.float64],
    object_faces: npt.NDArray[np.int64],
    world_from_object: npt.NDArray[np.float64],
    parts: npt.NDArray[np.int64] | None = None,
    protocol: str = "grasptta",
    config_json: str = "{}",
    model: str = "open",
    side: str = "right",
) -> str: ...
def sim_collision_pieces(
    hand_vertices: npt.NDArray[np.float64],
    hand_faces: npt.NDArray[np.int64],
    object_vertices: npt.NDArray[np.float64],
    object_faces: npt.NDArray[np.int64],
    parts: npt.NDArray[np.int64] | None = None,
    max_convex_hulls: int = 16,
    mass_kg: float = 1.0,
    model: str = "open",
    side: str = "right",
) -> dict[str, Any]: ...
def sim_protocol(name: str) -> str: ...
def synth_truth_grasp(seed: int = 0, index: int = 0) -> dict[str, Any]: ...
