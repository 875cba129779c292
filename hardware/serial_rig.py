"""``SerialRig``: the robot interface over a serial line (pyserial).

Speaks ``docs/hardware-protocol.md`` as the host: HELLO on open, RESET per
trial, one STEER per step, STOP on close. Each request is retransmitted with
the same sequence number after a timeout, up to ``retries`` times; if no valid
reply came the trial is returned as :attr:`Outcome.ABORTED` (the trial loop
then leaves the learner untouched). Replies are accepted only with the SEQ of
the request awaited, so stale and duplicate frames are dropped; frames with a
bad CRC or length never get past :class:`hardware.protocol.FrameDecoder`.

An I/O error on the port, ``abort_limit`` trials in a row aborted with no
usable reading between them (a robot gone quiet or faulting at every RESET,
not a lossy line: a STATUS fault reply is no reading), or a run's
last trials aborted and no answer to a PING after them
(:meth:`SerialRig.confirm_alive`) raises :class:`icarl.robot.RigDisconnected`:
the run is saved and can be resumed.

The rig name is ``serial:PORT[?key=value&...]`` with keys ``timeout``
(seconds, default 0.25), ``reset_timeout`` (10), ``retries`` (3), ``baud``
(115200), ``abort_limit`` (3) and ``self_position`` (0 or 1).
"""

from __future__ import annotations

import collections
import enum
import math
import os
import stat
import time
import urllib.parse
from dataclasses import dataclass, field, fields

import numpy as np
import serial

try:  # termios.error (tcdrain on a hung-up tty) is not an OSError
    from termios import error as _TermiosError
except ImportError:  # not POSIX
    _TermiosError = OSError

from hardware import protocol as P
from icarl.errors import UserError
from icarl.robot import InitialConditions, Observation, Outcome, Pose, Rig, RigDisconnected
from icarl.task import Task

_LINK_ERRORS = (serial.SerialException, OSError, _TermiosError)

_STATUS_OUTCOME = {
    P.TrialStatus.RUNNING: Outcome.RUNNING,
    P.TrialStatus.SUCCESS: Outcome.SUCCESS,
    P.TrialStatus.FAILURE: Outcome.FAILURE,
}


BOUND_MARGIN_DEG = 5.0
"""How far past (or short of) the task's failure bounds, degrees, a start's
reading must be for the robot's judgement of it to count as another case's:
a real robot's limit switch and angle sensors need not agree to the degree."""


MAX_ANGLE = float(np.float32(math.pi))
"""The largest angle a reading may hold: pi as single precision rounds it,
up (firmware may compute in float; an AVR board's double is a float)."""
MAX_BAUD = 2**31 - 1
"""The fastest baud rate a port is asked for (the termios call takes a C int)."""
MAX_WAIT = 3600.0
"""The longest a request may wait for its reply, seconds, over all its
tries ((``retries`` + 1) x its timeout): past it a silent robot holds a run
up for good."""
MAX_ABORT_LIMIT = 100
"""The most aborted trials in a row before a robot counts as lost."""


@dataclass
class SerialOptions:
    """Host-side link settings (``docs/hardware-protocol.md`` section 5)."""

    timeout: float = 0.25
    reset_timeout: float = 10.0
    retries: int = 3
    baud: int = 115200
    abort_limit: int = 3
    self_position: bool = False


@dataclass
class LinkStats:
    """What the host saw on the line."""

    requests: int = 0
    retransmissions: int = 0
    replies_accepted: int = 0
    stale_or_duplicate: int = 0
    protocol_errors: int = 0
    aborted_trials: int = 0
    decoder: P.FrameDecoder = field(default_factory=P.FrameDecoder, repr=False)

    def as_dict(self) -> dict[str, int]:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "decoder"}
        d.update(crc_errors=self.decoder.crc_errors, too_long=self.decoder.too_long,
                 skipped_bytes=self.decoder.skipped_bytes)
        return d


