"""End to end over a real pseudo-terminal: SerialRig + the emulator.

Each test serves a simulated kinematic robot on a pty (``os.openpty``) from a
thread and drives it with ``SerialRig`` through pyserial, exactly as
``icarl train --rig serial:PORT`` does with ``icarl emulate``.
"""

import json
import math
import os
import re
import signal
import struct
import subprocess
import sys

import numpy as np
import pytest

from hardware import protocol as P
from hardware.emulator import Emulator, EmulatorThread, Faults, build
from hardware.serial_rig import SerialOptions, SerialRig, parse_rig_name
from icarl import checkpoint
from icarl.cli import main
from icarl.config import Config
from icarl.errors import UserError
from icarl.recording import entity_paths, read_entity
from icarl.robot import Outcome, RigDisconnected
from icarl.run import setup
from icarl.train import TrainArgs, run_identity, train
from icarl.trial import run_trial
from sim.kinematic import KinematicRig

SYSTEM, SIZE, CASE, SEED = "indexed", 8, 1, 3


def emulator(faults=None, **kw):
    rig, task = build("kinematic", CASE, None)
    return EmulatorThread(Emulator(rig, task, faults, **kw))


def run_trials(rig, trials, seed=SEED):
    """Outcomes, every observation, and the final learner of a short run."""
    task, learner, rng = setup(SYSTEM, SIZE, CASE, Config.defaults(SYSTEM), seed)
    seen, results = [], []
    for _ in range(trials):
        results.append(run_trial(rig, learner, task, task.sample_initial(rng), on_step=seen.append))
    return results, seen, learner


def direct(trials, seed=SEED):
    task, _, _ = setup(SYSTEM, SIZE, CASE, Config.defaults(SYSTEM), seed)
    return run_trials(KinematicRig(task), trials, seed)


def serial_rig(device, **options):
    task, _, _ = setup(SYSTEM, SIZE, CASE, Config.defaults(SYSTEM), SEED)
    return SerialRig(task, device, SerialOptions(**options))


def same_learner(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a.arrays(), b.arrays())) and a.trial == b.trial


def test_no_faults_same_as_direct_rig():
    with emulator() as em, serial_rig(em.device, timeout=1.0) as rig:
        results, seen, learner = run_trials(rig, 4)
    want_results, want_seen, want_learner = direct(4)
    assert [r.outcome for r in results] == [r.outcome for r in want_results]
    assert [r.steps for r in results] == [r.steps for r in want_results]
    assert [(o.hitch_angle, o.goal_angle, o.step, o.outcome) for o in seen] == \
           [(o.hitch_angle, o.goal_angle, o.step, o.outcome) for o in want_seen]
    assert same_learner(learner, want_learner)


def test_faults_never_let_a_bad_frame_through():
    # corrupted, dropped, duplicated, late, over-long and garbage-led replies:
    # with enough retries every step still gets its one true reading
    faults = Faults(drop=0.04, corrupt=0.1, duplicate=0.1, garbage=0.05, oversize=0.03,
                    latency=0.12, latency_prob=0.005, seed=11)
    with emulator(faults) as em, serial_rig(em.device, timeout=0.05, retries=10) as rig:
        results, seen, learner = run_trials(rig, 3)
        stats = rig.stats.as_dict()
        emu = em.emulator.stats
    want_results, want_seen, want_learner = direct(3)
    assert [(o.hitch_angle, o.goal_angle, o.step, o.outcome) for o in seen] == \
           [(o.hitch_angle, o.goal_angle, o.step, o.outcome) for o in want_seen]
    assert [r.outcome for r in results] == [r.outcome for r in want_results]
    assert same_learner(learner, want_learner)
    # each kind of fault happened and was caught by the host
    assert emu.replies_corrupted > 0 and stats["crc_errors"] > 0
    assert emu.oversize_frames > 0 and stats["too_long"] == emu.oversize_frames
    assert emu.replies_duplicated > 0 and stats["stale_or_duplicate"] > 0
    assert emu.requests_dropped + emu.replies_dropped > 0 and stats["retransmissions"] > 0
    assert emu.repeats_served > 0  # retransmitted STEERs were not driven twice
    assert stats["skipped_bytes"] > 0 and stats["aborted_trials"] == 0


def test_silent_robot_aborts_after_bounded_retries_without_learning():
    # the line goes dead 30 requests in (mid-trial): 1 + 2 retries, then the
    # trial is aborted and the learner is left as it was
    faults = Faults(drop=1.0, faults_after=30)
    # timeouts well past a loaded machine's reply time: a late reply would be a retransmission, and miscount
    with emulator(faults) as em, serial_rig(em.device, timeout=0.2, reset_timeout=0.2, retries=2, abort_limit=2) as rig:
        task, learner, rng = setup(SYSTEM, SIZE, CASE, Config.defaults(SYSTEM), SEED)
        before = [a.copy() for a in learner.arrays()]
        result = run_trial(rig, learner, task, task.sample_initial(rng))
        assert result.outcome is Outcome.ABORTED
        assert "no valid reply to steer after 3 tries" in result.message
        assert em.emulator.stats.requests == 30 + 3
        assert learner.trial == 0
        assert all(np.array_equal(a, b) for a, b in zip(learner.arrays()[:4], before[:4]))  # maps, v
        assert not learner.e.any()
        # the next trial's RESET is tried as often, then the robot counts as lost
        with pytest.raises(RigDisconnected, match="2 trials in a row aborted"):
            run_trial(rig, learner, task, task.sample_initial(rng))
        assert em.emulator.stats.requests == 30 + 6


