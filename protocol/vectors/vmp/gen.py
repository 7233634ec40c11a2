#!/usr/bin/env python3
"""Writes the vmp conformance vectors (*.vec) in this directory.

The byte strings are built here from protocol/vmp.md with Python's struct module, independently
of the Rust code, so a vector checks the implementation against the spec. The expected events,
states and counters are written by hand below. Run: python3 gen.py (from any directory).
Format of the .vec files: README.md.
"""
import math
import os
import struct

NAN = float("nan")
A = "udp:10.0.0.1:5000"
B = "udp:10.0.0.2:5000"
T = "tcp:10.0.0.3:6000"

T_TARGETS, T_POSE, T_ENGAGE, T_PARK, T_RESET = 1, 2, 3, 4, 5
T_SUB, T_UNSUB, T_DESCRIBE, T_POLL, T_VALIDATE = 6, 7, 8, 9, 0x0A
T_FEEDBACK, T_DESCRIPTION, T_ERROR, T_CHALLENGE = 0x81, 0x82, 0x83, 0x84
WHOLE_POSE = 0xFFFF

E = dict(bad_version=1, unknown_type=2, bad_length=3, bad_count=4, not_finite=5,
         out_of_reach=6, step_too_large=7, wrong_state=8, not_commander=9, faulted=10,
         bad_rate=11, wrong_direction=12, frame_too_long=13, stale=14, bad_field=15)
ST = dict(parked=0, engaging=1, engaged=2, parking=3, fault=4)
F_COMMANDER, F_STREAMED, F_SHUTDOWN = 1, 2, 4


def hx(b):
    return b.hex()


def d(v):
    return struct.pack("<d", v)


def hdr(t, seq, time):
    return b"VM" + bytes([1, t]) + struct.pack("<IQ", seq, time)


def targets(seq, time, vals):
    return hdr(T_TARGETS, seq, time) + struct.pack("<H", len(vals)) + b"".join(map(d, vals))


def pose(seq, time, p):
    return hdr(T_POSE, seq, time) + b"".join(map(d, p))


def empty(t, seq, time):
    return hdr(t, seq, time)


def subscribe(seq, time, rate):
    return hdr(T_SUB, seq, time) + struct.pack("<H", rate)


def framed(msg):
    return struct.pack("<H", len(msg)) + msg


PLANT = dict(measured=[-0.25] * 6, speed=[0.0] * 6, effort=[12.5] * 6, flags=[0, 0, 0, 0, 0, 4],
             pose=[0, 0, -0.0625, 0, 0, 0], twist=[0.0] * 6, sf=[0, 0, 9.8125], av=[0.0] * 3)


def feedback(seq, now_ms, echo, state, flags=0, faults=0, setpoint=None, plant_time=None,
             measured=None):
    """plant_time None: no plant snapshot yet (NaN everywhere)."""
    es, et = echo
    b = hdr(T_FEEDBACK, seq, now_ms * 1_000_000)
    b += struct.pack("<IQBBHI", es, et, ST[state], flags, 6, faults)
    have = plant_time is not None
    m = measured if measured is not None else PLANT["measured"]
    b += d(plant_time if have else NAN)
    for k in ("pose", "twist", "sf", "av"):
        b += b"".join(d(v if have else NAN) for v in PLANT[k])
    for i in range(6):
        tgt = setpoint[i] if setpoint is not None else NAN
        b += d(tgt)
        b += d(m[i] if have else NAN)
        b += d(PLANT["speed"][i] if have else NAN)
        b += d(PLANT["effort"][i] if have else NAN)
        b += bytes([PLANT["flags"][i] if have else 0])
    return b


def error(seq, now_ms, echo, code, refers, arg=0):
    es, et = echo
    return hdr(T_ERROR, seq, now_ms * 1_000_000) + struct.pack("<IQBBH", es, et, E[code], refers, arg)


def description(seq, now_ms, echo, watchdog_ms=500, max_step=0.1, lin=0.02, ang=0.05,
                rate=100.0, stream=500.0, lifetime_ms=10000):
    es, et = echo
    b = hdr(T_DESCRIPTION, seq, now_ms * 1_000_000)
    b += struct.pack("<IQBBH", es, et, 6, 0x3F, 6)
    b += d(1000.0) + d(rate) + d(stream) + struct.pack("<I", watchdog_ms)
    b += d(max_step) + d(lin) + d(ang)
    reach = [[-0.19, 0.24], [-0.20, 0.20], [-0.16, 0.128], [-0.377, 0.377], [-0.508, 0.372],
             [-0.565, 0.565]]
    for lo, hi in reach:
        b += d(lo) + d(hi)
    b += b"".join(map(d, [0, 0, -0.0625, 0, 0, 0]))
    name = b"fixture-6"
    b += bytes([len(name)]) + name
    for _ in range(6):
        b += bytes([0]) + b"".join(map(d, [-1.3, 1.3, 8.0, 200.0, 0.0, -0.25]))
    # The sensing point, plate frame (vmp.md 5.2: appended after the actuator records).
    b += b"".join(map(d, [0.25, -0.125, 0.75]))
    # The proof's lifetime, ms (vmp.md 5.2, revision 4: appended after the sensing point).
    b += struct.pack("<I", lifetime_ms)
    return b


def smooth(u):
    return u * u * u * (10 + u * (-15 + 6 * u))


def nums(v):
    return " ".join(repr(float(x)) for x in v)


VECTORS = {}


def vector(name, doc):
    def wrap(f):
        VECTORS[name] = (doc, f)
        return f
    return wrap


def engage_lines(peer=A, seq=1, now=0, out_seq=1):
    """Engage from park with engage_time_s=0.04 (ramp ticks at +0, 10, 20, 30, 40 ms)."""
    return [
        "plant",
        f"in {peer} {hx(empty(T_ENGAGE, seq, 0xE1))}",
        "event state parked engaging",
        "event command engage",
        f"out {peer} {hx(feedback(out_seq, now, (seq, 0xE1), 'engaging', F_COMMANDER, setpoint=[-0.25]*6, plant_time=now/1000))}",
        f"demand {nums([-0.25]*6)}",
        f"at {now + 20}",
        "demands 2",
        f"at {now + 40}",
        f"last-demand {nums([0.0]*6)}",
        "event state engaging engaged",
        "state engaged",
    ]


@vector("describe", "A describe request is answered with the platform description.")
def _():
    return [
        f"in {A} {hx(empty(T_DESCRIBE, 7, 0x0102030405060708))}",
        f"out {A} {hx(description(1, 0, (7, 0x0102030405060708)))}",
        "no-event",
        "stats packets_in=1 packets_out=1 decode_errors=0",
    ]


