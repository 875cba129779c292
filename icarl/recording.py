"""Rerun recordings of runs: world, input space, scalars and readings.

A :class:`Recorder` streams one run into a ``.rrd`` file through a file sink
only: it never spawns a viewer and never opens a network port, so it works
headless, and the file is opened later with ``rerun FILE.rrd``. Each
recording carries an explicit application id (:data:`APPLICATION_ID`) and
recording id, and a stored default blueprint so it opens laid out.

**Timelines.** ``trial`` (sequence: the 0-based trial index, as in
``summary.json``), ``step`` (sequence: the run's time steps counted across
trials, so scrubbing runs through the whole run; step 0 of trial k is the one
after trial k-1's last) and ``sim_time`` (duration: ``step`` times the control
period).

**Entities** (``LABEL`` is ``rig`` in ``icarl train``; the fidelity command
logs two labels, e.g. ``kinematic`` and ``mujoco``, in two colours):

=====================================  =======================================
``world/goal``, ``world/goal/radius``  goal point and success circle (inches)
``world/LABEL/truck``, ``.../trailer`` outlines at every step (``icarl.outline``)
``world/LABEL/hitch``                  the hitch point at every step
``world/LABEL/trailer_path``           trailer reference point path so far
``angles/LABEL/hitch``, ``.../goal``   [reading, truth] per step, degrees
``input/partition/...``                the partition map after each trial
``input/response``                     output response map after each trial
``input/trajectory``                   the trial's readings (hitch, goal), deg
``scalars/...``                        success, success_rate, trial_length,
                                       eligibility_sum, once per trial
=====================================  =======================================

World coordinates are the rig's (inches, x right, y up); Rerun's 2-D views
draw y down, so ``world`` and ``input`` each carry a static y-flip transform
and the values logged under them are the true coordinates.

**Budget.** The run's process only buffers each trial's per-step data in
lists and hands it over, as numpy arrays, at the trial's end to a writer
process (a fresh interpreter on the other core: :mod:`icarl.recording_process`
runs :class:`icarl.recording_writer.Writer`), which does all the Rerun work:
each entity's rows of a trial become one chunk, built from numpy, and the
trial's chunks go to the file together.
``record_every`` keeps the world view and the per-step readings only for
every Nth trial (trials 0, N, 2N, ...); scalars, partition maps, the response
map and the input trajectory are kept for every trial.

**Crash safety.** The writer starts a flush of the file after every trial.
If the run is killed, the writer finishes what it was sent and closes the
file; if both are killed, the file still reads back up to the last flushed
trial (it lacks only the footer index that a clean close writes). The writer
can lag the run by some trials (most while it starts), and those are what
such a double kill loses.

**Resume.** A resumed ``icarl train --record`` keeps what was recorded: the
old file is set aside as ``PATH.before-resume``, the new recording starts
with its temporal data for the trials the checkpoint holds (later trials
are run again), and the set-aside file is removed once that copy is flushed
(:class:`Resume`). If the run dies before then, the next resume starts again
from the set-aside file. ``icarl train`` writes each periodic checkpoint
only once the writer has answered a sync sent after the checkpoint's last
trial (:meth:`Recorder.request_sync`), so the recording holds every trial
of the checkpoint. Only when the recording cannot keep up (its writer failed;
Ctrl-C a second time while the run waits for it) is the checkpoint written
without it; a resume then names the trials the earlier file lacks, in a
one-line warning. An earlier file cut off inside a message is carried over
as far as it reads; it, and one that cannot be read back at all, is kept
as ``PATH.unreadable`` (see :meth:`icarl.recording_writer.Writer._carry`).
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import json
import math
import os
import signal
import stat
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np
import pyarrow as pa

from icarl.errors import UserError
from icarl.io import check_output_file, unused_name
from icarl.learner import Learner
from icarl.outline import BodyGeometry
from icarl.recording_process import STOPS
from icarl.recording_writer import Resume, WriterSetup, salvage
from icarl.robot import Observation, Outcome, Rig
from icarl.task import Task
from icarl.trial import StepHook, TrialResult

APPLICATION_ID = "icarl-testbed"

RESPONSE_PIXELS = 64
"""Side of the output response map image, pixels (one selection per pixel)."""

POSITIVE_COLOUR = np.array([40, 110, 220], dtype=np.float64)  # output >= 0: steer +
NEGATIVE_COLOUR = np.array([220, 60, 40], dtype=np.float64)  # output < 0: steer -


def recording_id_for(kind: str, identity: dict) -> str:
    """The recording id of a ``kind`` run ("train", "fidelity") whose
    identity is ``identity`` (for training, ``icarl.train.run_identity``:
    what a resume must agree on). Its readable parts, then a digest of the
    whole identity: the same run gets the same id, and runs that differ in
    anything else (trials, config, numerics, model file) get different ids,
    so one is never replaced by, nor resumed into, the other's file."""
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:12]
    system, size, case, seed = (identity[key] for key in ("system", "size", "case", "seed"))
    sweep_run = identity.get("sweep_run")  # a run of a sweep has no seed of its own (icarl.train.SweepRun)
    seeding = f"seed{seed}" if sweep_run is None else f"sweepseed{sweep_run['sweep_seed']}-run{sweep_run['run']}"
    return f"{kind}-{system}-size{size}-case{case}-{seeding}-{identity.get('rig', 'both')}-{digest}"