def test_disconnect_saves_and_same_command_resumes(tmp_path):
    want = train(TrainArgs(system=SYSTEM, size=SIZE, case=CASE, trials=5, seed=SEED, progress=False,
                           out=tmp_path / "direct"))
    # pull the line halfway through trial 3: HELLO, then a RESET and the STEERs of each trial
    lengths = want["lengths"]
    pull_at = 1 + (lengths[0] + 1) + (lengths[1] + 1) + 1 + lengths[2] // 2
    link = tmp_path / "robot"
    args = TrainArgs(system=SYSTEM, size=SIZE, case=CASE, trials=5, seed=SEED, progress=False,
                     rig=f"serial:{link}?timeout=0.5", out=tmp_path / "run")
    with emulator(Faults(disconnect_after=pull_at)) as em:
        em.emulator.link(link)
        with pytest.raises(UserError, match="rerun the same command to resume") as err:
            train(args)
    assert "serial link to" in str(err.value) and "2 finished trials and the learner saved" in str(err.value)
    saved = json.loads((tmp_path / "run" / "checkpoint.json").read_text())
    assert saved["trials_done"] == 2
    outcomes = np.load(tmp_path / "run" / saved["learner_file"])["outcomes"]
    assert [Outcome(c).name.lower() for c in outcomes] == want["outcomes"][:2]
    assert not (tmp_path / "run" / "summary.json").exists()
    with emulator() as em:  # the robot is back, on a new pty behind the same name
        em.emulator.link(link)
        summary = train(args)
    assert summary["outcomes"] == want["outcomes"]
    assert summary["lengths"] == want["lengths"]
    assert summary["resumes"] == 1
    assert not (tmp_path / "run" / "checkpoint.json").exists()
    a = np.load(tmp_path / "run" / "learner.npz")
    b = np.load(tmp_path / "direct" / "learner.npz")
    assert all(np.array_equal(a[k], b[k]) for k in ("w_hitch", "w_goal", "v"))


def test_missing_busy_and_wrong_version_devices():
    with pytest.raises(UserError, match="cannot open serial device /dev/no-such-tty: no such device"):
        serial_rig("/dev/no-such-tty")
    with emulator() as em, serial_rig(em.device):
        with pytest.raises(UserError, match=f"cannot open serial device {em.device}: device is busy"):
            serial_rig(em.device)
    with emulator(version=2) as em:
        with pytest.raises(UserError, match="speaks protocol version 2, this host speaks version 1"):
            serial_rig(em.device)
    with pytest.raises(UserError, match="unknown serial option 'speed'"):
        parse_rig_name("serial:/dev/ttyUSB0?speed=9")
    assert parse_rig_name("serial:/dev/ttyUSB0?timeout=0.1&retries=5") == \
        ("/dev/ttyUSB0", SerialOptions(timeout=0.1, retries=5))
    assert parse_rig_name("serial:/dev/ttyUSB0?self_position=1")[1].self_position is True
    with pytest.raises(UserError, match="serial option self_position must be 0 or 1, got '2'"):
        parse_rig_name("serial:/dev/ttyUSB0?self_position=2")
    with pytest.raises(UserError, match=r"serial option baud must be in 1\.\.2147483647, got 0"):
        parse_rig_name("serial:/dev/ttyUSB0?baud=0")


def _crc_from_the_document(data: bytes) -> int:
    # CRC-16/CCITT-FALSE as docs/hardware-protocol.md defines it, bit by bit
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def _frame_from_the_document(seq: int, type_: int, payload: bytes) -> bytes:
    body = bytes([len(payload)]) + seq.to_bytes(2, "little") + bytes([type_]) + payload
    return b"\xa5\x5a" + body + _crc_from_the_document(body).to_bytes(2, "little")


def test_hand_built_frames_are_understood():
    # a "firmware author's" frames, built from the document without hardware.protocol
    import termios
    import tty

    with emulator() as em:
        fd = os.open(em.device, os.O_RDWR | os.O_NOCTTY)
        try:
            tty.setraw(fd)
            termios.tcflush(fd, termios.TCIOFLUSH)
            os.write(fd, b"\x00\x13garbage" + _frame_from_the_document(7, 0x01, b"\x01"))
            os.write(fd, _frame_from_the_document(8, 0x10, struct.pack("<Bdd", 0, 0.1, 0.2)))
            os.write(fd, _frame_from_the_document(9, 0x13, struct.pack("<I", 0xDEADBEEF)))
            decoder = P.FrameDecoder()
            frames = []
            while len(frames) < 3:
                frames += decoder.feed(os.read(fd, 256))
        finally:
            os.close(fd)
    hello, reading, pong = frames
    assert (hello.seq, hello.type) == (7, 0x81)
    assert struct.unpack("<BIH", hello.payload) == (1, 50000, 1000)
    assert (reading.seq, reading.type) == (8, 0x90)
    step, _, hitch, goal, status = struct.unpack("<HIddB", reading.payload)
    assert (step, status) == (0, 0)
    assert abs(hitch - 0.1) < 1e-12 and abs(goal - 0.2) < 1e-12
    assert (pong.seq, pong.type, pong.payload[:4]) == (9, 0x93, struct.pack("<I", 0xDEADBEEF))


def test_robot_faults_abort_the_trial():
    with emulator() as em, serial_rig(em.device, timeout=0.5) as rig:
        # STEER before any RESET: the robot refuses with NO_TRIAL
        rig._ended = False
        obs = rig.step(0.5)
        assert obs.outcome is Outcome.ABORTED and "fault NO_TRIAL" in obs.message


def test_cli_emulate_and_train(tmp_path):
    link = tmp_path / "robot"
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "emulate", "--rig", "kinematic", "--case", "1",
                             "--link", str(link)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("icarl emulate: kinematic robot, case 1, on ") and "/dev/pts/" in line
        rrd = tmp_path / "serial.rrd"
        code = main(["train", "--rig", f"serial:{link}", "--trials", "2", "--seed", str(SEED),
                     "--out", str(tmp_path / "run"), "--no-progress", "--record", str(rrd)])
        assert code == 0
        summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        assert summary["rig"] == f"serial:{link}"
        # The robot reports no ground truth: readings, scalars and maps, no world view.
        paths = entity_paths(rrd)
        assert "/scalars/success" in paths
        assert not read_entity(rrd, "/world/rig/trailer_path") and not read_entity(rrd, "/world/rig/truck")
        lengths = [row["Scalars:scalars"][0] for row in read_entity(rrd, "/scalars/trial_length")]
        assert lengths == summary["lengths"]
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0 and not link.exists()
    # no faults asked for: every request executed, every reply sent whole
    assert re.search(r"^icarl emulate: stopped; [1-9][0-9]* requests \(0 dropped\), [1-9][0-9]* replies "
                     r"\(0 dropped, 0 corrupted, 0 duplicated\)$", err, re.M), err


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGHUP])
def test_emulate_stops_serving_on_sigterm_and_sighup_and_exits_0(tmp_path, stop):
    """As the README says: a server's stop, its link removed."""
    link = tmp_path / "robot"
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "emulate", "--link", str(link)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().startswith("icarl emulate: kinematic robot, case 1, on ")
        with serial_rig(str(link), timeout=0.5) as rig:  # serving
            assert rig.ping(7) >= 0
        proc.send_signal(stop)
        _, err = proc.communicate(timeout=10)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 0 and not link.exists()
    assert err.startswith("icarl emulate: stopped; "), err


