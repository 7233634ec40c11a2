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
//! ## The pseudo-terminal
//!
//! The daemon holds the master side; the slave's path is published as a stable symlink (e.g.
//! `/tmp/vmp-smc3`) so that a host program configured with that path opens it as it would open
//! `/dev/ttyUSB0`. The slave is put in raw mode (no echo, no line discipline, 8N1) so bytes pass
//! unchanged; the baud rate a host sets is accepted and has no effect.
//!
//! The master is non-blocking. Once a host has opened the slave and closed it again, reading the
//! master fails with `EIO` on Linux until the next host opens it: [`Pty::read`] reports that as
//! [`ReadOutcome::Closed`], so the driver can tell the dialect the host went away and poll again
//! later (the next host that opens the path is a new connection). Before the first host opens
//! it, the master just has nothing to read.

use std::collections::VecDeque;
use std::ffi::CStr;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Duration;

use tokio::io::unix::AsyncFd;
use tokio::io::{Interest, Ready};
use tokio::sync::Notify;

use super::driver::Shared;
use super::ServeError;

// --- The pseudo-terminal ---

/// The master side of a pseudo-terminal, with its published symlink.
#[derive(Debug)]
pub struct Pty {
    master: OwnedFd,
    slave_path: PathBuf,
    link: Option<PathBuf>,
    /// The lock beside the link ([`LinkLock`]), held while the link is ours.
    lock: Option<LinkLock>,
}

/// The lock file of a published link: `LINK.lock`, holding the daemon's pid, under an
/// exclusive `flock` for as long as the daemon serves the link. A second daemon given the same
/// path finds it locked and refuses to start, naming that pid (as a second bind of a port is
/// refused); a lock left by a process that died is no longer locked (the kernel drops a flock
/// with its last descriptor) and is taken over.
#[derive(Debug)]
pub struct LinkLock {
    /// Open for as long as the lock is held (its flock goes with its descriptor).
    _file: std::fs::File,
    path: PathBuf,
}

impl LinkLock {
    /// The lock file's path for `link`: the link's name with `.lock` appended.
    pub fn path_for(link: &Path) -> PathBuf {
        let mut s = link.as_os_str().to_os_string();
        s.push(".lock");
        PathBuf::from(s)
    }

    /// Take the lock of `link`, or say who holds it.
    pub fn take(link: &Path) -> io::Result<LinkLock> {
        use std::io::{Read, Seek, Write};
        let path = LinkLock::path_for(link);
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .custom_flags(libc::O_CLOEXEC | libc::O_NOFOLLOW)
            .open(&path)?;
        // SAFETY: flock on a descriptor we own and keep open.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let e = io::Error::last_os_error();
            if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
                return Err(e);
            }
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            let holder = match text.trim().parse::<u32>() {
                Ok(pid) => {
                    let comm = std::fs::read_to_string(format!("/proc/{pid}/comm"))
                        .map(|c| format!(" ({})", c.trim()))
                        .unwrap_or_default();
                    format!("process {pid}{comm}")
                }
                Err(_) => "another process".to_string(),
            };
            return Err(io::Error::new(
                io::ErrorKind::AddrInUse,
                format!(
                    "{} is served by {holder}: it holds {}",
                    link.display(),
                    path.display()
                ),
            ));
        }
        file.set_len(0)?;
        file.seek(io::SeekFrom::Start(0))?;
        writeln!(file, "{}", std::process::id())?;
        file.flush()?;
        Ok(LinkLock { _file: file, path })
    }
}

