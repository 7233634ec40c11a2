//! Pseudo-terminals: the master side held by vmp, the slave's path published as a stable
//! symlink (e.g. `/tmp/vmp-smc3`) so that a host program configured with that path opens it as
//! it would open `/dev/ttyUSB0`. The slave is put in raw mode (no echo, no line discipline,
//! 8N1) so bytes pass unchanged; the baud rate a host sets is accepted and has no effect.
//!
//! The master is non-blocking. Once a host has opened the slave and closed it again, reading the
//! master fails with `EIO` on Linux until the next host opens it: [`Pty::read`] reports that as
//! [`ReadOutcome::Closed`], so the caller can tell the host went away and poll again later
//! ([`CLOSED_POLL`]). Before the first host opens it, the master just has nothing to read.
//!
//! A published link is guarded by a lock file ([`LinkLock`]): a second process given the same
//! path refuses to start, naming the first.

use std::ffi::CStr;
use std::fs::File;
use std::io;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Duration;

use tokio::io::unix::AsyncFd;
use tokio::io::Interest;

use super::cvt;

/// While no host has a port open, look again this often (a master is "readable" all the while
/// nobody has its slave open, so a reader polls instead of waiting on readiness then).
pub const CLOSED_POLL: Duration = Duration::from_millis(20);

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

    /// The master's descriptor, borrowed (to wait on it with [`super::poll`]).
    pub fn as_fd(&self) -> BorrowedFd<'_> {
        self.master.as_fd()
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
        let slave = open_terminal(&self.slave_path, true)?;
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

/// Open a terminal device (a serial port, a pty's slave) read-write, not as the controlling
/// terminal; non-blocking with `nonblocking`.
pub fn open_terminal(path: &Path, nonblocking: bool) -> io::Result<File> {
    let flags = if nonblocking {
        libc::O_NOCTTY | libc::O_NONBLOCK
    } else {
        libc::O_NOCTTY
    };
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(flags)
        .open(path)
}

/// Put `fd` in raw mode if it is a terminal (a serial device; a pipe or a file is left as it
/// is). An error only if the terminal refuses the raw settings.
pub fn make_raw_if_tty(fd: BorrowedFd<'_>) -> io::Result<()> {
    let fd = fd.as_raw_fd();
    // SAFETY: isatty/tcgetattr/cfmakeraw/tcsetattr on a descriptor the caller keeps open for
    // the call, with a termios we own.
    unsafe {
        if libc::isatty(fd) == 1 {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(fd, &mut t) == 0 {
                libc::cfmakeraw(&mut t);
                if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
                    return Err(io::Error::last_os_error());
                }
            }
        }
    }
    Ok(())
}

/// A [`Pty`] shared between its reader and its writer, as tokio's reactor watches it.
#[derive(Debug)]
pub struct SharedPty(pub Rc<Pty>);

impl AsRawFd for SharedPty {
    fn as_raw_fd(&self) -> RawFd {
        self.0.as_raw_fd()
    }
}

/// Register `pty` with the current tokio reactor for `interest`.
pub fn watch(pty: Rc<Pty>, interest: Interest) -> io::Result<AsyncFd<SharedPty>> {
    // SAFETY: SharedPty holds an Rc of the Pty, whose OwnedFd stays open and unchanged for as
    // long as this AsyncFd (which owns the Rc) lives; as_raw_fd always returns that descriptor.
    unsafe { AsyncFd::register_with_interest(SharedPty(pty), interest) }.map_err(io::Error::from)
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
        let mut host = open_terminal(&link, false).unwrap();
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

    /// A second pty given a link the first one serves is refused, naming this process.
    #[test]
    fn a_served_link_is_refused_naming_its_holder() {
        let dir = std::env::temp_dir().join(format!("vmp-pty-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("tty");
        let first = Pty::open(Some(&link)).unwrap();
        let err = Pty::open(Some(&link)).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::AddrInUse);
        assert!(
            err.to_string()
                .contains(&format!("process {}", std::process::id())),
            "{err}"
        );
        drop(first);
        Pty::open(Some(&link)).expect("free again once the first is gone");
    }

    /// Raw mode on something that is not a terminal leaves it alone.
    #[test]
    fn raw_mode_skips_what_is_not_a_terminal() {
        let f = tempfile::tempfile().unwrap();
        make_raw_if_tty(f.as_fd()).unwrap();
    }
}
