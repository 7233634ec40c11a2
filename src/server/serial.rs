//! A pseudo-terminal that a host opens like a serial device.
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

use std::ffi::CStr;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};

/// The master side of a pseudo-terminal, with its published symlink.
#[derive(Debug)]
pub struct Pty {
    master: OwnedFd,
    slave_path: PathBuf,
    link: Option<PathBuf>,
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

    /// Drop what the terminal holds in both directions (a new host must not read the previous
    /// host's unread replies).
    pub fn flush(&self) {
        // SAFETY: tcflush on our own fd.
        unsafe {
            libc::tcflush(self.master.as_raw_fd(), libc::TCIOFLUSH);
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};
    use std::os::unix::fs::OpenOptionsExt;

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
}