def check_record_not_among(path: str | Path, directory: str | Path, names: Iterable[str]) -> None:
    """A one-line :class:`UserError` when ``path`` is one of the files
    ``names`` that a command writes in its output ``directory``: the command
    would write over the recording."""
    path = Path(path)
    # realpath, not resolve: a link loop at the name is no error here
    if path.name in names and os.path.realpath(path.parent) == os.path.realpath(directory):
        raise UserError(f"--record {path}: is one of the files this command writes in {directory}: "
                        "give another name, such as run.rrd")


def check_record_path(path: str | Path, recording_id: str | None = None, keep_unreadable: bool = False,
                      earlier_id: str | None = None) -> Path:
    """Fail early, with a one-line :class:`UserError`, when ``path`` cannot
    take a recording. The recording is streamed in place (not written
    atomically), because a crash must leave what was flushed readable. With
    ``recording_id``, a file at ``path`` that holds another recording is
    refused rather than overwritten (one of the same run may be replaced:
    the run is recomputed, identically). With ``keep_unreadable`` (a fresh
    recording is about to overwrite it), a file there that cannot be read
    back (cut inside a message when a run and its writer were killed) is
    kept as ``PATH.unreadable``, with a one-line warning, if it begins as a
    recording does or its name ends in ``.rrd``; any other such file is
    refused, as a name given by mistake. ``earlier_id`` is
    the id an earlier version of icarl gave this run (without the identity
    digest, so it cannot tell this run from others of other trials or
    config): such a file is neither refused nor carried over, but kept as
    ``PATH.earlier-version``, with a one-line warning."""
    path = Path(path)
    check_output_file(path, "--record", "run.rrd")
    # Opened to test it, a dangling link would create its target, and the
    # link itself would then be removed; a pipe would hang the command.
    existed = path.exists()
    if path.is_symlink() and not existed:
        raise UserError(f"--record {path}: is a symbolic link to nothing ({os.readlink(path)}): "
                        "give the file itself")
    mode = path.stat().st_mode if existed else 0
    if stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode):
        raise UserError(f"--record {path}: is a pipe or a socket: give a file name such as run.rrd")
    try:
        with open(path, "ab"):
            pass
    except OSError as err:
        raise UserError(f"--record {path}: cannot write: {err.strerror or err}") from None
    if not existed:
        path.unlink()  # the test leaves nothing behind if the command then stops on another error
        return path
    _wait_for_writer(path)
    if recording_id is None and not keep_unreadable:
        return path
    held = recording_ids(path)
    if earlier_id is not None and held == [earlier_id]:
        kept = _keep_aside(path, ".earlier-version", "holds a recording by an earlier version of icarl")
        print(f"icarl: warning: {path} holds a recording by an earlier version of icarl ({earlier_id}), whose "
              f"id cannot tell its run from others; kept as {kept}; a new recording starts", file=sys.stderr)
        return path
    if recording_id is not None and held is not None and held != [recording_id]:
        raise UserError(f"--record {path} holds another recording ({', '.join(held) or 'none'}): "
                        "give another path, or delete it")
    if keep_unreadable and held is None and path.stat().st_size > 0:
        if not _looks_like_a_recording(path):  # a slip of the pen (another flag's file), not one a kill cut short
            raise UserError(f"--record {path}: is a file that is not a recording: give an .rrd file name, "
                            "or delete it")
        kept = _keep_aside(path, ".unreadable", "cannot be read back as a recording")
        print(f"icarl: warning: {path} cannot be read back as a recording; kept as {kept}", file=sys.stderr)
    return path


