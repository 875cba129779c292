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
process (a fresh interpreter on the other core), which does all the Rerun
work and sends per-step data as columns (``send_columns``).
``record_every`` keeps the world view and the per-step readings only for
every Nth trial (trials 0, N, 2N, ...); scalars, partition maps, the response
map and the input trajectory are kept for every trial.

**Crash safety.** The writer starts a flush of the file after every trial
(and waits for a complete one before each checkpoint). If the run is
killed, the writer finishes what it was sent and closes the file; if both
are killed, the file still reads back up to the last flushed trial, which
may be a trial or two short of the last finished one (it lacks only the
footer index that a clean close writes).

**Resume.** A resumed ``icarl train --record`` keeps what was recorded: the
old file is set aside as ``PATH.before-resume``, the new recording starts
with its temporal data for the trials the checkpoint holds (later trials
are run again), and the set-aside file is removed once that copy is flushed
(:class:`Resume`). If the run dies before then, the next resume starts again
from the set-aside file. ``icarl train`` syncs with the writer before each
checkpoint, so the recording never holds fewer trials than the checkpoint.
An earlier file that cannot be read back is kept as ``PATH.unreadable``
(see :meth:`_Writer._carry`).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Sequence

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import rerun as rr
import rerun.blueprint as rrb

from icarl.errors import UserError
from icarl.io import check_output_file
from icarl.learner import Learner
from icarl.metrics import ULTIMATE_WINDOW, rolling_rate
from icarl.outline import BodyGeometry, circle, outlines, pose_row
from icarl.robot import Observation, Outcome, Rig
from icarl.task import Task
from icarl.trial import StepHook, TrialResult

APPLICATION_ID = "icarl-testbed"

RESPONSE_PIXELS = 64
"""Side of the output response map image, pixels (one selection per pixel)."""

PATH_EVERY = 20
"""The growing trailer path is logged every this many steps (1 s of sim
time) and at the trial's last step: its points are re-sent each time, so
logging it every step would grow the file with the square of the trial length."""

COLOURS: dict[str, tuple[int, int, int]] = {
    "rig": (40, 110, 220),
    "kinematic": (40, 110, 220),
    "mujoco": (230, 120, 20),
}
"""Rig colours by label; unknown labels cycle through :data:`_SPARE`."""
_SPARE = ((30, 160, 70), (160, 60, 200), (200, 40, 60))
GOAL_COLOUR = (20, 160, 60)
TWIST_COLOUR = (220, 30, 30)
BOUNDARY_COLOUR = (90, 90, 90)
POSITIVE_COLOUR = np.array([40, 110, 220], dtype=np.float64)  # output >= 0: steer +
NEGATIVE_COLOUR = np.array([220, 60, 40], dtype=np.float64)  # output < 0: steer -
_FLIP_Y = rr.Transform3D(scale=[1.0, -1.0, 1.0])


def colour_for(label: str, index: int = 0) -> tuple[int, int, int]:
    return COLOURS.get(label, _SPARE[index % len(_SPARE)])


def recording_id_for(system: str, size: int, case: int, seed: int, rig: str) -> str:
    """The recording id of a training run: the same run gets the same id."""
    return f"train-{system}-size{size}-case{case}-seed{seed}-{rig}"


def check_record_path(path: str | Path) -> Path:
    """Fail early, with a one-line :class:`UserError`, when ``path`` cannot
    take a recording. The recording is streamed in place (not written
    atomically), because a crash must leave what was flushed readable."""
    path = Path(path)
    check_output_file(path, "--record", "run.rrd")
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as err:
        raise UserError(f"--record {path}: cannot write: {err.strerror or err}") from None
    if not existed:
        path.unlink()  # the test leaves nothing behind if the command then stops on another error
    return path


