"""``icarl render``: decode the MP4 with OpenCV and check it against the episodes."""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from icarl.cli import main
from icarl.learner import Learner
from icarl.render import MAX_FPS, MIN_FPS, RenderArgs, hold_frames, render
from icarl.task import Task
from icarl.train import TrainArgs, train
from icarl.trial import run_trial
from sim.kinematic import KinematicRig
from cli_helpers import one_line_error


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    train(TrainArgs(trials=20, out=out, progress=False, seed=2))
    return out


def decode(path: Path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    return frames


def test_video_has_one_frame_per_step_and_frames_change(run_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "ep.mp4"
    results = render(RenderArgs(run=run_dir, out=out, episodes=2, seed=5, width=320, height=240))
    progress = capsys.readouterr().err  # its last count is the video's frames, held ones too
    assert progress.rstrip().split("\r")[-1].startswith(
        f"episode 2/2: {sum(r.steps + 1 for r in results) + 2 * hold_frames(20.0)} frames")
    # the same episodes, replayed independently with the frozen saved learner
    learner = Learner.load(run_dir / "learner.npz")
    learner.learning = False
    task = Task.for_case(1, learner.config.task)
    rng = np.random.default_rng(5)
    rig = KinematicRig(task, learner.config.kinematic)
    replay = [run_trial(rig, learner, task, task.sample_initial(rng)) for _ in range(2)]
    assert [(r.outcome, r.steps) for r in results] == [(r.outcome, r.steps) for r in replay]

    frames = decode(out)
    assert len(frames) == sum(r.steps + 1 for r in results) + 2 * hold_frames(20.0)
    assert all(f.shape == (240, 320, 3) for f in frames)
    first, middle = frames[0].astype(int), frames[results[0].steps // 2].astype(int)
    assert np.abs(first - middle).mean() > 0.5  # the rig moved
    # the overlay (top-left) changes every step: the step counter
    assert np.abs(frames[1][:40, :200].astype(int) - frames[2][:40, :200].astype(int)).sum() > 0
    # the saved learner is untouched
    assert Learner.load(run_dir / "learner.npz").trial == 20


def test_render_cli_writes_default_path(run_dir: Path, capsys) -> None:
    assert main(["render", str(run_dir), "--width", "160", "--height", "120"]) == 0
    assert "1 episode(s) written to" in capsys.readouterr().out
    frames = decode(run_dir / "episodes.mp4")
    assert frames and frames[0].shape == (120, 160, 3)


def test_render_without_learner_state_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    assert main(["render", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "has no learner state" in err and "Traceback" not in err
    (tmp_path / "learner.npz").write_bytes(b"not a state")
    assert main(["render", str(tmp_path)]) == 2
    assert "is not a learner state" in capsys.readouterr().err


@pytest.mark.parametrize("marker,advice", [
    ("sweep.json", "it holds the output of icarl reproduce (sweep.json), not a run: give a run directory\n"),
    ("indexed/run-0", "not a run: give a run directory; its runs are {out}/SYSTEM/run-K\n"),
])
def test_render_of_another_commands_output_says_so(tmp_path: Path, capsys, marker, advice) -> None:
    """Not "train one here": icarl train refuses such a directory."""
    out = tmp_path / "out"
    (out / marker).parent.mkdir(parents=True, exist_ok=True)
    (out / marker).mkdir() if "/" in marker else (out / marker).write_text("{}")
    err = one_line_error(capsys, ["render", str(out)])
    assert err.endswith(advice.format(out=out)), err
    assert main(["render", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.mp4"))


def test_mujoco_rig_films_its_camera(run_dir: Path, tmp_path: Path) -> None:
    """``--rig mujoco``: frames come from MuJoCo's renderer (EGL), not the
    OpenCV drawing, and show the rig moving."""
    out = tmp_path / "mujoco.mp4"
    results = render(RenderArgs(run=run_dir, out=out, episodes=1, seed=5, width=320, height=240, rig="mujoco"))
    frames = decode(out)
    assert len(frames) == results[0].steps + 1 + hold_frames(20.0)
    assert all(f.shape == (240, 320, 3) for f in frames)
    drawn = decode_first_kinematic_frame(run_dir, tmp_path)
    assert np.abs(frames[0].astype(int) - drawn.astype(int)).mean() > 5  # a camera image, not the drawing
    body = (slice(60, 240), slice(0, 320))  # below the overlay
    assert np.abs(frames[0][body].astype(int) - frames[results[0].steps // 2][body].astype(int)).mean() > 0.5


def decode_first_kinematic_frame(run_dir: Path, tmp_path: Path) -> np.ndarray:
    out = tmp_path / "kin.mp4"
    render(RenderArgs(run=run_dir, out=out, episodes=1, seed=5, width=320, height=240, rig="kinematic"))
    return decode(out)[0]



def unwritable_dir(tmp_path: Path) -> Path:
    """A directory no file can be made in: a read-only one, or for root (whom
    permission bits do not stop) sysfs, which takes no new files from anyone."""
    locked = tmp_path / "locked"
    locked.mkdir(exist_ok=True)
    locked.chmod(0o500)
    if os.access(locked, os.W_OK):
        locked.chmod(0o700)
        locked = Path("/sys")
    return locked


def test_bad_out_is_refused_before_filming(run_dir: Path, tmp_path: Path, capsys) -> None:
    err = one_line_error(capsys, ["render", str(run_dir), "--out", str(tmp_path)])
    assert err == f"icarl render: error: --out {tmp_path}: is a directory, give a file name such as " \
                  f"{tmp_path / 'episodes.mp4'}\n"
    locked = unwritable_dir(tmp_path)
    try:
        err = one_line_error(capsys, ["render", str(run_dir), "--out", str(locked / "ep.mp4")])
        assert f"--out {locked / 'ep.mp4'}: cannot write in {locked}: " in err
    finally:
        if locked != Path("/sys"):
            locked.chmod(0o700)
    (tmp_path / "file").write_text("")
    err = one_line_error(capsys, ["render", str(run_dir), "--out", str(tmp_path / "file" / "ep.mp4")])
    assert f"{tmp_path / 'file'} is not a folder" in err
    assert not list(tmp_path.rglob("*.mp4*")) and not list(tmp_path.rglob(".ep.mp4*"))


def test_a_run_directory_that_is_missing_or_a_file_is_named(tmp_path: Path, capsys) -> None:
    err = one_line_error(capsys, ["render", str(tmp_path / "nodir")])
    assert err == f"icarl render: error: run directory {tmp_path / 'nodir'} does not exist\n"
    (tmp_path / "run.txt").write_text("")
    err = one_line_error(capsys, ["render", str(tmp_path / "run.txt"), "--out", str(tmp_path / "ep.mp4")])
    assert err == f"icarl render: error: run directory {tmp_path / 'run.txt'} is not a directory\n"


@pytest.mark.parametrize("damage,problem", [
    (lambda data: data[:200], "not a valid .npz file"),  # cut short
    (lambda data: b"", "the file is empty"),
    (lambda data: b"not a zip archive", "not a valid .npz file"),
])
def test_a_damaged_learner_state_is_the_promised_one_line_error(run_dir: Path, tmp_path: Path, capsys,
                                                                damage, problem) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run, ignore=shutil.ignore_patterns("*.mp4"))
    state = run / "learner.npz"
    state.write_bytes(damage(state.read_bytes()))
    err = one_line_error(capsys, ["render", str(run)])
    assert err == f"icarl render: error: {state} is not a learner state: {problem}\n"
    assert not list(run.glob("*.mp4"))


def test_the_mp4_writer_takes_the_ends_of_the_fps_range(tmp_path: Path) -> None:
    for fps in (MIN_FPS, MAX_FPS):
        writer = cv2.VideoWriter(str(tmp_path / "ep.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), fps, (64, 48))
        assert writer.isOpened(), fps
        writer.release()


@pytest.mark.parametrize("flags,message", [
    (["--seed", "-1"], "--seed must be non-negative, got -1"),
    (["--fps", "inf"], "--fps must be in [0.01, 1000], got inf"),  # would never end
    (["--fps", "0"], "--fps must be in [0.01, 1000], got 0.0"),
    (["--fps", "0.001"], "--fps must be in [0.01, 1000], got 0.001"),  # the MP4 writer refuses it
    (["--fps", "1e9"], "--fps must be in [0.01, 1000], got 1000000000.0"),  # the MP4 writer refuses it
    (["--width", "100000", "--height", "100000"], "--width and --height must be even and in [16, 4096]"),
    (["--width", "15"], "--width and --height must be even and in [16, 4096], got 15x480"),
    (["--rig", "mujocoo"], "unknown rig 'mujocoo': icarl render films on kinematic or mujoco"),
])
def test_bad_flags_are_one_line_errors(run_dir: Path, tmp_path: Path, capsys, flags, message) -> None:
    err = one_line_error(capsys, ["render", str(run_dir), "--out", str(tmp_path / "ep.mp4"), *flags])
    assert message in err
    assert not (tmp_path / "ep.mp4").exists()


@pytest.mark.parametrize("edit,problem", [
    (lambda summary: summary.update(case=7), "its case is 7, not 1 or 2"),
    (lambda summary: summary.update(case=None), "its case is null, not 1 or 2"),
    (lambda summary: summary.pop("rig"), "it has no 'rig'"),
    (lambda summary: summary.update(rig=3), "its rig is 3, not a rig name"),
])
def test_a_summary_that_is_not_a_run_summary_is_named(run_dir: Path, tmp_path: Path, capsys, edit, problem) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run, ignore=shutil.ignore_patterns("*.mp4"))
    summary = json.loads((run / "summary.json").read_text())
    edit(summary)
    (run / "summary.json").write_text(json.dumps(summary))
    err = one_line_error(capsys, ["render", str(run)])
    assert err == f"icarl render: error: {run / 'summary.json'} is not a run summary: {problem}\n"


def test_a_serial_run_is_refused_before_its_port_is_opened(run_dir: Path, tmp_path: Path, capsys) -> None:
    """A serial robot reports no pose to draw: said before any robot is
    contacted (the port here does not even exist), unless --rig gives a rig
    that can be filmed."""
    run = tmp_path / "run"
    shutil.copytree(run_dir, run, ignore=shutil.ignore_patterns("*.mp4"))
    summary = json.loads((run / "summary.json").read_text())
    summary["rig"] = "serial:/nonexistent/robot"
    (run / "summary.json").write_text(json.dumps(summary))
    err = one_line_error(capsys, ["render", str(run), "--no-progress"])
    assert f"{run} was trained on serial:/nonexistent/robot, which cannot be filmed" in err
    err = one_line_error(capsys, ["render", str(run), "--rig", "serial:/dev/null", "--no-progress"])
    assert "--rig serial:/dev/null cannot be filmed" in err
    assert main(["render", str(run), "--rig", "kinematic", "--no-progress", "--width", "64", "--height", "48"]) == 0


def test_an_out_that_is_no_mp4_or_no_regular_file_is_refused(run_dir: Path, tmp_path: Path, capsys) -> None:
    """OpenCV picks its writer by the name (a .gif wrote one frame and left
    temporary files behind), and the rename would put the video in place of
    a device or a pipe: refused, with nothing written."""
    render_to = ["render", str(run_dir), "--no-progress", "--width", "64", "--height", "48", "--out"]
    for name in ("ep.gif", "ep.png", "ep"):
        err = one_line_error(capsys, render_to + [str(tmp_path / name)])
        assert f"--out {tmp_path / name}: the video is an MP4: give a file name ending in .mp4" in err
    pipe = tmp_path / "pipe.mp4"
    os.mkfifo(pipe)
    err = one_line_error(capsys, render_to + [str(pipe)])
    assert "is not a regular file (a device, a pipe or a socket)" in err
    assert pipe.is_fifo()
    dangling = tmp_path / "dangling.mp4"
    dangling.symlink_to(tmp_path / "nowhere" / "x.mp4")
    err = one_line_error(capsys, render_to + [str(dangling)])
    assert f"--out {dangling}: is a symbolic link to nothing" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling.mp4", "pipe.mp4"]


def test_an_out_that_links_to_a_video_replaces_the_video_not_the_link(run_dir: Path, tmp_path: Path) -> None:
    (tmp_path / "videos").mkdir()
    target = tmp_path / "videos" / "real.mp4"
    target.write_bytes(b"an older video")
    link = tmp_path / "latest.mp4"
    link.symlink_to(target)
    assert main(["render", str(run_dir), "--no-progress", "--width", "64", "--height", "48", "--out", str(link)]) == 0
    assert link.is_symlink() and link.resolve() == target
    assert len(decode(target)) > hold_frames(20.0)


def test_the_view_widens_to_keep_a_wandering_rig_in_the_frame() -> None:
    """Case 2 with an untrained learner: the trailer wanders far past the
    start and the goal, which alone frame the first view. Each step the
    rig's outlines stay inside the picture, a foot from its edge."""
    from icarl.config import Config
    from icarl.outline import BodyGeometry, outlines
    from icarl.render import FOOT, TopDownView
    from icarl.robot import InitialConditions
    from icarl.run import setup

    task, learner, _ = setup("baseline", 8, 2, Config.defaults("baseline"), 3)
    learner.learning = False
    rig = KinematicRig(task, learner.config.kinematic)
    poses = []
    result = run_trial(rig, learner, task, InitialConditions(0.5, 2.5), on_step=lambda obs: poses.append(rig.pose()))
    assert result.steps > 300
    width, height = 320, 240
    fixed, view = TopDownView(width, height, BodyGeometry(), 3.0), TopDownView(width, height, BodyGeometry(), 3.0)
    fixed.fit(poses[0])
    view.fit(poses[0])
    widened, outside = 0, 0
    for pose in poses:
        widened += view.follow(pose)
        corners = np.concatenate([body[0, :4] for body in outlines(np.array([pose]), BodyGeometry())])
        lo, hi = view.visible()
        assert np.all(corners >= lo + FOOT - 1e-9) and np.all(corners <= hi - FOOT + 1e-9)
        px = view.pixels(corners)
        assert px[:, 0].min() >= 0 and px[:, 0].max() < width and px[:, 1].min() >= 0 and px[:, 1].max() < height
        lo, hi = fixed.visible()
        outside += not (np.all(corners >= lo) and np.all(corners <= hi))
    assert outside > 50 and widened > 0  # the start's view alone loses the rig


def test_an_interrupted_run_is_named_as_one_to_resume(run_dir: Path, tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.json").write_text("{}")
    err = one_line_error(capsys, ["render", str(run)])
    assert f"{run} has no learner state (learner.npz): its run was interrupted; resume it" in err


def test_a_learner_of_another_run_is_refused(run_dir: Path, tmp_path: Path, capsys) -> None:
    """A learner.npz copied in from another run: its case, size or system
    are not the summary's."""
    for name, other_args, problem in (("case", {"case": 2}, "its input ranges are not those of case 1"),
                                      ("size", {"size": 5}, "its size is 5, the summary's 8"),
                                      ("system", {"system": "direct"}, "its system is 'direct', the summary's 'indexed'")):
        other = tmp_path / f"other-{name}"
        train(TrainArgs(trials=1, out=other, progress=False, **other_args))
        run = tmp_path / f"run-{name}"
        shutil.copytree(run_dir, run, ignore=shutil.ignore_patterns("*.mp4"))
        shutil.copy(other / "learner.npz", run / "learner.npz")
        err = one_line_error(capsys, ["render", str(run)])
        assert f"{run / 'learner.npz'} is not the learner of {run / 'summary.json'}: {problem}" in err


def test_a_pose_of_diverged_physics_leaves_the_view_as_it_was() -> None:
    """An aborted MuJoCo trial's last pose can be NaN: the frame keeps its
    view (widened to NaN, every later frame failed to draw)."""
    from icarl.outline import BodyGeometry
    from icarl.render import TopDownView
    from icarl.robot import Pose

    view = TopDownView(320, 240, BodyGeometry(), 3.0)
    start = Pose(11.0, 0.0, 0.0, 0.0, 0.0, 0.0, -72.0, 0.0)
    view.fit(start)
    before = view.visible()
    nan = math.nan
    assert not view.follow(Pose(nan, nan, nan, nan, nan, nan, -72.0, 0.0))
    assert np.array_equal(view.visible()[0], before[0]) and np.array_equal(view.visible()[1], before[1])
    assert view.draw(start, np.zeros((0, 2))).shape == (240, 320, 3)


def test_a_stopped_render_keeps_the_episodes_it_filmed(run_dir: Path, tmp_path: Path, capsys, monkeypatch) -> None:
    """SIGTERM (or Ctrl-C) in episode 18 of 50 lost the 17 filmed, against
    every command's rule of keeping what it finished; in the first, there is
    nothing to keep."""
    import icarl.render

    filmed = icarl.render.run_trial
    calls = []

    def stopped_in_the_third(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return filmed(*args, **kwargs)

    monkeypatch.setattr(icarl.render, "run_trial", stopped_in_the_third)
    out = tmp_path / "kept.mp4"
    argv = ["render", str(run_dir), "--episodes", "5", "--no-progress", "--width", "64", "--height", "48"]
    assert main([*argv, "--out", str(out)]) == 130
    assert capsys.readouterr().err == (f"icarl render: interrupted: 2 of 5 episodes written to {out} (the video ends "
                                       "where episode 3 was stopped)\n")
    assert cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FRAME_COUNT) > 2 * hold_frames(20.0)  # two episodes held
    calls[:] = [1, 1]  # the next call is the third: the first episode's
    none = tmp_path / "none.mp4"
    assert main([*argv, "--out", str(none)]) == 130
    assert capsys.readouterr().err == "icarl render: interrupted\n"
    assert not none.exists() and list(tmp_path.iterdir()) == [out]
