#!/usr/bin/env bash
# The container image check CI runs: build the static vmp binary, package it into the image with
# podman (docker/Dockerfile.prebuilt, no registry needed), export the image's file system without
# running a container, and check what is in it and that it works:
#
#   - the image holds /vmp and /config/* (byte-identical to the build and to config/), nothing else;
#   - /vmp is statically linked (no ELF interpreter, no DT_NEEDED) and runs from the exported tree;
#   - `vmp check` passes on every shipped config file, run as the image's user from that tree;
#   - the image's user is non-root, its ports, health check, entrypoint and command are set,
#     and the health check's command (`vmp health`) fails with no daemon and passes against the
#     image's command served from the exported tree;
#   - both Dockerfiles have the same runtime stage;
#   - docker/compose.yaml is valid (docker-compose config) and agrees with the image;
#   - serve and answer: the image's command, `vmp serve --config /config/container.toml`, run from the
#     exported tree as the image's user in a network namespace of its own (as a container, with
#     compose's net.ipv4.ip_unprivileged_port_start=0), answers on every UDP address it serves
#     (from the file's [server] table or config/server-default.toml): vmp address validation,
#     poll/describe/unknown type, or Moog: nothing for a bystander, then unknown MCW and a
#     malformed datagram from the commanding host; survives garbage; exits on SIGTERM
#     (skipped, with a message, while the binary has no `serve` subcommand).
#
# Usage: bash .ci/image-check.sh            (as root: apt-get, chroot)
# Environment:
#   VMP_IMAGE                    image tag to build (default localhost/vmp:ci)
#   VMP_IMAGE_CHECK_PODMAN       required (default) | optional: without podman, `optional` runs the
#                                binary checks on a tree laid out like the image and exits 0 with a
#                                SKIP line for the image checks; `required` fails.
#   VMP_PODMAN_INSTALL_TIMEOUT   seconds allowed for apt-get update + install podman (default 600)
#   VMP_KEEP_IMAGE               1: keep the image afterwards (default: removed)
#   VMP_SERVE_PORT               vmp protocol UDP port when neither the served file nor
#                                config/server-default.toml names one (default 7400)
#   VMP_SERVE_CONFIG             platform file served, inside the image (default /config/container.toml)
#
# Timing here (2 cores shared): apt-get update + podman ≈ 1 min, docker-compose ≈ 20 s, the static
# release build from scratch 12.5 min under load (4.5 min of CPU; seconds when up to date), the
# image build and all checks ≈ 10 s.
set -euo pipefail

cd "$(dirname "$0")/.."
ROOT=$PWD
IMAGE=${VMP_IMAGE:-localhost/vmp:ci}
PODMAN_MODE=${VMP_IMAGE_CHECK_PODMAN:-required}
INSTALL_TIMEOUT=${VMP_PODMAN_INSTALL_TIMEOUT:-600}
SERVE_PORT=${VMP_SERVE_PORT:-7400}
SERVE_CONFIG=${VMP_SERVE_CONFIG:-/config/container.toml}
TRIPLE=x86_64-unknown-linux-gnu
TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}
BIN=$TARGET_DIR/$TRIPLE/release/vmp
IMAGE_UID=65532
IMAGE_GID=65532
EXPECTED_PORTS="7400/tcp 7400/udp 7410/tcp 7480/tcp 991/udp"
EXPECTED_HEALTH='["CMD","/vmp","health"]'

T0=$SECONDS
PASSED=0
FAILED=0
SKIPPED=0
WARNINGS=()
WORK=$(mktemp -d /tmp/vmp-image-check.XXXXXX)
CID=""
SERVE_PID=""

cleanup() {
    if [[ -n $SERVE_PID ]] && kill -0 "$SERVE_PID" 2>/dev/null; then
        kill -KILL "$SERVE_PID" 2>/dev/null || true
    fi
    if [[ -n ${NS:-} ]]; then
        ip netns del "$NS" 2>/dev/null || true
    fi
    if [[ -n $CID ]]; then
        podman rm -f "$CID" >/dev/null 2>&1 || true
    fi
    # Each run's image is 40 MB of layers; keep it only when asked.
    if [[ ${VMP_KEEP_IMAGE:-0} != 1 ]] && command -v podman >/dev/null 2>&1; then
        podman rmi -f "$IMAGE" >/dev/null 2>&1 || true
    fi
    rm -rf "$WORK"
}
trap cleanup EXIT

