//! The one room that talks to the operating system: every `libc` call and every `unsafe`
//! block of the crate is here, behind safe functions.
//!
//! - [`sched`]: real-time priority (SCHED_FIFO), CPU pinning and affinity, memory locking,
//!   timer slack, nice values, the RT-throttling check.
//! - [`resource`]: resource limits and usage (descriptors, CPU time, the page size, the
//!   wall clock in ns).
//! - `signal`: SIGINT and SIGTERM blocked and waited for.
//! - `pty`: pseudo-terminals published as a symlink, raw mode on a terminal.
//! - `timer`: a one-shot timerfd with microsecond resolution, for tokio.
//! - `poll`: `poll(2)` on a set of descriptors.
//! - `socket`: socket options, `recvmmsg` batches with the kernel's drop counter, the ICMP
//!   error queue.
//! - `packet`: an `AF_PACKET` tap with a socket filter and kernel timestamps.
//!
//! Set-up calls (a priority, a pin, a lock, a signal mask) return [`Error`]; calls on the
//! I/O path (reads, writes, receives, socket options) return [`std::io::Error`], whose kind
//! (`WouldBlock`, `AlreadyExists`, …) is what their callers branch on. This module depends on
//! nothing else of vmp: std, libc, thiserror, and tokio's reactor (the timerfd and a pty are
//! registered with it, which is `unsafe`).

pub(crate) mod packet;
pub(crate) mod poll;
pub(crate) mod pty;
pub mod resource;
pub mod sched;
pub(crate) mod signal;
pub(crate) mod socket;
pub(crate) mod timer;

use std::io;

/// Why a set-up call of the operating system failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The kernel refused (its `errno`).
    #[error(transparent)]
    Os(#[from] io::Error),
    /// A CPU number past what a CPU set can hold.
    #[error("CPU {0} is beyond the CPU set size")]
    CpuOutOfRange(usize),
    /// A finite memory-lock limit, with which locking future pages makes later allocations
    /// fail.
    #[error(
        "RLIMIT_MEMLOCK is {kib} KiB; raise it to unlimited (`ulimit -l unlimited`, \
         `--ulimit memlock=-1`) so later allocations cannot fail"
    )]
    MemlockLimit { kib: u64 },
    /// Not available on this operating system.
    #[error("{0} is only supported on Linux")]
    Unsupported(&'static str),
}

impl From<Error> for io::Error {
    fn from(e: Error) -> io::Error {
        match e {
            Error::Os(e) => e,
            other => io::Error::other(other),
        }
    }
}

/// A libc return code as a result: negative is `errno`'s error, else the value.
fn cvt(rc: libc::c_int) -> io::Result<libc::c_int> {
    if rc < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(rc)
    }
}

/// A duration as a `timespec`.
fn timespec(d: std::time::Duration) -> libc::timespec {
    libc::timespec {
        tv_sec: libc::time_t::try_from(d.as_secs()).unwrap_or(libc::time_t::MAX),
        tv_nsec: d.subsec_nanos() as libc::c_long,
    }
}

/// A `timespec` in ns.
fn timespec_ns(ts: &libc::timespec) -> i128 {
    i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
}