@dataclass(frozen=True)
class Resume:
    """Where a resumed run's recording picks up: the file of the earlier
    recording (``None``: nothing to carry over), and the run's finished
    trials: their successes (1/0) and the observations each took (steps + 1)."""

    previous: str | None
    successes: tuple[int, ...]
    observations: tuple[int, ...]

    @staticmethod
    def aside(path: Path) -> Path:
        """Where ``path``'s earlier recording waits while a resume copies it."""
        return path.with_name(path.name + ".before-resume")

    @classmethod
    def set_aside(cls, path: Path, outcomes: Sequence[Outcome], lengths: Sequence[int]) -> "Resume":
        """Move ``path``'s recording aside (unless an earlier resume that died
        already did) and describe the finished trials."""
        previous = cls.aside(path)
        if not previous.exists():
            if path.exists() and path.stat().st_size > 0:
                path.replace(previous)
            else:
                previous = None
        return cls(None if previous is None else str(previous),
                   tuple(int(o is Outcome.SUCCESS) for o in outcomes), tuple(n + 1 for n in lengths))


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
            self.poses.append(pose_row(pose))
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


def blueprint(labels: Sequence[str] = ("rig",), learner: bool = True, extent: float = 72.0) -> rrb.Blueprint:
    """The stored default layout: world and readings on the left; input
    space and scalars on the right. It opens on the ``trial`` timeline at the
    last trial (each trial's end state); switch to ``step`` or ``sim_time``
    to replay a trial step by step. ``extent`` (inches, the start distance)
    frames the world view: every trial starts at the origin with the goal
    that far away."""
    span = [-extent - 24.0, extent + 24.0]
    world = rrb.Spatial2DView(name="World (top-down, inches)", origin="/", contents=["+ /world/**"],
                              visual_bounds=rrb.VisualBounds2D(x_range=span, y_range=span))
    # On the step timeline, the readings views show the last 600 steps (30 s).
    recent = rrb.VisibleTimeRange("step", start=rrb.TimeRangeBoundary.cursor_relative(seq=-600),
                                  end=rrb.TimeRangeBoundary.cursor_relative())
    angles = [
        rrb.TimeSeriesView(name=f"{name} angle, {label} (deg): reading, truth", origin=f"/angles/{label}/{name}",
                           time_ranges=recent)
        for label in labels
        for name in ("hitch", "goal")
    ]
    time_panel = rrb.TimePanel(timeline="trial", play_state="following", state="collapsed")
    if not learner:
        return rrb.Blueprint(rrb.Horizontal(world, rrb.Vertical(*angles), column_shares=[3, 2]), time_panel,
                             collapse_panels=True)
    inputs = rrb.Spatial2DView(name="Input space (hitch x goal, degrees)", origin="/", contents=["+ /input/**"])
    scalars = rrb.Vertical(
        rrb.TimeSeriesView(name="Success and rolling success rate", origin="/scalars",
                           contents=["+ /scalars/success", "+ /scalars/success_rate"]),
        rrb.TimeSeriesView(name="Trial length (steps)", origin="/scalars/trial_length"),
        rrb.TimeSeriesView(name="Sum of eligibilities at trial end", origin="/scalars/eligibility_sum"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(world, rrb.Tabs(*angles), row_shares=[3, 1]),
            rrb.Vertical(inputs, scalars, row_shares=[1, 1]),
            column_shares=[1, 1],
        ),
        time_panel,
        collapse_panels=True,
    )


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
        self.path = check_record_path(path)
        self.task = task
        self.learner = learner
        self.record_every = check_record_every(record_every)
        self.world = world  # False for a rig without ground truth (a serial robot)
        self.labels = tuple(labels)
        self.trial = 0 if resume is None else len(resume.successes)
        self.next_step = 0 if resume is None else sum(resume.observations)
        self._track = Track(self.labels[0])
        self._world_trial = True
        self._eligibility_sum = math.nan
        setup = _WriterSetup(
            path=str(self.path), application_id=application_id, recording_id=recording_id, labels=self.labels,
            geometry=geometry or BodyGeometry(), goal_radius=task.config.goal_radius,
            control_period=task.config.control_period, start_distance=task.config.start_distance,
            learner=None if learner is None else _learner_shape(learner), resume=resume,
        )
        # A fresh interpreter, not multiprocessing: forking a process with
        # threads is unsafe, and multiprocessing's spawn re-runs the caller's
        # __main__ script, which breaks scripts without a main guard.
        from_parent, to_child = os.pipe()  # (read end, write end)
        from_child, to_parent = os.pipe()
        self._writer = subprocess.Popen(
            [sys.executable, "-c", f"from icarl.recording import _writer_main; _writer_main({from_parent}, {to_parent})"],
            pass_fds=(from_parent, to_parent), stdin=subprocess.DEVNULL,
        )
        os.close(from_parent)
        os.close(to_parent)
        self._conn = Connection(to_child, readable=False)
        self._replies = Connection(from_child, writable=False)
        self._closed = False
        self._send(setup)

    # -- training -----------------------------------------------------------

    def world_trial(self, trial: int) -> bool:
        """Whether trial ``trial`` keeps its world view (every Nth trial)."""
        return self.world and trial % self.record_every == 0

    def trial_hook(self, rig: Rig) -> StepHook:
        """The ``on_step`` hook for the next trial of ``icarl train``."""
        self._track.clear()
        self._world_trial = self.world_trial(self.trial)
        self._eligibility_sum = math.nan
        track, learner = self._track, self.learner
        steps, readings, poses, truth = track.steps, track.readings, track.poses, track.truth
        world = self._world_trial

        def on_step(obs: Observation) -> None:
            # Track.record spelled out: this runs every step.
            steps.append(obs.step)
            readings.append((obs.hitch_angle, obs.goal_angle))
            if world:
                pose = rig.pose()
                poses.append(pose_row(pose))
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
        self._send(("learner", trial, self.next_step + result.steps, int(result.outcome is Outcome.SUCCESS),
                    result.steps, np.asarray(readings, dtype=np.float64), float(eligibility_sum), state))

    def sync(self) -> None:
        """Return once the writer has written and flushed everything sent so
        far (however long a backlog takes, while the writer lives). ``icarl
        train`` calls this before each checkpoint, so that the recording never
        lags behind what a resume will start from."""
        self._send(("sync",))
        try:
            while True:
                if self._replies.poll(1.0):
                    kind, text = self._replies.recv()
                    if kind == "synced":
                        return
                    if kind == "error":
                        raise UserError(f"recording {self.path}: {text}")
                elif self._writer.poll() is not None:
                    break
        except (EOFError, OSError):
            pass
        status = self._writer.wait()
        raise UserError(f"recording {self.path}: {self._writer_error() or f'writer exited with status {status}'}")

    def close(self) -> None:
        """Wait for the writer to write everything and close the file (with
        its footer index); :class:`UserError` if the writer failed."""
        if self._closed:
            return
        self._closed = True
        try:
            self._conn.send(("close",))
        except (BrokenPipeError, OSError):
            pass
        self._conn.close()
        status = self._writer.wait()
        error = self._writer_error()
        self._replies.close()
        if error or status != 0:
            raise UserError(f"recording {self.path}: {error or f'writer exited with status {status}'}")

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type: type | None, *exc: object) -> None:
        try:
            self.close()
        except UserError as err:
            if exc_type is None:
                raise
            print(f"icarl: {err}", file=sys.stderr)  # another error is on its way out: it is the one to report

    # -- internals ----------------------------------------------------------

    def _advance(self, observations: int) -> None:
        self._send(("flush",))
        self.trial += 1
        self.next_step += observations

    def _send(self, message: tuple) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, OSError):
            status = self._writer.wait(timeout=30)
            error = self._writer_error() or f"writer exited with status {status}"
            raise UserError(f"recording {self.path}: {error}") from None

    def _writer_error(self) -> str:
        try:
            while self._replies.poll():
                kind, text = self._replies.recv()
                if kind == "error":
                    return text
        except (EOFError, OSError):
            pass
        return ""


