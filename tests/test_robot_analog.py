"""``icarl robot-analog``: block statistics and a short resumable run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from icarl.cli import main
from icarl.robot_analog import AnalogArgs, block_stats, draw, robot_analog
from cli_helpers import ctrl_c_in_trial, one_line_error


def test_block_stats_is_the_two_sample_t_test():
    rng = np.random.default_rng(0)
    base = (rng.random((7, 30)) < 0.3).astype(float)
    idx = (rng.random((7, 30)) < 0.8).astype(float)
    out = block_stats({"baseline": base, "indexed": idx}, block=10, alpha=0.05)
    assert len(out["blocks"]) == 3
    for j, row in enumerate(out["blocks"]):
        a, b = base[:, 10 * j:10 * j + 10].mean(axis=1), idx[:, 10 * j:10 * j + 10].mean(axis=1)
        pooled = ((len(a) - 1) * a.var(ddof=1) + (len(b) - 1) * b.var(ddof=1)) / (len(a) + len(b) - 2)
        t = (a.mean() - b.mean()) / np.sqrt(pooled * (1 / len(a) + 1 / len(b)))
        assert row["t"] == pytest.approx(t)
        assert row["baseline_mean"] == pytest.approx(a.mean()) and row["significant"] == (row["p"] < 0.05)
    assert all(row["significant"] for row in out["blocks"])  # 0.3 vs 0.8 over 7 runs
    same = block_stats({"baseline": np.ones((3, 10)), "indexed": np.ones((3, 10))}, 10, 0.05)
    assert same["blocks"][0]["p"] == 1.0 and not same["blocks"][0]["significant"]
    apart = block_stats({"baseline": np.zeros((3, 10)), "indexed": np.ones((3, 10))}, 10, 0.05)["blocks"][0]
    assert apart["t"] is None and apart["p"] == 0.0 and apart["significant"]  # JSON holds no infinity


def test_the_p_value_is_students_two_tailed_with_pooled_variance():
    """p is two-tailed with n1 + n2 - 2 degrees of freedom (Student's): with
    unequal spreads Welch's p differs, and a one-tailed p is half or 1 - half."""
    from scipy import stats

    base = np.zeros((7, 10))
    base[:, :2] = 1.0
    base[0, :] = 1.0  # one run far off: the baseline's spread is much the larger
    idx = np.ones((7, 10))
    idx[:, 0] = [0, 0, 1, 1, 0, 1, 0]
    row = block_stats({"baseline": base, "indexed": idx}, 10, 0.05)["blocks"][0]
    a, b = base.mean(axis=1), idx.mean(axis=1)
    assert row["p"] == pytest.approx(2 * stats.t.sf(abs(row["t"]), df=len(a) + len(b) - 2))
    assert row["p"] != pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue, rel=1e-3)


def test_aborted_trials_are_missing_not_failures():
    """An aborted trial is left out of its run's block rate; a run with no
    completed trial in a block is left out of the block; with fewer than two
    runs left there is no test; and the block counts what was lost."""
    base = np.zeros((3, 20))
    base[:, :10] = [[1] * 5 + [np.nan] * 5, [1] * 10, [0] * 5 + [1] * 5]  # rates 1, 1, 0.5
    base[1:, 10:] = np.nan  # block 2: only run 0 completed anything
    idx = np.ones((3, 20))
    out = block_stats({"baseline": base, "indexed": idx}, 10, 0.05)["blocks"]
    assert out[0]["baseline_mean"] == pytest.approx(2.5 / 3)
    assert out[0]["aborted"] == {"baseline": 5, "indexed": 0}
    assert out[1]["baseline_mean"] == 0.0 and out[1]["aborted"] == {"baseline": 20, "indexed": 0}
    assert out[1]["t"] is None and out[1]["p"] is None and not out[1]["significant"]


def test_every_earlier_run_is_checked_before_any_is_trained(kinematic_out, tmp_path, capsys):
    out = Path(shutil.copytree(kinematic_out, tmp_path / "out"))
    shutil.rmtree(out / "baseline")
    (out / "indexed" / "run-1" / "summary.json").write_text("{")
    err = one_line_error(capsys, [*KINEMATIC, "--out", str(out)])
    assert "indexed/run-1/summary.json is not a run summary" in err
    assert not (out / "baseline").exists() or not any((out / "baseline").rglob("summary.json"))


