"""``icarl calibrate``: choose each system's default schedules on case 1.

The spec leaves the schedules and constants open. This searches them with
the sweep machinery of ``icarl reproduce``, **on case 1 only** and with **one
parameter set per system for all sizes**:

1. *Search.* ``--candidates`` parameter sets per system: the starting
   point (the field defaults of ``LearnerConfig``), then random draws from
   :data:`SPACE`. Each runs case 1 at every
   size in ``--sizes`` for ``--runs`` runs and is scored by the mean
   absolute difference, in percentage points, between its ultimate success
   rates and the paper's Table 1 column for that system. (Not the RMS: it is
   ruled by the few sizes no candidate comes near, such as the baseline's
   0.06% at size 3, and ranks the rest by noise.)
2. *Claims.* The spec also states the paper's claims about each system
   (:func:`meets_claims`; the paper's own table meets them). Candidates that
   break them rank after all that keep them, so that matching the table's
   numbers never wins by inverting what the table shows.
3. *Confirm.* The ``--confirm`` best of the search are rerun with
   ``--confirm-runs`` runs each (on seeds the search did not use), and the
   best of those, by the same ranking, is the system's choice.

Every evaluation is a resumable sweep under ``DIR/sweeps/``, so a killed
calibration picks up where it stopped. ``DIR`` gets ``candidates.csv`` (every
candidate's parameters, per-size rates and score), ``best-SYSTEM.toml`` (the
chosen set as a config file), ``calibration.md`` and ``calibrate.json`` (the
settings and the systems calibrated there). A later calibration into
``DIR`` with the same settings adds its systems to those (the tables then
hold them all, each earlier one read back from its sweeps); one with other
settings is refused, unless no sweep under ``DIR/sweeps/`` holds a saved
cell yet.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from icarl import NUMERICS
from icarl.config import SYSTEMS, Config, apply_overrides, validate
from icarl.errors import UserError
from icarl.io import (atomic_path, check_lookup, locked_output_dir, path_arg, read_json_object,
                      refuse_others_output, remove_stale_temporaries, write_json)
from icarl.report import PAPER_CASE1
from icarl.reproduce import parse_sizes, parse_systems
from icarl.run import check_seed
from icarl.sweep import Cell, Settings, SweepStore, check_cell_size, check_workers, default_workers, sweep

CASE = 1
"""Calibration uses case 1 alone; case 2 is the held-out check."""
RECORD = "calibrate.json"
"""The file in ``--out`` naming the settings and the systems calibrated there."""

# Each entry: dotted config key -> the values drawn from (uniformly).
COMMON: dict[str, list[Any]] = {
    "learner.eligibility_decay": [0.9, 0.95, 0.97, 0.98, 0.99, 0.995],
    "learner.sigma.start": [0.003, 0.01, 0.03, 0.1, 0.3],
    # The spec: sigma shrinks over trials (so no fraction of 1, a constant sigma).
    "learner.sigma.end_fraction": [0.01, 0.1, 0.3, 0.5],
    "learner.sigma.tau": [30.0, 100.0, 300.0, 1000.0],
    "learner.initial_output_weight": [0.01, 0.1, 1.0],
}
ICARL: dict[str, list[Any]] = {
    "learner.initial_input_weight": [0.1, 0.5, 1.0],
    # The spec: alpha and beta start near 1 and decay over trials.
    "learner.alpha.start": [0.8, 0.9, 1.0],
    "learner.alpha.end": [0.0, 0.02, 0.1],
    "learner.alpha.tau": [30.0, 100.0, 300.0],
    "learner.gamma": [0.5, 1.0, 2.0],
    # Widths start at 1 or more: W = 0 would leave no map topology to learn
    # (input) and make cooperation the identity (output).
    "learner.input_neighborhood.start": [1.0, 2.0, 3.0],
    "learner.input_neighborhood.tau": [30.0, 100.0, 300.0],
    "learner.output_neighborhood.start": [1.0, 2.0, 3.0],
    "learner.output_neighborhood.end": [0.0, 1.0],
    "learner.output_neighborhood.tau": [30.0, 100.0, 300.0],
    "learner.beta.start": [0.8, 0.9, 1.0],
    "learner.beta.end": [0.0, 0.05],
    "learner.beta.tau": [30.0, 100.0, 300.0],
}
SPACE = {"baseline": COMMON, "direct": {**COMMON, **ICARL}, "indexed": {**COMMON, **ICARL}}
"""The search space per system. ``sigma.end_fraction`` sets sigma.end as a
fraction of sigma.start."""


@dataclass
class CalibrateArgs:
    systems: list[str] = field(default_factory=lambda: list(SYSTEMS))
    sizes: list[int] = field(default_factory=lambda: list(range(2, 11)))
    candidates: int = 40
    runs: int = 20
    confirm: int = 4
    confirm_runs: int = 100
    trials: int = 500
    seed: int = 0
    workers: int = field(default_factory=default_workers)
    out: Path = Path("calibration")
    progress: bool = True


def draw(system: str, rng: np.random.Generator) -> dict[str, Any]:
    return {key: values[rng.integers(len(values))] for key, values in SPACE[system].items()}


def to_config(system: str, params: dict[str, Any]) -> Config:
    """The starting point with ``params`` (dotted keys) applied. Not the
    system's defaults: those are this search's result, and a rerun must
    evaluate the same candidates."""
    config = Config()
    params = dict(params)
    fraction = params.pop("learner.sigma.end_fraction", None)
    nested: dict[str, Any] = {}
    for key, value in params.items():
        node = nested
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    apply_overrides(config, nested)
    if fraction is not None:
        config.learner.sigma.end = config.learner.sigma.start * fraction
    validate(config)
    return config


def start_params(system: str) -> dict[str, Any]:
    """Candidate 0: the starting point's values of the system's search keys."""
    config = Config()
    params: dict[str, Any] = {}
    for key in SPACE[system]:
        if key == "learner.sigma.end_fraction":
            params[key] = config.learner.sigma.end / config.learner.sigma.start
            continue
        value: Any = config
        for part in key.split("."):
            value = getattr(value, part)
        params[key] = value
    return params


def score(rates: dict[int, float], system: str) -> float:
    """Mean absolute difference from the paper's case-1 column, percentage points."""
    col = SYSTEMS.index(system)
    return sum(abs(100 * rate - PAPER_CASE1[size][col]) for size, rate in rates.items()) / len(rates)


