//! The `[server]` table, as the daemon reads it: the settings themselves are plain data of
//! the config ([`crate::config::server`]), re-exported here; what only the daemon makes of them
//! (the physics worker's pacing and scheduling) is here.

pub use crate::config::server::*;

use super::worker::WorkerConfig;

impl ServerSettings {
    /// How the physics thread is paced and scheduled.
    pub fn worker_config(&self) -> WorkerConfig {
        WorkerConfig {
            spin: std::time::Duration::from_micros(self.spin_us),
            busy: self.pacing == Pacing::Busy,
            rt_priority: self.rt_priority,
            cpu: self.physics_cpu,
        }
    }
}
