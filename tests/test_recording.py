"""Rerun recordings, read back with ``rerun.chunk.RrdReader`` and checked
against the run that made them: the rig's states, the learner's weights and
summary.json."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from icarl.cli import main
from icarl.config import Config
from icarl.errors import UserError
from icarl.learner import Learner
from icarl.metrics import ULTIMATE_WINDOW, rolling_rate
from icarl.outline import BodyGeometry, outlines
from icarl.recording import (
    APPLICATION_ID,
    NEGATIVE_COLOUR,
    POSITIVE_COLOUR,
    RESPONSE_PIXELS,
    Recorder,
    Track,
    check_record_path,
    entity_paths,
    read_entity,
    recording_ids,
)
from icarl.recording_writer import TWIST_COLOUR, Resume, Writer, WriterSetup, sim_time_column, twists
from icarl.robot import InitialConditions, Outcome
from icarl.run import setup
from icarl.task import Task
from icarl.train import TrainArgs, train
from icarl.trial import TrialResult, run_trial
from sim.kinematic import KinematicConfig, KinematicRig
from cli_helpers import interrupted_then_resumed, one_line_error

TWIST = int.from_bytes(bytes([*TWIST_COLOUR, 255]), "big")  # Rerun's packed RGBA

WORLD = {"/world/goal", "/world/goal/radius", "/world/rig/truck", "/world/rig/trailer", "/world/rig/hitch",
         "/world/rig/trailer_path", "/angles/rig/hitch", "/angles/rig/goal"}
LEARNER = {"/scalars/success", "/scalars/success_rate", "/scalars/trial_length", "/scalars/eligibility_sum",
           "/input/response", "/input/trajectory"}
ONE_D = {"/input/partition/hitch_boundaries", "/input/partition/goal_boundaries",
         "/input/partition/hitch_weights", "/input/partition/goal_weights"}


def f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)


def scalar_series(path: Path, name: str) -> list[float]:
    return [row["Scalars:scalars"][0] for row in read_entity(path, f"/scalars/{name}")]


def run_recorded(tmp_path: Path, system: str, trials: int, record_every: int = 1, seed: int = 3):
    """Train with a Recorder, keeping what the test needs to check it: each
    trial's rig poses (from a hook of its own) and the learner's weights
    after each trial."""
    config = Config.load(None, system)
    task, learner, rng = setup(system, 4, 1, config, seed)
    rig = KinematicRig(task, config.kinematic)
    path = tmp_path / f"{system}.rrd"
    poses, weights, results, elig = [], [], [], []
    with Recorder(path, task, learner=learner, recording_id=f"test-{system}", record_every=record_every,
                  geometry=BodyGeometry(wheelbase=config.kinematic.wheelbase)) as recorder:
        for _ in range(trials):
            hook = recorder.trial_hook(rig)
            trial_poses: list = []

            def on_step(obs, hook=hook, trial_poses=trial_poses):
                hook(obs)
                trial_poses.append(rig.pose())
                if obs.outcome.ended:  # the eligibilities as learn() will settle them
                    decayed = learner.e * learner.params.decay ** (learner.t - learner.e_time)
                    elig.append(float(decayed.sum()))

            result = run_trial(rig, learner, task, task.sample_initial(rng), on_step=on_step)
            recorder.end_trial(result)
            poses.append(np.array(trial_poses))
            weights.append((learner.w_hitch.copy(), learner.w_goal.copy(), learner.w_grid.copy(), learner.v.copy()))
            results.append(result)
    return path, learner, poses, weights, results, elig


def test_train_record_matches_summary_and_saved_learner(tmp_path: Path) -> None:
    rrd, out = tmp_path / "run.rrd", tmp_path / "run"
    summary = train(TrainArgs(trials=12, out=out, record=rrd, progress=False, seed=1))
    plain = train(TrainArgs(trials=12, out=tmp_path / "plain", progress=False, seed=1))
    assert summary["successes"] == plain["successes"] and summary["lengths"] == plain["lengths"]

    reader = RrdReader(rrd)
    [recording] = reader.recordings()
    assert recording.application_id == APPLICATION_ID
    assert recording.recording_id == train_recording_id(trials=12, seed=1)
    assert recording.recording_id.startswith("train-indexed-size8-case1-seed1-kinematic-")
    assert len(reader.blueprints()) == 1  # the stored default layout

    paths = entity_paths(rrd)
    assert WORLD | LEARNER | ONE_D <= paths

    successes = scalar_series(rrd, "success")
    assert successes == summary["successes"]
    assert scalar_series(rrd, "trial_length") == summary["lengths"]
    np.testing.assert_array_equal(scalar_series(rrd, "success_rate"),
                                  rolling_rate(np.array(summary["successes"]), ULTIMATE_WINDOW))
    assert [row["trial"] for row in read_entity(rrd, "/scalars/success")] == list(range(12))

    # The last partition map is the saved learner's.
    learner = Learner.load(out / "learner.npz")
    hb, gb = (math.degrees(b) for b in learner.input_bounds)
    hitch = read_entity(rrd, "/input/partition/hitch_weights")[-1]
    goal = read_entity(rrd, "/input/partition/goal_weights")[-1]
    assert hitch["trial"] == goal["trial"] == 11
    np.testing.assert_array_equal(hitch["weight"], learner.w_hitch)
    np.testing.assert_array_equal(goal["weight"], learner.w_goal)
    np.testing.assert_array_equal(np.array(hitch["Points2D:positions"])[:, 0], f32(learner.w_hitch * hb))
    np.testing.assert_array_equal(np.array(goal["Points2D:positions"])[:, 1], f32(learner.w_goal * gb))
    bounds = read_entity(rrd, "/input/partition/hitch_boundaries")[-1]["LineStrips2D:strips"]
    w = learner.w_hitch * hb
    np.testing.assert_allclose([strip[0][0] for strip in bounds], (w[:-1] + w[1:]) / 2, rtol=1e-6)


def test_trailer_path_and_outlines_equal_the_rig_states(tmp_path: Path) -> None:
    rrd, learner, poses, weights, results, elig = run_recorded(tmp_path, "indexed", trials=4)
    paths = read_entity(rrd, "/world/rig/trailer_path")
    trucks = read_entity(rrd, "/world/rig/truck")
    hitches = read_entity(rrd, "/world/rig/hitch")
    first = 0
    for trial, (states, result) in enumerate(zip(poses, results)):
        assert states.shape[0] == result.steps + 1  # step 0 and every step after
        last = [row for row in paths if row["trial"] == trial][-1]
        assert last["step"] == first + result.steps
        np.testing.assert_array_equal(last["LineStrips2D:strips"][0], f32(states[:, 4:6]))
        rows = [row for row in trucks if row["trial"] == trial]
        assert [row["step"] for row in rows] == list(range(first, first + result.steps + 1))
        truck, _ = outlines(states, BodyGeometry())
        np.testing.assert_array_equal(np.array([row["LineStrips2D:strips"][0] for row in rows]), f32(truck))
        np.testing.assert_array_equal([row["Points2D:positions"][0] for row in hitches if row["trial"] == trial],
                                      f32(states[:, 0:2]))
        first += result.steps + 1
    # sim_time is step times the control period
    assert trucks[-1]["sim_time"] == pytest.approx(trucks[-1]["step"] * 0.05)
    # readings and ground truth per step (the kinematic rig has no noise)
    hitch = read_entity(rrd, "/angles/rig/hitch")
    assert len(hitch) == sum(r.steps + 1 for r in results)
    np.testing.assert_allclose([row["Scalars:scalars"] for row in hitch if row["trial"] == 0],
                               np.degrees(np.stack([[[math.remainder(p[2] - p[3], 2 * math.pi)] * 2
                                                     for p in poses[0]]])[0]), atol=1e-4)
    np.testing.assert_allclose(scalar_series(rrd, "eligibility_sum"), elig, rtol=1e-12)


@pytest.mark.parametrize("system", ["indexed", "direct", "baseline"])
def test_partition_map_equals_weights_at_each_trial(tmp_path: Path, system: str) -> None:
    rrd, learner, poses, weights, results, elig = run_recorded(tmp_path, system, trials=5)
    hb, gb = (math.degrees(b) for b in learner.input_bounds)
    if system == "direct":
        points = read_entity(rrd, "/input/partition/lattice_points")
        edges = read_entity(rrd, "/input/partition/lattice_edges")
        assert [row["trial"] for row in points] == list(range(5))
        for row, edge_row, (_, _, grid, _) in zip(points, edges, weights):
            np.testing.assert_array_equal(row["weight"], grid.ravel())
            np.testing.assert_array_equal(row["Points2D:positions"], f32(grid * [hb, gb]))
            lattice = (grid * [hb, gb]).reshape(4, 4, 2)
            strips = edge_row["LineStrips2D:strips"]
            assert len(strips) == 8  # 4 rows and 4 columns of the lattice
            np.testing.assert_array_equal(strips[1], f32(lattice[1]))  # row 1 in column order
            np.testing.assert_array_equal(strips[4 + 2], f32(lattice[:, 2]))  # column 2 in row order
        return
    hitch = read_entity(rrd, "/input/partition/hitch_weights")
    goal = read_entity(rrd, "/input/partition/goal_weights")
    boundaries = read_entity(rrd, "/input/partition/hitch_boundaries")
    assert [row["trial"] for row in hitch] == list(range(5))
    for h, g, b, (w_hitch, w_goal, _, _) in zip(hitch, goal, boundaries, weights):
        np.testing.assert_array_equal(h["weight"], w_hitch)
        np.testing.assert_array_equal(g["weight"], w_goal)
        x = [strip[0][0] for strip in b["LineStrips2D:strips"]]
        w = w_hitch * hb
        np.testing.assert_allclose(x, (w[:-1] + w[1:]) / 2, rtol=1e-6)
        # a boundary between neighbours running against the map's direction is drawn red (a twist)
        red = [colour == TWIST for colour in b["LineStrips2D:colors"]]
        ascending = w[-1] > w[0]
        assert red == [bool((w[i + 1] < w[i]) if ascending else (w[i + 1] > w[i])) for i in range(3)]
    if system == "baseline":  # fixed grid lines at the box edges
        np.testing.assert_allclose(x, (-1 + 2 * np.arange(1, 4) / 4) * hb, rtol=1e-6)


def test_twist_is_visible(tmp_path: Path) -> None:
    config = Config.load(None, "indexed")
    task, learner, _ = setup("indexed", 4, 1, config, 0)
    learner.w_hitch[:] = [-0.5, 0.2, -0.1, 0.6]  # units 1 and 2 out of order
    rrd = tmp_path / "twist.rrd"
    with Recorder(rrd, task, learner=learner, recording_id="twist") as recorder:
        recorder.log_learner(0, TrialResult(Outcome.FAILURE, 10), np.zeros((0, 2)), 0.0)
    colours = read_entity(rrd, "/input/partition/hitch_boundaries")[0]["LineStrips2D:colors"]
    assert [c == TWIST for c in colours] == [False, True, False]


def test_a_map_ordered_either_way_has_no_twist() -> None:
    assert not twists(np.array([-0.6, -0.1, 0.3, 0.7])).any()
    assert not twists(np.array([0.7, 0.3, -0.1, -0.6])).any()
    assert twists(np.array([0.7, 0.3, 0.5, -0.6])).tolist() == [False, True, False]


def test_response_map_shows_the_selected_output_sign(tmp_path: Path) -> None:
    rrd, learner, *_ = run_recorded(tmp_path, "indexed", trials=3)
    row = read_entity(rrd, "/input/response")[-1]
    assert row["trial"] == 2
    image = np.array(row["Image:buffer"][0], dtype=np.uint8).reshape(64, 64, 3)
    # an independent nearest-weight selection at the pixel centres:
    # columns run over the hitch angle, rows over the goal angle from the top (+bound)
    centres = (np.arange(64) + 0.5) / 64 * 2 - 1
    unit_h = np.abs(learner.w_hitch[None, :] - centres[:, None]).argmin(axis=1)
    unit_g = np.abs(learner.w_goal[None, :] - (-centres)[:, None]).argmin(axis=1)
    v = learner.v[unit_h[None, :] * 4 + unit_g[:, None]]
    positive = image[..., 2] > image[..., 0]  # blue over red: steer +
    assert (positive == (v >= 0)).all()
    # paler the weaker: white at 0, the full colour at the largest |v| of the network
    hue = np.where((v >= 0)[..., None], POSITIVE_COLOUR, NEGATIVE_COLOUR)
    strength = (np.abs(v) / np.abs(learner.v).max())[..., None]
    np.testing.assert_array_equal(image, np.round(255 - strength * (255 - hue)).astype(np.uint8))


def test_record_every_keeps_world_for_every_nth_trial_only(tmp_path: Path) -> None:
    rrd, *_ = run_recorded(tmp_path, "indexed", trials=7, record_every=3)
    assert sorted({row["trial"] for row in read_entity(rrd, "/world/rig/truck")}) == [0, 3, 6]
    assert sorted({row["trial"] for row in read_entity(rrd, "/angles/rig/goal")}) == [0, 3, 6]
    assert [row["trial"] for row in read_entity(rrd, "/scalars/success")] == list(range(7))
    assert [row["trial"] for row in read_entity(rrd, "/input/partition/goal_weights")] == list(range(7))


def test_two_rigs_overlaid_in_two_colours(tmp_path: Path) -> None:
    """The fidelity layout: two rigs driven by one steering sequence, logged
    into one world view under their own labels and colours."""
    task = Task.for_case(1)
    rigs = {"kinematic": KinematicRig(task), "mujoco": KinematicRig(task, KinematicConfig(substeps=4))}
    rrd = tmp_path / "fidelity.rrd"
    states = {label: [] for label in rigs}
    with Recorder(rrd, task, recording_id="fidelity-test", labels=tuple(rigs)) as recorder:
        tracks = [Track(label) for label in rigs]
        for trial in range(2):
            for track, (label, rig) in zip(tracks, rigs.items()):
                track.clear()
                states[label].clear()
                obs = rig.reset(InitialConditions(0.1 * trial, 0.3))
                while True:
                    track.record(obs, rig)
                    states[label].append(rig.pose())
                    if obs.outcome.ended or obs.step >= 30:
                        break
                    obs = rig.step(task.steering(math.sin(obs.step / 5)))
            recorder.log_world(trial, tracks)
    paths = entity_paths(rrd)
    for label in rigs:
        assert {f"/world/{label}/truck", f"/world/{label}/trailer_path", f"/angles/{label}/hitch"} <= paths
        last = read_entity(rrd, f"/world/{label}/trailer_path")[-1]
        assert last["trial"] == 1
        np.testing.assert_array_equal(last["LineStrips2D:strips"][0], f32(np.array(states[label])[:, 4:6]))
    colours = {label: read_entity(rrd, f"/world/{label}/truck", static=True)[0]["LineStrips2D:colors"]
               for label in rigs}
    assert colours["kinematic"] != colours["mujoco"]
    assert not any(p.startswith(("/scalars", "/input/")) for p in paths)  # no learner: no learner views


def test_the_writer_writes_what_it_was_sent_after_the_run_is_gone_with_syncs_queued(tmp_path: Path) -> None:
    """A run that dies (a second Ctrl-C, SIGKILL) while the writer lags still
    has checkpoint syncs in the writer's inbox: their answers then go
    nowhere, and the writer must go on writing the trials sent after them."""
    task = Task.for_case(1)
    rig = KinematicRig(task)
    rrd = tmp_path / "run.rrd"
    recorder = Recorder(rrd, task, recording_id="gone-test")
    recorder._replies.close()  # the run's end of the answers, as when its process is gone
    track = Track("rig")
    for trial in range(6):
        track.clear()
        obs = rig.reset(InitialConditions(0.05 * trial, 0.2))
        while True:
            track.record(obs, rig)
            if obs.outcome.ended or obs.step >= 10:
                break
            obs = rig.step(task.steering(1.0))
        recorder.log_world(trial, [track])
        recorder.request_sync()  # one after every trial, each answered into a closed pipe
    recorder._conn.close()  # the run's end of the messages: EOF, once the writer has read them all
    assert recorder._writer.wait(timeout=120) == 0
    assert sorted({row["trial"] for row in read_entity(rrd, "/world/rig/trailer_path")}) == list(range(6))


def _recording_run(tmp_path: Path, rrd: Path) -> subprocess.Popen:
    """A long ``icarl train --record`` run (in a session of its own, with its
    writer), once its first checkpoint is written: with ``--record`` that
    comes once the recording holds the checkpoint's 50 trials. (Polling the
    growing file itself instead can miss for minutes on a loaded machine:
    each read of it may end mid-message.)"""
    cmd = [sys.executable, "-m", "icarl.cli", "train", "--trials", "100000", "--no-progress",
           "--out", str(tmp_path / "run"), "--record", str(rrd)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    checkpoint = tmp_path / "run" / "checkpoint.json"
    deadline = time.monotonic() + 300
    while not checkpoint.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail(f"the run wrote no checkpoint in 300 s: {proc.stderr.read().decode()}")
        time.sleep(0.1)
    return proc


def test_killed_run_leaves_a_readable_recording(tmp_path: Path) -> None:
    """SIGKILL a recording run midway, its writer process too: what was
    flushed at each trial end reads back."""
    rrd = tmp_path / "killed.rrd"
    proc = _recording_run(tmp_path, rrd)
    os.killpg(proc.pid, signal.SIGKILL)  # the run and its recording writer at once
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "run" / "summary.json").exists()  # it really died midway
    trials = [row["trial"] for row in read_entity(rrd, "/scalars/success")]
    assert len(trials) >= 5 and trials == list(range(len(trials)))
    world = {row["trial"] for row in read_entity(rrd, "/world/rig/trailer_path")}
    assert set(range(len(trials) - 1)) <= world
    assert len(read_entity(rrd, "/input/partition/hitch_weights")) >= len(trials) - 1


def _killed_after_first_checkpoint(tmp_path: Path) -> tuple[list[str], Path, int]:
    """Start a 300-trial recording run and SIGKILL it and its writer just
    after its first checkpoint (trial 50; on a loaded machine the next may
    have come first); return the command, the file and the trials the
    checkpoint holds."""
    rrd = tmp_path / "run.rrd"
    cmd = [sys.executable, "-m", "icarl.cli", "train", "--trials", "300", "--no-progress",
           "--out", str(tmp_path / "run"), "--record", str(rrd)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    checkpoint = tmp_path / "run" / "checkpoint.json"
    try:
        deadline = time.monotonic() + 120
        while not checkpoint.exists():
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no checkpoint in 120 s"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    trials_done = json.loads(checkpoint.read_text())["trials_done"]
    assert trials_done in (50, 100, 150, 200, 250)
    # the checkpoint waited for the recording: it holds at least those trials
    assert len(read_entity(rrd, "/scalars/success")) >= trials_done
    return cmd, rrd, trials_done


def test_resumed_run_keeps_what_was_recorded(tmp_path: Path) -> None:
    """Kill a recording run (and its writer) past its first checkpoint, rerun
    the command: the one recording holds every trial once, on continuous
    timelines, with the run's outcomes; the trials recorded after the
    checkpoint, which the resumed run repeats, are not kept twice."""
    stale = tmp_path / "run.rrd.before-resume"
    stale.write_bytes(b"left by another run")  # a fresh run discards it
    cmd, rrd, _ = _killed_after_first_checkpoint(tmp_path)
    assert not stale.exists()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "resuming" in done.stderr
    # The writer goes on past the checkpoint, so the kill may cut a message it
    # was writing: the resume then says so and carries over what reads.
    warnings = [line for line in done.stderr.splitlines() if "warning" in line]
    assert all("the earlier recording is cut off inside a message" in line for line in warnings), done.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    rows = read_entity(rrd, "/scalars/success")
    assert [row["trial"] for row in rows] == list(range(300))
    assert [int(row["Scalars:scalars"][0]) for row in rows] == summary["successes"]
    lengths = summary["lengths"]
    ends = np.cumsum(np.array(lengths) + 1) - 1  # each trial's last observation on the step timeline
    assert [row["step"] for row in rows] == ends.tolist()
    assert [row["Scalars:scalars"][0] for row in read_entity(rrd, "/scalars/trial_length")] == lengths
    assert {row["trial"] for row in read_entity(rrd, "/world/rig/trailer_path")} == set(range(300))
    assert not stale.exists()
    # the checkpoint, written once the recording caught up, held the learner
    # as it was at that trial: the resumed run is the uninterrupted one
    plain = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--trials", "300", "--no-progress",
                            "--out", str(tmp_path / "plain")], capture_output=True, text=True, timeout=300)
    assert plain.returncode == 0, plain.stderr
    uninterrupted = json.loads((tmp_path / "plain" / "summary.json").read_text())
    assert (summary["outcomes"], summary["lengths"]) == (uninterrupted["outcomes"], uninterrupted["lengths"])


def test_a_resume_with_another_record_every_goes_on_at_it(tmp_path: Path) -> None:
    """--record-every is not part of the run: the resumed trials take the new one."""
    cmd, rrd, trials_done = _killed_after_first_checkpoint(tmp_path)
    done = subprocess.run([*cmd, "--record-every", "7"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    world = {row["trial"] for row in read_entity(rrd, "/world/rig/trailer_path")}
    assert world == set(range(trials_done)) | {k for k in range(trials_done, 300) if k % 7 == 0}
    assert [row["trial"] for row in read_entity(rrd, "/scalars/success")] == list(range(300))


def _cut_inside_a_message(data: bytes, at: int) -> bytes:
    """``data`` cut off at ``at`` bytes, or a little before: the first cut
    from there down that rerun's reader refuses (one on a message boundary
    reads)."""
    path = Path(os.environ.get("TMPDIR", "/tmp")) / f"icarl-cut-{os.getpid()}.rrd"
    try:
        while True:
            path.write_bytes(data[:at])
            if recording_ids(path) is None:
                return data[:at]
            at -= 1
    finally:
        path.unlink(missing_ok=True)


def test_resume_over_a_recording_cut_inside_a_message_carries_what_reads(tmp_path: Path) -> None:
    """A file cut inside its last message cannot be read back as a whole:
    the resume carries it over as far as it reads, says so in one line,
    keeps the file, and records from the checkpoint on."""
    cmd, rrd, trials_done = _killed_after_first_checkpoint(tmp_path)
    data = rrd.read_bytes()
    before = sorted({row["trial"] for row in read_entity(rrd, "/scalars/success")})
    cut = _cut_inside_a_message(data, len(data) - 100)
    rrd.write_bytes(cut)
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    warning = [line for line in done.stderr.splitlines() if "warning" in line]
    assert len(warning) == 1 and "cut off inside a message" in warning[0], done.stderr
    assert "carried it over as far as it reads" in warning[0] and f"every trial from {trials_done}" in warning[0]
    assert (tmp_path / "run.rrd.unreadable").read_bytes() == cut
    assert not list(tmp_path.glob("*.salvage"))
    held = [row["trial"] for row in read_entity(rrd, "/scalars/success")]
    carried = [trial for trial in held if trial < trials_done]
    # the cut loses no more than the last trial's messages
    assert carried == [trial for trial in before if trial < trials_done][:len(carried)]
    assert len(carried) >= min(len(before), trials_done) - 1
    assert f"holds trials 0-{carried[-1]} of the earlier one" in warning[0]
    assert held == carried + list(range(trials_done, 300))


def test_a_trial_cut_before_its_scalars_is_not_carried_half_logged(tmp_path: Path) -> None:
    """A cut inside a trial's world view (logged before its scalars) leaves
    that trial torn: the resume carries whole trials only."""
    cmd, rrd, trials_done = _killed_after_first_checkpoint(tmp_path)
    data = rrd.read_bytes()
    at = len(data) // 3
    while True:  # a cut at which the readable part holds a trial's world view but not its scalars
        cut = _cut_inside_a_message(data, at)
        rrd.write_bytes(cut)
        scalars = {row["trial"] for row in read_entity(rrd, "/scalars/success")}
        torn = {row["trial"] for row in read_entity(rrd, "/world/rig/truck")} - scalars
        if torn and max(torn) < trials_done:
            break
        at = len(cut) - 2000
        assert at > 0, "no cut leaves a torn trial"
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for entity in ("/world/rig/truck", "/world/rig/trailer_path", "/scalars/success"):
        held = {row["trial"] for row in read_entity(rrd, entity)}
        assert held == scalars | set(range(trials_done, 300)) if entity != "/world/rig/trailer_path" else \
            held <= scalars | set(range(trials_done, 300)), entity


def test_a_recording_cut_inside_a_message_reads_up_to_the_cut(tmp_path: Path) -> None:
    """What a writer killed mid-write leaves: rerun's reader refuses the
    file as a whole; read_entity reads every message before the cut, as the
    uncut file holds them."""
    rrd = tmp_path / "run.rrd"
    train(TrainArgs(trials=10, out=tmp_path / "run", record=rrd, progress=False))
    data = rrd.read_bytes()
    whole = {entity: read_entity(rrd, entity) for entity in ("/scalars/success", "/world/rig/trailer_path")}
    assert len(whole["/scalars/success"]) == 10
    assert read_entity(rrd, "scalars/success") == whole["/scalars/success"]  # as docs/recording.md names it
    for fraction in (0.3, 0.6, 0.9):
        cut = _cut_inside_a_message(data, int(len(data) * fraction))
        rrd.write_bytes(cut)
        with pytest.raises(RuntimeError, match="decode"):
            list(RrdReader(rrd).stream())
        success = read_entity(rrd, "/scalars/success")
        assert {"/scalars/success", "/world/rig/trailer_path"} <= entity_paths(rrd)  # the figure script's first read
        assert 0 < len(success) <= (9 if fraction < 0.5 else 10)
        assert success == whole["/scalars/success"][:len(success)]
        path = read_entity(rrd, "/world/rig/trailer_path")
        assert len(success) - 1 <= len({row["trial"] for row in path})
        assert path == whole["/world/rig/trailer_path"][:len(path)]
    rrd.write_bytes(b"RRF2" + bytes(100))  # nothing in it decodes: rerun's own error
    with pytest.raises(RuntimeError):
        read_entity(rrd, "/scalars/success")


def test_unwritable_record_path_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    base = ["train", "--trials", "2", "--no-progress", "--out", str(tmp_path / "run")]
    err = one_line_error(capsys, base + ["--record", str(tmp_path / "missing" / "x.rrd")])
    assert "--record" in err and "does not exist" in err
    err = one_line_error(capsys, base + ["--record", str(tmp_path)])
    assert "is a directory" in err
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permission bits: use a path under a file instead
            target = tmp_path / "run.txt"
            target.write_text("")
            err = one_line_error(capsys, base + ["--record", str(target / "x.rrd")])
            assert "is not a folder" in err
        else:
            err = one_line_error(capsys, base + ["--record", str(locked / "x.rrd")])
            assert "cannot write" in err
    finally:
        locked.chmod(0o700)
    assert not (tmp_path / "run" / "summary.json").exists()


def test_a_record_path_that_is_a_dangling_link_a_pipe_or_a_run_file_is_a_one_line_error(tmp_path: Path,
                                                                                     capsys) -> None:
    """Through a link to nothing the link became the recording and an empty
    target stayed; a FIFO hung the command for ever; and a run file named as
    the recording (its summary.json) was written over by the run. (A link to
    a file or a device is followed: a test below records onto /dev/full.)"""
    base = ["train", "--trials", "2", "--no-progress", "--out", str(tmp_path / "run")]
    link = tmp_path / "link.rrd"
    link.symlink_to(tmp_path / "target.rrd")
    err = one_line_error(capsys, base + ["--record", str(link)])
    assert err == f"icarl train: error: --record {link}: is a symbolic link to nothing ({tmp_path / 'target.rrd'}): " \
                  "give the file itself\n"
    assert link.is_symlink() and not (tmp_path / "target.rrd").exists()
    fifo = tmp_path / "fifo.rrd"
    os.mkfifo(fifo)
    err = one_line_error(capsys, base + ["--record", str(fifo)])
    assert err == f"icarl train: error: --record {fifo}: is a pipe or a socket: give a file name such as run.rrd\n"
    for name in ("summary.json", "learner.npz", "checkpoint.json", "learning_curve.png"):
        err = one_line_error(capsys, base + ["--record", str(tmp_path / "run" / name)])
        assert err == (f"icarl train: error: --record {tmp_path / 'run' / name}: is one of the files this command "
                       f"writes in {tmp_path / 'run'}: give another name, such as run.rrd\n")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "summary.json").symlink_to("summary.json")  # a loop: one line all the same
    err = one_line_error(capsys, base + ["--record", str(tmp_path / "run" / "summary.json")])
    assert "is one of the files this command writes in" in err
    fidelity = ["fidelity", "--trials", "1", "--duration", "1", "--out", str(tmp_path / "cmp")]
    for name in ("fidelity.json", "fidelity.png"):
        err = one_line_error(capsys, fidelity + ["--record", str(tmp_path / "cmp" / name)])
        assert err == (f"icarl fidelity: error: --record {tmp_path / 'cmp' / name}: is one of the files this "
                       f"command writes in {tmp_path / 'cmp'}: give another name, such as run.rrd\n")


def test_record_every_zero_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    err = one_line_error(capsys, ["train", "--trials", "2", "--no-progress", "--out", str(tmp_path / "run"),
                                  "--record", str(tmp_path / "x.rrd"), "--record-every", "0"])
    assert "--record-every must be at least 1, got 0" in err
    for every in ("5", "1"):  # without --record it would do nothing, whatever N
        err = one_line_error(capsys, ["train", "--trials", "2", "--no-progress", "--out", str(tmp_path / "run"),
                                      "--record-every", every])
        assert "--record-every needs --record PATH.rrd" in err
    assert not (tmp_path / "run").exists()


def test_selected_neurons_are_the_ones_act_fires(tmp_path: Path) -> None:
    for system in ("baseline", "direct", "indexed"):
        config = Config.load(None, system)
        task, learner, rng = setup(system, 5, 2, config, 7)
        hitch = rng.uniform(-1.6, 1.6, 200)
        goal = rng.uniform(-3.1, 3.1, 200)
        chosen = learner.selected_neurons(hitch, goal)
        assert not learner.e.any()  # selecting fires nothing
        for h, g, k in zip(hitch, goal, chosen):
            before = learner.e.copy()
            assert learner.act(h, g) == learner.v[k]
            assert np.flatnonzero(learner.e != before).tolist() == [k]


FIGURE = Path(__file__).resolve().parent.parent / "scripts" / "recording_figure.py"


def figure_script(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(FIGURE), *args], capture_output=True, text=True)


def figure_error(args: list[str], message: str) -> None:
    r = figure_script(*args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(f"recording_figure.py: error: {message}") and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr


def test_recording_figure_names_a_file_that_is_not_a_recording(tmp_path: Path) -> None:
    png = tmp_path / "fig.png"
    not_rrd = tmp_path / "notes.txt"
    not_rrd.write_text("not a recording\n")
    figure_error([str(not_rrd), str(png)], f"cannot read {not_rrd} as a Rerun recording: ")
    rrd, *_ = run_recorded(tmp_path, "indexed", trials=2)
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(rrd.read_bytes()[:300])  # rerun warns of the missing footer, then fails: one line all the same
    figure_error([str(cut), str(png)], f"cannot read {cut} as a Rerun recording: ")
    assert not png.exists()
    figure_error([str(rrd), str(tmp_path / "missing" / "fig.png")],
                 f"cannot write {tmp_path / 'missing' / 'fig.png'}: folder {tmp_path / 'missing'} does not exist")


def test_recording_figure_draws_the_last_whole_trial_of_a_file_cut_inside_a_message(tmp_path: Path) -> None:
    """A killed run's file, cut inside a trial's messages: the figure is of
    the last trial the file holds whole (its world view alone is not
    enough: the partition and response maps come at the trial's end)."""
    rrd, *_ = run_recorded(tmp_path, "indexed", trials=6)
    data = rrd.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(_cut_inside_a_message(data, len(data) * 2 // 3))
    held = {row["trial"] for row in read_entity(cut, "/input/response")}
    assert 0 < len(held) < 6 and {row["trial"] for row in read_entity(cut, "/world/rig/truck")} >= held
    png = tmp_path / "fig.png"
    r = figure_script(str(cut), str(png))
    assert r.returncode == 0 and png.read_bytes()[:4] == b"\x89PNG", r.stderr


def test_recording_figure_names_a_trial_the_recording_lacks(tmp_path: Path) -> None:
    rrd, *_ = run_recorded(tmp_path, "indexed", trials=7, record_every=3)  # world views of trials 0, 3, 6
    png = tmp_path / "fig.png"
    figure_error([str(rrd), str(png), "--trial", "2"],
                 f"--trial 2 is not in {rrd}: it holds the world view of 3 trials from 0 to 6 (not every one)")
    assert not png.exists()
    r = figure_script(str(rrd), str(png), "--trial", "3")
    assert r.returncode == 0 and png.read_bytes()[:4] == b"\x89PNG", r.stderr


def train_recording_id(**args) -> str:
    """The recording id ``icarl train`` gives the run of these TrainArgs."""
    from icarl.config import Config
    from icarl.recording import recording_id_for
    from icarl.train import run_identity

    run = TrainArgs(**args)
    return recording_id_for("train", run_identity(run, Config.load(run.config, run.system)))


def test_the_recording_id_follows_the_run_identity_not_the_serial_port(tmp_path: Path) -> None:
    """Runs a resume would not mix get different ids (trials, config); the
    same run on a robot that came back on another device keeps its id."""
    config = tmp_path / "wide.toml"
    config.write_text("[task]\ngoal_radius = 6.0\n")
    ids = {train_recording_id(trials=40), train_recording_id(trials=20), train_recording_id(trials=40, config=config)}
    assert len(ids) == 3
    assert train_recording_id(rig="serial:/dev/ttyUSB0") == train_recording_id(rig="serial:/dev/pts/7")
    assert train_recording_id(rig="serial:/dev/ttyUSB0").startswith("train-indexed-size8-case1-seed0-serial-")


def test_a_run_of_other_trials_or_config_does_not_take_over_a_recording(tmp_path: Path, capsys) -> None:
    rrd = tmp_path / "run.rrd"
    base = ["train", "--no-progress", "--record", str(rrd)]
    assert main(base + ["--trials", "4", "--out", str(tmp_path / "one")]) == 0
    before = rrd.read_bytes()
    err = one_line_error(capsys, base + ["--trials", "3", "--out", str(tmp_path / "two")])
    assert f"holds another recording ({train_recording_id(trials=4)})" in err
    assert rrd.read_bytes() == before


def test_a_recording_of_another_run_is_not_overwritten(tmp_path: Path, capsys) -> None:
    """A fresh run refuses a --record file that holds another run's
    recording; one of the same run is replaced; an unreadable one is kept
    aside, with a warning."""
    rrd = tmp_path / "run.rrd"
    base = ["train", "--trials", "3", "--no-progress", "--record", str(rrd)]
    assert main(base + ["--seed", "1", "--out", str(tmp_path / "one")]) == 0
    before = rrd.read_bytes()
    err = one_line_error(capsys, base + ["--seed", "2", "--out", str(tmp_path / "two")])
    assert f"holds another recording ({train_recording_id(trials=3, seed=1)})" in err
    assert rrd.read_bytes() == before and not (tmp_path / "two").exists()

    assert main(base + ["--seed", "1", "--out", str(tmp_path / "again")]) == 0
    assert RrdReader(rrd).recordings()[0].recording_id == train_recording_id(trials=3, seed=1)

    cut = rrd.read_bytes()[:-100]
    rrd.write_bytes(cut)
    capsys.readouterr()
    assert main(base + ["--seed", "2", "--out", str(tmp_path / "three")]) == 0
    assert "cannot be read back as a recording; kept as" in capsys.readouterr().err
    assert (tmp_path / "run.rrd.unreadable").read_bytes() == cut
    assert RrdReader(rrd).recordings()[0].recording_id == train_recording_id(trials=3, seed=2)


def test_ctrl_c_again_while_waiting_for_the_recording_still_saves_the_run(tmp_path: Path, monkeypatch) -> None:
    """Ctrl-C during trial 61, then again while the run waits for the
    writer to catch up: the checkpoint of the 60 finished trials is written
    all the same, and the recording holds them once the writer is done."""
    import icarl.train

    real_sync, real_run_trial = Recorder.sync, icarl.train.run_trial
    trials = []

    def sync_then_interrupted(self: Recorder) -> None:
        real_sync(self)
        raise KeyboardInterrupt  # as if the second Ctrl-C came while waiting

    def run_trial(*args, **kwargs):
        trials.append(len(trials))
        if len(trials) == 61:
            raise KeyboardInterrupt
        return real_run_trial(*args, **kwargs)

    monkeypatch.setattr(Recorder, "sync", sync_then_interrupted)
    monkeypatch.setattr(icarl.train, "run_trial", run_trial)
    rrd = tmp_path / "run.rrd"
    with pytest.raises(KeyboardInterrupt):
        train(TrainArgs(trials=100, out=tmp_path / "run", record=rrd, progress=False))
    assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["trials_done"] == 60
    assert [row["trial"] for row in _read_closed(rrd, "/scalars/success")] == list(range(60))


def test_a_dead_writer_stops_the_run_with_one_line_and_keeps_it(tmp_path: Path) -> None:
    """SIGKILL the writer alone: the run stops with one line naming the
    recording (exit 2) and checkpoints every trial it finished."""
    rrd = tmp_path / "run.rrd"
    proc = _recording_run(tmp_path, rrd)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    assert len(children) == 1  # the writer
    os.kill(int(children[0]), signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    err = err.decode()
    assert proc.returncode == 2
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert f"recording {rrd}: writer exited with status -9" in err
    done = json.loads((tmp_path / "run" / "checkpoint.json").read_text())["trials_done"]
    assert done >= len(read_entity(rrd, "/scalars/success")) >= 5  # no trial the recording holds is lost


def test_a_failing_writer_is_reported_once_with_its_cause(tmp_path: Path) -> None:
    """A recording onto a full disk (/dev/full): one line, naming the
    recording and the writer's own error, not only that it exited."""
    rrd = tmp_path / "full.rrd"
    rrd.symlink_to("/dev/full")
    done = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--trials", "30", "--no-progress",
                           "--out", str(tmp_path / "run"), "--record", str(rrd)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
    assert f"recording {rrd}:" in done.stderr and "No space left on device" in done.stderr


def test_a_disk_that_fills_mid_recording_is_one_line_with_its_cause(tmp_path: Path) -> None:
    """The file fills up part-way (a file-size limit: writes past 1 MB fail
    with EFBIG, as on a full disk with ENOSPC): Rerun's file sink logs an
    error on every later flush; the run says one line, with the first
    error's cause, and keeps its trials."""
    import resource

    def file_size_limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, 1_000_000))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a killed process

    rrd = tmp_path / "run.rrd"
    env = {key: value for key, value in os.environ.items() if key != "RUST_LOG"}
    env["TMPDIR"] = str(tmp_path / "none")  # the native log is kept in memory: the disk may be the full one
    done = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--trials", "200", "--no-progress",
                           "--out", str(tmp_path / "run"), "--record", str(rrd)],
                          capture_output=True, text=True, timeout=300, preexec_fn=file_size_limit, env=env)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "ERROR" not in done.stderr, done.stderr
    assert f"recording {rrd}:" in done.stderr and "File too large" in done.stderr, done.stderr
    assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["trials_done"] > 0