RRD_MAGIC = b"RRF"
"""How a Rerun file begins (``RRF2`` in rerun-sdk 0.41), cut short or not."""


def _looks_like_a_recording(path: Path) -> bool:
    """Whether ``path``, which cannot be read back as a recording, may still
    be one (cut short by a kill): its name says so, or its first bytes."""
    if path.suffix.lower() == ".rrd":
        return True
    try:
        with open(path, "rb") as fh:
            return fh.read(len(RRD_MAGIC)) == RRD_MAGIC
    except OSError:
        return False


def _keep_aside(path: Path, suffix: str, what: str) -> Path:
    """Move the ``--record`` file ``path``, which ``what``, to the first free
    name ``PATH{suffix}`` (:func:`icarl.io.unused_name`) and return it; a
    :class:`UserError` if its folder takes no renames."""
    kept = unused_name(path.with_name(path.name + suffix))
    try:
        path.replace(kept)
    except OSError as err:
        raise UserError(f"--record {path} {what}, and cannot be kept aside as {kept.name}: "
                        f"{err.strerror or err}; move it, or give another path") from None
    return kept


WRITER_WAIT_S = 30.0
"""How long a run waits for an earlier writer that is still finishing a file
at its ``--record`` path (after Ctrl-C, a run stops before its writer does)."""


def _wait_for_writer(path: Path) -> None:
    """Return once no writer holds ``path`` (each holds a lock on its file
    while it lives); a :class:`UserError` after :data:`WRITER_WAIT_S`."""
    deadline = time.monotonic() + WRITER_WAIT_S
    said = False
    try:
        fh = open(path, "rb")
    except OSError:  # unreadable: no writer of ours has it (and the next checks say why)
        return
    with fh:
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return  # closing the file releases it
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise UserError(f"--record {path} is still being written by an earlier run's writer "
                                    f"after {WRITER_WAIT_S:.0f} s: wait for it, or give another path") from None
                if not said:
                    print(f"icarl: waiting for an earlier run's writer to finish {path}", file=sys.stderr)
                    said = True
                time.sleep(0.1)


def recording_ids(path: Path) -> list[str] | None:
    """The recording ids in the ``.rrd`` file at ``path``, sorted; ``None``
    if it is empty or cannot be read as a recording."""
    if path.stat().st_size == 0:
        return None
    try:
        return sorted(entry.recording_id for entry in _reader(path).recordings())
    except Exception:  # rerun reports a bad file in several exception types
        return None


def check_record_every(every: int) -> int:
    if every < 1:
        raise UserError(f"--record-every must be at least 1, got {every}")
    return every


@dataclass
class Track:
    """One rig's per-step data during one trial: the readings the learner
    saw and the ground-truth pose, buffered until the trial ends."""

    label: str
    steps: list[int] = field(default_factory=list)
    readings: list[tuple[float, float]] = field(default_factory=list)
    poses: list[tuple[float, ...]] = field(default_factory=list)
    truth: list[tuple[float, float]] = field(default_factory=list)

    def record(self, obs: Observation, rig: Rig | None) -> None:
        """Add one observation; with ``rig``, also its ground-truth pose and
        the true hitch and goal angles."""
        self.steps.append(obs.step)
        self.readings.append((obs.hitch_angle, obs.goal_angle))
        if rig is not None:
            pose = rig.pose()
            self.poses.append(pose)
            self.truth.append((pose.hitch_angle, pose.goal_angle))

    def clear(self) -> None:
        self.steps.clear()
        self.readings.clear()
        self.poses.clear()
        self.truth.clear()

    @property
    def pose_array(self) -> np.ndarray:
        return np.asarray(self.poses, dtype=np.float64).reshape(-1, 8)

    @property
    def reading_array(self) -> np.ndarray:
        return np.asarray(self.readings, dtype=np.float64).reshape(-1, 2)


