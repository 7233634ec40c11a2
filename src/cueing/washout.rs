//! The classical washout (Reid & Nahon 1985; Conrad & Schmidt 1970): vehicle specific force and
//! angular velocity at the head in, a platform pose out, one controller tick at a time.
//!
//! Per tick k, with the vehicle's input held over the tick and β the platform's angles at k:
//!
//! - scale and limit: f_s = clamp(k_f (f − f₀), ±L_f) per axis (f₀ = (0, 0, g), the specific
//!   force at rest), ω_s = clamp(k_ω ω, ±L_ω);
//! - translational channel: a = R(β)(f_s + f₀) − f₀ (the specific force into the platform's
//!   frame, gravity removed), per axis through s³ / ((s² + 2ζωs + ω²)(s + ω_b)), integrated
//!   twice: the filter's state holds the position, velocity and acceleration exactly;
//! - tilt coordination: f_s,x and f_s,y through ω² / (s² + 2ζωs + ω²), times the tilt gain into
//!   pitch = −K f_x, roll = +K f_y (a tilt whose gravity component gives that specific force),
//!   then the rate limit (per tick, toward the demand) and the angle limit;
//! - rotational channel: ω_s into Euler-angle rates by β (φ̇ = p + (q sin φ + r cos φ) tan θ,
//!   θ̇ = q cos φ − r sin φ, ψ̇ = (q sin φ + r cos φ) / cos θ), through s / (s + ω) or
//!   s² / (s² + 2ζωs + ω²), integrated; the platform's angles are these plus the tilt.
//!
//! Every filter is the zero-order-hold equivalent of the continuous one ([`super::filter`]).

use nalgebra::{Matrix3, Vector3};

use super::filter::{self, FilterError, Lti, Output};
use crate::config::cueing::CueingSection;
use crate::kinematics::{self, Pose};

/// One channel's filter and its outputs: the filter's own (an acceleration or a rate), its
/// integral (a velocity or an angle) and, for a translational channel, its double integral
/// (a position).
#[derive(Debug, Clone)]
struct Channel {
    lti: Lti,
    /// tf, tf / s, tf / s² (the last the zero output where tf has fewer than two zeros at 0).
    out: [Output; 3],
}

impl Channel {
    fn new(tf: &filter::Tf, dt: f64) -> Result<Channel, FilterError> {
        let lti = Lti::new(&tf.den, dt)?;
        // tf / s^k: the numerator shifted down, where its k lowest coefficients are zeros.
        let down = |k: usize| -> Result<Output, FilterError> {
            if tf.num.iter().take(k).all(|c| *c == 0.0) {
                lti.output(&tf.num[k.min(tf.num.len())..])
            } else {
                lti.output(&[0.0])
            }
        };
        let out = [down(0)?, down(1)?, down(2)?];
        Ok(Channel { lti, out })
    }
    /// The filter's output now, with `u` held from now.
    fn output(&self, u: f64) -> f64 {
        self.lti.value(&self.out[0], u)
    }
    /// Its integral now.
    fn integral(&self) -> f64 {
        self.lti.value(&self.out[1], 0.0)
    }
    /// Its double integral now.
    fn double_integral(&self) -> f64 {
        self.lti.value(&self.out[2], 0.0)
    }
}

/// What the washout commands at one tick, and the motion of the platform that follows it
/// exactly (the ideal machine).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// The commanded pose relative to home: x, y, z (m), roll, pitch, yaw (rad).
    pub pose: Pose,
    /// The platform origin's velocity, world frame, m/s.
    pub velocity: [f64; 3],
    /// The Euler-angle rates over the coming tick, rad/s.
    pub euler_rates: [f64; 3],
    /// The tilt coordination's roll and pitch rate over the coming tick, rad/s.
    pub tilt_rate: [f64; 2],
    /// A limit acted this tick (a scaled signal clipped, the tilt rate or angle limited).
    pub limited: bool,
}

/// The washout's state.
#[derive(Debug, Clone)]
pub struct Washout {
    cfg: CueingSection,
    g: f64,
    dt: f64,
    translational: [Channel; 3],
    rotational: [Channel; 3],
    /// Tilt low-passes of f_s,y (into roll) and f_s,x (into pitch).
    tilt_lp: [(Lti, Output); 2],
    /// Roll and pitch of the tilt coordination now.
    tilt: [f64; 2],
}

/// The platform's rotation R = Rz(ψ)·Ry(θ)·Rx(φ) of a pose.
pub fn rotation(pose: &Pose) -> Matrix3<f64> {
    kinematics::rotation(pose[3], pose[4], pose[5])
}

/// Body angular velocity into Euler-angle rates at roll φ, pitch θ (R = Rz·Ry·Rx).
pub fn euler_rates(w: [f64; 3], roll: f64, pitch: f64) -> [f64; 3] {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let [p, q, r] = w;
    let a = q * sr + r * cr;
    [p + a * sp / cp, q * cr - r * sr, a / cp]
}