impl Drop for LinkLock {
    fn drop(&mut self) {
        // Removed while still locked (the descriptor closes after): a daemon waiting to start
        // finds no lock, or one it can take.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// What a non-blocking read of the master gave.
#[derive(Debug, PartialEq, Eq)]
pub enum ReadOutcome {
    /// This many bytes were read into the buffer.
    Data(usize),
    /// Nothing to read now.
    WouldBlock,
    /// No process has the slave open (the host closed the port).
    Closed,
}

fn cvt(rc: libc::c_int) -> io::Result<libc::c_int> {
    if rc < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(rc)
    }
}

impl Pty {
    /// Open a new pseudo-terminal in raw mode and, if `link` is given, point that path at its
    /// slave (replacing an existing symlink there, refusing to replace anything else).
    pub fn open(link: Option<&Path>) -> io::Result<Pty> {
        // SAFETY: plain libc calls on file descriptors this function owns; every return code is
        // checked, and the fd is wrapped in an OwnedFd at once.
        let master = unsafe {
            let fd = cvt(libc::posix_openpt(
                libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK,
            ))?;
            let master = OwnedFd::from_raw_fd(fd);
            cvt(libc::grantpt(fd))?;
            cvt(libc::unlockpt(fd))?;
            master
        };
        let slave_path = slave_name(master.as_raw_fd())?;
        set_raw(master.as_raw_fd())?;
        // The lock first: a link another daemon serves is not touched.
        let lock = link.map(LinkLock::take).transpose()?;
        let link = match link {
            None => None,
            Some(l) => {
                match std::fs::symlink_metadata(l) {
                    Ok(m) if m.file_type().is_symlink() => std::fs::remove_file(l)?,
                    Ok(_) => {
                        return Err(io::Error::new(
                            io::ErrorKind::AlreadyExists,
                            format!(
                                "{} exists and is not a symlink: not replacing it",
                                l.display()
                            ),
                        ))
                    }
                    Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                    Err(e) => return Err(e),
                }
                std::os::unix::fs::symlink(&slave_path, l)?;
                Some(l.to_path_buf())
            }
        };
        Ok(Pty {
            master,
            slave_path,
            link,
            lock,
        })
    }

    /// The slave device (e.g. `/dev/pts/3`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// The published symlink, if any.
    pub fn link(&self) -> Option<&Path> {
        self.link.as_deref()
    }

    pub fn as_raw_fd(&self) -> RawFd {
        self.master.as_raw_fd()
    }

    /// Non-blocking read from the master.
    pub fn read(&self, buf: &mut [u8]) -> io::Result<ReadOutcome> {
        // SAFETY: reads into a buffer we own, of its length.
        let n = unsafe { libc::read(self.master.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n > 0 {
            return Ok(ReadOutcome::Data(n as usize));
        }
        if n == 0 {
            return Ok(ReadOutcome::Closed);
        }
        let e = io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EAGAIN) => Ok(ReadOutcome::WouldBlock),
            Some(libc::EIO) => Ok(ReadOutcome::Closed),
            Some(libc::EINTR) => Ok(ReadOutcome::WouldBlock),
            _ => Err(e),
        }
    }

    /// Non-blocking write to the master; returns how many bytes were taken (0 when the
    /// terminal's buffer is full or nobody has the slave open).
    pub fn write(&self, data: &[u8]) -> io::Result<usize> {
        // SAFETY: writes from a buffer we own, of its length.
        let n = unsafe { libc::write(self.master.as_raw_fd(), data.as_ptr().cast(), data.len()) };
        if n >= 0 {
            return Ok(n as usize);
        }
        let e = io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EAGAIN) | Some(libc::EIO) | Some(libc::EINTR) => Ok(0),
            _ => Err(e),
        }
    }

    /// Drop the replies the previous host left unread, so that the next host does not read
    /// them. They wait in the *slave's* input queue, which only a flush on the slave side
    /// reaches (`tcflush` on the master, in either direction, leaves them there, and its input
    /// flush would drop what the next host has already sent). So the slave is opened for the
    /// moment of the flush and closed again; the master's input queue, the next host's
    /// commands, is not touched.
    pub fn flush(&self) -> io::Result<()> {
        let slave = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
            .open(&self.slave_path)?;
        // SAFETY: tcflush on a descriptor we own and keep open for the call.
        cvt(unsafe { libc::tcflush(slave.as_raw_fd(), libc::TCIFLUSH) })?;
        Ok(())
    }
}

impl Drop for Pty {
    fn drop(&mut self) {
        if let Some(l) = &self.link {
            // Only remove the link if it still points at our slave.
            if std::fs::read_link(l).ok().as_deref() == Some(self.slave_path.as_path()) {
                let _ = std::fs::remove_file(l);
            }
        }
        // The link is gone: now the lock.
        self.lock.take();
    }
}

