#!/usr/bin/env python3
"""Writes the output-string conformance vectors (*.vec) in this directory.

Every frame is built here by an encoder written from the public facts of the SimTools serial
interface plugin (issue 22, protocol/output-string.md "Values"), independently of the Rust code:

- v in [-1, 1] becomes, for N bits, v*2^(N-1) + (2^(N-1) - 1) for v > 0 and
  (2^(N-1) - 1) - |v|*(2^(N-1) - 1) for v <= 0, rounded to 4 decimals; at 14 bits the plugin
  uses 8142 / 8141 instead of 8192 / 8191;
- binary: big-endian, ceil(N/8) bytes, the integer rounded half to even; hex: upper-case, no
  padding; decimal: the number as text, up to 4 decimals.

The expected targets are the values the number on the wire stands for (the fixture maps
Axis{k}a to actuator k with its ends at -1 and +1 rad and home at 0, so a target is v itself).
Events, states and counters are written by hand below. Run: python3 gen.py (from anywhere).
Format of the .vec files: README.md.
"""
import os

HERE = os.path.dirname(os.path.abspath(__file__))
S = "serial:0"
T = "tcp:10.0.0.3:6000"
U = "udp:10.0.0.1:5000"
U2 = "udp:10.0.0.2:5000"


def scale(bits):
    if bits == 14:
        return 8142.0, 8141.0
    half = 2.0 ** (bits - 1)
    return half, half - 1.0


def raw(v, bits):
    pos, c = scale(bits)
    r = v * pos + c if v > 0 else c - abs(v) * c
    return round(r, 4)


def value_of(r, bits):
    """What the number r on the wire stands for (the inverse of raw)."""
    pos, c = scale(bits)
    return (r - c) / pos if r > c else -(c - r) / c


def wire(v, bits, output, order="big"):
    """(bytes, the number sent) of one value."""
    r = raw(v, bits)
    if output == "decimal":
        t = f"{r:.4f}".rstrip("0").rstrip(".")
        return t.encode(), float(t)
    n = round(r)  # Python rounds half to even
    if output == "hex":
        return f"{n:X}".encode(), float(n)
    w = (bits + 7) // 8
    return n.to_bytes(w, order), float(n)


def frame(parts, values, bits, output, order="big"):
    """parts: literal bytes and axis indices (0-based into values)."""
    out, nums = b"", []
    for p in parts:
        if isinstance(p, bytes):
            out += p
        else:
            b, n = wire(values[p], bits, output, order)
            out += b
            nums.append(n)
    return out, nums


def hx(b):
    return b.hex()


def show(b):
    return "".join(chr(c) if 32 <= c < 127 and c != 35 else f"\\x{c:02x}" for c in b)


def targets(nums, bits, n=3):
    vals = [value_of(x, bits) for x in nums]
    vals += [0.0] * (n - len(vals))
    return ",".join(repr(v) for v in vals)


SMC3 = [b"[A", 0, b"][B", 1, b"][C", 2, b"]"]
SMC3_T = "[A<Axis1a>][B<Axis2a>][C<Axis3a>]"
HEX = [b"X", 0, b",", 1, b",", 2, b";"]
HEX_T = "X<Axis1a>,<Axis2a>,<Axis3a>;"
DEC = [b"D", 0, b";", 1, b";", 2, b"\n"]
DEC_T = "D<Axis1a>;<Axis2a>;<Axis3a><10>"
FLYPT = [b"\xff\xffF"] + sum(([str(k + 1).encode(), k] for k in range(6)), []) + [b"!"]
NULLCAT = [b"NULLCAT"] + sum(([b",", k] for k in range(6)), []) + [b"\n"]
ESP32 = list(range(6))

VALUES = [
    (-1.0, 0.0, 1.0),
    (0.5, -0.5, 0.25),
    (-0.3333, 0.7071, -0.0001),
    (0.9999, -0.9999, 0.00003),
]

START, STOP, ZERO = b"\xff\xffS", b"\xff\xffE", b"\x00"
FILES = {}


def vec(name, lines):
    FILES[name] = "\n".join(lines) + "\n"


def roundtrip(name, parts, template, output, what):
    lines = [f"# {what}: every bit count 7…32, both signs, the ends and the centre.",
             "# Frames built by gen.py's encoder; the targets are what the numbers stand for."]
    for bits in range(7, 33):
        lines.append(f'config {{template = "{template}", bits = {bits}, output = "{output}"}}')
        for vals in VALUES:
            b, nums = frame(parts, vals, bits, output)
            lines.append(f"# {bits} bits, v = {vals}: {show(b)}")
            lines.append(f"stream {S} {hx(b)}")
            lines.append(f"demand {targets(nums, bits)}")
        lines.append(f"stat applied {len(VALUES)}")
        lines.append("stat skipped_bytes 0")
    vec(name, lines)


