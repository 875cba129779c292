"""The writer process of a recording: all the Rerun work of ``icarl.recording``.

A :class:`icarl.recording.Recorder` starts a fresh interpreter on the other
core (:mod:`icarl.recording_process`) and sends it each trial's data as numpy
arrays; the :class:`Writer` here turns them into Rerun chunks and streams
them to the ``.rrd`` file.

**Columns, not rows.** Each entity's rows of a trial become one Rerun chunk
(``rr.chunk.Chunk.from_columns``) whose component arrays are built from numpy
here, in the Arrow types Rerun's archetypes store (:data:`_STRIPS_TYPE`,
...), under the archetypes' own component descriptors, and a trial's chunks
go to the file in one ``send_chunks`` call (:meth:`Writer.flush`). Building
the archetype objects (``rr.LineStrips2D(...)`` and ``rr.log``) did the same
work through Python converters, and was most of the recording's cost. A row
logged this way reads back like one logged with ``rr.log``, less the
``log_time`` and ``log_tick`` timelines, which nothing here uses.
"""

from __future__ import annotations

import fcntl
import math
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from icarl.errors import UserError
from icarl.io import unused_name
from icarl.metrics import ULTIMATE_WINDOW, ultimate_success_rate
from icarl.outline import BodyGeometry, circle, outlines
from icarl.robot import Outcome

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
_FLIP_Y = rr.Transform3D(scale=[1.0, -1.0, 1.0])


def colour_for(label: str, index: int = 0) -> tuple[int, int, int]:
    return COLOURS.get(label, _SPARE[index % len(_SPARE)])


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


@dataclass(frozen=True)
class Resume:
    """Where a resumed run's recording picks up: the file of the earlier
    recording (``None``: nothing to carry over), and the run's finished
    trials: their outcomes (``Outcome`` codes) and the observations each
    took (steps + 1)."""

    previous: str | None
    outcomes: tuple[int, ...]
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
                try:
                    path.replace(previous)
                except OSError as err:
                    raise UserError(f"--record {path}: cannot set the earlier recording aside as {previous.name} "
                                    f"to resume it: {err.strerror or err}") from None
            else:
                previous = None
        return cls(None if previous is None else str(previous),
                   tuple(int(o) for o in outcomes), tuple(n + 1 for n in lengths))


def sim_time_column(steps: np.ndarray, control_period: float) -> rr.TimeColumn:
    """The ``sim_time`` of rows at ``steps``: step times the control period,
    to the nearest nanosecond, as ``rr.set_time`` rounds (a ``TimeColumn``
    of float seconds would truncate)."""
    nanoseconds = np.rint(steps * control_period * 1e9).astype(np.int64)
    return rr.TimeColumn("sim_time", duration=nanoseconds.astype("timedelta64[ns]"))


CLOSE_TIMEOUT_S = 120.0
"""The longest wait for the file to take what was sent: Rerun's flush would
wait for ever if its file-writer thread died meanwhile (a full disk)."""


@dataclass(frozen=True)
class WriterSetup:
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
    """``size``, ``input_bounds`` (radians) and ``direct`` of the learner, or
    ``None`` for a recording without one (``icarl fidelity``)."""
    response_pixels: int
    """Side of the response map image (``icarl.recording.RESPONSE_PIXELS``)."""
    resume: Resume | None = None


# The component descriptors and Arrow types the archetypes store.
_STRIPS = rr.LineStrips2D.descriptor_strips()
_STRIP_COLOURS = rr.LineStrips2D.descriptor_colors()
_POSITIONS = rr.Points2D.descriptor_positions()
_SCALARS = rr.Scalars.descriptor_scalars()
_BUFFER = rr.Image.descriptor_buffer()
_FORMAT = rr.Image.descriptor_format()
_WEIGHT = rr.AnyValues(weight=[0.0]).as_component_batches()[0].component_descriptor()
_STRIPS_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE
_POINT_TYPE = rr.components.Position2DBatch._ARROW_DATATYPE
_BLOB_TYPE = rr.components.BlobBatch._ARROW_DATATYPE


