//! What the benches share: the machine's load and the process's CPU time, printed beside
//! every figure (on a shared machine the load, not the code, explains a slow run).

use vmp::sys::resource::{cpu_seconds as cpu_of, Who};

/// The 1-minute load average, as `/proc/loadavg` has it (`?` where it cannot be read).
pub fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into())
}

/// CPU seconds of this process so far (user + system, every thread); NaN if unreadable.
pub fn cpu_seconds() -> f64 {
    cpu_of(Who::Process).unwrap_or(f64::NAN)
}
