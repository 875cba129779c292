"""``icarl render``: an MP4 of episodes of a saved learner.

Loads the learner state (``learner.npz``) and ``summary.json`` of a run
directory written by ``icarl train``, freezes the learner (it acts but does
not learn), runs ``--episodes`` trials on the run's rig (or ``--rig``) from
initial conditions drawn with ``--seed``, and writes one frame per time step
with OpenCV's ``VideoWriter`` (``mp4v``), then holds each episode's last frame
for half a second.

**Frames.** A rig that can film itself provides them: any rig with a method
``render_frame(width, height) -> np.ndarray`` returning an RGB ``uint8``
image of shape (height, width, 3), and ``aim(centre, half)`` to frame a
ground rectangle (:class:`CameraRig`): the MuJoCo rig films from straight
above under ``MUJOCO_GL=egl``, aimed at each episode's start and goal as the
drawing below is, and widened whenever the rig comes within a foot of the
frame's edge (:meth:`TopDownView.follow`). For any other rig, the
kinematic one included, the frame is a top-down OpenCV drawing of :meth:`Rig.pose`:
grid every foot, goal and success circle, trailer path, trailer and truck
outlines (``icarl.outline``), hitch point. x to the right, y up.

**Overlay.** Burned into every frame: the trial number, the step, the hitch
and goal angle readings (degrees) and the outcome so far.

The video (MP4: ``--out`` must end in ``.mp4``) is written to a temporary
file beside ``--out`` and renamed over it when complete; an ``--out`` that is
a symbolic link has the file it names replaced, and one that is a device, a
pipe or a socket is refused.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np
from tqdm import tqdm

from icarl.checkpoint import PROGRESS
from icarl.config import Config
from icarl.errors import UserError
from icarl.io import atomic_path, check_output_file, ensure_writable_dir, path_arg, read_json_object, whose_output
from icarl.learner import Learner
from icarl.outline import BodyGeometry, outlines
from icarl.rigs import drawn_geometry, make_rig
from icarl.robot import Observation, Outcome, Pose
from icarl.run import LEARNER_STATE, SUMMARY, check_seed
from icarl.task import CASES, Task
from icarl.trial import TrialResult, run_trial
from sim.headless import require_mujoco

HOLD_SECONDS = 0.5
"""How long each episode's last frame is held."""
MIN_FPS, MAX_FPS = 0.01, 1000.0
"""The --fps range (the MP4 writer refuses a frame rate past 65535, or of
0.001 or less, and says so with lines of its own)."""
MAX_SIDE = 4096
"""The largest --width and --height, pixels (the MP4 writer takes 4096 x
4096, and not 8192 x 8192)."""

FOOT = 12.0
"""Inches: the grid's spacing, and how near the frame's edge the rig may come."""
MARGIN = 24.0
"""Inches of ground the frame keeps around the start, the goal and the rig."""

_BG = (250, 250, 250)  # BGR
_GRID = (225, 225, 225)
_GOAL = (60, 160, 20)
_TRUCK = (220, 110, 40)
_TRAILER = (160, 80, 30)
_PATH = (120, 120, 120)
_OUTCOME = {Outcome.RUNNING: (60, 60, 60), Outcome.SUCCESS: (40, 150, 20),
            Outcome.FAILURE: (30, 30, 200), Outcome.ABORTED: (0, 140, 220)}


@runtime_checkable
class CameraRig(Protocol):
    """A rig that renders its own frames (the hook for camera rigs)."""

    def render_frame(self, width: int, height: int) -> np.ndarray:
        """An RGB uint8 image (height, width, 3) of the rig as it is now."""

    def aim(self, centre: tuple[float, float], half: tuple[float, float]) -> None:
        """Frame the ground rectangle ``centre`` +- ``half`` (inches) from above."""


