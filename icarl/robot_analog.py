"""``icarl robot-analog``: the spec's physical-robot analog on the MuJoCo rig.

Case-1 ranges, baseline and indexed ICARL of size 8, ``--runs`` runs (7) of
``--trials`` trials (150) each, on the MuJoCo rig with sensor noise (the
``[mujoco.noise]`` table; on by default). Run k of either system uses seed
``--seed + k``, so both systems see the same initial conditions and the same
sensor noise stream (seeded from ``mujoco.noise.seed`` and the run's seed),
and the runs of one system draw independent noise.

Each run is an ``icarl train`` run written to ``OUT/SYSTEM/run-K/``; a run
whose ``summary.json`` exists is reused, so an interrupted experiment resumes
where it stopped (a run made with other settings, another config, another
model file, by its contents, or another seeding of the sensor noise, is an
error, not reused; so is a summary that
cannot be read; every run already in ``--out`` is checked before any is
trained). Then the success rate is averaged over each block of 10
trials and over the runs, and per block a two-tailed two-sample t test
(Student's, equal variances, ``scipy.stats.ttest_ind``; significant at
p < 0.05) compares the systems; where each system's block is the same in
every run, and the two differ, the difference is certain (p = 0) and ``t``,
infinite, is written as null.

A trial the rig aborted (a robot that stopped answering, physics that gave
NaN) taught the learner nothing, so it is missing, not a failure: a run's
block rate is over its completed trials, a run whose block has none is left
out of that block, the block reports how many trials each system lost, and
a block with fewer than two runs of a system is not tested (``t`` and ``p``
null).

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

from icarl import checkpoint
from icarl.config import Config
from icarl.errors import UserError
from icarl.io import (atomic_path, check_lookup, output_dir, path_arg, refuse_others_output, report_lock,
                      write_json)
from icarl.rigs import RIG_HELP, check_rig
from icarl.run import SUMMARY, check_seed, check_size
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


OUTCOME_VALUES = {"success": 1.0, "failure": 0.0, "aborted": math.nan}
"""A trial's value in the block rates, by its outcome in ``summary.json``."""


def run_all(args: AnalogArgs) -> dict[str, np.ndarray]:
    """Per system, shape (runs, trials): 1 for a success, 0 for a failure,
    NaN for an aborted trial. Reuses finished runs, all checked before any
    run is trained: a bad one late in the order is not found hours into the
    experiment."""
    runs = {(system, k): TrainArgs(system=system, size=args.size, case=1, trials=args.trials,
                                   seed=args.seed + k, rig=args.rig, config=args.config,
                                   out=Path(args.out) / system / f"run-{k}", progress=args.progress)
            for system in SYSTEMS for k in range(args.runs)}
    finished, unusable = {}, []
    for key, run in runs.items():
        try:
            finished[key] = earlier_run(run, args.trials)
        except UserError as err:
            unusable.append(str(err))
    if unusable:  # all said at once: not found one by one, a deletion and a rerun each
        more = f" ({len(unusable) - 1} more of the runs in {args.out} cannot be used either)"
        raise UserError(unusable[0] + (more if len(unusable) > 1 else ""))
    out = {system: np.empty((args.runs, args.trials)) for system in SYSTEMS}
    for (system, k), run in runs.items():
        summary = finished[system, k] or train(run)
        out[system][k] = [OUTCOME_VALUES[o] for o in summary["outcomes"]]
    return out


def earlier_run(run: TrainArgs, trials: int) -> dict | None:
    """The summary of ``run`` if its directory holds it finished, checked
    to hold ``trials`` outcomes of :data:`OUTCOME_VALUES`; ``None`` if it
    does not yet, once a checkpoint there is found resumable (its own run,
    readable). A summary or checkpoint of another experiment, or one that
    cannot be read, is a :class:`UserError`
    (:func:`icarl.train.read_finished_run`, :func:`icarl.checkpoint.load`)."""
    identity = run_identity(run, Config.load(run.config, run.system))
    summary = read_finished_run(run.run_dir(), identity)
    if summary is None:
        try:
            checkpoint.load(run.run_dir(), identity)  # checked, not kept: train loads it again
        except ValueError as err:
            raise UserError(str(err)) from None
        return None
    outcomes = summary.get("outcomes")
    problem = None
    if not isinstance(outcomes, list):
        problem = f"outcomes is {json.dumps(outcomes)[:20]}, not a list"
    elif len(outcomes) != trials:
        problem = f"outcomes has {len(outcomes)} entries, not {trials}"
    elif any(not isinstance(o, str) or o not in OUTCOME_VALUES for o in outcomes):
        problem = "outcomes holds values other than " + ", ".join(OUTCOME_VALUES)
    if problem:
        raise UserError(f"{run.run_dir() / SUMMARY} is not a run summary ({problem}): "
                        "delete it, or give another --out")
    return summary


def _mean(values: np.ndarray) -> float | None:
    return float(values.mean()) if values.size else None


