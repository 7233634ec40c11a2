//! The physics: a rapier world built from a platform, the actuator model, and a fixed-step
//! simulation that produces one [`Snapshot`] per controller tick.
//!
//! The model follows `docs/reference-platforms.md`; why it is built this way is in
//! `docs/architecture.md` ("The physics model and why"):
//!
//! - cranks are dynamic bodies on revolute joints to the ground, their inertia built with
//!   `with_principal_inertia_frame` (the reflected rotor inertia about the shaft axis);
//! - each rod is a force-based spring joint (stiffness ≈ 1e10, no damping) between crank tip and
//!   plate anchor: a massless rod of fixed length;
//! - viscous friction is a force-based velocity motor on each crank joint (target 0, damping b);
//! - the motor torque is held over the tick (zero-order hold) with `reset_torques` + `add_torque`;
//! - the shaft speed for the torque–speed curve is the speed at the tick instant from the true
//!   angles of the last three ticks (a second-order backward difference), not the body's
//!   `angvel()`;
//! - each crank carries a "ghost" at its pivot (a point mass on the shaft axis and an inertia
//!   across the shaft) that changes neither its motion nor its gravity torque but lets the
//!   solver's rod and joint passes converge (see `mechanism`);
//! - end stops are revolute limits, switched on only near the stop (inactive limit rows cost);
//! - the T1R2's guide: prismatic z → revolute y (pitch) → revolute x (roll) at the plate origin.
//!
//! A linear actuator (6-UPS) is two bodies: a cylinder (motor, housing, screw) on a universal
//! joint at its base joint, and a piston (thrust tube, nut, rod end) on a spherical joint at
//! the plate anchor, joined by a prismatic joint along the actuator's axis. Both bodies have
//! their frame origin at their joint and their z axis along the actuator, so the prismatic's
//! coordinate is the joint-to-joint length. The motor force acts along the axis, +F on the
//! piston and −F on the cylinder, through their centres of mass; viscous friction is a
//! force-based velocity motor on the prismatic; the end stops are prismatic limits switched on
//! near the stop. The base joint is universal-type (the spin about the actuator's own axis is
//! locked, as a real actuator's U-joint does): with two spherical joints that spin is free, and
//! the solver's joint corrections were measured to drive it at ~0.4 rad/s at rest. Both parts
//! also have an axial inertia, from the config.
//!
//! The rotor's inertia reflected through the screw, m_r = J·(2π/lead)², belongs to the
//! actuator's length coordinate alone. It is modelled as a point mass on the piston, on the
//! axis at the mid-stroke length from the plate joint — i.e. at the base joint when the
//! actuator is at mid-stroke, where the leg's swinging does not move it — and gravity does not
//! act on it (the piston's gravity is applied explicitly at the piston's own centre of mass).
//! What remains wrong is the transverse inertia m_r·(l − l_mid)² about the base joint, zero at
//! mid-stroke and small beside the plate's (see `config/moog-6dof2000e.toml`).
//!
//! Timing: at tick k (t = k·Δt) the controller reads the true state, computes τ\[k\] from the
//! latest target, the snapshot of tick k is taken, and then the physics steps over
//! [t_k, t_k+1) with τ\[k\].

pub(crate) mod actuator;
mod mechanism;
pub mod sensor;
mod start;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use rapier3d_f64::prelude::*;

use crate::config::{BodySection, GuideSection, Machine, Platform, SimulationSection};
use crate::kinematics::{self, Guide, Kinematics, Legs, Pose};
use actuator::{Actuator, ActuatorParams};
use mechanism::{Cranks, Ends, Mechanism, Stops, Struts};
use sensor::ImuFilter;