def test_ctrl_c_after_the_writer_died_reports_both(tmp_path: Path, monkeypatch, capsys) -> None:
    """The writer dies, then Ctrl-C comes during trial 30: the run keeps its
    29 trials, and the recording's failure is reported beside the interruption."""
    import icarl.train

    real_run_trial, calls = icarl.train.run_trial, []
    real_init, recorders = Recorder.__init__, []

    def init(self: Recorder, *args, **kwargs) -> None:
        real_init(self, *args, **kwargs)
        recorders.append(self)

    def run_trial(*args, **kwargs):
        calls.append(None)
        if len(calls) == 30:
            # this run's writer (an earlier test's may still be finishing its file)
            os.kill(recorders[0]._writer.pid, signal.SIGKILL)
            recorders[0]._writer.wait(timeout=30)  # the run goes on only once the writer is gone
            raise KeyboardInterrupt
        return real_run_trial(*args, **kwargs)

    monkeypatch.setattr(Recorder, "__init__", init)
    monkeypatch.setattr(icarl.train, "run_trial", run_trial)
    with pytest.raises(KeyboardInterrupt):
        train(TrainArgs(trials=100, out=tmp_path / "run", record=tmp_path / "run.rrd", progress=False))
    assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["trials_done"] == 29
    assert "recording " in capsys.readouterr().err


