"""Resumable icarl train on the kinematic rig: a checkpoint resumes to the
outcomes of an uninterrupted run; a foreign or damaged one is refused."""

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from icarl import checkpoint
from icarl.cli import main
from icarl.config import Config
from icarl.errors import UserError
from icarl.run import setup
from icarl.train import TrainArgs, run_identity, train
from icarl.trial import run_trial
from cli_helpers import ctrl_c_in_trial, killed_mid_write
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


def test_a_resume_removes_the_temporary_files_of_a_writer_killed_mid_write(tmp_path):
    a = args(tmp_path, "resumed")
    partial_run(a, 7)
    run = a.run_dir()
    for name in (checkpoint.PROGRESS, checkpoint.SLOTS[0], "summary.json", "notes.txt"):
        killed_mid_write(run / name)
    left = {p.name for p in run.iterdir() if p.name.endswith(".tmp")}
    assert len(left) == 4
    train(a)
    # the run's own files' are gone; a file it does not write is not its to remove
    assert [p.name for p in run.iterdir() if p.name.endswith(".tmp")] == [n for n in left if "notes.txt" in n]


def test_checkpoint_of_another_run_is_refused(tmp_path):
    a = args(tmp_path, "run")
    partial_run(a, 3)
    other = args(tmp_path, "run")
    other.seed = 6
    with pytest.raises(UserError, match="belongs to another run .*differs in seed"):
        train(other)


def test_a_checkpoint_of_another_config_names_the_keys_that_differ(tmp_path):
    a = args(tmp_path, "run")
    partial_run(a, 3)
    other = tmp_path / "other.toml"
    other.write_text("[learner]\neligibility_decay = 0.98\ngamma = 2.0\n")
    with pytest.raises(UserError) as err:
        train(TrainArgs(**{**vars(a), "config": other}))
    assert ("belongs to another run (differs in config; in its config learner.eligibility_decay is 0.995, "
            "not 0.98, learner.gamma is 1.0, not 2.0); ") in str(err.value)


def test_config_difference_shows_three_keys_and_counts_the_rest():
    from icarl.config import config_difference

    assert config_difference({"a": 1}, {"a": 1}) == ""
    assert config_difference({"a": {"b": 1, "c": [1]}}, {"a": {"b": 2, "c": [1]}, "d": "x"}) == \
        '; in its config a.b is 1, not 2, d is (none), not "x"'
    assert config_difference({k: 0 for k in "abcde"}, {k: 1 for k in "abcde"}) == \
        "; in its config a is 0, not 1, b is 0, not 1, c is 0, not 1, and 2 more keys"
    # not a config, or one that differs in form only: no clause to add
    assert config_difference("garbage", {"a": 1}) == ""
    assert config_difference({"a": 1, "extra": {}}, {"a": 1}) == ""


def test_damaged_checkpoint_is_refused(tmp_path):
    a = args(tmp_path, "run")
    partial_run(a, 3)
    data = json.loads((a.run_dir() / checkpoint.PROGRESS).read_text())
    (a.run_dir() / data["learner_file"]).write_bytes(b"not a learner")
    with pytest.raises(UserError, match="does not match its learner file"):
        train(a)
    (a.run_dir() / checkpoint.PROGRESS).write_text("{")
    with pytest.raises(UserError, match="checkpoint.json is corrupt: not readable JSON"):
        train(a)


def test_files_nested_thousands_deep_are_named_not_a_crash(tmp_path, capsys):
    """json's recursion gives out on arrays nested 100,000 deep: a damaged
    checkpoint or summary, said in one line."""
    a = args(tmp_path, "run")
    partial_run(a, 3)
    argv = ["train", "--trials", str(a.trials), "--out", str(a.run_dir()), "--no-progress"]
    path = a.run_dir() / checkpoint.PROGRESS
    path.write_text("[" * 100000)
    assert main(argv) == 2
    assert f"{path} is corrupt: not readable JSON (nested too deeply)" in capsys.readouterr().err
    path.unlink()
    (a.run_dir() / "summary.json").write_text("[" * 100000)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "summary.json is not a run summary (not readable JSON (nested too deeply))" in err


