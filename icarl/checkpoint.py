"""Resumable runs: the state of an unfinished ``icarl train`` run.

A checkpoint is the learner after the last finished trial, every finished
trial's outcome and length, the state of the initial-conditions generator
before the next draw, and that of the rig's own generator (the MuJoCo rig's
sensor noise), so a resumed run goes on exactly as if it had never stopped
(same outcomes, bit for bit, on a deterministic rig).

Files in the run directory: ``checkpoint.json`` (progress, written last) and
two learner slots ``checkpoint-learner-0.npz`` / ``-1.npz`` used in turn. The
JSON names the slot it belongs to with its SHA-256, so a crash between the two
writes leaves the previous, consistent checkpoint in place. The slot also
holds the outcome codes and lengths of the finished trials, as arrays: as
JSON lists they made a save take 0.19 s at 100,000 trials and 1.8 s at a
million, against 0.25 s for the 50 trials between saves (a checkpoint of an
earlier icarl holds them in its JSON, and is read as it is).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from icarl.config import MAX_STEPS, config_difference
from icarl.errors import UserError
from icarl.io import is_count, read_json_object, read_npz, unreadable, write_json
from icarl.learner import Learner
from icarl.rigs import rig_difference
from icarl.robot import Outcome

PROGRESS = "checkpoint.json"
SLOTS = ("checkpoint-learner-0.npz", "checkpoint-learner-1.npz")


@dataclass
class Progress:
    """What a run has finished so far."""

    outcomes: list[Outcome] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    rng_state: dict[str, Any] | None = None
    rig_rng_state: dict[str, Any] | None = None
    """The rig's own generator (the MuJoCo rig's sensor noise); ``None`` for
    a rig without one."""
    elapsed_s: float = 0.0
    resumes: int = 0


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save(run_dir: Path, identity: dict[str, Any], learner: Learner, progress: Progress) -> None:
    """Write a checkpoint of ``learner`` (between trials) and ``progress``."""
    slot = _free_slot(run_dir)
    n = len(progress.outcomes)
    learner.save(run_dir / slot, outcomes=np.fromiter(progress.outcomes, np.uint8, n),
                 lengths=np.fromiter(progress.lengths, np.int64, len(progress.lengths)))
    write_json(run_dir / PROGRESS, {
        "identity": identity,
        "learner_file": slot,
        "learner_sha256": _sha256(run_dir / slot),
        "trials_done": n,
        "rng_state": progress.rng_state,
        "rig_rng_state": progress.rig_rng_state,
        "elapsed_s": progress.elapsed_s,
        "resumes": progress.resumes,
    })


def _free_slot(run_dir: Path) -> str:
    """The learner slot that the checkpoint on disk does not use (by trial
    count, every checkpoint 50 trials apart would fall in the same one)."""
    try:
        current = read_json_object(run_dir / PROGRESS).get("learner_file")
    except (OSError, ValueError, UserError):  # none yet, damaged or unreadable: no slot to keep
        current = None
    return SLOTS[1] if current == SLOTS[0] else SLOTS[0]


IDENTITY_NAMES = {"rig": "rig kind", "numerics": "numerics version", "model_sha256": "model file",
                  "noise_seed": "seeding of the sensor noise"}
"""How the keys of a run's identity (``icarl.train.run_identity``) are named in messages."""


def unrecorded(theirs: dict[str, Any], identity: dict[str, Any]) -> list[str]:
    """The names (:data:`IDENTITY_NAMES`) of the keys of ``identity`` that
    ``theirs``, the identity a file holds, lacks, where it agrees on all it
    has: the same run, made by an earlier icarl that did not record those.
    Empty otherwise."""
    missing = [k for k in identity if k not in theirs]
    if missing and theirs == {k: v for k, v in identity.items() if k in theirs}:
        return [IDENTITY_NAMES.get(k, k) for k in missing]
    return []


def load(run_dir: Path, identity: dict[str, Any]) -> tuple[Learner, Progress] | None:
    """The checkpoint in ``run_dir``, or ``None`` if there is none. Raises
    ``ValueError`` naming the problem if it is damaged or of another run."""
    path = run_dir / PROGRESS
    if not path.exists():
        return None
    try:
        data = read_json_object(path)
    except ValueError as err:
        raise _corrupt(path, str(err)) from None
    try:
        if not isinstance(data["identity"], dict):
            raise _corrupt(path, f"its identity is {type(data['identity']).__name__}, not an object")
        if data["identity"] != identity:
            theirs = data["identity"]
            earlier = unrecorded(theirs, identity) if theirs else []
            if earlier:
                done = data.get("trials_done")
                lost = (f" (its {done} finished trial{'' if done == 1 else 's'} {'is' if done == 1 else 'are'} lost)"
                        if is_count(done) else "")
                raise ValueError(f"{path} was written by an earlier icarl, which did not record the "
                                 f"{', '.join(earlier)}: it cannot be resumed; delete it{lost}, or choose "
                                 "another --out")
            diff = sorted(k for k in set(identity) | set(theirs) if identity.get(k) != theirs.get(k))
            raise ValueError(f"{path} belongs to another run (differs in {', '.join(diff)}"
                             f"{rig_difference(theirs.get('rig'), identity.get('rig'))}"
                             f"{config_difference(theirs.get('config'), identity.get('config'))}); "
                             "rerun with the same options, or choose another --out")
        problem = _slot_problem(data)
        if problem:
            raise _corrupt(path, problem)
        slot = run_dir / data["learner_file"]
        if _sha256(slot) != data["learner_sha256"]:
            raise _corrupt(path, f"it does not match its learner file {slot.name}")
        try:
            outcomes, lengths = _finished_trials(data, slot)
        except ValueError as err:
            raise _corrupt(path, f"its learner file {slot.name}: {err}") from None
        problem = _progress_problem(data, outcomes, lengths, identity)
        if problem:
            raise _corrupt(path, problem)
    except KeyError as err:
        raise _corrupt(path, f"it has no {err}") from None
    except (PermissionError, IsADirectoryError) as err:  # there, but not to be read: no damage to delete
        raise unreadable(err.filename or slot, err) from None
    except OSError as err:
        raise _corrupt(path, f"cannot read its learner file: {err.strerror or err}") from None
    learner = Learner.load(slot)
    progress = Progress([Outcome[name.upper()] for name in outcomes], lengths,
                        data["rng_state"], data["rig_rng_state"], float(data["elapsed_s"]), data["resumes"])
    return learner, progress


