//! The ramps (homing, rise, park), what each leads to, the watchdog and the fault levels.

use super::*;

#[derive(Clone, Debug)]
pub(super) struct Ramp {
    from: Vec<f64>,
    pub(super) to: Vec<f64>,
    start: Instant,
    dur: u64,
    pub(super) next: Instant,
    pub(super) goal: Goal,
    /// The ramp starts where the plant is (a homing: power-up, restart): at its first demand,
    /// `from` is taken again from the plant's latest measured positions (if it reports them),
    /// so the first demand is where the plant is then, not where it was when the ramp started.
    from_plant: bool,
}

/// Quintic minimum-jerk profile: 0 → 1 with zero speed and acceleration at both ends.
fn smooth(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

impl MoogDialect {
    pub(super) fn ramp_period(&self) -> u64 {
        ((1e9 / self.s.ramp_rate_hz).round() as u64).max(1)
    }

    pub(super) fn start_ramp(
        &mut self,
        now: Instant,
        from: Vec<f64>,
        to: Vec<f64>,
        dur_s: f64,
        goal: Goal,
    ) {
        self.at_home = false;
        let dur = secs_to_ns(dur_s);
        if dur == 0 {
            self.ramp = None;
            self.push_demand(to, None);
            self.finish(now, goal);
            return;
        }
        let next = now.add_nanos(self.ramp_period().min(dur));
        self.ramp = Some(Ramp {
            from,
            to,
            start: now,
            dur,
            next,
            goal,
            // The power-up homing and the restart's homing are the ramps from the plant.
            from_plant: goal == Goal::Home,
        });
    }

    pub(super) fn tick(&mut self, now: Instant) {
        let Some(r) = self.ramp.as_ref() else {
            return;
        };
        if now < r.next {
            return;
        }
        if r.from_plant {
            // First demand of a ramp from the plant: start where the plant is now.
            let from = self.measured_in_limits();
            if let Some(r) = self.ramp.as_mut() {
                if let Some(m) = from {
                    r.from = m;
                }
                r.from_plant = false;
            }
        }
        let Some(r) = self.ramp.as_ref() else {
            return;
        };
        let elapsed = now.since(r.start).min(r.dur);
        let k = smooth(elapsed as f64 / r.dur as f64);
        let targets: Vec<f64> = r
            .from
            .iter()
            .zip(&r.to)
            .map(|(a, b)| a + (b - a) * k)
            .collect();
        let done = elapsed >= r.dur;
        let goal = r.goal;
        let period = self.ramp_period();
        let (start, dur) = (r.start, r.dur);
        self.push_demand(targets, None);
        if done {
            self.ramp = None;
            self.finish(now, goal);
        } else if let Some(r) = self.ramp.as_mut() {
            let steps = elapsed / period + 1;
            r.next = start.add_nanos(steps.saturating_mul(period).min(dur));
        }
    }

    pub(super) fn finish(&mut self, now: Instant, goal: Goal) {
        match goal {
            Goal::Home => {
                self.at_home = true;
                if self.state == MachineState::PowerUp {
                    self.set_state(now, MachineState::Idle);
                }
            }
            Goal::Rise => {
                if self.state == MachineState::Standby {
                    self.last_accepted = self.held.map(f64::from);
                    self.set_state(now, MachineState::Engaged);
                }
            }
            Goal::Park => {
                self.at_home = true;
                if self.state == MachineState::Parking {
                    self.set_state(now, MachineState::Idle);
                }
            }
            Goal::FaultPark => {
                self.at_home = true;
                if self.state == MachineState::Fault1 {
                    self.set_state(now, MachineState::Idle);
                }
                if self.state == MachineState::Fault2 && self.reset_pending {
                    // The RESET that came while parking takes effect now.
                    self.reset_pending = false;
                    self.faults = 0;
                    self.set_state(now, MachineState::Idle);
                }
            }
            Goal::DisablePark => self.at_home = true,
        }
    }

    pub(super) fn park_to(&mut self, now: Instant, goal: Goal) {
        let from = self.setpoint.clone();
        let to = self.info.park.clone();
        self.start_ramp(now, from, to, self.s.park_s, goal);
    }

    pub(super) fn watchdog_deadline(&self) -> Option<Instant> {
        match self.state {
            MachineState::Standby | MachineState::Engaged => self
                .last_cmd
                .map(|t| t.add_nanos(secs_to_ns(self.s.watchdog_s))),
            _ => None,
        }
    }

    pub(super) fn enter_fault_park(&mut self, now: Instant, level: MachineState) {
        self.set_state(now, level);
        self.park_to(now, Goal::FaultPark);
    }

    pub(super) fn enter_fault3(&mut self, now: Instant, detail: String) {
        self.latch(now, fault::LIMIT_SWITCH, detail);
        self.set_state(now, MachineState::Fault3);
        self.ramp = None;
        self.at_home = false;
        let targets = self
            .measured_in_limits()
            .unwrap_or_else(|| self.setpoint.clone());
        let n = targets.len();
        self.push_demand(targets, Some(vec![0.0; n]));
    }
}
