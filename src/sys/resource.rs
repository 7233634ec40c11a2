//! Resource limits and usage: the descriptor limit, CPU time, the page size, the wall clock.

/// The soft limit on open descriptors (`RLIMIT_NOFILE`); `None` when it cannot be read.
pub fn open_files_limit() -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit fills one rlimit struct, which `r` is.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut r) } != 0 {
        return None;
    }
    Some(r.rlim_cur)
}

/// Whose CPU time [`cpu_seconds`] reads.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Who {
    /// The whole process, every thread.
    Process,
    /// The calling thread.
    Thread,
}

/// User plus system CPU time of `who`, seconds; `None` if it cannot be read.
pub fn cpu_seconds(who: Who) -> Option<f64> {
    let who = match who {
        Who::Process => libc::RUSAGE_SELF,
        Who::Thread => libc::RUSAGE_THREAD,
    };
    // SAFETY: all-zero is a valid rusage; getrusage fills the struct we own.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: as above; `who` is RUSAGE_SELF or RUSAGE_THREAD.
    if unsafe { libc::getrusage(who, &mut u) } != 0 {
        return None;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    Some(t(u.ru_utime) + t(u.ru_stime))
}

/// The size of a memory page, bytes; `None` if it cannot be read.
pub fn page_size() -> Option<u64> {
    // SAFETY: sysconf takes a constant and touches no memory.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    u64::try_from(page).ok().filter(|&p| p > 0)
}

/// The wall clock (`CLOCK_REALTIME`), ns since the epoch: the clock of the kernel's packet
/// timestamps.
pub fn realtime_ns() -> i128 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime into a timespec we own.
    unsafe {
        libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts);
    }
    super::timespec_ns(&ts)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The thread's CPU time grows with work it does and never exceeds the process's.
    #[test]
    fn cpu_time_grows_with_work() {
        let t0 = cpu_seconds(Who::Thread).unwrap();
        let start = std::time::Instant::now();
        let mut x = 0u64;
        while start.elapsed() < std::time::Duration::from_millis(30) {
            x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(1));
        }
        let t1 = cpu_seconds(Who::Thread).unwrap();
        assert!(t1 > t0, "{t0} → {t1}");
        assert!(cpu_seconds(Who::Process).unwrap() >= t1);
    }

    #[test]
    fn limits_and_clocks_are_read() {
        assert!(open_files_limit().is_some_and(|n| n > 0));
        assert!(page_size().is_some_and(u64::is_power_of_two));
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as i128;
        assert!((realtime_ns() - wall).abs() < 1_000_000_000);
    }
}
