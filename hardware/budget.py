"""``icarl budget``: the on-board resources of each learner (spec section 3).

For each system and size it builds the real :class:`icarl.learner.Learner`
and reads its arrays: bytes of input weights, output weights, eligibilities
and the state log, and the operations of one step and one trial, counted from
the same structures and schedules the kernels use. With ``--embedded`` the
learner is configured as the paper's robot had it: a state log of every 5th
state, 200 entries (``LearnerConfig.log_every = 5``, ``log_length = 200``),
and compact numbers (``--number float32`` or ``int16`` fixed point).

Operation counts (``d`` = 2 inputs, ``eta`` = size, ``W`` = the widest
neighborhood its schedule reaches: its start, or its rounded end if it grows,
``L`` = the log entries a trial can fill: ``log_length``, or fewer when
``task.max_steps / log_every``, rounded up, is fewer):

* classify, per step: distance evaluations, ``d eta`` (baseline, indexed) or
  ``eta^d`` 2-vector distances (direct);
* partition update, per failed trial with a full log: for each of the ``L``
  logged inputs, selection plus the neighborhood's weight moves;
* cooperation, per trial: the neighborhood terms summed over all ``eta^d``
  output neurons, ``sum_i |N_i|`` (about ``eta^d (2W+1)^d``, fewer at edges);
  none when beta is 0 throughout (``network.smooth`` then does nothing);
* output update, per trial: ``eta^d`` weights (plus bringing ``eta^d``
  eligibilities up to date).

Direct ICARL's winner cache on the host (``network.select_2d_cached``) is a
speed structure that picks the same neuron as the full search; it is not
part of the algorithm a robot runs, and is neither counted in the bytes nor
in the classify operations (``eta^2`` here, as the spec has them). Nor is
the host's table of the eligibility decay's powers
(``network.decay_powers``), which holds values the decay computes anyway.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from dataclasses import dataclass

import numpy as np

from icarl import network
from icarl.config import SYSTEMS, Config, Schedule
from icarl.errors import UserError
from icarl.io import path_arg
from icarl.learner import Learner
from icarl.reproduce import parse_sizes, parse_systems
from icarl.task import Task

NUMBERS = {"float64": 8, "float32": 4, "int16": 2}
"""Bytes of one stored number per representation."""
EMBEDDED_LOG_EVERY = 5
EMBEDDED_LOG_LENGTH = 200


def embedded_config(config: Config) -> Config:
    """``config`` with the robot's state log: every 5th state, 200 entries."""
    config = Config.from_dict(config.to_dict())
    config.learner.log_every = EMBEDDED_LOG_EVERY
    config.learner.log_length = EMBEDDED_LOG_LENGTH
    return config


@dataclass
class Budget:
    system: str
    size: int
    number: str
    log_every: int | None
    """Every how many states the state log keeps one (``None``: no log, the baseline)."""
    log_length: int | None
    """Entries of the state log (``None``: no log, the baseline)."""
    input_weights_bytes: int
    output_weights_bytes: int
    eligibilities_bytes: int
    eligibility_stamps_bytes: int
    state_log_bytes: int
    total_bytes: int
    classify_ops_per_step: int
    partition_ops_per_trial: int
    cooperation_ops_per_trial: int
    output_update_ops_per_trial: int


def widest(schedule: Schedule) -> int:
    """The widest neighborhood a width schedule reaches: it is monotone from
    its start toward its end, so its start, or its end rounded when it grows
    (an upper bound: an end of exactly k + 0.5 is approached, never reached);
    a schedule with ``tau = inf`` holds its start."""
    start = network.width_schedule(schedule.start, schedule.end, schedule.tau, 0)
    if math.isinf(schedule.tau):
        return start
    return max(start, int(math.floor(schedule.end + 0.5)))


def ever_positive(schedule: Schedule) -> bool:
    """Whether the schedule is above 0 at some trial."""
    return schedule.start > 0.0 or (not math.isinf(schedule.tau) and schedule.end > 0.0)