pub use start::{State, StateError};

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
    /// True crank angle, rad (linear actuators: true joint-to-joint length, m; likewise the
    /// measured position, speed in m/s, target in m, and effort in N below).
    pub theta: [f64; MAX_ACTUATORS],
    /// Measured (encoder) crank angle, rad.
    pub measured: [f64; MAX_ACTUATORS],
    /// True crank speed at the tick instant, rad/s (second-order backward difference of the
    /// true angle over the last two ticks; see `Controllers::update`).
    pub speed: [f64; MAX_ACTUATORS],
    /// Torque applied from this tick to the next, N·m.
    pub torque: [f64; MAX_ACTUATORS],
    /// Target in force at this tick, rad.
    pub target: [f64; MAX_ACTUATORS],
    /// Per actuator: [`flags`] bits.
    pub flags: [u8; MAX_ACTUATORS],
    /// Plate pose relative to home: [x, y, z, roll, pitch, yaw].
    pub pose: Pose,
    /// Plate twist: linear velocity of the plate origin and angular velocity, world frame, at
    /// the tick: second-order backward differences of the pose of the last two ticks (first
    /// order at tick 1, 0 at tick 0). Not the body velocities rapier reports after a step:
    /// those carry the solver's position corrections, a bias at rest (+1.6 mm/s of heave on the
    /// T3R3, 0.86 mrad/s of pitch rate on the seat mover) that the pose does not move by.
    pub twist: [f64; 6],
    /// The accelerometer's reading: specific force at the sensing point (a − g), sensor
    /// (plate) frame, m/s², through the `[sensor]` filter.
    pub specific_force: [f64; 3],
    /// The rate gyro's reading: angular velocity, sensor (plate) frame, rad/s (the twist's, in
    /// plate axes), through the `[sensor]` filter.
    pub angular_velocity: [f64; 3],
    /// The specific force before the filter (differentiated from the simulated velocity).
    pub specific_force_raw: [f64; 3],
    /// The angular velocity before the filter.
    pub angular_velocity_raw: [f64; 3],
    /// Largest |rod length − l| over the rods, m. For linear actuators: the largest
    /// separation of any actuator's three joints (base, prismatic, plate), m.
    pub rod_error: f64,
}

impl Snapshot {
    /// Tick `tick` at `time` (s) of `n` actuators, every value 0: what a tick fills in.
    pub fn blank(tick: u64, n: usize, time: f64) -> Snapshot {
        Snapshot {
            tick,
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
            specific_force_raw: [0.0; 3],
            angular_velocity_raw: [0.0; 3],
            rod_error: 0.0,
        }
    }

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

/// A platform in rapier, stepped one controller tick at a time.
pub struct Sim {
    world: PhysicsWorld,
    kin: Kinematics,
    plate: Plate,
    mechanism: Mechanism,
    /// The centre guide's bodies, on a guided platform.
    guide: Option<GuideBodies>,
    control: Controllers,
    tick: u64,
    dt: f64,
}

/// The bodies of the centre guide between the ground and the plate.
#[derive(Debug, Clone, Copy)]
struct GuideBodies {
    /// The heave slider (heave-pitch-roll only).
    slider: Option<RigidBodyHandle>,
    /// The gimbal between the pitch and the roll joints.
    gimbal: RigidBodyHandle,
}

/// Put `body` at `at`, turned by `rotation`, its frame origin moving at `velocity` and the
/// body turning at `spin` (world): rapier's linear velocity is that of the centre of mass.
fn place_body(
    world: &mut PhysicsWorld,
    body: RigidBodyHandle,
    (at, rotation): (Vector3<f64>, Rotation),
    velocity: Vector3<f64>,
    spin: Vector3<f64>,
) {
    if let Some(b) = world.bodies.get_mut(body) {
        // A body's mass properties are put together at its first step: before that its
        // centre of mass is at its origin.
        b.recompute_mass_properties_from_colliders(&world.colliders);
        b.set_position(rapier3d_f64::math::Pose::from_parts(v(at), rotation), false);
        let com = na(b.center_of_mass());
        b.set_linvel(v(velocity + spin.cross(&(com - at))), false);
        b.set_angvel(v(spin), false);
    }
}

fn v(x: Vector3<f64>) -> Vector {
    Vector::new(x.x, x.y, x.z)
}
fn na(x: Vector) -> Vector3<f64> {
    Vector3::new(x.x, x.y, x.z)
}
fn quat_na(q: &Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))
}
fn rot_na(q: &Rotation) -> Matrix3<f64> {
    quat_na(q).to_rotation_matrix().into_inner()
}
fn rot_from_na(m: &Matrix3<f64>) -> Rotation {
    let q = UnitQuaternion::from_matrix(m);
    let q = q.quaternion();
    Rotation::from_xyzw(q.i, q.j, q.k, q.w)
}

