"""Benchmark of the step-by-step interface path alone: 60 baseline trials
(size 8, case 1, seed 1) through ``icarl.trial.run_trial`` on the kinematic
rig, best of seven timings, in µs per rig step.

    python scripts/bench_interface.py

To compare two versions of the code, run this file against each checkout in
turn: ``PYTHONPATH=CHECKOUT python scripts/bench_interface.py``.
"""

from __future__ import annotations

import time

from icarl.config import Config
from icarl.run import setup
from icarl.trial import run_trial
from sim.kinematic import KinematicRig

TRIALS, REPEATS = 60, 7


def once() -> float:
    """µs per rig step of one timing of the ``TRIALS`` trials."""
    config = Config.defaults("baseline")
    task, learner, rng = setup("baseline", 8, 1, config, 1)
    rig = KinematicRig(task, config.kinematic)
    started, steps = time.perf_counter(), 0
    for _ in range(TRIALS):
        steps += run_trial(rig, learner, task, task.sample_initial(rng)).steps
    return (time.perf_counter() - started) / steps * 1e6


def main() -> None:
    once()  # numba's compile or cache load, not timed
    print(f"interface path: {min(once() for _ in range(REPEATS)):.2f} us per rig step "
          f"(best of {REPEATS} timings of {TRIALS} baseline trials)")


if __name__ == "__main__":
    main()
