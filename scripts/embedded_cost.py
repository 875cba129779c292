"""Success-rate cost of the embedded configuration (issue 6, docs/results.md).

Compares, on one case and size (default case 1, size 8), ``--runs`` runs of
500 trials per system under four configurations:

* ``full``: the default learner (float64, state log of every state, 1000 entries);
* ``log5``: the robot's state log, every 5th state, 200 entries
  (``LearnerConfig.log_every = 5``, ``log_length = 200``);
* ``log5+float32``: that log, and the weights stored as float32;
* ``log5+int16``: that log, and the weights stored as 16-bit fixed point:
  input weights Q1.14 (step 2^-14, range +-2: they live in [-1, 1]) and
  output weights Q8.7 (step 2^-7, range +-256). The output weights of some
  systems grow past that range: the script prints, per system, the largest
  output weight of the full configuration and how many 16-bit runs reached
  the limit (their weights were clipped there, as a board's would be).

Compact weights are emulated, not built into the kernels: after every trial
the learner's input and output weights are rounded to the format (fixed point
saturates, and a weight rounded to 0 keeps its sign at one step, as the
learner never lets a weight be exactly 0; float32 keeps it at its own smallest
normal, so that a sign survives). Eligibilities and the arithmetic
inside a trial stay float64. Trials run on the compiled fast path
(``icarl.fast.run_fast``), one trial per call so the state can be rounded.

    python scripts/embedded_cost.py --runs 100 --systems baseline,direct,indexed --json docs/embedded_cost.json

(the command behind docs/embedded_cost.json; without --json it only prints).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from hardware.budget import embedded_config
from icarl.config import Config
from icarl.errors import UserError
from icarl.fast import run_fast
from icarl.io import check_output_file, ensure_writable_dir, path_arg, write_json
from icarl.metrics import ultimate_success_rate
from icarl.reproduce import parse_systems
from icarl.robot import Outcome
from icarl.run import check_size, setup

CONFIGS = ("full", "log5", "log5+float32", "log5+int16")
INPUT_STEP, INPUT_LIMIT = 2.0**-14, 2.0
OUTPUT_STEP, OUTPUT_LIMIT = 2.0**-7, 256.0


def to_float32(a: np.ndarray) -> None:
    q = a.astype(np.float32).astype(np.float64)
    # (the learner's smallest weight, 2.2e-308, is 0 in float32: its sign would be lost)
    a[...] = np.where((q == 0) & (a != 0), np.copysign(float(np.finfo(np.float32).tiny), a), q)


def to_fixed(a: np.ndarray, step: float, limit: float) -> bool:
    """Round ``a`` to the fixed-point format in place; whether any value was
    clipped at the format's limit."""
    q = np.round(a / step)
    clipped = bool(np.any((q < -limit / step) | (q > limit / step - 1)))
    q = np.clip(q, -limit / step, limit / step - 1)
    q = np.where((q == 0) & (a != 0), np.sign(a), q)  # keep the sign
    a[...] = q * step
    return clipped


def quantize(learner, kind: str) -> bool:
    """Round the learner's weights to the format of ``kind``; whether an
    output weight was clipped at the fixed-point limit."""
    inputs = (learner.w_hitch, learner.w_goal, learner.w_grid)
    if kind == "log5+float32":
        for a in (*inputs, learner.v):
            to_float32(a)
    elif kind == "log5+int16":
        for a in inputs:
            to_fixed(a, INPUT_STEP, INPUT_LIMIT)
        return to_fixed(learner.v, OUTPUT_STEP, OUTPUT_LIMIT)
    return False


