"""Benchmark: how much ``--record`` slows ``icarl train``, and the file size.

Runs the same training (default: indexed, size 8, case 1, 500 trials, seed
0, kinematic rig) with and without ``--record``, alternating, ``--repeats``
times each, in this process (after one warm-up run that loads the compiled
kernels), and prints the median training-loop time of each (``elapsed_s``
of summary.json, which includes waiting for the recording writer to finish),
their ratio, the CPU time of the run and of the writer process, and the size
of the recording. The budget is
a slowdown of at most 3x and a file well under 100 MB.

    python scripts/bench_recording.py [--trials 500] [--repeats 3] [--record-every 1]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
from pathlib import Path

from icarl.train import TrainArgs, train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--system", default="indexed")
    parser.add_argument("--size", type=int, default=8)
    parser.add_argument("--case", type=int, default=1)
    parser.add_argument("--trials", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--record-every", type=int, default=1)
    ns = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-recording-") as tmp:
        base = dict(system=ns.system, size=ns.size, case=ns.case, seed=ns.seed, progress=False)
        record = Path(tmp) / "run.rrd"
        train(TrainArgs(trials=5, out=Path(tmp) / "warm", record=Path(tmp) / "warm.rrd", **base))
        plain_s, recorded_s, cpu = [], [], []
        for i in range(ns.repeats):
            plain = train(TrainArgs(trials=ns.trials, out=Path(tmp) / f"plain{i}", **base))
            before = _cpu()
            recorded = train(TrainArgs(trials=ns.trials, out=Path(tmp) / f"rec{i}", record=record,
                                       record_every=ns.record_every, **base))
            cpu.append(tuple(b - a for a, b in zip(before, _cpu())))
            assert plain["successes"] == recorded["successes"], "recording changed the run"
            plain_s.append(plain["elapsed_s"])
            recorded_s.append(recorded["elapsed_s"])
        size = record.stat().st_size
        steps = sum(plain["lengths"])
    p, r = statistics.median(plain_s), statistics.median(recorded_s)
    print(f"{ns.system} size {ns.size} case {ns.case}, {ns.trials} trials ({steps} steps), seed {ns.seed}, "
          f"--record-every {ns.record_every}, {ns.repeats} repeats")
    print(f"train loop without --record: median {p:.2f} s  ({', '.join(f'{x:.2f}' for x in plain_s)})")
    print(f"train loop with    --record: median {r:.2f} s  ({', '.join(f'{x:.2f}' for x in recorded_s)})")
    print(f"slowdown: {r / p:.2f}x (budget 3x); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    run_cpu, writer_cpu = (statistics.median(c[i] for c in cpu) for i in (0, 1))
    print(f"CPU with --record: run process {run_cpu:.2f} s, writer process {writer_cpu:.2f} s (median)")
    print(f"recording size: {size / 1e6:.1f} MB (budget: well under 100 MB)")


def _cpu() -> tuple[float, float]:
    """CPU seconds of this process and of its finished children (the writer)."""
    me, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime, children.ru_utime + children.ru_stime


if __name__ == "__main__":
    main()
