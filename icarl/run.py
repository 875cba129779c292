"""Setting up one run: task, learner and random streams from a seed.

A run draws from two independent streams spawned from its seed: one for the
learner's initial weights, one for the trials' initial conditions. So the
initial conditions of trial k do not depend on the system or the rig, and the
fast path and the interface path see the same draws.
"""

from __future__ import annotations

import numpy as np

from icarl.config import SYSTEMS, Config
from icarl.errors import UserError
from icarl.learner import Learner
from icarl.task import Task


SUMMARY = "summary.json"
"""A finished run's summary, which ``icarl train`` writes last."""
LEARNER_STATE = "learner.npz"
"""A finished run's learner state (``Learner.save``)."""
LEARNING_CURVE = "learning_curve.png"
"""A finished run's figure of its rolling success rate and trial lengths."""

MIN_SIZE, MAX_SIZE = 2, 100
"""The sizes (units per input dimension) every command accepts."""


def check_size(size: int, flag: str = "--size") -> int:
    """``size``, which must lie in :data:`MIN_SIZE`..:data:`MAX_SIZE`."""
    if not MIN_SIZE <= size <= MAX_SIZE:
        raise UserError(f"{flag} must be in {MIN_SIZE}..{MAX_SIZE}, got {size}")
    return size


def check_seed(seed: int, flag: str = "--seed") -> int:
    """Seeds feed ``numpy.random.SeedSequence``, which takes non-negative integers."""
    if seed < 0:
        raise UserError(f"{flag} must be non-negative, got {seed}")
    return seed


def check_run(system: str, size: int, case: int, seed: int | None = None) -> None:
    """The command-line checks of a run's system, size, case and seed."""
    if system not in SYSTEMS:
        raise UserError(f"unknown system {system!r}: choose one of {', '.join(SYSTEMS)}")
    if case not in (1, 2):
        raise UserError(f"unknown case {case}: choose 1 or 2")
    check_size(size)
    if seed is not None:
        check_seed(seed)


def setup(
    system: str, size: int, case: int, config: Config, seed: int | np.random.SeedSequence
) -> tuple[Task, Learner, np.random.Generator]:
    """(task, fresh learner, generator of the trials' initial conditions)."""
    sequence = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    learner_seq, task_seq = sequence.spawn(2)
    task = Task.for_case(case, config.task)
    learner = Learner(system, size, task.case.input_bounds, config, np.random.default_rng(learner_seq))
    return task, learner, np.random.default_rng(task_seq)
