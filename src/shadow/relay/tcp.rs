//! The TCP relay: every accepted host connection gets its own connection to the real
//! controller and two pump threads (host → real, real → host) that write what they read at
//! once (`TCP_NODELAY` on both sides) and then hand the copy on. A side that closes is
//! half-closed on the other (`shutdown(Write)`); an error closes both. The accepting thread
//! and every pump thread are scheduled by the [`Tuning`] (`--rt-priority`, `--cpu`; the pumps
//! block in `read`, `--busy-poll` is UDP's).

use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::Duration;

use vmp_protocol::Peer;

use super::udp::is_timeout;
use super::{Dir, Tap, Tuning, POLL};
use crate::shadow::ShadowError;
use crate::sys::poll::{self, Wait};

/// How long a new host connection waits for the real controller to accept.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(2);

const BUF: usize = 16_384;

/// Bind every listening address, before any thread starts.
pub fn bind_all(addrs: &[SocketAddr]) -> Result<Vec<TcpListener>, ShadowError> {
    addrs
        .iter()
        .map(|a| {
            TcpListener::bind(a).map_err(|source| ShadowError::Bind {
                proto: "tcp",
                addr: *a,
                source,
            })
        })
        .collect()
}

/// Accept host connections on `listener` and relay each to `real`.
pub fn spawn(
    listener: TcpListener,
    real: SocketAddr,
    tuning: Tuning,
    tap: Tap,
) -> io::Result<JoinHandle<()>> {
    listener.set_nonblocking(true)?;
    std::thread::Builder::new()
        .name("shadow-tcp".into())
        .spawn(move || {
            tuning.apply("the TCP accepting thread", false, &tap.counters);
            accept_loop(listener, real, &tuning, tap)
        })
}

fn accept_loop(listener: TcpListener, real: SocketAddr, tuning: &Tuning, tap: Tap) {
    let mut threads: Vec<JoinHandle<()>> = Vec::new();
    while !tap.stopped() {
        let (host, addr) = match listener.accept() {
            Ok(x) => x,
            Err(e) if is_timeout(&e) => {
                // Asleep until a host connects (or the stop flag's next look): no wake-ups
                // on the relay's CPU while nobody does.
                wait_readable(&listener, POLL);
                continue;
            }
            Err(e) => {
                // EMFILE and the like: wait a little and go on accepting.
                tracing::warn!("shadow: tcp accept: {e}");
                std::thread::sleep(POLL);
                continue;
            }
        };
        tap.counters.tcp_connections.fetch_add(1, Ordering::Relaxed);
        match connect(host, addr, real, tuning, &tap) {
            Ok(hs) => {
                threads.retain(|h| !h.is_finished());
                threads.extend(hs);
            }
            Err(e) => {
                tap.counters
                    .tcp_upstream_failures
                    .fetch_add(1, Ordering::Relaxed);
                tracing::warn!("shadow: tcp {addr}: the real controller at {real}: {e}");
            }
        }
    }
    for h in threads {
        let _ = h.join();
    }
}

/// Block until `l` has a connection to accept, at most `timeout`.
fn wait_readable(l: &TcpListener, timeout: Duration) {
    use std::os::fd::AsFd;
    poll::wait(l.as_fd(), Wait::Readable, timeout);
}

/// Connect the upstream for host connection `host` and start its two pumps.
fn connect(
    host: TcpStream,
    addr: SocketAddr,
    real: SocketAddr,
    tuning: &Tuning,
    tap: &Tap,
) -> io::Result<Vec<JoinHandle<()>>> {
    host.set_nonblocking(false)?;
    let up = match TcpStream::connect_timeout(&real, CONNECT_TIMEOUT) {
        Ok(u) => u,
        Err(e) => {
            // The host sees the close, as it would see a controller that is not there.
            let _ = host.shutdown(Shutdown::Both);
            return Err(e);
        }
    };
    for s in [&host, &up] {
        s.set_nodelay(true)?;
        s.set_read_timeout(Some(POLL))?;
    }
    let peer = Peer::Tcp(addr);
    let (h_read, h_write) = (host.try_clone()?, host);
    let (u_read, u_write) = (up.try_clone()?, up);
    let (t1, g1) = (tap.clone(), tuning.clone());
    let (t2, g2) = (tap.clone(), tuning.clone());
    Ok(vec![
        std::thread::Builder::new()
            .name("shadow-tcp-up".into())
            .spawn(move || {
                g1.apply("a TCP pump thread", false, &t1.counters);
                pump(h_read, u_write, Dir::HostToReal, peer, t1)
            })?,
        std::thread::Builder::new()
            .name("shadow-tcp-down".into())
            .spawn(move || {
                g2.apply("a TCP pump thread", false, &t2.counters);
                pump(u_read, h_write, Dir::RealToHost, peer, t2)
            })?,
    ])
}

fn pump(mut from: TcpStream, mut to: TcpStream, dir: Dir, peer: Peer, tap: Tap) {
    let mut buf = vec![0u8; BUF];
    loop {
        if tap.stopped() {
            let _ = to.shutdown(Shutdown::Both);
            let _ = from.shutdown(Shutdown::Both);
            break;
        }
        match from.read(&mut buf) {
            Ok(0) => {
                // Orderly close: pass the half-close on.
                let _ = to.shutdown(Shutdown::Write);
                break;
            }
            Ok(n) => {
                let t = tap.now_ns();
                let data = &buf[..n];
                if to.write_all(data).is_err() {
                    tap.send_error();
                    let _ = from.shutdown(Shutdown::Both);
                    let _ = to.shutdown(Shutdown::Both);
                    tap.forwarded(t, dir, peer, data);
                    break;
                }
                tap.forwarded(t, dir, peer, data);
            }
            Err(e) if is_timeout(&e) => continue,
            Err(_) => {
                let _ = from.shutdown(Shutdown::Both);
                let _ = to.shutdown(Shutdown::Both);
                break;
            }
        }
    }
    if dir == Dir::HostToReal {
        tap.closed(peer);
    }
}