def meets_claims(rates: dict[int, float], system: str) -> bool:
    """The paper's case-1 claims for one system, as checks on its rates:

    * baseline "needs large sizes": at sizes 8-10 it averages >= 85%, at least
      30 points above its average at sizes 2-4;
    * direct ICARL "does well at moderate sizes but degrades as size grows":
      its best at sizes 5-7 is >= 85% and size 10 is at least 5 points below it;
    * indexed ICARL "does well at every size but the smallest": >= 90% at
      every size from 6 to 10 (the paper's table has 47% and 78% at 4 and 5).

    A check whose sizes were not run holds vacuously.
    """
    def at(sizes):
        return [100 * rates[n] for n in sizes if n in rates]

    if system == "baseline":
        large, small = at((8, 9, 10)), at((2, 3, 4))
        return not large or (np.mean(large) >= 85 and (not small or np.mean(large) - np.mean(small) >= 30))
    if system == "direct":
        moderate, largest = at((5, 6, 7)), at((10,))
        return not moderate or (max(moderate) >= 85 and (not largest or largest[0] <= max(moderate) - 5))
    large = at((6, 7, 8, 9, 10))
    return not large or min(large) >= 90


@dataclass
class Evaluation:
    system: str
    index: int
    stage: str
    params: dict[str, Any]
    rates: dict[int, float]
    score: float

    @property
    def rank(self) -> tuple[bool, float]:
        """Candidates keeping the claims first, then by score."""
        return (not meets_claims(self.rates, self.system), self.score)


def evaluate(args: CalibrateArgs, system: str, index: int, stage: str, params: dict[str, Any],
             runs: int, seed: int) -> Evaluation:
    config = to_config(system, params)
    store = SweepStore(args.out / "sweeps" / f"{stage}-{system}-{index:03d}")
    settings = Settings(runs, args.trials, seed, {system: config})
    results = sweep(store, [Cell(CASE, system, n) for n in args.sizes], settings, args.workers,
                    args.progress, desc=f"{stage} {system} #{index}")
    rates = {r.cell.size: float(r.ultimate_success_rates().mean()) for r in results}
    return Evaluation(system, index, stage, params, rates, score(rates, system))


