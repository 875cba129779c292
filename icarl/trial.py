"""The trial loop: a learner closes the loop through any :class:`Rig`.

Each time step: observe; if the observation ends the trial, the learner gets
the signal (success or failure) and learns, or, for an aborted trial, is left
untouched; otherwise the learner acts on the two readings and the rig moves
one control period with the bang-bang steering angle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from icarl.learner import Learner
from icarl.robot import InitialConditions, Observation, Outcome, Rig
from icarl.task import Task

StepHook = Callable[[Observation], None]


@dataclass(frozen=True)
class TrialResult:
    outcome: Outcome
    steps: int
    message: str = ""


def run_trial(
    rig: Rig,
    learner: Learner,
    task: Task,
    initial: InitialConditions,
    on_step: StepHook | None = None,
) -> TrialResult:
    """Run one trial from ``initial`` and update ``learner`` from its signal.
    If the rig, the hook or the learner raises while the trial runs (a
    driver fault, a bad reading), the trial is dropped as an aborted one
    would be (no update) and the error goes on: the learner is then ready
    for a new trial."""
    try:
        obs = rig.reset(initial)
        if on_step is not None:
            on_step(obs)
        while obs.outcome is Outcome.RUNNING:
            output = learner.act(obs.hitch_angle, obs.goal_angle)
            obs = rig.step(task.steering(output))
            if on_step is not None:
                on_step(obs)
    except BaseException:
        learner.abort_trial()
        raise
    if obs.outcome is Outcome.ABORTED:
        learner.abort_trial()
    else:
        learner.end_trial(obs.outcome is Outcome.SUCCESS)
    return TrialResult(obs.outcome, obs.step, obs.message)
