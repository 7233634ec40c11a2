//! The serial transport of `vmp serve` (`[server] serial`): each configured path is a
//! pseudo-terminal ([`Pty`]) whose slave a host opens as its serial port; the bytes are the
//! dialect's stream (`Peer::Serial(i)`, `i` the path's index in the list).
//!
//! - Reading: the master is registered with tokio's [`AsyncFd`] and read when readable, in
//!   bounded bursts (a host that floods the port cannot starve the timer task).
//! - Host closes the port: the master then reads `EIO` ([`ReadOutcome::Closed`]) until the next
//!   host opens it, and is "readable" all that time, so the task does not wait on readiness then:
//!   it tells the dialect (`handle_disconnect`), drops what the terminal still holds
//!   ([`Pty::flush`]: the next host must not read the previous one's replies) and polls every
//!   [`CLOSED_POLL`] until a read no longer says closed.
//! - Writing ([`SerialOut`]): non-blocking; what the terminal does not take at once waits in a
//!   bounded queue (whole transmits only, so a reply frame is never cut — a host reading blind
//!   5-byte chunks would lose sync for ever); a transmit that does not fit is dropped whole and
//!   counted. The driver never blocks on a port.
//!
//! The pseudo-terminal itself (raw mode, the published symlink and its lock, `EIO` once the
//! host closed the port) is [`crate::sys::pty`].

use std::collections::VecDeque;
use std::io;
use std::path::PathBuf;
use std::rc::Rc;

use tokio::io::unix::AsyncFd;
use tokio::io::{Interest, Ready};
use tokio::sync::Notify;

use super::driver::Shared;
use super::ServeError;
use crate::sys::pty::{self, Pty, ReadOutcome, SharedPty, CLOSED_POLL};

// --- The transport ---

/// Reply bytes that may wait for a port whose host does not read (4 KiB is what a Linux
/// terminal itself buffers; this is on top). Transmits beyond are dropped whole and counted.
pub const MAX_SERIAL_PENDING: usize = 16 * 1024;
/// Reads of one burst before the task yields to the others.
const READ_BURST: usize = 8;
const READ_BUF: usize = 16 * 1024;

/// Open every configured pseudo-terminal (before the daemon starts: a path that may not be
/// replaced is an error then, not later).
pub fn open_all(paths: &[PathBuf]) -> Result<Vec<Pty>, ServeError> {
    paths
        .iter()
        .map(|p| {
            Pty::open(Some(p)).map_err(|source| ServeError::OpenPty {
                path: p.display().to_string(),
                source,
            })
        })
        .collect()
}

/// The write side of one port, owned by the driver.
#[derive(Debug)]
pub struct SerialOut {
    pty: Rc<Pty>,
    pending: VecDeque<u8>,
}

/// What became of one transmit.
#[derive(Debug, PartialEq, Eq)]
pub enum SendOutcome {
    /// Taken by the terminal, wholly or partly (the rest queued).
    Sent,
    /// The queue had no room: dropped whole.
    Dropped,
}

impl SerialOut {
    pub fn new(pty: Rc<Pty>) -> SerialOut {
        SerialOut {
            pty,
            pending: VecDeque::new(),
        }
    }

    /// True while queued bytes wait for the terminal to take them.
    pub fn has_pending(&self) -> bool {
        !self.pending.is_empty()
    }

    /// Write queued bytes, as many as the terminal takes now.
    pub fn flush_pending(&mut self) -> io::Result<()> {
        while !self.pending.is_empty() {
            let (a, _) = self.pending.as_slices();
            let n = self.pty.write(a)?;
            if n == 0 {
                break;
            }
            self.pending.drain(..n);
        }
        Ok(())
    }

    /// Send one transmit (a whole number of the dialect's frames).
    pub fn send(&mut self, payload: &[u8]) -> io::Result<SendOutcome> {
        self.flush_pending()?;
        if self.pending.is_empty() {
            let n = self.pty.write(payload)?;
            if n == payload.len() {
                return Ok(SendOutcome::Sent);
            }
            if payload.len() - n > MAX_SERIAL_PENDING && n == 0 {
                return Ok(SendOutcome::Dropped);
            }
            // The head is in the terminal: the rest must follow, or the frame is cut.
            self.pending.extend(&payload[n..]);
            return Ok(SendOutcome::Sent);
        }
        if self.pending.len() + payload.len() > MAX_SERIAL_PENDING {
            return Ok(SendOutcome::Dropped);
        }
        self.pending.extend(payload);
        Ok(SendOutcome::Sent)
    }