/// An empty world stepping `dt` with the settings of `[simulation]`.
fn new_world(s: &SimulationSection, dt: f64) -> PhysicsWorld {
    let mut world = PhysicsWorld::new();
    let g = s.gravity;
    world.gravity = Vector::new(g[0], g[1], g[2]);
    let ip = &mut world.integration_parameters;
    ip.dt = dt;
    ip.num_solver_iterations = s.substeps;
    ip.num_internal_pgs_iterations = s.internal_iterations;
    ip.num_internal_stabilization_iterations = s.stabilization_passes;
    world
}

/// A dynamic body at `at` with its centre of mass at `com` and principal moments `inertia`
/// along the world axes.
fn body_at(at: Vector, com: Vector, mass: f64, inertia: [f64; 3]) -> RigidBody {
    RigidBodyBuilder::dynamic()
        .translation(at)
        .can_sleep(false)
        .additional_mass_properties(MassProperties::with_principal_inertia_frame(
            com,
            mass,
            Vector::from_array(inertia),
            Rotation::IDENTITY,
        ))
        .build()
}

/// The centre guide between the ground and the plate, all its joints at the plate origin (at
/// `h0`): a slider on a prismatic z joint (heave-pitch-roll only), a revolute y (pitch) to the
/// gimbal, a revolute x (roll) to the plate.
fn insert_guide(
    world: &mut PhysicsWorld,
    ends: Ends,
    guide: Guide,
    gs: &GuideSection,
    h0: f64,
) -> GuideBodies {
    let origin = Vector::new(0.0, 0.0, h0);
    // The body the pitch joint hangs from, and where its anchor is in that body.
    let mut slider_body = None;
    let (pitch_parent, pitch_anchor) = match (guide, gs.slider_mass, gs.slider_inertia) {
        (Guide::HeavePitchRoll, Some(m), Some(i)) => {
            let slider = world.insert_body(body_at(origin, Vector::ZERO, m, i));
            let prismatic = PrismaticJointBuilder::new(Vector::Z)
                .local_anchor1(origin)
                .local_anchor2(Vector::ZERO)
                .build();
            world.insert_impulse_joint(ends.ground, slider, prismatic);
            slider_body = Some(slider);
            (slider, Vector::ZERO)
        }
        _ => (ends.ground, origin),
    };
    let gimbal = world.insert_body(body_at(
        origin,
        Vector::ZERO,
        gs.gimbal_mass,
        gs.gimbal_inertia,
    ));
    let pitch = RevoluteJointBuilder::new(Vector::Y)
        .local_anchor1(pitch_anchor)
        .local_anchor2(Vector::ZERO)
        .build();
    world.insert_impulse_joint(pitch_parent, gimbal, pitch);
    let roll = RevoluteJointBuilder::new(Vector::X)
        .local_anchor1(Vector::ZERO)
        .local_anchor2(Vector::ZERO)
        .build();
    world.insert_impulse_joint(gimbal, ends.plate, roll);
    GuideBodies {
        slider: slider_body,
        gimbal,
    }
}