class Recorder:
    """Streams one run into a ``.rrd`` file (see the module docstring).

    Training (``icarl train``)::

        hook = recorder.trial_hook(rig)            # before each trial
        result = run_trial(rig, learner, task, initial, on_step=hook)
        recorder.end_trial(result)                 # after the learner learned

    Two rigs overlaid (``icarl fidelity``): record each rig's observations
    into its own :class:`Track` (``track.record(obs, rig)`` every step) and
    call :meth:`log_world` with both after each trial.

    The run's process only buffers: each trial's data goes, as numpy arrays,
    to a writer process that does the Rerun logging and flushes the file
    after every trial, on another core. A run killed outright (SIGKILL)
    leaves the writer to finish what it was sent and close the file.
    """

    def __init__(
        self,
        path: str | Path,
        task: Task,
        *,
        recording_id: str,
        learner: Learner | None = None,
        labels: Sequence[str] = ("rig",),
        geometry: BodyGeometry | None = None,
        record_every: int = 1,
        application_id: str = APPLICATION_ID,
        world: bool = True,
        resume: Resume | None = None,
    ) -> None:
        self.path = check_record_path(path, recording_id, keep_unreadable=resume is None)
        self.task = task
        self.learner = learner
        self.record_every = check_record_every(record_every)
        self.world = world  # False for a rig without ground truth (a serial robot)
        self.labels = tuple(labels)
        self.trial = 0 if resume is None else len(resume.outcomes)
        self.next_step = 0 if resume is None else sum(resume.observations)
        self._track = Track(self.labels[0])
        self._world_trial = True
        self._eligibility_sum = math.nan
        setup = WriterSetup(
            path=str(self.path), application_id=application_id, recording_id=recording_id, labels=self.labels,
            geometry=geometry or BodyGeometry(), goal_radius=task.config.goal_radius,
            control_period=task.config.control_period, start_distance=task.config.start_distance,
            learner=None if learner is None else _learner_shape(learner), resume=resume,
            response_pixels=RESPONSE_PIXELS,
        )
        # A fresh interpreter, not multiprocessing: forking a process with
        # threads is unsafe, and multiprocessing's spawn re-runs the caller's
        # __main__ script, which breaks scripts without a main guard.
        from_parent, to_child = os.pipe()  # (read end, write end)
        from_child, to_parent = os.pipe()
        _widen(to_child)
        with _stops_blocked():
            self._writer = subprocess.Popen(
                [sys.executable, "-c", "from icarl.recording_process import main; "
                 f"main({from_parent}, {to_parent}, capture_log={'RUST_LOG' not in os.environ})"],
                pass_fds=(from_parent, to_parent), stdin=subprocess.DEVNULL,
                # one thread is all the writer's numpy needs (idle BLAS threads would spin on the
                # run's cores); the SDK's own errors would repeat the one line the run reports
                env={"RUST_LOG": "error", **os.environ, "OPENBLAS_NUM_THREADS": "1"},
            )
        os.close(from_parent)
        os.close(to_parent)
        self._conn = Connection(to_child, readable=False)
        self._replies = Connection(from_child, writable=False)
        self._closed = False
        self._failure: UserError | None = None  # the first failure of the writer, once found
        self._requested = self._answered = 0  # sync requests sent, and answered
        self._send(setup)

    # -- training -----------------------------------------------------------

    def world_trial(self, trial: int) -> bool:
        """Whether trial ``trial`` keeps its per-step data (every Nth trial):
        the world view and the true angles where the rig reports ground
        truth, the readings on any rig."""
        return trial % self.record_every == 0

    def trial_hook(self, rig: Rig) -> StepHook:
        """The ``on_step`` hook for the next trial of ``icarl train``."""
        self._track.clear()
        self._world_trial = self.world_trial(self.trial)
        self._eligibility_sum = math.nan
        track, learner = self._track, self.learner
        steps, readings, poses, truth = track.steps, track.readings, track.poses, track.truth
        world = self._world_trial and self.world

        def on_step(obs: Observation) -> None:
            # Track.record spelled out: this runs every step.
            steps.append(obs.step)
            readings.append((obs.hitch_angle, obs.goal_angle))
            if world:
                pose = rig.pose()
                poses.append(pose)
                truth.append((pose.hitch_angle, pose.goal_angle))
            if obs.outcome is not Outcome.RUNNING and learner is not None:
                # run_trial calls end_trial after this hook returns, and
                # end_trial clears the eligibilities: read them now.
                self._eligibility_sum = learner.eligibility_sum()

        return on_step

    def end_trial(self, result: TrialResult) -> None:
        """Log the trial just run (after the learner has learned from it);
        the writer flushes it to the file; the timelines move on."""
        track = self._track
        if self._world_trial:
            self.log_world(self.trial, [track], advance=False)
        self.log_learner(self.trial, result, track.reading_array, self._eligibility_sum)
        self._advance(len(track.steps))

    # -- the pieces, also for other commands --------------------------------

    def log_world(self, trial: int, tracks: Sequence[Track], advance: bool = True) -> None:
        """World view and readings of one trial, one :class:`Track` per rig,
        each label in its own colour (:func:`colour_for`); the goal comes from
        the first track. With ``advance`` the trial is finished too (flushed;
        the timelines move on)."""
        data = [(t.label, np.asarray(t.steps, dtype=np.int64), t.reading_array, t.pose_array,
                 np.asarray(t.truth, dtype=np.float64).reshape(-1, 2)) for t in tracks]
        self._send(("world", trial, self.next_step, data))
        if advance:
            self._advance(max(len(t.steps) for t in tracks))

    def log_learner(self, trial: int, result: TrialResult, readings: np.ndarray, eligibility_sum: float) -> None:
        """Scalars, partition map, response map and input trajectory of one
        trial, at its last step, from the learner as it is now."""
        learner = self.learner
        state = None
        if learner is not None:  # copies: the learner goes on changing
            state = (learner.w_hitch.copy(), learner.w_goal.copy(), learner.w_grid.copy(), response_map(learner))
        self._send(("learner", trial, self.next_step + result.steps, int(result.outcome),
                    result.steps, np.asarray(readings, dtype=np.float64), float(eligibility_sum), state))

    def request_sync(self) -> int:
        """Ask the writer to flush everything sent so far and to say when it
        has; return the request's number (1, 2, ...) for :meth:`synced`."""
        self._send(("sync",))
        self._requested += 1
        return self._requested

    def synced(self) -> int:
        """How many sync requests the writer has answered so far, in order
        (:meth:`request_sync`); waits for nothing. :class:`UserError` if the
        writer failed."""
        self._check()
        try:
            while self._replies.poll():
                self._reply(self._replies.recv())
        except (EOFError, OSError):
            self._writer_gone()
        return self._answered

    def sync(self) -> None:
        """Return once the writer has written and flushed everything sent so
        far (however long a backlog takes, while the writer lives)."""
        self.wait_synced(self.request_sync())

    def wait_synced(self, wanted: int) -> None:
        """Return once the writer has answered sync request ``wanted``
        (:meth:`request_sync`); :class:`UserError` if the writer failed."""
        try:
            while self._answered < wanted:
                if self._replies.poll(1.0):
                    self._reply(self._replies.recv())
                elif self._writer.poll() is not None:
                    break
        except (EOFError, OSError):
            pass
        if self._answered < wanted:
            self._writer_gone()

    def close(self, wait: bool = True) -> None:
        """Tell the writer to write everything and close the file (with its
        footer index), and wait until it has: :class:`UserError` if the
        writer failed. With ``wait`` false (the run was interrupted), return
        at once: the writer finishes the file on its own."""
        if self._closed:
            return
        self._closed = True
        try:
            self._conn.send(("close",))
        except (BrokenPipeError, OSError):
            pass
        self._conn.close()
        if not wait:
            return
        try:
            if self._writer.wait() != 0:  # (a writer that reports an error exits with status 1)
                self._writer_gone()
        finally:
            self._replies.close()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type: type | None, exc: BaseException | None, *rest: object) -> None:
        try:
            # after Ctrl-C the run stops now (the checkpoint is saved), and the writer finishes alone
            self.close(wait=not (exc_type is not None and issubclass(exc_type, KeyboardInterrupt)))
        except UserError:
            if exc_type is None:
                raise
        if exc_type is not None and self._failure is not None and exc is not self._failure:
            # another error is on its way out and is the one to report; the recording's goes first
            print(f"icarl: {self._failure}", file=sys.stderr)

    # -- internals ----------------------------------------------------------

    def _fail(self, detail: str) -> None:
        """Raise the recording's failure: the first one, whatever is asked
        after it (a dead writer is found again by every later call, with
        less to say)."""
        if self._failure is None:
            self._failure = UserError(f"recording {self.path}: {detail}")
        raise self._failure

    def _check(self) -> None:
        if self._failure is not None:
            raise self._failure

    def _reply(self, reply: tuple[str, str]) -> None:
        kind, text = reply
        if kind == "synced":
            self._answered += 1
        elif kind == "error":
            self._fail(text)

    def _writer_gone(self) -> None:
        status = self._writer.wait()
        self._fail(self._writer_error() or f"writer exited with status {status}")

    def _advance(self, observations: int) -> None:
        self._send(("flush",))
        self.trial += 1
        self.next_step += observations

    def _send(self, message: tuple) -> None:
        self._check()
        try:
            self._conn.send(message)
        except (BrokenPipeError, OSError):
            try:
                status = f"exited with status {self._writer.wait(timeout=30)}"
            except subprocess.TimeoutExpired:
                status = "closed its pipe but has not exited"
            self._fail(self._writer_error() or f"writer {status}")

    def _writer_error(self) -> str:
        try:
            while self._replies.poll():
                kind, text = self._replies.recv()
                if kind == "error":
                    return text
        except (EOFError, OSError):
            pass
        return ""