def parse_rig_name(name: str) -> tuple[str, SerialOptions]:
    """Split ``serial:PORT?key=value`` into the port and the options."""
    port, _, query = name[len("serial:"):].partition("?")
    if not name.startswith("serial:") or not port:
        raise UserError(f"serial rig must be named serial:PORT (e.g. serial:/dev/ttyUSB0), got {name!r}")
    options = SerialOptions()
    try:
        fields = urllib.parse.parse_qs(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:  # a field without "=", or an empty one (a doubled or trailing &)
        raise UserError(f"serial options must look like key=value&key=value (e.g. timeout=0.5&retries=5), "
                        f"got {query!r}") from None
    for key, values in fields.items():
        if key not in SerialOptions.__dataclass_fields__:
            raise UserError(f"unknown serial option {key!r}: choose from {', '.join(SerialOptions.__dataclass_fields__)}")
        if len(values) > 1:
            raise UserError(f"serial option {key} is given {len(values)} times ({', '.join(values)}): give it once")
        kind = type(getattr(options, key))
        try:
            value = float(values[-1]) if kind is float else int(values[-1])
        except ValueError:
            what = "a number" if kind is float else "a whole number"
            raise UserError(f"serial option {key} must be {what}, got {values[-1]!r}") from None
        if kind is bool:
            if value not in (0, 1):
                raise UserError(f"serial option {key} must be 0 or 1, got {values[-1]!r}")
            value = bool(value)
        setattr(options, key, value)
    if not (0 < options.timeout < math.inf and 0 < options.reset_timeout < math.inf):
        raise UserError("serial timeouts must be positive and finite")
    if options.retries < 0:
        raise UserError(f"serial option retries must be at least 0, got {options.retries}")
    longest = (options.retries + 1) * max(options.timeout, options.reset_timeout)
    if longest > MAX_WAIT:
        raise UserError(f"serial options let one request wait {longest:g} s for its reply ((retries + 1) x "
                        f"reset_timeout or timeout): at most {MAX_WAIT:.0f} s")
    if not 1 <= options.abort_limit <= MAX_ABORT_LIMIT:
        raise UserError(f"serial option abort_limit must be in 1..{MAX_ABORT_LIMIT}, got {options.abort_limit}")
    if not 1 <= options.baud <= MAX_BAUD:
        raise UserError(f"serial option baud must be in 1..{MAX_BAUD}, got {options.baud}")
    return port, options


class SerialRig(Rig):
    """A robot on a serial port; see the module docstring."""

    def __init__(self, task: Task, port: str, options: SerialOptions | None = None) -> None:
        self.task = task
        self.port_name = port
        self.options = options or SerialOptions()
        self.stats = LinkStats()
        self._seq = 0
        self._step = 0
        self._aborts_in_a_row = 0
        self._unplaceable_in_a_row = 0  # of those, RESETs answered with POSITIONING_FAILED
        tc = task.config
        reach = 2.0 * abs(tc.speed) * tc.control_period  # the most a step can cover, with a margin
        self._soonest_success = math.floor((tc.start_distance - tc.goal_radius) / reach) if reach > 0 else 0
        self._ended = True
        self.last_frame: P.Frame | None = None
        """The last reply frame accepted (for soak checks)."""
        self._pending: collections.deque[P.Frame] = collections.deque()
        kind = _not_a_device(port)
        if kind:  # pyserial would name only the ioctl that failed on it
            raise UserError(f"cannot open serial device {port}: it is {kind}, not a serial device")
        try:
            self._port = serial.Serial(port, self.options.baud, timeout=0.02, write_timeout=1.0, exclusive=True)
        except serial.SerialException as err:
            raise UserError(f"cannot open serial device {port}: {_reason(err)}") from None
        except ValueError as err:
            raise UserError(f"bad serial settings for {port}: {err}") from None
        try:
            self._handshake()
        except RigDisconnected as err:
            self._port.close()
            raise UserError(str(err)) from None
        except BaseException:
            self._port.close()
            raise

    # -- the robot interface ---------------------------------------------

    def reset(self, initial: InitialConditions) -> Observation:
        mode = P.ResetMode.SELF_POSITION if self.options.self_position else P.ResetMode.PLACE
        hitch, goal = (0.0, 0.0) if self.options.self_position else (initial.hitch_angle, initial.goal_angle)
        self._step = 0
        self._ended = False
        reply = self._request(P.Reset(mode, hitch, goal), (P.Reading, P.Status), self.options.reset_timeout)
        return self._observe(reply, "reset")

    def step(self, steering_angle: float) -> Observation:
        if self._ended:
            raise RuntimeError("step() after the trial ended; call reset() first")
        reply = self._request(P.Steer(float(steering_angle)), (P.Reading, P.Status), self.options.timeout)
        self._step += 1
        return self._observe(reply, "steer")

    def pose(self) -> Pose:
        raise NotImplementedError("the serial robot reports no ground-truth pose (protocol v1)")

    def ping(self, nonce: int = 0, timeout: float | None = None) -> int:
        """Round trip a PING (each try waiting ``timeout``, by default the
        link's); return the robot's timestamp (ms)."""
        reply = self._request(P.Ping(nonce), (P.Pong,), self.options.timeout if timeout is None else timeout)
        if reply is None:
            raise RigDisconnected(f"robot on {self.port_name} does not answer PING")
        if reply.nonce != nonce:
            raise RigDisconnected(f"robot on {self.port_name} answered PING with the wrong nonce")
        return reply.timestamp_ms

    def confirm_alive(self) -> None:
        """A robot that aborted the last trials (short of ``abort_limit``)
        and no longer answers PING is lost. The PING waits as long as a
        RESET does: the last abort may be a positioning that overran, still
        going on."""
        if self._aborts_in_a_row:
            self.ping(timeout=max(self.options.timeout, self.options.reset_timeout))

    def close(self) -> None:
        if not self._port.is_open:
            return
        try:
            self._request(P.Stop(), (P.Status,), self.options.timeout, tries=1)
        except RigDisconnected:
            pass
        finally:
            self._port.close()

    # -- internals --------------------------------------------------------

    def _handshake(self) -> None:
        reply = self._request(P.Hello(P.VERSION), (P.HelloReply, P.Status), self.options.timeout)
        if reply is None:
            if self.stats.protocol_errors:
                raise UserError(f"the robot on {self.port_name} answers HELLO, but not with a HELLO_REPLY or STATUS "
                                f"this host can read ({self._rejections()}): does it speak protocol version "
                                f"{P.VERSION}?")
            d = self.stats.decoder
            if d.crc_errors or d.too_long or d.skipped_bytes or self.stats.stale_or_duplicate:
                # The usual faults of a first firmware, or a wrong baud rate: not silence.
                raise UserError(f"the robot on {self.port_name} sends, but no HELLO reply this host can accept "
                                f"after {self.options.retries + 1} tries ({self._rejections()}, {d.skipped_bytes} "
                                f"bytes outside frames): check the baud rate ({self.options.baud}), the CRC and "
                                "that each reply carries its request's SEQ (docs/hardware-protocol.md)")
            raise UserError(f"no robot answers on {self.port_name} (no HELLO reply after "
                            f"{self.options.retries + 1} tries of {self.options.timeout} s; {self._rejections()}): "
                            "check the port and that the robot is on; one still placing a start for a run "
                            f"stopped just now answers once it is placed (up to reset_timeout, "
                            f"{self.options.reset_timeout:g} s): wait, then rerun")
        if isinstance(reply, P.Status):
            raise UserError(f"robot on {self.port_name} refused HELLO({P.VERSION}): "
                            f"{_name(P.TrialStatus, reply.status)} with fault {_name(P.FaultCode, reply.fault)}")
        if reply.version != P.VERSION:
            raise UserError(self._version_mismatch(reply.version))
        period_us = round(self.task.config.control_period * 1e6)
        if reply.control_period_us != period_us:
            raise UserError(f"robot on {self.port_name} has a control period of {reply.control_period_us} us, "
                            f"the task's is {period_us} us")
        if reply.max_steps != self.task.config.max_steps:
            raise UserError(f"robot on {self.port_name} caps trials at {reply.max_steps} steps, "
                            f"the task at {self.task.config.max_steps}")

    def _version_mismatch(self, version: int) -> str:
        return f"robot on {self.port_name} speaks protocol version {version}, this host speaks version {P.VERSION}"

    def _observe(self, reply: P.Message | None, what: str) -> Observation:
        if reply is None:
            return self._abort(f"no valid reply to {what} after {self.options.retries + 1} tries "
                               f"(timeout {self._timeout_for(what)} s; {self._rejections()})")
        if isinstance(reply, P.Status):
            return self._abort(f"robot reported {_name(P.TrialStatus, reply.status)} "
                               f"with fault {_name(P.FaultCode, reply.fault)} on {what}",
                               unplaceable=what == "reset" and reply.fault == P.FaultCode.POSITIONING_FAILED)
        if reply.step != self._step:
            return self._abort(f"robot reported step {reply.step} on {what}, expected {self._step}")
        if reply.status not in _STATUS_OUTCOME:
            return self._abort(f"robot sent an unusable reading (status {reply.status}) on {what}")
        if not (math.isfinite(reply.hitch_angle) and math.isfinite(reply.goal_angle)):
            return self._abort(f"robot sent a reading that is not finite on {what} (hitch {reply.hitch_angle!r}, "
                               f"goal {reply.goal_angle!r} rad)")
        if not (abs(reply.hitch_angle) <= MAX_ANGLE and abs(reply.goal_angle) <= MAX_ANGLE):
            # a learner fed one would move its input maps by as much, for good
            return self._abort(f"robot sent angles outside [-pi, pi] on {what} (hitch {reply.hitch_angle!r}, "
                               f"goal {reply.goal_angle!r} rad)")
        outcome = _STATUS_OUTCOME[P.TrialStatus(reply.status)]
        if outcome is Outcome.RUNNING and reply.step >= self.task.config.max_steps:
            # the handshake agreed on the cap; a robot that runs past it would have the learner learn from it
            return self._abort(f"robot reported RUNNING at step {reply.step} on {what}, the task's cap is "
                               f"{self.task.config.max_steps} steps")
        if outcome is Outcome.SUCCESS and reply.step < self._soonest_success and not self.options.self_position:
            # a stuck goal detector: the learner would learn a success it never drove (a robot
            # that places itself may start nearer: protocol section 2)
            return self._abort(f"robot reported SUCCESS at step {reply.step} on {what}: from the start, "
                               f"{self.task.config.start_distance - self.task.config.goal_radius:g} in outside "
                               f"the goal radius, even twice the task's speed needs {self._soonest_success} steps")
        self._check_bounds(reply, outcome)
        self._aborts_in_a_row = self._unplaceable_in_a_row = 0
        self._ended = outcome.ended
        return Observation(reply.hitch_angle, reply.goal_angle, reply.step, outcome)

    def _check_bounds(self, reply: P.Reading, outcome: Outcome) -> None:
        """Stop the run if the robot plainly judges its start by other bounds
        than the task's (it was started for another case, or another
        config): a start that fails well inside the task's bounds, or runs
        well outside them. The handshake cannot check the bounds, which
        protocol v1 does not carry. Only the start (step 0) is checked: there
        the reading is the fresh pose the host asked for (or the robot chose),
        far from the bounds; later readings may lag the robot's judgement
        (sensor latency) or stray from it (noise) by more than the margin."""
        if reply.step != 0:
            return
        t, margin = self.task, math.radians(BOUND_MARGIN_DEG)
        hitch, goal = abs(reply.hitch_angle), abs(reply.goal_angle)
        inside = hitch < t.hitch_limit - margin and goal < t.goal_limit - margin
        outside = hitch > t.hitch_limit + margin or goal > t.goal_limit + margin
        if (outcome is Outcome.FAILURE and inside) or (outcome is Outcome.RUNNING and outside):
            goal_bound = "none" if math.isinf(t.goal_limit) else f"+-{math.degrees(t.goal_limit):g} deg"
            raise UserError(
                f"robot on {self.port_name} reported {outcome.name} at step {reply.step} with hitch "
                f"{math.degrees(reply.hitch_angle):.1f} deg and goal {math.degrees(reply.goal_angle):.1f} deg, "
                f"against this task's case {t.case.number} bounds (hitch +-{math.degrees(t.hitch_limit):g} deg, "
                f"goal {goal_bound}): is the robot set up for another case?")

    def _abort(self, message: str, unplaceable: bool = False) -> Observation:
        """Abort the trial; ``unplaceable``: a RESET answered with
        POSITIONING_FAILED. ``abort_limit`` aborts in a row lose the robot,
        and the trials aborted before the one under way are that outage, run
        again on resume; unless the robot could place none of their starts:
        then they were starts it cannot place, not an outage, and stay
        aborted trials of the run (run again, the same starts would meet a
        robot that cannot place them on every resume)."""
        self.stats.aborted_trials += 1
        self._aborts_in_a_row += 1
        self._unplaceable_in_a_row += unplaceable
        self._ended = True
        if self._aborts_in_a_row >= self.options.abort_limit:
            keep = self._unplaceable_in_a_row == self._aborts_in_a_row
            hint = (f"; it could place none of these starts: the {self._aborts_in_a_row - 1} before this one stay "
                    "aborted trials (raise abort_limit for a robot that cannot place some starts)"
                    if keep and self._aborts_in_a_row > 1 else "")
            raise RigDisconnected(f"robot on {self.port_name} lost: {self._aborts_in_a_row} trials in a row "
                                  f"aborted (abort_limit {self.options.abort_limit}), last: {message}{hint}",
                                  replay=not keep)
        return Observation(math.nan, math.nan, self._step, Outcome.ABORTED, message)

    def _timeout_for(self, what: str) -> float:
        return self.options.reset_timeout if what == "reset" else self.options.timeout

    def _rejections(self) -> str:
        d = self.stats.decoder
        return (f"{d.crc_errors} CRC errors, {d.too_long} over-long frames, "
                f"{self.stats.stale_or_duplicate} stale/duplicate, "
                f"{self.stats.protocol_errors} of the wrong type or length so far")

    def _request(self, msg: P.Message, expect: tuple[type[P.Message], ...], timeout: float,
                 tries: int | None = None) -> P.Message | None:
        """Send ``msg`` and wait for its reply, retransmitting after each
        timeout; ``None`` when every try timed out."""
        seq = self._seq
        self._seq = (self._seq + 1) % P.SEQ_MODULUS
        frame = msg.encode(seq)
        self.stats.requests += 1
        self._discard_unasked()
        for attempt in range((self.options.retries + 1) if tries is None else tries):
            if attempt:
                self.stats.retransmissions += 1
            self._write(frame)
            reply = self._await(seq, expect, time.monotonic() + timeout)
            if reply is not None:
                self.stats.replies_accepted += 1
                return reply
        return None

    def _discard_unasked(self) -> None:
        """Drop what has arrived before a new request is sent, whole frames
        and the start of one: the robot never speaks unasked, so none of it
        can be this request's reply, even with its SEQ (a robot that sent
        it ahead would have the host take a trial's end it never drove)."""
        self._pending.extend(self.stats.decoder.feed(self._read_waiting()))
        self.stats.stale_or_duplicate += len(self._pending)
        self._pending.clear()
        self.stats.decoder.discard_partial()

    def _await(self, seq: int, expect: tuple[type[P.Message], ...], deadline: float) -> P.Message | None:
        # the port's read timeout (20 ms) bounds how late a deadline is noticed
        while True:
            while self._pending:
                frame = self._pending.popleft()
                if frame.seq != seq:
                    self.stats.stale_or_duplicate += 1
                    continue
                try:
                    reply = P.decode_message(frame)
                except P.ProtocolError:
                    version = P.hello_version(frame)
                    if P.HelloReply in expect and version is not None and version != P.VERSION:
                        # another version's HELLO_REPLY may be laid out otherwise; its byte 0 is the version
                        raise UserError(self._version_mismatch(version)) from None
                    self.stats.protocol_errors += 1
                    continue
                if not isinstance(reply, expect):
                    self.stats.protocol_errors += 1
                    continue
                # the first valid reply wins; later copies of this SEQ are stale
                self.last_frame = frame
                return reply
            if time.monotonic() >= deadline:
                return None
            self._pending.extend(self.stats.decoder.feed(self._read()))

    def _read(self) -> bytes:
        try:
            waiting = self._port.in_waiting
            return self._port.read(max(1, waiting))
        except _LINK_ERRORS as err:
            raise RigDisconnected(f"serial link to {self.port_name} lost: {_reason(err)}") from None

    def _read_waiting(self) -> bytes:
        """What the port holds now, without waiting for more."""
        try:
            waiting = self._port.in_waiting
            return self._port.read(waiting) if waiting else b""
        except _LINK_ERRORS as err:
            raise RigDisconnected(f"serial link to {self.port_name} lost: {_reason(err)}") from None

    def _write(self, frame: bytes) -> None:
        try:
            self._port.write(frame)
            self._port.flush()
        except _LINK_ERRORS as err:
            raise RigDisconnected(f"serial link to {self.port_name} lost: {_reason(err)}") from None


def _name(codes: type[enum.IntEnum], value: int) -> str:
    """A code's name, or the number if this host does not know it."""
    try:
        return codes(value).name
    except ValueError:
        return str(value)


def _not_a_device(port: str) -> str | None:
    """What ``port`` is, if it exists and is no character device ("a
    directory", ...); ``None`` for a device, or a name that is not a path."""
    try:
        mode = os.stat(port).st_mode
    except (OSError, ValueError):
        return None
    if stat.S_ISCHR(mode):
        return None
    return ("a directory" if stat.S_ISDIR(mode) else "a regular file" if stat.S_ISREG(mode)
            else "a pipe" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "no character device")


def _reason(err: Exception) -> str:
    if len(err.args) == 2 and isinstance(err.args[0], int) and isinstance(err.args[1], str):
        text = err.args[1]  # termios.error's (errno, text) shows as "(5, 'Input/output error')"
    else:
        text = str(err)
    if "could not exclusively lock" in text.lower() or "resource temporarily unavailable" in text.lower():
        return "device is busy (another program has it open)"
    if "No such file" in text:
        return "no such device"
    return text
