"""The three learners: baseline, direct ICARL and indexed ICARL (spec section 2).

All three share one state layout and two compiled kernels, :func:`act` (one
time step) and :func:`learn` (the end of a trial), built from the equations in
``icarl.network``:

* **baseline**: two fixed 1-D maps whose weights are the centres of eta
  equal-width boxes per input; the winners' coordinates index the eta x eta
  output network. No state log, no partition learning, no cooperation.
* **direct**: one eta x eta map with 2-vector weights; its winner's
  coordinates pick the output neuron. Partition learning after failures,
  cooperation after every trial.
* **indexed**: two 1-D maps of eta scalar weights, winners' coordinates are
  (row, column) of the output neuron. Partition learning after failures,
  cooperation after every trial.

Inputs are divided by the case's bounds so the input space is [-1, 1]^2.

Direct ICARL's per-step winner search goes through a cache of candidate
neurons per square of the input space (``network.select_2d_cached``), which
picks the same neuron as the full search; the cache is derived from the
weights, so it is neither saved nor compared, and it is cleared whenever
they change.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from sim.jit import compiling, inline_step_kernel, kernel, step_kernel

from icarl import network
from icarl.config import SYSTEMS, Config, ConfigError, check, validate
from icarl.io import atomic_path, read_npz

BASELINE, DIRECT, INDEXED = 0, 1, 2
SYSTEM_CODES = {name: code for code, name in enumerate(SYSTEMS)}


class Params(NamedTuple):
    """The learner's constants in a form the compiled kernels take."""

    system: int
    size: int
    hitch_scale: float
    goal_scale: float
    increment: float
    decay: float
    gamma: float
    log_every: int
    sigma_start: float
    sigma_end: float
    sigma_tau: float
    alpha_start: float
    alpha_end: float
    alpha_tau: float
    win_start: float
    win_end: float
    win_tau: float
    wout_start: float
    wout_end: float
    wout_tau: float
    beta_start: float
    beta_end: float
    beta_tau: float


@step_kernel
def normalize(p: Params, hitch_angle: float, goal_angle: float) -> tuple[float, float]:
    """Divide the readings (radians) by the case's bounds: the input space is [-1, 1]^2."""
    return hitch_angle / p.hitch_scale, goal_angle / p.goal_scale


@inline_step_kernel
def select(p: Params, w_hitch: np.ndarray, w_goal: np.ndarray, w_grid: np.ndarray, x0: float, x1: float) -> int:
    """The output neuron that the normalized input (x0, x1) selects: the
    direct map's winner, or (hitch winner, goal winner) as (row, column)."""
    if p.system == DIRECT:
        return network.select_2d(w_grid, x0, x1)
    return network.select_1d(w_hitch, x0) * p.size + network.select_1d(w_goal, x1)


@kernel
def select_many(
    p: Params,
    w_hitch: np.ndarray,
    w_goal: np.ndarray,
    w_grid: np.ndarray,
    hitch_angles: np.ndarray,
    goal_angles: np.ndarray,
) -> np.ndarray:
    """:func:`select` at each reading pair (radians), without firing."""
    out = np.empty(hitch_angles.shape[0], dtype=np.int64)
    for i in range(hitch_angles.shape[0]):
        x0, x1 = normalize(p, hitch_angles[i], goal_angles[i])
        out[i] = select(p, w_hitch, w_goal, w_grid, x0, x1)
    return out


@inline_step_kernel
def act(
    p: Params,
    w_hitch: np.ndarray,
    w_goal: np.ndarray,
    w_grid: np.ndarray,
    v: np.ndarray,
    e: np.ndarray,
    e_time: np.ndarray,
    log: np.ndarray,
    cells: np.ndarray,
    counts: np.ndarray,
    powers: np.ndarray,
    t: int,
    hitch_angle: float,
    goal_angle: float,
) -> tuple[float, int]:
    """Step ``t`` of a trial: select, fire, log; return (output, neuron).
    Direct ICARL selects through its winner cache where it has one
    (``cells``, ``counts``: ``network.select_2d_cached``), which gives
    :func:`select`'s neuron. ``powers`` is the learner's table of the
    eligibility decay's powers (``network.decay_powers``)."""
    x0, x1 = normalize(p, hitch_angle, goal_angle)
    if counts.shape[0] > 0:
        k = network.select_2d_cached(w_grid, cells, counts, x0, x1)
    else:
        k = select(p, w_hitch, w_goal, w_grid, x0, x1)
    network.fire(e, e_time, k, t, p.increment, p.decay, powers)
    if p.system != BASELINE and t % p.log_every == 0:
        row = t // p.log_every
        if row < log.shape[0]:
            log[row, 0] = x0
            log[row, 1] = x1
    return v[k], k


