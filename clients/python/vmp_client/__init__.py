"""A host for vmp's own motion-platform protocol, revision 4 (``protocol/vmp.md``).

Standard library only. One :class:`Client` per connection (UDP or TCP); it does the address
validation round trip and keeps the proof alive (§2.1), numbers the messages, matches every
answer to its request, turns refusals into exceptions named as in the spec (§5.3), and hands
the subscription stream to a callback or an iterator::

    import math, time, vmp_client

    with vmp_client.Client.udp("127.0.0.1", 7400) as c:
        d = c.describe()
        c.engage(wait=True)
        for k in range(100):
            c.pose([0, 0, 0.02 * math.sin(2 * math.pi * k / 100), 0, 0, 0])
            time.sleep(0.01)
        print(c.poll().pose)
        c.park(wait=True)
"""

import queue
import socket
import struct
import threading
import time

__all__ = [
    "Client", "Feedback", "Actuator", "Description", "ActuatorDescription",
    "VmpError", "Timeout", "Unreachable", "ConnectionClosed", "FaultLatched", "ERRORS",
    "STATES", "FAULTS",
]

VERSION = 1
MAGIC = b"VM"
T_TARGETS, T_POSE, T_ENGAGE, T_PARK, T_RESET = 0x01, 0x02, 0x03, 0x04, 0x05
T_SUBSCRIBE, T_UNSUBSCRIBE, T_DESCRIBE, T_POLL, T_VALIDATE = 0x06, 0x07, 0x08, 0x09, 0x0A
T_FEEDBACK, T_DESCRIPTION, T_ERROR, T_CHALLENGE = 0x81, 0x82, 0x83, 0x84

#: Feedback state codes (§5.1).
STATES = {0: "parked", 1: "engaging", 2: "engaged", 3: "parking", 4: "fault"}
#: Latched fault bits (§6.4).
FAULTS = {0x01: "WATCHDOG", 0x02: "OUT_OF_REACH", 0x04: "STEP_TOO_LARGE", 0x08: "NOT_FINITE",
          0x10: "HOST_LOST"}
F_COMMANDER, F_STREAMED, F_SHUTTING_DOWN = 0x01, 0x02, 0x04
#: The lifetime a description of revision 2 or 3 implies (§5.2).
DEFAULT_LIFETIME_MS = 10000


class VmpError(Exception):
    """A refusal from the controller (an ``error`` message, §5.3), or a failure of the link.

    ``code``, ``name`` and ``arg`` are the spec's; ``refers_to`` the type code of the message
    the error is about."""

    code = 0
    name = "error"

    def __init__(self, message, arg=0, refers_to=0):
        super().__init__(message)
        self.arg = arg
        self.refers_to = refers_to


class Timeout(VmpError):
    """No answer within the client's timeout."""

    name = "timeout"


class Unreachable(VmpError):
    """Nothing listens at the address (connection refused, or the network said so)."""

    name = "unreachable"


class ConnectionClosed(VmpError):
    """The TCP connection closed (after ``error closed``, if the controller said why)."""

    name = "connection_closed"


class FaultLatched(VmpError):
    """Waiting for a state, the platform went to ``fault`` (watchdog, host lost)."""

    name = "fault_latched"


def _error_class(code, name):
    cls_name = "".join(p.capitalize() for p in name.split("_"))
    return type(cls_name, (VmpError,), {"code": code, "name": name,
                                        "__doc__": f"error {name} (code {code}, §5.3)."})


#: code -> exception class, one per error code of §5.3 (``vmp_client.OutOfReach`` …).
ERRORS = {}
for _code, _name in [(1, "bad_version"), (2, "unknown_type"), (3, "bad_length"),
                     (4, "bad_count"), (5, "not_finite"), (6, "out_of_reach"),
                     (7, "step_too_large"), (8, "wrong_state"), (9, "not_commander"),
                     (10, "faulted"), (11, "bad_rate"), (12, "wrong_direction"),
                     (13, "frame_too_long"), (14, "stale"), (15, "bad_field"), (16, "closed")]:
    ERRORS[_code] = _error_class(_code, _name)
    globals()[ERRORS[_code].__name__] = ERRORS[_code]
    __all__.append(ERRORS[_code].__name__)


