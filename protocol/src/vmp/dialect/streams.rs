//! What the controller tells a host: feedback, the description, subscriptions and their
//! streams, and the shutdown farewell.

use super::wire::{
    self, feedback_flags, ActuatorDescription, Description, Feedback, KindCode, Message,
};
use super::{ErrorCode, Msg, Refusal, Rule, Subscription, VmpDialect};
use crate::{ActuatorKind, Dialect, Instant, Peer, PlantState};

impl VmpDialect {
    pub(super) fn feedback(
        &self,
        peer: Peer,
        echo_seq: u32,
        echo_time: u64,
        streamed: bool,
    ) -> Feedback {
        let n = self.n();
        let empty = PlantState::default();
        let p = self.plant.as_ref().unwrap_or(&empty);
        let get = |v: &Vec<f64>, i: usize| v.get(i).copied().unwrap_or(f64::NAN);
        let actuators = (0..n)
            .map(|i| wire::ActuatorFeedback {
                target: self
                    .setpoint
                    .as_ref()
                    .and_then(|s| s.get(i).copied())
                    .unwrap_or(f64::NAN),
                position: get(&p.measured, i),
                speed: get(&p.speed, i),
                effort: get(&p.effort, i),
                flags: p.flags.get(i).copied().unwrap_or(0),
            })
            .collect();
        let mut flags = 0;
        if self.commander == Some(peer) {
            flags |= feedback_flags::COMMANDER;
        }
        if streamed {
            flags |= feedback_flags::STREAMED;
        }
        if self.shutting_down {
            flags |= feedback_flags::SHUTTING_DOWN;
        }
        let known = self.plant.is_some();
        let or_nan = |v: f64| if known { v } else { f64::NAN };
        Feedback {
            echo_seq,
            echo_time,
            state: self.state.wire(),
            flags,
            faults: self.faults,
            sim_time: or_nan(p.time),
            pose: p.pose.map(or_nan),
            twist: p.twist.map(or_nan),
            specific_force: p.specific_force.map(or_nan),
            angular_velocity: p.angular_velocity.map(or_nan),
            actuators,
        }
    }

    pub(super) fn description(&self, echo_seq: u32, echo_time: u64) -> Description {
        let s = &self.settings;
        let i = &self.info;
        let free_axes = i
            .free_axes
            .iter()
            .enumerate()
            .fold(0u8, |m, (k, f)| if *f { m | (1 << k) } else { m });
        Description {
            echo_seq,
            echo_time,
            dof: i.dof,
            free_axes,
            controller_rate_hz: i.controller_rate_hz,
            command_rate_hz: s.command_rate_hz,
            stream_max_hz: s.stream_max_hz as f64,
            watchdog_ms: s.watchdog_ms.min(u32::MAX as u64) as u32,
            max_step: s.max_step,
            max_step_linear: s.max_step_linear,
            max_step_angular: s.max_step_angular,
            reach: i.reach,
            park_pose: i.park_pose,
            name: i.name.clone(),
            actuators: i
                .actuators
                .iter()
                .enumerate()
                .map(|(k, a)| ActuatorDescription {
                    kind: match a.kind {
                        ActuatorKind::Rotary => KindCode::Rotary,
                        ActuatorKind::Linear => KindCode::Linear,
                    },
                    min: a.min,
                    max: a.max,
                    max_speed: a.max_speed,
                    max_effort: a.max_effort,
                    neutral: i.neutral.get(k).copied().unwrap_or(f64::NAN),
                    park: i.park.get(k).copied().unwrap_or(f64::NAN),
                })
                .collect(),
            sensor_position: Some(i.sensor_position),
            validation_lifetime_ms: Some(s.validation_lifetime_ms.min(u32::MAX as u64) as u32),
        }
    }

    pub(super) fn on_subscribe(&mut self, m: &Msg, rate_hz: u16) {
        let (now, peer) = (m.now, m.peer);
        let max = self.settings.stream_max_hz;
        if rate_hz == 0 || rate_hz > max {
            let d = format!("subscribe rate {rate_hz} Hz outside 1..={max}");
            let answer = (ErrorCode::BadRate, max);
            return self.refuse(m, Refusal::broken(Rule::ValidSubscribeRate, answer, d));
        }
        let period = 1_000_000_000 / rate_hz as u64;
        let ps = self.peer_mut(now, peer);
        ps.subscription = Some(Subscription {
            period,
            next: now.add_nanos(period),
        });
        self.accepted(m, vec![rate_hz as f64]);
    }

    pub(super) fn tick_streams(&mut self, now: Instant) {
        let timeout = self
            .settings
            .subscription_timeout_ms
            .saturating_mul(1_000_000);
        let due: Vec<Peer> = self
            .peers
            .iter()
            .filter(|(_, s)| s.subscription.as_ref().is_some_and(|x| x.next <= now))
            .map(|(p, _)| *p)
            .collect();
        for peer in due {
            let Some(ps) = self.peers.get_mut(&peer) else {
                continue;
            };
            let lapsed = ps.last_heard.is_none_or(|h| now.since(h) >= timeout);
            let unproved = matches!(peer, Peer::Udp(_)) && ps.proved_until.is_none_or(|t| now >= t);
            if lapsed || unproved {
                // The host went away without unsubscribing, or no longer proves it listens
                // at its address: stop quietly.
                ps.subscription = None;
                continue;
            }
            if let Some(sub) = ps.subscription.as_mut() {
                while sub.next <= now {
                    sub.next = sub.next.add_nanos(sub.period);
                }
            }
            let (es, et) = (ps.echo_seq, ps.echo_time);
            let fb = self.feedback(peer, es, et, true);
            self.send(now, peer, Message::Feedback(fb));
        }
    }

    /// Once the shutdown park is done: one last feedback (state parked, SHUTTING_DOWN,
    /// STREAMED) to the commander and the subscribers of the moment of the shutdown, so that
    /// a UDP host hears the end (§6.7).
    pub(super) fn tick_farewell(&mut self, now: Instant) {
        if !self.shutting_down || !self.is_parked() {
            return;
        }
        let Some(peers) = self.farewell.take() else {
            return;
        };
        for peer in peers {
            if !self.is_proved(&peer, now) {
                continue;
            }
            let Some(ps) = self.peers.get_mut(&peer) else {
                continue;
            };
            ps.subscription = None;
            let (es, et) = (ps.echo_seq, ps.echo_time);
            let fb = self.feedback(peer, es, et, true);
            self.send(now, peer, Message::Feedback(fb));
        }
        self.farewell = Some(Vec::new());
    }
}