@vector("poll_feedback", "Poll before and after the first plant snapshot; header echo; per-peer output sequence.")
def _():
    return [
        f"in {A} {hx(empty(T_POLL, 1, 1000))}",
        f"out {A} {hx(feedback(1, 0, (1, 1000), 'parked'))}",
        "at 5",
        "plant",
        f"in {A} {hx(empty(T_POLL, 2, 2000))}",
        f"out {A} {hx(feedback(2, 5, (2, 2000), 'parked', plant_time=0.005))}",
        f"in {B} {hx(empty(T_POLL, 900, 3000))}",
        f"out {B} {hx(feedback(1, 5, (900, 3000), 'parked', plant_time=0.005))}",
        "parked yes",
        "no-event",
        "no-demand",
    ]


@vector("engage_ramp", "Engage ramps smoothly from the measured positions to neutral, then engaged.")
def _():
    return [
        "settings engage_time_s=0.04",
        "plant",
        f"in {A} {hx(empty(T_ENGAGE, 1, 11))}",
        "event state parked engaging",
        "event command engage",
        f"out {A} {hx(feedback(1, 0, (1, 11), 'engaging', F_COMMANDER, setpoint=[-0.25]*6, plant_time=0.0))}",
        f"demand {nums([-0.25]*6)}",
        "timeout 10",
        "at 10",
        f"demand {nums([-0.25 + 0.25*smooth(0.25)]*6)}",
        "at 20",
        f"demand {nums([-0.125]*6)}",
        "at 30",
        f"demand {nums([-0.25 + 0.25*smooth(0.75)]*6)}",
        "state engaging",
        "parked no",
        "at 40",
        f"demand {nums([0.0]*6)}",
        "event state engaging engaged",
        "state engaged",
        "commander " + A,
        "timeout 540",  # watchdog: 500 ms after engaged
        # Engage again while engaged: accepted, nothing moves.
        f"in {A} {hx(empty(T_ENGAGE, 2, 12))}",
        "event command engage",
        f"out {A} {hx(feedback(2, 40, (2, 12), 'engaged', F_COMMANDER, setpoint=[0.0]*6, plant_time=0.0))}",
        "no-demand",
    ]


@vector("targets_accepted", "Targets while engaged become a demand, a host-command event and a feedback reply.")
def _():
    t = [0.05, -0.05, 0.1, -0.1, 0.0, 0.025]
    return ["settings engage_time_s=0.04"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(targets(2, 0x77, t))}",
        f"event command targets {nums(t)}",
        f"out {A} {hx(feedback(2, 50, (2, 0x77), 'engaged', F_COMMANDER, setpoint=t, plant_time=0.0))}",
        f"demand {nums(t)}",
        "at 60",
        f"in {A} {hx(targets(3, 0x78, [0.15, -0.15, 0.2, -0.2, 0.1, 0.125]))}",
        "event command targets 0.15 -0.15 0.2 -0.2 0.1 0.125",
        "drop-out",
        "demand 0.15 -0.15 0.2 -0.2 0.1 0.125",
        "stats refused_commands=0 violations=0",
    ]


@vector("pose_accepted", "A pose while engaged is turned into targets by the Reach (IK) and demanded.")
def _():
    p = [0.01, 0.0, 0.015, 0.02, 0.0, -0.03]
    tt = [4*p[2] + 2*p[0] + p[3], 4*p[2] + 2*p[0] - p[3], 4*p[2] + 2*p[1] + p[4],
          4*p[2] - 2*p[1] + p[4], 4*p[2] + p[5] - p[4], 4*p[2] - p[5] - p[4]]
    return ["settings engage_time_s=0.04"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(pose(2, 5, p))}",
        f"event command pose {nums(p)}",
        f"out {A} {hx(feedback(2, 50, (2, 5), 'engaged', F_COMMANDER, setpoint=tt, plant_time=0.0))}",
        f"demand {nums(tt)}",
    ]


@vector("command_before_engage", "Targets and pose while parked or engaging are refused (wrong_state), no demand.")
def _():
    return [
        "settings engage_time_s=0.04",
        f"in {A} {hx(targets(1, 9, [0.0]*6))}",
        "event violation engage_before_command",
        "event rejected",
        f"out {A} {hx(error(1, 0, (1, 9), 'wrong_state', T_TARGETS))}",
        "no-demand",
        f"in {A} {hx(pose(2, 9, [0.0]*6))}",
        "event violation engage_before_command",
        "event rejected",
        f"out {A} {hx(error(2, 0, (2, 9), 'wrong_state', T_POSE))}",
        "plant",
        f"in {A} {hx(empty(T_ENGAGE, 3, 9))}",
        "drop-events", "drop-out",
        "demands 1",
        "at 10",
        "demands 1",
        f"in {A} {hx(targets(4, 9, [0.0]*6))}",
        "event violation engage_before_command",
        "event rejected",
        f"out {A} {hx(error(4, 10, (4, 9), 'wrong_state', T_TARGETS))}",
        "no-demand",
        "stats refused_commands=3 violations=3 decode_errors=0",
        "faults 0x0",
    ]


@vector("out_of_reach", "Targets beyond ±1.3 rad and a pose outside the reach box are refused: fault latched, setpoint kept, engage refused until reset.")
def _():
    return ["settings engage_time_s=0.04 max_step=2 max_step_linear=1 max_step_angular=1 command_rate_hz=0"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(targets(2, 1, [0.0, 0.0, 1.4, 0.0, 0.0, 0.0]))}",
        "event fault out_of_reach",
        "event violation within_reach",
        "event rejected",
        f"out {A} {hx(error(2, 50, (2, 1), 'out_of_reach', T_TARGETS, 2))}",
        "no-demand",
        "faults 0x2",
        "state engaged",
        # Pose: heave 0.2 is outside [-0.16, 0.128] (axis 2).
        f"in {A} {hx(pose(3, 2, [0, 0, 0.2, 0, 0, 0]))}",
        "event fault out_of_reach",
        "event violation within_reach",
        "event rejected",
        f"out {A} {hx(error(3, 50, (3, 2), 'out_of_reach', T_POSE, WHOLE_POSE))}",
        # Pose inside the box whose IK leaves an actuator's range: t0 = 4·0.12 + 2·0.24 + 0.377 = 1.337.
        f"in {A} {hx(pose(4, 3, [0.24, 0, 0.12, 0.377, 0, 0]))}",
        "event fault out_of_reach",
        "event violation within_reach",
        "event rejected",
        f"out {A} {hx(error(4, 50, (4, 3), 'out_of_reach', T_POSE, WHOLE_POSE))}",
        "no-demand",
        # A good command still works; the fault stays latched.
        f"in {A} {hx(targets(5, 4, [0.5]*6))}",
        "event command targets 0.5 0.5 0.5 0.5 0.5 0.5",
        f"out {A} {hx(feedback(5, 50, (5, 4), 'engaged', F_COMMANDER, 0x2, setpoint=[0.5]*6, plant_time=0.0))}",
        "demand 0.5 0.5 0.5 0.5 0.5 0.5",
        "stats refused_commands=3 violations=3",
    ]