def test_ctrl_c_between_trials_keeps_the_trial_just_booked(tmp_path: Path, monkeypatch) -> None:
    """Ctrl-C while trial 30 is handed to the recorder (after it was booked):
    the checkpoint holds all 30 trials, and resuming gives the uninterrupted run."""
    real_end_trial = Recorder.end_trial

    def end_trial(self: Recorder, result: TrialResult) -> None:
        real_end_trial(self, result)
        if self.trial == 30:
            raise KeyboardInterrupt

    monkeypatch.setattr(Recorder, "end_trial", end_trial)
    interrupted_then_resumed(tmp_path, monkeypatch, dict(trials=60, record=tmp_path / "run.rrd"), trials_done=30)


def test_a_writer_that_fails_at_the_end_keeps_every_trial(tmp_path: Path, monkeypatch) -> None:
    """The writer dies while the run waits for it after the last trial: the
    run stops with the recording's error and a checkpoint of all its trials."""
    real_close = Recorder.close

    def close(self: Recorder, wait: bool = True) -> None:
        if not self._closed:
            os.kill(self._writer.pid, signal.SIGKILL)
            self._writer.wait()
        real_close(self, wait)

    monkeypatch.setattr(Recorder, "close", close)
    with pytest.raises(UserError, match="writer exited with status -9"):
        train(TrainArgs(trials=20, out=tmp_path / "run", record=tmp_path / "run.rrd", progress=False))
    assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["trials_done"] == 20
    assert not (tmp_path / "run" / "summary.json").exists()