def calibrate(args: CalibrateArgs) -> dict[str, Evaluation]:
    for flag, value in (("--candidates", args.candidates), ("--runs", args.runs), ("--confirm", args.confirm),
                        ("--confirm-runs", args.confirm_runs), ("--trials", args.trials)):
        if value < 1:
            raise UserError(f"{flag} must be at least 1, got {value}")
    check_workers(args.workers)
    # (there are no more to confirm; the record holds the number confirmed)
    args = dataclasses.replace(args, confirm=min(args.confirm, args.candidates))
    check_seed(args.seed)
    bad = [n for n in args.sizes if n not in PAPER_CASE1]
    if bad:
        raise UserError(f"the paper's table has sizes 2..10 only, not {bad[0]}")
    check_cell_size("--runs", args.runs, args.trials)
    check_cell_size("--confirm-runs", args.confirm_runs, args.trials)
    # Locked throughout: a second calibration into --out would take up this
    # one's systems from the record, and meet its sweeps' locks.
    refuse_others_output(check_lookup(args.out), "calibrate")
    with locked_output_dir(args.out):
        remove_stale_temporaries(args.out, _written_here)
        return _calibrate(args, _record(args))


def _written_here(name: str) -> bool:
    """Whether a calibration writes a file of this name into its ``--out``
    (its sweeps clean their own directories)."""
    return name in (RECORD, "candidates.csv", "calibration.md") or (
        name.startswith("best-") and name.endswith(".toml"))


def _calibrate(args: CalibrateArgs, systems: list[str]) -> dict[str, Evaluation]:
    everything: list[Evaluation] = []
    chosen: dict[str, Evaluation] = {}
    for system in systems:
        rng = np.random.default_rng(np.random.SeedSequence([args.seed, SYSTEMS.index(system)]))
        candidates = [start_params(system)] + [draw(system, rng) for _ in range(args.candidates - 1)]
        search = [evaluate(args, system, k, "search", p, args.runs, args.seed) for k, p in enumerate(candidates)]
        best = sorted(search, key=lambda e: e.rank)[: args.confirm]
        # Fresh seeds for confirmation, so the choice is not fitted to the search's noise.
        confirmed = [evaluate(args, system, e.index, "confirm", e.params, args.confirm_runs, args.seed + 1)
                     for e in best]
        chosen[system] = min(confirmed, key=lambda e: e.rank)
        everything += search + confirmed
        _write_best(args.out / f"best-{system}.toml", system, chosen[system])
        _write_table(args, everything, chosen)
    return chosen


def _settings(args: CalibrateArgs) -> dict[str, Any]:
    """What makes a calibration's figures (not where or how fast it runs)."""
    return {"seed": args.seed, "sizes": list(args.sizes), "candidates": args.candidates, "runs": args.runs,
            "confirm": args.confirm, "confirm_runs": args.confirm_runs, "trials": args.trials, "numerics": NUMERICS}


def _record(args: CalibrateArgs) -> list[str]:
    """The systems to calibrate in ``args.out``: those asked for, and those
    an earlier calibration of the same settings did there (its record,
    :data:`RECORD`), in the order of ``SYSTEMS``; the record is updated. An
    earlier calibration of other settings is a :class:`UserError`: the
    tables would mix them. One stopped, or refused, before any of its
    sweeps saved a cell holds nothing to protect: its record is replaced."""
    path = args.out / RECORD
    mine = _settings(args)
    earlier: list[str] = []
    if not path.exists() and any((args.out / "sweeps").glob("*/cells/*.npz")):
        # (the record is written before any sweep: it was removed) Taking this
        # calibration's settings for it would lock out the one the cells are of.
        raise UserError(f"{args.out} holds a calibration's sweeps but no {RECORD}, which says what they are of: "
                        "restore it, or give another --out")
    if path.exists():
        try:
            data = read_json_object(path)
        except ValueError as err:
            raise UserError(f"{path} is not a calibration record ({err}): delete it, or give another --out") from None
        theirs = data.get("settings") if isinstance(data.get("settings"), dict) else {}
        differ = [key for key in mine if theirs.get(key) != mine[key]]
        if differ and any((args.out / "sweeps").glob("*/cells/*.npz")):
            raise UserError(f"{args.out} holds a calibration of other settings ({', '.join(differ)} "
                            f"{'differs' if len(differ) == 1 else 'differ'}): give another --out")
        earlier = [] if differ else data.get("systems")
        if not (isinstance(earlier, list) and all(system in SYSTEMS for system in earlier)):
            raise UserError(f"{path} is not a calibration record (its systems are {earlier!r}): "
                            "delete it, or give another --out")
    systems = [system for system in SYSTEMS if system in earlier or system in args.systems]
    write_json(path, {"settings": mine, "systems": systems})
    return systems


