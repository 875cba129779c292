"""Resumable runs: the state of an unfinished ``icarl train`` run.

A checkpoint is the learner after the last finished trial, every finished
trial's outcome and length, and the state of the initial-conditions generator
before the next draw, so a resumed run goes on exactly as if it had never
stopped (same outcomes, bit for bit, on a deterministic rig).

Files in the run directory: ``checkpoint.json`` (progress, written last) and
two learner slots ``checkpoint-learner-0.npz`` / ``-1.npz`` used in turn. The
JSON names the slot it belongs to with its SHA-256, so a crash between the two
writes leaves the previous, consistent checkpoint in place.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from icarl.io import write_json
from icarl.learner import Learner
from icarl.robot import Outcome

PROGRESS = "checkpoint.json"
SLOTS = ("checkpoint-learner-0.npz", "checkpoint-learner-1.npz")


@dataclass
class Progress:
    """What a run has finished so far."""

    outcomes: list[Outcome] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    rng_state: dict[str, Any] | None = None
    elapsed_s: float = 0.0
    resumes: int = 0


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save(run_dir: Path, identity: dict[str, Any], learner: Learner, progress: Progress) -> None:
    """Write a checkpoint of ``learner`` (between trials) and ``progress``."""
    slot = SLOTS[len(progress.outcomes) % 2]
    learner.save(run_dir / slot)
    write_json(run_dir / PROGRESS, {
        "identity": identity,
        "learner_file": slot,
        "learner_sha256": _sha256(run_dir / slot),
        "trials_done": len(progress.outcomes),
        "outcomes": [o.name.lower() for o in progress.outcomes],
        "lengths": progress.lengths,
        "rng_state": progress.rng_state,
        "elapsed_s": progress.elapsed_s,
        "resumes": progress.resumes,
    })


def load(run_dir: Path, identity: dict[str, Any]) -> tuple[Learner, Progress] | None:
    """The checkpoint in ``run_dir``, or ``None`` if there is none. Raises
    ``ValueError`` naming the problem if it is damaged or of another run."""
    path = run_dir / PROGRESS
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        slot = run_dir / data["learner_file"]
        if data["identity"] != identity:
            diff = sorted(k for k in set(identity) | set(data["identity"])
                          if identity.get(k) != data["identity"].get(k))
            raise ValueError(f"{path} belongs to another run (differs in {', '.join(diff)}); "
                             "rerun with the same options, or choose another --out")
        if data["learner_file"] not in SLOTS or _sha256(slot) != data["learner_sha256"]:
            raise ValueError(f"{path} does not match its learner file {slot.name}")
        learner = Learner.load(slot)
        outcomes = [Outcome[name.upper()] for name in data["outcomes"]]
        progress = Progress(outcomes, [int(n) for n in data["lengths"]], data["rng_state"],
                            float(data["elapsed_s"]), int(data["resumes"]))
    except (OSError, KeyError, TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"damaged checkpoint in {run_dir}: {err}") from None
    if len(progress.outcomes) != len(progress.lengths) or progress.rng_state is None:
        raise ValueError(f"damaged checkpoint in {run_dir}: inconsistent progress")
    return learner, progress


def remove(run_dir: Path) -> None:
    """Drop the checkpoint once the run's summary is written."""
    for name in (PROGRESS, *SLOTS):
        (run_dir / name).unlink(missing_ok=True)