def _resume_default_run(rrd: Path, resume: Resume, trials: int = 10) -> None:
    """Open and close a writer of the recording of the default run of
    ``trials`` trials at ``rrd`` that resumes as ``resume`` says, with
    nothing logged."""
    config = Task.for_case(1).config
    Writer(WriterSetup(
        path=str(rrd), application_id=APPLICATION_ID, recording_id=train_recording_id(trials=trials),
        labels=("rig",), geometry=BodyGeometry(), goal_radius=config.goal_radius,
        control_period=config.control_period, start_distance=config.start_distance, learner=None,
        response_pixels=RESPONSE_PIXELS, resume=resume)).close()


def test_a_resume_names_the_trials_the_earlier_recording_lacks(tmp_path: Path, capsys) -> None:
    """An earlier recording with fewer trials than the checkpoint (its writer
    stopped first): the carried-over recording says which it lacks."""
    rrd = tmp_path / "run.rrd"
    train(TrainArgs(trials=10, out=tmp_path / "run", record=rrd, progress=False))
    previous = Resume.aside(rrd)
    rrd.replace(previous)
    capsys.readouterr()
    _resume_default_run(rrd, Resume(str(previous), (2,) * 15, (1,) * 15))
    assert "lacks 5 of the 15 trials resumed (trials 10-14)" in capsys.readouterr().err
    assert [row["trial"] for row in read_entity(rrd, "/scalars/success")] == list(range(10))
    assert not previous.exists()


