//! The serial relay (SMC3): the shadow publishes a pseudo-terminal as `vmp serve` does (the
//! same [`Pty`]: raw mode, a symlink, its lock) and relays it to a real serial device (a path
//! such as `/dev/ttyUSB0`, put in raw mode when it is a terminal). Two threads, one per
//! direction, each waiting in `poll(2)` on its source; what the destination does not take at
//! once is retried until it does (for at most [`WRITE_PATIENCE`]; then the rest is dropped and
//! counted as a send error).

use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::{AsFd, BorrowedFd};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vmp_protocol::Peer;

use super::{Dir, Tap, Tuning, POLL};
use crate::sys::poll::{self, Wait};
use crate::sys::pty::{self, Pty, ReadOutcome, CLOSED_POLL};

/// How long a write waits for a destination that does not take bytes.
pub const WRITE_PATIENCE: Duration = Duration::from_secs(1);

const BUF: usize = 4096;

/// Why the serial relay could not start.
#[derive(Debug, thiserror::Error)]
pub enum SerialError {
    #[error("cannot open the real device {path}")]
    Device {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("cannot open a pseudo-terminal at {path}")]
    Pty {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// The real serial device, opened read-write, non-blocking, not as a controlling terminal.
pub fn open_device(path: &Path) -> Result<File, SerialError> {
    let err = |source| SerialError::Device {
        path: path.to_path_buf(),
        source,
    };
    let f = pty::open_terminal(path, true).map_err(err)?;
    pty::make_raw_if_tty(f.as_fd()).map_err(err)?;
    Ok(f)
}

/// Open the published pseudo-terminal at `link`.
pub fn open_pty(link: &Path) -> Result<Pty, SerialError> {
    Pty::open(Some(link)).map_err(|source| SerialError::Pty {
        path: link.to_path_buf(),
        source,
    })
}

/// Relay line `index` (`Peer::Serial(index)`) between `pty` and `device`, both threads
/// scheduled by `tuning` (`--rt-priority`, `--cpu`; they wait in `poll(2)`, `--busy-poll` is
/// UDP's).
pub fn spawn(
    pty: Pty,
    device: File,
    index: u32,
    tuning: &Tuning,
    tap: Tap,
) -> io::Result<Vec<JoinHandle<()>>> {
    let pty = Arc::new(pty);
    let device = Arc::new(device);
    let (p1, d1, t1, g1) = (pty.clone(), device.clone(), tap.clone(), tuning.clone());
    let g2 = tuning.clone();
    let up = std::thread::Builder::new()
        .name("shadow-serial-up".into())
        .spawn(move || {
            g1.apply("a serial relay thread", false, &t1.counters);
            host_to_real(&p1, &d1, index, &t1)
        })?;
    let down = std::thread::Builder::new()
        .name("shadow-serial-down".into())
        .spawn(move || {
            g2.apply("a serial relay thread", false, &tap.counters);
            real_to_host(&pty, &device, index, &tap)
        })?;
    Ok(vec![up, down])
}

fn host_to_real(pty: &Pty, device: &File, index: u32, tap: &Tap) {
    let mut buf = vec![0u8; BUF];
    let peer = Peer::Serial(index);
    let mut open = false;
    while !tap.stopped() {
        if !poll::wait(pty.as_fd(), Wait::Readable, POLL) {
            continue;
        }
        match pty.read(&mut buf) {
            Ok(ReadOutcome::Data(n)) => {
                open = true;
                let t = tap.now_ns();
                let data = &buf[..n];
                if write_all(device.as_fd(), data, |d| raw_write(device, d)).is_err() {
                    tap.send_error();
                }
                tap.forwarded(t, Dir::HostToReal, peer, data);
            }
            Ok(ReadOutcome::WouldBlock) => {}
            Ok(ReadOutcome::Closed) => {
                if open {
                    open = false;
                    tap.closed(peer);
                }
                // The master is "readable" all the while nobody has the slave open.
                std::thread::sleep(CLOSED_POLL);
            }
            Err(e) => {
                tracing::warn!("shadow: reading the pseudo-terminal: {e}");
                std::thread::sleep(POLL);
            }
        }
    }
}

fn real_to_host(pty: &Pty, device: &File, index: u32, tap: &Tap) {
    let mut buf = vec![0u8; BUF];
    let peer = Peer::Serial(index);
    let mut warned = false;
    while !tap.stopped() {
        if !poll::wait(device.as_fd(), Wait::Readable, POLL) {
            continue;
        }
        let e = match (&*device).read(&mut buf) {
            Ok(n) if n > 0 => {
                let t = tap.now_ns();
                let data = &buf[..n];
                if write_all(pty.as_fd(), data, |d| pty.write(d)).is_err() {
                    tap.send_error();
                }
                tap.forwarded(t, Dir::RealToHost, peer, data);
                continue;
            }
            Err(e) if is_retry(&e) => continue,
            Ok(_) => io::Error::from(io::ErrorKind::UnexpectedEof),
            Err(e) => e,
        };
        // End of file or EIO: the device went away (unplugged, its other end closed).
        if !warned {
            warned = true;
            tracing::warn!("shadow: the real device reads nothing ({e}); retrying");
        }
        std::thread::sleep(CLOSED_POLL);
    }
}

/// A read or write to try again (`EAGAIN`, `EINTR`).
fn is_retry(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
    )
}

/// One non-blocking write to the device: what it took, 0 when it takes nothing now.
fn raw_write(mut device: &File, data: &[u8]) -> io::Result<usize> {
    match device.write(data) {
        Err(e) if is_retry(&e) => Ok(0),
        other => other,
    }
}

/// Write all of `data` with `write` (which takes what it can, 0 when full), waiting for
/// `fd` to be writable in between, for at most [`WRITE_PATIENCE`].
fn write_all(
    fd: BorrowedFd<'_>,
    mut data: &[u8],
    mut write: impl FnMut(&[u8]) -> io::Result<usize>,
) -> io::Result<()> {
    let start = Instant::now();
    while !data.is_empty() {
        let n = write(data)?;
        data = &data[n..];
        if data.is_empty() {
            break;
        }
        if start.elapsed() > WRITE_PATIENCE {
            return Err(io::Error::new(
                io::ErrorKind::TimedOut,
                "the destination takes no bytes",
            ));
        }
        if n == 0 {
            poll::wait(fd, Wait::Writable, Duration::from_millis(10));
        }
    }
    Ok(())
}
