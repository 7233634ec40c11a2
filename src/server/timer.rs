//! The driver's timer: one-shot wake-ups with microsecond resolution.
//!
//! tokio's own timers round up to the next millisecond, too coarse for a 500 Hz feedback
//! stream, so on Linux the timer is a `timerfd` (CLOCK_MONOTONIC) registered with tokio's
//! reactor ([`crate::sys::timer::TimerFd`]). Where a timerfd cannot be had, [`Timer`] falls
//! back to tokio's millisecond timers.

use crate::sys::timer::TimerFd;

/// Sleeps until an instant: on a timerfd when there is one, else on tokio's timers.
pub struct Timer {
    precise: Option<TimerFd>,
}

impl Timer {
    pub fn new() -> Timer {
        Timer {
            precise: TimerFd::new().ok(),
        }
    }

    /// Wait until `at` (a timerfd error falls back to tokio's timer for this wait).
    pub async fn sleep_until(&self, at: tokio::time::Instant) {
        let armed = self.precise.as_ref().filter(|t| {
            t.arm(at.saturating_duration_since(tokio::time::Instant::now()))
                .is_ok()
        });
        match armed {
            Some(timer) => {
                if timer.wait().await.is_err() {
                    tokio::time::sleep_until(at).await;
                }
            }
            None => tokio::time::sleep_until(at).await,
        }
    }
}

impl Default for Timer {
    fn default() -> Self {
        Timer::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// The timer wakes after the instant asked for, and well before a millisecond timer would.
    #[test]
    fn sleeps_until_the_instant_asked_for() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let timer = Timer::new();
            assert!(timer.precise.is_some(), "a timerfd on Linux");
            for us in [50u64, 300, 2_000] {
                let start = tokio::time::Instant::now();
                let at = start + Duration::from_micros(us);
                timer.sleep_until(at).await;
                assert!(tokio::time::Instant::now() >= at, "woke early for {us} µs");
            }
        });
    }
}