/// Euler-angle rates into the angular velocity in world axes at pitch θ, yaw ψ (R = Rz·Ry·Rx;
/// the roll does not enter).
pub fn world_rate(rates: [f64; 3], pitch: f64, yaw: f64) -> Vector3<f64> {
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    // ψ̇ ẑ + θ̇ Rz ŷ + φ̇ Rz Ry x̂.
    Vector3::new(
        -sy * rates[1] + cy * cp * rates[0],
        cy * rates[1] + sy * cp * rates[0],
        rates[2] - sp * rates[0],
    )
}

impl Washout {
    /// At rest, for a controller tick `dt`, with gravity `g` (m/s², > 0).
    pub fn new(cfg: &CueingSection, g: f64, dt: f64) -> Result<Washout, FilterError> {
        let tr = |c: &crate::config::cueing::Translational| {
            Channel::new(
                &filter::translational(c.frequency, c.damping, c.return_frequency),
                dt,
            )
        };
        let rot = |c: &crate::config::cueing::Rotational| {
            Channel::new(&filter::rotational(c.order, c.frequency, c.damping), dt)
        };
        let lp = filter::low_pass_2(cfg.tilt.frequency, cfg.tilt.damping);
        let tilt_lti = Lti::new(&lp.den, dt)?;
        let tilt_out = tilt_lti.output(&lp.num)?;
        Ok(Washout {
            cfg: cfg.clone(),
            g,
            dt,
            translational: [tr(&cfg.surge)?, tr(&cfg.sway)?, tr(&cfg.heave)?],
            rotational: [rot(&cfg.roll)?, rot(&cfg.pitch)?, rot(&cfg.yaw)?],
            tilt_lp: [(tilt_lti.clone(), tilt_out), (tilt_lti, tilt_out)],
            tilt: [0.0; 2],
        })
    }

