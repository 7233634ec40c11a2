//! SIGINT and SIGTERM, blocked in every thread and taken synchronously by one.

use std::time::Duration;

/// SIGINT and SIGTERM, blocked in the thread that made this (and in the threads it starts
/// after, which inherit the mask) and taken with `sigtimedwait`.
pub struct Signals {
    set: libc::sigset_t,
}

impl Signals {
    /// Block the two signals in the calling thread.
    pub fn block() -> Result<Signals, super::Error> {
        // SAFETY: sigset manipulation on a set we own; pthread_sigmask on this thread, the old
        // mask not asked for (null is allowed there).
        unsafe {
            let mut set: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut set);
            libc::sigaddset(&mut set, libc::SIGINT);
            libc::sigaddset(&mut set, libc::SIGTERM);
            let rc = libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
            if rc != 0 {
                return Err(std::io::Error::from_raw_os_error(rc).into());
            }
            Ok(Signals { set })
        }
    }

    /// True if one of the two arrived within `timeout` (and is taken).
    pub fn wait(&self, timeout: Duration) -> bool {
        let ts = super::timespec(timeout);
        // SAFETY: sigtimedwait on our set, with a timespec we own; the siginfo is not asked
        // for (null is allowed there).
        let rc = unsafe { libc::sigtimedwait(&self.set, std::ptr::null_mut(), &ts) };
        rc > 0
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// A SIGTERM sent to a thread that blocked it is taken by `wait`, not delivered; with
    /// none pending, `wait` times out.
    #[test]
    fn a_blocked_sigterm_is_taken_by_wait() {
        std::thread::spawn(|| {
            let s = Signals::block().unwrap();
            assert!(!s.wait(Duration::from_millis(5)));
            // SAFETY (test): pthread_kill to this very thread, which blocks the signal.
            let rc = unsafe { libc::pthread_kill(libc::pthread_self(), libc::SIGTERM) };
            assert_eq!(rc, 0);
            assert!(s.wait(Duration::from_secs(1)));
            assert!(!s.wait(Duration::from_millis(5)));
        })
        .join()
        .unwrap();
    }
}