@dataclass
class RenderArgs:
    run: Path
    out: Path | None = None
    episodes: int = 1
    seed: int = 0
    fps: float = 20.0
    width: int = 640
    height: int = 480
    rig: str | None = None
    progress: bool = True

    def out_path(self) -> Path:
        return Path(self.out) if self.out is not None else Path(self.run) / "episodes.mp4"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = RenderArgs(run=Path("."))
    p = subparsers.add_parser("render", help="write an MP4 of episodes of a trained learner", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=path_arg, help="run directory written by icarl train (learner.npz, summary.json)")
    p.add_argument("--out", type=path_arg, help="video file (default RUN/episodes.mp4)")
    p.add_argument("--episodes", type=int, default=d.episodes, help=f"episodes to film (default {d.episodes})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed of the initial conditions (default {d.seed})")
    p.add_argument("--fps", type=float, default=d.fps, help=f"frames per second (default {d.fps:g}: real time)")
    p.add_argument("--width", type=int, default=d.width, help=f"frame width, pixels (default {d.width})")
    p.add_argument("--height", type=int, default=d.height, help=f"frame height, pixels (default {d.height})")
    p.add_argument("--rig", help="rig to film on: kinematic or mujoco (default: the run's rig)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(handler=lambda ns: run_command(RenderArgs(**{k: getattr(ns, k) for k in
                                                                 RenderArgs.__dataclass_fields__})))


def _not_a_run(path: Path) -> str:
    """What to give ``icarl render`` instead of ``path``, a directory with no learner."""
    found = whose_output(path, "train")
    if found is None:
        return f"train one with icarl train --out {path}"
    command, name = found
    where = f"; its runs are {path}/SYSTEM/run-K" if command == "robot-analog" else ""
    return f"it holds the output of icarl {command} ({name}), not a run: give a run directory{where}"


def load_run(run: Path) -> tuple[Learner, dict]:
    """The saved learner and summary of a run directory; :class:`UserError`
    naming what is missing or broken."""
    run = check_run_dir(run)
    state = run / LEARNER_STATE
    if not state.is_file():
        if (run / PROGRESS).exists():
            raise UserError(f"{run} has no learner state ({state.name}): its run was interrupted; resume it "
                            "with the icarl train command that started it")
        raise UserError(f"{run} has no learner state ({state.name}): " + _not_a_run(run))
    try:
        learner = Learner.load(state)
    except ValueError as err:
        raise UserError(str(err)) from None
    path = run / SUMMARY
    if not path.exists():
        raise UserError(f"{run} has no {SUMMARY}: the run did not finish")
    try:
        summary = read_json_object(path)
        case, rig = summary["case"], summary["rig"]
        if case not in CASES or isinstance(case, bool):
            raise ValueError(f"its case is {json.dumps(case)}, not 1 or 2")
        if not isinstance(rig, str):
            raise ValueError(f"its rig is {json.dumps(rig)}, not a rig name")
    except KeyError as err:
        raise UserError(f"{path} is not a run summary: it has no {err}") from None
    except ValueError as err:
        raise UserError(f"{path} is not a run summary: {err}") from None
    check_same_run(learner, summary, state, path)
    return learner, {"case": case, "rig": rig}


def check_same_run(learner: Learner, summary: dict, state: Path, path: Path) -> None:
    """A :class:`UserError` when the learner state and the summary of a run
    directory are not of one run: another system or size, or the input
    ranges of another case (a file copied in from elsewhere)."""
    for what, have in (("system", learner.system), ("size", learner.size)):
        if what in summary and summary[what] != have:
            raise UserError(f"{state} is not the learner of {path}: its {what} is {have!r}, "
                            f"the summary's {summary[what]!r}")
    if learner.input_bounds != CASES[summary["case"]].input_bounds:
        raise UserError(f"{state} is not the learner of {path}: its input ranges are not those of case "
                        f"{summary['case']}")


