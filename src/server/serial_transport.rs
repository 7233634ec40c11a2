//! The pseudo-terminal transport of `vmp serve` (`[server] serial`): each configured path is a
//! [`Pty`] whose slave a host opens as its serial port; the bytes are the dialect's stream
//! (`Peer::Serial(i)`, `i` the path's index in the list).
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

use std::cell::RefCell;
use std::collections::VecDeque;
use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::path::PathBuf;
use std::rc::Rc;
use std::time::Duration;

use anyhow::Context;
use tokio::io::unix::AsyncFd;
use tokio::io::{Interest, Ready};
use tokio::sync::Notify;

use super::driver::Driver;
use super::serial::{Pty, ReadOutcome};

/// While no host has the port open, look again this often.
pub const CLOSED_POLL: Duration = Duration::from_millis(20);
/// Reply bytes that may wait for a port whose host does not read (4 KiB is what a Linux
/// terminal itself buffers; this is on top). Transmits beyond are dropped whole and counted.
pub const MAX_SERIAL_PENDING: usize = 16 * 1024;
/// Reads of one burst before the task yields to the others.
const READ_BURST: usize = 8;
const READ_BUF: usize = 16 * 1024;

/// Open every configured pseudo-terminal (before the daemon starts: a path that may not be
/// replaced is an error then, not later).
pub fn open_all(paths: &[PathBuf]) -> anyhow::Result<Vec<Pty>> {
    paths
        .iter()
        .map(|p| {
            Pty::open(Some(p))
                .with_context(|| format!("cannot open a pseudo-terminal at {}", p.display()))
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
    pub fn reset(&mut self) {
        self.pending.clear();
        self.pty.flush();
    }
}

/// The master's descriptor for [`AsyncFd`] (the [`Pty`] is shared with the [`SerialOut`]).
struct PtyFd(Rc<Pty>);

impl AsRawFd for PtyFd {
    fn as_raw_fd(&self) -> RawFd {
        self.0.as_raw_fd()
    }
}

/// Hand every port to the driver and start its task; returns the `listening serial LINK ->
/// /dev/pts/N` lines to announce.
pub fn spawn_all(
    driver: &Rc<RefCell<Driver>>,
    ptys: Vec<Pty>,
    wake: &Rc<Notify>,
) -> anyhow::Result<Vec<String>> {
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
        // SAFETY: PtyFd holds an Rc of the Pty, whose OwnedFd stays open and unchanged for as
        // long as this AsyncFd lives.
        let fd = unsafe {
            AsyncFd::register_with_interest(
                PtyFd(pty.clone()),
                Interest::READABLE | Interest::WRITABLE,
            )
        }
        .map_err(io::Error::from)
        .with_context(|| format!("cannot watch the pseudo-terminal of {link}"))?;
        let index = driver.borrow_mut().add_serial(SerialOut::new(pty));
        tokio::task::spawn_local(serial_task(driver.clone(), index, fd, wake.clone()));
    }
    Ok(lines)
}

/// Serve one port for ever.
async fn serial_task(
    driver: Rc<RefCell<Driver>>,
    index: u32,
    fd: AsyncFd<PtyFd>,
    wake: Rc<Notify>,
) {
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
    driver: &Rc<RefCell<Driver>>,
    index: u32,
    fd: &AsyncFd<PtyFd>,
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
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;

    /// A host that does not read: transmits queue up to the bound, then are dropped whole;
    /// when the host reads, what arrives is whole frames in order, none cut.
    #[test]
    fn an_unread_port_drops_whole_transmits_and_never_cuts_a_frame() {
        let dir = std::env::temp_dir().join(format!("vmp-serial-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("tty");
        let pty = Rc::new(Pty::open(Some(&link)).unwrap());
        let mut host = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
            .open(&link)
            .unwrap();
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
        out.reset();
        assert!(!out.has_pending());
    }
}
