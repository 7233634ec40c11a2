#!/usr/bin/env python3
"""The client library's session and the failure cases a host meets, against a running
`vmp serve` (vmp dialect). Prints one `PASS name: detail` line per check and exits non-zero on
the first failure. Used by the tests (tests/serve/serve_clients.rs) and runnable by hand:

    python3 session.py --udp 127.0.0.1:7400 [--tcp 127.0.0.1:7400] [--closed-port 9]
        [--case session|unreachable|bad_pose|watchdog|lapsed]
"""
import argparse
import math
import sys
import time

import vmp_client


def ok(name, detail):
    print(f"PASS {name}: {detail}", flush=True)


def addr(text):
    host, port = text.rsplit(":", 1)
    return host, int(port)


def open_client(args, **kw):
    if args.tcp:
        return vmp_client.Client.tcp(*addr(args.tcp), **kw)
    return vmp_client.Client.udp(*addr(args.udp), **kw)


def session(args):
    """describe, engage, a second of poses (a sine in heave), the feedback, park."""
    with open_client(args) as c:
        d = c.describe()
        ok("describe", f"{d.name}, {len(d.actuators)} actuators, lifetime {d.lifetime_ms} ms")
        got = []
        c.subscribe(50, callback=got.append)
        c.engage(wait=True)
        ok("engage", "engaged")
        top = 0.0
        for k in range(100):
            fb = c.pose([0, 0, 0.01 * math.sin(2 * math.pi * k / 100), 0, 0, 0])
            top = max(top, fb.pose[2])
            time.sleep(0.01)
        fb = c.poll()
        if not (fb.state == "engaged" and fb.faults == 0 and top > 0.002):
            raise SystemExit(f"FAIL poses: {fb}, highest heave {top}")
        ok("poses", f"100 accepted, highest heave {top:.4f} m, faults 0")
        if len(got) < 20:
            raise SystemExit(f"FAIL stream: {len(got)} streamed feedbacks")
        ok("stream", f"{len(got)} streamed feedbacks")
        c.unsubscribe()
        fb = c.park(wait=True)
        ok("park", f"{fb.state}")


def unreachable(args):
    """A daemon that is not there: Unreachable (or Timeout), over UDP and TCP."""
    host, port = addr(args.closed)
    with vmp_client.Client.udp(host, port, timeout=0.5) as c:
        try:
            c.describe()
        except (vmp_client.Unreachable, vmp_client.Timeout) as e:
            ok("unreachable udp", type(e).__name__)
        else:
            raise SystemExit("FAIL unreachable udp: answered")
    try:
        vmp_client.Client.tcp(host, port, timeout=0.5)
    except vmp_client.Unreachable as e:
        ok("unreachable tcp", type(e).__name__)
    else:
        raise SystemExit("FAIL unreachable tcp: connected")


def bad_pose(args):
    """A pose out of reach: OutOfReach, the fault latched, engage refused until reset."""
    with open_client(args) as c:
        c.engage(wait=True)
        c.keep_alive(0.1)
        try:
            c.pose([0, 0, 5.0, 0, 0, 0])
        except vmp_client.StepTooLarge as e:
            ok("bad pose", f"StepTooLarge, arg {e.arg}")
        else:
            raise SystemExit("FAIL bad pose: accepted")
        fb = c.poll()
        if fb.state != "engaged" or "STEP_TOO_LARGE" not in fb.fault_names:
            raise SystemExit(f"FAIL fault latched: {fb}")
        ok("fault latched", f"{fb.fault_names}, still engaged")
        c.park(wait=True)
        try:
            c.engage()
        except vmp_client.Faulted as e:
            ok("engage refused", f"Faulted, arg 0x{e.arg:x}")
        else:
            raise SystemExit("FAIL engage refused: accepted")
        fb = c.reset()
        if fb.faults != 0:
            raise SystemExit(f"FAIL reset: {fb}")
        c.engage(wait=True)
        c.park(wait=True)
        ok("reset", "faults cleared, engaged and parked again")


def watchdog(args):
    """Silence while engaged trips the watchdog; the keep-alive prevents it."""
    with open_client(args) as c:
        d = c.describe()
        c.engage(wait=True)
        c.keep_alive(0.1)
        time.sleep(2.5 * d.watchdog_ms / 1000)
        fb = c.poll()
        if fb.state != "engaged":
            raise SystemExit(f"FAIL keep-alive: {fb}")
        ok("keep-alive", f"engaged after {2.5 * d.watchdog_ms:.0f} ms without a command")
        c.keep_alive(None)
        time.sleep(2 * d.watchdog_ms / 1000)
        fb = c.poll()
        if fb.state != "fault" or "WATCHDOG" not in fb.fault_names:
            raise SystemExit(f"FAIL watchdog: {fb}")
        ok("watchdog", f"{fb.state}, {fb.fault_names}")
        try:
            c.pose([0, 0, 0, 0, 0, 0])
        except vmp_client.WrongState:
            ok("pose after watchdog", "WrongState")
        c.wait_for("fault")
        c.reset()
        c.wait_for("parked")
        ok("recovered", "reset, parked")


def lapsed(args):
    """A lapsed proof (UDP): the next message is challenged and the client re-validates; with
    renewal on, a stream outlives many lifetimes."""
    with vmp_client.Client.udp(*addr(args.udp), renew=False) as c:
        d = c.describe()
        life = d.lifetime_ms / 1000
        time.sleep(1.5 * life)
        before = c.stats["challenges"]
        fb = c.poll()
        if c.stats["challenges"] != before + 1:
            raise SystemExit(f"FAIL lapsed: {c.stats}")
        ok("lapsed proof", f"challenged after {1.5 * life:.1f} s, re-validated: {fb.state}")
        got = []
        c.subscribe(20, callback=got.append)
        c.keep_alive(0.1)
        time.sleep(2 * life)
        n = len(got)
        time.sleep(life)
        if len(got) != n:
            raise SystemExit(f"FAIL stream stops: {n} then {len(got)}")
        ok("stream stops", f"{n} feedbacks, none after the proof lapsed")
    with vmp_client.Client.udp(*addr(args.udp)) as c:
        c.describe()
        got = []
        c.subscribe(20, callback=got.append)
        c.keep_alive(0.1)
        time.sleep(3 * life)
        n = len(got)
        time.sleep(0.5)
        if len(got) <= n or c.stats["validates"] < 3:
            raise SystemExit(f"FAIL renewal: {len(got)} feedbacks, {c.stats}")
        ok("renewal", f"{len(got)} feedbacks over {3 * life + 0.5:.1f} s, {c.stats['validates']} validates")


CASES = {"session": session, "unreachable": unreachable, "bad_pose": bad_pose,
         "watchdog": watchdog, "lapsed": lapsed}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--udp", default="127.0.0.1:7400")
    p.add_argument("--tcp")
    p.add_argument("--closed", default="127.0.0.1:9", help="an address nothing listens at")
    p.add_argument("--case", choices=sorted(CASES), action="append")
    args = p.parse_args()
    for name in args.case or ["session"]:
        CASES[name](args)


if __name__ == "__main__":
    sys.exit(main())