@vector("step_too_large", "A command stepping further than max_step from the last accepted target (or pose) is refused.")
def _():
    return ["settings engage_time_s=0.04 command_rate_hz=0"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(targets(2, 1, [0.0, 0.0, 0.0, 0.15, 0.0, 0.0]))}",
        "event fault step_too_large",
        "event violation within_step_limit",
        "event rejected",
        f"out {A} {hx(error(2, 50, (2, 1), 'step_too_large', T_TARGETS, 3))}",
        "no-demand",
        f"in {A} {hx(targets(3, 1, [0.0, 0.0, 0.0, 0.09, 0.0, 0.0]))}",
        "event command targets 0.0 0.0 0.0 0.09 0.0 0.0",
        "drop-out",
        "demand 0.0 0.0 0.0 0.09 0.0 0.0",
        # Now 0.18 is a step of 0.09 from the last accepted: fine.
        f"in {A} {hx(targets(4, 1, [0.0, 0.0, 0.0, 0.18, 0.0, 0.0]))}",
        "event command targets 0.0 0.0 0.0 0.18 0.0 0.0",
        "drop-out",
        "demand 0.0 0.0 0.0 0.18 0.0 0.0",
        # Pose after targets: only the actuator step applies. z = 0.005 → all 0.02, actuator 3
        # steps 0.16; after a pose the arg is a pose axis, here none: the whole pose.
        f"in {A} {hx(pose(5, 1, [0, 0, 0.005, 0, 0, 0]))}",
        "event fault step_too_large",
        "event violation within_step_limit",
        "event rejected",
        f"out {A} {hx(error(5, 50, (5, 1), 'step_too_large', T_POSE, WHOLE_POSE))}",
        "faults 0x4",
    ]


@vector("pose_step_limit", "A pose stepping more than max_step_linear / max_step_angular from the last pose is refused.")
def _():
    return ["settings engage_time_s=0.04 command_rate_hz=0 max_step=1"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(pose(2, 1, [0, 0.03, 0, 0, 0, 0]))}",
        "event fault step_too_large",
        "event violation within_step_limit",
        "event rejected",
        f"out {A} {hx(error(2, 50, (2, 1), 'step_too_large', T_POSE, 1))}",
        f"in {A} {hx(pose(3, 1, [0, 0, 0, 0, 0, 0.06]))}",
        "event fault step_too_large",
        "event violation within_step_limit",
        "event rejected",
        f"out {A} {hx(error(3, 50, (3, 1), 'step_too_large', T_POSE, 5))}",
        f"in {A} {hx(pose(4, 1, [0, 0, 0, 0, 0, 0.04]))}",
        "event command pose 0 0 0 0 0 0.04",
        "drop-out",
        "demand 0 0 0 0 0.04 -0.04",
    ]


@vector("not_finite", "NaN or infinite values are refused with not_finite and the index of the first one.")
def _():
    inf = float("inf")
    return ["settings engage_time_s=0.04 command_rate_hz=0"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(targets(2, 1, [0.0, 0.0, 0.0, 0.0, NAN, 0.0]))}",
        "event fault not_finite",
        "event violation finite_values",
        "event rejected",
        f"out {A} {hx(error(2, 50, (2, 1), 'not_finite', T_TARGETS, 4))}",
        f"in {A} {hx(pose(3, 1, [0, -inf, 0, 0, 0, 0]))}",
        "event fault not_finite",
        "event violation finite_values",
        "event rejected",
        f"out {A} {hx(error(3, 50, (3, 1), 'not_finite', T_POSE, 1))}",
        "no-demand",
        "faults 0x8",
        "stats refused_commands=2",
    ]


@vector("watchdog", "An engaged commander silent for watchdog_ms: WATCHDOG fault, park ramp in state fault, reset returns to parked.")
def _():
    return ["settings engage_time_s=0.04 park_time_s=0.02 watchdog_ms=100"] + engage_lines() + [
        "at 120",
        f"in {A} {hx(empty(T_POLL, 2, 5))}",
        "drop-out",
        "timeout 220",
        "at 219",
        "state engaged",
        "at 220",
        "event violation watchdog",
        "event fault watchdog",
        "event state engaged fault",
        "demand 0 0 0 0 0 0",
        "commander none",
        "faults 0x1",
        "parked no",
        "at 240",
        "last-demand -0.25 -0.25 -0.25 -0.25 -0.25 -0.25",
        "state fault",
        "parked yes",
        "timeout none",
        f"in {A} {hx(empty(T_ENGAGE, 3, 5))}",
        "event violation reset_before_engage",
        "event rejected",
        f"out {A} {hx(error(3, 240, (3, 5), 'faulted', T_ENGAGE, 1))}",
        f"in {B} {hx(empty(T_RESET, 1, 5))}",
        "event state fault parked",
        "event command reset",
        f"out {B} {hx(feedback(1, 240, (1, 5), 'parked', 0, 0, setpoint=[-0.25]*6, plant_time=0.0))}",
        "faults 0x0",
        "stats violations=2 refused_commands=1",
    ]


@vector("reset_during_fault_ramp", "Reset while the fault ramp still runs clears the faults and continues as parking.")
def _():
    return ["settings engage_time_s=0.04 park_time_s=0.04 watchdog_ms=100"] + engage_lines() + [
        "at 140",
        "event violation watchdog",
        "event fault watchdog",
        "event state engaged fault",
        "demands 1",
        "at 160",
        "demands 2",
        f"in {A} {hx(empty(T_RESET, 2, 5))}",
        "event state fault parking",
        "event command reset",
        "drop-out",
        "faults 0x0",
        "at 180",
        "last-demand -0.25 -0.25 -0.25 -0.25 -0.25 -0.25",
        "event state parking parked",
        "parked yes",
    ]