def test_pulled_line_while_writing_is_a_lost_link():
    em = emulator()
    rig = serial_rig(em.device, timeout=0.2)
    try:
        assert rig.ping(5) >= 0
        em.close()  # the line goes: the pty is hung up under the host
        with pytest.raises(RigDisconnected, match="serial link to .* lost"):
            rig.ping(6)
    finally:
        rig.close()  # a STOP on a dead line must not raise


def test_reset_faults_and_bad_requests_from_the_robot():
    with emulator() as em, serial_rig(em.device, timeout=0.5) as rig:
        # a non-finite start cannot be placed: POSITIONING_FAILED, trial aborted
        from icarl.robot import InitialConditions
        obs = rig.reset(InitialConditions(float("nan"), 0.0))
        assert obs.outcome is Outcome.ABORTED and "fault POSITIONING_FAILED on reset" in obs.message
        # a frame of a robot-to-host type sent to the robot is refused with BAD_REQUEST
        reply = rig._request(P.Pong(1, 2), (P.Status,), 0.5)
        assert reply == P.Status(P.TrialStatus.FAULT, P.FaultCode.BAD_REQUEST, 0)
        # self-positioning: the robot picks the start and reports it
        rig.options.self_position = True
        obs = rig.reset(InitialConditions(0.0, 0.0))
        assert obs.outcome is Outcome.RUNNING and obs.step == 0 and abs(obs.goal_angle) <= np.radians(45)


def test_link_never_replaces_a_real_file(tmp_path, capsys):
    precious = tmp_path / "notes.txt"
    precious.write_text("keep me")
    assert main(["emulate", "--link", str(precious)]) == 2
    assert "is not a symlink" in capsys.readouterr().err
    assert precious.read_text() == "keep me"


