//! Dispatch by command word and the commands that change state: mode, engage, reset,
//! disable.

use super::*;

impl MoogDialect {
    pub(super) fn dispatch(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        use MachineState as S;
        let st = self.state;
        match cmd.mcw {
            Mcw::Disable => {
                self.accept(now, peer, cmd);
                self.disable(now);
            }
            Mcw::Park => match st {
                S::Engaged | S::Standby => {
                    self.accept(now, peer, cmd);
                    self.set_state(now, S::Parking);
                    self.park_to(now, Goal::Park);
                }
                S::Parking | S::Idle | S::Fault1 | S::Fault2 => self.accept(now, peer, cmd),
                _ => self.invalid(now, peer, cmd, data),
            },
            Mcw::LowLimitEnable => {
                self.accept(now, peer, cmd);
                self.low_limit_disabled = false;
            }
            Mcw::LowLimitDisable => {
                self.accept(now, peer, cmd);
                self.low_limit_disabled = true;
            }
            Mcw::Engage | Mcw::Start => match st {
                S::Idle => self.engage(now, peer, cmd, data),
                S::Standby => {
                    self.check_held(now, peer, cmd, data);
                    self.accept(now, peer, cmd);
                }
                S::Engaged => self.accept(now, peer, cmd),
                _ => self.invalid(now, peer, cmd, data),
            },
            Mcw::LengthMode => self.select_mode(now, peer, cmd, data, CommandMode::Length),
            Mcw::DofMode => self.select_mode(now, peer, cmd, data, CommandMode::Dof),
            Mcw::Reset => self.reset(now, peer, cmd, data),
            Mcw::Inhibit => match st {
                S::Idle | S::PowerUp => {
                    self.accept(now, peer, cmd);
                    self.set_state(now, S::Inhibited);
                }
                S::Inhibited => self.accept(now, peer, cmd),
                _ => self.invalid(now, peer, cmd, data),
            },
            Mcw::MdaMode => match st {
                S::Idle | S::PowerUp => {
                    let d = "MDA mode is not supported by vmp (mode unchanged)".into();
                    self.refuse(now, peer, data, Refusal::plain((), d));
                }
                _ => self.invalid(now, peer, cmd, data),
            },
            Mcw::NewPosition => match st {
                S::Engaged => self.follow(now, peer, cmd, data),
                S::Standby => {
                    self.check_held(now, peer, cmd, data);
                    self.accept(now, peer, cmd);
                }
                _ => self.accept(now, peer, cmd),
            },
            Mcw::Unknown(v) => {
                let d = format!("unknown command word {v}");
                self.refuse(now, peer, data, Refusal::plain((), d));
            }
        }
    }

    /// DOF MODE or LENGTH MODE: selects `mode` in IDLE and POWER UP; elsewhere only the mode
    /// in force is accepted (a no-op).
    pub(super) fn select_mode(
        &mut self,
        now: Instant,
        peer: Peer,
        cmd: &Command,
        data: &[u8],
        mode: CommandMode,
    ) {
        match self.state {
            MachineState::Idle | MachineState::PowerUp => {
                self.accept(now, peer, cmd);
                self.mode = mode;
                self.mode_selected = true;
            }
            _ if self.mode == mode => self.accept(now, peer, cmd),
            _ => self.invalid(now, peer, cmd, data),
        }
    }

    /// STANDBY: the position words must stay those sent with ENGAGE/START.
    pub(super) fn check_held(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        let same = cmd
            .values
            .iter()
            .zip(&self.held)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if !same {
            let detail = format!(
                "position words {:?} differ from {:?} sent with the engage command",
                cmd.values, self.held
            );
            let rule = Rule::PositionChangedBeforeEngaged;
            self.out.violation(now, peer, rule, detail, data);
        }
    }

    pub(super) fn engage(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        if self.shutting_down {
            let r = Refusal::plain((), "shutting down: not engaging".into());
            return self.refuse(now, peer, data, r);
        }
        if self.s.refuse_engage_with_fault && self.faults != 0 {
            let detail = format!(
                "{} refused: fault word 0x{:04x} latched (RESET first)",
                cmd.mcw, self.faults
            );
            let r = Refusal::broken(Rule::EngageWithFaultLatched, (), detail);
            return self.refuse(now, peer, data, r);
        }
        if !self.mode_selected {
            let detail = format!("{} without DOF MODE or LENGTH MODE first", cmd.mcw);
            self.out
                .violation(now, peer, Rule::ModeNotSelected, detail, data);
        }
        let target = match self.engage_target(cmd) {
            Ok(t) => t,
            Err(r) => return self.refuse(now, peer, data, r),
        };
        self.accept(now, peer, cmd);
        self.held = cmd.values;
        self.ever_engaged = true;
        self.set_state(now, MachineState::Standby);
        let from = self.setpoint.clone();
        self.start_ramp(now, from, target, self.s.engage_s, Goal::Rise);
    }