def check_run_dir(run: Path) -> Path:
    """``run``, which must be an existing directory (a one-line error if not)."""
    run = Path(run)
    if not run.exists():
        raise UserError(f"run directory {run} does not exist")
    if not run.is_dir():
        raise UserError(f"run directory {run} is not a directory")
    return run


def validate(args: RenderArgs) -> None:
    """Every check that needs no filming, so that a bad flag or an unwritable
    --out stops the command before the episodes are run, not after."""
    if args.episodes < 1:
        raise UserError(f"--episodes must be at least 1, got {args.episodes}")
    if not MIN_FPS <= args.fps <= MAX_FPS:
        raise UserError(f"--fps must be in [{MIN_FPS:g}, {MAX_FPS:g}], got {args.fps}")
    check_seed(args.seed)
    if not (16 <= args.width <= MAX_SIDE and 16 <= args.height <= MAX_SIDE) or args.width % 2 or args.height % 2:
        raise UserError(f"--width and --height must be even and in [16, {MAX_SIDE}], "
                        f"got {args.width}x{args.height}")
    check_run_dir(args.run)  # before --out, whose default lies inside it
    out = args.out_path()
    check_output_file(out, "--out", str(out / "episodes.mp4"))
    if out.suffix.lower() != ".mp4":  # OpenCV picks its writer by the name: .gif or .png write other things
        raise UserError(f"--out {out}: the video is an MP4: give a file name ending in .mp4")
    if out.is_symlink() and not out.exists():
        raise UserError(f"--out {out}: is a symbolic link to nothing ({os.readlink(out)}): give the file itself")
    if out.exists() and not out.is_file():  # the rename would put the video in place of a device or pipe
        raise UserError(f"--out {out}: is not a regular file (a device, a pipe or a socket): "
                        "give a file name such as episodes.mp4")
    target = video_path(out)
    try:
        ensure_writable_dir(target.parent)  # atomic_path writes its temporary file there
    except OSError as err:
        raise UserError(f"--out {out}: cannot write in {target.parent}: {err.strerror or err}") from None


def video_path(out: Path) -> Path:
    """Where the video goes: ``out``, or the file it links to (so that the
    rename replaces the file, not the link)."""
    return out.resolve() if out.is_symlink() else out


