"""The one configuration object: every schedule and constant of a run.

A :class:`Config` has four tables, each a dataclass with documented defaults:
``learner`` (:class:`LearnerConfig`), ``task`` (:class:`icarl.task.TaskConfig`)
and ``kinematic`` (:class:`sim.kinematic.KinematicConfig`) and ``mujoco``
(:class:`sim.mujoco_config.MujocoConfig`). The learner
defaults depend on the system (:func:`default_learner_config`): one set per
system, never per size or case.

A TOML file overrides any subset, e.g.::

    [learner]
    eligibility_decay = 0.95

    [learner.sigma]
    start = 0.5

    [task]
    goal_radius = 2.0

Unknown keys and values of the wrong type are rejected with a
:class:`ConfigError` that names the key.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import numbers
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from icarl.errors import ConfigError
from icarl.task import TaskConfig
from sim.kinematic import KinematicConfig
from sim.mujoco_config import MujocoConfig
from sim.mujoco_config import problems as mujoco_problems

SYSTEMS = ("baseline", "direct", "indexed")


@dataclass
class Schedule:
    """A value over trials T: ``end + (start - end) * exp(-T / tau)``."""

    start: float
    end: float
    tau: float = 100.0
    """Decay constant, trials; ``inf`` holds ``start`` for ever."""

    def __call__(self, trial: int) -> float:
        return self.end + (self.start - self.end) * math.exp(-trial / self.tau)


@dataclass
class LearnerConfig:
    """Schedules and constants of the learners (spec section 2, all **[ours]**).

    Input weights live in normalized input units: each input is divided by
    the case's bound (``Case.input_bounds``), so the input space is [-1, 1]^2.
    """

    initial_input_weight: float = 1.0
    """ICARL input weights start uniform in +-this (normalized units)."""
    initial_output_weight: float = 0.1
    """Output weights start uniform in +-this."""
    eligibility_increment: float = 1.0
    """I: added to a neuron's eligibility each time it fires."""
    eligibility_decay: float = 0.98
    """delta: every eligibility is multiplied by this every time step. A
    neuron fires, then the step's decay applies, so a firing at step t counts
    I delta^(t_end - t) when a trial of t_end steps ends: delta = 0 leaves
    nothing for the output update to learn from."""
    sigma: Schedule = field(default_factory=lambda: Schedule(0.05, 0.005, 150.0))
    """Output learning rate sigma(T)."""
    alpha: Schedule = field(default_factory=lambda: Schedule(1.0, 0.05, 100.0))
    """Partition learning rate alpha(T) (ICARL only)."""
    gamma: float = 1.0
    """gamma(t_final) = gamma / (number of logged inputs): every trial moves the
    partition by the same total amount however long it lasted."""
    input_neighborhood: Schedule = field(default_factory=lambda: Schedule(2.0, 0.0, 100.0))
    """W(T) for partition learning (rounded to an integer)."""
    output_neighborhood: Schedule = field(default_factory=lambda: Schedule(1.0, 1.0, 100.0))
    """W(T) for cooperation (rounded to an integer)."""
    beta: Schedule = field(default_factory=lambda: Schedule(0.9, 0.0, 100.0))
    """Cooperation (smoothing) strength beta(T)."""
    log_every: int = 1
    """Keep every Nth input in the state log (1 in simulation; 5 on board)."""
    log_length: int = 1000
    """Entries of the state log; inputs beyond it are not replayed."""


def default_learner_config(system: str) -> LearnerConfig:
    """The documented default set for ``system``: the choice of
    ``icarl calibrate`` on case 1 (docs/calibration.md, whose
    docs/calibration/best-SYSTEM.toml these equal; a test checks it). The
    field defaults of :class:`LearnerConfig` are the search's starting point."""
    if system not in SYSTEMS:
        raise ConfigError(f"unknown system {system!r}: choose one of {', '.join(SYSTEMS)}")
    return _CALIBRATED[system]()