@vector("park", "Park ramps from the setpoint to the park positions; the commander is released when parked.")
def _():
    return ["settings engage_time_s=0.04 park_time_s=0.04"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(empty(T_PARK, 2, 5))}",
        "event state engaged parking",
        "event command park",
        f"out {A} {hx(feedback(2, 50, (2, 5), 'parking', F_COMMANDER, setpoint=[0.0]*6, plant_time=0.0))}",
        "demand 0 0 0 0 0 0",
        "at 70",
        "demand -0.0125 -0.0125 -0.0125 -0.0125 -0.0125 -0.0125".replace("-0.0125", repr(-0.25*smooth(0.25))),
        "demand -0.125 -0.125 -0.125 -0.125 -0.125 -0.125",
        "commander " + A,
        "at 90",
        "demands 2",
        "event state parking parked",
        "commander none",
        "parked yes",
        # Park while parked: accepted, no change.
        f"in {B} {hx(empty(T_PARK, 1, 5))}",
        "event command park",
        f"out {B} {hx(feedback(1, 90, (1, 5), 'parked', 0, setpoint=[-0.25]*6, plant_time=0.0))}",
        "no-demand",
    ]


@vector("engage_while_parking", "Engage during the park ramp ramps back to neutral from the setpoint in force.")
def _():
    return ["settings engage_time_s=0.04 park_time_s=0.04"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(empty(T_PARK, 2, 5))}",
        "drop-events", "drop-out",
        "at 70",
        "last-demand -0.125 -0.125 -0.125 -0.125 -0.125 -0.125",
        f"in {A} {hx(empty(T_ENGAGE, 3, 5))}",
        "event state parking engaging",
        "event command engage",
        "drop-out",
        "demand -0.125 -0.125 -0.125 -0.125 -0.125 -0.125",
        "at 110",
        "last-demand 0 0 0 0 0 0",
        "event state engaging engaged",
    ]


@vector("single_commander", "Only the first host to engage commands; others observe and subscribe, their commands are refused.")
def _():
    return ["settings engage_time_s=0.04"] + engage_lines() + [
        "at 50",
        f"in {B} {hx(empty(T_ENGAGE, 1, 5))}",
        "event violation single_commander",
        "event rejected",
        f"out {B} {hx(error(1, 50, (1, 5), 'not_commander', T_ENGAGE))}",
        f"in {B} {hx(targets(2, 5, [0.0]*6))}",
        "event violation single_commander",
        "event rejected",
        f"out {B} {hx(error(2, 50, (2, 5), 'not_commander', T_TARGETS))}",
        f"in {B} {hx(empty(T_PARK, 3, 5))}",
        "event violation single_commander",
        "event rejected",
        f"out {B} {hx(error(3, 50, (3, 5), 'not_commander', T_PARK))}",
        f"in {B} {hx(empty(T_RESET, 4, 5))}",
        "event violation single_commander",
        "event rejected",
        f"out {B} {hx(error(4, 50, (4, 5), 'not_commander', T_RESET))}",
        "no-demand",
        # Observing is fine: poll and subscribe.
        f"in {B} {hx(empty(T_POLL, 5, 6))}",
        f"out {B} {hx(feedback(5, 50, (5, 6), 'engaged', 0, setpoint=[0.0]*6, plant_time=0.0))}",
        f"in {B} {hx(subscribe(6, 7, 50))}",
        "event command subscribe 50",
        f"out {B} {hx(feedback(6, 50, (6, 7), 'engaged', 0, setpoint=[0.0]*6, plant_time=0.0))}",
        "state engaged",
        "commander " + A,
        "stats refused_commands=4 violations=4",
    ]


@vector("subscribe_stream", "Subscribers get feedback at their rate (flag STREAMED), echoing their latest message; unsubscribe stops; bad rates refused.")
def _():
    return [
        "plant",
        f"in {A} {hx(subscribe(1, 100, 100))}",
        "event command subscribe 100",
        f"out {A} {hx(feedback(1, 0, (1, 100), 'parked', plant_time=0.0))}",
        "timeout 10",
        "at 10",
        f"out {A} {hx(feedback(2, 10, (1, 100), 'parked', F_STREAMED, plant_time=0.0))}",
        "at 30",
        f"out {A} {hx(feedback(3, 20, (1, 100), 'parked', F_STREAMED, plant_time=0.0))}",
        f"out {A} {hx(feedback(4, 30, (1, 100), 'parked', F_STREAMED, plant_time=0.0))}",
        f"in {A} {hx(empty(T_POLL, 2, 200))}",
        f"out {A} {hx(feedback(5, 30, (2, 200), 'parked', plant_time=0.0))}",
        "at 40",
        f"out {A} {hx(feedback(6, 40, (2, 200), 'parked', F_STREAMED, plant_time=0.0))}",
        f"in {A} {hx(empty(T_UNSUB, 3, 300))}",
        "event command unsubscribe",
        f"out {A} {hx(feedback(7, 40, (3, 300), 'parked', plant_time=0.0))}",
        "timeout none",
        "at 100",
        "no-out",
        f"in {A} {hx(subscribe(4, 400, 0))}",
        "event violation valid_subscribe_rate",
        "event rejected",
        f"out {A} {hx(error(8, 100, (4, 400), 'bad_rate', T_SUB, 500))}",
        f"in {A} {hx(subscribe(5, 500, 501))}",
        "event violation valid_subscribe_rate",
        "event rejected",
        f"out {A} {hx(error(9, 100, (5, 500), 'bad_rate', T_SUB, 500))}",
        "timeout none",
        "stats violations=2 refused_commands=2",
    ]


@vector("subscription_lapses", "A subscriber silent for subscription_timeout_ms stops being streamed to.")
def _():
    return [
        "settings subscription_timeout_ms=25",
        f"in {A} {hx(subscribe(1, 1, 100))}",
        "event command subscribe 100",
        "drop-out",
        "at 20",
        "drop-out",
        "at 30",
        "no-out",
        "no-event",
        "timeout none",
    ]


