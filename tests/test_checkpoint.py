"""Resumable icarl train on the kinematic rig: a checkpoint resumes to the
outcomes of an uninterrupted run; a foreign or damaged one is refused."""

import json

import numpy as np
import pytest

from icarl import checkpoint
from icarl.config import Config
from icarl.errors import UserError
from icarl.run import setup
from icarl.train import TrainArgs, run_identity, train
from icarl.trial import run_trial
from sim.kinematic import KinematicRig


def args(tmp_path, name, **kw):
    return TrainArgs(system="indexed", size=6, case=1, trials=12, seed=5, progress=False, out=tmp_path / name, **kw)


def partial_run(a, done):
    """What train() leaves behind when stopped after ``done`` trials."""
    config = Config.defaults(a.system)
    task, learner, rng = setup(a.system, a.size, a.case, config, a.seed)
    rig = KinematicRig(task, config.kinematic)
    progress = checkpoint.Progress()
    for _ in range(done):
        r = run_trial(rig, learner, task, task.sample_initial(rng))
        progress.outcomes.append(r.outcome)
        progress.lengths.append(r.steps)
    # a trial under way when the run stopped: dropped without an update
    rng_state = rng.bit_generator.state
    obs = rig.reset(task.sample_initial(rng))
    learner.act(obs.hitch_angle, obs.goal_angle)
    learner.abort_trial()
    progress.rng_state = rng_state
    a.run_dir().mkdir(parents=True)
    checkpoint.save(a.run_dir(), run_identity(a, config), learner, progress)


def test_resume_gives_the_uninterrupted_run(tmp_path):
    want = train(args(tmp_path, "whole"))
    a = args(tmp_path, "resumed")
    partial_run(a, 7)
    got = train(a)
    assert got["outcomes"] == want["outcomes"] and got["lengths"] == want["lengths"]
    assert got["resumes"] == 1 and "resumes" not in want
    a_npz, b_npz = np.load(a.run_dir() / "learner.npz"), np.load(tmp_path / "whole" / "learner.npz")
    assert all(np.array_equal(a_npz[k], b_npz[k]) for k in ("w_hitch", "w_goal", "v"))
    assert not (a.run_dir() / checkpoint.PROGRESS).exists()
    assert not any(a.run_dir().glob("checkpoint-learner-*.npz"))


def test_checkpoint_of_another_run_is_refused(tmp_path):
    a = args(tmp_path, "run")
    partial_run(a, 3)
    other = args(tmp_path, "run")
    other.seed = 6
    with pytest.raises(UserError, match="belongs to another run .*differs in seed"):
        train(other)


def test_damaged_checkpoint_is_refused(tmp_path):
    a = args(tmp_path, "run")
    partial_run(a, 3)
    data = json.loads((a.run_dir() / checkpoint.PROGRESS).read_text())
    (a.run_dir() / data["learner_file"]).write_bytes(b"not a learner")
    with pytest.raises(UserError, match="does not match its learner file"):
        train(a)
    (a.run_dir() / checkpoint.PROGRESS).write_text("{")
    with pytest.raises(UserError, match="damaged checkpoint"):
        train(a)