_CALIBRATED = {
    # Candidate 26 of the search.
    "baseline": lambda: LearnerConfig(
        initial_output_weight=0.01,
        eligibility_decay=0.9,
        sigma=Schedule(0.1, 0.03, 1000.0),
    ),
    # Candidate 0: the starting point was the best set that keeps the claims.
    "direct": lambda: LearnerConfig(),
    # Candidate 31 of the search.
    "indexed": lambda: LearnerConfig(
        initial_output_weight=1.0,
        eligibility_decay=0.995,
        sigma=Schedule(0.1, 0.1 * 0.1, 300.0),  # end: the drawn fraction 0.1 of start
        alpha=Schedule(1.0, 0.1, 300.0),
        input_neighborhood=Schedule(1.0, 0.0, 100.0),
        output_neighborhood=Schedule(1.0, 0.0, 300.0),
        beta=Schedule(0.9, 0.0, 30.0),
    ),
}


@dataclass
class Config:
    """Everything a run needs besides system, size, case and seed."""

    learner: LearnerConfig = field(default_factory=LearnerConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    kinematic: KinematicConfig = field(default_factory=KinematicConfig)
    mujoco: MujocoConfig = field(default_factory=MujocoConfig)

    @classmethod
    def defaults(cls, system: str) -> "Config":
        return cls(learner=default_learner_config(system))

    @classmethod
    def load(cls, path: str | Path | None, system: str) -> "Config":
        """System defaults, overridden by the TOML file at ``path`` if given."""
        config = cls.defaults(system)
        if path is None:
            return config
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # (a BOM, as some editors write, is no error)
        except FileNotFoundError:
            raise ConfigError(f"config file not found: {path}") from None
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"cannot read config file {path}: {err}") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"malformed config file {path}: {err}") from None
        except RecursionError:  # arrays or tables nested thousands deep
            raise ConfigError(f"malformed config file {path}: nested too deeply") from None
        try:
            apply_overrides(config, data)
            validate(config)
        except ConfigError as err:
            raise ConfigError(f"{path}: {err}") from None
        return config

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Config":
        config = cls()
        apply_overrides(config, data)
        return config


def config_difference(theirs: object, mine: object) -> str:
    """Where two configs (:meth:`Config.to_dict`; ``theirs`` read from a
    file, and so anything) differ, as a clause to add to a refusal: ''
    if they agree, or its first three differing keys with both values."""
    if theirs == mine or not isinstance(theirs, dict):  # (not a config at all: no clause helps)
        return ""

    def flat(value: object, prefix: str) -> dict[str, object]:
        if not isinstance(value, dict):
            return {prefix: value}
        out: dict[str, object] = {}
        for key, item in value.items():
            out.update(flat(item, f"{prefix}.{key}" if prefix else str(key)))
        return out

    a, b = flat(theirs, ""), flat(mine, "")
    keys = sorted(k for k in a.keys() | b.keys() if a.get(k, "(none)") != b.get(k, "(none)"))
    if not keys:  # they differ in form only (an empty table): nothing to name
        return ""
    shown = [f"{k or 'it'} is {_shown(a.get(k, '(none)'))}, not {_shown(b.get(k, '(none)'))}" for k in keys[:3]]
    more = f", and {len(keys) - 3} more keys" if len(keys) > 3 else ""
    return f"; in its config {', '.join(shown)}{more}"


def _shown(value: object) -> str:
    return value if value == "(none)" else json.dumps(value)


def apply_overrides(obj: Any, data: dict[str, Any], prefix: str = "") -> None:
    """Set the dataclass ``obj``'s fields from ``data``, recursively, checking
    every key and type."""
    hints = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}
    for key, value in data.items():
        where = f"{prefix}{key}"
        if key not in names:
            raise ConfigError(f"unknown key '{where}'")
        kind = hints[key]
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"'{where}' must be a table, got {type(value).__name__}")
            apply_overrides(current, value, where + ".")
            continue
        setattr(obj, key, _checked(value, kind, where))