def budget(system: str, size: int, config: Config, number: str = "float64") -> Budget:
    """The resources of a fresh ``system`` learner of ``size`` under ``config``,
    counting ``number`` bytes per stored value. The eligibility step stamps
    (the step each trace was last decayed to, which saves decaying all eta^2
    traces every step) are int64 here and a u16 in a compact build: a trial
    never exceeds 65535 steps."""
    if number not in NUMBERS:
        raise UserError(f"unknown number format {number!r}: choose one of {', '.join(NUMBERS)}")
    learner = Learner(system, size, Task.for_case(1).case.input_bounds, config, np.random.default_rng(0))
    item = NUMBERS[number]
    lc = config.learner
    input_values = learner.w_hitch.size + learner.w_goal.size + learner.w_grid.size
    output_values = learner.v.size
    log_values = learner.log.size
    direct = system == "direct"
    classify = learner.w_grid.shape[0] if direct else learner.w_hitch.size + learner.w_goal.size

    partition = 0
    if system != "baseline":
        w_in = widest(lc.input_neighborhood)
        entries = min(learner.log.shape[0], -(-config.task.max_steps // lc.log_every))
        if direct:
            # worst case: the winner's full (clipped) neighborhood
            hood = max(network.neighborhood_2d(k, size, w_in).shape[0] for k in range(size * size))
            partition = entries * (learner.w_grid.shape[0] + hood)
        else:
            hood = min(2 * w_in + 1, size)
            partition = entries * (learner.w_hitch.size + learner.w_goal.size + 2 * hood)

    cooperation = 0
    if system != "baseline" and ever_positive(lc.beta):
        w_out = widest(lc.output_neighborhood)
        if w_out > 0:
            cooperation = sum(network.neighborhood_2d(k, size, w_out).shape[0] for k in range(output_values))

    parts = dict(
        input_weights_bytes=input_values * item,
        output_weights_bytes=output_values * item,
        eligibilities_bytes=learner.e.size * item,
        eligibility_stamps_bytes=learner.e_time.nbytes if number == "float64" else learner.e_time.size * 2,
        state_log_bytes=log_values * item,
    )
    logged = system != "baseline"  # (which keeps no state log)
    return Budget(system=system, size=size, number=number, log_every=lc.log_every if logged else None,
                  log_length=lc.log_length if logged else None, **parts,
                  total_bytes=sum(parts.values()), classify_ops_per_step=int(classify),
                  partition_ops_per_trial=int(partition), cooperation_ops_per_trial=int(cooperation),
                  output_update_ops_per_trial=2 * output_values)


COLUMNS = [
    ("system", "system"), ("size", "eta"), ("input_weights_bytes", "input weights B"),
    ("output_weights_bytes", "output weights B"), ("eligibilities_bytes", "eligibilities B"),
    ("eligibility_stamps_bytes", "elig. stamps B"), ("state_log_bytes", "state log B"),
    ("total_bytes", "total B"), ("classify_ops_per_step", "classify ops/step"),
    ("partition_ops_per_trial", "partition ops/trial"), ("cooperation_ops_per_trial", "cooperation ops/trial"),
    ("output_update_ops_per_trial", "output update ops/trial"),
]


def markdown(rows: list[Budget]) -> str:
    lines = ["| " + " | ".join(title for _, title in COLUMNS) + " |",
             "|" + "|".join("---" if key == "system" else "---:" for key, _ in COLUMNS) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(str(getattr(row, key)) for key, _ in COLUMNS) + " |")
    return "\n".join(lines)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("budget", help="on-board memory and operations per system and size",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--systems", default=",".join(SYSTEMS), help="comma-separated systems (default all)")
    p.add_argument("--sizes", default="2-10", help="e.g. 2-10 (default) or 5,8")
    p.add_argument("--embedded", action="store_true",
                   help="the robot's configuration: log every 5th state, 200 entries (whatever a --config "
                   "says), float32 numbers")
    p.add_argument("--number", choices=tuple(NUMBERS), help="bytes per stored number (default float64; "
                   "float32 with --embedded); the eligibility step stamps are int64 with float64, as on "
                   "the host, and 2-byte u16 with the compact formats")
    p.add_argument("--config", type=path_arg, help="TOML config (its learner table is used, and task.max_steps, which bounds the logged states)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a Markdown table")
    p.set_defaults(handler=run_command)


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def run_command(ns: argparse.Namespace) -> int:
    # reproduce's parsers: the same flags read the same way (ranges, repeats, an empty list)
    systems, sizes = parse_systems(ns.systems), parse_sizes(ns.sizes)
    number = ns.number or ("float32" if ns.embedded else "float64")
    rows, logs = [], set()
    for system in systems:
        config = Config.load(ns.config, system)
        if ns.embedded:
            config = embedded_config(config)
        if system != "baseline":  # (which keeps no state log)
            logs.add((config.learner.log_every, config.learner.log_length))
        rows += [budget(system, size, config, number) for size in sizes]
    if ns.json:
        print(json.dumps([dataclasses.asdict(r) for r in rows], indent=2))
    else:
        what = "embedded" if ns.embedded else "full"
        if len(logs) == 1:  # (a --config may set the log per system)
            [(every, length)] = logs
            what += f" (log every {'' if every == 1 else _ordinal(every) + ' '}state, {length} entries)"
        print(f"Resources per learner, {what}, {number} numbers; ops with the widest neighborhoods "
              "the schedules reach.\n")
        print(markdown(rows))
    return 0