def test_an_unfinished_run_of_another_experiment_is_found_before_any_training(kinematic_out, tmp_path, capsys,
                                                                             monkeypatch):
    """A checkpoint left in --out by another experiment (other trials) is
    reported before the runs ahead of it in the order are trained."""
    from icarl.train import TrainArgs, train

    out = Path(shutil.copytree(kinematic_out, tmp_path / "out"))
    shutil.rmtree(out / "baseline")
    run = out / "indexed" / "run-1"
    shutil.rmtree(run)
    ctrl_c_in_trial(monkeypatch, 60)
    with pytest.raises(KeyboardInterrupt):  # stopped after its checkpoint of 50 trials
        train(TrainArgs(system="indexed", trials=100, seed=1, rig="kinematic", out=run, progress=False))
    monkeypatch.undo()
    assert (run / "checkpoint.json").exists()
    err = one_line_error(capsys, [*KINEMATIC, "--out", str(out)])
    assert "checkpoint.json belongs to another run (differs in trials)" in err
    assert not (out / "baseline").exists() or not any((out / "baseline").rglob("summary.json"))


def test_nearly_constant_blocks_give_scipys_t_without_its_warning(recwarn):
    base = np.zeros((3, 10))
    base[:, :1] = 1.0  # every run's block mean is 0.1: constant, but not exactly representable
    idx = np.ones((3, 10))
    idx[0, 0] = 0.0
    row = block_stats({"baseline": base, "indexed": idx}, 10, 0.05)["blocks"][0]
    assert row["significant"] and row["t"] < 0
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_the_figure_names_the_size_that_ran():
    """Its legend said size 8 whatever --size was."""
    report = {"size": 4, "block": 10, "runs": 2, "rig": "kinematic",
              **block_stats({"baseline": np.zeros((2, 20)), "indexed": np.ones((2, 20))}, 10, 0.05)}
    fig = draw(report)
    labels = [text.get_text() for text in fig.axes[0].get_legend().get_texts()]
    assert labels == ["baseline, size 4", "indexed ICARL, size 4"]


def test_short_experiment_runs_and_resumes(tmp_path, capsys):
    args = AnalogArgs(out=tmp_path, runs=2, trials=10, progress=False)
    first = robot_analog(args)
    assert set(first["successes"]) == {"baseline", "indexed"}
    assert np.array(first["successes"]["indexed"]).shape == (2, 10)
    summary = tmp_path / "indexed" / "run-1" / "summary.json"
    assert json.loads(summary.read_text())["rig"] == "mujoco"
    assert first["sensor_noise"] is True  # the default config's; the report says so, not only each run's config
    stamp = summary.stat().st_mtime_ns
    assert robot_analog(args)["successes"] == first["successes"]  # reused, not rerun
    assert summary.stat().st_mtime_ns == stamp
    assert (tmp_path / "robot_analog.png").stat().st_size > 5_000
    capsys.readouterr()
    err = one_line_error(capsys, ["robot-analog", "--out", str(tmp_path), "--runs", "2", "--trials", "20",
                                  "--no-progress"])
    assert f"{tmp_path / 'baseline' / 'run-0'} holds a finished run of another experiment (trials differs)" in err
    assert err.endswith(f" (3 more of the runs in {tmp_path} cannot be used either)\n")  # all found at once
    other = tmp_path / "other.toml"
    other.write_text("[mujoco.noise]\nenabled = false\n")
    err = one_line_error(capsys, ["robot-analog", "--out", str(tmp_path), "--runs", "2", "--trials", "10",
                                  "--no-progress", "--config", str(other)])
    assert ("holds a finished run of another experiment (config differs; in its config mujoco.noise.enabled "
            "is true, not false)") in err
    err = one_line_error(capsys, ["robot-analog", "--out", str(tmp_path / "x"), "--runs", "1"])
    assert err == "icarl robot-analog: error: --runs must be at least 2 for a t test, got 1\n"