class TopDownView:
    """Draws a rig's pose from above with OpenCV, fitted to one episode's
    start and goal."""

    def __init__(self, width: int, height: int, geometry: BodyGeometry, goal_radius: float) -> None:
        self.width, self.height = width, height
        self.geometry = geometry
        self.goal_radius = goal_radius
        self.centre = np.zeros(2)
        self.half = np.ones(2)
        self.scale = 1.0

    def fit(self, start: Pose) -> None:
        """Frame the start pose and the goal, with a margin for the swing:
        the ground rectangle ``centre`` +- ``half`` (inches)."""
        a = np.array([start.trailer_x, start.trailer_y])
        b = np.array([start.goal_x, start.goal_y])
        self._frame((a + b) / 2.0, np.abs(b - a) / 2.0 + MARGIN)

    def follow(self, pose: Pose) -> bool:
        """Widen the frame, if the rig's outlines come within a foot of its
        edge, to take them in with the margin of :meth:`fit`: an episode
        can wander far from its start and goal. Whether it changed."""
        corners = np.concatenate([body[0, :4] for body in outlines(np.array([pose]), self.geometry)])
        if not np.isfinite(corners).all():  # the pose of physics that diverged: nothing to frame
            return False
        lo, hi = self.visible()
        if np.all(corners.min(axis=0) - FOOT >= lo) and np.all(corners.max(axis=0) + FOOT <= hi):
            return False
        lo, hi = np.minimum(lo, corners.min(axis=0) - MARGIN), np.maximum(hi, corners.max(axis=0) + MARGIN)
        self._frame((lo + hi) / 2.0, (hi - lo) / 2.0)
        return True

    def visible(self) -> tuple[np.ndarray, np.ndarray]:
        """The corners (inches) of the ground the frame shows."""
        half = np.array([self.width, self.height]) / (2 * self.scale)
        return self.centre - half, self.centre + half

    def _frame(self, centre: np.ndarray, half: np.ndarray) -> None:
        self.centre, self.half = centre, half
        self.scale = min(self.width / (2 * self.half[0]), self.height / (2 * self.half[1]))

    def pixels(self, points: np.ndarray) -> np.ndarray:
        """World (inches, y up) to integer pixel coordinates (y down)."""
        p = (np.asarray(points) - self.centre) * self.scale
        return np.round(np.stack([self.width / 2 + p[..., 0], self.height / 2 - p[..., 1]], axis=-1)).astype(np.int32)

    def draw(self, pose: Pose, path: np.ndarray) -> np.ndarray:
        image = np.full((self.height, self.width, 3), _BG, dtype=np.uint8)
        lo, hi = self.visible()
        for x in np.arange(math.ceil(lo[0] / FOOT), math.floor(hi[0] / FOOT) + 1) * FOOT:
            (px, _), = self.pixels([[x, 0.0]])
            cv2.line(image, (int(px), 0), (int(px), self.height), _GRID, 1)
        for y in np.arange(math.ceil(lo[1] / FOOT), math.floor(hi[1] / FOOT) + 1) * FOOT:
            (_, py), = self.pixels([[0.0, y]])
            cv2.line(image, (0, int(py)), (self.width, int(py)), _GRID, 1)
        goal = tuple(int(v) for v in self.pixels([pose.goal_x, pose.goal_y]))
        cv2.circle(image, goal, max(1, round(self.goal_radius * self.scale)), _GOAL, 2, cv2.LINE_AA)
        cv2.drawMarker(image, goal, _GOAL, cv2.MARKER_CROSS, 10, 2)
        if len(path) > 1:
            cv2.polylines(image, [self.pixels(path)], False, _PATH, 1, cv2.LINE_AA)
        truck, trailer = outlines(np.array([pose]), self.geometry)
        cv2.fillPoly(image, [self.pixels(trailer[0, :4])], (235, 215, 200), cv2.LINE_AA)
        cv2.polylines(image, [self.pixels(trailer[0, :4])], True, _TRAILER, 2, cv2.LINE_AA)
        # the tongue: trailer front to the hitch point
        front = (trailer[0, 1] + trailer[0, 2]) / 2.0
        hitch = tuple(int(v) for v in self.pixels([pose.truck_x, pose.truck_y]))
        cv2.line(image, tuple(int(v) for v in self.pixels(front)), hitch, _TRAILER, 2, cv2.LINE_AA)
        cv2.fillPoly(image, [self.pixels(truck[0, :4])], (245, 225, 200), cv2.LINE_AA)
        cv2.polylines(image, [self.pixels(truck[0, :4])], True, _TRUCK, 2, cv2.LINE_AA)
        cv2.circle(image, hitch, 3, (0, 0, 0), -1, cv2.LINE_AA)
        return image