@vector("malformed", "Every kind of malformed input: typed error, counted, rejected, a violation; answered where an answer is possible; the controller keeps serving.")
def _():
    lines = []
    def bad(inp, reply=None):
        lines.append(f"in {A} {hx(inp)}")
        lines.append("event rejected")
        lines.append("event violation well_formed")
        lines.append(f"out {A} {hx(reply)}" if reply is not None else "no-out")
    bad(b"")
    bad(b"VM\x01")
    bad(b"VM\x01\x09" + bytes(11))                    # 15 bytes: one short of the header
    bad(b"XM\x01\x09" + bytes(12))                    # wrong magic
    bad(b"VM\x02\x09" + struct.pack("<IQ", 5, 6), error(1, 0, (0, 0), "bad_version", 9, 1))
    bad(hdr(0x42, 2, 7), error(2, 0, (2, 7), "unknown_type", 0x42))
    bad(hdr(0x80, 3, 7), error(3, 0, (3, 7), "unknown_type", 0x80))
    bad(empty(T_POLL, 4, 7) + b"\x00", error(4, 0, (4, 7), "bad_length", T_POLL, 16))
    bad(subscribe(5, 7, 10)[:17], error(5, 0, (5, 7), "bad_length", T_SUB, 18))
    bad(pose(6, 7, [0]*6)[:63], error(6, 0, (6, 7), "bad_length", T_POSE, 64))
    bad(pose(7, 7, [0]*6) + b"\x00" * 8, error(7, 0, (7, 7), "bad_length", T_POSE, 64))
    bad(hdr(T_TARGETS, 8, 7) + b"\x06", error(8, 0, (8, 7), "bad_length", T_TARGETS, 18))
    bad(targets(9, 7, [0.0]*6)[:-1], error(9, 0, (9, 7), "bad_length", T_TARGETS, 66))
    bad(targets(10, 7, [0.0]*5), error(10, 0, (10, 7), "bad_count", T_TARGETS, 6))
    bad(targets(11, 7, [0.0]*7), error(11, 0, (11, 7), "bad_count", T_TARGETS, 6))
    bad(hdr(T_TARGETS, 12, 7) + struct.pack("<H", 65535), error(12, 0, (12, 7), "bad_count", T_TARGETS, 6))
    bad(error(1, 0, (0, 0), "stale", 1), error(13, 0, (1, 0), "wrong_direction", T_ERROR))
    bad(hdr(T_FEEDBACK, 14, 7), error(14, 0, (14, 7), "wrong_direction", T_FEEDBACK))  # and too short
    bad(bytes(range(0x9c, 0x9c + 40)))                  # random bytes
    lines += [
        "stats packets_in=19 decode_errors=19 violations=19 refused_commands=0 packets_out=14",
        f"in {A} {hx(empty(T_POLL, 1, 1))}",
        f"out {A} {hx(feedback(15, 0, (1, 1), 'parked'))}",
        "state parked",
        "faults 0x0",
    ]
    return lines


@vector("tcp_framing", "TCP: u16 length prefix; several messages per chunk, one message over several chunks, framed replies.")
def _():
    m1 = framed(empty(T_POLL, 1, 10))
    m2 = framed(empty(T_DESCRIBE, 2, 20))
    m3 = framed(subscribe(3, 30, 100))
    both = m1 + m2 + m3[:5]
    return [
        f"in {T} {hx(both)}",
        f"out {T} {hx(framed(feedback(1, 0, (1, 10), 'parked')))}",
        f"out {T} {hx(framed(description(2, 0, (2, 20))))}",
        "no-out",
        f"in {T} {hx(m3[5:])}",
        "event command subscribe 100",
        f"out {T} {hx(framed(feedback(3, 0, (3, 30), 'parked')))}",
        # A malformed message inside a good frame: answered, the stream stays in sync.
        f"in {T} {hx(framed(hdr(0x55, 4, 40)))} {hx(framed(empty(T_POLL, 5, 50)))}",
        "event rejected",
        "event violation well_formed",
        f"out {T} {hx(framed(error(4, 0, (4, 40), 'unknown_type', 0x55)))}",
        f"out {T} {hx(framed(feedback(5, 0, (5, 50), 'parked')))}",
        # Zero-length frame: shorter than a header, ignored, stream in sync.
        f"in {T} 0000 {hx(framed(empty(T_POLL, 6, 60)))}",
        "event rejected",
        "event violation well_formed",
        f"out {T} {hx(framed(feedback(6, 0, (6, 60), 'parked')))}",
        "stats packets_in=7 decode_errors=2",
        "disconnect " + T,
        "timeout none",
    ]


@vector("tcp_frame_too_long", "A length prefix above 8192: frame_too_long error once, then the connection is ignored until it reconnects.")
def _():
    return [
        f"in {T} 0120 {hx(empty(T_POLL, 1, 1))}",
        "event rejected",
        "event violation well_formed",
        f"out {T} {hx(framed(error(1, 0, (0, 0), 'frame_too_long', 0, 8192)))}",
        f"in {T} {hx(framed(empty(T_POLL, 2, 2)))}",
        "no-out",
        "no-event",
        "stats decode_errors=1 packets_in=1",
        "disconnect " + T,
        f"in {T} {hx(framed(empty(T_POLL, 3, 3)))}",
        f"out {T} {hx(framed(feedback(1, 0, (3, 3), 'parked')))}",
    ]


@vector("tcp_commander_disconnect", "The commander's TCP connection closes while engaged: HOST_LOST fault and the platform parks.")
def _():
    return ["settings engage_time_s=0.04 park_time_s=0.02",
            "plant",
            f"in {T} {hx(framed(empty(T_ENGAGE, 1, 1)))}",
            "event state parked engaging",
            "event command engage",
            f"out {T} {hx(framed(feedback(1, 0, (1, 1), 'engaging', F_COMMANDER, setpoint=[-0.25]*6, plant_time=0.0)))}",
            "at 40",
            "event state engaging engaged",
            "demands 5",
            "at 45",
            "disconnect " + T,
            "event violation stay_connected",
            "event fault host_lost",
            "event state engaged fault",
            "demand 0 0 0 0 0 0",
            "at 65",
            "last-demand -0.25 -0.25 -0.25 -0.25 -0.25 -0.25",
            "faults 0x10",
            "parked yes",
            ]


@vector("allow_list", "Hosts outside the allow list are ignored entirely (no reply) and counted.")
def _():
    return [
        "settings allow=10.0.0.0/31,192.168.7.7",
        f"in {A} {hx(empty(T_POLL, 1, 1))}",
        f"out {A} {hx(feedback(1, 0, (1, 1), 'parked'))}",
        f"in {B} {hx(empty(T_ENGAGE, 1, 1))}",
        "event rejected",
        "no-out",
        f"in tcp:10.0.0.3:6000 {hx(framed(empty(T_POLL, 1, 1)))}",
        "event rejected",
        "no-out",
        f"in udp:192.168.7.7:1 {hx(empty(T_POLL, 1, 1))}",
        "drop-out",
        "stats ignored_peers=2 packets_in=2",
        "state parked",
    ]