step() { printf '\n== %s (t=%ds)\n' "$*" "$((SECONDS - T0))"; }
pass() { printf 'ok   %s\n' "$*"; PASSED=$((PASSED + 1)); }
fail() { printf 'FAIL %s\n' "$*"; FAILED=$((FAILED + 1)); }
skip() { printf 'SKIP %s\n' "$*"; SKIPPED=$((SKIPPED + 1)); }
warn() { printf 'WARN %s\n' "$*"; WARNINGS+=("$*"); }
die() { printf 'FAIL %s\n' "$*"; FAILED=$((FAILED + 1)); summary; exit 1; }
summary() {
    printf '\nimage check: %ds in all\n' "$((SECONDS - T0))"
    local w
    for w in "${WARNINGS[@]}"; do printf 'WARN %s\n' "$w"; done
    printf 'image-check: %d passed, %d failed, %d skipped\n' "$PASSED" "$FAILED" "$SKIPPED"
}
# check DESCRIPTION COMMAND...: one assertion, the command's output shown on failure.
check() {
    local what=$1 out
    shift
    if out=$("$@" 2>&1); then
        pass "$what"
    else
        fail "$what"
        printf '%s\n' "$out" | sed 's/^/     | /' | head -40
    fi
}

# ---------------------------------------------------------------------------------------------
step "podman"
HAVE_PODMAN=0
if command -v podman >/dev/null 2>&1; then
    HAVE_PODMAN=1
    pass "podman present: $(podman --version)"
else
    echo "podman missing: apt-get update && apt-get install -y podman (at most ${INSTALL_TIMEOUT}s)"
    t=$SECONDS
    if timeout "$INSTALL_TIMEOUT" bash -c \
        'apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq podman' \
        >"$WORK/apt.log" 2>&1 && command -v podman >/dev/null 2>&1; then
        HAVE_PODMAN=1
        pass "podman installed in $((SECONDS - t))s: $(podman --version)"
    else
        rc=$?
        tail -20 "$WORK/apt.log" | sed 's/^/     | /'
        if [[ $rc -eq 124 ]]; then
            msg="podman install TIMED OUT after ${INSTALL_TIMEOUT}s"
        else
            msg="podman install FAILED (exit $rc) after $((SECONDS - t))s"
        fi
        if [[ $PODMAN_MODE == required ]]; then
            die "$msg; the image cannot be built (VMP_IMAGE_CHECK_PODMAN=optional checks the binary only)"
        fi
        skip "$msg; VMP_IMAGE_CHECK_PODMAN=optional: image build and metadata checks skipped," \
            "binary checked on a tree laid out like the image"
    fi
fi

# ---------------------------------------------------------------------------------------------
step "static release binary"
t=$SECONDS
# --target: RUSTFLAGS then apply to the vmp binary only, not to build scripts and proc macros.
if ! CARGO_PROFILE_RELEASE_DEBUG=0 CARGO_PROFILE_RELEASE_STRIP=debuginfo RUSTFLAGS="-C target-feature=+crt-static" \
    cargo build --release --locked --target "$TRIPLE" --bin vmp; then
    die "cargo build of the static binary"
fi
pass "built $BIN in $((SECONDS - t))s"
echo "file: $(file -b "$BIN")"
check "no ELF interpreter (PT_INTERP)" bash -c "! readelf -lW '$BIN' | grep -q INTERP"
check "no shared library needed (DT_NEEDED)" bash -c "! readelf -dW '$BIN' | grep -q NEEDED"
check "ldd: not dynamic" bash -c "ldd '$BIN' 2>&1 | grep -E -q 'not a dynamic executable|statically linked'"
# The image's binary carries no debug info (the release profile keeps it for local builds):
# CARGO_PROFILE_RELEASE_DEBUG=0 and STRIP=debuginfo above; the symbols stay, so a backtrace
# still names its functions.
check "no debug info (.debug_info)" bash -c "! readelf -SW '$BIN' | grep -q '\\.debug_info'"
echo "binary size: $(stat -c %s "$BIN") bytes"