def overlay(image: np.ndarray, trial: int, trials: int, obs: Observation) -> np.ndarray:
    """Burn the trial, step, readings and outcome into a BGR frame."""
    lines = [
        (f"trial {trial}/{trials}   step {obs.step}", (20, 20, 20)),
        (f"hitch {math.degrees(obs.hitch_angle):+6.1f} deg   goal {math.degrees(obs.goal_angle):+6.1f} deg",
         (20, 20, 20)),
        (f"outcome: {obs.outcome.name.lower()}", _OUTCOME[obs.outcome]),
    ]
    scale = max(0.4, image.shape[1] / 1100)
    height = int(26 * scale / 0.6)
    box = image[: height * len(lines) + 8, : int(image.shape[1] * 0.72)]
    box[:] = (0.35 * box + 0.65 * 255).astype(np.uint8)  # a pale panel so the text reads on any frame
    for i, (text, colour) in enumerate(lines):
        cv2.putText(image, text, (8, height * (i + 1)), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return image


def render(args: RenderArgs) -> list[TrialResult]:
    """Film the episodes described by ``args``; return their results."""
    validate(args)
    learner, run = load_run(args.run)
    learner.learning = False  # film what was learned; change nothing
    config: Config = learner.config
    task = Task.for_case(run["case"], config.task)
    name = args.rig or run["rig"]
    if args.rig is not None and args.rig not in ("kinematic", "mujoco") and not name.startswith("serial:"):
        raise UserError(f"unknown rig {args.rig!r}: icarl render films on kinematic or mujoco")
    if name.startswith("serial:"):  # refused before the port is opened and the robot reset
        what = f"--rig {name}" if args.rig else f"{args.run} was trained on {name}, which"
        raise UserError(f"{what} cannot be filmed: a serial robot reports no pose (protocol v1); "
                        "give --rig kinematic or --rig mujoco")
    if name == "mujoco":
        require_mujoco(rendering=True)  # its advice, should the backend fail, is not to turn rendering off
    rig = make_rig(name, task, config)
    view = TopDownView(args.width, args.height, drawn_geometry(name, rig, config),
                       task.config.goal_radius)
    rng = np.random.default_rng(args.seed)
    out = args.out_path()
    results: list[TrialResult] = []
    stopped = False
    with atomic_path(video_path(out), suffix=".mp4") as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), args.fps, (args.width, args.height))
        try:
            if not writer.isOpened():
                raise UserError(f"OpenCV cannot write an MP4 video ({args.width}x{args.height} at {args.fps:g} fps) "
                                f"to {out}")
            with rig, tqdm(unit="frame", disable=not args.progress, mininterval=0.5,
                                bar_format="{desc}{n_fmt} frames [{elapsed}, {rate_fmt}]") as bar:
                for k in range(args.episodes):
                    bar.set_description(f"episode {k + 1}/{args.episodes}", refresh=False)
                    path: list[tuple[float, float]] = []
                    frame: list[np.ndarray] = []

                    def on_step(obs: Observation, k: int = k) -> None:
                        pose = rig.pose()
                        if obs.step == 0:
                            view.fit(pose)
                        if (view.follow(pose) or obs.step == 0) and isinstance(rig, CameraRig):
                            rig.aim(tuple(view.centre), tuple(view.half))
                        path.append((pose.trailer_x, pose.trailer_y))
                        if isinstance(rig, CameraRig):
                            image = cv2.cvtColor(rig.render_frame(args.width, args.height), cv2.COLOR_RGB2BGR)
                        else:
                            image = view.draw(pose, np.array(path))
                        frame[:] = [overlay(image, k + 1, args.episodes, obs)]
                        writer.write(frame[0])
                        bar.update()

                    try:
                        results.append(run_trial(rig, learner, task, task.sample_initial(rng), on_step=on_step))
                        for _ in range(hold_frames(args.fps)):
                            writer.write(frame[0])
                            bar.update()  # (the count is of the video's frames)
                    except KeyboardInterrupt:
                        if not results:  # nothing filmed whole: no video
                            raise
                        stopped = True  # the episodes filmed are kept, as every command keeps what it finished
                        break
        finally:
            writer.release()
    if stopped:
        raise KeyboardInterrupt(f"{len(results)} of {args.episodes} episodes written to {out} (the video ends "
                                f"where episode {len(results) + 1} was stopped)")
    return results


def hold_frames(fps: float) -> int:
    return max(1, round(HOLD_SECONDS * fps))


def run_command(args: RenderArgs) -> int:
    results = render(args)
    outcomes = ", ".join(f"{r.outcome.name.lower()} in {r.steps} steps" for r in results)
    print(f"{len(results)} episode(s) written to {args.out_path()}: {outcomes}")
    return 0