fn slave_name(fd: RawFd) -> io::Result<PathBuf> {
    let mut buf = [0 as libc::c_char; 128];
    // SAFETY: ptsname_r writes a NUL-terminated name into our buffer of the given length.
    let rc = unsafe { libc::ptsname_r(fd, buf.as_mut_ptr(), buf.len()) };
    if rc != 0 {
        return Err(io::Error::from_raw_os_error(rc));
    }
    // SAFETY: ptsname_r succeeded, so buf holds a NUL-terminated string.
    let name = unsafe { CStr::from_ptr(buf.as_ptr()) };
    Ok(PathBuf::from(name.to_string_lossy().into_owned()))
}

/// Raw mode on the terminal (applies to the slave's line discipline).
fn set_raw(fd: RawFd) -> io::Result<()> {
    // SAFETY: tcgetattr/cfmakeraw/tcsetattr on our own fd with a termios we own.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        cvt(libc::tcgetattr(fd, &mut t))?;
        libc::cfmakeraw(&mut t);
        cvt(libc::tcsetattr(fd, libc::TCSANOW, &t))?;
    }
    Ok(())
}

// --- The transport ---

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
        // SAFETY: PtyFd holds an Rc of the Pty, whose OwnedFd stays open and unchanged for as
        // long as this AsyncFd lives.
        let fd = unsafe {
            AsyncFd::register_with_interest(
                PtyFd(pty.clone()),
                Interest::READABLE | Interest::WRITABLE,
            )
        }
        .map_err(|e| ServeError::WatchPty {
            link: link.clone(),
            source: io::Error::from(e),
        })?;
        let index = driver.borrow_mut().add_serial(SerialOut::new(pty));
        tokio::task::spawn_local(serial_task(driver.clone(), index, fd, wake.clone()));
    }
    Ok(lines)
}

/// Serve one port for ever.
async fn serial_task(driver: Shared, index: u32, fd: AsyncFd<PtyFd>, wake: Rc<Notify>) {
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
    use std::io::{Read, Write};

    #[test]
    fn bytes_pass_both_ways_unchanged_through_the_symlink() {
        let dir = std::env::temp_dir().join(format!("vmp-pty-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("tty");
        let pty = Pty::open(Some(&link)).unwrap();
        let mut buf = [0u8; 64];
        // Nobody has opened the slave yet: nothing to read (Linux gives EIO only after a hangup).
        assert_eq!(pty.read(&mut buf).unwrap(), ReadOutcome::WouldBlock);
        let mut host = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY)
            .open(&link)
            .unwrap();
        assert_eq!(pty.read(&mut buf).unwrap(), ReadOutcome::WouldBlock);
        // Every byte value, including CR, LF, ^C and 0xFF, passes unchanged (raw mode).
        let all: Vec<u8> = (0..=255u8).collect();
        host.write_all(&all[..64]).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let ReadOutcome::Data(n) = pty.read(&mut buf).unwrap() else {
            panic!("no data")
        };
        assert_eq!(&buf[..n], &all[..n]);
        assert_eq!(pty.write(&all[200..]).unwrap(), 56);
        let mut back = [0u8; 56];
        host.read_exact(&mut back).unwrap();
        assert_eq!(&back[..], &all[200..]);
        drop(host);
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert_eq!(pty.read(&mut buf).unwrap(), ReadOutcome::Closed);
        drop(pty);
        assert!(
            std::fs::symlink_metadata(&link).is_err(),
            "link removed on drop"
        );
    }

    #[test]
    fn refuses_to_replace_a_regular_file() {
        let path = std::env::temp_dir().join(format!("vmp-pty-file-{}", std::process::id()));
        std::fs::write(&path, b"not a tty").unwrap();
        let err = Pty::open(Some(&path)).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::AlreadyExists);
        assert_eq!(std::fs::read(&path).unwrap(), b"not a tty");
        let _ = std::fs::remove_file(path);
    }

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
            let open_host = || {
                std::fs::OpenOptions::new()
                    .read(true)
                    .write(true)
                    .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
                    .open(&link)
                    .unwrap()
            };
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