def _read_closed(rrd: Path, entity: str) -> list[dict]:
    """``read_entity`` once the writer, which an interrupted run does not
    wait for, has finished the file."""
    deadline = time.monotonic() + 60
    while True:
        try:
            return read_entity(rrd, entity)
        except Exception:
            assert time.monotonic() < deadline
            time.sleep(0.2)


def test_ctrl_c_during_the_bookkeeping_waits_for_it_to_finish(tmp_path: Path, monkeypatch) -> None:
    """A real SIGINT just as trial 30 is handed to the recorder takes effect
    once the trial is booked, recorded and checkpointed: no trial is lost
    or left out of the recording."""
    real_end_trial = Recorder.end_trial

    def end_trial(self: Recorder, result: TrialResult) -> None:
        if self.trial == 29:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C
        real_end_trial(self, result)

    monkeypatch.setattr(Recorder, "end_trial", end_trial)
    rrd = tmp_path / "run.rrd"
    with pytest.raises(KeyboardInterrupt):
        train(TrainArgs(trials=60, out=tmp_path / "run", record=rrd, progress=False))
    assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["trials_done"] == 30
    assert [row["trial"] for row in _read_closed(rrd, "/scalars/success")] == list(range(30))


def test_ctrl_c_just_after_the_learner_learned_undoes_the_trial(tmp_path: Path, monkeypatch) -> None:
    """SIGINT right after the learner's update of trial 20, before the trial
    is booked: the checkpoint holds the learner from before that trial, so
    the resumed run is the uninterrupted one (it is not learned twice)."""
    real_end_trial = Learner.end_trial

    def end_trial(self: Learner, success: bool) -> None:
        real_end_trial(self, success)
        if self.trial == 20:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(Learner, "end_trial", end_trial)
    interrupted_then_resumed(tmp_path, monkeypatch, dict(trials=40), trials_done=19)


