//! `vmp bench-serve --pacing busy --net-rt-priority 40` showed ticks 52 ms late, 50 a second:
//! the physics thread, spawned from a SCHED_FIFO thread, inherited SCHED_FIFO although its
//! `rt_priority` was 0, and a real-time thread that never sleeps is stopped by the kernel's RT
//! throttling for 50 ms every second. A busy worker with `rt_priority = 0` now puts itself under
//! normal scheduling. (Skipped where this process may not use SCHED_FIFO.)

use std::time::{Duration, Instant};

use vmp::config::{self, builtin};
use vmp::server::worker::{DemandQueue, Worker, WorkerConfig};
use vmp::sim::Sim;

/// Scheduling policy of this process's thread named `name` (field 41 of /proc/.../stat).
fn policy_of(name: &str) -> Option<u32> {
    for e in std::fs::read_dir("/proc/self/task").ok()? {
        let dir = e.ok()?.path();
        let comm = std::fs::read_to_string(dir.join("comm")).ok()?;
        if comm.trim() == name {
            let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
            // After the ")" closing the command: fields 3.. separated by spaces.
            let rest = &stat[stat.rfind(')')? + 2..];
            return rest.split(' ').nth(41 - 3)?.parse().ok();
        }
    }
    None
}

#[test]
fn busy_worker_started_from_a_fifo_thread_runs_under_normal_scheduling() {
    let t = std::thread::spawn(|| {
        if let Err(e) = vmp::sys::sched::realtime(10) {
            eprintln!("skipped: SCHED_FIFO not allowed here ({e})");
            return None;
        }
        let p = config::parse(builtin::T3R3, "t3r3").expect("built-in config");
        let (_din, dout) = triple_buffer::triple_buffer(&DemandQueue::default());
        let (sin, _sout) = triple_buffer::triple_buffer(&None);
        let cfg = WorkerConfig {
            spin: Duration::from_micros(200),
            busy: true,
            rt_priority: 0,
            cpu: None,
        };
        let w = Worker::start(Sim::new(&p), Instant::now(), cfg, dout, sin, None)
            .expect("worker starts");
        std::thread::sleep(Duration::from_millis(100));
        let policy = policy_of("vmp-physics");
        let report = w.stop();
        Some((policy, report.overruns.count))
    });
    let Some((policy, _)) = t.join().expect("thread") else {
        return;
    };
    assert_eq!(policy, Some(0), "SCHED_OTHER (0), not SCHED_FIFO (1)");
}