class Writer:
    """The Rerun side of a :class:`icarl.recording.Recorder`, in the writer process."""

    def __init__(self, setup: WriterSetup) -> None:
        self.setup = setup
        self.geometry = setup.geometry
        self.labels = setup.labels
        self.shape = setup.learner
        self.completed: list[int] = []  # 1/0 per completed trial, for the rolling rate
        self._pending: list = []
        # Held for the writer's life: a later run on this path waits for it
        # (icarl.recording.check_record_path), since after Ctrl-C the run
        # stops before its writer has finished the file.
        self._lock = open(setup.path, "ab")
        fcntl.flock(self._lock, fcntl.LOCK_EX)
        self.stream = rr.RecordingStream(setup.application_id, recording_id=setup.recording_id)
        self.stream.save(setup.path, default_blueprint=blueprint(self.labels, setup.learner is not None,
                                                                 setup.start_distance))
        px = setup.response_pixels
        self._image_format = rr.Image(np.zeros((px, px, 3), dtype=np.uint8)).format.as_arrow_array()
        # Rerun's packed RGBA of the boundary colours, by twist (False, True)
        self._boundary_colours = rr.components.ColorBatch(
            np.array([BOUNDARY_COLOUR, TWIST_COLOUR], dtype=np.uint8)).as_arrow_array().to_numpy()
        self._log_static()
        if setup.resume is not None:
            self.completed = [int(o == Outcome.SUCCESS) for o in setup.resume.outcomes if o != Outcome.ABORTED]
            if setup.resume.previous is not None:
                self._carry(Path(setup.resume.previous), len(setup.resume.outcomes))

    def _carry(self, previous: Path, trials: int) -> None:
        """Copy the temporal data of trials ``0..trials-1`` from an earlier
        recording of this run (its static data is logged afresh), flush, and
        remove the earlier file: the copy now holds it. An earlier file cut
        off inside a message (both processes killed mid-write), which rerun's
        reader refuses as a whole, is carried over as far as it reads, up to
        its last whole trial (:func:`salvage`). One that still cannot be read, or holds another
        run's recording, is kept, renamed ``.unreadable``, with a one-line
        warning saying which trials the new recording holds; so is a cut one
        once its readable part is carried."""
        import pyarrow.compute as pc  # only a resume needs it

        carried: set[int] = set()  # the trials whose scalars (logged every trial) are carried
        sent = [0]  # chunks sent before an error, if one comes

        def kept_chunks(reader, limit: int):  # chunk by chunk: an earlier recording can be large
            for chunk in reader.stream():
                if chunk.is_static or "trial" not in chunk.timeline_names:
                    continue
                batch = chunk.to_record_batch()
                kept = batch.filter(pc.less(batch.column("trial"), limit))
                if chunk.entity_path == "/scalars/success":
                    carried.update(kept.column("trial").to_pylist())
                if kept.num_rows:
                    sent[0] += 1
                if kept.num_rows == batch.num_rows:
                    yield chunk
                elif kept.num_rows:
                    yield from rr.chunk.Chunk.from_record_batch(kept, entity_path=chunk.entity_path)

        def carry_from(path: Path, limit: int = trials) -> None:
            reader = rr.chunk.RrdReader(path)
            ids = sorted(entry.recording_id for entry in reader.recordings())
            if ids != [self.setup.recording_id]:
                raise ValueError(f"it holds recording {', '.join(ids) or '(none)'}, not {self.setup.recording_id}")
            self.stream.send_chunks(kept_chunks(reader, limit))

        def whole_trials(path: Path) -> int:
            """Trials 0..N-1 of a file cut inside a message end with their
            scalars, logged last of a trial: the trial at the cut may have
            its world view alone, which is not carried."""
            last = -1
            for chunk in rr.chunk.RrdReader(path).stream():
                if chunk.entity_path == "/scalars/success" and not chunk.is_static:
                    last = max(last, pc.max(chunk.to_record_batch().column("trial")).as_py())
            return last + 1

        # a killed run's file lacks its footer index, which is expected here
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        try:
            carry_from(previous)
        except Exception as err:  # rerun reports a bad file in several exception types
            detail = str(err).splitlines()[0] if str(err) else type(err).__name__
            salvaged = False
            if not sent[0]:  # nothing of it is in the new recording yet: carry what reads of it
                copy = previous.with_name(previous.name + ".salvage")
                try:
                    if salvage(previous, copy):
                        carried.clear()
                        carry_from(copy, min(trials, whole_trials(copy)))
                        salvaged = True
                except Exception:  # the copy is no recording of this run either
                    salvaged = False
                finally:
                    copy.unlink(missing_ok=True)
            kept = unused_name(previous.with_name(previous.name.replace(".before-resume", ".unreadable")))
            try:
                previous.replace(kept)
            except OSError:  # (a folder that takes no renames) it stays where it is, under its aside name
                kept = previous
            held = f"{_spans(sorted(carried)) if carried else 'part'} of the earlier one and "
            if salvaged:
                print(f"icarl train: warning: the earlier recording is cut off inside a message ({detail}); "
                      f"carried it over as far as it reads; kept as {kept}; {self.setup.path} holds "
                      f"{held if carried else ''}every trial from {trials}", file=sys.stderr)
            elif sent[0]:  # a file damaged inside, past its index: read until the damage
                print(f"icarl train: warning: cannot carry all of the earlier recording over ({detail}); kept as "
                      f"{kept}; {self.setup.path} holds {held}every trial from {trials}", file=sys.stderr)
            else:
                print(f"icarl train: warning: cannot carry the earlier recording over ({detail}); kept as {kept}; "
                      f"{self.setup.path} starts at trial {trials}", file=sys.stderr)
            return
        missing = sorted(set(range(trials)) - carried)
        if missing:  # its writer was stopped before it caught up with the run (a failure, Ctrl-C twice)
            print(f"icarl train: warning: the earlier recording lacks {len(missing)} of the {trials} trials "
                  f"resumed ({_spans(missing)}); {self.setup.path} lacks them too", file=sys.stderr)
        self.stream.flush()
        previous.unlink()

    def close(self) -> None:
        self.flush(wait=True)
        self.stream.disconnect()
        self._lock.close()  # the file is whole: a later run on this path need not wait

    def world(self, trial: int, first: int, tracks: list) -> None:
        """World view and readings of one trial (steps counted from ``first``),
        one (label, steps, readings, poses, truth) track per rig."""
        poses0 = tracks[0][3]
        if poses0.shape[0]:
            index = self._index(trial, np.array([first]))
            gx, gy = poses0[0, 6], poses0[0, 7]
            self._send("world/goal", index, _row(_POSITIONS, _points(np.array([[gx, gy]]))))
            ring = circle(gx, gy, self.setup.goal_radius)
            self._send("world/goal/radius", index, _row(_STRIPS, _strips(ring, np.array([0, ring.shape[0]]))))
        for track in tracks:
            self._log_track(trial, first, *track)

    def learner(self, trial: int, step: int, outcome: int, steps: int, readings: np.ndarray,
                eligibility_sum: float, state: tuple | None) -> None:
        """Scalars, partition map, response map and input trajectory of one
        trial, at its last step ``step``. An aborted trial (``outcome``) is
        no success and no failure: its ``success`` is NaN, and the rate is
        over the last completed trials, as the run's own rate is."""
        index = self._index(trial, np.array([step]))
        if outcome == Outcome.ABORTED:
            success = math.nan
            readings = readings[np.isfinite(readings).all(axis=1)]  # the reading the robot did not send
        else:
            success = int(outcome == Outcome.SUCCESS)
            self.completed.append(success)
        rate = ultimate_success_rate(np.array(self.completed), ULTIMATE_WINDOW)
        for name, value in (("success", success), ("success_rate", rate), ("trial_length", steps),
                            ("eligibility_sum", eligibility_sum)):
            self._send(f"scalars/{name}", index, _row(_SCALARS, pa.array([float(value)])))
        if readings.shape[0]:
            points = np.degrees(readings)
            self._send("input/trajectory", index, _row(_STRIPS, _strips(points, _wrap_offsets(points))))
        if state is not None:
            w_hitch, w_goal, w_grid, image = state
            self._log_partition(index, w_hitch, w_goal, w_grid)
            # Raw, not PNG: the file is compressed anyway (PNG saved nothing),
            # and the viewer did not draw an EncodedImage under this transform.
            buffer = pa.ListArray.from_arrays(pa.array(np.array([0, image.size], dtype=np.int32)),
                                              pa.array(image.ravel(), pa.uint8()), type=_BLOB_TYPE)
            self._send("input/response", index, _row(_BUFFER, buffer), _row(_FORMAT, self._image_format))

    def _send(self, entity: str, index: list[rr.TimeColumn], *columns: _Column) -> None:
        """Make one entity's rows a chunk; :meth:`flush` sends the trial's
        chunks together (sending each on its own cost several times more)."""
        self._pending.append(rr.chunk.Chunk.from_columns(entity, index, columns))

    def flush(self, wait: bool, timeout_s: float = CLOSE_TIMEOUT_S) -> None:
        """Send what was logged since the last flush and flush the file:
        waiting until it is written (an error after ``timeout_s``), or only
        starting that."""
        if self._pending:
            self.stream.send_chunks(self._pending)
            self._pending = []
        self.stream.flush(timeout_sec=timeout_s if wait else 0)

    def _index(self, trial: int, steps: np.ndarray) -> list[rr.TimeColumn]:
        """The time columns of rows at ``steps`` of trial ``trial``."""
        return [
            rr.TimeColumn("trial", sequence=np.full(steps.shape[0], trial)),
            rr.TimeColumn("step", sequence=steps),
            sim_time_column(steps, self.setup.control_period),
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
            px = self.setup.response_pixels
            # Pixel (col, row) centre sits at the input-space point it shows.
            log("input/response", rr.Transform3D(translation=[-hb, gb, 0.0],
                                                 scale=[2 * hb / px, -2 * gb / px, 1.0]), static=True)

    def _log_track(self, trial: int, first: int, label: str, steps: np.ndarray, readings: np.ndarray,
                   poses: np.ndarray, truth: np.ndarray) -> None:
        steps = first + steps
        index = self._index(trial, steps)
        n = poses.shape[0]
        if n == 0:  # a rig without ground truth (a serial robot): its readings, and NaN for the truth
            self._log_angles(label, index, readings, np.full_like(readings, np.nan))
            return
        base = f"world/{label}"
        truck, trailer = outlines(poses, self.geometry)
        corners = np.arange(0, 5 * n + 1, 5)
        self._send(f"{base}/truck", index, _rows(_STRIPS, _strips(truck.reshape(-1, 2), corners)))
        self._send(f"{base}/trailer", index, _rows(_STRIPS, _strips(trailer.reshape(-1, 2), corners)))
        self._send(f"{base}/hitch", index, _rows(_POSITIONS, _points(poses[:, 0:2])))
        # The path grows: each logged row holds every point so far.
        rows = np.unique(np.r_[np.arange(0, n, PATH_EVERY), n - 1])
        path = poses[:, 4:6]
        points = np.concatenate([path[: r + 1] for r in rows])
        self._send(f"{base}/trailer_path", self._index(trial, steps[rows]),
                   _rows(_STRIPS, _strips(points, np.r_[0, np.cumsum(rows + 1)])))
        self._log_angles(label, index, readings, truth)

    def _log_angles(self, label: str, index: list[rr.TimeColumn], readings: np.ndarray, truth: np.ndarray) -> None:
        """The hitch and goal angle series of one trial: [reading, truth] per step, degrees."""
        readings, truth = np.degrees(readings), np.degrees(truth)
        pairs = np.arange(0, 2 * readings.shape[0] + 1, 2)
        for i, name in enumerate(("hitch", "goal")):
            values = pa.array(np.stack([readings[:, i], truth[:, i]], axis=1).ravel())
            self._send(f"angles/{label}/{name}", index, _Column(_SCALARS, values, pairs))

    def _log_partition(self, index: list[rr.TimeColumn], w_hitch: np.ndarray, w_goal: np.ndarray,
                       w_grid: np.ndarray) -> None:
        # Styles and labels are static (logged in _log_static_partition):
        # per trial only the values go in, which keeps this cheap.
        bounds = self.shape["input_bounds"]
        size = self.shape["size"]
        if self.shape["direct"]:  # the 2-D lattice, points joined by lattice edges
            pts = np.degrees(w_grid * np.array(bounds))
            grid = pts.reshape(size, size, 2)  # [row, col]
            edges = np.concatenate([grid, grid.transpose(1, 0, 2)])  # rows, then columns
            self._send("input/partition/lattice_edges", index,
                       _row(_STRIPS, _strips(edges.reshape(-1, 2), np.arange(0, edges.shape[0] * size + 1, size))))
            self._send("input/partition/lattice_points", index, _row(_POSITIONS, _points(pts)),
                       _row(_WEIGHT, pa.array(w_grid.ravel())))
            return
        # baseline and indexed: two 1-D maps. For the baseline the weights
        # are its box centres, so their midpoints are its fixed grid lines.
        hb, gb = (math.degrees(b) for b in bounds)
        for name, weights, bound, other in (("hitch", w_hitch, bounds[0], gb), ("goal", w_goal, bounds[1], hb)):
            w = np.degrees(weights * bound)
            mid = (w[:-1] + w[1:]) / 2.0  # boundaries between topological neighbours
            ends = np.array([-other, other])
            if name == "hitch":  # vertical lines; weights along the bottom edge
                lines = np.stack([np.repeat(mid[:, None], 2, axis=1), np.broadcast_to(ends, (mid.size, 2))], axis=-1)
                points = np.stack([w, np.full_like(w, -other)], axis=1)
            else:  # horizontal lines; weights along the left edge
                lines = np.stack([np.broadcast_to(ends, (mid.size, 2)), np.repeat(mid[:, None], 2, axis=1)], axis=-1)
                points = np.stack([np.full_like(w, -other), w], axis=1)
            colours = pa.array(self._boundary_colours[twists(weights).astype(np.intp)])
            self._send(f"input/partition/{name}_boundaries", index,
                       _row(_STRIPS, _strips(lines.reshape(-1, 2), np.arange(0, 2 * mid.size + 1, 2))),
                       _row(_STRIP_COLOURS, colours))
            self._send(f"input/partition/{name}_weights", index, _row(_POSITIONS, _points(points)),
                       _row(_WEIGHT, pa.array(np.asarray(weights, dtype=np.float64))))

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


class _Column:
    """A component column as ``Chunk.from_columns`` reads one (the two
    methods of ``rr.ComponentColumn``), holding its finished Arrow array: row i holds
    ``values[offsets[i]:offsets[i+1]]``. ``rr.ComponentColumn`` would build
    the same array through two wrappers per call, a sizable share of the
    writer's time at some twenty columns a trial."""

    __slots__ = ("descriptor", "array")

    def __init__(self, descriptor: rr.ComponentDescriptor, values: pa.Array, offsets: np.ndarray) -> None:
        self.descriptor = descriptor
        self.array = pa.ListArray.from_arrays(pa.array(offsets.astype(np.int32, copy=False)), values)

    def component_descriptor(self) -> rr.ComponentDescriptor:
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


def _row(descriptor: rr.ComponentDescriptor, values: pa.Array) -> _Column:
    """All of ``values`` as one row (what ``rr.log`` of an archetype sends)."""
    return _Column(descriptor, values, np.array([0, len(values)]))


def _rows(descriptor: rr.ComponentDescriptor, values: pa.Array) -> _Column:
    """One value per row."""
    return _Column(descriptor, values, np.arange(len(values) + 1))


def _points(xy: np.ndarray) -> pa.Array:
    """2-D points (n, 2) as Rerun's ``Position2D`` array."""
    flat = pa.array(np.ascontiguousarray(xy, dtype=np.float32).ravel())
    return pa.FixedSizeListArray.from_arrays(flat, type=_POINT_TYPE)


def _strips(points: np.ndarray, offsets: np.ndarray) -> pa.Array:
    """Line strips ``points[offsets[i]:offsets[i+1]]`` as Rerun's ``LineStrip2D``
    array, built in one go."""
    return pa.ListArray.from_arrays(pa.array(np.asarray(offsets, dtype=np.int32)), _points(points.reshape(-1, 2)),
                                    type=_STRIPS_TYPE)


def _wrap_offsets(points: np.ndarray) -> np.ndarray:
    """Strip offsets that split a (hitch, goal) degree trajectory where the
    goal angle wraps across +-180 deg, so the line does not cross the whole map."""
    jumps = np.flatnonzero(np.abs(np.diff(points[:, 1])) > 180.0) + 1
    return np.r_[0, jumps, points.shape[0]]


def salvage(path: Path, into: Path) -> bool:
    """Write to ``into`` the messages of the ``.rrd`` file at ``path`` that
    decode, by rerun's own ``rerun rrd filter --continue-on-error``: a file
    cut off inside a message (its writer killed mid-write), which rerun's
    reader refuses as a whole, then reads up to the cut. Whether it ran and
    wrote something; the caller reads the copy to learn what it holds."""
    try:
        with open(into, "wb") as out:
            done = subprocess.run([sys.executable, "-m", "rerun_cli", "rrd", "filter", "--continue-on-error",
                                   str(path)], stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.DEVNULL)
    except OSError:
        return False
    return done.returncode == 0 and into.stat().st_size > 0


def _spans(numbers: list[int]) -> str:
    """Sorted integers as ranges: ``[1, 2, 3, 7]`` -> ``"trials 1-3, 7"``."""
    spans: list[list[int]] = []
    for n in numbers:
        if spans and n == spans[-1][1] + 1:
            spans[-1][1] = n
        else:
            spans.append([n, n])
    return ("trial " if len(numbers) == 1 else "trials ") + ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in spans)