/// The plate body and what is measured on it: pose, twist, and at the sensing point the
/// specific force (by differences of its velocity) and the angular velocity, raw and through
/// the virtual IMU's filter.
struct Plate {
    body: RigidBodyHandle,
    /// Centre of mass, plate frame.
    com: Vector3<f64>,
    /// The sensing point, plate frame.
    sensor: Vector3<f64>,
    gravity: Vector3<f64>,
    prev_sensor_velocity: Option<Vector3<f64>>,
    /// The plate origin and rotation one and two ticks back (for the twist).
    history: Twist,
    imu: ImuFilter,
}

/// The twist at the tick from the plate's pose at the last three ticks: v = (3p[k] − 4p[k−1] +
/// p[k−2]) / 2Δt, and likewise ω from the rotation vectors δ[k] = log(R[k]·R[k−1]ᵀ) (world
/// axes): ω = (3δ[k] − δ[k−1]) / 2Δt. Exact for a constant acceleration; first order with only
/// two poses, 0 with one.
#[derive(Default)]
struct Twist {
    prev: Option<(Vector3<f64>, UnitQuaternion<f64>)>,
    prev2: Option<(Vector3<f64>, UnitQuaternion<f64>)>,
}

impl Twist {
    /// The twist at pose (`p`, `q`), which becomes the latest of the history.
    fn step(&mut self, p: Vector3<f64>, q: UnitQuaternion<f64>, dt: f64) -> [Vector3<f64>; 2] {
        let delta = |(p1, q1): (Vector3<f64>, UnitQuaternion<f64>),
                     (p0, q0): (Vector3<f64>, UnitQuaternion<f64>)| {
            (p1 - p0, (q1 * q0.inverse()).scaled_axis())
        };
        let out = match (self.prev, self.prev2) {
            (Some(a), Some(b)) => {
                let (dp1, dr1) = delta((p, q), a);
                let (dp0, dr0) = delta(a, b);
                [
                    (3.0 * dp1 - dp0) / (2.0 * dt),
                    (3.0 * dr1 - dr0) / (2.0 * dt),
                ]
            }
            (Some(a), None) => {
                let (dp, dr) = delta((p, q), a);
                [dp / dt, dr / dt]
            }
            _ => [Vector3::zeros(); 2],
        };
        self.prev2 = self.prev;
        self.prev = Some((p, q));
        out
    }
}

impl Plate {
    /// The plate with its payload, at home (`h0` above the base), at rest.
    fn insert(
        world: &mut PhysicsWorld,
        p: &BodySection,
        (sensor, imu): ([f64; 3], ImuFilter),
        h0: f64,
    ) -> Plate {
        let com = Vector3::from(p.com);
        let body = world.insert_body(body_at(
            Vector::new(0.0, 0.0, h0),
            v(com),
            p.mass,
            p.inertia,
        ));
        Plate {
            body,
            com,
            sensor: Vector3::from(sensor),
            gravity: na(world.gravity),
            prev_sensor_velocity: None,
            history: Twist::default(),
            imu,
        }
    }

    /// The plate's pose (relative to home at `h0`), twist, specific force and angular velocity
    /// into `s`; returns the plate's translation and rotation.
    fn read(
        &mut self,
        bodies: &RigidBodySet,
        h0: f64,
        dt: f64,
        s: &mut Snapshot,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let plate = &bodies[self.body];
        let pr = rot_na(plate.rotation());
        let pt = na(plate.translation());
        let (roll, pitch, yaw) = kinematics::euler(&pr);
        s.pose = [pt.x, pt.y, pt.z - h0, roll, pitch, yaw];
        let [v_origin, w] = self.history.step(pt, quat_na(plate.rotation()), dt);
        s.twist = [v_origin.x, v_origin.y, v_origin.z, w.x, w.y, w.z];
        let body_w = na(plate.angvel());
        let vcom = na(plate.linvel());
        let com_world = pt + pr * self.com;
        let sensor_world = pt + pr * self.sensor;
        let v_sensor = vcom + body_w.cross(&(sensor_world - com_world));
        let acc = match self.prev_sensor_velocity {
            Some(prev) => (v_sensor - prev) / dt,
            None => Vector3::zeros(),
        };
        self.prev_sensor_velocity = Some(v_sensor);
        let f_sensor = pr.transpose() * (acc - self.gravity);
        let w_sensor = pr.transpose() * w;
        s.specific_force_raw = [f_sensor.x, f_sensor.y, f_sensor.z];
        s.angular_velocity_raw = [w_sensor.x, w_sensor.y, w_sensor.z];
        (s.specific_force, s.angular_velocity) =
            self.imu.step(s.specific_force_raw, s.angular_velocity_raw);
        (pt, pr)
    }
}