def _checked(value: Any, kind: Any, where: str) -> Any:
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:  # an integer of hundreds of digits
            raise ConfigError(f"'{where}' is out of range, got an integer of {len(str(value))} digits") from None
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind is bool and isinstance(value, bool):
        return value
    if kind is str and isinstance(value, str):
        return value
    want = getattr(kind, "__name__", str(kind))
    raise ConfigError(f"'{where}' must be {want}, got {type(value).__name__} {value!r}")


MAX_STEPS = 32767
"""The largest ``task.max_steps``: sweeps store trial lengths as 16-bit integers."""
MAX_WIDTH = 1000.0
"""The largest neighborhood width a schedule may take; any width at or above
a map's size (at most 100) already covers all of it."""
MAX_LOG_LENGTH = 1_000_000
"""The largest state log (entries); a log longer than ``task.max_steps`` is never filled."""
MAX_SCALE = 1e6
"""The largest initial weight, eligibility increment, gamma and sigma: far
past any value that means something, and small enough that no output
weight update can overflow to infinity (1e308 did, silently). The input
maps can: alpha * gamma far above 1 makes partition learning overshoot
(gamma 1000 overflows them), and their kernels cope with inf and NaN."""
MAX_SUBSTEPS = 10_000
"""The most kinematic sub-periods per control period (one is exact; the
tests compare with 256)."""
MAX_DISTANCE = 10_000.0
"""The largest start distance, inches."""
MAX_CONTROL_PERIOD = 60.0
"""The longest control period, seconds (the serial protocol sends it in
microseconds as a 32-bit count, which holds up to 4294 s)."""


def _positive(value: float, most: float = math.inf) -> bool:
    return math.isfinite(value) and 0 < value <= most


def validate(config: Config) -> None:
    """Reject values that type-check but make no sense. Every check is
    written so that NaN fails it, and infinities fail where they would
    overflow or stall a run (``tau`` alone may be ``inf``: a constant schedule)."""
    for message in problems(config):
        raise ConfigError(message)


def problems(config: Config) -> list[str]:
    """What :func:`validate` finds wrong, table by table."""
    return [*learner_problems(config.learner), *task_problems(config.task),
            *kinematic_problems(config.kinematic), *mujoco_problems(config.mujoco)]


