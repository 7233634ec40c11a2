//! `poll(2)`: wait, at most a timeout, until descriptors are readable or writable.
//!
//! A [`PollSet`] keeps the raw numbers of the descriptors it was given; one closed since is
//! reported by the kernel as invalid (`POLLNVAL`, counted as ready), never read from.

use std::os::fd::{AsRawFd, BorrowedFd};
use std::time::Duration;

/// What to wait for on a descriptor.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Wait {
    Readable,
    Writable,
}

impl Wait {
    fn events(self) -> libc::c_short {
        match self {
            Wait::Readable => libc::POLLIN,
            Wait::Writable => libc::POLLOUT,
        }
    }
}

/// A set of descriptors to wait on together, in the order they were added.
#[derive(Debug, Default)]
pub struct PollSet {
    fds: Vec<libc::pollfd>,
}

impl PollSet {
    pub fn new() -> PollSet {
        PollSet::default()
    }

    /// Add `fd` (its index is the number of descriptors added before it).
    pub fn push(&mut self, fd: BorrowedFd<'_>, what: Wait) {
        self.fds.push(libc::pollfd {
            fd: fd.as_raw_fd(),
            events: what.events(),
            revents: 0,
        });
    }

    /// Block at most `timeout` (rounded down to ms); true if a descriptor is ready (or has an
    /// error to read). An interrupted or failed wait is false.
    pub fn wait(&mut self, timeout: Duration) -> bool {
        for f in &mut self.fds {
            f.revents = 0;
        }
        // SAFETY: poll on pollfds we own, of their number; poll only reads their numbers and
        // writes their revents.
        let rc = unsafe {
            libc::poll(
                self.fds.as_mut_ptr(),
                self.fds.len() as libc::nfds_t,
                millis(timeout),
            )
        };
        rc > 0
    }

    /// Whether descriptor `i` was found ready by the last [`PollSet::wait`] (false for one
    /// added since, or past the end).
    pub fn ready(&self, i: usize) -> bool {
        self.fds.get(i).is_some_and(|f| f.revents != 0)
    }
}

/// Wait at most `timeout` until `fd` is readable (or writable); true if it is.
pub fn wait(fd: BorrowedFd<'_>, what: Wait, timeout: Duration) -> bool {
    let mut set = PollSet::new();
    set.push(fd, what);
    set.wait(timeout)
}

fn millis(d: Duration) -> libc::c_int {
    libc::c_int::try_from(d.as_millis()).unwrap_or(libc::c_int::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::UdpSocket;
    use std::os::fd::AsFd;
    use std::time::Instant;

    /// A socket with nothing to read times out; the one a datagram reached is ready, the
    /// other is not.
    #[test]
    fn only_the_socket_with_a_datagram_is_ready() {
        let a = UdpSocket::bind("127.0.0.1:0").unwrap();
        let b = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut set = PollSet::new();
        set.push(a.as_fd(), Wait::Readable);
        set.push(b.as_fd(), Wait::Readable);
        let start = Instant::now();
        assert!(!set.wait(Duration::from_millis(20)));
        assert!(start.elapsed() >= Duration::from_millis(15));
        b.send_to(b"x", b.local_addr().unwrap()).unwrap();
        assert!(set.wait(Duration::from_secs(1)));
        assert!(!set.ready(0));
        assert!(set.ready(1));
        assert!(!set.ready(2));
        assert!(wait(b.as_fd(), Wait::Writable, Duration::ZERO));
    }
}
