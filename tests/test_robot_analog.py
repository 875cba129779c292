"""``icarl robot-analog``: block statistics and a short resumable run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from icarl.cli import main
from icarl.robot_analog import AnalogArgs, block_stats, robot_analog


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


def test_short_experiment_runs_and_resumes(tmp_path):
    args = AnalogArgs(out=tmp_path, runs=2, trials=10, progress=False)
    first = robot_analog(args)
    assert set(first["successes"]) == {"baseline", "indexed"}
    assert np.array(first["successes"]["indexed"]).shape == (2, 10)
    summary = tmp_path / "indexed" / "run-1" / "summary.json"
    assert json.loads(summary.read_text())["rig"] == "mujoco"
    stamp = summary.stat().st_mtime_ns
    assert robot_analog(args)["successes"] == first["successes"]  # reused, not rerun
    assert summary.stat().st_mtime_ns == stamp
    assert (tmp_path / "robot_analog.png").stat().st_size > 5_000
    assert main(["robot-analog", "--out", str(tmp_path), "--runs", "2", "--trials", "20", "--no-progress"]) == 2
    other = tmp_path / "other.toml"
    other.write_text("[mujoco.noise]\nenabled = false\n")
    assert main(["robot-analog", "--out", str(tmp_path), "--runs", "2", "--trials", "10", "--no-progress",
                 "--config", str(other)]) == 2
    assert main(["robot-analog", "--out", str(tmp_path / "x"), "--runs", "1"]) == 2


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
    assert "(model file differ)" in capsys.readouterr().err
