//! The physics: a rapier world built from a platform, the actuator model, and a fixed-step
//! simulation that produces one [`Snapshot`] per controller tick.
//!
//! The model follows `reference-platforms.md` and DESIGN.md ("A faithful rapier model"):
//!
//! - cranks are dynamic bodies on revolute joints to the ground, their inertia built with
//!   `with_principal_inertia_frame` (the reflected rotor inertia about the shaft axis);
//! - each rod is a force-based spring joint (stiffness ≈ 1e10, no damping) between crank tip and
//!   plate anchor: a massless rod of fixed length;
//! - viscous friction is a force-based velocity motor on each crank joint (target 0, damping b);
//! - the motor torque is held over the tick (zero-order hold) with `reset_torques` + `add_torque`;
//! - the shaft speed for the torque–speed curve is the true angle's displacement over the last
//!   tick, not the body's `angvel()`;
//! - end stops are revolute limits, switched on only near the stop (inactive limit rows cost);
//! - the T1R2's guide: prismatic z → revolute y (pitch) → revolute x (roll) at the plate origin.
//!
//! Timing: at tick k (t = k·Δt) the controller reads the true state, computes τ[k] from the
//! latest target, the snapshot of tick k is taken, and then the physics steps over
//! [t_k, t_k+1) with τ[k].

pub mod actuator;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use rapier3d_f64::prelude::*;

use crate::config::Platform;
use crate::kinematics::{self, Guide, Kinematics, Pose};
use actuator::{Actuator, ActuatorParams};

/// The largest number of actuators a platform may have.
pub const MAX_ACTUATORS: usize = 6;

/// Per-actuator flag bits (the same as `vmp_protocol::actuator_flags`).
pub use vmp_protocol::actuator_flags as flags;

/// Why the simulation cannot go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("expected {expected} targets, got {got}")]
    TargetCount { expected: usize, got: usize },
    #[error("target {index} is not finite ({value})")]
    NotFinite { index: usize, value: f64 },
    #[error("the physics diverged at t = {time} s (a non-finite state): the platform was stopped")]
    Diverged { time: f64 },
}

/// The state of the machine at one controller tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Tick index k (t = k·Δt).
    pub tick: u64,
    /// Simulated time, s.
    pub time: f64,
    /// Number of actuators; the arrays below hold that many values.
    pub n: usize,
    /// True crank angle, rad.
    pub theta: [f64; MAX_ACTUATORS],
    /// Measured (encoder) crank angle, rad.
    pub measured: [f64; MAX_ACTUATORS],
    /// True crank speed over the last tick, rad/s.
    pub speed: [f64; MAX_ACTUATORS],
    /// Torque applied from this tick to the next, N·m.
    pub torque: [f64; MAX_ACTUATORS],
    /// Target in force at this tick, rad.
    pub target: [f64; MAX_ACTUATORS],
    /// Per actuator: [`flags`] bits.
    pub flags: [u8; MAX_ACTUATORS],
    /// Plate pose relative to home: [x, y, z, roll, pitch, yaw].
    pub pose: Pose,
    /// Plate twist: linear velocity of the plate origin and angular velocity, world frame.
    pub twist: [f64; 6],
    /// Specific force at the sensing point (a − g), sensor (plate) frame, m/s².
    pub specific_force: [f64; 3],
    /// Angular velocity, sensor (plate) frame, rad/s.
    pub angular_velocity: [f64; 3],
    /// Largest |rod length − l| over the rods, m.
    pub rod_error: f64,
}

impl Snapshot {
    pub fn theta(&self) -> &[f64] {
        &self.theta[..self.n]
    }
    pub fn measured(&self) -> &[f64] {
        &self.measured[..self.n]
    }
    pub fn speed(&self) -> &[f64] {
        &self.speed[..self.n]
    }
    pub fn torque(&self) -> &[f64] {
        &self.torque[..self.n]
    }
    pub fn target(&self) -> &[f64] {
        &self.target[..self.n]
    }
    pub fn flags(&self) -> &[u8] {
        &self.flags[..self.n]
    }
    /// True if any actuator has the flag bit.
    pub fn any(&self, flag: u8) -> bool {
        self.flags().iter().any(|f| f & flag != 0)
    }

    /// The dialect-facing form.
    pub fn to_plant_state(&self) -> vmp_protocol::PlantState {
        vmp_protocol::PlantState {
            time: self.time,
            measured: self.measured().to_vec(),
            speed: self.speed().to_vec(),
            effort: self.torque().to_vec(),
            flags: self.flags().to_vec(),
            pose: self.pose,
            twist: self.twist,
            specific_force: self.specific_force,
            angular_velocity: self.angular_velocity,
        }
    }
}