PIPE_BYTES = 1 << 20
"""The pipe to the writer is widened to this (Linux's default limit for a
user), from 64 KiB (under two trials: one takes about 40 KB at the
defaults), so that the run does not wait while the writer's interpreter
starts (its inbox thread then drains the pipe: :mod:`icarl.recording_process`)."""


@contextlib.contextmanager
def _stops_blocked() -> Iterator[None]:
    """Hold :data:`STOPS` back in this thread while the writer is
    started: it inherits them blocked, and they stay so until its ``main``
    ignores them. Without this a Ctrl-C in its first tenth of a second
    (its interpreter starting) killed it, and the recording lost the
    trials of a resume. Here they are only held: they reach the run as
    soon as the writer is started."""
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, STOPS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def _widen(fd: int) -> None:
    try:
        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except (AttributeError, OSError):  # not Linux, or a lower limit: the default pipe works, only slower
        pass


def _learner_shape(learner: Learner) -> dict:
    return {"size": learner.size, "input_bounds": tuple(learner.input_bounds),
            "direct": bool(learner.w_grid.shape[0])}


def response_map(learner: Learner, pixels: int = RESPONSE_PIXELS) -> np.ndarray:
    """An RGB image (pixels x pixels) over the input space: row 0 is the top
    (goal angle = +bound), column 0 the left (hitch angle = -bound). Each
    pixel shows the output neuron its centre selects (by the learner's own
    selection kernel): blue for output >= 0 (steer +), red for < 0, paler
    the smaller |output| is relative to the largest."""
    hb, gb = learner.input_bounds
    centres = (np.arange(pixels) + 0.5) / pixels * 2.0 - 1.0
    hitch = centres * hb
    goal = -centres * gb
    hh, gg = np.meshgrid(hitch, goal)  # [row, col]
    neurons = learner.selected_neurons(hh.ravel(), gg.ravel()).reshape(pixels, pixels)
    v = learner.v[neurons]
    peak = float(np.max(np.abs(learner.v))) or 1.0
    strength = (np.abs(v) / peak)[..., None]
    hue = np.where((v >= 0.0)[..., None], POSITIVE_COLOUR, NEGATIVE_COLOUR)
    image = 255.0 - strength * (255.0 - hue)
    return np.round(image).astype(np.uint8)