# ---------------------------------------------------------------------------------------------
step "Dockerfiles: one runtime stage"
# From `COPY config/` to the end, docker/Dockerfile and docker/Dockerfile.prebuilt must agree.
runtime_tail() { sed -n '/^COPY config\/ \/config\/$/,$p' "$1"; }
check "runtime stages of Dockerfile and Dockerfile.prebuilt are identical" \
    diff <(runtime_tail docker/Dockerfile) <(runtime_tail docker/Dockerfile.prebuilt)
check "runtime stage found" test "$(runtime_tail docker/Dockerfile | wc -l)" -gt 5

# ---------------------------------------------------------------------------------------------
step "docker/compose.yaml"
# docker-compose (v1, Debian) validates the file against the compose schema without an engine.
if ! command -v docker-compose >/dev/null 2>&1; then
    t=$SECONDS
    timeout "$INSTALL_TIMEOUT" bash -c 'export DEBIAN_FRONTEND=noninteractive
        apt-get install -y -qq docker-compose ||
            { apt-get update -qq && apt-get install -y -qq docker-compose; }' \
        >"$WORK/apt-compose.log" 2>&1 || true
    command -v docker-compose >/dev/null 2>&1 && echo "docker-compose installed in $((SECONDS - t))s"
fi
if command -v docker-compose >/dev/null 2>&1 && [[ -x /usr/bin/python3 ]]; then
    if docker-compose -f docker/compose.yaml config >"$WORK/compose.yaml" 2>"$WORK/compose.err"; then
        pass "compose.yaml is valid ($(docker-compose version --short 2>/dev/null))"
        check "compose: mounts config/ read-only at /config, user, ports, sysctl, health check as the image" \
            /usr/bin/python3 - "$WORK/compose.yaml" "$ROOT/config" "$EXPECTED_PORTS" "$EXPECTED_HEALTH" "$IMAGE_UID:$IMAGE_GID" <<'PY'
import json, sys, yaml
doc, config_dir, ports, health, user = sys.argv[1:]
svc = yaml.safe_load(open(doc))["services"]["vmp"]
errors = []
if f"{config_dir}:/config:ro" not in svc.get("volumes", []):
    errors.append(f"volumes {svc.get('volumes')}: no {config_dir}:/config:ro")
got = sorted(f"{p['target']}/{p['protocol']}" for p in svc.get("ports", []))
if got != sorted(ports.split()) or any(p["published"] != p["target"] for p in svc["ports"]):
    errors.append(f"ports {got} != {sorted(ports.split())} (published = target)")
if svc.get("user") != user:
    errors.append(f"user {svc.get('user')!r} != {user!r}")
if svc.get("sysctls", {}).get("net.ipv4.ip_unprivileged_port_start") != "0":
    errors.append(f"sysctls {svc.get('sysctls')}: no net.ipv4.ip_unprivileged_port_start=0")
if svc.get("healthcheck", {}).get("test") != json.loads(health):
    errors.append(f"healthcheck {svc.get('healthcheck')} != {health}")
if svc.get("restart") not in ("always", "unless-stopped"):
    errors.append(f"restart {svc.get('restart')!r}")
print("\n".join(errors))
sys.exit(1 if errors else 0)
PY
    else
        fail "compose.yaml is invalid:"
        sed 's/^/     | /' "$WORK/compose.err"
    fi
else
    skip "compose.yaml not validated: docker-compose could not be installed ($(tail -1 "$WORK/apt-compose.log" 2>/dev/null))"
fi