@vector("sequence", "Sequence numbers must increase per peer: stale commands are refused (stale), stale queries answered; a host quiet for a watchdog period may restart its numbering.")
def _():
    return ["settings engage_time_s=0.04 command_rate_hz=0"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(targets(5, 1, [0.01]*6))}",
        "drop-events", "drop-out",
        "demand 0.01 0.01 0.01 0.01 0.01 0.01",
        f"in {A} {hx(targets(4, 1, [0.02]*6))}",
        "event violation sequence_increases",
        "event rejected",
        f"out {A} {hx(error(3, 50, (4, 1), 'stale', T_TARGETS))}",
        f"in {A} {hx(targets(5, 1, [0.02]*6))}",
        "event violation sequence_increases",
        "event rejected",
        f"out {A} {hx(error(4, 50, (5, 1), 'stale', T_TARGETS))}",
        "no-demand",
        f"in {A} {hx(empty(T_POLL, 2, 1))}",
        "event violation sequence_increases",
        f"out {A} {hx(feedback(5, 50, (2, 1), 'engaged', F_COMMANDER, setpoint=[0.01]*6, plant_time=0.0))}",
        # Wrap-around is an increase.
        f"in {B} {hx(empty(T_POLL, 0xFFFFFFFF, 1))}",
        "drop-out",
        f"in {B} {hx(empty(T_POLL, 0, 1))}",
        "drop-out",
        "no-event",
        # B silent for 500 ms (the watchdog period) may start again at any number.
        "at 149",
        f"in {A} {hx(empty(T_POLL, 6, 1))}",
        "drop-out",
        "at 550",
        f"in {B} {hx(empty(T_POLL, 0, 1))}",
        "drop-out",
        "no-event",
        "stats violations=3 refused_commands=2",
    ]


@vector("declared_rate", "Motion commands off the declared rate (100 Hz ± 50 %) are reported, and still accepted.")
def _():
    return ["settings engage_time_s=0.04"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(targets(2, 1, [0.01]*6))}",
        "at 60",
        f"in {A} {hx(targets(3, 1, [0.02]*6))}",
        "at 62",
        f"in {A} {hx(targets(4, 1, [0.03]*6))}",
        "at 100",
        f"in {A} {hx(targets(5, 1, [0.04]*6))}",
        "event command targets 0.01 0.01 0.01 0.01 0.01 0.01",
        "event command targets 0.02 0.02 0.02 0.02 0.02 0.02",
        "event violation declared_rate",
        "event command targets 0.03 0.03 0.03 0.03 0.03 0.03",
        "event violation declared_rate",
        "event command targets 0.04 0.04 0.04 0.04 0.04 0.04",
        "drop-out",
        "demands 4",
        "stats violations=2 refused_commands=0",
    ]


@vector("shutdown", "Shutdown parks an engaged platform; engage is refused afterwards; feedback carries SHUTTING_DOWN.")
def _():
    return ["settings engage_time_s=0.04 park_time_s=0.02"] + engage_lines() + [
        "at 50",
        "parked no",
        "shutdown",
        "event state engaged parking",
        "demand 0 0 0 0 0 0",
        "at 70",
        "last-demand -0.25 -0.25 -0.25 -0.25 -0.25 -0.25",
        "event state parking parked",
        "parked yes",
        # The last word to the commander of the moment of the shutdown (vmp.md 6.7).
        f"out {A} {hx(feedback(2, 70, (1, 0xE1), 'parked', F_SHUTDOWN | F_STREAMED, setpoint=[-0.25]*6, plant_time=0.0))}",
        "no-out",
        f"in {A} {hx(empty(T_ENGAGE, 2, 1))}",
        "event rejected",
        f"out {A} {hx(error(3, 70, (2, 1), 'wrong_state', T_ENGAGE))}",
        f"in {A} {hx(empty(T_POLL, 3, 1))}",
        f"out {A} {hx(feedback(4, 70, (3, 1), 'parked', F_SHUTDOWN, setpoint=[-0.25]*6, plant_time=0.0))}",
        "no-demand",
    ]


@vector("shutdown_parked", "Shutdown of a platform that never engaged: parked at once, nothing moves.")
def _():
    return ["shutdown", "parked yes", "no-demand", "no-event", "timeout none"]


def challenge(echo_seq, token=0):
    return hdr(T_CHALLENGE, echo_seq, token)


def validate(seq, time, token):
    return hdr(T_VALIDATE, seq, time) + struct.pack("<Q", token)


@vector("address_validation", "UDP: a source that has not proved its address gets only a challenge (16 bytes, never more than it sent) and nothing it asks is done; validate with the token proves it; malformed input and empty datagrams from it get nothing; the proof lapses after validation_lifetime_ms.")
def _():
    return [
        "settings validation_lifetime_ms=1000 engage_time_s=0 park_time_s=0",
        "plant",
        # A poll and an engage from a new address: challenged, not acted on.
        f"in {A} {hx(empty(T_POLL, 7, 0x77))}",
        f"out-challenge {A} 7",
        f"in {A} {hx(empty(T_ENGAGE, 8, 0x88))}",
        f"out-challenge {A} 8",
        "state parked",
        "commander none",
        "no-demand",
        "no-event",
        # Malformed input and an empty datagram from it: counted, never answered, no violation.
        f"in {A} {hx(b'VM' + bytes([2, T_POLL]) + bytes(12))}",
        "event rejected",
        f"in {A} ",
        "event rejected",
        f"in {A} {hx(empty(T_POLL, 9, 0)[:15])}",
        "event rejected",
        "no-out",
        "stats challenges=2 replies_withheld=1 violations=0 decode_errors=3",
        # A wrong token: challenged again.
        f"in-validate {A} 10 16 wrong",
        "event rejected",
        f"out-challenge {A} 10",
        # The right one: proved, answered with feedback (the first message to this peer).
        f"in-validate {A} 11 17",
        f"out {A} {hx(feedback(1, 0, (11, 17), 'parked', plant_time=0.0, setpoint=None))}",
        # Now it is served: the engage is acted on.
        f"in {A} {hx(empty(T_ENGAGE, 12, 0x12))}",
        "event state parked engaging",
        "event state engaging engaged",
        "event command engage",
        f"out {A} {hx(feedback(2, 0, (12, 0x12), 'engaged', F_COMMANDER, setpoint=[0.0]*6, plant_time=0.0))}",
        "last-demand 0 0 0 0 0 0",
        # Another address is still a stranger.
        f"in {B} {hx(empty(T_POLL, 1, 1))}",
        f"out-challenge {B} 1",
        # The proof lapses 1000 ms after the validate: challenged again, not acted on.
        "at 400",
        f"in {A} {hx(empty(T_POLL, 13, 0))}",
        f"out {A} {hx(feedback(3, 400, (13, 0), 'engaged', F_COMMANDER, setpoint=[0.0]*6, plant_time=0.0))}",
        "at 800",
        f"in {A} {hx(empty(T_POLL, 14, 0))}",
        f"out {A} {hx(feedback(4, 800, (14, 0), 'engaged', F_COMMANDER, setpoint=[0.0]*6, plant_time=0.0))}",
        "at 1000",
        f"in {A} {hx(empty(T_PARK, 15, 0))}",
        f"out-challenge {A} 15",
        "state engaged",
        f"in-validate {A} 0 0",
        f"out {A} {hx(feedback(5, 1000, (0, 0), 'engaged', F_COMMANDER, setpoint=[0.0]*6, plant_time=0.0))}",
        f"in {A} {hx(empty(T_PARK, 16, 0))}",
        "event state engaged parking",
        "event state parking parked",
        "event command park",
        "drop-events",
        "drop-out",
        "demands 1",
        "state parked",
        "stats challenges=5",
    ]


