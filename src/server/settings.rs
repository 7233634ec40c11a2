//! The `[server]` table, as the daemon reads it: the settings themselves are plain data of
//! the config ([`crate::config::server`]), re-exported here; what only the daemon makes of them
//! (the physics worker's pacing and scheduling) is here.

use crate::config::server::{DialectKind, Pacing, ServerSettings};

use super::pacing::StallBudget;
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

impl ServerSettings {
    /// The longest physics stall the dialect's own timing allows: its watchdog.
    pub fn stall_budget(&self) -> StallBudget {
        let ms = |ms: u64| ms.saturating_mul(1_000_000);
        let (ns, key) = match self.dialect {
            DialectKind::Vmp => (ms(self.vmp.watchdog_ms), "watchdog_ms"),
            DialectKind::Moog6dof2000e => {
                ((self.moog.watchdog_s * 1e9).round() as u64, "watchdog_s")
            }
            DialectKind::Smc3 => (ms(self.smc3.watchdog_ms), "watchdog_ms"),
            DialectKind::OutputString => (ms(self.output_string.watchdog_ms), "watchdog_ms"),
        };
        StallBudget {
            ns,
            dialect: self.dialect.name(),
            key,
        }
    }
}
