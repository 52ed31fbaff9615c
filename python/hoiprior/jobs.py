"""Run a job (a TOML job file, see ``jobs/*.toml``) from Python.

``run_job(job)`` is ``hoi run JOB --json``: the stale (episode, stage) tasks run, bad episodes
are quarantined, the prior dataset is published, and the run summary comes back as a dict with
the keys ``run_id``, ``tasks_run``, ``tasks_skipped``, ``tasks_failed``, ``episodes_ok``,
``episodes_failed``, ``quarantined``, ``stages`` and more.
"""

from __future__ import annotations

import json
import os
from typing import Any

from . import _native


def run_job(
    job: str | os.PathLike[str],
    *,
    executor: str = "local",
    address: str | None = None,
    workers: int = 0,
    failed: bool = False,
) -> dict[str, Any]:
    """Run ``job`` on the ``local`` executor (threads of this process, the GIL released) or on
    ``ray`` (see :mod:`hoiprior.ray_executor`; ``address`` names a running cluster).
    ``failed=True`` is ``hoi retry --failed``."""
    if executor == "local":
        return dict(json.loads(_native.run_job(os.fspath(job), failed=failed, workers=workers)))
    if executor == "ray":
        from .ray_executor import run

        return run(job, address=address, workers=workers, failed=failed)
    raise _native.InvalidInputError(f"executor {executor!r}: expected 'local' or 'ray'")


def qa(
    dataset: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    against: str | os.PathLike[str] | None = None,
    fail_on: list[str] | tuple[str, ...] = (),
    model: str = "open",
    **config: Any,
) -> dict[str, Any]:
    """``hoi qa DATASET --out OUT``: write the QA report folder (``index.html``, ``report.json``,
    episode pages, images) and return ``report.json`` as a dict. ``config`` takes the report's
    settings (``thresholds={"penetration_depth_cm": [">", 0.5]}``, ``views``, ``image_size``,
    ``metrics``, ``sim``, ``strict_sim``, ``strict_sample``, ``strict_seed``, ``quality``);
    ``fail_on`` gates (e.g. ``"held<0.9"``) are evaluated into ``report["gates"]``. Each grasp
    carries ``epsilon``, ``sim`` (GraspTTA protocol), ``sim_strict`` (strict protocol, or
    ``None`` outside the seeded sample) and ``does_not_hold``; ``report["summary"]`` the
    ``held_fraction`` and ``strict_held_fraction``."""
    return dict(
        json.loads(
            _native.qa(
                os.fspath(dataset),
                os.fspath(out),
                json.dumps(config),
                None if against is None else os.fspath(against),
                list(fail_on),
                model,
            )
        )
    )