    /// Where ENGAGE rises to (neutral) or START to (its position), or why not.
    pub(super) fn engage_target(&self, cmd: &Command) -> Result<Vec<f64>, Refusal> {
        let v: [f64; 6] = cmd.values.map(f64::from);
        let is_start = cmd.mcw == Mcw::Start;
        match self.mode {
            CommandMode::Dof | CommandMode::Mda => {
                self.check_engage_pose(cmd, &v, is_start)?;
                if !is_start {
                    return Ok(self.info.neutral.clone());
                }
                self.reach
                    .inverse(&moog_to_vmp(&v, self.s.heave_neutral()))
                    .map_err(|e| {
                        let detail = format!("START pose out of reach: {e}");
                        Refusal::latching(fault::ENVELOPE, Rule::OutOfEnvelope, (), detail)
                    })
            }
            CommandMode::Length => {
                let not_neutral = |why: String| {
                    let detail = format!("{} refused: {why}", cmd.mcw);
                    Refusal::broken(Rule::EngageNotNeutral, (), detail)
                };
                let targets = self.length_targets(&v).map_err(not_neutral)?;
                if !targets.iter().all(|x| x.is_finite()) {
                    return Err(not_neutral("lengths not finite".into()));
                }
                if is_start {
                    self.reach.check_targets(&targets).map_err(|e| {
                        let detail = format!("START lengths out of reach: {e}");
                        Refusal::latching(fault::ENVELOPE, Rule::OutOfEnvelope, (), detail)
                    })?;
                    return Ok(targets);
                }
                let off = targets
                    .iter()
                    .zip(&self.info.neutral)
                    .enumerate()
                    .find(|(i, (t, nt))| (*t - *nt).abs() > self.actuator_tolerance(*i));
                match off {
                    Some((i, (t, nt))) => {
                        let detail = format!(
                            "ENGAGE refused: actuator {} at {} not neutral ({})",
                            i + 1,
                            t,
                            nt
                        );
                        Err(Refusal::broken(Rule::EngageNotNeutral, (), detail))
                    }
                    None => Ok(self.info.neutral.clone()),
                }
            }
        }
    }

    /// DOF mode: ENGAGE's six values must be neutral (START's heave within the stroke).
    pub(super) fn check_engage_pose(
        &self,
        cmd: &Command,
        v: &[f64; 6],
        is_start: bool,
    ) -> Result<(), Refusal> {
        let d = self.about_neutral(v);
        for (i, x) in d.iter().enumerate() {
            let ok = if is_start && i == dof::HEAVE {
                let [lo, hi] = self.s.envelope.heave;
                x.is_finite() && *x >= lo && *x <= hi
            } else {
                x.is_finite() && x.abs() <= self.dof_tolerance(i)
            };
            if !ok {
                let detail = format!(
                    "{} refused: {} is {} (wire {}), not neutral",
                    cmd.mcw, DOF_NAMES[i], x, v[i]
                );
                return Err(Refusal::broken(Rule::EngageNotNeutral, (), detail));
            }
        }
        Ok(())
    }

    pub(super) fn reset(&mut self, now: Instant, peer: Peer, cmd: &Command, data: &[u8]) {
        use MachineState as S;
        match self.state {
            S::Fault2 if self.ramp.is_none() => {
                self.accept(now, peer, cmd);
                self.faults = 0;
                self.set_state(now, S::Idle);
            }
            S::Fault2 => {
                // Still parking: accepted, and applied when the park ends (hosts retry RESET
                // until the state changes; none of it is the host's fault).
                self.accept(now, peer, cmd);
                self.reset_pending = true;
            }
            S::Inhibited => {
                self.accept(now, peer, cmd);
                if self.s.reset_clears_latched {
                    self.faults = 0;
                }
                // INHIBIT during the power-up homing: back to POWER UP until it is done.
                let to = if self.ramp.as_ref().map(|r| r.goal) == Some(Goal::Home) {
                    S::PowerUp
                } else {
                    S::Idle
                };
                self.set_state(now, to);
            }
            S::PowerUp | S::Idle | S::Standby | S::Engaged | S::Parking
                if self.s.reset_clears_latched =>
            {
                self.accept(now, peer, cmd);
                self.faults = 0;
            }
            _ => self.invalid(now, peer, cmd, data),
        }
    }

    pub(super) fn disable(&mut self, now: Instant) {
        let prev = self.state;
        self.set_state(now, MachineState::Disabled);
        if prev == MachineState::Fault3 {
            return;
        }
        let parking_already = self
            .ramp
            .as_ref()
            .is_some_and(|r| r.to == self.info.park && r.goal != Goal::Rise);
        if parking_already {
            if let Some(r) = self.ramp.as_mut() {
                r.goal = Goal::DisablePark;
            }
        } else if !self.at_home {
            self.park_to(now, Goal::DisablePark);
        }
    }
}
