"""Benchmark of the sweep: fast path vs interface path, and the full sweep's time.

Prints:

1. rig-steps per second on one core for the compiled fast path
   (``icarl.fast.run_fast``) and for the step-by-step interface path
   (``KinematicRig`` + ``Learner.act`` + ``run_trial``), on the same runs, and
   their ratio; and the fast path's ns per step of each system and case;
2. the wall time of a fixed slice of the default sweep: every one of its 54
   cells with ``--slice-runs`` runs instead of 100, on ``--workers`` processes;
3. the projected time of the full default sweep (100 runs per cell) on this
   machine, scaled from that slice.

    python scripts/bench_reproduce.py [--slice-runs 4] [--workers N]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from icarl.config import SYSTEMS, Config
from icarl.fast import run_fast
from icarl.run import setup
from icarl.sweep import Cell, Settings, SweepStore, default_workers, sweep, warm_up
from icarl.trial import run_trial
from sim.kinematic import KinematicRig

FULL_RUNS = 100
TRIALS = 500


def warm_up_interface() -> None:
    """One interface-path trial per system, so that numba's compile (or cache
    load) of the kernels it calls from Python is not timed."""
    for system in SYSTEMS:
        config = Config.defaults(system)
        task, learner, rng = setup(system, 8, 1, config, 0)
        run_trial(KinematicRig(task, config.kinematic), learner, task, task.sample_initial(rng))


def per_core_rates(trials_fast: int, trials_interface: int) -> tuple[float, float, dict[tuple[str, int], float]]:
    """Steps per CPU second, fast and interface path, over the three systems
    at size 8 in both cases; and the fast path's ns per step of each."""
    warm_up_interface()
    fast_steps = fast_time = slow_steps = slow_time = 0.0
    each = {}
    for system in SYSTEMS:
        for case in (1, 2):
            config = Config.defaults(system)
            task, learner, rng = setup(system, 8, case, config, 1)
            initials = task.sample_initials(rng, trials_fast)
            t = time.process_time()
            _, lengths = run_fast(learner, task, initials, config.kinematic)
            spent = time.process_time() - t
            fast_time += spent
            fast_steps += lengths.sum()
            each[system, case] = 1e9 * spent / lengths.sum()

            task, learner, rng = setup(system, 8, case, config, 1)
            rig = KinematicRig(task, config.kinematic)
            t = time.process_time()
            for _ in range(trials_interface):
                slow_steps += run_trial(rig, learner, task, task.sample_initial(rng)).steps
            slow_time += time.process_time() - t
    return fast_steps / fast_time, slow_steps / slow_time, each


def sweep_slice(runs: int, workers: int) -> tuple[float, int]:
    cells = [Cell(c, s, n) for c in (1, 2) for s in SYSTEMS for n in range(2, 11)]
    settings = Settings(runs, TRIALS, 12345, {s: Config.defaults(s) for s in SYSTEMS})
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        results = sweep(SweepStore(Path(tmp)), cells, settings, workers, progress=False)
        wall = time.perf_counter() - started
    return wall, int(sum(int(r.lengths.sum()) for r in results))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--slice-runs", type=int, default=4, help="runs per cell in the timed slice (default 4)")
    parser.add_argument("--workers", type=int, default=default_workers(), help="worker processes (default: all cores)")
    parser.add_argument("--trials-fast", type=int, default=500, help="trials per fast-path run (default 500)")
    parser.add_argument("--trials-interface", type=int, default=40, help="trials per interface-path run (default 40)")
    args = parser.parse_args()

    warm_up()
    print(f"machine: {os.cpu_count()} CPUs, {args.workers} workers")
    fast, slow, each = per_core_rates(args.trials_fast, args.trials_interface)
    for (system, case), ns in each.items():
        print(f"  fast path, {system} size 8 case {case}: {ns:5.0f} ns/step")
    print(f"fast path:      {fast / 1e6:8.2f} M rig-steps/s per core ({1e9 / fast:6.0f} ns/step)")
    print(f"interface path: {slow / 1e6:8.4f} M rig-steps/s per core ({1e9 / slow:6.0f} ns/step)")
    print(f"ratio:          {fast / slow:8.0f}x")

    wall, steps = sweep_slice(args.slice_runs, args.workers)
    trials = 54 * args.slice_runs * TRIALS
    print(f"slice: 54 cells x {args.slice_runs} runs x {TRIALS} trials = {trials} trials, {steps / 1e6:.1f} M steps "
          f"in {wall:.1f} s wall ({steps / wall / 1e6:.1f} M steps/s)")
    scale = FULL_RUNS / args.slice_runs
    print(f"projected full default sweep (54 cells x {FULL_RUNS} runs x {TRIALS} trials, "
          f"~{steps * scale / 1e9:.2f} G steps): {wall * scale:.0f} s = {wall * scale / 60:.1f} min")


if __name__ == "__main__":
    main()