roundtrip("roundtrip_binary", SMC3, SMC3_T, "binary", "Binary, big-endian, the SMC3-style string")
roundtrip("roundtrip_hex", HEX, HEX_T, "hex", "Hex, upper-case, no padding")
roundtrip("roundtrip_decimal", DEC, DEC_T, "decimal", "Decimal text, up to 4 decimals")

# --- the 14-bit quirk -------------------------------------------------------------------------
b1, _ = frame(SMC3, (1.0, 0.0, -1.0), 14, "binary")
top = b"[A" + (16383).to_bytes(2, "big") + b"][B" + (8141).to_bytes(2, "big") + b"][C" + (0).to_bytes(2, "big") + b"]"
vec("fourteen_bit", [
    "# 14 bits: the plugin scales by 8142 above and 8141 below the centre 8141, so +1 is 16283,",
    "# and 16384 numbers fit 14 bits: 16383 is beyond +1.",
    f'config {{template = "{SMC3_T}", bits = 14}}',
    f"stream {S} {hx(b1)}   # {show(b1)}",
    "demand 1.0,0.0,-1.0",
    f"stream {S} {hx(top)}   # 16383: v = 1.0123, refused",
    "no-demand",
    "event violation output-string.out-of-range",
    "stat out_of_range_frames 1",
    "stat refused_commands 1",
    "# Clamping instead.",
    f'config {{template = "{SMC3_T}", bits = 14, beyond_range = "clamp"}}',
    f"stream {S} {hx(top)}",
    "demand 1.0,0.0,-1.0",
    "stat clamped_values 1",
    "event violation output-string.out-of-range",
])

# --- FlyPT 6-DoF: start, frames, stop ---------------------------------------------------------
f1, n1 = frame(FLYPT, (0.1, -0.2, 0.3, -0.4, 0.5, -0.6), 16, "binary")
f0, n0 = frame(FLYPT, (0.0,) * 6, 16, "binary")
vec("flypt_start_stop", [
    "# The FlyPT 6-DoF string of Gabe-H/Simulator-Controller: start <255><255>S, frames, stop",
    "# <255><255>E; 16-bit binary.",
    "actuators 6",
    'config {preset = "flypt-6dof"}',
    f"stream {S} {hx(START)}",
    "event host-command start",
    f"stream {S} {hx(f1)}   # {show(f1)}",
    f"demand {targets(n1, 16, 6)}",
    "event state running",
    "at 10",
    f"stream {S} {hx(f0)}",
    f"demand {targets(n0, 16, 6)}",
    f"stream {S} {hx(STOP)}",
    "event host-command stop",
    "event state stopped",
    "stat starts 1",
    "stat stops 1",
    "stat frames_before_start 0",
    "# After the stop, a frame is before the (next) start string: counted, reported once, applied.",
    "at 20",
    f"stream {S} {hx(f1)}",
    f"demand {targets(n1, 16, 6)}",
    "event violation output-string.before-start",
    "at 30",
    f"stream {S} {hx(f1)}",
    "stat frames_before_start 2",
    "stat violations 1",
])

vec("before_start_refused", [
    "# before_start = \"refuse\": frames before the start string are counted and refused.",
    "actuators 6",
    'config {preset = "flypt-6dof", before_start = "refuse"}',
    f"stream {S} {hx(f1)}",
    "no-demand",
    "event violation output-string.before-start",
    "stat frames_before_start 1",
    "stat refused_commands 1",
    f"stream {S} {hx(START + f1)}",
    f"demand {targets(n1, 16, 6)}",
])

# --- resynchronisation --------------------------------------------------------------------------
good, ng = frame(SMC3, (0.5, -0.5, 0.0), 10, "binary")
good2, ng2 = frame(SMC3, (-0.25, 0.125, 0.75), 10, "binary")
torn = good[:7]
high = b"[A" + (0x0400).to_bytes(2, "big") + good[4:]
vec("resync", [
    "# Garbage, a torn frame and a value out of range for 10 bits, each followed by a good frame.",
    f'config {{template = "{SMC3_T}"}}',
    f"stream {S} {hx(b'hello' + good)}",
    f"demand {targets(ng, 10)}",
    "stat skipped_bytes 5",
    f"stream {S} {hx(torn + good2)}   # torn: {show(torn)}",
    f"demand {targets(ng2, 10)}",
    "event violation output-string.malformed-frame",
    "stat malformed_frames 1",
    f"stream {S} {hx(high)}   # 1024 does not fit 10 bits",
    "no-demand",
    "event violation output-string.out-of-range",
    "stat out_of_range_frames 1",
    "# A frame cut across two reads is one frame.",
    f"stream {S} {hx(good[:3])}",
    "no-demand",
    f"stream {S} {hx(good[3:])}",
    f"demand {targets(ng, 10)}",
    "stat applied 3",
])

