//! The UDP relay. One thread per listening socket reads the hosts' datagrams; each host source
//! address gets an upstream socket of its own, connected to the real controller, and a thread
//! that reads the controller's datagrams on it and sends them back to that host from the
//! listening socket (so the host sees replies from the address it sent to). Forward first,
//! then the copy to the model side.

use std::collections::HashMap;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;

use vmp_protocol::Peer;

use super::{Dir, Tap, POLL};

/// Host sources given an upstream socket at most; datagrams from further new sources are not
/// relayed (counted in [`super::RelayCounters::sources_refused`]).
pub const MAX_UPSTREAMS: usize = 256;

/// The largest datagram relayed (bigger ones are truncated by the kernel, as for any reader
/// with this buffer: no UDP payload over IPv4 exceeds it).
const BUF: usize = 65_536;

/// Bind every listening address (port 0 picks one), before any thread starts.
pub fn bind_all(addrs: &[SocketAddr]) -> anyhow::Result<Vec<UdpSocket>> {
    use anyhow::Context;
    addrs
        .iter()
        .map(|a| UdpSocket::bind(a).with_context(|| format!("cannot bind udp {a}")))
        .collect()
}

/// Start the relay of `listen` to `real`; returns the listening thread (it joins the
/// upstream threads it started before it returns).
pub fn spawn(listen: UdpSocket, real: SocketAddr, tap: Tap) -> io::Result<JoinHandle<()>> {
    listen.set_read_timeout(Some(POLL))?;
    std::thread::Builder::new()
        .name("shadow-udp".into())
        .spawn(move || listen_loop(listen, real, tap))
}

fn upstream_socket(real: SocketAddr) -> io::Result<UdpSocket> {
    let local: SocketAddr = if real.is_ipv6() {
        SocketAddr::from((std::net::Ipv6Addr::UNSPECIFIED, 0))
    } else {
        SocketAddr::from((std::net::Ipv4Addr::UNSPECIFIED, 0))
    };
    let s = UdpSocket::bind(local)?;
    s.connect(real)?;
    s.set_read_timeout(Some(POLL))?;
    Ok(s)
}

fn listen_loop(listen: UdpSocket, real: SocketAddr, tap: Tap) {
    let mut buf = vec![0u8; BUF];
    let mut ups: HashMap<SocketAddr, UdpSocket> = HashMap::new();
    let mut threads = Vec::new();
    while !tap.stopped() {
        let (n, src) = match listen.recv_from(&mut buf) {
            Ok(x) => x,
            Err(e) if is_timeout(&e) => continue,
            // An ICMP error for an earlier reply to a host that went away, and the like: the
            // socket stays usable.
            Err(_) => continue,
        };
        let t = tap.now_ns();
        let up = match ups.get(&src) {
            Some(u) => u,
            None => {
                if ups.len() >= MAX_UPSTREAMS {
                    tap.counters.sources_refused.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let made = upstream_socket(real).and_then(|u| {
                    let back = listen.try_clone()?;
                    let reader = u.try_clone()?;
                    let tap2 = tap.clone();
                    let h = std::thread::Builder::new()
                        .name("shadow-udp-up".into())
                        .spawn(move || upstream_loop(reader, back, src, tap2))?;
                    threads.push(h);
                    Ok(u)
                });
                match made {
                    Ok(u) => {
                        tap.counters.upstreams.fetch_add(1, Ordering::Relaxed);
                        ups.entry(src).or_insert(u)
                    }
                    Err(e) => {
                        tracing::warn!("shadow: no upstream socket for {src}: {e}");
                        tap.send_error();
                        continue;
                    }
                }
            }
        };
        let data = &buf[..n];
        if up.send(data).is_err() {
            tap.send_error();
        }
        tap.forwarded(t, Dir::HostToReal, Peer::Udp(src), data);
    }
    for h in threads {
        let _ = h.join();
    }
}

/// The real controller's datagrams for host `host`, back to it from the listening socket.
fn upstream_loop(up: UdpSocket, back: UdpSocket, host: SocketAddr, tap: Tap) {
    let mut buf = vec![0u8; BUF];
    while !tap.stopped() {
        let n = match up.recv(&mut buf) {
            Ok(n) => n,
            Err(e) if is_timeout(&e) => continue,
            // ECONNREFUSED: the real controller's port is closed (ICMP); keep listening.
            Err(_) => continue,
        };
        let t = tap.now_ns();
        let data = &buf[..n];
        if back.send_to(data, host).is_err() {
            tap.send_error();
        }
        tap.forwarded(t, Dir::RealToHost, Peer::Udp(host), data);
    }
}

pub(super) fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
    )
}
