//! `vmp health [ADDR]`: ask a running daemon's `GET /health` (the container's health check:
//! the image has no shell and no HTTP client but vmp).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

/// The address `vmp health` asks unless told: the default `[server] http`.
pub const DEFAULT_HEALTH_ADDR: &str = "127.0.0.1:7480";

/// Why the daemon is not healthy, or could not be asked.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    #[error("cannot reach {addr}")]
    Connect {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("{addr}: cannot talk to it")]
    Io {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("{addr}: not an HTTP response")]
    NotHttp { addr: SocketAddr },
    #[error("{addr}: HTTP {status}: {body}")]
    Unhealthy {
        addr: SocketAddr,
        status: u16,
        body: String,
    },
}

/// `GET /health` on `addr`; the body when the answer is 200.
pub fn health(addr: SocketAddr, timeout: Duration) -> Result<String, ProbeError> {
    let mut s = TcpStream::connect_timeout(&addr, timeout)
        .map_err(|source| ProbeError::Connect { addr, source })?;
    let io = |source| ProbeError::Io { addr, source };
    s.set_read_timeout(Some(timeout)).map_err(io)?;
    s.set_write_timeout(Some(timeout)).map_err(io)?;
    s.write_all(b"GET /health HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n")
        .map_err(io)?;
    let mut buf = Vec::new();
    // At most 64 KiB: a health answer is a line.
    s.take(64 * 1024).read_to_end(&mut buf).map_err(io)?;
    let text = String::from_utf8_lossy(&buf);
    let (head, body) = text
        .split_once("\r\n\r\n")
        .ok_or(ProbeError::NotHttp { addr })?;
    let status = head
        .strip_prefix("HTTP/1.")
        .and_then(|r| r.get(2..5))
        .and_then(|c| c.parse::<u16>().ok())
        .ok_or(ProbeError::NotHttp { addr })?;
    let body = body.trim().to_string();
    if status == 200 {
        Ok(body)
    } else {
        Err(ProbeError::Unhealthy { addr, status, body })
    }
}