# -- reading back ------------------------------------------------------------

TIMELINES = ("trial", "step", "sim_time")


def entity_paths(path: str | Path) -> set[str]:
    """Every entity path in the recording at ``path`` (one cut off inside a
    message: up to the cut, as :func:`read_entity`)."""
    return _read_salvaging(path, lambda readable: {chunk.entity_path for chunk in _chunks(readable)})


_SALVAGED: dict[tuple[str, int, int], Path | None] = {}
"""Salvaged copies of cut recordings, by (path, mtime, size): the readers
here are called many times on one file (``scripts/recording_figure.py``)."""


@functools.cache
def _salvage_dir() -> tempfile.TemporaryDirectory:
    """Where the salvaged copies go; removed when the process exits."""
    return tempfile.TemporaryDirectory(prefix="icarl-salvaged-")


def _read_salvaging(path: str | Path, read):
    """``read(path)``; if rerun's reader cannot decode the file (cut off
    inside a message), ``read`` of a copy of what decodes
    (:func:`icarl.recording_writer.salvage`, made once per file); if nothing
    of it decodes, the reader's own error."""
    try:
        return read(path)
    except RuntimeError as err:  # rerun's reader, on a frame it cannot decode
        stat = Path(path).stat()
        key = (str(Path(path).resolve()), stat.st_mtime_ns, stat.st_size)
        if key not in _SALVAGED:
            copy = Path(_salvage_dir().name) / f"{len(_SALVAGED)}.rrd"
            _SALVAGED[key] = copy if salvage(Path(path), copy) else None
        if _SALVAGED[key] is not None:
            try:
                return read(_SALVAGED[key])
            except Exception:  # nothing of it decodes as a recording: the reader's own error says more
                pass
        raise err