def test_a_run_waits_for_an_earlier_writer_still_finishing_its_file(tmp_path: Path, capsys, monkeypatch) -> None:
    """After Ctrl-C a run stops before its writer has finished the file, and
    the writer holds a lock on it while it lives: a new run on that path
    waits for the lock (here held by the test), and gives up after a while."""
    import fcntl

    import icarl.recording

    rrd = tmp_path / "run.rrd"
    base = ["train", "--trials", "3", "--no-progress", "--record", str(rrd)]
    assert main(base + ["--out", str(tmp_path / "first")]) == 0
    with open(rrd, "rb") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", *base, "--out", str(tmp_path / "second")],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        said = ""
        deadline = time.monotonic() + 120  # (a run that waits without saying so fails here, not hangs)
        while "waiting for an earlier run's writer to finish" not in said:
            assert time.monotonic() < deadline, said
            if select.select([proc.stderr], [], [], 1.0)[0]:
                chunk = os.read(proc.stderr.fileno(), 4096).decode()
                assert chunk, said  # it said so before it ended
                said += chunk
        assert proc.poll() is None  # and it waits
        monkeypatch.setattr(icarl.recording, "WRITER_WAIT_S", 0.3)
        capsys.readouterr()
        assert main(base + ["--out", str(tmp_path / "third")]) == 2
        assert "is still being written by an earlier run's writer" in capsys.readouterr().err
        assert proc.poll() is None  # still waiting
    _, err = proc.communicate(timeout=120)  # released: it goes on
    assert proc.returncode == 0, said + err