# --- another bit count ------------------------------------------------------------------------
b16, _ = frame(SMC3, (0.0, 0.0, 0.0), 16, "binary")
b8, _ = frame(SMC3, (0.0, 0.0, 0.0), 8, "binary")
b24, _ = frame(SMC3, (0.0, 0.0, 0.0), 24, "binary")
d16, _ = frame(DEC, (0.0, 0.0, 0.0), 16, "decimal")
e16, _ = frame(ESP32, (0.0,) * 6, 16, "binary", "little")
e8, _ = frame(ESP32, (0.0,) * 6, 8, "binary", "little")
vec("bit_count", [
    "# A host that sends another bit count is detected, never mis-scaled.",
    f'config {{template = "{SMC3_T}", bits = 10}}',
    f"stream {S} {hx(b16)}   # 16 bits in the same 2 bytes: 32767 does not fit 10 bits",
    "no-demand",
    "event violation output-string.out-of-range",
    f"stream {S} {hx(b8)}   # 8 bits: 1-byte values",
    "no-demand",
    "event violation output-string.bit-count",
    f"stream {S} {hx(b24)}   # 24 bits: 3-byte values",
    "no-demand",
    "stat bit_count_frames 2",
    "stat skipped_bytes 0",
    f'config {{template = "{DEC_T}", bits = 10, output = "decimal"}}',
    f"stream {S} {hx(d16)}   # {show(d16)}",
    "no-demand",
    "event violation output-string.out-of-range",
    "actuators 6",
    'config {preset = "esp32-6dof"}',
    f"datagram {U} {hx(e8)}   # 6 bytes: 8-bit values",
    "no-demand",
    "event violation output-string.bit-count",
    f"datagram {U} {hx(e16)}",
    "demand 0.0,0.0,0.0,0.0,0.0,0.0",
])

# --- watchdog --------------------------------------------------------------------------------
w1, nw = frame(SMC3, (0.5, 0.5, 0.5), 10, "binary")
vec("watchdog_hold", [
    "# watchdog = \"hold\" (default): after watchdog_ms without a frame the targets stay.",
    f'config {{template = "{SMC3_T}", watchdog_ms = 100}}',
    f"stream {S} {hx(w1)}",
    f"demand {targets(nw, 10)}",
    "next-timeout 100",
    "advance 150",
    "no-demand",
    "event state lost",
    "stat watchdog_expiries 1",
    "next-timeout none",
    "at 200",
    f"stream {S} {hx(w1)}",
    f"demand {targets(nw, 10)}",
    "event state running",
])
vec("watchdog_park", [
    "# watchdog = \"park\": after watchdog_ms without a frame the platform parks; a frame resumes.",
    f'config {{template = "{SMC3_T}", watchdog_ms = 100, watchdog = "park"}}',
    f"stream {S} {hx(w1)}",
    f"demand {targets(nw, 10)}",
    "at 99",
    f"stream {S} {hx(w1)}   # 99 ms after the last: more than 3 periods of 10 ms",
    "event violation output-string.gap",
    "stat gaps 1",
    "advance 150",
    "demand -0.9,-0.9,-0.9",
    "event state lost",
    "at 300",
    f"stream {S} {hx(w1)}   # a new session: no gap",
    f"demand {targets(nw, 10)}",
    "stat gaps 1",
])