@vector("stream_needs_proof", "A UDP subscriber's stream stops when its address proof lapses (it no longer proves it listens), even while a forger keeps the peer talking.")
def _():
    return [
        "settings validation_lifetime_ms=1000",
        "validated udp:10.0.0.1:5000",
        f"in {A} {hx(subscribe(1, 1, 4))}",
        "event command subscribe 4",
        f"out {A} {hx(feedback(1, 0, (1, 1), 'parked'))}",
        "at 250",
        f"out {A} {hx(feedback(2, 250, (1, 1), 'parked', F_STREAMED))}",
        "at 750",
        f"out {A} {hx(feedback(3, 500, (1, 1), 'parked', F_STREAMED))}",
        f"out {A} {hx(feedback(4, 750, (1, 1), 'parked', F_STREAMED))}",
        # A poll with A's address keeps the subscription timeout at bay, but proves nothing.
        f"in {A} {hx(empty(T_POLL, 2, 2))}",
        f"out {A} {hx(feedback(5, 750, (2, 2), 'parked'))}",
        "at 2000",
        "no-out",
        "timeout none",
    ]


@vector("engage_while_engaged", "Engage from the commander while engaged is a no-op answered with feedback, even with a fault latched (vmp.md 6.1).")
def _():
    return ["settings engage_time_s=0.04 command_rate_hz=0"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(targets(2, 1, [0.0, 0.0, 1.4, 0.0, 0.0, 0.0]))}",
        "event fault out_of_reach",
        "event violation within_reach",
        "event rejected",
        "drop-out",
        "faults 0x2",
        f"in {A} {hx(empty(T_ENGAGE, 3, 3))}",
        "event command engage",
        f"out {A} {hx(feedback(3, 50, (3, 3), 'engaged', F_COMMANDER, 0x2, setpoint=[0.0]*6, plant_time=0.0))}",
        "no-demand",
        "no-event",
        "state engaged",
        "stats violations=1",
    ]


@vector("declared_rate_hold", "Holding still by polling while engaged is no declared_rate breach; a slow command stream with nothing in between is.")
def _():
    return ["settings engage_time_s=0.04"] + engage_lines() + [
        "at 50",
        f"in {A} {hx(targets(2, 1, [0.01]*6))}",
        "at 150",
        f"in {A} {hx(empty(T_POLL, 3, 1))}",
        "at 250",
        f"in {A} {hx(empty(T_POLL, 4, 1))}",
        "at 350",
        f"in {A} {hx(targets(5, 1, [0.02]*6))}",
        "at 450",
        f"in {A} {hx(targets(6, 1, [0.03]*6))}",
        "event command targets 0.01 0.01 0.01 0.01 0.01 0.01",
        "event command targets 0.02 0.02 0.02 0.02 0.02 0.02",
        "event violation declared_rate",
        "event command targets 0.03 0.03 0.03 0.03 0.03 0.03",
        "drop-out",
        "demands 3",
        "stats violations=1",
    ]


# Revision 4 (vmp.md §2.1-§2.2, "Compatibility"): one vector per rule that revision stated.

@vector("challenged_message_resent", "A challenged message was not acted on and not numbered: after validate the host sends it again with the same sequence number and it is acted on, not refused stale (vmp.md 2.1 step 3).")
def _():
    return [
        "settings engage_time_s=0 park_time_s=0",
        "plant",
        f"in {A} {hx(empty(T_ENGAGE, 5, 0x55))}",
        f"out-challenge {A} 5",
        "no-event",
        # The validate's own sequence number takes no part in the numbering (here lower).
        f"in-validate {A} 1 2",
        f"out {A} {hx(feedback(1, 0, (1, 2), 'parked', plant_time=0.0))}",
        f"in {A} {hx(empty(T_ENGAGE, 5, 0x55))}",
        "event state parked engaging",
        "event state engaging engaged",
        "event command engage",
        f"out {A} {hx(feedback(2, 0, (5, 0x55), 'engaged', F_COMMANDER, setpoint=[0.0]*6, plant_time=0.0))}",
        "last-demand 0 0 0 0 0 0",
        "state engaged",
        "stats violations=0 challenges=1",
    ]


@vector("stream_after_revalidation", "A stream the lapse of its proof stopped does not come back with a new validate: the host subscribes again (vmp.md 4.4).")
def _():
    return [
        "settings validation_lifetime_ms=1000 subscription_timeout_ms=60000",
        f"in {A} {hx(empty(T_POLL, 1, 1))}",
        f"out-challenge {A} 1",
        f"in-validate {A} 2 2",
        f"out {A} {hx(feedback(1, 0, (2, 2), 'parked'))}",
        f"in {A} {hx(subscribe(3, 3, 2))}",
        "event command subscribe 2",
        f"out {A} {hx(feedback(2, 0, (3, 3), 'parked'))}",
        "at 500",
        f"out {A} {hx(feedback(3, 500, (3, 3), 'parked', F_STREAMED))}",
        # The proof lapses at 1000: the stream stops.
        "at 1000",
        "no-out",
        f"in {A} {hx(empty(T_POLL, 4, 4))}",
        f"out-challenge {A} 4",
        "at 1100",
        f"in-validate {A} 5 5",
        f"out {A} {hx(feedback(4, 1100, (5, 5), 'parked'))}",
        "at 1500",
        "no-out",
        "timeout none",
        f"in {A} {hx(subscribe(6, 6, 2))}",
        "event command subscribe 2",
        f"out {A} {hx(feedback(5, 1500, (6, 6), 'parked'))}",
        "at 2000",
        f"out {A} {hx(feedback(6, 2000, (6, 6), 'parked', F_STREAMED))}",
    ]