    /// One tick: the vehicle's specific force `f` (m/s², head, vehicle axes) and angular
    /// velocity `w` (rad/s) held from now; returns the pose commanded now and the ideal
    /// machine's motion, then advances the filters over the tick.
    pub fn step(&mut self, f: [f64; 3], w: [f64; 3]) -> Command {
        let mut limited = false;
        let mut clip = |x: f64, limit: f64| {
            let y = x.clamp(-limit, limit);
            limited |= y != x;
            y
        };
        let trans = self.cfg.translational();
        let rots = self.cfg.rotational();
        let f0 = [0.0, 0.0, self.g];
        let mut fs = [0.0; 3];
        let mut ws = [0.0; 3];
        for i in 0..3 {
            fs[i] = clip(trans[i].gain * (f[i] - f0[i]), trans[i].limit);
            ws[i] = clip(rots[i].gain * w[i], rots[i].limit);
        }
        // The pose now (the state at this tick).
        let mut pose = [0.0; 6];
        let mut velocity = [0.0; 3];
        for i in 0..3 {
            pose[i] = self.translational[i].double_integral();
            velocity[i] = self.translational[i].integral();
            pose[3 + i] = self.rotational[i].integral();
        }
        pose[3] += self.tilt[0];
        pose[4] += self.tilt[1];
        // The inputs of this tick, by the platform's angles now.
        let rot = rotation(&pose);
        let a = rot * (Vector3::from(fs) + Vector3::from(f0)) - Vector3::from(f0);
        let rates_in = euler_rates(ws, pose[3], pose[4]);
        let mut euler = [0.0; 3];
        for i in 0..3 {
            euler[i] = self.rotational[i].output(rates_in[i]);
            self.rotational[i].lti.step(rates_in[i]);
            self.translational[i].lti.step(a[i]);
        }
        // Tilt: the demand at the next tick, reached at most at the rate limit.
        let t = self.cfg.tilt;
        let mut tilt_rate = [0.0; 2];
        for (j, (u, sign)) in [(fs[1], 1.0), (fs[0], -1.0)].into_iter().enumerate() {
            let (lti, out) = &mut self.tilt_lp[j];
            lti.step(u);
            let demand = sign * t.gain * lti.value(out, 0.0);
            let step = clip(demand - self.tilt[j], t.rate_limit * self.dt);
            let next = clip(self.tilt[j] + step, t.angle_limit);
            tilt_rate[j] = (next - self.tilt[j]) / self.dt;
            self.tilt[j] = next;
        }
        euler[0] += tilt_rate[0];
        euler[1] += tilt_rate[1];
        Command {
            pose,
            velocity,
            euler_rates: euler,
            tilt_rate,
            limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::cueing::CueingSection;

    const DT: f64 = 0.001;
    const G: f64 = 9.81;

    /// The washout with no limit acting.
    fn unlimited() -> CueingSection {
        let mut c = CueingSection::default();
        for t in [&mut c.surge, &mut c.sway, &mut c.heave] {
            t.limit = 1e9;
        }
        for r in [&mut c.roll, &mut c.pitch, &mut c.yaw] {
            r.limit = 1e9;
        }
        c.tilt.rate_limit = 1e9;
        c.tilt.angle_limit = 1.4;
        c
    }

    #[test]
    fn a_held_surge_step_moves_the_platform_out_and_back_as_the_filter_says() {
        let mut c = unlimited();
        c.tilt.gain = 0.0;
        let mut w = Washout::new(&c, G, DT).unwrap();
        let (k, om, b, a0) = (
            c.surge.gain,
            c.surge.frequency,
            c.surge.return_frequency,
            2.0,
        );
        // x(t) = k a0 (A e^{−bt} − A e^{−ωt} + C t e^{−ωt}), A = 1 / (ω − b)², C = 1 / (b − ω).
        let (aa, cc) = (1.0 / (om - b).powi(2), 1.0 / (b - om));
        for i in 0..20_000 {
            let t = i as f64 * DT;
            let cmd = w.step([a0, 0.0, G], [0.0; 3]);
            let want =
                k * a0 * (aa * (-b * t).exp() - aa * (-om * t).exp() + cc * t * (-om * t).exp());
            assert!(
                (cmd.pose[0] - want).abs() < 1e-9,
                "t = {t}: {} vs {want}",
                cmd.pose[0]
            );
            assert!(!cmd.limited);
        }
    }

    #[test]
    fn tilt_coordination_pitches_nose_up_for_a_forward_force_within_its_rate_limit() {
        let mut c = unlimited();
        let mut w = Washout::new(&c, G, DT).unwrap();
        let (k, om) = (c.surge.gain, c.tilt.frequency);
        let mut last = 0.0;
        for i in 0..5000 {
            let t = i as f64 * DT;
            let cmd = w.step([1.0, 0.0, G], [0.0; 3]);
            // The low-pass's step, 1 − (1 + ωt) e^{−ωt}, times −K k.
            let want = -(1.0 / G) * k * (1.0 - (1.0 + om * t) * (-om * t).exp());
            assert!(
                (cmd.pose[4] - want).abs() < 1e-10,
                "t = {t}: {}",
                cmd.pose[4]
            );
            last = cmd.pose[4];
        }
        assert!(last < -0.04);
        // Rate-limited: never faster than the limit, and it says so.
        c.tilt.rate_limit = 0.01;
        let mut w = Washout::new(&c, G, DT).unwrap();
        let mut limited = 0;
        let mut prev = 0.0;
        for _ in 0..5000 {
            let cmd = w.step([1.0, 0.0, G], [0.0; 3]);
            assert!((cmd.pose[4] - prev).abs() <= 0.01 * DT * (1.0 + 1e-12));
            assert!(cmd.tilt_rate[1].abs() <= 0.01 * (1.0 + 1e-12));
            prev = cmd.pose[4];
            limited += usize::from(cmd.limited);
        }
        assert!(limited > 1000, "{limited}");
    }

    #[test]
    fn a_roll_rate_step_is_high_passed_and_integrated() {
        let c = unlimited();
        let mut w = Washout::new(&c, G, DT).unwrap();
        let (k, om) = (c.roll.gain, c.roll.frequency);
        for i in 0..10_000 {
            let t = i as f64 * DT;
            let cmd = w.step([0.0, 0.0, G], [0.2, 0.0, 0.0]);
            // ∫ k p e^{−ωt} = k p (1 − e^{−ωt}) / ω.
            let want = k * 0.2 * (1.0 - (-om * t).exp()) / om;
            assert!(
                (cmd.pose[3] - want).abs() < 1e-9,
                "t = {t}: {}",
                cmd.pose[3]
            );
        }
    }

    #[test]
    fn the_scaled_signal_is_limited() {
        let mut c = unlimited();
        c.surge.limit = 0.5;
        c.tilt.gain = 0.0;
        let mut a = Washout::new(&c, G, DT).unwrap();
        let mut b = Washout::new(&c, G, DT).unwrap();
        for _ in 0..2000 {
            let x = a.step([5.0, 0.0, G], [0.0; 3]);
            // 5 m/s² × 0.5 = 2.5, limited to 0.5: as 1 m/s² unscaled.
            let y = b.step([1.0, 0.0, G], [0.0; 3]);
            assert!(x.limited && !y.limited);
            assert_eq!(x.pose, y.pose);
        }
    }

    #[test]
    fn euler_rates_of_a_level_platform_are_the_body_rates() {
        assert_eq!(euler_rates([0.1, 0.2, 0.3], 0.0, 0.0), [0.1, 0.2, 0.3]);
        let w = world_rate([0.1, 0.2, 0.3], 0.0, 0.0);
        assert_eq!([w.x, w.y, w.z], [0.1, 0.2, 0.3]);
    }
}
