//! Engage and motion commands: the state they need and the safety checks of §6.3, in order.

use super::wire::{self, faults, ErrorCode, MessageType};
use super::{kind_name, Msg, Refusal, Rule, State, VmpDialect};
use crate::Pose;

impl VmpDialect {
    pub(super) fn on_engage(&mut self, m: &Msg) {
        let (now, peer) = (m.now, m.peer);
        if matches!(self.state, State::Engaging | State::Engaged) {
            // Already engaging or engaged (and the sender commands): a no-op, latched faults
            // or not, as a real base takes a repeated ENGAGE.
            return self.accepted(m, Vec::new());
        }
        if self.state == State::Fault || self.faults != 0 {
            let d = format!("faults 0x{:04x} latched: reset first", self.faults);
            let answer = (ErrorCode::Faulted, self.faults as u16);
            return self.refuse(m, Refusal::broken(Rule::ResetBeforeEngage, answer, d));
        }
        if self.shutting_down {
            let answer = (ErrorCode::WrongState, 0);
            return self.refuse(m, Refusal::plain(answer, "shutting down".into()));
        }
        match self.state {
            State::Parked => {
                self.commander = Some(peer);
                self.start_engaging(now, false);
            }
            State::Parking => {
                self.commander = Some(peer);
                self.start_engaging(now, true);
            }
            _ => {}
        }
        self.accepted(m, Vec::new());
    }

    /// Targets (`pose` `None`) or a pose from `m`'s peer: checked in the order of §6.3; the
    /// first check that fails refuses it and the setpoint in force stays.
    pub(super) fn on_motion(&mut self, m: &Msg, pose: Option<Pose>, targets: Vec<f64>) {
        if self.state != State::Engaged || self.commander != Some(m.peer) {
            let d = format!("{} command while {}", kind_name(m.ty), self.state.name());
            let answer = (ErrorCode::WrongState, 0);
            return self.refuse(m, Refusal::broken(Rule::EngageBeforeCommand, answer, d));
        }
        self.check_rate(m);
        let values: Vec<f64> = match pose {
            Some(p) => p.to_vec(),
            None => targets.clone(),
        };
        match self.motion_targets(m.ty, pose, targets, &values) {
            Ok(targets) => {
                self.last_targets = Some(targets.clone());
                self.last_pose = pose;
                self.demand(targets);
                self.accepted(m, values);
            }
            Err(r) => self.refuse(m, r),
        }
    }

    /// The `declared_rate` rule: the interval since the commander's previous motion command.
    /// A breach is reported; the command is still accepted.
    pub(super) fn check_rate(&mut self, m: &Msg) {
        if self.settings.command_rate_hz <= 0.0 {
            return;
        }
        let ps = self.peer_mut(m.now, m.peer);
        let held = std::mem::replace(&mut ps.held, false);
        let Some(prev) = ps.last_motion.replace(m.now) else {
            return;
        };
        let dt = m.now.since(prev) as f64 * 1e-9;
        let period = 1.0 / self.settings.command_rate_hz;
        let tol = self.settings.command_rate_tolerance;
        // Too fast is always a breach; too slow only if the host sent nothing in between
        // (polling while holding still keeps it alive, §8).
        if dt < period * (1.0 - tol) || (dt > period * (1.0 + tol) && !held) {
            let d = format!(
                "interval {:.3} ms, declared {:.3} ms ± {:.0} %",
                dt * 1e3,
                period * 1e3,
                tol * 100.0
            );
            self.out
                .violation(m.now, m.peer, Rule::DeclaredRate, d, m.bytes);
        }
    }