def one_run(system: str, size: int, case: int, seed: int, kind: str, trials: int) -> tuple[float, float, bool]:
    """(ultimate success rate, largest |output weight| after any trial (as
    the trial left it, before the rounding to the format), whether an output
    weight was clipped at the fixed-point limit)."""
    config = Config.defaults(system)
    if kind != "full":
        config = embedded_config(config)
    task, learner, rng = setup(system, size, case, config, seed)
    initials = task.sample_initials(rng, trials)
    clipped = quantize(learner, kind)
    largest = float(np.abs(learner.v).max())
    successes = np.zeros(trials, dtype=int)
    for k in range(trials):
        outcomes, _ = run_fast(learner, task, initials[k:k + 1], config.kinematic)
        successes[k] = outcomes[0] == Outcome.SUCCESS
        largest = max(largest, float(np.abs(learner.v).max()))
        clipped = quantize(learner, kind) or clipped
    return ultimate_success_rate(successes), largest, clipped


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--systems", default="baseline,indexed")
    p.add_argument("--size", type=int, default=8)
    p.add_argument("--case", type=int, default=1)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--trials", type=int, default=500)
    p.add_argument("--json", type=path_arg, help="also write the figures to this file")
    ns = p.parse_args()
    try:
        systems = parse_systems(ns.systems)
        check_size(ns.size)
        if ns.json is not None:
            check_output_file(ns.json, "--json", "embedded_cost.json")
            ensure_writable_dir(ns.json.parent)
    except UserError as err:
        p.error(str(err))
    except OSError as err:
        p.error(f"--json {ns.json}: cannot write in {ns.json.parent}: {err.strerror or err}")
    if ns.case not in (1, 2):
        p.error(f"--case must be 1 or 2, got {ns.case}")
    if ns.runs < 2:
        p.error(f"--runs must be at least 2 for a standard error, got {ns.runs}")
    if ns.trials < 1:
        p.error(f"--trials must be at least 1, got {ns.trials}")
    figures = {"size": ns.size, "case": ns.case, "runs": ns.runs, "trials": ns.trials, "results": {}}
    print(f"case {ns.case}, size {ns.size}, {ns.runs} runs (seeds 0..{ns.runs - 1}) of {ns.trials} trials; "
          "ultimate success rate (last 50 trials), mean +- standard error\n")
    print("| system | " + " | ".join(CONFIGS) + " |")
    print("|---|" + "---:|" * len(CONFIGS))
    weights = {}
    for system in systems:
        cells, figures["results"][system] = [], {}
        for kind in CONFIGS:
            started = time.perf_counter()
            runs = [one_run(system, ns.size, ns.case, seed, kind, ns.trials) for seed in range(ns.runs)]
            rates = np.array([rate for rate, _, _ in runs])
            mean, se = float(rates.mean()), float(rates.std(ddof=1) / np.sqrt(len(rates)))
            figures["results"][system][kind] = {"mean": mean, "se": se, "rates": rates.tolist(),
                                                "largest_output_weight": max(w for _, w, _ in runs),
                                                "wall_s": round(time.perf_counter() - started, 1)}
            if kind == "log5+int16":
                figures["results"][system][kind]["clipped_runs"] = sum(c for _, _, c in runs)
            cells.append(f"{mean:.3f} +- {se:.3f}")
        weights[system] = (figures["results"][system]["full"]["largest_output_weight"],
                           figures["results"][system]["log5+int16"]["clipped_runs"])
        print(f"| {system} | " + " | ".join(cells) + " |", flush=True)
    print("\npaired by seed, difference from full (same initial weights and initial conditions):\n")
    print("| system | " + " | ".join(CONFIGS[1:]) + " |")
    print("|---|" + "---:|" * (len(CONFIGS) - 1))
    for system in systems:
        full = np.array(figures["results"][system]["full"]["rates"])
        cells = []
        for kind in CONFIGS[1:]:
            diff = np.array(figures["results"][system][kind]["rates"]) - full
            se = float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else 0.0
            figures["results"][system][kind]["paired_diff"] = {"mean": float(diff.mean()), "se": se,
                                                              "identical_runs": int((diff == 0).sum())}
            cells.append(f"{diff.mean():+.3f} +- {se:.3f} ({int((diff == 0).sum())} same)")
        print(f"| {system} | " + " | ".join(cells) + " |")
    print(f"\noutput weights against the 16-bit range (+-{OUTPUT_LIMIT:g}):\n")
    print("| system | largest |v|, full | log5+int16 runs clipped at the limit |")
    print("|---|---:|---:|")
    for system, (largest, clipped) in weights.items():
        print(f"| {system} | {largest:.1f} | {clipped} of {ns.runs} |")
    if ns.json is not None:
        try:
            write_json(ns.json, figures)
        except OSError as err:
            print(f"embedded_cost.py: error: cannot write {ns.json}: {err.strerror or err}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
