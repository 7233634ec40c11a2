//! The actuator model of `docs/reference-platforms.md`, on its own: a servo motor with an encoder, a
//! discrete PID at the controller rate (integral first, derivative on measurement, integral
//! clamp), a torque limit with a linear torque–speed curve. Viscous friction and the reflected
//! rotor inertia are applied by the physics. [`AntiWindup`] is a setting of the controller
//! beyond that model (off in the reference platforms).
//!
//! One model serves rotary and linear actuators. The controller works in the actuator's own
//! position unit — rad for a crank, m for a linear actuator — with gains for that unit; the
//! validated [`Drive`] of the platform file (`config::drive`, where the
//! [`Transmission`](crate::config::Transmission) turns motor-side figures into actuator-side
//! ones) gives the controller its limits and its encoder ([`ActuatorParams::new`]). A linear
//! actuator's encoder is referenced at the retracted end stop (the homing position of an
//! incremental encoder), so a measured length is l_min + round((l − l_min)/q)·q.

use crate::config::{AntiWindup, Drive};

/// Parameters of one actuator and its controller, in the actuator's own unit (rad or m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorParams {
    /// Peak effort: torque (N·m) for a crank, force (N) for a linear actuator.
    pub torque_peak: f64,
    /// No-load speed, rad/s or m/s.
    pub no_load_speed: f64,
    /// Gains, in N·m/rad, N·m/(rad·s), N·m·s/rad (or N/m, N/(m·s), N·s/m).
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Controller period, s.
    pub dt: f64,
    /// Encoder quantum, rad (2π / 2^bits) or m (lead / counts).
    pub quantum: f64,
    /// Encoder zero: the position that reads as an exact count (0 for a crank).
    pub zero: f64,
    /// The integral's behaviour while the output is limited.
    pub anti_windup: AntiWindup,
    /// Time constant of a first-order low-pass on the measured speed the derivative term
    /// uses, s (0: none, the reference model). See [`Actuator::tick`].
    pub derivative_filter_s: f64,
}

impl ActuatorParams {
    /// The controller's parameters of `drive` with these gains (in the actuator's unit) and
    /// period, and no anti-windup beyond the integral clamp (the reference model).
    pub fn new(drive: &Drive, kp: f64, ki: f64, kd: f64, dt: f64) -> ActuatorParams {
        ActuatorParams {
            torque_peak: drive.effort_peak,
            no_load_speed: drive.no_load_speed,
            kp,
            ki,
            kd,
            dt,
            quantum: drive.quantum,
            zero: drive.zero,
            anti_windup: AntiWindup::None,
            derivative_filter_s: 0.0,
        }
    }
}

/// What one controller tick produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickOutput {
    /// Measured (quantised) angle, rad.
    pub measured: f64,
    /// Measured velocity (difference of measured angles), rad/s.
    pub measured_speed: f64,
    /// Torque applied until the next tick, N·m.
    pub torque: f64,
    /// The PID output exceeded the peak torque.
    pub saturated: bool,
    /// The torque–speed curve cut the torque below what the peak limit allowed.
    pub speed_limited: bool,
}

/// The PID demand with a given integral, and the torque after the limits.
struct Output {
    demand: f64,
    torque: f64,
    saturated: bool,
    speed_limited: bool,
}

/// The controller's state for one actuator.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Actuator {
    integral: f64,
    prev_measured: Option<f64>,
    /// The measured speed through the derivative filter.
    filtered_speed: f64,
}

impl Actuator {
    pub fn new() -> Actuator {
        Actuator::default()
    }

    #[cfg(test)]
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// A controller in the middle of a run: its integral, the encoder reading of the last tick
    /// and the measured speed its derivative filter holds.
    pub fn resumed(integral: f64, prev_measured: f64, filtered_speed: f64) -> Actuator {
        Actuator {
            integral,
            prev_measured: Some(prev_measured),
            filtered_speed,
        }
    }

    /// Quantise a position as the encoder does: round(θ / q) · q, or, with an encoder zero z,
    /// z + round((θ − z) / q) · q.
    pub fn quantise(p: &ActuatorParams, theta: f64) -> f64 {
        if p.zero == 0.0 {
            (theta / p.quantum).round() * p.quantum
        } else {
            p.zero + ((theta - p.zero) / p.quantum).round() * p.quantum
        }
    }