    /// The actuator targets of a motion command (`values`: as the host sent them), or why not.
    pub(super) fn motion_targets(
        &self,
        ty: MessageType,
        pose: Option<Pose>,
        targets: Vec<f64>,
        values: &[f64],
    ) -> Result<Vec<f64>, Refusal> {
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            let d = format!("{} value {i} is {}", kind_name(ty), values[i]);
            let answer = (ErrorCode::NotFinite, i as u16);
            return Err(Refusal::latching(
                faults::NOT_FINITE,
                Rule::FiniteValues,
                answer,
                d,
            ));
        }
        let targets = match pose {
            Some(p) => {
                self.check_pose_step(&p)?;
                self.reach
                    .inverse(&p)
                    .map_err(|e| out_of_reach("pose", &e, pose_axis(&e)))?
            }
            None => targets,
        };
        // After a pose, `arg` is always a pose axis: the whole pose where an actuator (not
        // one axis) refuses it (`protocol/vmp.md` §5.3).
        let whole = |mut r: Refusal| {
            if pose.is_some() {
                r.answer.1 = wire::WHOLE_POSE;
            }
            r
        };
        if targets.len() != self.n() || targets.iter().any(|v| !v.is_finite()) {
            let d = format!(
                "inverse kinematics gave {} values, not {} finite",
                targets.len(),
                self.n()
            );
            let answer = (ErrorCode::OutOfReach, 0);
            return Err(whole(Refusal::latching(
                faults::OUT_OF_REACH,
                Rule::WithinReach,
                answer,
                d,
            )));
        }
        self.reach
            .check_targets(&targets)
            .map_err(|e| whole(out_of_reach("targets", &e, reach_index(&e))))?;
        self.check_target_step(&targets).map_err(whole)?;
        Ok(targets)
    }

    /// A pose may move each axis at most its max step from the last accepted pose.
    pub(super) fn check_pose_step(&self, p: &Pose) -> Result<(), Refusal> {
        let Some(last) = self.last_pose else {
            return Ok(());
        };
        let s = &self.settings;
        let over = (0..6).find(|&k| {
            let lim = if k < 3 {
                s.max_step_linear
            } else {
                s.max_step_angular
            };
            (p[k] - last[k]).abs() > lim
        });
        match over {
            Some(k) => Err(step_too_large(
                k,
                format!("pose axis {k} steps {} from {}", p[k], last[k]),
            )),
            None => Ok(()),
        }
    }

    /// Each target may move at most `max_step` from the last accepted one.
    pub(super) fn check_target_step(&self, targets: &[f64]) -> Result<(), Refusal> {
        let Some(last) = &self.last_targets else {
            return Ok(());
        };
        let over = targets
            .iter()
            .zip(last)
            .position(|(a, b)| (a - b).abs() > self.settings.max_step);
        match over {
            Some(i) => Err(step_too_large(
                i,
                format!("actuator {i} steps to {} from {}", targets[i], last[i]),
            )),
            None => Ok(()),
        }
    }
}

/// A refused step (pose axis or actuator `index`).
fn step_too_large(index: usize, detail: String) -> Refusal {
    let answer = (ErrorCode::StepTooLarge, index as u16);
    Refusal::latching(
        faults::STEP_TOO_LARGE,
        Rule::WithinStepLimit,
        answer,
        detail,
    )
}

/// A pose or targets the kinematics refused (`what`: "pose" or "targets"; `arg` the error's).
fn out_of_reach(what: &str, e: &crate::ReachError, arg: u16) -> Refusal {
    let answer = (ErrorCode::from(e), arg);
    let detail = format!("{what}: {e}");
    Refusal::latching(faults::OUT_OF_REACH, Rule::WithinReach, answer, detail)
}

/// The pose axis a kinematics error after a pose names, or [`wire::WHOLE_POSE`] when it
/// names an actuator (no one axis is to blame).
fn pose_axis(e: &crate::ReachError) -> u16 {
    use crate::ReachError as R;
    match e {
        R::NotFinite { index } if *index < 6 => *index as u16,
        R::AxisNotFree { axis, .. } if *axis < 6 => *axis as u16,
        _ => wire::WHOLE_POSE,
    }
}

fn reach_index(e: &crate::ReachError) -> u16 {
    use crate::ReachError as R;
    let i = match e {
        R::NotFinite { index } => *index,
        R::AxisNotFree { axis, .. } => *axis,
        R::Actuator { actuator, .. } => *actuator,
        R::Count { expected, .. } => *expected,
    };
    i.min(u16::MAX as usize) as u16
}