@pytest.mark.parametrize("command", [
    ["train", "--trials", "2"],
    ["reproduce", "--cases", "1", "--systems", "baseline", "--sizes", "2", "--runs", "1", "--trials", "2"],
    ["calibrate", "--systems", "baseline", "--sizes", "2", "--candidates", "1", "--runs", "1", "--confirm-runs", "1",
     "--trials", "2"],
])
def test_an_out_whose_name_is_too_long_is_a_one_line_error(tmp_path, capsys, command):
    out = tmp_path / ("a" * 300)
    assert main([*command, "--out", str(out), "--no-progress"]) == 2
    assert capsys.readouterr().err == (f"icarl {command[0]}: error: cannot write to output directory {out}: "
                                       "File name too long\n")


def _rng_state_field(value):
    def edit(data):
        data["rng_state"]["state"]["state"] = value
    return edit


@pytest.mark.parametrize("edit,problem", [
    (lambda d: d.__setitem__("rng_state", {"bit_generator": "MT19937", "state": {}}),
     "rng_state is not a PCG64 generator state"),
    (lambda d: d.__setitem__("rng_state", None), "rng_state is not a PCG64 generator state"),
    (_rng_state_field(1.5), "rng_state is not a PCG64 generator state"),
    (_rng_state_field(-1), "rng_state is not a PCG64 generator state"),
    (lambda d: d["outcomes"].__setitem__(2, "won"), "outcomes[2] is not an outcome (success, failure, aborted)"),
    (lambda d: d["outcomes"].__setitem__(1, "running"), "outcomes[1] is not an outcome"),
    (lambda d: d["outcomes"].__setitem__(0, 1), "outcomes[0] is not an outcome"),
    (lambda d: d["lengths"].__setitem__(1, "12"), "lengths[1] is not a whole number of steps"),
    (lambda d: d["lengths"].__setitem__(0, -3), "lengths[0] is not a whole number of steps"),
    (lambda d: d.__setitem__("elapsed_s", "soon"), "elapsed_s is not a number of seconds"),
    (lambda d: d.__setitem__("resumes", None), "resumes is not a whole number"),
    (lambda d: d["lengths"].pop(), "trials_done (3), outcomes (3) and lengths (2) disagree"),
    (lambda d: d.__setitem__("trials_done", 4), "trials_done (4), outcomes (3) and lengths (3) disagree"),
    (lambda d: d.update(trials_done=13, outcomes=(d["outcomes"] * 5)[:13], lengths=(d["lengths"] * 5)[:13]),
     "trials_done (13) is more than the run's 12 trials"),
    (lambda d: d.__setitem__("learner_file", "learner.npz"), "learner_file \"learner.npz\" is not one of"),
    (lambda d: d.pop("lengths"), "it has no 'lengths'"),
    (lambda d: d.clear() or d.update(identity=[]), "its identity is list, not an object"),
    (lambda d: d.update(identity="indexed"), "its identity is str, not an object"),  # not "another run"
])
def test_garbage_in_a_checkpoint_is_a_one_line_error(tmp_path, capsys, edit, problem):
    """In the JSON of a checkpoint in the form an earlier icarl wrote, which
    held the finished trials' outcomes and lengths as lists."""
    a = args(tmp_path, "run")
    partial_run(a, 3)
    path = a.run_dir() / checkpoint.PROGRESS
    data = json.loads(path.read_text())
    trials = np.load(a.run_dir() / data["learner_file"])
    data.update(outcomes=[checkpoint.Outcome(c).name.lower() for c in trials["outcomes"]],
                lengths=trials["lengths"].tolist())
    edit(data)
    path.write_text(json.dumps(data))
    assert_refused_as(capsys, a, problem)
    assert json.loads(path.read_text()) == data