def test_sim_time_is_rounded_to_the_nanosecond() -> None:
    """As ``rr.set_time`` rounds; float seconds in a TimeColumn would be cut
    short by a nanosecond on about a fifth of the steps at 0.03 s."""
    steps = np.arange(2000)
    column = sim_time_column(steps, 0.03)
    assert column.times.cast(pa.int64()).to_pylist() == [round(k * 0.03 * 1e9) for k in range(2000)]


def test_an_earlier_recording_damaged_inside_is_carried_up_to_the_damage(tmp_path: Path, capsys) -> None:
    """A complete file with bytes overwritten inside passes the index check
    and fails part-way through the copy: the warning says which trials the
    new recording holds, and it holds just those and the resumed ones."""
    rrd = tmp_path / "run.rrd"
    train(TrainArgs(trials=10, out=tmp_path / "run", record=rrd, progress=False))
    previous = Resume.aside(rrd)
    data = bytearray(rrd.read_bytes())
    middle = len(data) * 3 // 4
    data[middle:middle + 64] = b"\xff" * 64
    previous.write_bytes(bytes(data))
    rrd.unlink()
    capsys.readouterr()
    _resume_default_run(rrd, Resume(str(previous), (2,) * 10, (1,) * 10))
    err = capsys.readouterr().err
    assert "cannot carry all of the earlier recording over" in err and "every trial from 10" in err
    held = sorted({row["trial"] for row in read_entity(rrd, "/scalars/success")})
    assert 0 < len(held) < 10 and f"holds trials 0-{held[-1]} of the earlier one" in err
    assert held == list(range(held[-1] + 1))
    assert (tmp_path / "run.rrd.unreadable").read_bytes() == bytes(data)


def test_a_run_waits_for_a_writer_too_many_checkpoints_behind(tmp_path: Path, monkeypatch) -> None:
    """A writer slow to answer (its replies are read only when the run waits
    for one): the run goes on past checkpoints the writer has not answered,
    up to CHECKPOINTS_AHEAD of them, then waits for the oldest, so the saved
    checkpoint is never more than 250 trials behind the trials run."""
    import icarl.checkpoint
    import icarl.train

    real_run_trial, calls = icarl.train.run_trial, []
    real_save, saves = icarl.checkpoint.save, []

    def run_trial(*args, **kwargs):
        calls.append(None)
        return real_run_trial(*args, **kwargs)

    def save(out, identity, learner, progress):
        saves.append((len(calls), len(progress.outcomes)))
        real_save(out, identity, learner, progress)

    monkeypatch.setattr(Recorder, "synced", lambda self: self._answered)  # answers pile up unread
    monkeypatch.setattr(icarl.train, "run_trial", run_trial)
    monkeypatch.setattr(icarl.checkpoint, "save", save)
    summary = train(TrainArgs(trials=500, out=tmp_path / "run", record=tmp_path / "run.rrd", record_every=25,
                              progress=False))
    assert len(summary["outcomes"]) == 500
    assert (icarl.train.CHECKPOINTS_AHEAD, icarl.train.CHECKPOINT_EVERY) == (4, 50)
    # the checkpoint of trial 50 is saved when the one of trial 250 is due, and so
    # on; the last ones only with the finished run, which waits for the writer
    assert saves == [(250, 50), (300, 100), (350, 150), (400, 200), (450, 250), (500, 500)]


def test_a_rig_without_ground_truth_records_its_readings_and_aborts_are_no_failures(tmp_path: Path) -> None:
    """A serial robot's recording (world=False) holds every step's readings,
    with NaN for the truth it cannot report; an aborted trial's success is
    NaN, the rate is over completed trials (as the run's own), and its input
    trajectory leaves out the reading the robot never sent."""
    from icarl.metrics import ultimate_success_rate
    from icarl.robot import Observation

    config = Config.load(None, "indexed")
    task, learner, _ = setup("indexed", 4, 1, config, 0)
    rrd = tmp_path / "serial.rrd"
    rng = np.random.default_rng(0)
    outcomes = [Outcome.SUCCESS, Outcome.ABORTED, Outcome.FAILURE, Outcome.ABORTED, Outcome.SUCCESS]
    sent = []
    with Recorder(rrd, task, learner=learner, recording_id="serial-test", world=False) as recorder:
        for outcome in outcomes:
            hook = recorder.trial_hook(None)
            readings = rng.uniform(-0.5, 0.5, (int(rng.integers(3, 7)), 2))
            steps = len(readings) - 1
            if outcome is Outcome.ABORTED:
                readings[-1] = np.nan  # the reply that never came
            for k, (h, g) in enumerate(readings):
                hook(Observation(h, g, k, outcome if k == steps else Outcome.RUNNING))
            sent.append(readings)
            recorder.end_trial(TrialResult(outcome, steps))
    rows = read_entity(rrd, "/angles/rig/hitch")
    assert len(rows) == sum(len(r) for r in sent)
    values = np.array([row["Scalars:scalars"] for row in rows])
    np.testing.assert_array_equal(values[:, 0], np.degrees(np.concatenate(sent)[:, 0]))
    assert np.all(np.isnan(values[:, 1]))
    success = scalar_series(rrd, "success")
    assert [math.isnan(s) for s in success] == [o is Outcome.ABORTED for o in outcomes]
    assert [s for s in success if not math.isnan(s)] == [1.0, 0.0, 1.0]
    completed = [int(o is Outcome.SUCCESS) for o in outcomes if o is not Outcome.ABORTED]
    counts = np.cumsum([o is not Outcome.ABORTED for o in outcomes])
    assert scalar_series(rrd, "success_rate") == [ultimate_success_rate(np.array(completed[:n])) for n in counts]
    trajectories = read_entity(rrd, "/input/trajectory")
    assert len(trajectories) == len(outcomes)
    for row, readings in zip(trajectories, sent):
        points = np.concatenate([np.asarray(s, dtype=float) for s in row["LineStrips2D:strips"]])
        assert np.all(np.isfinite(points)) and len(points) >= np.isfinite(readings).all(axis=1).sum()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_the_writer_outlives_a_terminate_or_hangup_sent_to_the_process_group(tmp_path: Path, signum) -> None:
    """`timeout`, a batch scheduler or a closed terminal signals the whole
    group: the writer leaves it to the run and goes on writing."""
    config = Config.load(None, "indexed")
    task, learner, rng = setup("indexed", 4, 1, config, 0)
    rig = KinematicRig(task, config.kinematic)
    rrd = tmp_path / "run.rrd"
    with Recorder(rrd, task, learner=learner, recording_id="signal-test") as recorder:
        for k in range(6):
            result = run_trial(rig, learner, task, task.sample_initial(rng), on_step=recorder.trial_hook(rig))
            recorder.end_trial(result)
            if k == 1:
                recorder.sync()  # the writer is at work, its handlers set
                os.kill(recorder._writer.pid, signum)
        recorder.sync()
        assert recorder._writer.poll() is None
    assert [row["trial"] for row in read_entity(rrd, "/scalars/success")] == list(range(6))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_the_writer_outlives_a_stop_that_comes_as_it_starts(tmp_path: Path, signum) -> None:
    """Ctrl-C or a terminate sent to the process group in the writer's first
    tenth of a second, while its interpreter starts: that killed it, and the
    recording lost those trials for good."""
    config = Config.load(None, "indexed")
    task, learner, rng = setup("indexed", 4, 1, config, 0)
    rig = KinematicRig(task, config.kinematic)
    rrd = tmp_path / "run.rrd"
    with Recorder(rrd, task, learner=learner, recording_id="start-signal-test") as recorder:
        os.kill(recorder._writer.pid, signum)  # before its interpreter has imported anything
        for _ in range(3):
            recorder.end_trial(run_trial(rig, learner, task, task.sample_initial(rng),
                                         on_step=recorder.trial_hook(rig)))
        recorder.sync()
        assert recorder._writer.poll() is None
    assert [row["trial"] for row in read_entity(rrd, "/scalars/success")] == [0, 1, 2]