@step_kernel
def learn(
    p: Params,
    w_hitch: np.ndarray,
    w_goal: np.ndarray,
    w_grid: np.ndarray,
    v: np.ndarray,
    e: np.ndarray,
    e_time: np.ndarray,
    log: np.ndarray,
    cells: np.ndarray,
    counts: np.ndarray,
    powers: np.ndarray,
    steps: int,
    success: bool,
    trial: int,
) -> None:
    """End of trial ``trial`` (0-based) after ``steps`` steps: output update,
    cooperation, partition learning; then clear the eligibilities (which the
    cooperation step uses as scratch space once the output update is done)."""
    network.settle(e, e_time, steps, p.decay, powers)
    signal = 1.0 if success else -1.0
    sigma = network.schedule(p.sigma_start, p.sigma_end, p.sigma_tau, trial)
    network.output_update(v, e, sigma, signal)
    if p.system != BASELINE:
        beta = network.schedule(p.beta_start, p.beta_end, p.beta_tau, trial)
        width = network.width_schedule(p.wout_start, p.wout_end, p.wout_tau, trial)
        network.smooth(v, p.size, width, beta, e)  # the eligibilities are spent: e is scratch
        if not success:
            count = min((steps + p.log_every - 1) // p.log_every, log.shape[0])
            if count > 0:
                alpha = network.schedule(p.alpha_start, p.alpha_end, p.alpha_tau, trial)
                rate = alpha * p.gamma / count
                win = network.width_schedule(p.win_start, p.win_end, p.win_tau, trial)
                if p.system == DIRECT:
                    network.partition_update_2d(w_grid, p.size, log, count, win, rate)
                    network.clear_cache(counts)
                else:
                    network.partition_update_1d(w_hitch, log[:, 0], count, win, rate)
                    network.partition_update_1d(w_goal, log[:, 1], count, win, rate)
    clear_trial(e, e_time)


@step_kernel
def clear_trial(e: np.ndarray, e_time: np.ndarray) -> None:
    e[:] = 0.0
    e_time[:] = 0


def _reading(value: object, name: str) -> float:
    """A reading for :meth:`Learner.act` as a float, or ``ValueError`` naming it."""
    given = np.asarray(value)
    if given.dtype.kind not in "iuf" or given.size != 1:
        raise ValueError(f"{name} reading must be one number (radians), got {value!r}")
    number = float(given.reshape(-1)[0])
    if not math.isfinite(number):
        raise ValueError(f"{name} reading is not finite: {number}")
    return number


_ARRAYS = ("w_hitch", "w_goal", "w_grid", "v", "e", "e_time", "log")
"""The learner's state: what is saved, copied and compared."""


def _winner_cache(system: str, size: int, w_grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An empty winner cache (``network.select_2d_cached``) for the direct
    map ``w_grid``, and a copy of the weights it stands for (see
    :meth:`Learner.check_cache`). It is derived from the weights, so it is
    not saved. Only direct ICARL of at least ``network.CACHE_MIN_NEURONS``
    neurons has one (others get empty arrays)."""
    neurons = size * size if system == "direct" else 0
    squares = network.CELLS * network.CELLS if neurons >= network.CACHE_MIN_NEURONS else 0
    return (np.zeros((squares, network.CELL_CAPACITY), dtype=np.int32),
            np.full(squares, network.UNBUILT, dtype=np.int32),
            w_grid.copy() if squares else np.zeros((0, 2)))


class Learner:
    """One learner (a run's state): input maps, output network, eligibilities,
    state log, and the trial counter T that drives the schedules.

    Use: :meth:`act` every step with the two readings; then
    :meth:`end_trial` with the success signal, or :meth:`abort_trial` when the
    trial could not be completed (no update).
    """

    def __init__(
        self,
        system: str,
        size: int,
        input_bounds: tuple[float, float],
        config: Config,
        rng: np.random.Generator,
    ) -> None:
        from icarl.run import MAX_SIZE, MIN_SIZE  # (icarl.run imports this module)

        if system not in SYSTEMS:
            raise ConfigError(f"unknown system {system!r}: choose one of {', '.join(SYSTEMS)}")
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not MIN_SIZE <= size <= MAX_SIZE:
            raise ConfigError(f"size must be a whole number in {MIN_SIZE}..{MAX_SIZE}, got {size!r}")
        bounds = tuple(input_bounds)
        if not _are_bounds(bounds):
            raise ConfigError(f"input_bounds must be two positive finite numbers (radians), got {input_bounds!r}")
        check(config.learner, "learner.")
        self.system = system
        self.size = int(size)
        self.input_bounds = (float(bounds[0]), float(bounds[1]))
        self.config = config
        self.trial = 0
        self.t = 0
        self.learning = True
        lc = config.learner
        n = size * size
        code = SYSTEM_CODES[system]
        empty = np.zeros(0)
        if code == BASELINE:
            # (2i + 1 - size) / size, not -1 + (2i + 1) / size: exactly antisymmetric
            # at every size, so a rule symmetric in the inputs reads the same off either half
            centres = (2.0 * np.arange(size) + 1.0 - size) / size
            self.w_hitch, self.w_goal = centres.copy(), centres.copy()
            self.w_grid = np.zeros((0, 2))
        elif code == INDEXED:
            r = lc.initial_input_weight
            self.w_hitch = rng.uniform(-r, r, size)
            self.w_goal = rng.uniform(-r, r, size)
            self.w_grid = np.zeros((0, 2))
        else:
            r = lc.initial_input_weight
            self.w_hitch, self.w_goal = empty.copy(), empty.copy()
            self.w_grid = rng.uniform(-r, r, (n, 2))
        v0 = lc.initial_output_weight
        self.v = rng.uniform(-v0, v0, n)
        self.v[self.v == 0.0] = v0  # sign(0) would freeze a weight
        self.e = np.zeros(n)
        self.e_time = np.zeros(n, dtype=np.int64)
        log_rows = 0 if code == BASELINE else lc.log_length
        self.log = np.zeros((log_rows, 2))
        self.cells, self.counts, self._cache_weights = _winner_cache(system, size, self.w_grid)
        self.params = make_params(system, size, self.input_bounds, config)
        with compiling():  # (the first kernel a process calls, often)
            self.powers = network.decay_powers(self.params.decay, network.POWERS)

    # -- the step-by-step interface -------------------------------------

    def act(self, hitch_angle: float, goal_angle: float) -> float:
        """Select and fire for one step on the two readings (radians: numbers,
        or arrays of one value such as a dm_control observation's); return
        the output value. A reading that is not a finite number raises
        ``ValueError`` and changes nothing: NaN would select a neuron, go
        into the state log and, at the next failure, turn the input map's
        weights to NaN for the rest of the run."""
        if not (isinstance(hitch_angle, float) and isinstance(goal_angle, float)
                and math.isfinite(hitch_angle) and math.isfinite(goal_angle)):
            hitch_angle, goal_angle = _reading(hitch_angle, "hitch_angle"), _reading(goal_angle, "goal_angle")
        if self.t == 0:
            self.check_cache()
        output, _ = act(self.params, *self.kernel_arrays(), self.t, hitch_angle, goal_angle)
        self.t += 1
        return float(output)

    def end_trial(self, success: bool) -> None:
        """Learn from the trial's signal (unless frozen) and start a new trial."""
        if self.learning:
            learn(self.params, *self.kernel_arrays(), self.t, bool(success), self.trial)
            self.trial += 1
            self.after_learning()
        else:
            clear_trial(self.e, self.e_time)
        self.t = 0

    def abort_trial(self) -> None:
        """Drop the trial: no update, the trial counter does not advance."""
        clear_trial(self.e, self.e_time)
        self.t = 0

    # -- read-only views for logging (they change no state) -----------

    def selected_neurons(self, hitch_angles: np.ndarray, goal_angles: np.ndarray) -> np.ndarray:
        """The output neuron each (hitch, goal) input (radians) would select
        now, by the same kernel :meth:`act` uses; nothing fires."""
        hitch = np.ascontiguousarray(hitch_angles, dtype=np.float64).ravel()
        goal = np.ascontiguousarray(goal_angles, dtype=np.float64).ravel()
        return select_many(self.params, self.w_hitch, self.w_goal, self.w_grid, hitch, goal)

    def eligibility_sum(self) -> float:
        """The sum of eligibilities as :meth:`end_trial` would see it now
        (traces decayed to the current step), computed on copies: call it
        before ``end_trial``, which clears them."""
        e, e_time = self.e.copy(), self.e_time.copy()
        network.settle(e, e_time, self.t, self.params.decay, self.powers)
        return float(e.sum())

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The state arrays, in the order of ``_ARRAYS``."""
        return tuple(getattr(self, name) for name in _ARRAYS)

    def check_cache(self) -> None:
        """Clear the winner cache if the direct map's weights are not those
        it was last checked against. :func:`learn` clears it when it moves
        them; this catches anything else that changes them between trials (a
        script rounding them to a compact format, a test setting them).
        Called at the start of every trial (:meth:`act` at step 0) and of
        every call of ``icarl.fast.run_fast_many``: change the weights
        between trials only."""
        if self.counts.shape[0] and not np.array_equal(self.w_grid, self._cache_weights):
            network.clear_cache(self.counts)
            self._cache_weights[...] = self.w_grid

    def after_learning(self) -> None:
        """After :func:`learn` has run (here, or in ``icarl.fast.run_fast_many``):
        it cleared the winner cache if it moved the weights, so the cache now
        stands for the weights as they are, and :meth:`check_cache` must
        compare with those. (Compared with the weights of an earlier check,
        weights a script set back to those would keep a cache built since for
        others.)"""
        if self.counts.shape[0]:
            self._cache_weights[...] = self.w_grid

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays :func:`act` and :func:`learn` take: the state (in the
        order of ``_ARRAYS``), then the winner cache, then the table of the
        decay's powers. Spelled out, as it runs every step of the interface
        path: the loop of :meth:`arrays` costs several times as much."""
        return (self.w_hitch, self.w_goal, self.w_grid, self.v, self.e, self.e_time, self.log,
                self.cells, self.counts, self.powers)

    # -- in memory: undoing a trial -------------------------------------

    def copy_state(self) -> tuple:
        """A copy of everything a trial changes, for :meth:`restore_state`."""
        return tuple(array.copy() for array in self.arrays()), self.trial, self.t

    def restore_state(self, state: tuple) -> None:
        """Put back a state from :meth:`copy_state` (in place: the arrays
        keep their identity)."""
        arrays, self.trial, self.t = state
        for mine, saved in zip(self.arrays(), arrays):
            mine[...] = saved
        network.clear_cache(self.counts)

    # -- persistence ----------------------------------------------------

    def save(self, path: str | Path, **extra: np.ndarray) -> None:
        """Write the whole state to ``path`` (.npz), atomically, with the
        arrays ``extra`` beside it (a checkpoint's progress), which
        :meth:`load` passes over."""
        if extra.keys() & {"meta", *_ARRAYS}:
            raise ValueError(f"an extra array may not be named as the learner's: {sorted(extra)}")
        meta = {
            "system": self.system,
            "size": self.size,
            "input_bounds": self.input_bounds,
            "trial": self.trial,
            "t": self.t,
            "learning": self.learning,
            "config": self.config.to_dict(),
        }
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **{name: getattr(self, name) for name in _ARRAYS}, **extra)

    @classmethod
    def load(cls, path: str | Path) -> "Learner":
        """Read a state written by :meth:`save`; raises ``ValueError`` if the
        file is missing pieces or is not a learner state: every value is
        checked, as a damaged one would otherwise be read past its array's
        end by the compiled kernels, or run on silently."""
        learner = cls.__new__(cls)
        try:
            # read_npz words a cut-short, empty or non-zip file for a user (numpy's advice is allow_pickle=)
            arrays = read_npz(path, ("meta", *_ARRAYS))
            meta = json.loads(str(arrays.pop("meta")))
            if not isinstance(meta, dict):
                raise ValueError(f"its meta is {type(meta).__name__}, not a table")
            if not isinstance(meta["config"], dict):
                raise ValueError(f"its config is {type(meta['config']).__name__}, not a table")
            config = Config.from_dict(meta["config"])
            validate(config)
            learner.system, learner.size = meta["system"], meta["size"]
            learner.input_bounds = _bounds(meta["input_bounds"])
            learner.trial, learner.t, learner.learning = meta["trial"], meta["t"], meta["learning"]
            for name in ("size", "trial", "t"):
                if type(getattr(learner, name)) is not int or getattr(learner, name) < 0:
                    raise ValueError(f"its {name} is {getattr(learner, name)!r}, not a count")
            if type(learner.learning) is not bool:
                raise ValueError(f"its learning is {learner.learning!r}, not true or false")
            from icarl.run import MAX_SIZE, MIN_SIZE  # (icarl.run imports this module)

            if not MIN_SIZE <= learner.size <= MAX_SIZE:
                raise ValueError(f"its size is {learner.size}, not in {MIN_SIZE}..{MAX_SIZE}")
            learner.config = config
            # a learner as this file says: every array must have its shape and type
            template = Learner(learner.system, learner.size, learner.input_bounds, config, np.random.default_rng(0))
            problem = _array_problem(template, arrays)
            if problem:
                raise ValueError(problem)
            learner.params, learner.powers = template.params, template.powers
        except FileNotFoundError:
            raise
        except (KeyError, TypeError, ValueError) as err:  # json's and Config's errors are ValueErrors
            raise ValueError(f"{path} is not a learner state: {err}") from None
        for name, value in arrays.items():
            setattr(learner, name, value)
        learner.cells, learner.counts, learner._cache_weights = _winner_cache(learner.system, learner.size,
                                                                              learner.w_grid)
        return learner


def _are_bounds(values: tuple | list) -> bool:
    """Whether ``values`` are input bounds: two positive finite numbers."""
    return len(values) == 2 and all(isinstance(b, (int, float, np.integer, np.floating)) and not isinstance(b, bool)
                                    and 0 < b < math.inf for b in values)


def _bounds(value: object) -> tuple[float, float]:
    """Input bounds read from a file (:func:`_are_bounds`)."""
    if not isinstance(value, list) or not _are_bounds(value):
        raise ValueError(f"its input_bounds are {value!r}, not two positive numbers")
    return float(value[0]), float(value[1])


def _array_problem(template: Learner, arrays: dict[str, np.ndarray]) -> str | None:
    """What is wrong with the state ``arrays`` of a learner shaped like
    ``template``, or ``None``."""
    for name in _ARRAYS:
        mine, theirs = getattr(template, name), arrays[name]
        if theirs.shape != mine.shape or theirs.dtype != mine.dtype:
            return f"array {name!r} is {theirs.dtype} {theirs.shape}, not {mine.dtype} {mine.shape}"
    # (the input maps may hold inf and NaN: a config may move them past any
    # bound, and their kernels cope; the output weights and traces may not)
    for name in ("v", "e"):
        if not np.isfinite(arrays[name]).all():
            return f"array {name!r} holds values that are not finite"
    if np.any(arrays["v"] == 0.0):
        return "array 'v' holds 0, which the learner never lets an output weight be"
    if np.any(arrays["e"] < 0.0) or np.any(arrays["e_time"] < 0):
        return "the eligibilities or their steps are negative"
    # (to a rounding: earlier versions placed the centres one ulp apart from now)
    if template.system == "baseline" and not (np.allclose(arrays["w_hitch"], template.w_hitch, rtol=0, atol=1e-12)
                                              and np.allclose(arrays["w_goal"], template.w_goal, rtol=0, atol=1e-12)):
        return "its baseline partition is not the fixed equal-width boxes"
    return None


def make_params(system: str, size: int, input_bounds: tuple[float, float], config: Config) -> Params:
    lc = config.learner
    return Params(
        system=SYSTEM_CODES[system],
        size=size,
        hitch_scale=float(input_bounds[0]),
        goal_scale=float(input_bounds[1]),
        increment=lc.eligibility_increment,
        decay=lc.eligibility_decay,
        gamma=lc.gamma,
        log_every=lc.log_every,
        sigma_start=lc.sigma.start,
        sigma_end=lc.sigma.end,
        sigma_tau=lc.sigma.tau,
        alpha_start=lc.alpha.start,
        alpha_end=lc.alpha.end,
        alpha_tau=lc.alpha.tau,
        win_start=lc.input_neighborhood.start,
        win_end=lc.input_neighborhood.end,
        win_tau=lc.input_neighborhood.tau,
        wout_start=lc.output_neighborhood.start,
        wout_end=lc.output_neighborhood.end,
        wout_tau=lc.output_neighborhood.tau,
        beta_start=lc.beta.start,
        beta_end=lc.beta.end,
        beta_tau=lc.beta.tau,
    )
