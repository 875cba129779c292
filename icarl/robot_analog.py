"""``icarl robot-analog``: the spec's physical-robot analog on the MuJoCo rig.

Case-1 ranges, baseline and indexed ICARL of size 8, ``--runs`` runs (7) of
``--trials`` trials (150) each, on the MuJoCo rig with sensor noise (the
``[mujoco.noise]`` table; on by default). Run k of either system uses seed
``--seed + k``, so both systems see the same initial conditions; the noise
generator is seeded from ``mujoco.noise.seed`` in every run.

Each run is an ``icarl train`` run written to ``OUT/SYSTEM/run-K/``; a run
whose ``summary.json`` exists is reused, so an interrupted experiment resumes
where it stopped (a run made with other settings, another config or another
model file, by its contents, is an error, not reused; so is a summary that
cannot be read). Then the success rate is averaged over each block of 10
trials and over the runs, and per block a two-tailed two-sample t test
(Student's, equal variances, ``scipy.stats.ttest_ind``; significant at
p < 0.05) compares the systems; where each system's block is the same in
every run, and the two differ, the difference is certain (p = 0) and ``t``,
infinite, is written as null.

Writes ``OUT/robot_analog.json`` and ``OUT/robot_analog.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from icarl.config import Config
from icarl.errors import UserError
from icarl.io import atomic_path, ensure_writable_dir, write_json
from icarl.rigs import check_rig
from icarl.run import check_seed, check_size
from icarl.train import TrainArgs, check_model, read_finished_run, run_identity, train

SYSTEMS = ("baseline", "indexed")


@dataclass
class AnalogArgs:
    out: Path = Path("runs/robot-analog")
    runs: int = 7
    trials: int = 150
    block: int = 10
    size: int = 8
    seed: int = 0
    alpha: float = 0.05
    rig: str = "mujoco"
    config: Path | None = None
    progress: bool = True


def run_all(args: AnalogArgs) -> dict[str, np.ndarray]:
    """Successes, shape (runs, trials), per system; reuses finished runs."""
    out: dict[str, np.ndarray] = {}
    for system in SYSTEMS:
        rows = []
        for k in range(args.runs):
            run = TrainArgs(system=system, size=args.size, case=1, trials=args.trials, seed=args.seed + k,
                            rig=args.rig, config=args.config, out=Path(args.out) / system / f"run-{k}",
                            progress=args.progress)
            summary = finished_run(run, args.trials) or train(run)
            rows.append(np.array(summary["successes"], dtype=float))
        out[system] = np.array(rows)
    return out


def finished_run(run: TrainArgs, trials: int) -> dict | None:
    """The summary of ``run`` if its directory holds it finished, ``None``
    if it does not yet (:func:`icarl.train.read_finished_run`: a summary of
    another experiment, or one that cannot be read, is a :class:`UserError`),
    checked to hold ``trials`` successes of 0 or 1."""
    summary = read_finished_run(run.run_dir(), run_identity(run, Config.load(run.config, run.system)))
    if summary is None:
        return None
    successes = summary.get("successes")
    problem = None
    if not isinstance(successes, list):
        problem = f"successes is {json.dumps(successes)[:20]}, not a list"
    elif len(successes) != trials:
        problem = f"successes has {len(successes)} entries, not {trials}"
    elif any(s not in (0, 1) for s in successes):
        problem = "successes holds values other than 0 and 1"
    if problem:
        raise UserError(f"{run.run_dir() / 'summary.json'} is not a run summary ({problem}): "
                        "delete it, or give another --out")
    return summary


def block_stats(successes: dict[str, np.ndarray], block: int, alpha: float) -> dict:
    """Per-block means over runs and the two-sample t test between systems."""
    from scipy import stats

    blocks = {s: a.reshape(a.shape[0], -1, block).mean(axis=2) for s, a in successes.items()}
    a, b = blocks["baseline"], blocks["indexed"]
    rows = []
    for j in range(a.shape[1]):
        if np.ptp(np.concatenate([a[:, j], b[:, j]])) == 0:
            t, p = 0.0, 1.0  # identical constant blocks: no difference to test
        elif np.ptp(a[:, j]) == 0 and np.ptp(b[:, j]) == 0:
            # two different constants: certain, but t is infinite, which JSON cannot hold
            t, p = None, 0.0
        else:
            with warnings.catch_warnings():  # scipy's "precision loss" for nearly constant blocks: t is still right
                warnings.simplefilter("ignore", RuntimeWarning)
                res = stats.ttest_ind(a[:, j], b[:, j])
            t, p = float(res.statistic), float(res.pvalue)
            if math.isnan(p):
                t, p = 0.0, 1.0
        rows.append({"block": j + 1, "trials": [j * block + 1, (j + 1) * block],
                     "baseline_mean": float(a[:, j].mean()), "indexed_mean": float(b[:, j].mean()),
                     "t": t, "p": p, "significant": p < alpha})
    return {"blocks": rows,
            "final_block": {"baseline": float(a[:, -1].mean()), "indexed": float(b[:, -1].mean())}}


def figure(path: Path, report: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["blocks"]
    x = [r["trials"][1] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(x, [r["baseline_mean"] for r in rows], "o-", label="baseline, size 8")
    ax.plot(x, [r["indexed_mean"] for r in rows], "s-", label="indexed ICARL, size 8")
    for r in rows:
        if r["significant"]:
            ax.annotate("*", (r["trials"][1], max(r["baseline_mean"], r["indexed_mean"]) + 0.03), ha="center")
    ax.set_xlabel(f"trial (end of each {report['block']}-trial block)")
    ax.set_ylabel(f"success rate (mean of {report['runs']} runs)")
    ax.set_ylim(-0.02, 1.08)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(f"physical-robot analog on the {report['rig']} rig, case 1 (* p < 0.05)", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def validate(args: AnalogArgs) -> None:
    """The command's own flags, checked before the runs already in ``--out``
    are compared with them: a bad flag is reported as such, not as a
    different experiment."""
    if args.runs < 2:
        raise UserError(f"--runs must be at least 2 for a t test, got {args.runs}")
    if args.block < 1 or args.trials < args.block or args.trials % args.block:
        raise UserError(f"--trials ({args.trials}) must be a positive multiple of --block ({args.block})")
    check_size(args.size)
    check_seed(args.seed)
    check_rig(args.rig)
    check_model(args.rig, Config.load(args.config, SYSTEMS[0]))


def robot_analog(args: AnalogArgs) -> dict:
    validate(args)
    try:
        ensure_writable_dir(args.out)
    except OSError as err:
        raise UserError(f"cannot write to output directory {args.out}: {err.strerror or err}") from None
    successes = run_all(args)
    report = {"case": 1, "size": args.size, "runs": args.runs, "trials": args.trials, "block": args.block,
              "seed": args.seed, "alpha": args.alpha, "rig": args.rig, **block_stats(successes, args.block, args.alpha),
              "successes": {s: a.astype(int).tolist() for s, a in successes.items()}}
    figure(Path(args.out) / "robot_analog.png", report)
    write_json(Path(args.out) / "robot_analog.json", report)
    return report


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = AnalogArgs()
    p = subparsers.add_parser("robot-analog", help="the spec's physical-robot analog on the MuJoCo rig",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=d.out, help=f"output directory (default {d.out})")
    p.add_argument("--runs", type=int, default=d.runs, help=f"runs per system (default {d.runs})")
    p.add_argument("--trials", type=int, default=d.trials, help=f"trials per run (default {d.trials})")
    p.add_argument("--block", type=int, default=d.block, help=f"trials per block (default {d.block})")
    p.add_argument("--size", type=int, default=d.size, help=f"learner size (default {d.size})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed of run 0 (default {d.seed})")
    p.add_argument("--rig", default=d.rig, help=f"rig (default {d.rig}; kinematic: the noise-free control)")
    p.add_argument("--config", type=Path, help="TOML file overriding the default config")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.set_defaults(handler=lambda ns: run_command(
        AnalogArgs(**{k: getattr(ns, k) for k in AnalogArgs.__dataclass_fields__ if hasattr(ns, k)})))


def run_command(args: AnalogArgs) -> int:
    report = robot_analog(args)
    for r in report["blocks"]:
        mark = "*" if r["significant"] else " "
        if r["t"] is not None:
            t = f"{r['t']:+6.2f}"
        else:  # t = (baseline - indexed) / 0
            t = "  -inf" if r["baseline_mean"] < r["indexed_mean"] else "  +inf"
        print(f"trials {r['trials'][0]:4d}-{r['trials'][1]:4d}: baseline {r['baseline_mean']:.2f}  "
              f"indexed {r['indexed_mean']:.2f}  t {t}  p {r['p']:.3f} {mark}")
    print(f"report written to {Path(args.out) / 'robot_analog.json'}")
    return 0
