//! The actuators as the platform file gives them, validated: the motor as its data sheet gives
//! it, the [`Transmission`] that turns its figures into the actuator's own unit (rad for a
//! crank, m for a linear actuator), and the [`Drive`] that results, with its stops and travel.
//! Plain data: the simulator builds its controllers from it (`sim::actuator`).
//!
//! - a crank ([`Transmission::Shaft`]): the figures are already at the output shaft (torque
//!   and speed after the gearbox, J_r = J_rotor·N², a 2^bits encoder on the output shaft);
//! - a linear actuator ([`Transmission::Screw`]): a motor turning a ball screw of lead p (m per
//!   revolution) and efficiency η. Force F = 2π·η·τ/p, speed v = ω·p/(2π), the rotor's inertia
//!   as an equivalent mass J·(2π/p)², the motor's viscous friction b·(2π/p)² N·s/m. The encoder
//!   is on the motor (counts per motor revolution), so the length resolution is p / counts;
//!   it is referenced at the retracted end stop (the homing position of an incremental
//!   encoder). The efficiency is applied to the motor torque in both directions.

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

/// What keeps the integral term from winding up while the output is limited (`[controller]
/// anti_windup`), as servo drives offer it.
///
/// The reference model (`docs/reference-platforms.md`) has none beyond clamping the integral to
/// the peak effort: during a long slew the error stays large while the torque limit or the
/// torque–speed curve caps the output, the integral grows towards the clamp, and it has to be
/// unwound past the target — overshoot and a slow creep back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum AntiWindup {
    /// The reference model: the integral is only clamped to ±peak effort.
    #[default]
    None,
    /// Conditional integration (clamping): while the output is limited — by the peak effort or
    /// by the torque–speed curve — and the error pushes further into that limit, the integral
    /// keeps its value instead of growing. It integrates as before whenever the output is not
    /// limited or the error pulls it out of the limit.
    Conditional,
}

/// How the motor moves the actuator's position coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transmission {
    /// A crank on the output shaft; the motor figures are given at the output shaft already
    /// (the identity).
    Shaft,
    /// A ball screw: `lead` m of travel per motor revolution, `efficiency` in (0, 1].
    Screw { lead: f64, efficiency: f64 },
}

impl Transmission {
    /// Motor radians per unit of actuator position (1 for a shaft, 2π/lead for a screw).
    pub fn ratio(&self) -> f64 {
        match *self {
            Transmission::Shaft => 1.0,
            Transmission::Screw { lead, .. } => TAU / lead,
        }
    }
    /// Actuator effort (N·m or N) from a motor torque (N·m).
    pub fn effort(&self, torque: f64) -> f64 {
        match *self {
            Transmission::Shaft => torque,
            Transmission::Screw { lead, efficiency } => TAU * efficiency * torque / lead,
        }
    }
    /// Actuator speed (rad/s or m/s) from a motor speed (rad/s).
    pub fn speed(&self, motor_speed: f64) -> f64 {
        match *self {
            Transmission::Shaft => motor_speed,
            Transmission::Screw { lead, .. } => motor_speed * lead / TAU,
        }
    }
    /// Motor speed (rad/s) from an actuator speed.
    pub fn motor_speed(&self, speed: f64) -> f64 {
        speed * self.ratio()
    }
    /// The rotor's inertia as seen by the actuator (kg·m² or kg).
    pub fn inertia(&self, rotor_inertia: f64) -> f64 {
        match *self {
            Transmission::Shaft => rotor_inertia,
            Transmission::Screw { .. } => rotor_inertia * self.ratio() * self.ratio(),
        }
    }
    /// Viscous friction at the motor (N·m·s/rad) as seen by the actuator (N·m·s/rad or N·s/m).
    pub fn damping(&self, motor_damping: f64) -> f64 {
        match *self {
            Transmission::Shaft => motor_damping,
            Transmission::Screw { .. } => motor_damping * self.ratio() * self.ratio(),
        }
    }
    /// Encoder quantum in actuator units from its counts per (motor or output) revolution.
    pub fn quantum(&self, counts_per_rev: f64) -> f64 {
        match *self {
            Transmission::Shaft => TAU / counts_per_rev,
            Transmission::Screw { lead, .. } => lead / counts_per_rev,
        }
    }
}

/// A motor as a data sheet gives it (for a crank: at the output shaft, after the gearbox).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor {
    /// Peak torque, N·m.
    pub torque_peak: f64,
    /// No-load speed, rad/s (linear torque–speed curve).
    pub no_load_speed: f64,
    /// Rotor inertia (for a crank: already reflected through the gearbox), kg·m².
    pub inertia: f64,
    /// Viscous friction, N·m·s/rad.
    pub viscous_friction: f64,
    /// Encoder counts per revolution of the shaft it sits on.
    pub counts_per_rev: f64,
}

/// One actuator in its own unit (rad or m): the motor through its transmission, and its
/// limits. Built from the `[actuators]` of a platform file ([`super::Platform::drive`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    pub motor: Motor,
    pub transmission: Transmission,
    /// Peak effort, N·m or N.
    pub effort_peak: f64,
    /// No-load speed, rad/s or m/s.
    pub no_load_speed: f64,
    /// Reflected rotor inertia, kg·m² or kg (an equivalent mass for a screw).
    pub inertia: f64,
    /// Viscous friction, N·m·s/rad or N·s/m.
    pub damping: f64,
    /// Encoder quantum, rad or m.
    pub quantum: f64,
    /// Encoder zero (0 for a crank; the retracted end stop for a linear actuator).
    pub zero: f64,
    /// Hard end stops, rad or m (joint-to-joint lengths for a linear actuator).
    pub end_stops: (f64, f64),
    /// Accepted target range, rad or m, inside the end stops.
    pub travel: (f64, f64),
}

impl Drive {
    /// The actuator-side figures of `motor` through `transmission`.
    pub fn new(
        motor: Motor,
        transmission: Transmission,
        end_stops: (f64, f64),
        travel: (f64, f64),
    ) -> Drive {
        let zero = match transmission {
            Transmission::Shaft => 0.0,
            Transmission::Screw { .. } => end_stops.0,
        };
        Drive {
            motor,
            transmission,
            effort_peak: transmission.effort(motor.torque_peak),
            no_load_speed: transmission.speed(motor.no_load_speed),
            inertia: transmission.inertia(motor.inertia),
            damping: transmission.damping(motor.viscous_friction),
            quantum: transmission.quantum(motor.counts_per_rev),
            zero,
            end_stops,
            travel,
        }
    }

    /// True for a linear (screw) actuator.
    pub fn is_linear(&self) -> bool {
        matches!(self.transmission, Transmission::Screw { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The setting reads from the config as a kebab-case word; absent is the reference model.
    #[test]
    fn anti_windup_setting_names() {
        #[derive(Deserialize)]
        struct T {
            #[serde(default)]
            a: AntiWindup,
        }
        let t: T = toml::from_str("a = \"conditional\"").unwrap();
        assert_eq!(t.a, AntiWindup::Conditional);
        let t: T = toml::from_str("a = \"none\"").unwrap();
        assert_eq!(t.a, AntiWindup::None);
        let t: T = toml::from_str("").unwrap();
        assert_eq!(t.a, AntiWindup::None);
        assert!(toml::from_str::<T>("a = \"clamp\"").is_err());
    }
}
