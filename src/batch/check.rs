//! `vmp check FILE`: validate a platform file and print a one-screen summary.

use std::fmt::Write;

use crate::config::{Drive, Transmission};
use crate::config::{LinearMachine, Machine, Platform, RotaryActuators};
use crate::kinematics::{Kinematics, Legs, AXES};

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
        "  {} DoF ({}), {} {} actuators{}",
        k.dof(),
        free.join(", "),
        k.actuator_count(),
        k.kind().name(),
        if k.guide().is_some() {
            ", centre guide"
        } else {
            ""
        }
    );
    let _ = match k.legs() {
        Legs::Linear(_) => writeln!(
            s,
            "  linear legs (base joint → plate joint), neutral at mid-stroke, home height {:.10} m",
            k.home_height()
        ),
        Legs::Rotary(r) => writeln!(
            s,
            "  crank {} m, rod {} m, home height {:.10} m",
            r.crank_length,
            r.rod_length,
            k.home_height()
        ),
    };
    match &f.machine {
        Machine::Linear(m) => linear_actuators(&mut s, m, &p.drive()),
        Machine::Rotary(m) => rotary_actuators(&mut s, &m.actuators, &p.drive()),
    }
    let c = &f.controller;
    let _ = writeln!(
        s,
        "  controller: {} Hz, Kp {} Ki {} Kd {}; physics {} substeps × {} solver passes (+{} stabilization)",
        c.rate_hz,
        c.kp,
        c.ki,
        c.kd,
        f.simulation.substeps,
        f.simulation.internal_iterations,
        f.simulation.stabilization_passes
    );
    let sensor = &f.sensor;
    let (accel_delay, gyro_delay) =
        crate::sim::sensor::ImuFilter::of(&p.file.sensor, p.dt()).delays();
    if sensor.filter_order == 0 {
        let _ = writeln!(s, "  sensor: unfiltered");
    } else {
        let _ = writeln!(
            s,
            "  sensor: order-{} Butterworth, accelerometer {} Hz (delay {:.2} ms), rate gyro {} Hz (delay {:.2} ms)",
            sensor.filter_order,
            sensor.accel_bandwidth_hz,
            accel_delay * 1e3,
            sensor.gyro_bandwidth_hz,
            gyro_delay * 1e3
        );
    }
    let _ = writeln!(
        s,
        "  payload: plate {} kg, com {:?} m",
        f.plate.mass, f.plate.com
    );
    reach_lines(&mut s, k);
    s
}

/// The reach from home along each free axis, and the Jacobian's condition number there.
fn reach_lines(s: &mut String, k: &Kinematics) {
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
}

/// The stroke, the screw, the actuators' figures and their parts.
fn linear_actuators(s: &mut String, m: &LinearMachine, d: &Drive) {
    let a = &m.actuators;
    let (lo, hi) = d.end_stops;
    let (t0, t1) = d.travel;
    let _ = writeln!(
        s,
        "  stroke {:.4} m: {:.4} … {:.4} m joint to joint (mid {:.4} m), travel {:.4} … {:.4} m",
        hi - lo,
        lo,
        hi,
        0.5 * (lo + hi),
        t0,
        t1
    );
    if let Transmission::Screw { lead, efficiency } = d.transmission {
        let _ = writeln!(
            s,
            "  screw: lead {} mm, efficiency {}; motor {} N·m peak, {} rad/s ({:.0} rpm) no-load, J {} kg·m², b {} N·m·s/rad",
            lead * 1e3,
            efficiency,
            a.torque_peak,
            a.no_load_speed,
            a.no_load_speed * 60.0 / std::f64::consts::TAU,
            d.motor.inertia,
            a.viscous_friction
        );
    }
    let _ = writeln!(
        s,
        "  actuators: {:.0} N peak force, {:.3} m/s no-load speed, reflected mass {:.1} kg, friction {:.1} N·s/m, encoder {} counts/rev = {:.3} µm",
        d.effort_peak,
        d.no_load_speed,
        d.inertia,
        d.damping,
        d.motor.counts_per_rev,
        d.quantum * 1e6
    );
    let _ = writeln!(
        s,
        "  parts: cylinder {} kg, piston {} kg",
        m.cylinder.mass, m.piston.mass
    );
}

/// The motors at the output shaft.
fn rotary_actuators(s: &mut String, a: &RotaryActuators, d: &Drive) {
    let _ = writeln!(
        s,
        "  motors: {} N·m peak, {} rad/s no-load, J_r {} kg·m², b {} N·m·s/rad, {}-bit encoder, travel {:?}°, end stops {:?}°",
        a.torque_peak,
        a.no_load_speed,
        d.inertia,
        a.viscous_friction,
        a.encoder_bits,
        a.travel_deg,
        a.end_stops_deg
    );
}