    /// The host closed the port: forget what it did not read.
    pub fn reset(&mut self) -> io::Result<()> {
        self.pending.clear();
        self.pty.flush()
    }
}

/// Hand every port to the driver and start its task; returns the `listening serial LINK ->
/// /dev/pts/N` lines to announce.
pub fn spawn_all(
    driver: &Shared,
    ptys: Vec<Pty>,
    wake: &Rc<Notify>,
) -> Result<Vec<String>, ServeError> {
    let mut lines = Vec::new();
    for pty in ptys {
        let pty = Rc::new(pty);
        let link = pty
            .link()
            .map(|l| l.display().to_string())
            .unwrap_or_default();
        lines.push(format!(
            "listening serial {link} -> {}",
            pty.slave_path().display()
        ));
        // The Pty is shared with the SerialOut.
        let fd =
            pty::watch(pty.clone(), Interest::READABLE | Interest::WRITABLE).map_err(|source| {
                ServeError::WatchPty {
                    link: link.clone(),
                    source,
                }
            })?;
        let index = driver.borrow_mut().add_serial(SerialOut::new(pty));
        tokio::task::spawn_local(serial_task(driver.clone(), index, fd, wake.clone()));
    }
    Ok(lines)
}

/// Serve one port for ever.
async fn serial_task(driver: Shared, index: u32, fd: AsyncFd<SharedPty>, wake: Rc<Notify>) {
    let mut buf = vec![0u8; READ_BUF];
    loop {
        let interest = if driver.borrow().serial_pending(index) {
            Interest::READABLE | Interest::WRITABLE
        } else {
            Interest::READABLE
        };
        let mut guard = match fd.ready(interest).await {
            Ok(g) => g,
            Err(e) => {
                driver.borrow_mut().on_recv_error("serial poll", &e);
                tokio::time::sleep(CLOSED_POLL).await;
                continue;
            }
        };
        let ready = guard.ready();
        if ready.is_writable() {
            driver.borrow_mut().on_serial_writable(index);
            if driver.borrow().serial_pending(index) {
                guard.clear_ready_matching(Ready::WRITABLE);
            }
        }
        if !(ready.is_readable() || ready.is_read_closed()) {
            continue;
        }
        let mut closed = false;
        let mut burst = 0;
        loop {
            match fd.get_ref().0.read(&mut buf) {
                Ok(ReadOutcome::Data(n)) => {
                    driver.borrow_mut().on_serial(index, &buf[..n]);
                    wake.notify_one();
                    burst += 1;
                    if burst >= READ_BURST {
                        break;
                    }
                }
                Ok(ReadOutcome::WouldBlock) => {
                    guard.clear_ready_matching(Ready::READABLE | Ready::READ_CLOSED);
                    break;
                }
                Ok(ReadOutcome::Closed) => {
                    closed = true;
                    break;
                }
                Err(e) => {
                    driver.borrow_mut().on_recv_error("serial read", &e);
                    closed = true;
                    break;
                }
            }
        }
        drop(guard);
        if closed {
            driver.borrow_mut().on_serial_closed(index);
            wake.notify_one();
            wait_for_host(&driver, index, &fd, &mut buf, &wake).await;
        } else {
            tokio::task::yield_now().await;
        }
    }
}

