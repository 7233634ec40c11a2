//! `vmp check FILE`: validate a platform file and print a one-screen summary.

use std::fmt::Write;

use crate::config::Platform;
use crate::kinematics::AXES;

/// The summary `vmp check` prints.
pub fn summary(p: &Platform) -> String {
    let k = &p.kinematics;
    let f = &p.file;
    let mut s = String::new();
    let _ = writeln!(s, "{}: OK — {}", p.origin, f.platform.name);
    if !f.platform.description.is_empty() {
        let _ = writeln!(s, "  {}", f.platform.description);
    }
    let free: Vec<&str> = AXES
        .iter()
        .zip(k.free_axes())
        .filter(|(_, f)| *f)
        .map(|(a, _)| *a)
        .collect();
    let _ = writeln!(
        s,
        "  {} DoF ({}), {} rotary actuators{}",
        k.dof(),
        free.join(", "),
        k.actuator_count(),
        if k.guide().is_some() {
            ", centre guide"
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "  crank {} m, rod {} m, home height {:.10} m",
        k.crank_length(),
        k.rod_length(),
        k.home_height()
    );
    let a = &f.actuators;
    let _ = writeln!(
        s,
        "  motors: {} N·m peak, {} rad/s no-load, J_r {} kg·m², b {} N·m·s/rad, {}-bit encoder, travel {:?}°, end stops {:?}°",
        a.torque_peak, a.no_load_speed, a.reflected_inertia, a.viscous_friction, a.encoder_bits, a.travel_deg, a.end_stops_deg
    );
    let c = &f.controller;
    let _ = writeln!(
        s,
        "  controller: {} Hz, Kp {} Ki {} Kd {}; physics {} substeps",
        c.rate_hz, c.kp, c.ki, c.kd, f.simulation.substeps
    );
    let _ = writeln!(
        s,
        "  payload: plate {} kg, com {:?} m",
        f.plate.mass, f.plate.com
    );
    let _ = writeln!(
        s,
        "  reach from home, one axis at a time (within the travel):"
    );
    let r = k.reach();
    for (i, axis) in AXES.iter().enumerate() {
        if !k.free_axes()[i] {
            continue;
        }
        if i < 3 {
            let _ = writeln!(s, "    {axis:<6} {:+.4} … {:+.4} m", r[i][0], r[i][1]);
        } else {
            let _ = writeln!(
                s,
                "    {axis:<6} {:+.2} … {:+.2}°",
                r[i][0].to_degrees(),
                r[i][1].to_degrees()
            );
        }
    }
    if let Some(cn) = k.condition_number(&[0.0; 6]) {
        let _ = writeln!(s, "  kinematic Jacobian condition number at home: {cn:.2}");
    }
    s
}