def check(obj: Any, prefix: str = "") -> None:
    """What loading a file checks, for a :class:`Config` built in Python, or
    its ``learner.`` or ``kinematic.`` table (``prefix``): each value's type,
    as TOML loading checks it (an int stands for a float), then its range
    (:func:`validate`). The learner and the kinematic rig check theirs as
    they are made."""
    _check_types(obj, prefix)
    found = {"": problems, "learner.": learner_problems, "kinematic.": kinematic_problems}[prefix](obj)
    for message in found:
        raise ConfigError(message)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _check_types(obj: Any, prefix: str) -> None:
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        value, where = getattr(obj, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            _check_types(value, where + ".")
        elif not (hints[f.name] in (int, float) and _numpy_number(value, hints[f.name])):
            _checked(value, hints[f.name], where)


def _numpy_number(value: Any, kind: type) -> bool:
    """A numpy scalar that stands for a field of type ``kind`` (np.int64(4)
    for an int, np.float32(7) for a float): Python code builds these, a
    TOML file never does."""
    if isinstance(value, (bool, np.bool_)) or type(value).__module__ != "numpy":
        return False
    return isinstance(value, numbers.Integral if kind is int else numbers.Real)


def learner_problems(lc: LearnerConfig) -> list[str]:
    """What :func:`validate` finds wrong in the ``learner`` table."""
    checks = [
        (0.0 <= lc.eligibility_decay <= 1.0, "learner.eligibility_decay must be in [0, 1]",
         _got(lc.eligibility_decay)),
        *((_positive(getattr(lc, name), MAX_SCALE), f"learner.{name} must be positive and at most {MAX_SCALE:.0f}",
           _got(getattr(lc, name)))
          for name in ("eligibility_increment", "initial_output_weight", "initial_input_weight", "gamma")),
        (1 <= lc.log_every <= MAX_STEPS, f"learner.log_every must be in [1, {MAX_STEPS}]", _got(lc.log_every)),
        (1 <= lc.log_length <= MAX_LOG_LENGTH, f"learner.log_length must be in [1, {MAX_LOG_LENGTH}]",
         _got(lc.log_length)),
    ]
    for name in ("sigma", "alpha", "input_neighborhood", "output_neighborhood", "beta"):
        sched = getattr(lc, name)
        ends = _got(start=sched.start, end=sched.end)
        checks.append((sched.tau > 0, f"learner.{name}.tau must be positive", _got(sched.tau)))
        checks.append((0 <= sched.start < math.inf and 0 <= sched.end < math.inf,
                       f"learner.{name} must be non-negative and finite", ends))
        if name == "sigma":
            checks.append((sched.start <= MAX_SCALE and sched.end <= MAX_SCALE,
                           f"learner.sigma must be at most {MAX_SCALE:.0f}", ends))
        elif name in ("alpha", "beta"):  # a rate past 1 overshoots: beta mixes, alpha moves weights past the input
            checks.append((sched.start <= 1 and sched.end <= 1, f"learner.{name} must be in [0, 1]", ends))
        else:
            checks.append((sched.start <= MAX_WIDTH and sched.end <= MAX_WIDTH,
                           f"learner.{name} must be at most {MAX_WIDTH:g}", ends))
    return [f"{message}, {got}" for ok, message, got in checks if not ok]


def task_problems(tc: TaskConfig) -> list[str]:
    """What :func:`validate` finds wrong in the ``task`` table."""
    checks = [
        (_positive(tc.goal_radius), "task.goal_radius must be positive and finite", _got(tc.goal_radius)),
        (tc.goal_radius < tc.start_distance <= MAX_DISTANCE,
         f"task.start_distance must exceed task.goal_radius and be at most {MAX_DISTANCE:.0f}",
         _got(start_distance=tc.start_distance, goal_radius=tc.goal_radius)),
        (1 <= tc.max_steps <= MAX_STEPS, f"task.max_steps must be in [1, {MAX_STEPS}]", _got(tc.max_steps)),
        (_positive(tc.control_period, MAX_CONTROL_PERIOD),
         f"task.control_period must be positive and at most {MAX_CONTROL_PERIOD:.0f} s", _got(tc.control_period)),
        (math.isfinite(tc.speed) and tc.speed < 0, "task.speed must be negative and finite (in/s: the rig backs)",
         _got(tc.speed)),
        (0 < tc.steering_angle_deg < 90, "task.steering_angle_deg must be in (0, 90)", _got(tc.steering_angle_deg)),
    ]
    return [f"{message}, {got}" for ok, message, got in checks if not ok]


def kinematic_problems(kc: KinematicConfig) -> list[str]:
    """What :func:`validate` finds wrong in the ``kinematic`` table."""
    checks = [
        (1 <= kc.substeps <= MAX_SUBSTEPS, f"kinematic.substeps must be in [1, {MAX_SUBSTEPS}]", _got(kc.substeps)),
        (_positive(kc.wheelbase) and _positive(kc.trailer_length), "kinematic lengths must be positive and finite",
         _got(wheelbase=kc.wheelbase, trailer_length=kc.trailer_length)),
    ]
    return [f"{message}, {got}" for ok, message, got in checks if not ok]


def _got(*value: object, **values: object) -> str:
    """'got 2.0', or 'got start 1.5, end 0.1': the values a refusal quotes."""
    return "got " + (", ".join(f"{key} {v!r}" for key, v in values.items()) if values else repr(value[0]))
