//! What the dialects see of the machine: [`PlatformInfo`](vmp_protocol::PlatformInfo), built
//! from a platform by the config ([`platform_info`](crate::config::platform_info)), and [`KinematicReach`], the [`Reach`] of
//! the platform's real kinematics.

use vmp_protocol::{Pose, Reach, ReachError};

use crate::kinematics::{IkError, Kinematics};

/// [`Reach`] over the platform's closed-form IK and travel limits.
pub struct KinematicReach {
    kin: Kinematics,
}

impl KinematicReach {
    pub fn new(kin: Kinematics) -> KinematicReach {
        KinematicReach { kin }
    }
}

const AXES: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

impl Reach for KinematicReach {
    fn inverse(&self, pose: &Pose) -> Result<Vec<f64>, ReachError> {
        self.kin.inverse(pose).map_err(|e| match e {
            IkError::NotFinite { axis, .. } => ReachError::NotFinite {
                index: AXES.iter().position(|a| *a == axis).unwrap_or(0),
            },
            IkError::AxisNotFree { axis, value } => ReachError::AxisNotFree {
                axis: AXES.iter().position(|a| *a == axis).unwrap_or(0),
                value,
            },
            other => ReachError::Actuator {
                actuator: other.actuator().map(|a| a.saturating_sub(1)).unwrap_or(0),
                why: other.to_string(),
            },
        })
    }

    fn check_targets(&self, targets: &[f64]) -> Result<(), ReachError> {
        let limits = self.kin.limits();
        if targets.len() != limits.len() {
            return Err(ReachError::Count {
                expected: limits.len(),
                got: targets.len(),
            });
        }
        for (i, (&t, &(lo, hi))) in targets.iter().zip(limits).enumerate() {
            if !t.is_finite() {
                return Err(ReachError::NotFinite { index: i });
            }
            if t < lo || t > hi {
                return Err(ReachError::Actuator {
                    actuator: i,
                    why: format!(
                        "{:.3}° is outside its travel {:.1}…{:.1}°",
                        t.to_degrees(),
                        lo.to_degrees(),
                        hi.to_degrees()
                    ),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::platform_info;
    use crate::config::{self, builtin};
    use vmp_protocol::ActuatorKind;

    #[test]
    fn t3r3_info_is_consistent() {
        let p = config::parse(builtin::T3R3, "t3r3").unwrap();
        let info = platform_info(&p);
        assert_eq!(info.actuators.len(), 6);
        assert_eq!(info.dof, 6);
        assert!(
            info.neutral.iter().all(|q| q.abs() < 1e-9),
            "{:?}",
            info.neutral
        );
        assert!(info.park_pose[2] < -0.01, "{:?}", info.park_pose);
        // The describe reply's sensing point is the file's `[sensor] position`.
        assert_eq!(info.sensor_position, [0.0, 0.0, 0.8]);
        let reach = KinematicReach::new(p.kinematics.clone());
        reach.check_targets(&info.park).unwrap();
        // The park pose is inside the travel with a margin.
        for (q, a) in info.park.iter().zip(&info.actuators) {
            assert!(*q > a.min + 0.01 && *q < a.max - 0.01, "{q}");
        }
        assert!(matches!(
            reach.inverse(&[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]),
            Err(ReachError::NotFinite { index: 2 })
        ));
        assert!(matches!(
            reach.inverse(&[0.0, 0.0, -1.0, 0.0, 0.0, 0.0]),
            Err(ReachError::Actuator { .. })
        ));
        assert!(matches!(
            reach.check_targets(&[0.0; 5]),
            Err(ReachError::Count { .. })
        ));
        assert!(matches!(
            reach.check_targets(&[0.0, 0.0, 3.0, 0.0, 0.0, 0.0]),
            Err(ReachError::Actuator { actuator: 2, .. })
        ));
    }

    /// A linear actuator is described in its own unit (m, m/s, N), not by its motor's figures
    /// (the describe reply said "rotary", 418.88 "rad/s" and 24 "N·m" for the 6-UPS base).
    #[test]
    fn linear_actuators_are_described_as_linear_in_their_own_units() {
        let p = config::parse(builtin::MOOG_6DOF2000E, "moog").unwrap();
        let info = platform_info(&p);
        let (lead, eff) = (0.020, 0.9);
        for a in &info.actuators {
            assert_eq!(a.kind, ActuatorKind::Linear);
            assert!((a.max_speed - 418.88 * lead / std::f64::consts::TAU).abs() < 1e-9);
            assert!((a.max_effort - std::f64::consts::TAU * eff * 24.0 / lead).abs() < 1e-6);
            // Joint-to-joint lengths around the 1.35 m mid-stroke.
            assert!(a.min > 1.03 && a.max < 1.67 && a.min < 1.35 && a.max > 1.35);
        }
        assert!(info.neutral.iter().all(|l| (l - 1.35).abs() < 1e-9));
        assert_eq!(info.sensor_position, [0.0, 0.0, 1.0]);
    }

    #[test]
    fn t1r2_guide_axes_are_not_free() {
        let p = config::parse(builtin::T1R2, "t1r2").unwrap();
        let info = platform_info(&p);
        assert_eq!(info.actuators.len(), 3);
        let reach = KinematicReach::new(p.kinematics.clone());
        assert!(matches!(
            reach.inverse(&[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]),
            Err(ReachError::AxisNotFree { axis: 0, .. })
        ));
    }
}