    /// The PID demand u = Kp·e + I − Kd·ωm and the torque after the peak limit and, when
    /// motoring, the torque–speed curve.
    fn output(
        p: &ActuatorParams,
        e: f64,
        integral: f64,
        d_speed: f64,
        omega: f64,
        peak: f64,
    ) -> Output {
        let u = p.kp * e + integral - p.kd * d_speed;
        let mut torque = u.clamp(-peak, peak);
        let saturated = u.abs() > peak;
        let mut speed_limited = false;
        if torque * omega > 0.0 {
            let bound = peak * (1.0 - omega.abs() / p.no_load_speed).max(0.0);
            if torque.abs() > bound {
                torque = bound.copysign(torque);
                speed_limited = true;
            }
        }
        Output {
            demand: u,
            torque,
            saturated,
            speed_limited,
        }
    }

    /// One controller tick.
    ///
    /// `theta` is the true position (shaft angle or length) at the tick, `omega` the true speed
    /// sampled at the tick (for the torque–speed curve), `target` the latest target, `drive` the fraction of the
    /// peak torque the drive may give (1 = full power, 0 = disabled).
    ///
    /// With `derivative_filter_s` T > 0, the derivative term uses the measured speed through a
    /// first-order low-pass, y[k] = y[k−1] + Δt/(T + Δt)·(ωm[k] − y[k−1]): one encoder count
    /// in one tick is a speed step of q/Δt, which Kd turns into a torque kick every time the
    /// reading flickers between two counts; the filter spreads it over T.
    pub fn tick(
        &mut self,
        p: &ActuatorParams,
        theta: f64,
        omega: f64,
        target: f64,
        drive: f64,
    ) -> TickOutput {
        let measured = Self::quantise(p, theta);
        let measured_speed = match self.prev_measured {
            Some(prev) => (measured - prev) / p.dt,
            None => 0.0,
        };
        self.prev_measured = Some(measured);
        // The derivative filter: y += Δt/(T + Δt)·(ωm − y); none (exactly ωm) for T = 0.
        let d_speed = if p.derivative_filter_s > 0.0 {
            let a = p.dt / (p.derivative_filter_s + p.dt);
            self.filtered_speed += a * (measured_speed - self.filtered_speed);
            self.filtered_speed
        } else {
            measured_speed
        };
        let peak = p.torque_peak * drive.clamp(0.0, 1.0);
        if peak <= 0.0 {
            // A disabled drive gives no torque; its integrator is held at zero so that it
            // does not kick when the drive comes back.
            self.integral = 0.0;
            return TickOutput {
                measured,
                measured_speed,
                torque: 0.0,
                saturated: false,
                speed_limited: false,
            };
        }
        let e = target - measured;
        let integral = (self.integral + p.ki * e * p.dt).clamp(-peak, peak);
        let mut out = Self::output(p, e, integral, d_speed, omega, peak);
        match p.anti_windup {
            AntiWindup::None => self.integral = integral,
            AntiWindup::Conditional => {
                // Limited, and integrating would push further into the limit: hold.
                let limited = out.torque != out.demand;
                if limited && e * out.demand > 0.0 {
                    self.integral = self.integral.clamp(-peak, peak);
                    out = Self::output(p, e, self.integral, d_speed, omega, peak);
                } else {
                    self.integral = integral;
                }
            }
        }
        let Output {
            torque,
            saturated,
            speed_limited,
            ..
        } = out;
        TickOutput {
            measured,
            measured_speed,
            torque,
            saturated,
            speed_limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Motor, Transmission};
    use std::f64::consts::TAU;

    fn params() -> ActuatorParams {
        ActuatorParams {
            torque_peak: 200.0,
            no_load_speed: 8.0,
            kp: 3000.0,
            ki: 3000.0,
            kd: 100.0,
            dt: 1e-3,
            quantum: std::f64::consts::TAU / 65536.0,
            zero: 0.0,
            anti_windup: AntiWindup::None,
            derivative_filter_s: 0.0,
        }
    }

    #[test]
    fn a_screw_converts_motor_figures_in_one_place() {
        let motor = Motor {
            torque_peak: 20.0,
            no_load_speed: 400.0,
            inertia: 1e-3,
            viscous_friction: 2e-3,
            counts_per_rev: 1000.0,
        };
        let screw = Transmission::Screw {
            lead: 0.02,
            efficiency: 0.9,
        };
        let d = Drive::new(motor, screw, (1.0, 1.6), (1.01, 1.59));
        let ratio = TAU / 0.02;
        assert!((d.effort_peak - TAU * 0.9 * 20.0 / 0.02).abs() < 1e-9);
        assert!((d.no_load_speed - 400.0 * 0.02 / TAU).abs() < 1e-12);
        assert!((d.inertia - 1e-3 * ratio * ratio).abs() < 1e-9);
        assert!((d.damping - 2e-3 * ratio * ratio).abs() < 1e-9);
        assert!((d.quantum - 0.02 / 1000.0).abs() < 1e-18);
        assert!((screw.motor_speed(d.no_load_speed) - 400.0).abs() < 1e-9);
        assert!(d.is_linear());
        // Power balance: F·v = η·τ·ω at any operating point.
        let (tau, omega) = (7.0, 123.0);
        let (f, v) = (screw.effort(tau), screw.speed(omega));
        assert!((f * v - 0.9 * tau * omega).abs() < 1e-9);
        // The encoder counts from the retracted stop.
        let p = ActuatorParams::new(&d, 1.0, 0.0, 0.0, 1e-3);
        assert_eq!(Actuator::quantise(&p, 1.0), 1.0);
        let m = Actuator::quantise(&p, 1.0 + 3.4 * d.quantum);
        assert!((m - (1.0 + 3.0 * d.quantum)).abs() < 1e-15);
        // A crank's drive is the identity with a 2^bits encoder on the output shaft.
        let crank = Drive::new(
            Motor {
                counts_per_rev: 65536.0,
                ..motor
            },
            Transmission::Shaft,
            (-1.0, 1.0),
            (-0.9, 0.9),
        );
        assert_eq!(crank.effort_peak, 20.0);
        assert_eq!(crank.no_load_speed, 400.0);
        assert_eq!(crank.quantum, std::f64::consts::TAU / 65536.0);
        assert_eq!(crank.zero, 0.0);
        assert!(!crank.is_linear());
    }

    #[test]
    fn quantisation_rounds_to_the_encoder_count() {
        let p = params();
        let q = p.quantum;
        assert_eq!(Actuator::quantise(&p, 0.4 * q), 0.0);
        assert_eq!(Actuator::quantise(&p, 0.6 * q), q);
        assert_eq!(Actuator::quantise(&p, -1.6 * q), -2.0 * q);
        // The controller sees the quantised angle: an error below half a count is no error.
        let mut a = Actuator::new();
        let out = a.tick(&p, 0.0, 0.0, 0.49 * q, 1.0);
        assert_eq!(out.measured, 0.0);
        assert!((out.torque - (3000.0 * 0.49 * q + 3000.0 * 0.49 * q * 1e-3)).abs() < 1e-9);
        let out = a.tick(&p, 0.51 * q, 0.0, 0.49 * q, 1.0);
        assert_eq!(out.measured, q);
        // Derivative on measurement: one count in one tick is Kd·q/Δt of braking.
        assert!(out.measured_speed > 0.0);
    }

    #[test]
    fn large_error_saturates_at_peak_torque() {
        let p = params();
        let mut a = Actuator::new();
        let out = a.tick(&p, 0.0, 0.0, 1.0, 1.0);
        assert_eq!(out.torque, 200.0);
        assert!(out.saturated && !out.speed_limited);
        let out = a.tick(&p, 0.0, 0.0, -1.0, 1.0);
        assert_eq!(out.torque, -200.0);
        assert!(out.saturated);
    }

    #[test]
    fn torque_speed_curve_derates_only_when_motoring() {
        let p = params();
        // Motoring at half the no-load speed: at most half the peak.
        let mut a = Actuator::new();
        let out = a.tick(&p, 0.0, 4.0, 1.0, 1.0);
        assert!((out.torque - 100.0).abs() < 1e-12, "{}", out.torque);
        assert!(out.speed_limited);
        // Above the no-load speed: no motoring torque at all.
        let mut a = Actuator::new();
        let out = a.tick(&p, 0.0, 9.0, 1.0, 1.0);
        assert_eq!(out.torque, 0.0);
        // Braking (torque against the speed): the full peak.
        let mut a = Actuator::new();
        let out = a.tick(&p, 0.0, 4.0, -1.0, 1.0);
        assert_eq!(out.torque, -200.0);
        assert!(!out.speed_limited);
    }

    #[test]
    fn integral_is_clamped_to_the_peak_torque() {
        let p = params();
        let mut a = Actuator::new();
        // Integral first, with this tick's error: Ki·e·Δt = 3000·1·1e-3 = 3 N·m per tick.
        a.tick(&p, 0.0, 0.0, 1.0, 1.0);
        assert!((a.integral() - 3.0).abs() < 1e-12);
        for _ in 0..1000 {
            a.tick(&p, 0.0, 0.0, 1.0, 1.0);
        }
        assert_eq!(a.integral(), 200.0);
        // And it unwinds from the clamp at once when the error changes sign.
        a.tick(&p, 0.0, 0.0, -1.0, 1.0);
        assert!((a.integral() - 197.0).abs() < 1e-12);
    }

    #[test]
    fn pid_sign_and_derivative_on_measurement() {
        let p = params();
        let mut a = Actuator::new();
        let q = p.quantum;
        let out = a.tick(&p, 0.0, 0.0, 100.0 * q, 1.0);
        let e = 100.0 * q;
        assert!((out.torque - (p.kp * e + p.ki * e * p.dt)).abs() < 1e-9);
        // The target jumps: no derivative kick, since the derivative acts on the measurement.
        let out2 = a.tick(&p, 0.0, 0.0, 200.0 * q, 1.0);
        let e2 = 200.0 * q;
        assert!((out2.torque - (p.kp * e2 + p.ki * (e + e2) * p.dt)).abs() < 1e-9);
    }

    #[test]
    fn a_disabled_drive_gives_no_torque() {
        let p = params();
        let mut a = Actuator::new();
        a.tick(&p, 0.0, 0.0, 1.0, 1.0);
        let out = a.tick(&p, 0.0, 0.0, 1.0, 0.0);
        assert_eq!(out.torque, 0.0);
        assert_eq!(a.integral(), 0.0);
        let out = a.tick(&p, 0.0, 0.0, 1.0, 0.25);
        assert_eq!(out.torque, 50.0);
    }

    /// With `conditional`, the integral holds while the output is limited in the error's
    /// direction (peak limit or torque–speed curve), integrates when it is not, and unwinds
    /// when the error pulls out of the limit; without, the same ticks wind it up.
    #[test]
    fn conditional_anti_windup_holds_the_integral_only_while_limited() {
        let conditional = ActuatorParams {
            anti_windup: AntiWindup::Conditional,
            ..params()
        };
        let (mut off, mut on) = (Actuator::new(), Actuator::new());
        // A large error saturates the output: the reference model integrates, conditional
        // integration holds.
        for _ in 0..10 {
            off.tick(&params(), 0.0, 0.0, 1.0, 1.0);
            on.tick(&conditional, 0.0, 0.0, 1.0, 1.0);
        }
        assert!((off.integral() - 30.0).abs() < 1e-9, "{}", off.integral());
        assert_eq!(on.integral(), 0.0);
        // Slewing near the no-load speed: Kp·e (30 N·m) is below the peak, but the
        // torque–speed curve caps the torque at 200·(1 − 7.5/8) = 12.5 N·m: still limited.
        let e = 0.01;
        let out = on.tick(&conditional, 0.0, 7.5, e, 1.0);
        assert!(out.speed_limited && !out.saturated, "{out:?}");
        assert_eq!(on.integral(), 0.0);
        // Not limited: it integrates, as the reference model does (Ki·e·Δt = 0.03 N·m).
        let out = on.tick(&conditional, 0.0, 0.0, e, 1.0);
        assert!(!out.speed_limited && !out.saturated, "{out:?}");
        assert!((on.integral() - 3000.0 * e * 1e-3).abs() < 1e-12);
        // Limited, but the error pulls out of the limit (a negative error while the wound
        // integral still drives the output positive, capped by the torque–speed curve): it
        // integrates, towards the error.
        let mut wound = Actuator::new();
        for _ in 0..100 {
            wound.tick(&params(), 0.0, 0.0, 1.0, 1.0);
        }
        let before = wound.integral();
        assert_eq!(before, 200.0);
        let out = wound.tick(&conditional, 0.0, 7.5, -0.01, 1.0);
        assert!(out.speed_limited && out.torque > 0.0, "{out:?}");
        assert!((wound.integral() - (before - 3000.0 * 0.01 * 1e-3)).abs() < 1e-9);
    }
}