def test_a_recording_that_cannot_be_moved_aside_is_a_one_line_error(tmp_path: Path, monkeypatch) -> None:
    """A folder that takes no renames (chattr +i): resuming, and replacing an
    unreadable file, each say so naming --record instead of a raw errno."""
    import errno

    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"not a recording")

    def refuse(self: Path, target: Path) -> None:
        raise PermissionError(errno.EPERM, "Operation not permitted", str(self), str(target))

    monkeypatch.setattr(Path, "replace", refuse)
    with pytest.raises(UserError, match=r"--record .*run.rrd: cannot set the earlier recording aside as "
                                        r"run.rrd.before-resume to resume it: Operation not permitted"):
        Resume.set_aside(rrd, [Outcome.SUCCESS], [5])
    with pytest.raises(UserError, match=r"cannot be read back as a recording, and cannot be kept aside as "
                                        r"run.rrd.unreadable: Operation not permitted"):
        check_record_path(rrd, "some-run", keep_unreadable=True)
    assert rrd.read_bytes() == b"not a recording"


def test_readings_and_truth_are_logged_apart_on_a_noisy_rig(tmp_path: Path) -> None:
    """On the MuJoCo rig with sensor noise the reading column is what the
    learner saw and the truth column the rig's pose, and they differ."""
    from icarl.rigs import make_rig

    config = Config.load(None, "indexed")
    assert config.mujoco.noise.enabled
    task, learner, rng = setup("indexed", 4, 1, config, 0)
    rrd = tmp_path / "noisy.rrd"
    seen, truth = [], []
    with make_rig("mujoco", task, config) as rig, \
            Recorder(rrd, task, learner=learner, recording_id="noisy-test") as recorder:
        for _ in range(2):
            hook = recorder.trial_hook(rig)

            def on_step(obs, hook=hook):
                hook(obs)
                seen.append((obs.hitch_angle, obs.goal_angle))
                pose = rig.pose()
                truth.append((pose.hitch_angle, pose.goal_angle))

            recorder.end_trial(run_trial(rig, learner, task, task.sample_initial(rng), on_step=on_step))
    for i, name in enumerate(("hitch", "goal")):
        values = np.array([row["Scalars:scalars"] for row in read_entity(rrd, f"/angles/rig/{name}")])
        np.testing.assert_array_equal(values[:, 0], np.degrees(np.array(seen)[:, i]))
        np.testing.assert_array_equal(values[:, 1], np.degrees(np.array(truth)[:, i]))
        assert np.abs(values[:, 0] - values[:, 1]).max() > 0.1  # noise of 0.5 and 1 deg


def test_a_recording_by_an_earlier_version_is_kept_aside_not_refused(tmp_path: Path, capsys) -> None:
    """A file whose id is the one this run had before ids carried the run
    identity's digest: it cannot be told from another run's, so it is
    neither refused (it is most likely this run's) nor carried over, but
    kept; the run records afresh."""
    rrd, out = tmp_path / "run.rrd", tmp_path / "run"
    earlier = "train-indexed-size8-case1-seed0-kinematic"
    config = Task.for_case(1).config
    Writer(WriterSetup(path=str(rrd), application_id=APPLICATION_ID, recording_id=earlier, labels=("rig",),
                       geometry=BodyGeometry(), goal_radius=config.goal_radius,
                       control_period=config.control_period, start_distance=config.start_distance, learner=None,
                       response_pixels=RESPONSE_PIXELS, resume=None)).close()
    before = rrd.read_bytes()
    # a run refused (its --out holds a sweep's output) leaves the file where it was
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "sweep.json").write_text("{}")
    assert main(["train", "--trials", "3", "--no-progress", "--out", str(tmp_path / "sweep"), "--record",
                 str(rrd)]) == 2
    assert rrd.read_bytes() == before and not (tmp_path / "run.rrd.earlier-version").exists()
    capsys.readouterr()
    assert main(["train", "--trials", "3", "--no-progress", "--out", str(out), "--record", str(rrd)]) == 0
    assert "holds a recording by an earlier version of icarl" in capsys.readouterr().err
    assert (tmp_path / "run.rrd.earlier-version").read_bytes() == before
    assert recording_ids(rrd) == [train_recording_id(trials=3)]


def test_a_file_kept_aside_never_replaces_one_kept_before(tmp_path: Path, capsys) -> None:
    rrd = tmp_path / "p.rrd"
    for k, text in enumerate((b"precious1", b"precious2")):
        rrd.write_bytes(text)
        assert main(["train", "--trials", "3", "--no-progress", "--out", str(tmp_path / f"run{k}"),
                     "--seed", str(k), "--record", str(rrd)]) == 0
    assert (tmp_path / "p.rrd.unreadable").read_bytes() == b"precious1"
    assert (tmp_path / "p.rrd.unreadable.1").read_bytes() == b"precious2"
    assert "kept as " + str(tmp_path / "p.rrd.unreadable.1") in capsys.readouterr().err


def _views(container):
    """The views of a blueprint container, depth first."""
    contents = getattr(container, "contents", None)
    if getattr(container, "origin", None) is not None:
        yield container
    if isinstance(contents, (list, tuple)):
        for item in contents:
            if not isinstance(item, str):
                yield from _views(item)


@pytest.mark.parametrize("system", ["indexed", "direct"])
def test_every_view_of_the_stored_layout_shows_entities_the_recording_has(tmp_path: Path, system: str) -> None:
    """A renamed entity would leave a view of the default blueprint empty,
    with no error anywhere: each view's origin and contents must name
    entities of a real recording."""
    from icarl.recording import entity_paths
    from icarl.recording_writer import blueprint

    rrd = tmp_path / "run.rrd"
    assert main(["train", "--system", system, "--trials", "3", "--no-progress", "--out", str(tmp_path / "run"),
                 "--record", str(rrd)]) == 0
    paths = entity_paths(rrd)
    checked = 0
    for view in _views(blueprint(("rig",), learner=True).root_container):
        expressions = view.contents if isinstance(view.contents, (list, tuple)) else [view.contents]
        for expression in expressions:
            target = expression.removeprefix("+ ").replace("$origin", view.origin.rstrip("/"))
            if target.endswith("/**"):
                prefix = target.removesuffix("/**")
                assert any(p == prefix or p.startswith(prefix + "/") for p in paths), (view.name, expression)
            else:
                assert target in paths, (view.name, expression)
            checked += 1
    assert checked >= 8


def test_a_file_of_another_name_that_is_not_a_recording_is_refused_not_set_aside(tmp_path: Path, capsys) -> None:
    config = tmp_path / "config.toml"
    config.write_text("[learner]\n")
    assert main(["train", "--trials", "3", "--no-progress", "--out", str(tmp_path / "run"),
                 "--record", str(config)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a file that is not a recording: give an .rrd file name" in err
    assert config.read_text() == "[learner]\n" and not list(tmp_path.glob("config.toml.*"))


def test_a_recording_of_another_name_cut_short_is_still_set_aside(tmp_path: Path, capsys) -> None:
    # as a kill leaves it: the start of a recording, cut inside a message
    rrd, out = tmp_path / "demo.rec", tmp_path / "run"
    assert main(["train", "--trials", "3", "--no-progress", "--out", str(out), "--record", str(rrd)]) == 0
    data = rrd.read_bytes()
    cut = 100
    rrd.write_bytes(data[:-cut])
    while recording_ids(rrd) is not None:  # unless the cut fell on a message boundary
        cut += 1
        rrd.write_bytes(data[:-cut])
    assert main(["train", "--trials", "3", "--no-progress", "--out", str(tmp_path / "again"),
                 "--record", str(rrd)]) == 0
    assert "kept as" in capsys.readouterr().err
    assert (tmp_path / "demo.rec.unreadable").read_bytes() == data[:-cut]