def block_stats(successes: dict[str, np.ndarray], block: int, alpha: float) -> dict:
    """Per-block means over runs and the two-sample t test between systems.
    ``successes`` holds NaN for aborted trials: each run's block rate is
    over its completed trials, and a run with none in a block is left out of it."""
    from scipy import stats

    blocks, aborted = {}, {}
    for s, values in successes.items():
        by_block = values.reshape(values.shape[0], -1, block)
        aborted[s] = np.isnan(by_block).sum(axis=(0, 2))
        with warnings.catch_warnings():  # numpy's "mean of empty slice" for a block with no completed trial
            warnings.simplefilter("ignore", RuntimeWarning)
            blocks[s] = np.nanmean(by_block, axis=2)
    rows = []
    for j in range(blocks["baseline"].shape[1]):
        a, b = (blocks[s][:, j][~np.isnan(blocks[s][:, j])] for s in ("baseline", "indexed"))
        if min(a.size, b.size) < 2:
            t, p = None, None  # too few runs with a completed trial here to test
        elif np.ptp(np.concatenate([a, b])) == 0:
            t, p = 0.0, 1.0  # identical constant blocks: no difference to test
        elif np.ptp(a) == 0 and np.ptp(b) == 0:
            # two different constants: certain, but t is infinite, which JSON cannot hold
            t, p = None, 0.0
        else:
            with warnings.catch_warnings():  # scipy's "precision loss" for nearly constant blocks: t is still right
                warnings.simplefilter("ignore", RuntimeWarning)
                res = stats.ttest_ind(a, b)
            t, p = float(res.statistic), float(res.pvalue)
            if math.isnan(p):
                t, p = 0.0, 1.0
        rows.append({"block": j + 1, "trials": [j * block + 1, (j + 1) * block],
                     "baseline_mean": _mean(a), "indexed_mean": _mean(b),
                     "t": t, "p": p, "significant": p is not None and p < alpha,
                     "aborted": {s: int(aborted[s][j]) for s in successes}})
    return {"blocks": rows,
            "final_block": {"baseline": rows[-1]["baseline_mean"], "indexed": rows[-1]["indexed_mean"]}}


def figure(path: Path, report: dict) -> None:
    """Write the figure of ``report`` (:func:`draw`) as a PNG at ``path``."""
    fig = draw(report)  # (first: it chooses the Agg backend before pyplot is imported)
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def draw(report: dict):
    """The figure of ``report``: both systems' block means, significant
    blocks starred."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["blocks"]
    x = [r["trials"][1] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    def means(system: str) -> list[float]:
        return [math.nan if r[f"{system}_mean"] is None else r[f"{system}_mean"] for r in rows]

    ax.plot(x, means("baseline"), "o-", label=f"baseline, size {report['size']}")
    ax.plot(x, means("indexed"), "s-", label=f"indexed ICARL, size {report['size']}")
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
    return fig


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
    refuse_others_output(check_lookup(args.out), "robot-analog")
    output_dir(args.out)
    successes = run_all(args)
    # what the learner read: the MuJoCo rig's noise model as configured, none on the kinematic rig,
    # and a real robot's own sensors (unknown here)
    noise = (Config.load(args.config, SYSTEMS[0]).mujoco.noise.enabled if args.rig == "mujoco"
             else False if args.rig == "kinematic" else None)
    report = {"case": 1, "size": args.size, "runs": args.runs, "trials": args.trials, "block": args.block,
              "seed": args.seed, "alpha": args.alpha, "rig": args.rig, "sensor_noise": noise,
              **block_stats(successes, args.block, args.alpha),
              "successes": {s: [[None if math.isnan(v) else int(v) for v in run] for run in a]
                            for s, a in successes.items()}}
    with report_lock(args.out, ("robot_analog.json", "robot_analog.png")):  # the runs hold the locks, not --out
        figure(Path(args.out) / "robot_analog.png", report)
        write_json(Path(args.out) / "robot_analog.json", report)
    return report


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = AnalogArgs()
    p = subparsers.add_parser("robot-analog", help="the spec's physical-robot analog on the MuJoCo rig",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=path_arg, default=d.out, help=f"output directory (default {d.out})")
    p.add_argument("--runs", type=int, default=d.runs, help=f"runs per system (default {d.runs})")
    p.add_argument("--trials", type=int, default=d.trials, help=f"trials per run (default {d.trials})")
    p.add_argument("--block", type=int, default=d.block, help=f"trials per block (default {d.block})")
    p.add_argument("--size", type=int, default=d.size, help=f"learner size (default {d.size})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed of run 0 (default {d.seed})")
    p.add_argument("--rig", default=d.rig, help=f"rig: {RIG_HELP} (default {d.rig}; kinematic: the noise-free control)")
    p.add_argument("--config", type=path_arg, help="TOML file overriding the default config")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.set_defaults(handler=lambda ns: run_command(
        AnalogArgs(**{k: getattr(ns, k) for k in AnalogArgs.__dataclass_fields__ if hasattr(ns, k)})))


def run_command(args: AnalogArgs) -> int:
    report = robot_analog(args)
    for r in report["blocks"]:
        mark = "*" if r["significant"] else " "
        if r["p"] is None:
            t = p = "     -"
        elif r["t"] is not None:
            t, p = f"{r['t']:+6.2f}", f"{r['p']:.3f}"
        else:  # t = (baseline - indexed) / 0
            t, p = ("  -inf" if r["baseline_mean"] < r["indexed_mean"] else "  +inf"), f"{r['p']:.3f}"
        base, idx = (" -  " if m is None else f"{m:.2f}" for m in (r["baseline_mean"], r["indexed_mean"]))
        lost = ""
        if any(r["aborted"].values()):
            lost = f"  (aborted: baseline {r['aborted']['baseline']}, indexed {r['aborted']['indexed']})"
        print(f"trials {r['trials'][0]:4d}-{r['trials'][1]:4d}: baseline {base}  "
              f"indexed {idx}  t {t}  p {p} {mark}{lost}")
    print(f"report written to {Path(args.out) / 'robot_analog.json'}")
    return 0
