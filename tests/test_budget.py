"""icarl budget: bytes from the real learner arrays match spec section 3."""

import json

import numpy as np
import pytest

from hardware.budget import NUMBERS, budget, embedded_config
from icarl.cli import main
from icarl.config import Config, Schedule

D = 2  # d_I


@pytest.mark.parametrize("number", ["float64", "float32", "int16"])
@pytest.mark.parametrize("embedded", [False, True])
@pytest.mark.parametrize("system", ["baseline", "direct", "indexed"])
def test_bytes_match_spec_formulas(system, embedded, number):
    config = Config.defaults(system)
    if embedded:
        config = embedded_config(config)
    item = NUMBERS[number]
    log_entries = 200 if embedded else 1000
    for eta in range(2, 11):
        b = budget(system, eta, config, number)
        inputs = {"baseline": D * eta, "direct": eta**D * D, "indexed": D * eta}[system]
        assert b.input_weights_bytes == inputs * item
        assert b.output_weights_bytes == eta**D * item
        assert b.eligibilities_bytes == eta**D * item
        assert b.state_log_bytes == (0 if system == "baseline" else log_entries * D * item)
        classify = eta**D if system == "direct" else D * eta
        assert b.classify_ops_per_step == classify


def test_operation_counts():
    config = Config.defaults("indexed")
    config.learner.input_neighborhood = Schedule(2.0, 0.0, 100.0)  # W_in(0) = 2
    config.learner.output_neighborhood = Schedule(1.0, 1.0, 100.0)  # W_out(0) = 1
    b = budget("indexed", 8, config)
    assert b.partition_ops_per_trial == 1000 * (2 * 8 + 2 * 5)
    # cooperation: 3x3 neighborhoods, clipped at the edges of the 8x8 grid
    assert b.cooperation_ops_per_trial == sum(
        (min(r + 1, 7) - max(r - 1, 0) + 1) * (min(c + 1, 7) - max(c - 1, 0) + 1) for r in range(8) for c in range(8))
    assert budget("baseline", 8, Config.defaults("baseline")).cooperation_ops_per_trial == 0
    direct_config = Config.defaults("direct")
    direct_config.learner.input_neighborhood = Schedule(2.0, 0.0, 100.0)
    direct = budget("direct", 8, embedded_config(direct_config))
    assert direct.partition_ops_per_trial == 200 * (64 + 25)


def test_cli_markdown_and_json(capsys):
    assert main(["budget", "--sizes", "5,8"]) == 0
    out = capsys.readouterr().out
    assert "| system | eta | input weights B |" in out
    assert "| indexed | 8 | 128 | 512 | 512 |" in out
    assert main(["budget", "--sizes", "8", "--systems", "indexed", "--embedded", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["state_log_bytes"] == 200 * 2 * 4 and rows[0]["number"] == "float32"
    assert (rows[0]["log_every"], rows[0]["log_length"]) == (5, 200)
    assert main(["budget", "--sizes", "8", "--systems", "baseline", "--embedded", "--json"]) == 0
    [row] = json.loads(capsys.readouterr().out)  # the baseline keeps no log: it said every 5th state
    assert (row["log_every"], row["log_length"], row["state_log_bytes"]) == (None, None, 0)
    assert main(["budget", "--systems", "nope"]) == 2
    assert "unknown system 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize("args,message", [
    (["--sizes", "5-2"], "--sizes range 5-2 is reversed: write 2-5"),
    (["--sizes", "1-4"], "--sizes must lie in 2..100, got 1"),
    (["--sizes", "five"], "--sizes must look like 2-10 or 5,8, got 'five'"),
    (["--systems", ""], "--systems is empty"),
    (["--systems", ","], "--systems is empty"),
])
def test_bad_sizes_and_systems_are_one_line_errors(capsys, args, message):
    assert main(["budget", *args]) == 2
    captured = capsys.readouterr()
    assert captured.err == f"icarl budget: error: {message}\n" and not captured.out


