//! The actuator model of `reference-platforms.md`, on its own: a geared servo with a 16-bit
//! encoder at the output shaft, a discrete PID at the controller rate (integral first, derivative
//! on measurement, integral clamp), a torque limit with a linear torque–speed curve. Viscous
//! friction and the reflected rotor inertia are applied by the physics.

/// Parameters of one actuator and its controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorParams {
    /// Peak torque, N·m.
    pub torque_peak: f64,
    /// No-load speed, rad/s.
    pub no_load_speed: f64,
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Controller period, s.
    pub dt: f64,
    /// Encoder quantum, rad (2π / 2^bits).
    pub quantum: f64,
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

/// The controller's state for one actuator.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Actuator {
    integral: f64,
    prev_measured: Option<f64>,
}

impl Actuator {
    pub fn new() -> Actuator {
        Actuator::default()
    }

    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Quantise an angle as the encoder does: round(θ / q) · q.
    pub fn quantise(p: &ActuatorParams, theta: f64) -> f64 {
        (theta / p.quantum).round() * p.quantum
    }

    /// One controller tick.
    ///
    /// `theta` is the true shaft angle at the tick, `omega` the true shaft speed sampled at the
    /// tick (for the torque–speed curve), `target` the latest target, `drive` the fraction of the
    /// peak torque the drive may give (1 = full power, 0 = disabled).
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
        self.integral = (self.integral + p.ki * e * p.dt).clamp(-peak, peak);
        let u = p.kp * e + self.integral - p.kd * measured_speed;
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

    fn params() -> ActuatorParams {
        ActuatorParams {
            torque_peak: 200.0,
            no_load_speed: 8.0,
            kp: 3000.0,
            ki: 3000.0,
            kd: 100.0,
            dt: 1e-3,
            quantum: std::f64::consts::TAU / 65536.0,
        }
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
}