@vector("revalidate_unprompted", "The description carries validation_lifetime_ms; an unprompted validate with the last token renews the proof while the token is valid (one to two lifetimes); an expired or wrong token is answered with a new challenge and cancels no proof (vmp.md 2.1, 4.5).")
def _():
    return [
        "settings validation_lifetime_ms=1000",
        f"in {A} {hx(empty(T_DESCRIBE, 1, 1))}",
        f"out-challenge {A} 1",
        f"in-validate {A} 2 2",
        f"out {A} {hx(feedback(1, 0, (2, 2), 'parked'))}",
        f"in {A} {hx(empty(T_DESCRIBE, 3, 3))}",
        f"out {A} {hx(description(2, 0, (3, 3), lifetime_ms=1000))}",
        # Renewed before it lapses, with the same token (made in window 0, good until 2000).
        "at 900",
        f"in-validate {A} 4 4",
        f"out {A} {hx(feedback(3, 900, (4, 4), 'parked'))}",
        "at 1800",
        f"in-validate {A} 5 5",
        f"out {A} {hx(feedback(4, 1800, (5, 5), 'parked'))}",
        # Window 2: the token has expired. A new challenge; the proof (until 2800) stands.
        "at 2500",
        f"in-validate {A} 6 6",
        "event rejected",
        f"out-challenge {A} 6",
        f"in {A} {hx(empty(T_POLL, 7, 7))}",
        f"out {A} {hx(feedback(5, 2500, (7, 7), 'parked'))}",
        # A wrong token cancels nothing either.
        f"in-validate {A} 8 8 wrong",
        "event rejected",
        f"out-challenge {A} 8",
        f"in {A} {hx(empty(T_POLL, 9, 9))}",
        f"out {A} {hx(feedback(6, 2500, (9, 9), 'parked'))}",
        # The fresh token renews it.
        f"in-validate {A} 10 10",
        f"out {A} {hx(feedback(7, 2500, (10, 10), 'parked'))}",
        "at 3400",
        f"in {A} {hx(empty(T_POLL, 11, 11))}",
        f"out {A} {hx(feedback(8, 3400, (11, 11), 'parked'))}",
        "stats challenges=3",
    ]


@vector("validate_is_not_heard", "A validate sets the echo of the streamed feedback but does not keep a subscription alive (nor feed the watchdog): a subscriber polls (vmp.md 4.5).")
def _():
    return [
        "settings subscription_timeout_ms=1000",
        f"in {A} {hx(empty(T_POLL, 1, 1))}",
        f"out-challenge {A} 1",
        f"in-validate {A} 2 2",
        f"out {A} {hx(feedback(1, 0, (2, 2), 'parked'))}",
        f"in {A} {hx(subscribe(3, 3, 4))}",
        "event command subscribe 4",
        f"out {A} {hx(feedback(2, 0, (3, 3), 'parked'))}",
        "at 250",
        f"out {A} {hx(feedback(3, 250, (3, 3), 'parked', F_STREAMED))}",
        "at 300",
        f"in-validate {A} 9 9",
        f"out {A} {hx(feedback(4, 300, (9, 9), 'parked'))}",
        "at 750",
        f"out {A} {hx(feedback(5, 500, (9, 9), 'parked', F_STREAMED))}",
        f"out {A} {hx(feedback(6, 750, (9, 9), 'parked', F_STREAMED))}",
        # 1000 ms after the subscribe, the last message that was not a validate: lapsed.
        "at 1500",
        "no-out",
        "timeout none",
    ]


@vector("revision_notice", "A UDP source challenged for a second without validating (a revision-1 or -2 host) is told with error bad_version (arg 1, its message echoed), at most once a second, and never sent more bytes than it sent; a validate ends it (vmp.md 2.2).")
def _():
    lines = [
        f"in {A} {hx(empty(T_DESCRIBE, 1, 1))}",
        f"out-challenge {A} 1",
        "at 500",
        f"in {A} {hx(empty(T_DESCRIBE, 2, 2))}",
        f"out-challenge {A} 2",
        # A second on: 16 bytes of credit, 32 kept for the notice: nothing.
        "at 1000",
        f"in {A} {hx(empty(T_DESCRIBE, 3, 3))}",
        "no-out",
        "at 1100",
        f"in {A} {hx(empty(T_DESCRIBE, 4, 4))}",
        f"out {A} {hx(error(0, 1100, (4, 4), 'bad_version', T_DESCRIBE, 1))}",
    ]
    # Credit 0 again: two messages unanswered, then challenges with 32 bytes in reserve.
    for k, out in [(5, None), (6, None), (7, "c"), (8, "c")]:
        lines.append(f"at {1100 + 100 * (k - 4)}")
        lines.append(f"in {A} {hx(empty(T_DESCRIBE, k, k))}")
        lines.append(f"out-challenge {A} {k}" if out else "no-out")
    lines += [
        # A pose (64 bytes) a second after the first notice: the next notice.
        "at 2100",
        f"in {A} {hx(pose(9, 9, [0.0] * 6))}",
        f"out {A} {hx(error(0, 2100, (9, 9), 'bad_version', T_POSE, 1))}",
        "stats revision_notices=2 challenges=4 replies_withheld=3",
        f"in {A} {hx(empty(T_DESCRIBE, 10, 10))}",
        f"out-challenge {A} 10",
        f"in-validate {A} 11 11",
        f"out {A} {hx(feedback(1, 2100, (11, 11), 'parked'))}",
        "no-event",
    ]
    return lines


# Vectors whose UDP peers prove their address themselves (the others' UDP peers start proved,
# a `validated` line each: the handshake is not their subject).
SELF_VALIDATING = {"address_validation", "stream_needs_proof", "challenged_message_resent",
                   "stream_after_revalidation", "revalidate_unprompted", "validate_is_not_heard",
                   "revision_notice"}


def with_validation(name, lines):
    if name in SELF_VALIDATING:
        return lines
    peers = []
    for line in lines:
        t = line.split()
        if len(t) >= 2 and t[0] == "in" and t[1].startswith("udp:") and t[1] not in peers:
            peers.append(t[1])
    k = 0
    while k < len(lines) and lines[k].startswith("settings"):
        k += 1
    return lines[:k] + [f"validated {p}" for p in peers] + lines[k:]


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    for name, (doc, f) in VECTORS.items():
        body = "\n".join(with_validation(name, f()))
        text = f"# {name}: {doc}\n# Generated by gen.py from protocol/vmp.md; fixture: vmp::testkit.\n{body}\n"
        with open(os.path.join(here, f"{name}.vec"), "w") as fh:
            fh.write(text)
    print(f"wrote {len(VECTORS)} vectors")


if __name__ == "__main__":
    main()