class Actuator:
    """One actuator's record of a feedback (§5.1)."""

    __slots__ = ("target", "position", "speed", "effort", "flags")

    def __init__(self, target, position, speed, effort, flags):
        self.target, self.position, self.speed = target, position, speed
        self.effort, self.flags = effort, flags

    def __repr__(self):
        return f"Actuator(target={self.target}, position={self.position})"


class Feedback:
    """A feedback message (§5.1)."""

    def __init__(self, b):
        (self.echo_seq, self.echo_time, self.state_code, self.flags, n, self.faults,
         self.sim_time) = struct.unpack_from("<IQBBHId", b, 16)
        vals = struct.unpack_from("<18d", b, 44)
        self.pose = list(vals[0:6])
        self.twist = list(vals[6:12])
        self.specific_force = list(vals[12:15])
        self.angular_velocity = list(vals[15:18])
        self.actuators = []
        for i in range(n):
            t, p, s, e, f = struct.unpack_from("<4dB", b, 188 + 33 * i)
            self.actuators.append(Actuator(t, p, s, e, f))

    @property
    def state(self):
        """``"parked"``, ``"engaging"``, ``"engaged"``, ``"parking"`` or ``"fault"``."""
        return STATES.get(self.state_code, f"unknown({self.state_code})")

    @property
    def streamed(self):
        return bool(self.flags & F_STREAMED)

    @property
    def commander(self):
        return bool(self.flags & F_COMMANDER)

    @property
    def shutting_down(self):
        return bool(self.flags & F_SHUTTING_DOWN)

    @property
    def fault_names(self):
        return [name for bit, name in FAULTS.items() if self.faults & bit]

    def __repr__(self):
        return (f"Feedback(state={self.state}, faults=0x{self.faults:x}, "
                f"sim_time={self.sim_time:.3f}, pose={self.pose})")


class ActuatorDescription:
    __slots__ = ("kind", "min", "max", "max_speed", "max_effort", "neutral", "park")

    def __init__(self, kind, lo, hi, max_speed, max_effort, neutral, park):
        self.kind = {0: "rotary", 1: "linear"}.get(kind, f"unknown({kind})")
        self.min, self.max, self.max_speed = lo, hi, max_speed
        self.max_effort, self.neutral, self.park = max_effort, neutral, park


class Description:
    """The platform description (§5.2), of any revision (later fields ``None`` or default)."""

    def __init__(self, b):
        (self.echo_seq, self.echo_time, self.dof, self.free_axes, n) = struct.unpack_from(
            "<IQBBH", b, 16)
        (self.controller_rate_hz, self.command_rate_hz, self.stream_max_hz,
         self.watchdog_ms, self.max_step, self.max_step_linear,
         self.max_step_angular) = struct.unpack_from("<dddIddd", b, 32)
        flat = struct.unpack_from("<12d", b, 84)
        self.reach = [(flat[2 * k], flat[2 * k + 1]) for k in range(6)]
        self.park_pose = list(struct.unpack_from("<6d", b, 180))
        name_len = b[228]
        self.name = b[229:229 + name_len].decode("utf-8", "replace")
        at = 229 + name_len
        self.actuators = []
        for i in range(n):
            rec = struct.unpack_from("<B6d", b, at + 49 * i)
            self.actuators.append(ActuatorDescription(*rec))
        at += 49 * n
        self.sensor_position = list(struct.unpack_from("<3d", b, at)) if len(b) >= at + 24 else None
        at += 24
        self.validation_lifetime_ms = (struct.unpack_from("<I", b, at)[0]
                                       if len(b) >= at + 4 else None)

    @property
    def lifetime_ms(self):
        """The proof's lifetime, or the default a controller before revision 4 implies."""
        return self.validation_lifetime_ms or DEFAULT_LIFETIME_MS