def assert_refused_as(capsys, a, problem):
    """``icarl train`` of ``a`` refuses its checkpoint in one line naming
    ``problem``, and runs nothing."""
    path = a.run_dir() / checkpoint.PROGRESS
    before = {p.name: p.read_bytes() for p in a.run_dir().iterdir()}
    argv = ["train", "--system", a.system, "--size", str(a.size), "--case", str(a.case), "--trials", str(a.trials),
            "--seed", str(a.seed), "--out", str(a.run_dir()), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert problem in err, err
    if "another run" not in problem:
        assert f"{path} is corrupt: " in err and err.rstrip().endswith("delete it to start the run again"), err
    # nothing was run or overwritten: the checkpoint is as it was left
    assert {p.name: p.read_bytes() for p in a.run_dir().iterdir() if p.name != ".lock"} == before
    assert not (a.run_dir() / "summary.json").exists()


@pytest.mark.parametrize("edit,problem", [
    (lambda t: t["outcomes"].__setitem__(1, 0), "outcomes[1] is not an outcome (success, failure, aborted)"),
    (lambda t: t["outcomes"].__setitem__(2, 7), "outcomes[2] is not an outcome"),
    (lambda t: t["lengths"].__setitem__(0, -3), "lengths[0] is not a whole number of steps"),
    (lambda t: t.update(lengths=t["lengths"][:2]), "trials_done (3), outcomes (3) and lengths (2) disagree"),
    (lambda t: t.update(outcomes=t["outcomes"].astype(float)), "its outcomes is not a list of whole numbers"),
    (lambda t: t.update(lengths=t["lengths"].reshape(3, 1)), "its lengths is not a list of whole numbers"),
    (lambda t: t.update(lengths=np.array([1, 2, 2**63], dtype=np.uint64)),
     "its lengths hold 9223372036854775808, more than a trial's 32767 steps at most"),
    (lambda t: t.pop("lengths"), "its learner file checkpoint-learner-0.npz: it has no array 'lengths'"),
])
def test_garbage_in_a_checkpoints_trials_is_a_one_line_error(tmp_path, capsys, edit, problem):
    """In the finished trials that the learner file holds, rewritten with
    its SHA-256 in the JSON: values no run writes are refused by name."""
    a = args(tmp_path, "run")
    partial_run(a, 3)
    path = a.run_dir() / checkpoint.PROGRESS
    data = json.loads(path.read_text())
    slot = a.run_dir() / data["learner_file"]
    with np.load(slot) as npz:
        arrays = dict(npz)
    trials = {name: arrays.pop(name) for name in ("outcomes", "lengths")}
    _, progress = checkpoint.load(a.run_dir(), run_identity(a, Config.defaults(a.system)))
    assert trials["outcomes"].tolist() == progress.outcomes and trials["lengths"].tolist() == progress.lengths
    edit(trials)
    np.savez(slot, **arrays, **trials)
    data["learner_sha256"] = hashlib.sha256(slot.read_bytes()).hexdigest()
    path.write_text(json.dumps(data))
    assert_refused_as(capsys, a, problem)


def test_a_checkpoint_that_is_not_an_object_is_a_one_line_error(tmp_path, capsys):
    a = args(tmp_path, "run")
    partial_run(a, 3)
    path = a.run_dir() / checkpoint.PROGRESS
    path.write_text("[1, 2]")
    assert main(["train", "--system", a.system, "--size", str(a.size), "--trials", str(a.trials),
                 "--seed", str(a.seed), "--out", str(a.run_dir()), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == (f"icarl train: error: {path} is corrupt: not a JSON object but list; "
                   "delete it to start the run again\n")


def test_checkpoints_alternate_slots_so_a_crash_mid_write_keeps_the_last_one(tmp_path):
    """Checkpoints an even number of trials apart (50 in icarl train) go to
    different learner files, so that a
    crash after the learner file and before checkpoint.json leaves the
    previous checkpoint whole."""
    a = args(tmp_path, "run")
    config = Config.defaults(a.system)
    identity = run_identity(a, config)
    task, learner, rng = setup(a.system, a.size, a.case, config, a.seed)
    state = rng.bit_generator.state
    run = a.run_dir()
    run.mkdir(parents=True)
    progress = checkpoint.Progress(outcomes=[checkpoint.Outcome.FAILURE] * 4, lengths=[10] * 4, rng_state=state)
    checkpoint.save(run, identity, learner, progress)
    first = json.loads((run / checkpoint.PROGRESS).read_text())
    learner.v[:] += 1.0  # the learner moves on; the next checkpoint is 4 trials later
    later = checkpoint.Progress(outcomes=progress.outcomes * 2, lengths=progress.lengths * 2, rng_state=state)
    checkpoint.save(run, identity, learner, later)
    second = json.loads((run / checkpoint.PROGRESS).read_text())
    assert first["learner_file"] != second["learner_file"]
    # the crash: the next learner file is written, checkpoint.json is not
    (run / checkpoint.PROGRESS).write_text(json.dumps(first))
    learner.save(run / second["learner_file"])
    loaded, done = checkpoint.load(run, identity)
    assert len(done.outcomes) == 4 and np.array_equal(loaded.v, learner.v - 1.0)


def test_a_stop_as_the_temporary_file_is_made_leaves_none(tmp_path, monkeypatch):
    """A Ctrl-C or SIGTERM right after ``mkstemp`` made the file, before the
    block that removes it on error, left it behind."""
    import os
    import signal
    import tempfile

    from icarl.io import atomic_path

    made = tempfile.mkstemp

    def stopped_after(*args, **kwargs):
        made_now = made(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)
        return made_now

    monkeypatch.setattr(tempfile, "mkstemp", stopped_after)
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(tmp_path / "summary.json") as tmp:
            tmp.write_text("{}")
    assert list(tmp_path.iterdir()) == []


def test_a_temporary_file_that_cannot_be_made_is_named_by_the_file_it_stands_for(tmp_path):
    """The hidden name, longer than the file's, can be too long: the error
    named it, as if the user had given it."""
    import errno

    from icarl.io import atomic_path

    path = tmp_path / ("a" * 248 + ".mp4")  # a name that fits; .NAME.XXXXXXXX.mp4 does not
    with pytest.raises(OSError) as raised:
        with atomic_path(path, suffix=".mp4"):
            pass
    assert (raised.value.errno, raised.value.filename) == (errno.ENAMETOOLONG, str(path))
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_deferred_takes_effect_at_the_end_of_the_block_unless_an_error_leaves_it():
    import os
    import signal

    from icarl.interrupts import ctrl_c_deferred, stop_signal, stops_as_ctrl_c

    done = []
    with pytest.raises(KeyboardInterrupt):
        with ctrl_c_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            done.append("the rest of the block")
    assert done == ["the rest of the block"]
    with pytest.raises(ValueError, match="the real error"):
        with ctrl_c_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            raise ValueError("the real error")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    # a SIGTERM taken as Ctrl-C is held back too, and stops even where Ctrl-C is ignored
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with stops_as_ctrl_c():
            with ctrl_c_deferred():
                os.kill(os.getpid(), signal.SIGINT)  # ignored, as SIGINT was
            with pytest.raises(KeyboardInterrupt):
                with ctrl_c_deferred():
                    os.kill(os.getpid(), signal.SIGTERM)
                    done.append("held back")
            assert stop_signal() == signal.SIGTERM
            os.kill(os.getpid(), signal.SIGHUP)  # the command is stopping already: a second stop is no news
            assert stop_signal() == signal.SIGTERM
    finally:
        signal.signal(signal.SIGINT, previous)
    assert done[-1] == "held back" and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_ctrl_c_while_the_summary_is_written_keeps_every_trial(tmp_path, monkeypatch):
    import icarl.train

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    a = args(tmp_path, "run")
    monkeypatch.setattr(icarl.train, "learning_curve", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(a)
    assert json.loads((a.run_dir() / checkpoint.PROGRESS).read_text())["trials_done"] == a.trials
    monkeypatch.undo()
    assert train(a)["outcomes"] == train(args(tmp_path, "whole"))["outcomes"]
    assert not (a.run_dir() / checkpoint.PROGRESS).exists()


def test_ctrl_c_between_two_trials_checkpoints_every_finished_trial(tmp_path, monkeypatch):
    import icarl.train

    def interrupted_after(done):
        def trials(start, stop):
            for index in builtins_range(start, stop):
                if index == done:  # the loop's back edge, between two trials
                    raise KeyboardInterrupt
                yield index
        return trials

    builtins_range = range
    a = args(tmp_path, "run")
    monkeypatch.setattr(icarl.train, "range", interrupted_after(5), raising=False)
    with pytest.raises(KeyboardInterrupt):
        train(a)
    assert json.loads((a.run_dir() / checkpoint.PROGRESS).read_text())["trials_done"] == 5
    monkeypatch.undo()
    assert train(a)["outcomes"] == train(args(tmp_path, "whole"))["outcomes"]


def test_a_write_that_fails_for_lack_of_space_names_the_file(tmp_path):
    # A full disk fails the write (here a file-size limit: EFBIG, as ENOSPC
    # would be), with an error that names no file; atomic_path names it.
    target = tmp_path / "results.json"
    code = (
        "import resource, signal\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (10_000, 10_000))\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "from icarl.io import atomic_path\n"
        f"with atomic_path({str(target)!r}) as tmp, open(tmp, 'wb') as fh:\n"
        "    fh.write(b'x' * 100_000)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 1
    assert f"OSError: [Errno 27] File too large: '{target}'" in done.stderr
    assert list(tmp_path.iterdir()) == []  # nor is the temporary file left


def test_an_atomic_write_reaches_the_disk_before_its_name_does(tmp_path, monkeypatch):
    """A crash of the machine between the rename and the file system's own
    flush could leave the new name on an empty file: the data are synced
    before the rename, and the directory after it."""
    import os

    from icarl import io

    calls = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        calls.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def replace(src, dst):
        calls.append(("replace", str(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(io.os, "fsync", fsync)
    monkeypatch.setattr(io.os, "replace", replace)
    target = tmp_path / "state.json"
    io.write_json(target, {"trial": 3})
    assert [c[0] for c in calls] == ["fsync", "replace", "fsync"]
    assert calls[0][1].startswith(str(tmp_path / ".state.json.")) and calls[1][1] == str(target)
    assert calls[2][1] == str(tmp_path)
    assert json.loads(target.read_text()) == {"trial": 3}


def test_a_file_system_that_cannot_sync_still_gets_its_files(tmp_path, monkeypatch):
    """Some mounts refuse fsync with EINVAL: the file is written all the same;
    a failure to write (EIO) is an error naming the file."""
    import errno
    import os

    from icarl import io

    def refuse(code):
        def fsync(fd):
            raise OSError(code, os.strerror(code))
        return fsync

    monkeypatch.setattr(io.os, "fsync", refuse(errno.EINVAL))
    io.write_json(tmp_path / "a.json", [1])
    assert json.loads((tmp_path / "a.json").read_text()) == [1]
    monkeypatch.setattr(io.os, "fsync", refuse(errno.EIO))
    with pytest.raises(OSError, match=f"Input/output error: '{tmp_path / 'b.json'}'"):
        io.write_json(tmp_path / "b.json", [2])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]  # no temporary file left

    def fail_on_directories(fd):  # the file is in place by then: no error
        if os.path.isdir(f"/proc/self/fd/{fd}"):
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real_fsync(fd)

    monkeypatch.undo()
    real_fsync = os.fsync
    monkeypatch.setattr(io.os, "fsync", fail_on_directories)
    io.write_json(tmp_path / "c.json", [3])
    assert json.loads((tmp_path / "c.json").read_text()) == [3]


def test_an_atomic_write_into_a_folder_it_may_write_but_not_read_succeeds(tmp_path, monkeypatch):
    """Syncing the directory opens it, which a folder of mode 0333 does not
    allow its writer (EACCES; the tests may run as root, who reads any
    folder, so the refusal is made here): the file renamed into place is
    written all the same, and so is a file the umask left unreadable."""
    import errno

    from icarl import io

    real_open = os.open

    def no_reading(path, flags, *args):
        if flags & os.O_DIRECTORY or (flags & os.O_ACCMODE) == os.O_RDONLY and ".x.json." in str(path):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(io.os, "open", no_reading)
    io.write_json(tmp_path / "x.json", [1])
    assert json.loads((tmp_path / "x.json").read_text()) == [1]


def test_a_run_directory_in_use_is_refused(tmp_path, monkeypatch, capsys):
    # A second run into the directory of one under way would resume off its
    # live checkpoint and write over it: while a run holds its directory, the
    # same command elsewhere is refused with one line.
    import icarl.train

    out = tmp_path / "run"
    real_run_trial, codes = icarl.train.run_trial, []

    def run_trial(*args, **kwargs):
        if not codes:  # during the first trial of the first run: the same command again
            codes.append(main(["train", "--trials", "3", "--out", str(out), "--no-progress"]))
        return real_run_trial(*args, **kwargs)

    monkeypatch.setattr(icarl.train, "run_trial", run_trial)
    assert main(["train", "--trials", "3", "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert codes == [2]
    assert err == (f"icarl train: error: {out} is in use by another icarl process (it holds {out / '.lock'}): "
                   "wait for it to finish, or choose another --out\n")
    # once the first has finished, the directory is free again
    assert main(["train", "--trials", "3", "--out", str(out), "--no-progress"]) == 0


def test_ctrl_c_again_while_the_checkpoint_is_written_still_saves_it(tmp_path, monkeypatch, capsys):
    # Ctrl-C during trial 55, then a real SIGINT again just as the
    # checkpoint of the 54 finished trials is being written (an impatient
    # user; a scheduler's TERM, then INT): the write was cut, and the disk
    # held the checkpoint of trial 50. It now finishes, then the run stops.
    import signal

    real_save = checkpoint.save

    def save(out, identity, learner, progress):
        if len(progress.outcomes) == 54:
            os.kill(os.getpid(), signal.SIGINT)
        real_save(out, identity, learner, progress)

    ctrl_c_in_trial(monkeypatch, 55)
    monkeypatch.setattr(checkpoint, "save", save)
    out = tmp_path / "run"
    assert main(["train", "--trials", "100", "--out", str(out), "--no-progress"]) == 130
    assert capsys.readouterr().err == (f"icarl train: interrupted: 54 finished trials and the learner saved in "
                                       f"{out}; rerun the same command to resume\n")
    assert json.loads((out / "checkpoint.json").read_text())["trials_done"] == 54
    monkeypatch.undo()
    resumed = train(TrainArgs(trials=100, out=out, progress=False))
    whole = train(TrainArgs(trials=100, out=tmp_path / "whole", progress=False))
    assert (resumed["outcomes"], resumed["lengths"]) == (whole["outcomes"], whole["lengths"])


def test_a_checkpoint_of_an_earlier_icarl_is_named_as_such(tmp_path):
    """A MuJoCo run's checkpoint written before runs recorded how their noise
    was seeded was refused as 'another run (differs in noise_seed); rerun
    with the same options', which is what fails."""
    a = TrainArgs(rig="mujoco", trials=10, out=tmp_path / "run", progress=False)
    config = Config.defaults(a.system)
    identity = run_identity(a, config)
    assert identity["noise_seed"] == "mujoco.noise.seed and the run's seed"
    earlier = {k: v for k, v in identity.items() if k != "noise_seed"}
    task, learner, rng = setup(a.system, a.size, a.case, config, a.seed)
    run = a.run_dir()
    run.mkdir(parents=True)
    progress = checkpoint.Progress(outcomes=[checkpoint.Outcome.FAILURE] * 3, lengths=[10] * 3,
                                   rng_state=rng.bit_generator.state)
    checkpoint.save(run, earlier, learner, progress)
    with pytest.raises(ValueError) as err:
        checkpoint.load(run, identity)
    assert str(err.value) == (f"{run / checkpoint.PROGRESS} was written by an earlier icarl, which did not record "
                              "the seeding of the sensor noise: it cannot be resumed; delete it (its 3 finished "
                              "trials are lost), or choose another --out")
    # one that differs in more than what was not recorded then is of another run, as before
    checkpoint.save(run, {**earlier, "seed": 99}, learner, progress)
    with pytest.raises(ValueError, match=r"belongs to another run \(differs in noise_seed, seed\)"):
        checkpoint.load(run, identity)
    # with the noise off the seeding makes no difference, and is not part of the run
    config.mujoco.noise.enabled = False
    assert "noise_seed" not in run_identity(a, config)


def test_a_stop_while_a_finished_run_is_written_says_so_and_a_rerun_writes_it(tmp_path, capsys, monkeypatch):
    """A stop after the last trial's checkpoint, while the learner, the
    figure and the summary were written, said only "interrupted"."""
    import icarl.train

    out, whole = tmp_path / "run", tmp_path / "whole"
    drawn = icarl.train.learning_curve

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(icarl.train, "learning_curve", stopped)
    assert main(["train", "--trials", "20", "--no-progress", "--out", str(out)]) == 130
    assert capsys.readouterr().err.endswith(f"icarl train: interrupted: all 20 trials and the learner saved in "
                                            f"{out}, the run's files not all written; rerun the same command to "
                                            "write them\n")
    assert not (out / "summary.json").exists()
    monkeypatch.setattr(icarl.train, "learning_curve", drawn)
    assert main(["train", "--trials", "20", "--no-progress", "--out", str(out)]) == 0
    assert main(["train", "--trials", "20", "--no-progress", "--out", str(whole)]) == 0
    resumed, uninterrupted = (json.loads((d / "summary.json").read_text()) for d in (out, whole))
    assert resumed["outcomes"] == uninterrupted["outcomes"] and resumed["lengths"] == uninterrupted["lengths"]


def test_a_checkpoint_file_that_may_not_be_read_is_not_called_corrupt(tmp_path, capsys):
    """Its learner file, or the checkpoint itself, unreadable (a directory
    in its place: root meets that too): the advice to delete the checkpoint
    would lose every finished trial."""
    a = args(tmp_path, "run")
    partial_run(a, 3)
    argv = ["train", "--system", a.system, "--size", str(a.size), "--trials", str(a.trials), "--seed", str(a.seed),
            "--out", str(a.run_dir()), "--no-progress"]
    path = a.run_dir() / checkpoint.PROGRESS
    slot = a.run_dir() / json.loads(path.read_text())["learner_file"]
    for file in (slot, path):
        kept = file.read_bytes()
        file.unlink()
        file.mkdir()
        assert main(argv) == 2
        assert capsys.readouterr().err == f"icarl train: error: cannot read {file}: Is a directory\n"
        file.rmdir()
        file.write_bytes(kept)
    assert main(argv) == 0  # the run goes on from its checkpoint


def test_a_stop_after_one_trial_says_trial_not_trials(tmp_path, monkeypatch, capsys):
    ctrl_c_in_trial(monkeypatch, 2)
    out = tmp_path / "run"
    assert main(["train", "--trials", "10", "--out", str(out), "--no-progress"]) == 130
    assert capsys.readouterr().err == (f"icarl train: interrupted: 1 finished trial and the learner saved in "
                                       f"{out}; rerun the same command to resume\n")
