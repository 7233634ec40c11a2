//! What the dialects see of the machine: [`PlatformInfo`] built from a [`Platform`] (plain
//! data of the validated file, so that the `[server]` checks can use it).
//!
//! - Neutral: the IK of the home pose (all zeros; for the reference machines every crank at 0).
//! - Park: the plate straight down from home by the file's `[park] heave` (checked reachable
//!   when the file is read), or else to [`DEFAULT_PARK_FRACTION`] of the lowest heave the
//!   platform reaches (the rest is a margin from the travel limits, so a parked machine is not
//!   on a stop), its actuator positions by IK. A platform whose IK fails there (cannot happen
//!   for a connected reach interval) parks at neutral.

use vmp_protocol::{ActuatorInfo, ActuatorKind, PlatformInfo, Pose};

use super::{Platform, DEFAULT_PARK_FRACTION};

/// The dialect-facing description of a platform.
pub fn platform_info(platform: &Platform) -> PlatformInfo {
    let kin = &platform.kinematics;
    // In the actuator's own unit: a screw's motor figures converted to m/s and N.
    let drive = platform.drive();
    let kind = if platform.is_linear() {
        ActuatorKind::Linear
    } else {
        ActuatorKind::Rotary
    };
    let actuators = kin
        .limits()
        .iter()
        .map(|&(min, max)| ActuatorInfo {
            kind,
            min,
            max,
            max_speed: drive.no_load_speed,
            max_effort: drive.effort_peak,
        })
        .collect();
    let n = kin.actuator_count();
    let neutral = kin.inverse(&[0.0; 6]).unwrap_or_else(|_| vec![0.0; n]);
    let reach = kin.reach();
    let mut park_pose: Pose = [0.0; 6];
    park_pose[2] = match &platform.file.park {
        Some(park) => park.heave,
        None => DEFAULT_PARK_FRACTION * reach[2][0],
    };
    let park = match kin.inverse(&park_pose) {
        Ok(q) => q,
        Err(_) => {
            park_pose = [0.0; 6];
            neutral.clone()
        }
    };
    PlatformInfo {
        name: platform.name().to_string(),
        dof: kin.dof() as u8,
        free_axes: kin.free_axes(),
        actuators,
        neutral,
        park,
        park_pose,
        controller_rate_hz: platform.file.controller.rate_hz,
        reach,
        sensor_position: platform.file.sensor.position,
    }
}