struct Crank {
    body: RigidBodyHandle,
    joint: ImpulseJointHandle,
    direction: Vector3<f64>,
    limits_on: bool,
}

/// A platform in rapier, stepped one controller tick at a time.
pub struct Sim {
    world: PhysicsWorld,
    kin: Kinematics,
    plate: RigidBodyHandle,
    plate_com: Vector3<f64>,
    cranks: Vec<Crank>,
    params: ActuatorParams,
    actuators: Vec<Actuator>,
    targets: Vec<f64>,
    drive: Vec<f64>,
    prev_theta: Vec<f64>,
    end_stops: (f64, f64),
    sensor: Vector3<f64>,
    gravity: Vector3<f64>,
    prev_sensor_velocity: Option<Vector3<f64>>,
    tick: u64,
    dt: f64,
}

fn v(x: Vector3<f64>) -> Vector {
    Vector::new(x.x, x.y, x.z)
}
fn na(x: Vector) -> Vector3<f64> {
    Vector3::new(x.x, x.y, x.z)
}
fn rot_na(q: &Rotation) -> Matrix3<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))
        .to_rotation_matrix()
        .into_inner()
}
fn rot_from_na(m: &Matrix3<f64>) -> Rotation {
    let q = UnitQuaternion::from_matrix(m);
    let q = q.quaternion();
    Rotation::from_xyzw(q.i, q.j, q.k, q.w)
}

/// Start angle of the end-stop window: limits are switched on when a crank comes within this
/// margin of a stop.
const LIMIT_MARGIN: f64 = 0.1; // rad (≈ 5.7°)
/// A crank within this of a stop is "at the end stop".
const AT_STOP: f64 = 0.2_f64 * std::f64::consts::PI / 180.0;

