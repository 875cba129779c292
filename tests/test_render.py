"""``icarl render``: decode the MP4 with OpenCV and check it against the episodes."""

from __future__ import annotations

import json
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


def test_video_has_one_frame_per_step_and_frames_change(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "ep.mp4"
    results = render(RenderArgs(run=run_dir, out=out, episodes=2, seed=5, width=320, height=240))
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