/// The actuators' controllers: their state, targets and drive fractions, and the positions of
/// the last two ticks (for the speed at the tick).
struct Controllers {
    params: ActuatorParams,
    actuators: Vec<Actuator>,
    targets: Vec<f64>,
    drive: Vec<f64>,
    prev: Vec<f64>,
    prev2: Vec<f64>,
    dt: f64,
}

impl Controllers {
    /// `n` controllers at rest at `home`, integrators at zero, targets at home, full drive.
    fn new(params: ActuatorParams, n: usize, home: f64, dt: f64) -> Controllers {
        Controllers {
            params,
            actuators: vec![Actuator::new(); n],
            targets: vec![home; n],
            drive: vec![1.0; n],
            prev: vec![home; n],
            prev2: vec![home; n],
            dt,
        }
    }

    /// One controller tick of actuator `i` at true position `pos`: the speed at the tick, the
    /// actuator model, and the snapshot's per-actuator fields and flags.
    ///
    /// The speed is the second-order backward difference (3θ[k] − 4θ[k−1] + θ[k−2]) / 2Δt of
    /// the true position (0 at tick 0, the first difference at tick 1), exact for a constant
    /// acceleration over the last two ticks: the speed at the tick instant, as the torque–speed
    /// curve wants it. The displacement over the last tick alone, (θ[k] − θ[k−1]) / Δt, is the
    /// mean speed over that tick and lags by Δt/2 (0.5 ms); a body's velocity after a step
    /// carries the solver's position corrections.
    fn update(&mut self, i: usize, pos: f64, stops: &Stops, s: &mut Snapshot) {
        let speed = match s.tick {
            0 => 0.0,
            1 => (pos - self.prev[i]) / self.dt,
            _ => (3.0 * pos - 4.0 * self.prev[i] + self.prev2[i]) / (2.0 * self.dt),
        };
        self.prev2[i] = self.prev[i];
        self.prev[i] = pos;
        let out = self.actuators[i].tick(&self.params, pos, speed, self.targets[i], self.drive[i]);
        s.theta[i] = pos;
        s.measured[i] = out.measured;
        s.speed[i] = speed;
        s.torque[i] = out.torque;
        s.target[i] = self.targets[i];
        let mut fl = 0;
        if out.saturated {
            fl |= flags::TORQUE_SATURATED;
        }
        if out.speed_limited {
            fl |= flags::SPEED_LIMITED;
        }
        if stops.at(pos) {
            fl |= flags::AT_END_STOP;
        }
        s.flags[i] = fl;
    }
}

/// The actuators' controller parameters of a platform (in the actuator's unit), as
/// [`Sim::new`] builds its controllers with.
pub fn controller_params(platform: &Platform) -> ActuatorParams {
    let f = &platform.file;
    let drive = platform.drive();
    ActuatorParams {
        anti_windup: f.controller.anti_windup,
        derivative_filter_s: f.controller.derivative_filter_s,
        ..ActuatorParams::new(
            &drive,
            f.controller.kp,
            f.controller.ki,
            f.controller.kd,
            platform.dt(),
        )
    }
}