# --- axes: reverse, dead band, b axes, pose -----------------------------------------------------
ab = [b"[A", 0, b"][B", 6, b"]"]
fa, na = frame(ab, (0.5, 0, 0, 0, 0, 0, 0.05), 10, "binary")
va = value_of(na[0], 10)
vb = value_of(na[1], 10)
db = 0.1
shaped_b = 0.0 if abs(vb) <= db else (abs(vb) - db) / (1 - db) * (1 if vb > 0 else -1)
fa2, na2 = frame(ab, (-0.5, 0, 0, 0, 0, 0, 0.55), 10, "binary")
va2 = value_of(na2[0], 10)
vb2 = value_of(na2[1], 10)
shaped_b2 = (abs(vb2) - db) / (1 - db)
vec("axes", [
    "# Axis1a reversed on actuator 2 with its ends at -0.5 and +0.8 rad; Axis1b on actuator 1",
    "# with a dead band of 0.1; actuator 3 stays home.",
    '''config {template = "[A<Axis1a>][B<Axis1b>]", axes = [{channel = "Axis1a", actuator = 2, reverse = true, ends = [-0.5, 0.8]}, {channel = "Axis1b", actuator = 1, dead_band = 0.1}]}''',
    f"stream {S} {hx(fa)}",
    # reversed: -va, negative side: home + v*(home - lo) = -va * 0.5
    f"demand {repr(shaped_b)},{repr(-va * 0.5)},0.0",
    f"stream {S} {hx(fa2)}",
    f"demand {repr(shaped_b2 * 1.0)},{repr(-va2 * 0.8)},0.0",
])
pose_t = "P<Axis1a>,<Axis2a>;"
fp, npo = frame([b"P", 0, b",", 1, b";"], (0.5, -1.0), 12, "decimal")
heave = value_of(npo[0], 12) * 0.1
pitch = value_of(npo[1], 12) * 0.2
vec("pose_axes", [
    "# Pose axes (firmware-style): Axis1a is heave over the reach (±0.1 m), Axis2a pitch over",
    "# [-0.2, 0.3] rad. The fixture's fake inverse: actuator i = 5 × pose[i].",
    f'''config {{template = "{pose_t}", bits = 12, output = "decimal", axes = [{{channel = "Axis1a", pose = "heave"}}, {{channel = "Axis2a", pose = "pitch", range = [-0.2, 0.3]}}]}}''',
    f"stream {S} {hx(fp)}   # {show(fp)}",
    f"demand 0.0,0.0,{repr(5 * heave)}",
    "# Pitch drives actuator 5, which a 3-actuator fixture does not have; heave drives 3.",
])

# --- nullCAT over UDP, one host at a time --------------------------------------------------------
nc, nn = frame(NULLCAT, (0.0, 0.1, -0.1, 0.2, -0.2, 1.0), 16, "decimal")
vec("nullcat_udp", [
    "# nullCAT text lines over UDP: NULLCAT,<p0>,…,<p5> and a line feed, 0…65535.",
    "actuators 6",
    'config {preset = "nullcat"}',
    f"datagram {U} {hx(nc)}   # {show(nc)}",
    f"demand {targets(nn, 16, 6)}",
    f"datagram {U2} {hx(nc)}",
    "no-demand",
    "event violation output-string.single-host",
    "stat foreign_frames 1",
    "# A datagram cut short is a broken frame.",
    f"datagram {U} {hx(nc[:12])}",
    "no-demand",
    "event violation output-string.malformed-frame",
    "# The host went quiet longer than the watchdog: another may take over.",
    "at 1500",
    f"datagram {U2} {hx(nc)}",
    f"demand {targets(nn, 16, 6)}",
])

# --- the ESP32 bridge's little-endian frame --------------------------------------------------------
ef, en = frame(ESP32, (0.5, -0.5, 0.25, -0.25, 1.0, -1.0), 16, "binary", "little")
vec("esp32_udp", [
    "# The knaufinator 6-DoF ESP32 bridge: 12 bytes, six little-endian u16.",
    "actuators 6",
    'config {preset = "esp32-6dof"}',
    f"datagram {U} {hx(ef)}",
    f"demand {targets(en, 16, 6)}",
    f"datagram {U} {hx(ef + ZERO)}   # 13 bytes",
    "no-demand",
    "event violation output-string.malformed-frame",
])

# --- garbage moves nothing --------------------------------------------------------------------
x = 12345
garbage = bytearray()
for _ in range(4096):
    x = (x * 1103515245 + 12345) % 2 ** 31
    garbage.append((x >> 16) & 0xFF)
vec("garbage", [
    "# 64 kB of garbage (16 × 4096 pseudo-random bytes) moves nothing; a good frame after it does.",
    f'config {{template = "{SMC3_T}"}}',
    f"repeat 16 {S} {hx(bytes(garbage))}",
    "no-demand",
    "no-event state",
    f"stream {S} {hx(good)}",
    f"demand {targets(ng, 10)}",
    "stat applied 1",
])

vec("shutdown", [
    "# Shutdown parks; frames are refused from then on.",
    f'config {{template = "{SMC3_T}"}}',
    f"stream {S} {hx(good)}",
    f"demand {targets(ng, 10)}",
    "plant measured=0.5,-0.5,0.0",
    "parked no",
    "shutdown",
    "demand -0.9,-0.9,-0.9",
    "event state parking",
    "parked no",
    "plant measured=-0.9,-0.9,-0.9",
    "parked yes",
    f"stream {S} {hx(good)}",
    "no-demand",
    "stat refused_commands 1",
])

for name, text in FILES.items():
    with open(os.path.join(HERE, name + ".vec"), "w") as f:
        f.write(text)
print(f"wrote {len(FILES)} vector files")