# ---------------------------------------------------------------------------------------------
ROOTFS=$WORK/rootfs
mkdir -p "$ROOTFS"
if [[ $HAVE_PODMAN == 1 ]]; then
    step "podman build (docker/Dockerfile.prebuilt)"
    t=$SECONDS
    if [[ $BIN == "$ROOT/target/$TRIPLE/release/vmp" ]]; then
        CONTEXT=$ROOT
        build_args=(--ignorefile docker/Dockerfile.prebuilt.dockerignore)
    else
        # CARGO_TARGET_DIR elsewhere: a context with just what ships.
        CONTEXT=$WORK/context
        mkdir -p "$CONTEXT"
        cp "$BIN" "$CONTEXT/vmp"
        cp -r config "$CONTEXT/config"
        build_args=(--build-arg VMP_BINARY=vmp)
    fi
    # --format docker: the OCI format has no HEALTHCHECK (podman would drop it).
    # --layers=false: no intermediate images left behind.
    if ! podman build --format docker --layers=false "${build_args[@]}" -f docker/Dockerfile.prebuilt \
        -t "$IMAGE" "$CONTEXT" >"$WORK/build.log" 2>&1; then
        sed 's/^/     | /' "$WORK/build.log"
        die "podman build"
    fi
    if grep -qi "not supported for OCI" "$WORK/build.log"; then
        fail "podman build warned that something is not supported:"
        grep -i "not supported" "$WORK/build.log" | sed 's/^/     | /'
    fi
    pass "podman build -t $IMAGE in $((SECONDS - t))s"

    step "export the image's file system"
    # podman create (no start) + export: works without a container runtime.
    CID=$(podman create "$IMAGE" 2>"$WORK/create.log") || {
        sed 's/^/     | /' "$WORK/create.log"
        die "podman create"
    }
    podman export -o "$WORK/rootfs.tar" "$CID"
    podman rm "$CID" >/dev/null 2>&1 || true # (its healthcheck timer has no systemd here: harmless)
    CID=""
    tar -tvf "$WORK/rootfs.tar" | sed 's/^/     /'
    tar -xpf "$WORK/rootfs.tar" -C "$ROOTFS"
    pass "exported $(tar -tf "$WORK/rootfs.tar" | wc -l) entries"

    step "image contents"
    expected=$({
        echo vmp
        find config -mindepth 1 \( -type d -printf '%p/\n' \) -o -printf '%p\n'
        echo config/
    } | sort -u)
    actual=$(tar -tf "$WORK/rootfs.tar" | sed 's|^\./||; /^$/d' | sort -u)
    check "only /vmp and /config/ (as in config/) in the image" diff <(echo "$expected") <(echo "$actual")
    check "/vmp is the binary just built" cmp "$BIN" "$ROOTFS/vmp"
    check "/config is config/" diff -r config "$ROOTFS/config"
    check "/vmp executable, owned by root, not writable by others" \
        bash -c "tar -tvf '$WORK/rootfs.tar' | grep -E -q '^-rwxr-xr-x 0/0 .* vmp$'"
    check "nothing in the image writable by group or others" \
        bash -c "! tar -tvf '$WORK/rootfs.tar' | awk '{print \$1}' | grep -E -q '^.....w|^........w'"

    step "image configuration (podman image inspect)"
    inspect() { podman image inspect "$IMAGE" --format "$1"; }
    user=$(inspect '{{.Config.User}}')
    uid=${user%%:*}
    check "user is $IMAGE_UID:$IMAGE_GID (got '$user')" test "$user" = "$IMAGE_UID:$IMAGE_GID"
    check "user is not root (uid '$uid')" bash -c "[[ '$uid' =~ ^[0-9]+$ && '$uid' -ne 0 ]]"
    # shellcheck disable=SC2016 # a Go template, not a shell expansion
    ports=$(inspect '{{range $p, $v := .Config.ExposedPorts}}{{$p}} {{end}}' | tr ' ' '\n' | sed '/^$/d' | sort | xargs)
    check "exposed ports '$ports' = '$EXPECTED_PORTS'" test "$ports" = "$EXPECTED_PORTS"
    health=$(inspect '{{json .HealthCheck.Test}}')
    check "health check $health" test "$health" = "$EXPECTED_HEALTH"
    interval=$(inspect '{{.HealthCheck.Interval}}')
    check "health check interval set ($interval)" test "$interval" = "30s"
    entry=$(inspect '{{json .Config.Entrypoint}}')
    check "entrypoint $entry" test "$entry" = '["/vmp"]'
    cmd=$(inspect '{{json .Config.Cmd}}')
    check "command $cmd" test "$cmd" = '["serve","--config","/config/container.toml"]'
