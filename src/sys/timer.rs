//! A one-shot Linux timerfd (CLOCK_MONOTONIC) registered with tokio's reactor: wake-ups with
//! microsecond resolution, where tokio's own timers round up to the next millisecond.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::time::Duration;

use tokio::io::unix::AsyncFd;
use tokio::io::Interest;

/// A one-shot timerfd, watched by the current tokio reactor.
#[derive(Debug)]
pub struct TimerFd {
    fd: AsyncFd<OwnedFd>,
}

impl TimerFd {
    /// A new, disarmed timer (inside a tokio runtime).
    pub fn new() -> std::io::Result<TimerFd> {
        // SAFETY: timerfd_create takes no pointers; it returns a new descriptor (or -1) that
        // nothing else owns.
        let raw = super::cvt(unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        })?;
        // SAFETY: `raw` is a valid descriptor we own from here on (closed by the OwnedFd).
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: an OwnedFd keeps its descriptor open and unchanged for as long as the
        // AsyncFd that owns it lives.
        let fd = unsafe { AsyncFd::register_with_interest(fd, Interest::READABLE) }
            .map_err(std::io::Error::from)?;
        Ok(TimerFd { fd })
    }

    /// Fire once after `after` (at least 1 µs; re-arming replaces the previous expiry).
    pub fn arm(&self, after: Duration) -> std::io::Result<()> {
        let after = after.max(Duration::from_micros(1));
        let spec = libc::itimerspec {
            it_interval: super::timespec(Duration::ZERO),
            it_value: super::timespec(after),
        };
        // SAFETY: a valid timerfd (owned by self) and a valid itimerspec on the stack; the old
        // value is not asked for (null is allowed there).
        super::cvt(unsafe {
            libc::timerfd_settime(self.fd.as_raw_fd(), 0, &spec, std::ptr::null_mut())
        })?;
        Ok(())
    }

    /// Wait until the timer has fired (and consume the expiry).
    pub async fn wait(&self) -> std::io::Result<()> {
        loop {
            let mut guard = self.fd.readable().await?;
            let mut count = 0u64;
            // SAFETY: reads at most 8 bytes into a u64 we own, from our own timerfd.
            let n = unsafe {
                libc::read(
                    self.fd.as_raw_fd(),
                    (&mut count as *mut u64).cast(),
                    std::mem::size_of::<u64>(),
                )
            };
            if n == 8 {
                return Ok(());
            }
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::WouldBlock {
                guard.clear_ready();
            } else {
                return Err(e);
            }
        }
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;
    use std::time::Instant;

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
    }

    /// An armed timer fires, not before its time; re-arming replaces the earlier expiry.
    #[test]
    fn an_armed_timer_fires_after_its_time() {
        rt().block_on(async {
            let t = TimerFd::new().unwrap();
            let start = Instant::now();
            t.arm(Duration::from_millis(2)).unwrap();
            t.wait().await.unwrap();
            assert!(start.elapsed() >= Duration::from_millis(2));
            t.arm(Duration::from_secs(3600)).unwrap();
            let start = Instant::now();
            t.arm(Duration::from_micros(300)).unwrap();
            t.wait().await.unwrap();
            assert!(start.elapsed() >= Duration::from_micros(300));
        });
    }

    /// A disarmed timer does not fire.
    #[test]
    fn a_disarmed_timer_stays_quiet() {
        rt().block_on(async {
            let t = TimerFd::new().unwrap();
            let fired = tokio::time::timeout(Duration::from_millis(20), t.wait()).await;
            assert!(fired.is_err(), "fired without being armed");
        });
    }
}