def test_train_says_why_a_trial_was_aborted(tmp_path, capsys):
    """The line goes dead mid-trial: the aborted trial's reason is printed,
    then the lost robot ends the run with a resumable checkpoint."""
    with emulator(Faults(drop=1.0, faults_after=30)) as em:
        code = main(["train", "--rig", f"serial:{em.device}?timeout=0.03&reset_timeout=0.03&retries=2&abort_limit=2",
                     "--trials", "3", "--seed", str(SEED), "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert "icarl train: trial 0 aborted: no valid reply to " in err
    assert "rerun the same command to resume" in err.splitlines()[-1]


@pytest.mark.parametrize("query", ["timeout", "timeout=1&&retries=2", "timeout=0.5&", "&retries=2"])
def test_malformed_serial_options_are_a_one_line_error(tmp_path, capsys, query):
    with pytest.raises(UserError, match="serial options must look like key=value&key=value"):
        parse_rig_name(f"serial:/dev/ttyUSB0?{query}")
    assert main(["train", "--rig", f"serial:/dev/ttyUSB0?{query}", "--trials", "2", "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == ("icarl train: error: serial options must look like key=value&key=value "
                   f"(e.g. timeout=0.5&retries=5), got {query!r}\n")


def test_a_serial_option_given_twice_is_refused_not_silently_the_last():
    with pytest.raises(UserError, match=r"serial option timeout is given 2 times \(1, 2\): give it once"):
        parse_rig_name("serial:/dev/ttyUSB0?timeout=1&retries=2&timeout=2")


@pytest.mark.parametrize("flag,value", [("--faults-after", "-1"), ("--disconnect-after", "-2"),
                                        ("--latency", "-0.5"), ("--latency", "nan")])
def test_each_negative_emulator_count_names_its_flag(capsys, flag, value):
    assert main(["emulate", flag, value]) == 2
    assert capsys.readouterr().err == f"icarl emulate: error: {flag} must be non-negative, got {value}\n"


@pytest.mark.parametrize("flags,message", [
    (["--protocol-version", "256"], "--protocol-version must be in 0..255, got 256"),
    (["--rig", "warp"], "unknown rig 'warp': the emulator serves kinematic or mujoco"),
])
def test_emulator_flags_out_of_reach_are_named(capsys, flags, message):
    assert main(["emulate", *flags]) == 2
    assert capsys.readouterr().err == f"icarl emulate: error: {message}\n"


def test_a_stop_is_not_held_up_by_a_reply_held_back():
    """``icarl emulate``'s SIGTERM sets the stop, which the serve loop saw
    only once a held-back reply's latency (up to 60 s) had passed."""
    import threading

    rig, task = build("kinematic", CASE, None)
    emulator = Emulator(rig, task, Faults(latency=30.0))
    serving = threading.Thread(target=emulator.serve, daemon=True)
    serving.start()
    host = os.open(emulator.device, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(host, P.Hello(P.VERSION).encode(1))
        for _ in range(500):  # until the reply is being held back
            if emulator.stats.replies_delayed:
                break
            serving.join(0.01)
        assert emulator.stats.replies_delayed == 1
        emulator.stop()
        serving.join(5)
        assert not serving.is_alive()
    finally:
        emulator.stop()
        serving.join(60)
        os.close(host)
        emulator.close()


@pytest.mark.parametrize("value", ["inf", "1e9"])
def test_an_endless_emulator_latency_is_named(capsys, value):
    assert main(["emulate", "--latency", value]) == 2
    assert capsys.readouterr().err == f"icarl emulate: error: --latency must be at most 60 s, got {float(value)}\n"


def test_a_control_period_past_the_protocol_is_named(tmp_path, capsys):
    config = tmp_path / "slow.toml"
    config.write_text("[task]\ncontrol_period = 5000.0\n")  # 5e9 us: past the protocol's u32
    assert main(["emulate", "--config", str(config)]) == 2
    assert capsys.readouterr().err == f"icarl emulate: error: {config}: task.control_period must be positive and at most 60 s, got 5000.0\n"


def test_a_stopped_emulator_leaves_a_newer_emulators_link(tmp_path):
    link = tmp_path / "robot"
    with emulator() as old:
        old.emulator.link(link)
        with emulator() as new:
            new.emulator.link(link)
            old.close()  # the old emulator stops after the new one took the name
            assert os.readlink(link) == new.device
            with serial_rig(str(link), timeout=0.5):
                pass
    assert not link.exists() and not link.is_symlink()


@pytest.mark.parametrize("flag", ["--seed", "--fault-seed"])
def test_a_negative_emulator_seed_is_named(capsys, flag):
    assert main(["emulate", flag, "-1"]) == 2
    assert capsys.readouterr().err == f"icarl emulate: error: {flag} must be non-negative, got -1\n"


def _gone_quiet(tmp_path, trials, quiet_trial, stop):
    """A run of ``trials`` trials whose robot stops answering (its device
    stays open) 10 steps into trial ``quiet_trial``, stopped by the error
    that matches ``stop``; then the same command, against a robot that
    answers. Returns the uninterrupted run's summary, that error, the
    outcomes of the finished trials in the checkpoint it left and the
    resumed run's summary."""
    want = train(TrainArgs(system=SYSTEM, size=SIZE, case=CASE, trials=trials, seed=SEED, progress=False,
                           out=tmp_path / "direct"))
    quiet_at = 1 + sum(n + 1 for n in want["lengths"][:quiet_trial]) + 1 + 10  # HELLO, trials, RESET, STEERs
    link = tmp_path / "robot"
    args = TrainArgs(system=SYSTEM, size=SIZE, case=CASE, trials=trials, seed=SEED, progress=False,
                     rig=f"serial:{link}?timeout=0.05&reset_timeout=0.05&retries=1&abort_limit=3",
                     out=tmp_path / "run")
    with emulator(Faults(drop=1.0, faults_after=quiet_at)) as em:
        em.emulator.link(link)
        with pytest.raises(UserError, match=stop) as err:
            train(args)
    assert not (tmp_path / "run" / "summary.json").exists()
    _, progress = checkpoint.load(tmp_path / "run", run_identity(args, Config.load(None, SYSTEM)))
    saved = [o.name.lower() for o in progress.outcomes]
    with emulator() as em:
        em.emulator.link(link)
        resumed = train(args)
    a, b = np.load(tmp_path / "run" / "learner.npz"), np.load(tmp_path / "direct" / "learner.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a.files if k != "meta")
    return want, str(err.value), saved, resumed


def test_a_robot_that_goes_quiet_is_resumed_as_if_it_never_had(tmp_path):
    # Quiet 10 steps into trial 2: trials 2 and 3 abort, trial 4's RESET
    # trips the abort limit. The aborted trials are that outage, so they are
    # undone with the one under way and the resumed run is the uninterrupted one.
    want, err, saved, resumed = _gone_quiet(tmp_path, 6, 2, "3 trials in a row aborted")
    assert "2 finished trials and the learner saved" in err
    assert "(2 aborted trials before it will be run again)" in err
    assert saved == want["outcomes"][:2]
    assert resumed["outcomes"] == want["outcomes"] and resumed["lengths"] == want["lengths"]


def test_a_robot_that_goes_quiet_in_the_last_trial_is_resumed_too(tmp_path):
    """A robot that went quiet in the run's last trials, short of the abort
    limit, had them booked as final, and the run ended with status 0."""
    want, err, saved, resumed = _gone_quiet(tmp_path, 4, 3, "does not answer PING")
    assert "3 finished trials and the learner saved" in err
    assert "(1 aborted trial before it will be run again)" in err
    assert saved == want["outcomes"][:3]
    assert resumed["outcomes"] == want["outcomes"] and resumed["lengths"] == want["lengths"]
    assert resumed["aborted"] == 0


def test_a_robot_that_answers_after_aborting_a_trial_is_alive():
    """A fault the robot reports is a trial of the run, not an outage."""
    from icarl.robot import InitialConditions

    with emulator() as em, serial_rig(em.device, timeout=0.5) as rig:
        asked = em.emulator.stats.requests
        rig.confirm_alive()  # nothing aborted: not even asked
        assert em.emulator.stats.requests == asked
        assert rig.reset(InitialConditions(float("nan"), 0.0)).outcome is Outcome.ABORTED
        asked = em.emulator.stats.requests
        rig.confirm_alive()  # one PING, answered
        assert em.emulator.stats.requests == asked + 1


class FaultingProxy:
    """A pty between the host and an emulator that answers the RESETs
    numbered in ``faulted`` (1-based) itself, with STATUS(FAULT, ``fault``:
    POSITIONING_FAILED by default), and passes every other frame through: a
    robot that fails to position itself for those trials and is otherwise
    healthy."""

    def __init__(self, device: str, faulted, fault: P.FaultCode = P.FaultCode.POSITIONING_FAILED) -> None:
        import threading
        import tty

        self.faulted, self.resets, self.fault = set(faulted), 0, fault
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.device = os.ttyname(self._slave)
        self._upstream = os.open(device, os.O_RDWR | os.O_NOCTTY)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        import select

        decoder = P.FrameDecoder()
        while not self._done.is_set():
            ready, _, _ = select.select([self.master, self._upstream], [], [], 0.05)
            if self._upstream in ready:
                os.write(self.master, os.read(self._upstream, 4096))
            if self.master in ready:
                try:
                    data = os.read(self.master, 4096)
                except OSError:  # no host has the port open right now
                    continue
                for frame in decoder.feed(data):
                    if frame.type == P.MessageType.RESET:
                        self.resets += 1
                        if self.resets in self.faulted:
                            os.write(self.master, P.Status(P.TrialStatus.FAULT, self.fault, 0).encode(frame.seq))
                            continue
                    os.write(self._upstream, P.encode_frame(frame.seq, frame.type, frame.payload))

    def __enter__(self) -> "FaultingProxy":
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join()
        for fd in (self.master, self._slave, self._upstream):
            os.close(fd)


def test_a_finished_run_with_an_aborted_trial_rates_its_completed_trials(tmp_path):
    """The README: the ultimate success rate is over completed trials, an
    aborted trial's success is 0, the aborted ones are counted, and the
    learner learns nothing from them (the trial after one starts from the
    next draw, with the learner as it was)."""
    system, trials, faulted = "baseline", 80, 71  # the 71st RESET: trial 70, inside the last 50
    with emulator() as em, FaultingProxy(em.device, [faulted]) as proxy:
        summary = train(TrainArgs(system=system, size=SIZE, case=CASE, trials=trials, seed=SEED, progress=False,
                                  rig=f"serial:{proxy.device}", out=tmp_path / "run"))
    task, learner, rng = setup(system, SIZE, CASE, Config.defaults(system), SEED)
    rig, want = KinematicRig(task), []
    for k in range(trials):
        initial = task.sample_initial(rng)
        if k != faulted - 1:
            want.append(run_trial(rig, learner, task, initial).outcome.name.lower())
    outcomes = summary["outcomes"]
    assert outcomes[faulted - 1] == "aborted" and outcomes[:faulted - 1] + outcomes[faulted:] == want
    assert summary["aborted"] == 1 and summary["successes"][faulted - 1] == 0
    completed = [o == "success" for o in want]
    assert summary["ultimate_success_rate"] == np.mean(completed[-50:])
    assert summary["ultimate_success_rate"] != np.mean(summary["successes"][-50:])  # the two readings differ here


def test_a_run_whose_every_trial_aborted_has_no_rate_and_exits_1(tmp_path, capsys):
    """The run is kept, but a script must not read it as a finished experiment."""
    out = tmp_path / "run"
    with emulator() as em, FaultingProxy(em.device, [1, 2]) as proxy:
        code = main(["train", "--system", SYSTEM, "--size", str(SIZE), "--case", str(CASE), "--trials", "2",
                     "--seed", str(SEED), "--no-progress", "--rig", f"serial:{proxy.device}", "--out", str(out)])
    assert code == 1
    assert capsys.readouterr().out.endswith(
        f"ultimate success rate: none, every trial was aborted (the learner learned nothing); run written to {out}\n")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcomes"] == ["aborted", "aborted"] and summary["aborted"] == 2
    assert summary["ultimate_success_rate"] is None and summary["successes"] == [0, 0]


def _hand_built_robot(reply_for):
    """A robot on a real pty that answers every frame it gets with
    ``reply_for(frame)``; returns (device, stop)."""
    import select
    import threading
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    done = threading.Event()

    def serve():
        decoder = P.FrameDecoder()
        while not done.is_set():
            ready, _, _ = select.select([master], [], [], 0.05)
            if ready:
                for frame in decoder.feed(os.read(master, 256)):
                    os.write(master, reply_for(frame))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()

    def stop():
        done.set()
        thread.join()
        os.close(master)
        os.close(slave)

    return os.ttyname(slave), stop


@pytest.mark.parametrize("reply_for, message", [
    # a version-2 robot whose HELLO_REPLY has a new field: named by its version byte, not "no robot answers"
    (lambda f: P.encode_frame(f.seq, P.MessageType.HELLO_REPLY, struct.pack("<BIHB", 2, 50000, 1000, 7)),
     "speaks protocol version 2, this host speaks version 1"),
    (lambda f: P.Status(P.TrialStatus.FAULT, P.FaultCode.BAD_REQUEST, 0).encode(f.seq),
     "refused HELLO(1): FAULT with fault BAD_REQUEST"),
])
def test_a_robot_of_another_version_is_named_as_such(reply_for, message):
    device, stop = _hand_built_robot(reply_for)
    try:
        with pytest.raises(UserError, match=re.escape(message)):
            serial_rig(device, timeout=0.2, retries=1)
    finally:
        stop()


def test_a_robot_judging_another_case_is_named(tmp_path):
    # Protocol v1 carries no case: a robot started for case 1 fails a case-2
    # start whose goal angle is past 90 deg at step 0, and a case-2 robot
    # goes on past a case-1 host's 90 deg goal bound. Either stops the run.
    from icarl.robot import InitialConditions
    from icarl.task import Task

    for robot_case, host_case, goal_deg, reported in ((1, 2, 150.0, "FAILURE"), (2, 1, 120.0, "RUNNING")):
        robot, robot_task = build("kinematic", robot_case, None)
        with EmulatorThread(Emulator(robot, robot_task)) as em:
            with SerialRig(Task.for_case(host_case), em.device, SerialOptions(timeout=0.5)) as rig:
                with pytest.raises(UserError, match=re.escape(
                        f"reported {reported} at step 0 with hitch 0.0 deg and goal {goal_deg:.1f} deg, against "
                        f"this task's case {host_case} bounds") + ".*is the robot set up for another case"):
                    rig.reset(InitialConditions(0.0, np.radians(goal_deg)))
    # the same case on both sides: the same start is judged alike
    robot, robot_task = build("kinematic", 2, None)
    with EmulatorThread(Emulator(robot, robot_task)) as em:
        with SerialRig(Task.for_case(2), em.device, SerialOptions(timeout=0.5)) as rig:
            assert rig.reset(InitialConditions(0.0, np.radians(150.0))).outcome is Outcome.RUNNING


def test_a_robot_whose_readings_lag_its_judgement_is_not_taken_for_another_case():
    # A MuJoCo robot with 0.1 s of sensor latency fails a trial at the hitch
    # limit while it still reads 83 deg: the same case, judged on fresher
    # angles than it reports. Only a trial's start is held to the bounds.
    from icarl.rigs import make_rig
    from icarl.task import Task

    config = Config.defaults(SYSTEM)
    config.mujoco.noise.latency_periods = 2
    robot_task = Task.for_case(CASE, config.task)
    with EmulatorThread(Emulator(make_rig("mujoco", robot_task, config), robot_task)) as em, \
            serial_rig(em.device, timeout=2.0) as rig:
        results, _, _ = run_trials(rig, 15)
    assert len(results) == 15 and any(r.outcome is Outcome.FAILURE and r.steps > 0 for r in results)


def _scripted_robot(max_steps, reading_for):
    """A robot on a pty that answers HELLO for a task of ``max_steps`` steps
    and each RESET (step 0) and STEER (step n) with the bytes
    ``reading_for(seq, step)``; returns (device, stop)."""
    state = {"step": 0}

    def reply_for(frame):
        if frame.type == P.MessageType.HELLO:
            return P.HelloReply(P.VERSION, 50000, max_steps).encode(frame.seq)
        if frame.type == P.MessageType.STOP:
            return P.Status(P.TrialStatus.IDLE, P.FaultCode.NONE, state["step"]).encode(frame.seq)
        state["step"] = 0 if frame.type == P.MessageType.RESET else state["step"] + 1
        return reading_for(frame.seq, state["step"])

    return _hand_built_robot(reply_for)


def _reading(seq, step, hitch=0.1, goal=0.2, status=P.TrialStatus.RUNNING):
    return P.Reading(step, 0, hitch, goal, status).encode(seq)


def _one_trial(device, max_steps=20, start_distance=72.0, self_position=False):
    """One trial of a learner through SerialRig: (result, learner, learner before)."""
    from icarl.task import Task, TaskConfig

    config = Config.defaults(SYSTEM)
    config.task = TaskConfig(max_steps=max_steps, start_distance=start_distance)
    task, learner, rng = setup(SYSTEM, SIZE, CASE, config, SEED)
    before = [a.copy() for a in learner.arrays()]
    options = SerialOptions(timeout=0.2, retries=1, self_position=self_position)
    with SerialRig(Task.for_case(CASE, config.task), device, options) as rig:
        return run_trial(rig, learner, task, task.sample_initial(rng)), learner, before


def test_a_reading_outside_the_angles_range_aborts_and_leaves_the_learner_alone():
    # A finite 1e300 rad passed the finiteness check, and the learner's input maps moved by 7e297.
    device, stop = _scripted_robot(20, lambda seq, step: _reading(seq, step, hitch=1e300 if step == 3 else 0.1))
    try:
        result, learner, before = _one_trial(device)
    finally:
        stop()
    assert result.outcome is Outcome.ABORTED and result.steps == 3
    assert "angles outside [-pi, pi] on steer (hitch 1e+300" in result.message
    assert all(np.array_equal(a, b) for a, b in zip(before[:4], learner.arrays()[:4]))  # the weights
    # NaN is named as such, with its angles (it was "an unusable reading (status 0)")
    device, stop = _scripted_robot(20, lambda seq, step: _reading(seq, step, goal=math.nan if step == 3 else 0.1))
    try:
        result, _, _ = _one_trial(device)
    finally:
        stop()
    assert result.outcome is Outcome.ABORTED and result.steps == 3
    assert result.message == "robot sent a reading that is not finite on steer (hitch 0.1, goal nan rad)"
    # pi as float firmware computes it (3.1415927410) is not past pi
    float_pi = float(np.float32(np.pi))
    assert float_pi > np.pi
    device, stop = _scripted_robot(20, lambda seq, step: _reading(
        seq, step, goal=float_pi if step == 3 else 0.2,
        status=P.TrialStatus.FAILURE if step == 4 else P.TrialStatus.RUNNING))
    try:
        result, _, _ = _one_trial(device)
    finally:
        stop()
    assert (result.outcome, result.steps) == (Outcome.FAILURE, 4)


def test_a_robot_that_runs_past_the_step_cap_is_stopped_there():
    device, stop = _scripted_robot(20, _reading)  # RUNNING, whatever the step
    try:
        result, learner, before = _one_trial(device, max_steps=20)
    finally:
        stop()
    assert result.outcome is Outcome.ABORTED and result.steps == 20
    assert "RUNNING at step 20 on steer, the task's cap is 20 steps" in result.message
    assert learner.trial == 0


def test_a_frame_sent_before_its_request_is_not_taken_for_the_reply():
    # The robot sends, with each reply, a SUCCESS frame under the next request's SEQ.
    def reading_for(seq, step):
        status = P.TrialStatus.SUCCESS if step == 5 else P.TrialStatus.RUNNING
        return _reading(seq, step, status=status) + _reading(seq + 1, step + 1, status=P.TrialStatus.SUCCESS)

    device, stop = _scripted_robot(20, reading_for)
    try:
        result, _, _ = _one_trial(device, start_distance=4.0)  # a success from step 2 on can be true
    finally:
        stop()
    assert (result.outcome, result.steps) == (Outcome.SUCCESS, 5)  # not a success at step 1 it never drove


def test_a_success_sooner_than_the_robot_can_drive_there_is_not_learned():
    """A stuck goal detector reports SUCCESS at once: 72 in from a 3 in goal
    at 0.25 in a step, no success can come before step 276 (138 at twice the
    speed); it was learned as a success, every trial."""
    for at in (0, 5, 137):
        device, stop = _scripted_robot(200, lambda seq, step: _reading(
            seq, step, status=P.TrialStatus.SUCCESS if step == at else P.TrialStatus.RUNNING))
        try:
            result, learner, before = _one_trial(device, max_steps=200)
        finally:
            stop()
        assert result.outcome is Outcome.ABORTED and result.steps == at
        assert result.message == (f"robot reported SUCCESS at step {at} on {'reset' if at == 0 else 'steer'}: "
                                  "from the start, 69 in outside the goal radius, even twice the task's speed "
                                  "needs 138 steps")
        assert learner.trial == 0 and all(np.array_equal(a, b) for a, b in zip(before[:4], learner.arrays()[:4]))
    device, stop = _scripted_robot(200, lambda seq, step: _reading(
        seq, step, status=P.TrialStatus.SUCCESS if step == 138 else P.TrialStatus.RUNNING))
    try:
        result, _, _ = _one_trial(device, max_steps=200)
    finally:
        stop()
    assert (result.outcome, result.steps) == (Outcome.SUCCESS, 138)
    # a robot that places itself may start nearer: its early success is its own
    device, stop = _scripted_robot(200, lambda seq, step: _reading(
        seq, step, status=P.TrialStatus.SUCCESS if step == 60 else P.TrialStatus.RUNNING))
    try:
        result, _, _ = _one_trial(device, max_steps=200, self_position=True)
    finally:
        stop()
    assert (result.outcome, result.steps) == (Outcome.SUCCESS, 60)


def test_a_hello_reply_the_host_cannot_read_is_named_not_taken_for_silence():
    too_long = lambda f: P.encode_frame(f.seq, P.MessageType.HELLO_REPLY, struct.pack("<BIHB", 1, 50000, 1000, 0))
    device, stop = _hand_built_robot(too_long)
    try:
        with pytest.raises(UserError, match=re.escape("answers HELLO, but not with a HELLO_REPLY or STATUS this host "
                                                      "can read (0 CRC errors, 0 over-long frames, 0 stale/duplicate, "
                                                      "2 of the wrong type or length so far)")):
            serial_rig(device, timeout=0.2, retries=1)
    finally:
        stop()


@pytest.mark.parametrize("reply_for,counts", [
    # replies under the robot's own SEQ, not the request's
    (lambda f: P.HelloReply(P.VERSION, 50000, 1000).encode((f.seq + 7) & 0xFFFF), "2 stale/duplicate"),
    # a CRC sent high byte first
    (lambda f: (lambda b: b[:-2] + b[-2:][::-1])(P.HelloReply(P.VERSION, 50000, 1000).encode(f.seq)), "2 CRC errors"),
    # bytes with no frame in them, as at a wrong baud rate
    (lambda f: bytes([0x11, 0x22, 0x33]) * 5, "30 bytes outside frames"),
])
def test_a_robot_that_answers_wrongly_is_not_called_silent(reply_for, counts):
    device, stop = _hand_built_robot(reply_for)
    try:
        with pytest.raises(UserError) as err:
            serial_rig(device, timeout=0.2, retries=1)
    finally:
        stop()
    message = str(err.value)
    assert message.startswith(f"the robot on {device} sends, but no HELLO reply this host can accept after 2 tries (")
    assert counts in message and message.endswith(
        "check the baud rate (115200), the CRC and that each reply carries its request's SEQ "
        "(docs/hardware-protocol.md)")


@pytest.mark.parametrize("query,message", [
    ("baud=3000000000", "serial option baud must be in 1..2147483647, got 3000000000"),  # pyserial's OverflowError
    ("retries=1.5", "serial option retries must be a whole number, got '1.5'"),
    ("timeout=fast", "serial option timeout must be a number, got 'fast'"),
])
def test_serial_option_values_out_of_reach_are_named(query, message):
    with pytest.raises(UserError, match=re.escape(message)):
        parse_rig_name(f"serial:/dev/ttyUSB0?{query}")


def test_a_request_may_wait_an_hour_over_its_tries_and_no_more():
    _, options = parse_rig_name("serial:/dev/ttyUSB0?retries=359&timeout=10&reset_timeout=10&abort_limit=100")
    assert (options.retries, options.reset_timeout, options.abort_limit) == (359, 10.0, 100)
    with pytest.raises(UserError, match=r"wait 3610 s for its reply"):
        parse_rig_name("serial:/dev/ttyUSB0?retries=360&timeout=0.25&reset_timeout=10")


def test_the_emulator_ends_the_trial_after_a_fault():
    def frame(data):
        (only,) = P.FrameDecoder().feed(data)
        return only

    rig, task = build("kinematic", CASE, None)
    robot = Emulator(rig, task)
    ask = lambda data: P.decode_message(frame(robot.handle(frame(data))))
    ask(P.Hello(P.VERSION).encode(0))
    reading = ask(P.Reset(P.ResetMode.PLACE, 0.1, 0.2).encode(1))
    assert isinstance(reading, P.Reading) and reading.status == P.TrialStatus.RUNNING
    bad_steer = P.encode_frame(2, P.MessageType.STEER, b"\x00" * 4)  # a payload of the wrong length
    assert ask(bad_steer) == P.Status(P.TrialStatus.FAULT, P.FaultCode.BAD_REQUEST, 0)
    assert ask(P.Steer(0.5).encode(3)) == P.Status(P.TrialStatus.FAULT, P.FaultCode.NO_TRIAL, 0)


def test_a_self_positioning_robot_is_another_experiment_its_port_and_timings_are_not():
    config = Config.defaults(SYSTEM)
    placed = run_identity(TrainArgs(rig="serial:/dev/ttyUSB0"), config)
    assert run_identity(TrainArgs(rig="serial:/dev/ttyACM1?timeout=1&baud=9600"), config) == placed
    assert run_identity(TrainArgs(rig="serial:/dev/ttyUSB0?self_position=0"), config) == placed
    itself = run_identity(TrainArgs(rig="serial:/dev/ttyUSB0?self_position=1"), config)
    assert itself != placed and itself["rig"] == "serial, self-positioned"


def test_a_checkpoint_of_the_other_positioning_is_refused_naming_it(tmp_path):
    config = Config.defaults(SYSTEM)
    placed = run_identity(TrainArgs(rig="serial:/dev/ttyUSB0"), config)
    itself = run_identity(TrainArgs(rig="serial:/dev/ttyUSB0?self_position=1"), config)
    _, learner, rng = setup(SYSTEM, SIZE, CASE, config, SEED)
    checkpoint.save(tmp_path, placed, learner, checkpoint.Progress(rng_state=rng.bit_generator.state))
    with pytest.raises(ValueError, match=re.escape("(differs in rig; one robot positions itself (self_position=1) "
                                                   "and the other does not")):
        checkpoint.load(tmp_path, itself)
    assert checkpoint.load(tmp_path, placed) is not None
    checkpoint.save(tmp_path, dict(placed, rig=["serial"]), learner, checkpoint.Progress(rng_state=rng.bit_generator.state))
    with pytest.raises(ValueError, match=re.escape("(differs in rig); rerun")):  # a damaged file's value
        checkpoint.load(tmp_path, placed)


def test_a_port_that_is_no_device_is_named_as_such(tmp_path, capsys):
    regular, fifo = tmp_path / "robot.txt", tmp_path / "fifo"
    regular.write_text("")
    os.mkfifo(fifo)
    for path, kind in ((regular, "a regular file"), (fifo, "a pipe"), (tmp_path, "a directory")):
        assert main(["train", "--rig", f"serial:{path}", "--trials", "2", "--out", str(tmp_path / "run"),
                     "--no-progress"]) == 2
        assert capsys.readouterr().err == (f"icarl train: error: cannot open serial device {path}: it is {kind}, "
                                           "not a serial device\n")


def test_a_port_that_does_not_open_leaves_no_directory_behind(tmp_path, capsys):
    out = tmp_path / "runs" / "run"
    assert main(["train", "--rig", "serial:/dev/no-such-tty", "--trials", "2", "--out", str(out), "--no-progress"]) == 2
    assert "cannot open serial device /dev/no-such-tty" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # made for the run, and empty
    out.mkdir(parents=True)  # a directory of the user's own stays
    assert main(["train", "--rig", "serial:/dev/no-such-tty", "--trials", "2", "--out", str(out), "--no-progress"]) == 2
    assert out.is_dir()
    analog = tmp_path / "analog"
    assert main(["robot-analog", "--rig", "serial:/dev/no-such-tty", "--runs", "2", "--trials", "10", "--block", "5",
                 "--out", str(analog), "--no-progress"]) == 2
    assert list(analog.iterdir()) == []


def _lost_to_resets_faulted(tmp_path, fault):
    """A run of 8 trials whose robot answers RESETs 3 to 5 with ``fault``,
    abort_limit 3, then the same command against a healthy robot; and the
    uninterrupted run of a robot that answers RESETs 3 and 4 so. Returns
    that run's summary, the error, and the resumed run's summary."""
    link = tmp_path / "robot"

    def args(out: str) -> TrainArgs:
        return TrainArgs(system=SYSTEM, size=SIZE, case=CASE, trials=8, seed=SEED, progress=False,
                         rig=f"serial:{link}?abort_limit=3", out=tmp_path / out)

    with emulator() as em, FaultingProxy(em.device, [3, 4], fault) as proxy:
        link.symlink_to(proxy.device)
        faulted_twice = train(args("want"))
    link.unlink()
    with emulator() as em, FaultingProxy(em.device, [3, 4, 5], fault) as proxy:
        link.symlink_to(proxy.device)
        with pytest.raises(UserError, match=r"3 trials in a row aborted \(abort_limit 3\)") as err:
            train(args("run"))
    link.unlink()
    with emulator() as em:
        em.emulator.link(link)
        resumed = train(args("run"))
    return faulted_twice, str(err.value), resumed


def test_starts_a_robot_cannot_place_stay_aborted_trials_when_it_is_lost(tmp_path):
    """RESETs 3 to 5 answered with POSITIONING_FAILED: the robot is lost,
    but those were starts it cannot place, not an outage. Trials 2 and 3
    stay aborted (replayed, the same starts would meet a robot that cannot
    place them on every resume), the one under way runs again, and the
    resumed run is that of a robot that could not place starts 3 and 4."""
    want, err, resumed = _lost_to_resets_faulted(tmp_path, P.FaultCode.POSITIONING_FAILED)
    assert "could place none of these starts: the 2 before this one stay aborted trials (raise abort_limit" in err
    assert "run again" not in err and "4 finished trials and the learner saved" in err
    assert want["outcomes"][2:4] == ["aborted", "aborted"]
    assert resumed["outcomes"] == want["outcomes"] and resumed["lengths"] == want["lengths"]
    a, b = np.load(tmp_path / "run" / "learner.npz"), np.load(tmp_path / "want" / "learner.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a.files if k != "meta")


def test_a_robot_that_faults_at_every_reset_is_an_outage_run_again(tmp_path):
    """MOTOR faults at RESETs 3 to 5 (an e-stop pressed, a flat battery):
    the aborted trials are the outage and run again on resume, which is
    then the run of a robot that never faulted."""
    _, err, resumed = _lost_to_resets_faulted(tmp_path, P.FaultCode.MOTOR)
    assert "(2 aborted trials before it will be run again)" in err and "could place none" not in err
    healthy = train(TrainArgs(system=SYSTEM, size=SIZE, case=CASE, trials=8, seed=SEED, progress=False,
                              out=tmp_path / "kinematic"))
    assert resumed["outcomes"] == healthy["outcomes"] and resumed["lengths"] == healthy["lengths"]


def test_a_port_where_nothing_answers_says_what_to_check():
    """Nothing answers on the pty: the port, the robot's power, or a robot
    still placing the start of a run stopped a moment ago, whose HELLO
    replies come only after it."""
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    port = os.ttyname(slave)
    try:
        with pytest.raises(UserError) as err:
            serial_rig(port, timeout=0.05, retries=1, reset_timeout=4.0)
    finally:
        os.close(master)
        os.close(slave)
    message = str(err.value)
    assert message.startswith(f"no robot answers on {port} (no HELLO reply after 2 tries of 0.05 s")
    assert message.endswith("answers once it is placed (up to reset_timeout, 4 s): wait, then rerun")


def test_a_link_error_of_termios_reads_as_its_text():
    """A pty closed by the robot's side fails tcdrain with termios.error,
    whose str() is "(5, 'Input/output error')"."""
    import termios

    from hardware.serial_rig import _reason

    assert _reason(termios.error(5, "Input/output error")) == "Input/output error"
    assert _reason(OSError(5, "Input/output error")) == "Input/output error"


def test_the_emulator_does_what_the_protocol_doc_says_where_firmware_could_differ():
    """docs/hardware-protocol.md, section 4: a HELLO leaves a running trial
    running; a frame of a robot-to-host TYPE is BAD_REQUEST and ends it; a
    STOP is answered IDLE with the step."""
    from icarl.robot import InitialConditions

    with emulator() as em, serial_rig(em.device, timeout=0.5) as rig:
        assert rig.reset(InitialConditions(0.0, 0.0)).outcome is Outcome.RUNNING
        assert isinstance(rig._request(P.Hello(P.VERSION), (P.HelloReply,), 0.5), P.HelloReply)
        obs = rig.step(0.0)
        assert (obs.outcome, obs.step) == (Outcome.RUNNING, 1)  # the trial went on
        reply = rig._request(P.Pong(1, 2), (P.Status,), 0.5)
        assert (reply.status, reply.fault) == (P.TrialStatus.FAULT, P.FaultCode.BAD_REQUEST)
        obs = rig.step(0.0)
        assert obs.outcome is Outcome.ABORTED and "NO_TRIAL" in obs.message  # it ended the trial
        assert rig.reset(InitialConditions(0.0, 0.0)).outcome is Outcome.RUNNING
        rig.step(0.0)
        assert rig._request(P.Stop(), (P.Status,), 0.5) == P.Status(P.TrialStatus.IDLE, P.FaultCode.NONE, 1)