def _learner_shape(learner: Learner) -> dict:
    return {"size": learner.size, "input_bounds": tuple(learner.input_bounds),
            "direct": bool(learner.w_grid.shape[0])}


@dataclass(frozen=True)
class _WriterSetup:
    """What the writer process needs: plain values only (it is pickled)."""

    path: str
    application_id: str
    recording_id: str
    labels: tuple[str, ...]
    geometry: BodyGeometry
    goal_radius: float
    control_period: float
    start_distance: float
    learner: dict | None
    resume: Resume | None = None


def _writer_main(read_fd: int, write_fd: int) -> None:
    """The writer process: read the setup, then log each message, flush after
    each trial, and close the file on ``close`` or when the run's process is
    gone (EOF)."""
    import signal
    import traceback

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the run's to handle; we finish the file
    conn = Connection(read_fd, writable=False)
    replies = Connection(write_fd, readable=False)
    try:
        writer = _Writer(conn.recv())
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break  # the run died: keep what we have
            kind = message[0]
            if kind == "close":
                break
            if kind == "flush":
                # started, not waited for: a trial's data reaches the file within
                # moments without the writer stalling on every trial (sync waits)
                writer.stream.flush(timeout_sec=0)
            elif kind == "sync":
                writer.stream.flush()
                replies.send(("synced", ""))
            elif kind == "world":
                writer.world(*message[1:])
            elif kind == "learner":
                writer.learner(*message[1:])
        writer.close()
    except Exception as err:  # report on one line to the run; details on stderr
        traceback.print_exc()
        try:
            replies.send(("error", f"{type(err).__name__}: {err}"))
        except (BrokenPipeError, OSError):
            pass
        raise SystemExit(1) from None