def test_repeated_systems_and_sizes_give_one_row_each(capsys):
    assert main(["budget", "--systems", "indexed,baseline,indexed", "--sizes", "3,2-3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["system"], r["size"]) for r in rows] == [("baseline", 2), ("baseline", 3), ("indexed", 2),
                                                         ("indexed", 3)]


def test_the_heading_names_the_state_log_the_config_sets(capsys, tmp_path):
    assert main(["budget", "--sizes", "8"]) == 0
    assert "full (log every state, 1000 entries)" in capsys.readouterr().out
    assert main(["budget", "--sizes", "8", "--embedded"]) == 0
    assert "embedded (log every 5th state, 200 entries)" in capsys.readouterr().out
    config = tmp_path / "log.toml"
    config.write_text("[learner]\nlog_every = 2\nlog_length = 300\n")
    assert main(["budget", "--sizes", "8", "--config", str(config)]) == 0
    out = capsys.readouterr().out
    assert "full (log every 2nd state, 300 entries)" in out
    assert "| indexed | 8 |" in out
    # the baseline keeps no state log: its table names none
    assert main(["budget", "--sizes", "8", "--systems", "baseline"]) == 0
    assert capsys.readouterr().out.startswith("Resources per learner, full, float64 numbers;")


def test_widths_are_the_widest_the_schedules_reach_and_beta_zero_has_no_cooperation():
    """A growing schedule is counted at its end, not its start; beta 0
    throughout skips cooperation, as network.smooth does."""
    config = Config.defaults("indexed")
    config.learner.input_neighborhood = Schedule(0.0, 2.0, 100.0)
    config.learner.output_neighborhood = Schedule(0.0, 1.0, 100.0)
    grows = budget("indexed", 8, config)
    config.learner.input_neighborhood = Schedule(2.0, 0.0, 100.0)
    config.learner.output_neighborhood = Schedule(1.0, 0.0, 100.0)
    shrinks = budget("indexed", 8, config)
    assert grows.partition_ops_per_trial == shrinks.partition_ops_per_trial == 1000 * (2 * 8 + 2 * 5)
    assert grows.cooperation_ops_per_trial == shrinks.cooperation_ops_per_trial > 0
    config.learner.beta = Schedule(0.0, 0.0, 100.0)
    assert budget("indexed", 8, config).cooperation_ops_per_trial == 0
    config.learner.beta = Schedule(0.0, 0.5, 100.0)  # grows from 0: cooperates after trial 0
    assert budget("indexed", 8, config).cooperation_ops_per_trial == shrinks.cooperation_ops_per_trial


def test_partition_ops_count_only_the_log_entries_a_trial_can_fill():
    config = Config.defaults("indexed")
    config.learner.input_neighborhood = Schedule(0.0, 0.0, 100.0)
    config.learner.log_every = 5  # a 1000-step trial logs 200 of the 1000 entries
    b = budget("indexed", 8, config)
    assert b.partition_ops_per_trial == 200 * (2 * 8 + 2 * 1)
    assert b.state_log_bytes == 1000 * 2 * 8  # what the learner allocates
    config.task.max_steps = 7
    assert budget("indexed", 8, config).partition_ops_per_trial == 2 * (2 * 8 + 2 * 1)


@pytest.mark.parametrize("flags,message", [
    (["--systems", "foo"], "unknown system 'foo'"),
    (["--size", "1"], "--size must be in 2..100, got 1"),
    (["--runs", "1"], "--runs must be at least 2 for a standard error, got 1"),
    # checked before the minute of runs, not after it
    (["--json", "/nonexistent/dir/x.json"], "--json /nonexistent/dir/x.json: folder /nonexistent/dir does not exist"),
    (["--json", "/tmp"], "--json /tmp: is a directory, give a file name such as embedded_cost.json"),
    (["--json", ""], "argument --json: an empty path ('')"),
])
def test_the_embedded_cost_script_refuses_bad_flags_in_one_line(flags, message):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / "embedded_cost.py"
    done = subprocess.run([sys.executable, str(script), *flags], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert message in done.stderr.strip().splitlines()[-1]  # argparse's usage, then the one error line


def test_a_schedule_held_for_ever_is_counted_at_its_start():
    """tau = inf holds the start (Schedule's docstring): its end is never reached."""
    config = Config.defaults("indexed")
    config.learner.input_neighborhood = Schedule(0.0, 3.0, float("inf"))
    config.learner.beta = Schedule(0.0, 0.5, float("inf"))
    b = budget("indexed", 8, config)
    assert b.partition_ops_per_trial == 1000 * (2 * 8 + 2 * 1)
    assert b.cooperation_ops_per_trial == 0


def test_the_embedded_cost_scripts_compact_weights_keep_their_sign():
    """The learner never lets a weight be 0 (it keeps the smallest normal
    magnitude, 2.2e-308, with the weight's sign): float32 and fixed point
    keep a sign too, where a plain cast would give -0.0, which bang-bang
    steering reads as positive; fixed point says when it clips."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "embedded_cost.py"
    spec = importlib.util.spec_from_file_location("embedded_cost", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    tiny = 2.2250738585072014e-308
    v = np.array([-tiny, tiny, 0.3, -5e-5])
    script.to_float32(v)
    assert list(np.sign(v)) == [-1, 1, 1, -1] and v[2] == np.float32(0.3)
    w = np.array([-tiny, tiny, 300.0, -1e-9])
    assert script.to_fixed(w, script.OUTPUT_STEP, script.OUTPUT_LIMIT)  # 300 is past +-256
    assert list(np.sign(w)) == [-1, 1, 1, -1] and w[2] == script.OUTPUT_LIMIT - script.OUTPUT_STEP
    assert not script.to_fixed(np.array([255.0, -256.0]), script.OUTPUT_STEP, script.OUTPUT_LIMIT)
