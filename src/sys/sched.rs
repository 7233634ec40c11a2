//! Scheduling of the calling thread: SCHED_FIFO, CPU pinning and affinity, memory locking,
//! timer slack, nice values, and whether the kernel throttles real-time threads.

use super::Error;

/// Ask for SCHED_FIFO at `prio` for the calling thread (0: back to normal scheduling).
pub fn realtime(prio: u8) -> Result<(), Error> {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param {
            sched_priority: i32::from(prio),
        };
        let policy = if prio == 0 {
            libc::SCHED_OTHER
        } else {
            libc::SCHED_FIFO
        };
        // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid param struct.
        super::cvt(unsafe { libc::sched_setscheduler(0, policy, &param) })?;
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = prio;
        Err(Error::Unsupported("real-time scheduling"))
    }
}

/// Pin the calling thread to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> Result<(), Error> {
    #[cfg(target_os = "linux")]
    {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(Error::CpuOutOfRange(cpu));
        }
        set_affinity(&[cpu])
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = cpu;
        Err(Error::Unsupported("CPU pinning"))
    }
}

/// Let the calling thread run on `cpus` only (numbers past the CPU set size are left out).
pub fn restrict_to(cpus: &[usize]) -> Result<(), Error> {
    #[cfg(target_os = "linux")]
    {
        set_affinity(cpus)
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = cpus;
        Err(Error::Unsupported("CPU affinity"))
    }
}

#[cfg(target_os = "linux")]
fn set_affinity(cpus: &[usize]) -> Result<(), Error> {
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes inside it (each cpu is below
    // CPU_SETSIZE, checked); sched_setaffinity reads size_of::<cpu_set_t>() bytes of it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            if c < libc::CPU_SETSIZE as usize {
                libc::CPU_SET(c, &mut set);
            }
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    super::cvt(rc)?;
    Ok(())
}

/// The CPUs the calling thread may run on; `None` if that cannot be read.
pub fn allowed_cpus() -> Option<Vec<usize>> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: a zeroed cpu_set_t is the empty set; sched_getaffinity writes at most
        // size_of::<cpu_set_t>() bytes into it; CPU_ISSET reads inside it (i < CPU_SETSIZE).
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                return None;
            }
            Some(
                (0..libc::CPU_SETSIZE as usize)
                    .filter(|&i| libc::CPU_ISSET(i, &set))
                    .collect(),
            )
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

/// Lock the process's memory, present and future (`mlockall`), so no page fault stalls a
/// paced thread. Refused with a finite `RLIMIT_MEMLOCK` unless root: `MCL_FUTURE` would then
/// make every allocation past the limit fail later, not now.
pub fn lock_memory() -> Result<(), Error> {
    #[cfg(target_os = "linux")]
    {
        let mut lim = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes one rlimit struct, which `lim` is.
        super::cvt(unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) })?;
        // SAFETY: geteuid takes nothing and cannot fail.
        let root = unsafe { libc::geteuid() } == 0;
        if lim.rlim_cur != libc::RLIM_INFINITY && !root {
            return Err(Error::MemlockLimit {
                kib: lim.rlim_cur / 1024,
            });
        }
        // SAFETY: mlockall takes flags only and touches no memory of ours.
        super::cvt(unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) })?;
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    {
        Err(Error::Unsupported("memory locking"))
    }
}

/// Let the kernel wake the calling thread as close to the requested time as it can (Linux
/// timer slack defaults to 50 µs; this sets 1 ns). Best effort.
pub fn tighten_timer_slack() {
    #[cfg(target_os = "linux")]
    // SAFETY: prctl(PR_SET_TIMERSLACK) takes an integer argument and touches no memory.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0);
    }
}

/// Set the calling thread's nice value (its own, not the process's). Best effort: a value the
/// kernel refuses leaves the thread as it was.
pub fn nice_thread(nice: i32) {
    #[cfg(target_os = "linux")]
    // SAFETY: setpriority on this thread's own id; no memory is passed.
    unsafe {
        let tid = libc::gettid();
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, nice);
    }
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

/// The calling thread's nice value; `None` if it cannot be read.
pub fn thread_nice() -> Option<i32> {
    #[cfg(target_os = "linux")]
    {
        // getpriority may return -1 as a value: errno tells them apart.
        // SAFETY: gettid takes nothing; getpriority reads this thread's own value; errno is
        // this thread's.
        unsafe {
            *libc::__errno_location() = 0;
            let v = libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t);
            (*libc::__errno_location() == 0).then_some(v)
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

/// Whether the kernel throttles real-time threads that never sleep (Linux: the
/// `sched_rt_runtime_us` sysctl is not -1; unknown counts as throttled).
pub fn rt_throttled() -> bool {
    std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us")
        .map(|s| s.trim() != "-1")
        .unwrap_or(true)
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// A CPU past the set size is a typed error, before the kernel is asked.
    #[test]
    fn a_cpu_past_the_set_size_is_refused_by_name() {
        let e = pin_to_cpu(100_000).unwrap_err();
        assert!(matches!(e, Error::CpuOutOfRange(100_000)), "{e:?}");
        assert_eq!(e.to_string(), "CPU 100000 is beyond the CPU set size");
    }

    /// A thread restricted to one allowed CPU reads back exactly that CPU; a set with no
    /// allowed CPU is the kernel's error (EINVAL), and nothing changes.
    #[test]
    fn affinity_round_trips_and_an_empty_set_is_refused() {
        std::thread::spawn(|| {
            let cpus = allowed_cpus().expect("affinity readable");
            let first = *cpus.first().expect("at least one CPU");
            restrict_to(&[first]).unwrap();
            assert_eq!(allowed_cpus().unwrap(), vec![first]);
            let e = restrict_to(&[]).unwrap_err();
            assert!(matches!(e, Error::Os(_)), "{e:?}");
            assert_eq!(allowed_cpus().unwrap(), vec![first]);
        })
        .join()
        .unwrap();
    }

    /// A thread's nice value is its own: the thread that sets it reads it back, its parent
    /// keeps its own.
    #[test]
    fn nice_is_per_thread() {
        let before = thread_nice().unwrap();
        let inside = std::thread::spawn(|| {
            nice_thread(7);
            thread_nice()
        })
        .join()
        .unwrap();
        if before <= 7 {
            assert_eq!(inside, Some(7));
        }
        assert_eq!(thread_nice(), Some(before));
    }

    /// Normal scheduling is always granted.
    #[test]
    fn normal_scheduling_is_granted() {
        std::thread::spawn(|| realtime(0).unwrap()).join().unwrap();
    }
}
