"""Grasp generators trained on the prior (stage ``generators``): thin wrappers over the Rust
stage (``hoi train``, ``hoi validate``, ``hoi sample``)."""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from . import _native


def train(config: str | os.PathLike[str]) -> dict[str, Any]:
    """``hoi train CONFIG.toml``: train (or resume) the config's models; returns the summary
    (checkpoint folder, dataset hash, per model steps, parameters, loss curve, seconds)."""
    return dict(json.loads(_native.train(os.fspath(config))))


def validate(
    checkpoint: str | os.PathLike[str],
    data: str | os.PathLike[str],
    *,
    split: str = "test",
    max_conditions: int = 48,
    samples_per_condition: int = 4,
    seed: int = 0,
    models: list[str] | tuple[str, ...] = (),
    ddim_steps: int = 0,
    strict_samples: int = 64,
) -> dict[str, Any]:
    """``hoi validate CHECKPOINT --data DATA --split SPLIT --json`` as a dict: per model
    penetration depth (cm), intersection volume (cm³), contact ratio and rate, simulation
    displacement (cm) and success rate, diversity (cm), intent accuracy, seconds per sample;
    the split's own grasps as ``reference``; the SNS ablation. ``ddim_steps`` > 0 adds a model
    ``ddim``: the DDPM baseline's network sampled with that many deterministic DDIM steps.
    ``models`` (empty: every model of the checkpoint) names ``flow``, ``ddpm``, ``ddim`` (with
    ``ddim_steps``) or ``sns``; one the checkpoint lacks raises ``InvalidInputError``.
    ``strict_samples`` samples per model (seeded, the same for every model) also run the strict
    simulation protocol (``strict_success_rate``, ``strict_displacement_cm``; 0: none)."""
    opts = {
        "split": split,
        "max_conditions": max_conditions,
        "samples_per_condition": samples_per_condition,
        "seed": seed,
        "models": list(models),
        "ddim_steps": ddim_steps,
        "strict_samples": strict_samples,
    }
    return dict(json.loads(_native.validate(os.fspath(checkpoint), os.fspath(data), json.dumps(opts))))


def sample(
    checkpoint: str | os.PathLike[str],
    object: str | os.PathLike[str],
    text: str,
    *,
    model: str = "flow",
    samples: int = 4,
    seed: int = 0,
    intent: str | None = None,
    out: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Generated grasps of the mesh ``object`` (object frame, metres) for ``text``: numpy
    arrays per sample and frame (``keypoints`` S×F×21×3, ``global_orient`` S×F×3,
    ``translation`` S×F×3, ``articulation`` S×F×45; flow/ddpm give the grasp-phase window,
    sns one frame), plus ``model`` and ``intent``. ``out``: also write an MCAP recording."""
    d: dict[str, Any] = dict(
        _native.sample(
            os.fspath(checkpoint),
            os.fspath(object),
            text,
            model,
            samples,
            seed,
            intent,
            None if out is None else os.fspath(out),
        )
    )
    for k in ("keypoints", "global_orient", "translation", "articulation"):
        d[k] = np.asarray(d[k])
    return d