impl Sim {
    /// Build the world of a validated platform, at the start of a run: plate at home, at rest,
    /// every crank at α = 0, integrators at zero, targets at home.
    pub fn new(platform: &Platform) -> Sim {
        let f = &platform.file;
        let kin = platform.kinematics.clone();
        let dt = platform.dt();
        let n = kin.actuator_count();
        let mut world = PhysicsWorld::new();
        let g = f.simulation.gravity;
        world.gravity = Vector::new(g[0], g[1], g[2]);
        let ip = &mut world.integration_parameters;
        ip.dt = dt;
        ip.num_solver_iterations = f.simulation.substeps;
        ip.num_internal_pgs_iterations = f.simulation.internal_iterations;

        let ground = world.insert_body(RigidBodyBuilder::fixed().build());
        let h0 = kin.home_height();

        // Plate.
        let pc = Vector3::from(f.plate.com);
        let plate = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(0.0, 0.0, h0))
                .can_sleep(false)
                .additional_mass_properties(MassProperties::with_principal_inertia_frame(
                    v(pc),
                    f.plate.mass,
                    Vector::from_array(f.plate.inertia),
                    Rotation::IDENTITY,
                ))
                .build(),
        );

        // Cranks.
        let a = kin.crank_length();
        let jr = f.actuators.reflected_inertia;
        let ci = f.crank.inertia;
        let (lo, hi) = (
            f.actuators.end_stops_deg[0].to_radians(),
            f.actuators.end_stops_deg[1].to_radians(),
        );
        let mut cranks = Vec::with_capacity(n);
        for leg in kin.legs() {
            let axis = leg.axis();
            // Principal frame: x along the crank, y up, z along the shaft (d × z = n).
            let frame = Matrix3::from_columns(&[leg.direction, Vector3::z(), axis]);
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .translation(v(leg.pivot))
                    .can_sleep(false)
                    .additional_mass_properties(MassProperties::with_principal_inertia_frame(
                        v(f.crank.com_fraction * a * leg.direction),
                        f.crank.mass,
                        Vector::new(ci[0], ci[1], ci[2] + jr),
                        rot_from_na(&frame),
                    ))
                    .build(),
            );
            let joint = RevoluteJointBuilder::new(v(axis))
                .local_anchor1(v(leg.pivot))
                .local_anchor2(Vector::ZERO)
                .motor_model(MotorModel::ForceBased)
                .motor_velocity(0.0, f.actuators.viscous_friction)
                .build();
            let joint = world.insert_impulse_joint(ground, body, joint);
            // Rod: crank tip ↔ plate anchor.
            let rod = SpringJointBuilder::new(kin.rod_length(), f.simulation.rod_stiffness, 0.0)
                .local_anchor1(v(a * leg.direction))
                .local_anchor2(v(leg.anchor))
                .spring_model(MotorModel::ForceBased)
                .build();
            world.insert_impulse_joint(body, plate, rod);
            cranks.push(Crank {
                body,
                joint,
                direction: leg.direction,
                limits_on: false,
            });
        }

        // Centre guide.
        if let (Some(guide), Some(gs)) = (kin.guide(), &f.guide) {
            let origin = Vector::new(0.0, 0.0, h0);
            let mk = |world: &mut PhysicsWorld, mass: f64, inertia: [f64; 3]| {
                world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .translation(origin)
                        .can_sleep(false)
                        .additional_mass_properties(MassProperties::with_principal_inertia_frame(
                            Vector::ZERO,
                            mass,
                            Vector::from_array(inertia),
                            Rotation::IDENTITY,
                        ))
                        .build(),
                )
            };
            // The body the pitch joint hangs from, and where its anchor is in that body.
            let (pitch_parent, pitch_anchor) = match (guide, gs.slider_mass, gs.slider_inertia) {
                (Guide::HeavePitchRoll, Some(m), Some(i)) => {
                    let slider = mk(&mut world, m, i);
                    let prismatic = PrismaticJointBuilder::new(Vector::Z)
                        .local_anchor1(origin)
                        .local_anchor2(Vector::ZERO)
                        .build();
                    world.insert_impulse_joint(ground, slider, prismatic);
                    (slider, Vector::ZERO)
                }
                _ => (ground, origin),
            };
            let gimbal = mk(&mut world, gs.gimbal_mass, gs.gimbal_inertia);
            let pitch = RevoluteJointBuilder::new(Vector::Y)
                .local_anchor1(pitch_anchor)
                .local_anchor2(Vector::ZERO)
                .build();
            world.insert_impulse_joint(pitch_parent, gimbal, pitch);
            let roll = RevoluteJointBuilder::new(Vector::X)
                .local_anchor1(Vector::ZERO)
                .local_anchor2(Vector::ZERO)
                .build();
            world.insert_impulse_joint(gimbal, plate, roll);
        }

        let bits = f.actuators.encoder_bits;
        let params = ActuatorParams {
            torque_peak: f.actuators.torque_peak,
            no_load_speed: f.actuators.no_load_speed,
            kp: f.controller.kp,
            ki: f.controller.ki,
            kd: f.controller.kd,
            dt,
            quantum: std::f64::consts::TAU / (2f64).powi(bits as i32),
        };
        Sim {
            world,
            plate,
            plate_com: pc,
            cranks,
            params,
            actuators: vec![Actuator::new(); n],
            targets: vec![0.0; n],
            drive: vec![1.0; n],
            prev_theta: vec![0.0; n],
            end_stops: (lo, hi),
            sensor: Vector3::from(f.sensor.position),
            gravity: Vector3::from(g),
            prev_sensor_velocity: None,
            tick: 0,
            dt,
            kin,
        }
    }

    pub fn actuator_count(&self) -> usize {
        self.cranks.len()
    }
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The next tick's index.
    pub fn tick_index(&self) -> u64 {
        self.tick
    }
    /// Time of the next tick, s.
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.dt
    }
    pub fn params(&self) -> &ActuatorParams {
        &self.params
    }
    pub fn targets(&self) -> &[f64] {
        &self.targets
    }

    /// Set the targets used from the next tick on. Refuses (and keeps the previous targets) a
    /// wrong count or a non-finite value.
    pub fn set_targets(&mut self, targets: &[f64]) -> Result<(), SimError> {
        if targets.len() != self.targets.len() {
            return Err(SimError::TargetCount {
                expected: self.targets.len(),
                got: targets.len(),
            });
        }
        if let Some((index, &value)) = targets.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(SimError::NotFinite { index, value });
        }
        self.targets.copy_from_slice(targets);
        Ok(())
    }

    /// Set the drive fractions (0 = disabled, 1 = full power); non-finite values count as 0.
    pub fn set_drive(&mut self, drive: &[f64]) {
        for (d, &x) in self.drive.iter_mut().zip(drive) {
            *d = if x.is_finite() {
                x.clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
    }

    fn crank_angle(&self, i: usize) -> f64 {
        let c = &self.cranks[i];
        let body = &self.world.bodies[c.body];
        let r = body.rotation();
        let u = na(r.mul_vec3(v(c.direction)));
        u.z.atan2(u.dot(&c.direction))
    }

    fn crank_tip(&self, i: usize) -> Vector3<f64> {
        let c = &self.cranks[i];
        let body = &self.world.bodies[c.body];
        let r = body.rotation();
        na(body.translation()) + na(r.mul_vec3(v(self.kin.crank_length() * c.direction)))
    }

    /// One controller tick: read the state, compute the torques, take the snapshot, then step
    /// the physics over the tick.
    pub fn tick(&mut self) -> Result<Snapshot, SimError> {
        let n = self.cranks.len();
        let time = self.tick as f64 * self.dt;
        let mut s = Snapshot {
            tick: self.tick,
            time,
            n,
            theta: [0.0; MAX_ACTUATORS],
            measured: [0.0; MAX_ACTUATORS],
            speed: [0.0; MAX_ACTUATORS],
            torque: [0.0; MAX_ACTUATORS],
            target: [0.0; MAX_ACTUATORS],
            flags: [0; MAX_ACTUATORS],
            pose: [0.0; 6],
            twist: [0.0; 6],
            specific_force: [0.0; 3],
            angular_velocity: [0.0; 3],
            rod_error: 0.0,
        };

        // Plate state.
        let plate = &self.world.bodies[self.plate];
        let pr = rot_na(plate.rotation());
        let pt = na(plate.translation());
        let (roll, pitch, yaw) = kinematics::euler(&pr);
        s.pose = [pt.x, pt.y, pt.z - self.kin.home_height(), roll, pitch, yaw];
        let w = na(plate.angvel());
        let vcom = na(plate.linvel());
        let com_world = pt + pr * self.plate_com;
        let v_origin = vcom + w.cross(&(pt - com_world));
        s.twist = [v_origin.x, v_origin.y, v_origin.z, w.x, w.y, w.z];
        let sensor_world = pt + pr * self.sensor;
        let v_sensor = vcom + w.cross(&(sensor_world - com_world));
        let acc = match self.prev_sensor_velocity {
            Some(prev) => (v_sensor - prev) / self.dt,
            None => Vector3::zeros(),
        };
        self.prev_sensor_velocity = Some(v_sensor);
        let f_sensor = pr.transpose() * (acc - self.gravity);
        let w_sensor = pr.transpose() * w;
        s.specific_force = [f_sensor.x, f_sensor.y, f_sensor.z];
        s.angular_velocity = [w_sensor.x, w_sensor.y, w_sensor.z];

        // Cranks and controllers.
        let mut want_limits = [false; MAX_ACTUATORS];
        for i in 0..n {
            let theta = self.crank_angle(i);
            let omega = if self.tick == 0 {
                0.0
            } else {
                (theta - self.prev_theta[i]) / self.dt
            };
            self.prev_theta[i] = theta;
            let out =
                self.actuators[i].tick(&self.params, theta, omega, self.targets[i], self.drive[i]);
            s.theta[i] = theta;
            s.measured[i] = out.measured;
            s.speed[i] = omega;
            s.torque[i] = out.torque;
            s.target[i] = self.targets[i];
            let mut fl = 0;
            if out.saturated {
                fl |= flags::TORQUE_SATURATED;
            }
            if out.speed_limited {
                fl |= flags::SPEED_LIMITED;
            }
            if theta <= self.end_stops.0 + AT_STOP || theta >= self.end_stops.1 - AT_STOP {
                fl |= flags::AT_END_STOP;
            }
            s.flags[i] = fl;
            want_limits[i] = theta <= self.end_stops.0 + LIMIT_MARGIN
                || theta >= self.end_stops.1 - LIMIT_MARGIN;
            let tip = self.crank_tip(i);
            let anchor = pt + pr * self.kin.legs()[i].anchor;
            s.rod_error = s
                .rod_error
                .max(((anchor - tip).norm() - self.kin.rod_length()).abs());
        }

        if !snapshot_is_finite(&s) {
            return Err(SimError::Diverged { time });
        }

        // Apply the torques and step.
        for i in 0..n {
            let c = &self.cranks[i];
            let axis = c.direction.cross(&Vector3::z());
            if let Some(body) = self.world.bodies.get_mut(c.body) {
                body.reset_torques(false);
                body.add_torque(v(axis * s.torque[i]), false);
            }
            if want_limits[i] != self.cranks[i].limits_on {
                let (lo, hi) = self.end_stops;
                if let Some(j) = self
                    .world
                    .impulse_joints
                    .get_mut(self.cranks[i].joint, false)
                {
                    if want_limits[i] {
                        j.data.set_limits(JointAxis::AngX, [lo, hi]);
                    } else {
                        j.data.limit_axes.remove(JointAxesMask::ANG_X);
                    }
                }
                self.cranks[i].limits_on = want_limits[i];
            }
        }
        self.world.step();
        self.tick += 1;
        Ok(s)
    }
}

fn snapshot_is_finite(s: &Snapshot) -> bool {
    s.theta().iter().all(|x| x.is_finite())
        && s.torque().iter().all(|x| x.is_finite())
        && s.pose.iter().all(|x| x.is_finite())
        && s.twist.iter().all(|x| x.is_finite())
        && s.specific_force.iter().all(|x| x.is_finite())
        && s.rod_error.is_finite()
}