def _header(ty, seq, stamp):
    return MAGIC + bytes([VERSION, ty]) + struct.pack("<IQ", seq & 0xFFFFFFFF, stamp)


class Client:
    """A host of one vmp controller. Use :meth:`udp` or :meth:`tcp`; close it (or use it as a
    context manager) when done. Every request method blocks until its answer and returns the
    feedback (or description); a refusal raises the spec's exception (``OutOfReach``,
    ``WrongState`` …, all :class:`VmpError`)."""

    def __init__(self, sock, stream, timeout=1.0, renew=True):
        self._sock = sock
        self._stream = stream
        self.timeout = timeout
        #: Renew the address proof unprompted every half lifetime (UDP, §2.1).
        self.renew = renew
        self._seq = 0
        self._lock = threading.RLock()
        self._replies = queue.Queue()
        self._streamed = queue.Queue(maxsize=4096)
        self._callback = None
        self._token = None
        self._validated_at = None
        self._lifetime_s = DEFAULT_LIFETIME_MS / 1000.0
        self._closed = False
        self._link_error = None
        self._keepalive = None
        self._last_sent = time.monotonic()
        #: Counters: challenges answered, validates sent, streamed feedbacks received.
        self.stats = {"challenges": 0, "validates": 0, "streamed": 0, "dropped": 0}
        self._reader = threading.Thread(target=self._read_loop, daemon=True)
        self._reader.start()

    # -- opening ----------------------------------------------------------------------------

    @classmethod
    def udp(cls, host="127.0.0.1", port=7400, **kw):
        """A client over UDP (the socket is connected, so a closed port raises
        :class:`Unreachable`)."""
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        s = socket.socket(family, socket.SOCK_DGRAM)
        s.connect((host, port))
        return cls(s, False, **kw)

    @classmethod
    def tcp(cls, host="127.0.0.1", port=7400, **kw):
        """A client over TCP (length-prefixed, §2)."""
        try:
            s = socket.create_connection((host, port), timeout=kw.get("timeout", 1.0))
        except ConnectionRefusedError as e:
            raise Unreachable(f"nothing listens at {host}:{port}: {e}") from e
        except socket.timeout as e:
            raise Timeout(f"no TCP connection to {host}:{port}") from e
        s.settimeout(None)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return cls(s, True, **kw)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Stop the keep-alive, close the socket."""
        self.keep_alive(None)
        self._closed = True
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()

    # -- the operations of §4 ---------------------------------------------------------------

    def describe(self):
        """The platform description (§5.2); also learns the proof's lifetime."""
        d = self._request(T_DESCRIBE)
        self._lifetime_s = d.lifetime_ms / 1000.0
        return d

    def poll(self):
        """One feedback (and, for the commander, the watchdog fed)."""
        return self._request(T_POLL)

    def engage(self, wait=False, timeout=30.0):
        """Take command and ramp to neutral; with ``wait``, return once engaged."""
        fb = self._request(T_ENGAGE)
        return self.wait_for("engaged", timeout) if wait else fb

    def park(self, wait=False, timeout=30.0):
        """Ramp to park; with ``wait``, return once parked."""
        fb = self._request(T_PARK)
        return self.wait_for("parked", timeout) if wait else fb

    def reset(self):
        """Clear the latched faults (§6.1)."""
        return self._request(T_RESET)

    def pose(self, p):
        """Command the plate pose [x, y, z, roll, pitch, yaw] (m, rad; relative to home)."""
        if len(p) != 6:
            raise ValueError(f"a pose has 6 values, not {len(p)}")
        return self._request(T_POSE, struct.pack("<6d", *[float(v) for v in p]))

    def targets(self, t):
        """Command the actuator targets (rad or m, one per actuator)."""
        body = struct.pack("<H", len(t)) + struct.pack(f"<{len(t)}d", *[float(v) for v in t])
        return self._request(T_TARGETS, body)

    def subscribe(self, rate_hz, callback=None):
        """Stream feedback at ``rate_hz``. With ``callback``, each streamed feedback is passed
        to it (on the client's reader thread); otherwise read them with :meth:`stream`."""
        self._callback = callback
        return self._request(T_SUBSCRIBE, struct.pack("<H", int(rate_hz)))

    def unsubscribe(self):
        fb = self._request(T_UNSUBSCRIBE)
        self._callback = None
        return fb

    def stream(self, timeout=None):
        """Iterate over streamed feedback; ends when none comes for ``timeout`` s (default:
        the client's timeout)."""
        wait = self.timeout if timeout is None else timeout
        while True:
            try:
                yield self._streamed.get(timeout=wait)
            except queue.Empty:
                return

    def wait_for(self, state, timeout=30.0, period=0.05):
        """Poll until the state is ``state``; raises :class:`FaultLatched` on a fault (unless
        waiting for it) and :class:`Timeout` after ``timeout`` s."""
        end = time.monotonic() + timeout
        while True:
            fb = self.poll()
            if fb.state == state:
                return fb
            if fb.state == "fault" and state != "fault":
                raise FaultLatched(f"fault while waiting for {state}: {fb.fault_names}",
                                   arg=fb.faults)
            if time.monotonic() > end:
                raise Timeout(f"still {fb.state} after {timeout} s waiting for {state}")
            time.sleep(period)

    def keep_alive(self, period_s=0.1):
        """Poll every ``period_s`` whenever nothing else was sent in that time, so that the
        watchdog (§6.4) and a subscription (§4.4) never lapse while the host holds still.
        ``None`` stops it. Pick a period well under the description's ``watchdog_ms``."""
        if self._keepalive is not None:
            stop, thread = self._keepalive
            stop.set()
            thread.join()
            self._keepalive = None
        if period_s is None or self._closed:
            return
        stop = threading.Event()

        def run():
            while not stop.wait(period_s / 2):
                if time.monotonic() - self._last_sent >= period_s:
                    try:
                        self.poll()
                    except VmpError:
                        pass

        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        self._keepalive = (stop, thread)

    # -- the exchange -----------------------------------------------------------------------

    def _next_seq(self):
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return self._seq

    def _send(self, msg):
        data = struct.pack("<H", len(msg)) + msg if self._stream else msg
        try:
            self._sock.sendall(data) if self._stream else self._sock.send(data)
        except ConnectionRefusedError as e:
            raise Unreachable(f"nothing listens: {e}") from e
        except OSError as e:
            raise ConnectionClosed(f"send failed: {e}") from e
        self._last_sent = time.monotonic()

    def _await(self, seq, stamp):
        """The answer echoing (seq, stamp): a (type, bytes) pair."""
        end = time.monotonic() + self.timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise Timeout(f"no answer to message {seq} within {self.timeout} s")
            try:
                item = self._replies.get(timeout=left)
            except queue.Empty:
                continue
            if isinstance(item, VmpError):
                raise item
            ty, echo, b = item
            if echo[0] == seq and echo[1] in (stamp, None):
                return ty, b

    def _validate(self):
        """Send validate with the last token; True if the proof holds now."""
        seq, stamp = self._next_seq(), time.monotonic_ns()
        self.stats["validates"] += 1
        self._send(_header(T_VALIDATE, seq, stamp) + struct.pack("<Q", self._token))
        ty, b = self._await(seq, stamp)
        if ty == T_CHALLENGE:
            self._token = struct.unpack_from("<Q", b, 8)[0]
            return False
        if ty == T_FEEDBACK:
            self._validated_at = time.monotonic()
            return True
        raise self._error(b)

    def _request(self, ty, body=b""):
        with self._lock:
            if self._link_error is not None:
                raise self._link_error
            if (not self._stream and self.renew and self._token is not None
                    and self._validated_at is not None
                    and time.monotonic() - self._validated_at > self._lifetime_s / 2):
                # Renew unprompted (§2.1): a challenge in answer gives a fresh token, used at
                # once.
                if not self._validate():
                    self._validate()
            seq, stamp = self._next_seq(), time.monotonic_ns()
            msg = _header(ty, seq, stamp) + body
            for _ in range(4):
                self._send(msg)
                rty, b = self._await(seq, stamp)
                if rty != T_CHALLENGE:
                    break
                # Not acted on: validate with its token, then send the same message again
                # (same sequence number: a challenged message is not numbered, §2.1).
                self.stats["challenges"] += 1
                self._token = struct.unpack_from("<Q", b, 8)[0]
                self._validate()
            else:
                raise Timeout("the controller keeps challenging: validation fails")
            if rty == T_FEEDBACK:
                return Feedback(b)
            if rty == T_DESCRIPTION:
                return Description(b)
            raise self._error(b)

    @staticmethod
    def _error(b):
        if len(b) < 32 or b[3] != T_ERROR:
            return VmpError(f"unexpected message type 0x{b[3]:02x}")
        code, refers, arg = struct.unpack_from("<BBH", b, 28)
        cls = ERRORS.get(code, VmpError)
        return cls(f"{cls.name} (code {code}, arg {arg}, about type 0x{refers:02x})",
                   arg=arg, refers_to=refers)

    # -- the reader thread ------------------------------------------------------------------

    def _messages(self):
        if not self._stream:
            while True:
                yield self._sock.recv(65536)
        buf = b""
        while True:
            chunk = self._sock.recv(65536)
            if not chunk:
                return
            buf += chunk
            while len(buf) >= 2:
                n = struct.unpack_from("<H", buf)[0]
                if len(buf) < 2 + n:
                    break
                yield buf[2:2 + n]
                buf = buf[2 + n:]

    def _read_loop(self):
        err = ConnectionClosed("the controller closed the connection")
        try:
            for b in self._messages():
                self._dispatch(b)
        except ConnectionRefusedError as e:
            err = Unreachable(f"nothing listens: {e}")
        except OSError as e:
            if self._closed:
                return
            err = ConnectionClosed(f"receive failed: {e}")
        if not self._closed:
            if not self._stream:
                # UDP: a refused datagram is reported for the one answer it would have had;
                # later sends may still reach a daemon started meanwhile.
                self._replies.put(err)
                self._reader = threading.Thread(target=self._read_loop, daemon=True)
                self._reader.start()
                return
            self._link_error = err
            self._replies.put(err)

    def _dispatch(self, b):
        if len(b) < 16 or b[0:2] != MAGIC:
            return
        ty = b[3]
        if ty == T_CHALLENGE:
            seq, token = struct.unpack_from("<IQ", b, 4)
            # A challenge echoes only the sequence number (its timestamp field is the token).
            self._replies.put((ty, (seq, None), b))
            return
        if len(b) < 28:
            return
        echo = struct.unpack_from("<IQ", b, 16)
        if ty == T_FEEDBACK and b[29] & F_STREAMED:
            fb = Feedback(b)
            self.stats["streamed"] += 1
            cb = self._callback
            if cb is not None:
                cb(fb)
            else:
                try:
                    self._streamed.put_nowait(fb)
                except queue.Full:
                    self.stats["dropped"] += 1
            return
        if ty == T_ERROR and b[28] == 16:
            self._link_error = ERRORS[16](f"closed by the controller (arg {b[30]})", arg=b[30])
            self._replies.put(self._link_error)
            return
        self._replies.put((ty, echo, b))