def _chunks(path: str | Path):
    """The chunks of the recording at ``path``, as rerun's reader streams them."""
    return _reader(path).stream()


def _reader(path: str | Path):
    """Rerun's reader of the ``.rrd`` file at ``path``, without its warning
    for a file that lacks its footer (as a killed run leaves it)."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        return RrdReader(path)


def read_entity(path: str | Path, entity: str, static: bool = False) -> list[dict]:
    """The rows logged to ``entity`` (e.g. ``/world/rig/trailer_path``) in
    the recording at ``path``, ordered by (trial, step): each a dict of the
    timelines (``trial``, ``step``; ``sim_time`` in seconds) and the component
    columns by name (``"LineStrips2D:strips"``, ...), as Python lists. With
    ``static`` the static rows instead (no timelines). A file that a killed
    run left without its footer reads in full; one cut off inside a message
    (its writer killed mid-write), which rerun's reader refuses as a whole,
    reads up to the cut, from a copy of what decodes
    (:func:`icarl.recording_writer.salvage`). The leading ``/`` of
    ``entity`` may be left out, as the entity tables of docs/recording.md
    write the names."""
    entity = entity if entity.startswith("/") else "/" + entity
    return _read_salvaging(path, lambda readable: _read_entity(readable, entity, static))


def _read_entity(path: str | Path, entity: str, static: bool) -> list[dict]:
    rows: list[dict] = []
    for chunk in _chunks(path):
        if chunk.entity_path != entity or chunk.is_static != static:
            continue
        batch = chunk.to_record_batch()
        columns: dict[str, list] = {}
        for name in batch.schema.names:
            column = batch.column(name)
            if name == "sim_time":
                columns[name] = [ns / 1e9 for ns in column.cast(pa.int64()).to_pylist()]
            elif not name.startswith(("rerun.controls.", "log_")):  # row ids, wall-clock timelines
                columns[name] = column.to_pylist()
        for i in range(batch.num_rows):
            rows.append({name: values[i] for name, values in columns.items()})
    rows.sort(key=lambda row: (row.get("trial", 0), row.get("step", 0)))
    return rows
