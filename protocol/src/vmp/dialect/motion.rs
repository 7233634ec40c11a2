//! The engage and park ramps, the state they lead to, and the watchdog's deadline.

use super::{State, VmpDialect};
use crate::Instant;

#[derive(Clone, Debug)]
pub(super) struct Ramp {
    from: Vec<f64>,
    to: Vec<f64>,
    start: Instant,
    duration: u64,
    pub(super) next: Instant,
}

impl Ramp {
    /// Quintic smoothstep: zero speed and acceleration at both ends.
    pub(super) fn at(&self, now: Instant) -> (Vec<f64>, bool) {
        let u = if self.duration == 0 {
            1.0
        } else {
            (now.since(self.start) as f64 / self.duration as f64).min(1.0)
        };
        if u >= 1.0 {
            return (self.to.clone(), true);
        }
        let s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
        let v = self
            .from
            .iter()
            .zip(&self.to)
            .map(|(a, b)| a + (b - a) * s)
            .collect();
        (v, false)
    }
}

impl VmpDialect {
    pub(super) fn start_ramp(&mut self, now: Instant, from: Vec<f64>, to: Vec<f64>, seconds: f64) {
        // Never ramp outside the actuators' limits, whatever the plant reported.
        let from = if from.len() == to.len() {
            from.iter()
                .zip(&self.info.actuators)
                .map(|(v, a)| {
                    if a.min <= a.max {
                        v.clamp(a.min, a.max)
                    } else {
                        *v
                    }
                })
                .collect()
        } else {
            to.clone()
        };
        let ramp = Ramp {
            from,
            to,
            start: now,
            duration: Instant::from_secs_f64(seconds).nanos(),
            next: now,
        };
        self.ramp = Some(ramp);
        self.tick_ramp(now);
    }

    /// Engage ramp: from the measured positions (else the setpoint, else park) to neutral.
    pub(super) fn start_engaging(&mut self, now: Instant, from_setpoint: bool) {
        let from = if from_setpoint {
            self.setpoint.clone().or_else(|| self.measured())
        } else {
            self.measured().or_else(|| self.setpoint.clone())
        }
        .unwrap_or_else(|| self.info.park.clone());
        self.set_state(now, State::Engaging);
        self.start_ramp(
            now,
            from,
            self.info.neutral.clone(),
            self.settings.engage_time_s,
        );
    }

    /// Park ramp (Parking or Fault): from the setpoint in force to park.
    pub(super) fn start_parking(&mut self, now: Instant, to: State) {
        self.last_targets = None;
        self.last_pose = None;
        self.set_state(now, to);
        match self.setpoint.clone().or_else(|| self.measured()) {
            Some(from) => {
                self.start_ramp(now, from, self.info.park.clone(), self.settings.park_time_s)
            }
            None => {
                // Nothing was ever demanded: the machine is where it was; nothing to move.
                self.ramp = None;
                self.ramp_done(now);
            }
        }
    }

    pub(super) fn ramp_done(&mut self, now: Instant) {
        match self.state {
            State::Engaging => {
                self.set_state(now, State::Engaged);
                self.engaged_since = now;
                self.last_targets = Some(self.info.neutral.clone());
                self.last_pose = Some([0.0; 6]);
                for p in self.peers.values_mut() {
                    p.last_motion = None;
                }
            }
            State::Parking => {
                self.commander = None;
                self.set_state(now, State::Parked);
            }
            _ => {}
        }
    }

    pub(super) fn tick_ramp(&mut self, now: Instant) {
        let Some(ramp) = self.ramp.as_mut() else {
            return;
        };
        if now < ramp.next {
            return;
        }
        let period = self.settings.ramp_period_ms.saturating_mul(1_000_000);
        while ramp.next <= now {
            ramp.next = ramp.next.add_nanos(period);
        }
        let (targets, done) = ramp.at(now);
        self.demand(targets);
        if done {
            self.ramp = None;
            self.ramp_done(now);
        }
    }

    pub(super) fn fault_park(&mut self, now: Instant, bit: u32, detail: String) {
        self.latch(now, bit, detail);
        self.commander = None;
        self.start_parking(now, State::Fault);
    }

    pub(super) fn watchdog_deadline(&self) -> Option<Instant> {
        if self.state != State::Engaged {
            return None;
        }
        let c = self.commander?;
        let heard = self.peers.get(&c).and_then(|p| p.last_heard);
        let from = heard.map_or(self.engaged_since, |h| h.max(self.engaged_since));
        Some(from.add_nanos(self.settings.watchdog_ms.saturating_mul(1_000_000)))
    }
}