def _write_best(path: Path, system: str, chosen: Evaluation) -> None:
    config = to_config(system, chosen.params)
    lines = [f"# icarl calibrate: chosen {system} set (candidate {chosen.index}, "
             f"mean |difference| {chosen.score:.2f} pp from the paper's case-1 column)"]
    _toml(lines, "learner", config.to_dict()["learner"])
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def _toml(lines: list[str], table: str, data: dict[str, Any]) -> None:
    lines.append(f"\n[{table}]")
    nested = {k: v for k, v in data.items() if isinstance(v, dict)}
    for key, value in data.items():
        if not isinstance(value, dict):
            lines.append(f"{key} = {value!r}")
    for key, value in nested.items():
        _toml(lines, f"{table}.{key}", value)


def _config_values(e: Evaluation) -> dict[str, Any]:
    """An evaluation's parameters under their config keys: the search's
    ``sigma.end_fraction`` becomes the ``sigma.end`` it sets."""
    shown = dict(e.params)
    fraction = shown.pop("learner.sigma.end_fraction", None)
    if fraction is not None:
        end = to_config(e.system, e.params).learner.sigma.end
        shown["learner.sigma.end"] = f"{end} (`sigma.start` x {fraction})"
    return shown


def _write_table(args: CalibrateArgs, evaluations: list[Evaluation], chosen: dict[str, Evaluation]) -> None:
    keys = sorted({k for e in evaluations for k in e.params})
    with atomic_path(args.out / "candidates.csv") as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["system", "candidate", "stage", "runs", "score_mad_pp", "meets_claims", "chosen"] + keys
                        + [f"rate_size{n}" for n in args.sizes])
        for e in evaluations:
            is_chosen = chosen.get(e.system) is e
            runs = args.runs if e.stage == "search" else args.confirm_runs
            writer.writerow([e.system, e.index, e.stage, runs, f"{e.score:.3f}",
                             int(meets_claims(e.rates, e.system)), int(is_chosen)]
                            + [e.params.get(k, "") for k in keys]
                            + [f"{e.rates.get(n, float('nan')):.4f}" for n in args.sizes])
    lines = ["# Calibration result (case 1)", ""]
    for system, e in chosen.items():
        col = SYSTEMS.index(system)
        claims = "keeps" if meets_claims(e.rates, system) else "breaks"
        lines += [f"## {system}: candidate {e.index}, mean |difference| {e.score:.2f} pp, {claims} the claims", "",
                  "| size | ours % | paper % |", "|---|---|---|"]
        lines += [f"| {n} | {100 * r:.2f} | {PAPER_CASE1[n][col]:.2f} |" for n, r in sorted(e.rates.items())]
        lines += ["", "| parameter | value |", "|---|---|"]
        lines += [f"| `{k}` | {v} |" for k, v in sorted(_config_values(e).items())]
        lines.append("")
    with atomic_path(args.out / "calibration.md") as tmp:
        tmp.write_text("\n".join(lines))


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = CalibrateArgs()
    p = subparsers.add_parser("calibrate", help="search the default schedules on case 1", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--systems", default=",".join(SYSTEMS), help="systems to calibrate (default all three)")
    p.add_argument("--sizes", default="2-10", help="sizes scored (default 2-10)")
    p.add_argument("--candidates", type=int, default=d.candidates, help=f"parameter sets searched per system (default {d.candidates})")
    p.add_argument("--runs", type=int, default=d.runs, help=f"runs per size in the search (default {d.runs})")
    p.add_argument("--confirm", type=int, default=d.confirm, help=f"best candidates rerun to confirm (default {d.confirm}; all of them if --candidates is fewer)")
    p.add_argument("--confirm-runs", type=int, default=d.confirm_runs, help=f"runs per size when confirming (default {d.confirm_runs})")
    p.add_argument("--trials", type=int, default=d.trials, help=f"trials per run (default {d.trials})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed of the search and its runs (default {d.seed})")
    p.add_argument("--workers", type=int, default=d.workers, help=f"worker processes (default {d.workers})")
    p.add_argument("--out", type=path_arg, default=d.out, help=f"output directory (default {d.out})")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.set_defaults(handler=_handle)


def _handle(ns: argparse.Namespace) -> int:
    args = CalibrateArgs(
        systems=parse_systems(ns.systems), sizes=parse_sizes(ns.sizes), candidates=ns.candidates,
        runs=ns.runs, confirm=ns.confirm, confirm_runs=ns.confirm_runs, trials=ns.trials, seed=ns.seed,
        workers=ns.workers, out=ns.out, progress=ns.progress,
    )
    chosen = calibrate(args)
    for system, e in chosen.items():
        print(f"{system}: candidate {e.index}, mean |difference| {e.score:.2f} pp; written {args.out / f'best-{system}.toml'}")
    return 0
