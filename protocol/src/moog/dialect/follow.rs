//! NEW POSITION while engaged: each DOF or length about neutral, the envelope and the step
//! limits.

use super::*;

impl MoogDialect {
    /// The six values relative to neutral (heave convention removed), packet order.
    pub(super) fn about_neutral(&self, v: &[f64; 6]) -> [f64; 6] {
        let mut d = *v;
        d[dof::HEAVE] -= self.s.heave_neutral();
        d
    }

    pub(super) fn dof_tolerance(&self, i: usize) -> f64 {
        match i {
            dof::HEAVE | dof::SURGE | dof::LATERAL => self.s.neutral_tolerance_m,
            _ => self.s.neutral_tolerance_rad,
        }
    }

    pub(super) fn dof_step(&self, i: usize) -> f64 {
        match i {
            dof::HEAVE | dof::SURGE | dof::LATERAL => self.s.max_step_m,
            _ => self.s.max_step_rad,
        }
    }

    pub(super) fn actuator_tolerance(&self, i: usize) -> f64 {
        match self.info.actuators.get(i).map(|a| a.kind) {
            Some(ActuatorKind::Rotary) => self.s.neutral_tolerance_rad,
            _ => self.s.neutral_tolerance_m,
        }
    }

    pub(super) fn actuator_step(&self, i: usize) -> f64 {
        match self.info.actuators.get(i).map(|a| a.kind) {
            Some(ActuatorKind::Rotary) => self.s.max_step_rad,
            _ => self.s.max_step_m,
        }
    }

    pub(super) fn mid(&self, i: usize) -> f64 {
        self.info
            .actuators
            .get(i)
            .map(|a| (a.min + a.max) / 2.0)
            .unwrap_or(0.0)
    }

    /// Length mode: targets from the six values (relative to mid-stroke), or why not.
    pub(super) fn length_targets(&self, v: &[f64; 6]) -> Result<Vec<f64>, String> {
        let n = self.n().min(6);
        for (i, x) in v.iter().enumerate().skip(n) {
            if x.abs() > self.actuator_tolerance(i) {
                return Err(format!(
                    "actuator {} does not exist on this platform (asked {x})",
                    i + 1
                ));
            }
        }
        Ok((0..n).map(|i| self.mid(i) + v[i]).collect())
    }

    /// ENGAGED: follow a NEW POSITION, or refuse it (latching its fault) and hold the last safe
    /// setpoint; with `range_fault_action = "park"` a refusal parks the base in FAULT 1.
    pub(super) fn follow(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        let v: [f64; 6] = cmd.values.map(f64::from);
        match self.follow_targets(&v) {
            Ok(targets) => {
                self.accept(now, peer, cmd);
                self.last_accepted = v;
                self.push_demand(targets, None);
            }
            Err(r) => {
                self.refuse(now, peer, data, r);
                if self.s.range_fault_action == RangeFaultAction::Park {
                    self.enter_fault_park(now, MachineState::Fault1);
                }
            }
        }
    }

    /// The actuator targets of a NEW POSITION, or why it is refused.
    pub(super) fn follow_targets(&self, v: &[f64; 6]) -> Result<Vec<f64>, Refusal> {
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            let detail = format!("value {} of the command is {}", i + 1, v[i]);
            return Err(range(fault::COMMAND_RANGE_ERROR, Rule::NotFinite, detail));
        }
        match self.mode {
            CommandMode::Dof | CommandMode::Mda => self.follow_pose(v),
            CommandMode::Length => self.follow_lengths(v),
        }
    }

    /// DOF mode: within the envelope, within the step limit, within the platform's reach.
    pub(super) fn follow_pose(&self, v: &[f64; 6]) -> Result<Vec<f64>, Refusal> {
        let d = self.about_neutral(v);
        let env = self.s.envelope.ranges();
        if let Some(i) = (0..6).find(|&i| d[i] < env[i][0] || d[i] > env[i][1]) {
            let detail = format!(
                "{} {} (about neutral) outside the envelope [{}, {}]",
                DOF_NAMES[i], d[i], env[i][0], env[i][1]
            );
            return Err(range(
                fault::COMMAND_RANGE_ERROR,
                Rule::OutOfEnvelope,
                detail,
            ));
        }
        let step = |i: usize| v[i] - self.last_accepted[i];
        if let Some(i) = (0..6).find(|&i| step(i).abs() > self.dof_step(i)) {
            let detail = format!(
                "{} jumps {} in one frame (limit {})",
                DOF_NAMES[i],
                step(i),
                self.dof_step(i)
            );
            return Err(range(
                fault::COMMAND_RANGE_ERROR,
                Rule::StepTooLarge,
                detail,
            ));
        }
        self.reach
            .inverse(&moog_to_vmp(v, self.s.heave_neutral()))
            .map_err(|e| {
                let detail = format!("pose out of the platform's reach: {e}");
                range(fault::ENVELOPE, Rule::OutOfEnvelope, detail)
            })
    }

    /// Length mode: actuators that exist, within the step limit, within the platform's reach.
    pub(super) fn follow_lengths(&self, v: &[f64; 6]) -> Result<Vec<f64>, Refusal> {
        let targets = self
            .length_targets(v)
            .map_err(|why| range(fault::COMMAND_RANGE_ERROR, Rule::OutOfEnvelope, why))?;
        let step = |i: usize| v[i] - self.last_accepted[i];
        if let Some(i) = (0..targets.len()).find(|&i| step(i).abs() > self.actuator_step(i)) {
            let detail = format!(
                "actuator {} jumps {} in one frame (limit {})",
                i + 1,
                step(i),
                self.actuator_step(i)
            );
            return Err(range(
                fault::COMMAND_RANGE_ERROR,
                Rule::StepTooLarge,
                detail,
            ));
        }
        self.reach.check_targets(&targets).map_err(|e| {
            let detail = format!("lengths out of the platform's reach: {e}");
            range(fault::ENVELOPE, Rule::OutOfEnvelope, detail)
        })?;
        Ok(targets)
    }
}