def _finished_trials(data: dict[str, Any], slot: Path) -> tuple[list[Any], list[Any]]:
    """The outcomes (named as an earlier icarl wrote them in the JSON) and
    lengths of a checkpoint's finished trials, from its learner file, or from
    its JSON if an earlier icarl wrote them there; checked by
    :func:`_progress_problem`. A ``ValueError`` if the learner file lacks them."""
    if "outcomes" in data or "lengths" in data:
        return data["outcomes"], data["lengths"]
    arrays = read_npz(slot, ("outcomes", "lengths"))  # a ValueError saying what is wrong
    codes, lengths = arrays["outcomes"], arrays["lengths"]
    for name, array in arrays.items():
        if array.ndim != 1 or array.dtype.kind not in "iu":
            raise ValueError(f"its {name} is not a list of whole numbers")
    if lengths.size and lengths.max() > MAX_STEPS:  # (and beyond int64, where a uint64 can reach)
        raise ValueError(f"its lengths hold {lengths.max()}, more than a trial's {MAX_STEPS} steps at most")
    names = {int(o): o.name.lower() for o in Outcome if o is not Outcome.RUNNING}
    return [names.get(c, c) for c in codes.tolist()], lengths.tolist()


FINISHED = tuple(o.name.lower() for o in Outcome if o is not Outcome.RUNNING)
"""The outcomes a finished trial can have, as :func:`save` writes them."""


def _corrupt(path: Path, problem: str) -> ValueError:
    return ValueError(f"{path} is corrupt: {problem}; delete it to start the run again")


def _slot_problem(data: dict[str, Any]) -> str | None:
    """What is wrong with the fields of a checkpoint's JSON that name its
    learner file, or ``None``."""
    if data["learner_file"] not in SLOTS:
        return f"learner_file {json.dumps(data['learner_file'])} is not one of {', '.join(SLOTS)}"
    if not isinstance(data["learner_sha256"], str):
        return "learner_sha256 is not a string"
    return None


def _progress_problem(data: dict[str, Any], outcomes: Any, lengths: Any, identity: dict[str, Any]) -> str | None:
    """What is wrong with the progress of a checkpoint (its JSON's fields and
    the finished trials' ``outcomes`` and ``lengths``), or ``None``: each is
    checked here, so that a damaged one is reported by name rather than
    failing somewhere in the resumed run."""
    done = data["trials_done"]
    if not isinstance(outcomes, list):
        return "outcomes is not a list"
    if not isinstance(lengths, list):
        return "lengths is not a list"
    for i, name in enumerate(outcomes):
        if name not in FINISHED:
            return f"outcomes[{i}] is not an outcome ({', '.join(FINISHED)})"
    for i, n in enumerate(lengths):
        if not is_count(n):  # (not bounded by task.max_steps: a serial robot judges its own trials)
            return f"lengths[{i}] is not a whole number of steps"
    if not is_count(done):
        return "trials_done is not a whole number"
    if not len(outcomes) == len(lengths) == done:
        return f"trials_done ({done}), outcomes ({len(outcomes)}) and lengths ({len(lengths)}) disagree"
    trials = identity.get("trials")
    if isinstance(trials, int) and done > trials:
        return f"trials_done ({done}) is more than the run's {trials} trials"
    elapsed = data["elapsed_s"]
    if isinstance(elapsed, bool) or not isinstance(elapsed, (int, float)) or not 0 <= elapsed < math.inf:
        return "elapsed_s is not a number of seconds"
    if not is_count(data["resumes"]):
        return "resumes is not a whole number"
    if not _is_pcg64_state(data["rng_state"]):
        return "rng_state is not a PCG64 generator state"
    if data["rig_rng_state"] is not None and not _is_pcg64_state(data["rig_rng_state"]):
        return "rig_rng_state is not a PCG64 generator state"
    return None


def _is_pcg64_state(state: Any) -> bool:
    """Whether ``state`` is a ``PCG64.state`` that the generator takes back
    exactly (numpy rounds a float and fails late on some other values)."""
    if not isinstance(state, dict) or state.get("bit_generator") != "PCG64":
        return False
    inner = state.get("state")
    if not isinstance(inner, dict) or not all(is_count(inner.get(k)) and inner[k] < 2**128 for k in ("state", "inc")):
        return False
    if state.get("has_uint32") not in (0, 1) or not (is_count(state.get("uinteger")) and state["uinteger"] < 2**32):
        return False
    try:
        np.random.PCG64().state = state
    except (TypeError, ValueError, KeyError, OverflowError):
        return False
    return True


def remove(run_dir: Path) -> None:
    """Drop the checkpoint once the run's summary is written."""
    for name in (PROGRESS, *SLOTS):
        (run_dir / name).unlink(missing_ok=True)