impl Sim {
    /// Build the world of a validated platform, at the start of a run: plate at home, at rest,
    /// every crank at α = 0 (linear actuator at mid-stroke), integrators at zero, targets at
    /// home.
    pub fn new(platform: &Platform) -> Sim {
        let f = &platform.file;
        let kin = platform.kinematics.clone();
        let dt = platform.dt();
        let drive = platform.drive();
        let h0 = kin.home_height();
        let mut world = new_world(&f.simulation, dt);
        let ground = world.insert_body(RigidBodyBuilder::fixed().build());
        let plate = Plate::insert(
            &mut world,
            &f.plate,
            (f.sensor.position, ImuFilter::of(&f.sensor, dt)),
            h0,
        );
        let ends = Ends {
            ground,
            plate: plate.body,
        };
        let mechanism = match (kin.legs(), &f.machine) {
            (Legs::Rotary(legs), Machine::Rotary(m)) => Mechanism::Cranks(Cranks::insert(
                &mut world,
                ends,
                legs,
                &m.crank,
                &drive,
                f.simulation.rod_stiffness,
            )),
            (Legs::Linear(legs), Machine::Linear(m)) => Mechanism::Struts(Struts::insert(
                &mut world,
                ends,
                legs,
                (&m.cylinder, &m.piston),
                &drive,
                h0,
            )),
            // `config` builds a platform's kinematics from its file's machine: one kind.
            _ => unreachable!("a platform's legs and its [actuators] are of one kind"),
        };
        let guide = match (kin.guide(), &f.guide) {
            (Some(guide), Some(gs)) => Some(insert_guide(&mut world, ends, guide, gs, h0)),
            _ => None,
        };
        let params = controller_params(platform);
        let control = Controllers::new(params, kin.actuator_count(), mechanism.home(), dt);
        Sim {
            world,
            kin,
            plate,
            mechanism,
            guide,
            control,
            tick: 0,
            dt,
        }
    }

    pub fn actuator_count(&self) -> usize {
        self.control.targets.len()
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
        &self.control.params
    }
    pub fn targets(&self) -> &[f64] {
        &self.control.targets
    }

    /// Set the targets used from the next tick on. Refuses (and keeps the previous targets) a
    /// wrong count or a non-finite value.
    pub fn set_targets(&mut self, targets: &[f64]) -> Result<(), SimError> {
        let current = &mut self.control.targets;
        if targets.len() != current.len() {
            return Err(SimError::TargetCount {
                expected: current.len(),
                got: targets.len(),
            });
        }
        if let Some((index, &value)) = targets.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(SimError::NotFinite { index, value });
        }
        current.copy_from_slice(targets);
        Ok(())
    }

    /// Set the drive fractions (0 = disabled, 1 = full power); non-finite values count as 0.
    pub fn set_drive(&mut self, drive: &[f64]) {
        for (d, &x) in self.control.drive.iter_mut().zip(drive) {
            *d = if x.is_finite() {
                x.clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
    }

    /// How far each linear actuator has turned about its own axis since home, rad: the twist
    /// of its cylinder's rotation from home about the home axis (swing-twist decomposition).
    /// The base joint holds it at 0; the actuator swings, but does not spin. (None on a crank
    /// platform.)
    pub fn strut_twists(&self) -> Vec<f64> {
        match &self.mechanism {
            Mechanism::Struts(s) => s.twists(&self.world.bodies),
            Mechanism::Cranks(_) => Vec::new(),
        }
    }

    /// One controller tick: read the state, compute the torques, take the snapshot, then step
    /// the physics over the tick.
    pub fn tick(&mut self) -> Result<Snapshot, SimError> {
        let time = self.tick as f64 * self.dt;
        let mut s = Snapshot::blank(self.tick, self.actuator_count(), time);
        let (pt, pr) = self
            .plate
            .read(&self.world.bodies, self.kin.home_height(), self.dt, &mut s);
        match &mut self.mechanism {
            Mechanism::Cranks(c) => {
                c.tick(&mut self.world, &mut self.control, (&pt, &pr), &mut s)?
            }
            Mechanism::Struts(st) => st.tick(
                &mut self.world,
                &mut self.control,
                (&pt, &pr),
                &self.plate.gravity,
                &mut s,
            )?,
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