class _Writer:
    """The Rerun side of a :class:`Recorder`, in the writer process."""

    def __init__(self, setup: _WriterSetup) -> None:
        self.setup = setup
        self.geometry = setup.geometry
        self.labels = setup.labels
        self.shape = setup.learner
        self.successes: list[int] = []
        self.stream = rr.RecordingStream(setup.application_id, recording_id=setup.recording_id)
        self.stream.save(setup.path, default_blueprint=blueprint(self.labels, setup.learner is not None,
                                                                 setup.start_distance))
        self._log_static()
        if setup.resume is not None:
            self.successes = list(setup.resume.successes)
            if setup.resume.previous is not None:
                self._carry(Path(setup.resume.previous), len(setup.resume.successes))

    def _carry(self, previous: Path, trials: int) -> None:
        """Copy the temporal data of trials ``0..trials-1`` from an earlier
        recording of this run (its static data is logged afresh), flush, and
        remove the earlier file: the copy now holds it. An earlier file that
        cannot be read (cut off inside a message when both processes were
        killed mid-write) or that holds another run's recording is kept,
        renamed ``.unreadable``, and the new recording starts at the resumed
        trial, with a one-line warning."""
        def kept_chunks():  # chunk by chunk: an earlier recording can be large
            for chunk in reader.stream():
                if chunk.is_static or "trial" not in chunk.timeline_names:
                    continue
                batch = chunk.to_record_batch()
                kept = batch.filter(pc.less(batch.column("trial"), trials))
                if kept.num_rows == batch.num_rows:
                    yield chunk
                elif kept.num_rows:
                    yield from rr.chunk.Chunk.from_record_batch(kept, entity_path=chunk.entity_path)

        try:
            # a killed run's file lacks its footer index, which is expected here
            warnings.filterwarnings("ignore", message="RRD file has no footer")
            reader = rr.chunk.RrdReader(previous)
            ids = sorted(entry.recording_id for entry in reader.recordings())
            if ids != [self.setup.recording_id]:
                raise ValueError(f"it holds recording {', '.join(ids) or '(none)'}, not {self.setup.recording_id}")
            self.stream.send_chunks(kept_chunks())
        except Exception as err:  # rerun reports a bad file in several exception types
            kept = previous.with_name(previous.name.replace(".before-resume", ".unreadable"))
            previous.replace(kept)
            detail = str(err).splitlines()[0] if str(err) else type(err).__name__
            print(f"icarl train: warning: cannot carry the earlier recording over ({detail}); kept as {kept}; "
                  f"{self.setup.path} starts at trial {trials}", file=sys.stderr)
            return
        self.stream.flush()
        previous.unlink()

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()

    def world(self, trial: int, first: int, tracks: list) -> None:
        label, steps, readings, poses0, truth = tracks[0]
        if poses0.shape[0]:
            self._set_time(trial, first)
            gx, gy = poses0[0, 6], poses0[0, 7]
            self.stream.log("world/goal", rr.Points2D(np.array([[gx, gy]])))
            self.stream.log("world/goal/radius", rr.LineStrips2D(circle(gx, gy, self.setup.goal_radius)[None]))
        for track in tracks:
            self._log_track(trial, first, *track)

    def learner(self, trial: int, step: int, success: int, steps: int, readings: np.ndarray,
                eligibility_sum: float, state: tuple | None) -> None:
        self._set_time(trial, step)
        self.successes.append(success)
        rate = rolling_rate(np.array(self.successes), ULTIMATE_WINDOW)[-1]
        log = self.stream.log
        log("scalars/success", rr.Scalars(float(success)))
        log("scalars/success_rate", rr.Scalars(float(rate)))
        log("scalars/trial_length", rr.Scalars(float(steps)))
        log("scalars/eligibility_sum", rr.Scalars(float(eligibility_sum)))
        if readings.shape[0]:
            log("input/trajectory", rr.LineStrips2D(_split_wraps(np.degrees(readings))))
        if state is not None:
            w_hitch, w_goal, w_grid, image = state
            self._log_partition(w_hitch, w_goal, w_grid)
            # Raw, not PNG: the file is compressed anyway (PNG saved nothing),
            # and the viewer did not draw an EncodedImage under this transform.
            log("input/response", rr.Image(image))

    def _set_time(self, trial: int, step: int) -> None:
        self.stream.set_time("trial", sequence=trial)
        self.stream.set_time("step", sequence=step)
        self.stream.set_time("sim_time", duration=step * self.setup.control_period)

    def _columns(self, trial: int, steps: np.ndarray) -> list[rr.TimeColumn]:
        return [
            rr.TimeColumn("trial", sequence=np.full(steps.shape[0], trial)),
            rr.TimeColumn("step", sequence=steps),
            rr.TimeColumn("sim_time", duration=steps * self.setup.control_period),
        ]

    def _log_static(self) -> None:
        log = self.stream.log
        log("world", _FLIP_Y, static=True)
        log("world/goal", rr.Points2D.from_fields(radii=[0.6], colors=[GOAL_COLOUR]), static=True)
        log("world/goal/radius", rr.LineStrips2D.from_fields(colors=[GOAL_COLOUR], radii=[0.15]), static=True)
        log("input", _FLIP_Y, static=True)
        for i, label in enumerate(self.labels):
            colour = colour_for(label, i)
            log(f"world/{label}/truck", rr.LineStrips2D.from_fields(colors=[colour], radii=[0.2]), static=True)
            log(f"world/{label}/trailer", rr.LineStrips2D.from_fields(colors=[colour], radii=[0.2]), static=True)
            log(f"world/{label}/hitch", rr.Points2D.from_fields(colors=[colour], radii=[0.5]), static=True)
            log(f"world/{label}/trailer_path", rr.LineStrips2D.from_fields(colors=[colour], radii=[0.12]),
                static=True)
            for name in ("hitch", "goal"):
                log(f"angles/{label}/{name}",
                    rr.SeriesLines(names=["reading", "truth"], colors=[colour, (120, 120, 120)]), static=True)
        if self.shape is not None:
            log("scalars/success", rr.SeriesPoints(names="success (0/1)", marker_sizes=1.5), static=True)
            log("scalars/success_rate", rr.SeriesLines(names=f"success rate (last {ULTIMATE_WINDOW})"),
                static=True)
            log("scalars/trial_length", rr.SeriesLines(names="trial length"), static=True)
            log("scalars/eligibility_sum", rr.SeriesLines(names="sum of eligibilities"), static=True)
            log("input/trajectory", rr.LineStrips2D.from_fields(colors=[(0, 0, 0)], radii=[0.4]), static=True)
            self._log_static_partition()
            hb, gb = (math.degrees(b) for b in self.shape["input_bounds"])
            log("input/bounds", rr.LineStrips2D([[[-hb, -gb], [hb, -gb], [hb, gb], [-hb, gb], [-hb, -gb]]],
                                                colors=[(0, 0, 0)], radii=[0.3]), static=True)
            px = RESPONSE_PIXELS
            # Pixel (col, row) centre sits at the input-space point it shows.
            log("input/response", rr.Transform3D(translation=[-hb, gb, 0.0],
                                                 scale=[2 * hb / px, -2 * gb / px, 1.0]), static=True)

    def _log_track(self, trial: int, first: int, label: str, steps: np.ndarray, readings: np.ndarray,
                   poses: np.ndarray, truth: np.ndarray) -> None:
        n = poses.shape[0]
        if n == 0:
            return
        steps = first + steps
        base = f"world/{label}"
        truck, trailer = outlines(poses, self.geometry)
        send = self.stream.send_columns
        times = self._columns(trial, steps)
        corners = np.arange(0, 5 * n + 1, 5)
        send(f"{base}/truck", indexes=times,
             columns=rr.LineStrips2D.columns(strips=_strips(truck.reshape(-1, 2), corners)))
        send(f"{base}/trailer", indexes=times,
             columns=rr.LineStrips2D.columns(strips=_strips(trailer.reshape(-1, 2), corners)))
        send(f"{base}/hitch", indexes=times, columns=rr.Points2D.columns(positions=poses[:, 0:2]))
        # The path grows: each logged row holds every point so far.
        rows = np.unique(np.r_[np.arange(0, n, PATH_EVERY), n - 1])
        path = poses[:, 4:6]
        points = np.concatenate([path[: r + 1] for r in rows])
        send(f"{base}/trailer_path", indexes=self._columns(trial, steps[rows]),
             columns=rr.LineStrips2D.columns(strips=_strips(points, np.r_[0, np.cumsum(rows + 1)])))
        readings, truth = np.degrees(readings), np.degrees(truth)
        for i, name in enumerate(("hitch", "goal")):
            send(f"angles/{label}/{name}", indexes=times,
                 columns=rr.Scalars.columns(scalars=np.stack([readings[:, i], truth[:, i]], axis=1)))

    def _log_partition(self, w_hitch: np.ndarray, w_goal: np.ndarray, w_grid: np.ndarray) -> None:
        # Styles and labels are static (logged in _log_static_partition):
        # per trial only the values go in, which keeps this cheap.
        log = self.stream.log
        bounds = self.shape["input_bounds"]
        size = self.shape["size"]
        if self.shape["direct"]:  # the 2-D lattice, points joined by lattice edges
            pts = np.degrees(w_grid * np.array(bounds))
            grid = pts.reshape(size, size, 2)  # [row, col]
            edges = np.concatenate([grid, grid.transpose(1, 0, 2)])  # rows, then columns
            log("input/partition/lattice_edges", rr.LineStrips2D(edges))
            log("input/partition/lattice_points", rr.Points2D(pts), rr.AnyValues(weight=w_grid.ravel()))
            return
        # baseline and indexed: two 1-D maps. For the baseline the weights
        # are its box centres, so their midpoints are its fixed grid lines.
        hb, gb = (math.degrees(b) for b in bounds)
        for name, weights, bound, other in (("hitch", w_hitch, bounds[0], gb), ("goal", w_goal, bounds[1], hb)):
            w = np.degrees(weights * bound)
            mid = (w[:-1] + w[1:]) / 2.0  # boundaries between topological neighbours
            twisted = twists(weights)
            ends = np.array([-other, other])
            if name == "hitch":  # vertical lines; weights along the bottom edge
                lines = np.stack([np.repeat(mid[:, None], 2, axis=1), np.broadcast_to(ends, (mid.size, 2))], axis=-1)
                points = np.stack([w, np.full_like(w, -other)], axis=1)
            else:  # horizontal lines; weights along the left edge
                lines = np.stack([np.broadcast_to(ends, (mid.size, 2)), np.repeat(mid[:, None], 2, axis=1)], axis=-1)
                points = np.stack([np.full_like(w, -other), w], axis=1)
            colours = np.where(twisted[:, None], np.array(TWIST_COLOUR), np.array(BOUNDARY_COLOUR)).astype(np.uint8)
            log(f"input/partition/{name}_boundaries", rr.LineStrips2D(lines, colors=colours))
            log(f"input/partition/{name}_weights", rr.Points2D(points), rr.AnyValues(weight=weights))

    def _log_static_partition(self) -> None:
        log = self.stream.log
        if self.shape["direct"]:
            log("input/partition/lattice_edges", rr.LineStrips2D.from_fields(colors=[BOUNDARY_COLOUR], radii=[0.3]),
                static=True)
            log("input/partition/lattice_points", rr.Points2D.from_fields(colors=[(0, 0, 0)], radii=[1.0]),
                static=True)
            return
        for name in ("hitch", "goal"):
            log(f"input/partition/{name}_boundaries", rr.LineStrips2D.from_fields(radii=[0.3]), static=True)
            log(f"input/partition/{name}_weights",
                rr.Points2D.from_fields(colors=[(0, 0, 0)], radii=[1.5],
                                        labels=[f"{name[0]}{i}" for i in range(self.shape["size"])]), static=True)


