# vmp container image, built from source (needs a registry for the Rust base image).
#
#   docker build -f docker/Dockerfile -t vmp:latest .
#   podman build --format docker -f docker/Dockerfile -t vmp:latest .
#
# The build context is the repository root. `docker/Dockerfile.dockerignore` keeps `target/` and
# other local state out of it (Docker with BuildKit reads it; podman: add
# `--ignorefile docker/Dockerfile.dockerignore`).
#
# Where no registry is reachable, build the binary on the host and package it with
# `docker/Dockerfile.prebuilt` instead (see docker/README.md). The runtime stage below and the one
# in Dockerfile.prebuilt must stay identical apart from where the binary comes from;
# `.ci/image-check.sh` checks that.
#
# podman: pass `--format docker`. The OCI image format has no HEALTHCHECK and podman drops it
# (with a warning) otherwise.

ARG RUST_VERSION=1.95

# --- build stage: a statically linked binary (glibc, +crt-static) -----------------------------
FROM docker.io/library/rust:${RUST_VERSION}-bookworm AS build
WORKDIR /src
COPY . .
# `--target` keeps build scripts and proc macros dynamic; only the vmp binary is linked statically.
RUN CARGO_PROFILE_RELEASE_DEBUG=0 CARGO_PROFILE_RELEASE_STRIP=debuginfo RUSTFLAGS="-C target-feature=+crt-static" \
        cargo build --release --locked --target x86_64-unknown-linux-gnu --bin vmp \
 && install -D -m 0755 target/x86_64-unknown-linux-gnu/release/vmp /out/vmp \
 && ldd /out/vmp 2>&1 | grep -E -q "statically linked|not a dynamic executable" \
 && ! readelf -lW /out/vmp | grep -q INTERP \
 && /out/vmp check config/*.toml >/dev/null

# --- runtime stage (keep identical to docker/Dockerfile.prebuilt) -----------------------------
FROM scratch AS runtime
COPY --from=build /out/vmp /vmp
COPY config/ /config/
LABEL org.opencontainers.image.title="vmp" \
      org.opencontainers.image.description="A virtual motion platform: a drop-in stand-in for a motion platform's controller" \
      org.opencontainers.image.licenses="MIT OR Apache-2.0"
# vmp's own protocol (UDP and TCP), Moog 6DOF2000E (UDP 991, below 1024: see docker/README.md),
# SMC3 over raw TCP, the live view with /metrics and /health (HTTP).
EXPOSE 7400/udp 7400/tcp 991/udp 7410/tcp 7480/tcp
# Non-root; numeric because scratch has no /etc/passwd.
USER 65532:65532
# The running daemon's GET /health on 127.0.0.1:7480 (the image has no shell and no HTTP client:
# `vmp health` is the probe): 200 while the physics ticks and the transports are served.
HEALTHCHECK --interval=30s --timeout=10s --start-period=5s --retries=3 \
    CMD ["/vmp", "health"]
ENTRYPOINT ["/vmp"]
CMD ["serve", "--config", "/config/container.toml"]
