//! The platform as the page draws it (`GET /api/describe`): joints, cranks and rods or linear
//! actuators, the plate, the guide, the sensing point, and each actuator's limits.
//!
//! The page places the moving parts from a [`super::Frame`] with the formulas of
//! [`crate::kinematics`]: crank tip A_i = b_i + a·(cos θ_i·d_i + sin θ_i·z), plate anchor
//! P_i = t + R·p_i with t = (x, y, h0 + z) and R = Rz(yaw)·Ry(pitch)·Rx(roll).

use serde::Serialize;

use crate::config::Platform;
use crate::kinematics::{Guide, Kinematics, Legs};

/// One actuator's leg.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneLeg {
    /// Crank pivot, or a linear actuator's base joint (world, m).
    pub base: [f64; 3],
    /// Plate anchor (plate frame, m).
    pub anchor: [f64; 3],
    /// Unit crank direction at θ = 0 (a crank only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub direction: Option<[f64; 3]>,
}

/// The platform description the page draws.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scene {
    /// "live" (a running daemon) or "replay" (`vmp view`).
    pub mode: &'static str,
    pub name: String,
    /// "rotary" (positions in rad, effort in N·m) or "linear" (m, N).
    pub kind: &'static str,
    pub dof: usize,
    /// Which of [x, y, z, roll, pitch, yaw] the plate moves in.
    pub free_axes: [bool; 6],
    /// Plate origin height at home, m.
    pub home_height: f64,
    /// Crank length a and rod length l, m (rotary only; 0 for linear).
    pub crank_length: f64,
    pub rod_length: f64,
    /// "heave-pitch-roll", "pitch-roll" or none.
    pub guide: Option<&'static str>,
    pub legs: Vec<SceneLeg>,
    /// Accepted target range per actuator (rad or m).
    pub travel: Vec<[f64; 2]>,
    /// Hard end stops (rad or m).
    pub end_stops: [f64; 2],
    /// Peak torque (N·m) or force (N), and no-load speed (rad/s or m/s).
    pub effort_limit: f64,
    pub speed_limit: f64,
    /// The sensing point of the virtual IMU, plate frame, m.
    pub sensor: [f64; 3],
    pub rate_hz: f64,
    /// The serving dialect (live), or the file replayed.
    pub source: String,
    /// The daemon's counters named in words (live; empty for a replay).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub counters: Vec<super::CounterName>,
}

fn arr(v: &nalgebra::Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl Scene {
    /// The description of `platform`; `source` names the dialect or the file.
    pub fn new(platform: &Platform, mode: &'static str, source: &str) -> Scene {
        let kin: &Kinematics = &platform.kinematics;
        let (legs, crank_length, rod_length) = match kin.legs() {
            Legs::Rotary(r) => (
                r.legs
                    .iter()
                    .map(|l| SceneLeg {
                        base: arr(&l.pivot),
                        anchor: arr(&l.anchor),
                        direction: Some(arr(&l.direction)),
                    })
                    .collect(),
                r.crank_length,
                r.rod_length,
            ),
            Legs::Linear(l) => (
                l.iter()
                    .map(|l| SceneLeg {
                        base: arr(&l.base),
                        anchor: arr(&l.anchor),
                        direction: None,
                    })
                    .collect(),
                0.0,
                0.0,
            ),
        };
        let drive = platform.drive();
        Scene {
            mode,
            name: platform.name().to_string(),
            kind: kin.kind().name(),
            dof: kin.dof(),
            free_axes: kin.free_axes(),
            home_height: kin.home_height(),
            crank_length,
            rod_length,
            guide: kin.guide().map(Guide::name),
            legs,
            travel: kin.limits().iter().map(|&(a, b)| [a, b]).collect(),
            end_stops: [drive.end_stops.0, drive.end_stops.1],
            effort_limit: drive.effort_peak,
            speed_limit: drive.no_load_speed,
            sensor: platform.file.sensor.position,
            rate_hz: platform.file.controller.rate_hz,
            source: source.to_string(),
            counters: Vec::new(),
        }
    }

    pub fn actuator_count(&self) -> usize {
        self.legs.len()
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn platform(path: &str) -> Platform {
        let p = format!("{}/{path}", env!("CARGO_MANIFEST_DIR"));
        crate::config::load(std::path::Path::new(&p)).expect("shipped config")
    }

    #[test]
    fn a_crank_platform_is_described_with_its_cranks() {
        let s = Scene::new(&platform("config/t3r3.toml"), "live", "vmp");
        assert_eq!(s.kind, "rotary");
        assert_eq!(s.legs.len(), 6);
        assert_eq!(s.crank_length, 0.15);
        assert_eq!(s.rod_length, 0.60);
        assert_eq!(s.effort_limit, 200.0);
        assert!(s.legs.iter().all(|l| l.direction.is_some()));
        // Pivots on radius 0.50 in the base plane, anchors on 0.35.
        for l in &s.legs {
            assert!((l.base[0].hypot(l.base[1]) - 0.50).abs() < 1e-12);
            assert_eq!(l.base[2], 0.0);
            assert!((l.anchor[0].hypot(l.anchor[1]) - 0.35).abs() < 1e-12);
        }
        let json: serde_json::Value = serde_json::from_str(&s.to_json()).expect("json");
        assert_eq!(json["legs"].as_array().map(Vec::len), Some(6));
        assert_eq!(json["guide"], serde_json::Value::Null);
    }

    #[test]
    fn a_guided_platform_names_its_guide() {
        let s = Scene::new(&platform("config/t1r2.toml"), "replay", "x.csv");
        assert_eq!(s.guide, Some("heave-pitch-roll"));
        assert_eq!(s.legs.len(), 3);
        assert_eq!(s.free_axes, [false, false, true, true, true, false]);
    }

    #[test]
    fn a_linear_platform_has_no_cranks() {
        let s = Scene::new(&platform("config/moog-6dof2000e.toml"), "live", "moog");
        assert_eq!(s.kind, "linear");
        assert_eq!(s.legs.len(), 6);
        assert!(s.legs.iter().all(|l| l.direction.is_none()));
        let json = s.to_json();
        assert!(!json.contains("direction"));
        // Travel is in metres and inside the end stops.
        for t in &s.travel {
            assert!(s.end_stops[0] <= t[0] && t[0] < t[1] && t[1] <= s.end_stops[1]);
        }
    }
}