def twists(weights: np.ndarray) -> np.ndarray:
    """For each pair of neighbouring units of a 1-D map, whether it runs
    against the map's overall direction: a twist. A map ordered either way
    (ascending or descending) has none."""
    steps = np.sign(np.diff(weights))
    direction = np.sign(weights[-1] - weights[0]) or 1.0
    return steps == -direction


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


_STRIPS_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE


def _strips(points: np.ndarray, offsets: np.ndarray) -> pa.Array:
    """Line strips ``points[offsets[i]:offsets[i+1]]`` as the Arrow array
    Rerun stores: built in one go, where Rerun would convert strip by strip
    (the largest cost of logging a trial)."""
    flat = pa.array(np.ascontiguousarray(points, dtype=np.float32).ravel())
    return pa.ListArray.from_arrays(pa.array(offsets, pa.int32()),
                                    pa.FixedSizeListArray.from_arrays(flat, type=_STRIPS_TYPE.value_type),
                                    type=_STRIPS_TYPE)


def _split_wraps(points: np.ndarray) -> list[np.ndarray]:
    """Split a (hitch, goal) degree trajectory where the goal angle wraps
    across +-180 deg, so the line does not cross the whole map."""
    jumps = np.flatnonzero(np.abs(np.diff(points[:, 1])) > 180.0) + 1
    return [piece for piece in np.split(points, jumps) if piece.shape[0]]


# -- reading back ------------------------------------------------------------

TIMELINES = ("trial", "step", "sim_time")


def entity_paths(path: str | Path) -> set[str]:
    """Every entity path in the recording at ``path``."""
    from rerun.chunk import RrdReader

    return {chunk.entity_path for chunk in RrdReader(path).stream()}


def read_entity(path: str | Path, entity: str, static: bool = False) -> list[dict]:
    """The rows logged to ``entity`` (e.g. ``/world/rig/trailer_path``) in
    the recording at ``path``, ordered by (trial, step): each a dict of the
    timelines (``trial``, ``step``; ``sim_time`` in seconds) and the component
    columns by name (``"LineStrips2D:strips"``, ...), as Python lists. With
    ``static`` the static rows instead (no timelines). Files cut short by a
    crash read up to their last complete chunk."""
    from rerun.chunk import RrdReader

    rows: list[dict] = []
    for chunk in RrdReader(path).stream():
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
