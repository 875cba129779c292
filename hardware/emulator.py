"""``icarl emulate``: a simulated robot behind a real pseudo-terminal.

The emulator is the robot side of ``docs/hardware-protocol.md``: it opens a
pty (``os.openpty``), prints the device path, and answers the host's frames
by driving any rig that ``icarl.rigs.make_rig`` builds (``kinematic``, and
``mujoco`` wherever that rig exists). Each request SEQ is executed once; a
repeated SEQ gets the remembered reply again.

**Fault injection** (seeded, :class:`Faults`) acts on the line as a bad cable
would: requests and replies lost (``drop``), reply bytes corrupted
(``corrupt``), replies sent twice (``duplicate``), replies held back
(``latency`` seconds with probability ``latency_prob``), garbage bytes before a
reply (``garbage``), an over-long frame before a reply (``oversize``), and the
line pulled when the N-th request arrives, unanswered (``disconnect_after``).
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import sys
import threading
import time
import tty
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from hardware import protocol as P
from icarl.config import Config
from icarl.errors import UserError
from icarl.io import path_arg
from icarl.robot import InitialConditions, Observation, Outcome, Rig
from icarl.run import check_seed
from icarl.task import Task

_OUTCOME_STATUS = {
    Outcome.RUNNING: P.TrialStatus.RUNNING,
    Outcome.SUCCESS: P.TrialStatus.SUCCESS,
    Outcome.FAILURE: P.TrialStatus.FAILURE,
}


MAX_LATENCY = 60.0
"""The longest a reply may be held back, seconds."""


@dataclass
class Faults:
    """Seeded line faults; probabilities are per frame."""

    drop: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    latency: float = 0.0
    latency_prob: float = 1.0
    garbage: float = 0.0
    oversize: float = 0.0
    disconnect_after: int = 0
    """Pull the line when this many requests have arrived, the last unanswered (0: never)."""
    faults_after: int = 0
    """Requests served cleanly before any fault applies (lets the handshake through)."""
    seed: int = 0

    def validate(self) -> None:
        for name in ("drop", "corrupt", "duplicate", "latency_prob", "garbage", "oversize"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise UserError(f"--{name.replace('_', '-')} must be a probability in [0, 1]")
        for name in ("latency", "disconnect_after", "faults_after"):
            value = getattr(self, name)
            if not value >= 0:  # NaN too
                raise UserError(f"--{name.replace('_', '-')} must be non-negative, got {value}")
        if not self.latency <= MAX_LATENCY:
            raise UserError(f"--latency must be at most {MAX_LATENCY:.0f} s, got {self.latency}")
        check_seed(self.seed, "--fault-seed")


@dataclass
class EmulatorStats:
    requests: int = 0
    executed: int = 0
    repeats_served: int = 0
    requests_dropped: int = 0
    rejected_frames: int = 0
    replies: int = 0
    replies_dropped: int = 0
    replies_corrupted: int = 0
    replies_duplicated: int = 0
    replies_delayed: int = 0
    garbage_bursts: int = 0
    oversize_frames: int = 0
    disconnected: bool = False

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class Emulator:
    """A robot on a pty; see the module docstring."""

    def __init__(self, rig: Rig, task: Task, faults: Faults | None = None, *, seed: int = 0,
                 version: int = P.VERSION, realtime: bool = False, record: bool = False) -> None:
        self.rig = rig
        self.task = task
        self.faults = faults or Faults()
        self.faults.validate()
        self.version = version
        self.realtime = realtime
        self.stats = EmulatorStats()
        self.sent: dict[int, bytes] | None = {} if record else None
        """With ``record``: the clean reply frame last made for each SEQ (soak checks)."""
        self._fault_rng = np.random.default_rng(self.faults.seed)
        self._position_rng = np.random.default_rng(seed)  # RESET mode 1 draws
        self._decoder = P.FrameDecoder()
        self._last_seq: int | None = None
        self._last_reply = b""
        self._running = False
        self._step = 0
        self._clock0 = time.monotonic()
        self._last_steer = 0.0
        self._stop = threading.Event()
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: a binary line
        self.device = os.ttyname(self._slave)
        self._link: Path | None = None

    def link(self, path: str | Path) -> None:
        """Make ``path`` a symlink to the device (replaced atomically), so a
        restarted emulator keeps the name the host was given."""
        path = Path(path)
        if path.exists() and not path.is_symlink():
            raise FileExistsError(f"{path} exists and is not a symlink; not replacing it")
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(self.device)
        os.replace(tmp, path)
        self._link = path

    # -- serving ------------------------------------------------------------

    def serve(self) -> None:
        """Answer frames until :meth:`stop` or a fault-injected disconnect."""
        try:
            while not self._stop.is_set() and not self.stats.disconnected:
                ready, _, _ = select.select([self.master], [], [], 0.05)
                if not ready:
                    continue
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    continue  # no host has the port open right now
                for frame in self._decoder.feed(data):
                    self._receive(frame)
                    if self.stats.disconnected:
                        break
                self.stats.rejected_frames = self._decoder.rejected
        finally:
            if self.stats.disconnected:
                self.close()

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        # Only our own link: another emulator started since may have taken the
        # name. Before the pty is closed, so no new one can have its number yet.
        if self._link is not None and self._link.is_symlink() and os.readlink(self._link) == self.device:
            self._link.unlink(missing_ok=True)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.master = self._slave = -1

    def _receive(self, frame: P.Frame) -> None:
        self.stats.requests += 1
        f = self.faults
        if f.disconnect_after and self.stats.requests >= f.disconnect_after:
            self.stats.disconnected = True
            return
        if self.stats.requests <= f.faults_after:
            f = Faults()  # clean line for now
        if f.drop and self._fault_rng.random() < f.drop:
            self.stats.requests_dropped += 1
            return
        # HELLO opens a session and is always executed: a new host starts its
        # SEQ again from 0, which must not be taken for a repeat
        if frame.seq == self._last_seq and frame.type != P.MessageType.HELLO:
            self.stats.repeats_served += 1
            self._send(self._last_reply, f)
            return
        reply = self.handle(frame)
        self._last_seq, self._last_reply = frame.seq, reply
        if self.sent is not None:
            self.sent[frame.seq] = reply
        self._send(reply, f)

    def handle(self, frame: P.Frame) -> bytes:
        """Execute one new request; return the reply frame."""
        self.stats.executed += 1
        try:
            msg = P.decode_message(frame)
        except P.ProtocolError:  # the trial, if any, is over after a FAULT (protocol section 4)
            self._running = False
            return self._status(P.TrialStatus.FAULT, P.FaultCode.BAD_REQUEST).encode(frame.seq)
        if isinstance(msg, P.Hello):
            period_us = round(self.task.config.control_period * 1e6)
            return P.HelloReply(self.version, period_us, self.task.config.max_steps).encode(frame.seq)
        if isinstance(msg, P.Ping):
            return P.Pong(msg.nonce, self._timestamp()).encode(frame.seq)
        if isinstance(msg, P.Stop):
            self._running = False
            return P.Status(P.TrialStatus.IDLE, P.FaultCode.NONE, self._step).encode(frame.seq)
        if isinstance(msg, P.Reset):
            if msg.mode == P.ResetMode.SELF_POSITION:
                initial = self.task.sample_initial(self._position_rng)
            elif msg.mode != P.ResetMode.PLACE:
                self._running = False
                return self._status(P.TrialStatus.FAULT, P.FaultCode.BAD_REQUEST).encode(frame.seq)
            elif math.isfinite(msg.hitch_angle) and math.isfinite(msg.goal_angle):
                initial = InitialConditions(msg.hitch_angle, msg.goal_angle)
            else:
                self._running = False
                return self._status(P.TrialStatus.FAULT, P.FaultCode.POSITIONING_FAILED).encode(frame.seq)
            self._step = 0
            self._last_steer = time.monotonic()
            return self._reading(self._call(self.rig.reset, initial)).encode(frame.seq)
        if isinstance(msg, P.Steer):
            if not self._running:
                return self._status(P.TrialStatus.FAULT, P.FaultCode.NO_TRIAL).encode(frame.seq)
            if self.realtime:
                time.sleep(max(0.0, self._last_steer + self.task.config.control_period - time.monotonic()))
                self._last_steer = time.monotonic()
            return self._reading(self._call(self.rig.step, msg.steering_angle)).encode(frame.seq)
        # a robot-to-host type sent to the robot
        self._running = False
        return self._status(P.TrialStatus.FAULT, P.FaultCode.BAD_REQUEST).encode(frame.seq)

    def _call(self, fn, arg) -> Observation | None:
        try:
            obs = fn(arg)
        except Exception:  # the simulated robot broke: report a fault, keep serving
            return None
        return obs

    def _reading(self, obs: Observation | None) -> P.Message:
        if obs is None or obs.outcome is Outcome.ABORTED or not (
                math.isfinite(obs.hitch_angle) and math.isfinite(obs.goal_angle)):
            self._running = False
            return self._status(P.TrialStatus.FAULT, P.FaultCode.SENSOR)
        self._step = obs.step
        self._running = not obs.outcome.ended
        return P.Reading(obs.step, self._timestamp(), obs.hitch_angle, obs.goal_angle,
                         _OUTCOME_STATUS[obs.outcome])

    def _status(self, status: P.TrialStatus, fault: P.FaultCode) -> P.Status:
        return P.Status(status, fault, self._step)

    def _timestamp(self) -> int:
        return int((time.monotonic() - self._clock0) * 1000) % (1 << 32)

    def _send(self, reply: bytes, f: Faults) -> None:
        rng = self._fault_rng
        out = bytearray()
        if f.garbage and rng.random() < f.garbage:
            self.stats.garbage_bursts += 1
            out += rng.integers(0, 256, int(rng.integers(1, 24)), dtype=np.uint8).tobytes()
        if f.oversize and rng.random() < f.oversize:
            self.stats.oversize_frames += 1
            body = P.HEADER.pack(P.START, P.MAX_PAYLOAD + 1, 0, P.MessageType.READING) + bytes(P.MAX_PAYLOAD + 1)
            out += body + P.TRAILER.pack(P.crc16(body[2:]))
        self.stats.replies += 1
        if f.drop and rng.random() < f.drop:
            self.stats.replies_dropped += 1
        else:
            frame = bytearray(reply)
            if f.corrupt and rng.random() < f.corrupt:
                self.stats.replies_corrupted += 1
                bit = int(rng.integers(0, 8 * len(frame)))
                frame[bit // 8] ^= 1 << (bit % 8)
            out += frame
            if f.duplicate and rng.random() < f.duplicate:
                self.stats.replies_duplicated += 1
                out += reply
        if f.latency and rng.random() < f.latency_prob:
            self.stats.replies_delayed += 1
            if self._stop.wait(f.latency):
                return  # stopped while holding the reply back: a stop is not held up by it
        if out:
            try:
                os.write(self.master, bytes(out))
            except OSError:
                pass


class EmulatorThread:
    """An emulator served from a background thread (tests, soak script)."""

    def __init__(self, emulator: Emulator) -> None:
        self.emulator = emulator
        self._thread = threading.Thread(target=emulator.serve, name="icarl-emulator", daemon=True)
        self._thread.start()

    @property
    def device(self) -> str:
        return self.emulator.device

    def close(self) -> None:
        self.emulator.stop()
        self._thread.join(timeout=5)
        if self._thread.is_alive():  # closing its fds would leave it on numbers a new fd may take
            raise RuntimeError("the emulator thread did not stop within 5 s")
        self.emulator.close()

    def __enter__(self) -> "EmulatorThread":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def build(rig_name: str, case: int, config_path: Path | None, system: str = "indexed") -> tuple[Rig, Task]:
    """The simulated robot: any rig ``make_rig`` knows, except a serial one."""
    from icarl.rigs import make_rig

    if rig_name.startswith("serial:"):
        raise UserError("the emulator serves a simulated rig; a serial rig cannot be emulated")
    if rig_name not in ("kinematic", "mujoco"):
        raise UserError(f"unknown rig {rig_name!r}: the emulator serves kinematic or mujoco")
    if case not in (1, 2):
        raise UserError(f"unknown case {case}: choose 1 or 2")
    config = Config.load(config_path, system)
    task = Task.for_case(case, config.task)
    return make_rig(rig_name, task, config), task


# -- the command ----------------------------------------------------------------


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("emulate", help="serve a simulated robot over a pseudo-terminal",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", default="kinematic", help="simulated rig to serve (default kinematic)")
    p.add_argument("--case", type=int, default=1, help="simulation case the robot judges, 1 or 2 (default 1)")
    p.add_argument("--config", type=path_arg, help="TOML config (its task and rig tables are used)")
    p.add_argument("--seed", type=int, default=0, help="seed of self-positioning draws (default 0)")
    p.add_argument("--link", type=path_arg, help="also make this path a symlink to the device (stable name across restarts)")
    p.add_argument("--realtime", action="store_true", help="take one control period per STEER, as a real robot")
    p.add_argument("--protocol-version", type=int, default=P.VERSION, help=argparse.SUPPRESS)
    g = p.add_argument_group("fault injection (seeded)")
    d = Faults()
    for name in ("drop", "corrupt", "duplicate", "garbage", "oversize"):
        g.add_argument(f"--{name}", type=float, default=getattr(d, name), metavar="P",
                       help=f"probability per frame of {name} (default 0)")
    g.add_argument("--latency", type=float, default=0.0, metavar="S", help="seconds a reply is held back")
    g.add_argument("--latency-prob", type=float, default=1.0, metavar="P", help="probability a reply is held back (default 1)")
    g.add_argument("--disconnect-after", type=int, default=0, metavar="N", help="pull the line when the Nth request arrives, unanswered (0: never)")
    g.add_argument("--faults-after", type=int, default=0, metavar="N", help="first N requests are served cleanly (default 0)")
    g.add_argument("--fault-seed", type=int, default=0, help="seed of the fault draws (default 0)")
    p.set_defaults(handler=run_command)


def run_command(ns: argparse.Namespace) -> int:
    faults = Faults(drop=ns.drop, corrupt=ns.corrupt, duplicate=ns.duplicate, latency=ns.latency,
                    latency_prob=ns.latency_prob, garbage=ns.garbage, oversize=ns.oversize,
                    disconnect_after=ns.disconnect_after, faults_after=ns.faults_after,
                    seed=ns.fault_seed)
    faults.validate()
    check_seed(ns.seed)
    if not 0 <= ns.protocol_version <= 255:  # one byte on the line
        raise UserError(f"--protocol-version must be in 0..255, got {ns.protocol_version}")
    rig, task = build(ns.rig, ns.case, ns.config)
    emulator = Emulator(rig, task, faults, seed=ns.seed, version=ns.protocol_version, realtime=ns.realtime)
    name = emulator.device
    if ns.link is not None:
        try:
            emulator.link(ns.link)
        except OSError as err:
            emulator.close()
            raise UserError(f"cannot create link {ns.link}: {err.strerror or err}") from None
        name = f"{ns.link} -> {emulator.device}"
    # SIGTERM stops serving like Ctrl-C does, so the link is removed
    signal.signal(signal.SIGTERM, lambda *_: emulator.stop())
    print(f"icarl emulate: {ns.rig} robot, case {ns.case}, on {name}", flush=True)
    try:
        emulator.serve()
    except KeyboardInterrupt:
        pass
    finally:
        emulator.close()
        rig.close()
    s = emulator.stats
    why = f"line pulled after {s.requests} requests" if s.disconnected else "stopped"
    print(f"icarl emulate: {why}; {s.requests} requests ({s.requests_dropped} dropped), {s.replies} replies "
          f"({s.replies_dropped} dropped, {s.replies_corrupted} corrupted, {s.replies_duplicated} duplicated)",
          file=sys.stderr, flush=True)
    return 0