else
    step "tree laid out like the image (no podman)"
    install -D -m 0755 "$BIN" "$ROOTFS/vmp"
    cp -r config "$ROOTFS/config"
    skip "image build, contents and configuration (no podman)"
fi

# ---------------------------------------------------------------------------------------------
step "run from the exported tree (chroot, as $IMAGE_UID:$IMAGE_GID, no /proc, /dev or /etc)"
in_image() { chroot --userspec="$IMAGE_UID:$IMAGE_GID" "$ROOTFS" "$@"; }
check "vmp --version: $(in_image /vmp --version 2>&1 | head -1)" in_image /vmp --version
# Every shipped platform file (a [platform] table; server-only files such as
# server-default.toml are not platform files).
n_platform=0
for f in config/*.toml; do
    grep -q '^\[platform\]' "$f" || { echo "     (not a platform file: $f)"; continue; }
    check "vmp check /$f" in_image /vmp check "/$f"
    n_platform=$((n_platform + 1))
done
check "at least one platform file in config/ ($n_platform)" test "$n_platform" -gt 0
# A broken file fails `vmp check`.
printf '[platform]\nname = "broken"\nno_such_key = 1\n' >"$ROOTFS/config/broken.toml"
check "vmp check fails on a broken file" bash -c "! chroot --userspec=$IMAGE_UID:$IMAGE_GID '$ROOTFS' /vmp check /config/broken.toml"
rm -f "$ROOTFS/config/broken.toml"

# ---------------------------------------------------------------------------------------------
step "network namespace like a container's (compose: ip_unprivileged_port_start=0)"
# The daemon runs in a network namespace of its own, as in a container: it binds what the image
# says (Moog's 991 included) without touching the host's ports or sysctls.
NS=vmp-image-check-$$
IN_NS=()
if ip netns add "$NS" 2>"$WORK/netns.log"; then
    IN_NS=(ip netns exec "$NS")
    "${IN_NS[@]}" ip link set lo up
    BIND991='import socket; socket.socket(socket.AF_INET, socket.SOCK_DGRAM).bind(("127.0.0.1", 991))'
    if [[ -x /usr/bin/python3 ]]; then
        as_user=(setpriv --reuid="$IMAGE_UID" --regid="$IMAGE_GID" --clear-groups /usr/bin/python3 -c "$BIND991")
        check "uid $IMAGE_UID cannot bind 991/udp by default" bash -c "! $(printf '%q ' "${IN_NS[@]}" "${as_user[@]}") 2>/dev/null"
        "${IN_NS[@]}" sysctl -qw net.ipv4.ip_unprivileged_port_start=0
        check "uid $IMAGE_UID binds 991/udp with net.ipv4.ip_unprivileged_port_start=0" "${IN_NS[@]}" "${as_user[@]}"
    else
        "${IN_NS[@]}" sysctl -qw net.ipv4.ip_unprivileged_port_start=0
        skip "bind test of 991/udp (no /usr/bin/python3 that uid $IMAGE_UID may run)"
    fi
else
    NS=""
    skip "no network namespace ($(head -1 "$WORK/netns.log")): the daemon shares the host's network"
fi

# ---------------------------------------------------------------------------------------------
step "serve and answer${NS:+ (in netns $NS)}"
if ! in_image /vmp serve --help >"$WORK/serve-help.txt" 2>&1; then
    skip "serve-and-answer: this vmp has no 'serve' subcommand yet ($(head -1 "$WORK/serve-help.txt"))"
else
    # What the image's command listens on: the [server] table of the served file, keys it
    # leaves out from the daemon's defaults (config/server-default.toml); without either, vmp
    # on UDP 127.0.0.1:7400. 0.0.0.0 / [::] are probed on loopback.
    listen=$(python3 - "$ROOTFS$SERVE_CONFIG" "$ROOTFS/config/server-default.toml" "$SERVE_PORT" <<'PY'
import sys, tomllib
served, default, port = sys.argv[1], sys.argv[2], sys.argv[3]
def server_table(path):
    try:
        with open(path, "rb") as f:
            return tomllib.load(f).get("server")
    except FileNotFoundError:
        return None
srv = server_table(served) or server_table(default) or {"dialect": "vmp", "udp": [f"127.0.0.1:{port}"]}
base = server_table(default) or {}
dialect = srv.get("dialect", base.get("dialect", "vmp"))
for transport in ("udp", "tcp"):
    for addr in srv.get(transport, base.get(transport, [])):
        host, _, p = addr.rpartition(":")
        wildcard = host in ("0.0.0.0", "[::]")
        host = {"0.0.0.0": "127.0.0.1", "[::]": "::1"}.get(host, host).strip("[]")
        print(f"{dialect} {transport} {host} {p}")
        if wildcard:
            print(f"all-addresses {transport} {host} {p}")
PY
    ) || true
    targets=$(grep -v '^all-addresses ' <<<"$listen" || true)
    echo "probing: ${targets:-nothing}"
    # In a container, 127.0.0.1 is the container's own loopback: published ports reach only
    # sockets on 0.0.0.0 / [::] (or the container's address).
    if [[ -n $targets ]] && ! grep -q '^all-addresses ' <<<"$listen" &&
        ! grep -q -v -E ' (127\.[0-9.]+|::1) [0-9]+$' <<<"$targets"; then
        warn "the image's command ($SERVE_CONFIG) listens on loopback only: unreachable through" \
            "published ports; serve a file whose [server] table listens on 0.0.0.0 (docker/README.md)"
    fi
    read -r -d "" -a target_args <<<"$targets" || true # every line: dialect transport host port
    # The health check's command (EXPECTED_HEALTH) can fail: no daemon yet.
    check "health check command fails with no daemon" bash -c "! $(printf '%q ' "${IN_NS[@]}") chroot --userspec=$IMAGE_UID:$IMAGE_GID '$ROOTFS' /vmp health >/dev/null 2>&1"
    # ip netns exec and chroot both exec: $! is the daemon itself.
    "${IN_NS[@]}" chroot --userspec="$IMAGE_UID:$IMAGE_GID" "$ROOTFS" \
        /vmp serve --config "$SERVE_CONFIG" >"$WORK/serve.log" 2>&1 &
    SERVE_PID=$!
    if [[ -z $targets ]]; then
        fail "no address to probe in $SERVE_CONFIG or config/server-default.toml"
    elif "${IN_NS[@]}" python3 - "$SERVE_PID" "${target_args[@]}" <<'PY' 2>&1 | sed 's/^/     /'; then
import os, socket, struct, sys, time

pid = int(sys.argv[1])
args = sys.argv[2:]
targets = [(args[i], args[i + 1], args[i + 2], int(args[i + 3])) for i in range(0, len(args), 4)]
ok = True
deadline = time.monotonic() + 20.0  # for the daemon to come up

def alive():
    try:
        os.kill(pid, 0)
        return True
    except OSError:
        return False

def expect(cond, what):
    global ok
    print(("ok   " if cond else "FAIL ") + what)
    ok = ok and cond

def family(host):
    return socket.AF_INET6 if ":" in host else socket.AF_INET

def ask_tcp(addr, payload, label):
    """One message over TCP with vmp's u16 LE length prefix (connect retried until the daemon
    is up, 20 s at most); return the reply's message."""
    while time.monotonic() < deadline and alive():
        try:
            with socket.create_connection(addr, timeout=2.0) as c:
                data = payload() if callable(payload) else payload
                c.sendall(struct.pack("<H", len(data)) + data)
                buf = b""
                while len(buf) < 2 or len(buf) < 2 + struct.unpack_from("<H", buf)[0]:
                    chunk = c.recv(65536)
                    if not chunk:
                        break
                    buf += chunk
        except (ConnectionRefusedError, socket.timeout):
            time.sleep(0.2)
            continue
        if len(buf) < 2:
            print(f"{label}: connection closed without a reply")
            return None, None
        n = struct.unpack_from("<H", buf)[0]
        reply = buf[2:2 + n]
        print(f"{label}: {len(reply)} bytes (prefix {n}): {reply[:16].hex()}…")
        return (reply, data) if len(reply) == n else (None, None)
    print(f"{label}: no connection ({'daemon exited' if not alive() else 'timed out'})")
    return None, None

def ask(addr, payload, label, transport="udp", sock=None):
    """Send one datagram (resent until the daemon is up, 20 s at most); return the reply.
    With `sock`, on that socket (one source address: vmp's address proof and Moog's
    commanding host are per source address)."""
    if transport == "tcp":
        return ask_tcp(addr, payload, label)
    s = sock or socket.socket(family(addr[0]), socket.SOCK_DGRAM)
    try:
        s.settimeout(0.5)
        while time.monotonic() < deadline and alive():
            data = payload() if callable(payload) else payload
            s.sendto(data, addr)
            try:
                reply, _ = s.recvfrom(65536)
            except (socket.timeout, ConnectionRefusedError):
                continue
            print(f"{label}: {len(reply)} bytes: {reply[:16].hex()}…")
            return reply, data
    finally:
        if sock is None:
            s.close()
    print(f"{label}: no reply ({'daemon exited' if not alive() else 'timed out'})")
    return None, None

def silent(addr, payload, label):
    """True if `payload` from a fresh socket gets no reply within 0.5 s."""
    with socket.socket(family(addr[0]), socket.SOCK_DGRAM) as s:
        s.settimeout(0.5)
        s.sendto(payload, addr)
        try:
            reply, _ = s.recvfrom(65536)
        except (socket.timeout, ConnectionRefusedError):
            print(f"{label}: no reply, as it must be")
            return True
        print(f"{label}: {len(reply)} bytes: {reply[:16].hex()}…")
        return False

seq = 0
def vmp_msg(kind, body=b""):
    def make():
        global seq
        seq += 1
        return b"VM\x01" + bytes([kind]) + struct.pack("<IQ", seq, 0x1122334455667788 + seq) + body
    return make

def probe_vmp(addr, transport):
    sock = socket.socket(family(addr[0]), socket.SOCK_DGRAM) if transport == "udp" else None
    try:
        probe_vmp_on(addr, transport, sock)
    finally:
        if sock is not None:
            sock.close()

def probe_vmp_on(addr, transport, sock):
    if transport == "udp":
        # Address validation (protocol/vmp.md 2.1): a 16-byte challenge, validate echoes its token.
        expect(silent(addr, b"\xff" * 40, "vmp garbage from a fresh address"),
               "garbage is not answered")
        r, sent = ask(addr, vmp_msg(0x09), "vmp poll (unproved)", transport, sock)
        expect(r is not None and r[:4] == b"VM\x01\x84" and len(r) == 16,
               "a poll from an unproved address answered with a 16-byte challenge (0x84)")
        if r is not None and len(r) == 16:
            r, _ = ask(addr, vmp_msg(0x0A, r[8:16]), "vmp validate", transport, sock)
            expect(r is not None and r[:4] == b"VM\x01\x81", "validate answered with feedback")
    r, sent = ask(addr, vmp_msg(0x09), "vmp poll", transport, sock)
    expect(r is not None and r[:4] == b"VM\x01\x81", "poll answered with feedback (0x81)")
    if r is not None and len(r) >= 32:
        n = struct.unpack_from("<H", r, 30)[0]
        expect(len(r) == 188 + 33 * n, f"feedback length {len(r)} = 188 + 33·{n}")
        expect(r[16:28] == sent[4:16], "feedback echoes the sequence number and timestamp")
    r, _ = ask(addr, vmp_msg(0x08), "vmp describe", transport, sock)
    expect(r is not None and r[:4] == b"VM\x01\x82", "describe answered with a description (0x82)")
    if r is not None and len(r) > 229:
        print("     platform name:", r[229:229 + r[228]].decode("utf-8", "replace"))
    r, _ = ask(addr, vmp_msg(0x7E), "vmp unknown type 0x7e", transport, sock)
    expect(r is not None and r[:4] == b"VM\x01\x83" and len(r) == 32,
           "unknown type answered with a 32-byte error (0x83)")

MOOG_STATES = {0, 1, 2, 3, 7, 8, 9, 10, 11, 12}
def probe_moog(addr, transport):
    if transport != "udp":
        expect(False, f"moog-6dof2000e is UDP only, but {transport} is configured")
        return
    # A source that never commanded gets nothing for a malformed datagram (no reflection).
    expect(silent(addr, b"\x00" * 5, "moog 5-byte datagram from a bystander"),
           "a bystander's malformed datagram is not answered")
    with socket.socket(family(addr[0]), socket.SOCK_DGRAM) as sock:
        # PARK (MCW 210) claims the base for this socket (a no-op, or refused in POWER UP).
        r, _ = ask(addr, struct.pack(">I", 210) + bytes(28), "moog PARK", "udp", sock)
        expect(r is not None and len(r) == 40, "PARK answered with a 40-byte feedback")
        # MCW 0 from the commanding host: answered, INVALID FRAME (0x0100) latched.
        r, _ = ask(addr, bytes(32), "moog unknown MCW 0", "udp", sock)
        expect(r is not None and len(r) == 40, "answered with a 40-byte feedback")
        if r is not None and len(r) == 40:
            fault, _io, status = struct.unpack_from(">III", r, 0)
            expect(fault & 0x0100 != 0, f"INVALID FRAME latched (fault word 0x{fault:08x})")
            expect(status & 0x0F in MOOG_STATES, f"a known state (status word 0x{status:08x})")
        r, _ = ask(addr, b"\x00" * 5, "moog 5-byte datagram", "udp", sock)
        expect(r is not None and len(r) == 40,
               "the commanding host's malformed datagram answered with a 40-byte feedback")

PROBES = {"vmp": probe_vmp, "moog-6dof2000e": probe_moog}
for dialect, transport, host, port in targets:
    print(f"-- {dialect} on {transport} {host}:{port}")
    if dialect not in PROBES:
        expect(False, f"no probe for dialect {dialect!r} (add one to .ci/image-check.sh)")
        continue
    PROBES[dialect]((host, port), transport)
    # garbage: must not kill it
    if transport == "udp":
        with socket.socket(family(host), socket.SOCK_DGRAM) as s:
            s.sendto(b"\xff" * 3, (host, port))
    else:
        try:
            with socket.create_connection((host, port), timeout=2.0) as c:
                c.sendall(b"\xff" * 64)
        except OSError as e:
            print(f"garbage over tcp: {e}")
    time.sleep(0.3)
    expect(alive(), "daemon still up after bad input")
sys.exit(0 if ok else 1)
PY
        pass "vmp serve (the image's command) answered on every address it serves"
        healthy=""
        for _ in $(seq 50); do
            if "${IN_NS[@]}" chroot --userspec="$IMAGE_UID:$IMAGE_GID" "$ROOTFS" /vmp health >"$WORK/health.log" 2>&1; then
                healthy=1
                break
            fi
            sleep 0.2
        done
        if [[ -n $healthy ]]; then
            pass "health check command passes against the image's command ($(head -1 "$WORK/health.log"))"
        else
            fail "health check command fails against the image's command: $(head -1 "$WORK/health.log")"
        fi
    else
        fail "vmp serve did not answer as expected; its log:"
        sed 's/^/     | /' "$WORK/serve.log" | tail -40
    fi
    if kill -0 "$SERVE_PID" 2>/dev/null; then
        # It parks first (shutdown_timeout_s); never engaged here, so it should be quick.
        kill -TERM "$SERVE_PID"
        for _ in $(seq 150); do kill -0 "$SERVE_PID" 2>/dev/null || break; sleep 0.1; done
        if kill -0 "$SERVE_PID" 2>/dev/null; then
            fail "vmp serve still running 15 s after SIGTERM"
        else
            pass "vmp serve exited on SIGTERM"
        fi
    fi
    SERVE_PID=""
fi

summary
[[ $FAILED -eq 0 ]]