/// No host has the port open: poll on a timer until one has (a read that no longer says
/// closed), handing over what it already sent.
async fn wait_for_host(
    driver: &Shared,
    index: u32,
    fd: &AsyncFd<SharedPty>,
    buf: &mut [u8],
    wake: &Rc<Notify>,
) {
    loop {
        tokio::time::sleep(CLOSED_POLL).await;
        match fd.get_ref().0.read(buf) {
            Ok(ReadOutcome::Closed) | Err(_) => continue,
            Ok(ReadOutcome::WouldBlock) => return,
            Ok(ReadOutcome::Data(n)) => {
                driver.borrow_mut().on_serial(index, &buf[..n]);
                wake.notify_one();
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};
    use std::time::Duration;

    /// A host that does not read: transmits queue up to the bound, then are dropped whole;
    /// when the host reads, what arrives is whole frames in order, none cut.
    #[test]
    fn an_unread_port_drops_whole_transmits_and_never_cuts_a_frame() {
        let dir = std::env::temp_dir().join(format!("vmp-serial-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("tty");
        let pty = Rc::new(Pty::open(Some(&link)).unwrap());
        let mut host = pty::open_terminal(&link, true).unwrap();
        let mut out = SerialOut::new(pty.clone());
        // Transmits of 3 frames (15 bytes), numbered, until the queue is full.
        let frame = |k: u32| {
            let [_, _, a, b] = k.to_be_bytes();
            [b'[', b'A', a, b, b']']
        };
        // (The terminal drains into the slave's buffer asynchronously, so a transmit may fit
        // again after some were dropped: the sent ones are recorded, not assumed contiguous.)
        let mut sent: Vec<u32> = Vec::new();
        let mut dropped = 0u32;
        for t in 0..20_000u32 {
            let payload: Vec<u8> = (0..3).flat_map(|i| frame(t * 3 + i)).collect();
            match out.send(&payload).unwrap() {
                SendOutcome::Sent => sent.push(t),
                SendOutcome::Dropped => dropped += 1,
            }
            assert!(out.pending.len() <= MAX_SERIAL_PENDING + 15);
        }
        assert!(
            !sent.is_empty() && dropped > 0,
            "sent {}, dropped {dropped}",
            sent.len()
        );
        // The host reads everything: whole frames, in order, exactly the sent ones.
        let mut got = Vec::new();
        let mut buf = [0u8; 4096];
        for _ in 0..10_000 {
            out.flush_pending().unwrap();
            match host.read(&mut buf) {
                Ok(n) if n > 0 => got.extend_from_slice(&buf[..n]),
                _ if !out.has_pending() => break,
                _ => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        assert!(!out.has_pending());
        assert_eq!(got.len(), sent.len() * 15);
        let want = sent
            .iter()
            .flat_map(|&t| (0..3).map(move |i| frame(t * 3 + i)));
        for (k, (f, w)) in got.chunks(5).zip(want).enumerate() {
            assert_eq!(f, w, "frame {k}");
        }
        // The host goes away: the port forgets what it held.
        drop(host);
        out.send(&frame(1)).unwrap();
        out.reset().unwrap();
        assert!(!out.has_pending());
    }

    /// Regression (CI, `serve_smc3::a_closed_pty_is_polled_not_spun`): a host closed the port
    /// and the next one opened it and sent `[ver]` at once; the daemon's flush on close was a
    /// `tcflush(master, TCIOFLUSH)`, which threw that `[ver]` away (the master's input queue is
    /// the new host's commands) and left the old host's unread replies in the slave's queue
    /// for the new host to read. The flush must do the opposite of both.
    mod regression_flush_on_close_dropped_the_next_hosts_command {
        use super::*;

        #[test]
        fn the_next_hosts_command_survives_and_the_old_replies_do_not() {
            let dir = std::env::temp_dir().join(format!("vmp-pty-flush-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let link = dir.join("tty");
            let pty = Rc::new(Pty::open(Some(&link)).unwrap());
            let open_host = || pty::open_terminal(&link, true).unwrap();
            let settle = || std::thread::sleep(Duration::from_millis(20));
            let mut buf = [0u8; 64];
            // The old host leaves a reply unread and closes the port.
            let old = open_host();
            assert_eq!(pty.write(b"[stale]").unwrap(), 7);
            drop(old);
            settle();
            assert_eq!(pty.read(&mut buf).unwrap(), ReadOutcome::Closed);
            // The next host opens it and sends before the daemon has flushed.
            let mut new = open_host();
            new.write_all(b"[ver]").unwrap();
            settle();
            let mut out = SerialOut::new(pty.clone());
            out.reset().unwrap();
            settle();
            assert_eq!(pty.read(&mut buf).unwrap(), ReadOutcome::Data(5));
            assert_eq!(&buf[..5], b"[ver]", "the next host's command is kept");
            match new.read(&mut buf) {
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                other => panic!("the next host read the old host's reply: {other:?}"),
            }
            // And what the daemon sends now reaches the next host.
            assert_eq!(pty.write(b"[fresh]").unwrap(), 7);
            settle();
            let n = new.read(&mut buf).unwrap();
            assert_eq!(&buf[..n], b"[fresh]");
        }
    }
}