def test_a_run_made_with_another_model_file_is_not_reused(tmp_path, capsys):
    from sim.truck_physics import packaged_model

    model = tmp_path / "model.xml"
    model.write_text(packaged_model().read_text())
    config = tmp_path / "model.toml"
    config.write_text(f'[mujoco]\nmodel = "{model}"\n')
    argv = ["robot-analog", "--out", str(tmp_path / "out"), "--runs", "2", "--trials", "10", "--no-progress",
            "--config", str(config)]
    assert main(argv) == 0
    assert main(argv) == 0  # same file: reused
    # the same path, edited: its runs are not mixed with new ones
    model.write_text(model.read_text().replace('<mujoco model="truck_trailer">', '<mujoco model="edited">'))
    capsys.readouterr()
    assert main(argv) == 2
    assert "(model file differs)" in capsys.readouterr().err
    # the file gone: said as such, not as a different experiment
    model.unlink()
    assert main(argv) == 2
    assert f"MuJoCo model not found: {model}" in capsys.readouterr().err


KINEMATIC = ["robot-analog", "--rig", "kinematic", "--runs", "2", "--trials", "10", "--no-progress"]


@pytest.fixture(scope="module")
def kinematic_out(tmp_path_factory):
    """A finished two-run experiment on the kinematic rig, copied by each test that edits it."""
    out = tmp_path_factory.mktemp("analog") / "out"
    assert main([*KINEMATIC, "--out", str(out)]) == 0
    return out



def test_the_report_says_whether_the_learner_read_noise(kinematic_out):
    assert json.loads((kinematic_out / "robot_analog.json").read_text())["sensor_noise"] is False


@pytest.mark.parametrize("edit,problem", [
    (lambda s: "[1, 2]", "is not a run summary (not a JSON object but list): delete it, or give another --out"),
    (lambda s: "null", "is not a run summary (not a JSON object but NoneType)"),
    (lambda s: "{", "is not a run summary (not readable JSON (Expecting property name"),
    (lambda s: json.dumps({**s, "outcomes": s["outcomes"][:7]}),
     "is not a run summary (outcomes has 7 entries, not 10): delete it, or give another --out"),
    (lambda s: json.dumps({**s, "outcomes": "1111111111"}),
     "is not a run summary (outcomes is \"1111111111\", not a list)"),
    (lambda s: json.dumps({**s, "outcomes": ["success"] * 9 + ["running"]}),
     "is not a run summary (outcomes holds values other than success, failure, aborted)"),
    (lambda s: json.dumps({**s, "outcomes": [1] * 10}),
     "is not a run summary (outcomes holds values other than success, failure, aborted)"),
])
def test_an_unreadable_earlier_summary_is_a_one_line_error(kinematic_out, tmp_path, capsys, edit, problem):
    out = Path(shutil.copytree(kinematic_out, tmp_path / "out"))
    path = out / "indexed" / "run-1" / "summary.json"
    text = edit(json.loads(path.read_text()))
    path.write_text(text)
    err = one_line_error(capsys, [*KINEMATIC, "--out", str(out)])
    assert f"{path} {problem}" in err
    assert path.read_text() == text  # reported, not run again over it


@pytest.mark.parametrize("flags,message", [
    (["--size", "1"], "--size must be in 2..100, got 1"),
    (["--seed", "-1"], "--seed must be non-negative, got -1"),
    (["--rig", "kinematik"], "unknown rig 'kinematik'"),
])
def test_bad_flags_are_reported_before_the_runs_in_out(kinematic_out, capsys, flags, message):
    err = one_line_error(capsys, [*KINEMATIC, "--out", str(kinematic_out), *flags])
    assert message in err and "another experiment" not in err


def test_a_different_experiment_names_what_differs_in_good_grammar(kinematic_out, capsys):
    err = one_line_error(capsys, [*KINEMATIC[:-3], "--trials", "20", "--no-progress", "--out", str(kinematic_out)])
    assert "holds a finished run of another experiment (trials differs): give another --out" in err
    err = one_line_error(capsys, [*KINEMATIC, "--size", "3", "--seed", "1", "--out", str(kinematic_out)])
    assert "holds a finished run of another experiment (size, seed differ): give another --out" in err


def test_a_robot_analog_removes_the_temporary_files_of_one_killed_mid_write(kinematic_out, tmp_path):
    from cli_helpers import killed_mid_write

    out = Path(shutil.copytree(kinematic_out, tmp_path / "out"))
    for name in ("robot_analog.json", "robot_analog.png", "notes.txt"):
        killed_mid_write(out / name)
    assert main([*KINEMATIC, "--out", str(out)]) == 0  # the runs reused, the report written again
    left = [p.name for p in out.glob("*.tmp")]
    assert len(left) == 1 and left[0].startswith(".notes.txt."), left
