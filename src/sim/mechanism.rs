//! The actuators in the rapier world, one kind per platform: cranks with their rods, or linear
//! actuators (a cylinder and a piston each). Each kind builds its bodies and joints, reads its
//! positions at a tick and applies its efforts over the tick.

use nalgebra::{Matrix3, Vector3};
use rapier3d_f64::prelude::*;

use super::{na, place_body, rot_from_na, snapshot_is_finite, v, Controllers, SimError, Snapshot};
use crate::config::{CrankSection, Drive, PartSection};
use crate::kinematics::{LinearLeg, RotaryLegs};
use crate::sim::MAX_ACTUATORS;

/// Start angle of the end-stop window: limits are switched on when a crank comes within this
/// margin of a stop.
const LIMIT_MARGIN: f64 = 0.1; // rad (≈ 5.7°)
/// A crank within this of a stop is "at the end stop".
const AT_STOP: f64 = 0.2_f64 * std::f64::consts::PI / 180.0;
/// Linear actuators: limits are switched on within this of a stop, m.
const LIMIT_MARGIN_LINEAR: f64 = 0.01;
/// A linear actuator within this of a stop is "at the end stop", m.
const AT_STOP_LINEAR: f64 = 0.5e-3;

/// The hard stops of an actuator, with the margin within which it shows as at the stop and
/// the one within which its joint limits are switched on (inactive limit rows cost).
#[derive(Debug, Clone, Copy)]
pub(super) struct Stops {
    pub lo: f64,
    pub hi: f64,
    at_stop: f64,
    margin: f64,
}

impl Stops {
    /// Within `at_stop` of a stop (the end-stop flag).
    pub fn at(&self, pos: f64) -> bool {
        pos <= self.lo + self.at_stop || pos >= self.hi - self.at_stop
    }
    /// Within the limit window of a stop.
    pub fn near(&self, pos: f64) -> bool {
        pos <= self.lo + self.margin || pos >= self.hi - self.margin
    }
}

/// The actuators of a platform.
pub(super) enum Mechanism {
    Cranks(Cranks),
    Struts(Struts),
}

impl Mechanism {
    /// Every actuator's position at home: cranks at α = 0, linear actuators at mid-stroke.
    pub fn home(&self) -> f64 {
        match self {
            Mechanism::Cranks(_) => 0.0,
            Mechanism::Struts(s) => 0.5 * (s.stops.lo + s.stops.hi),
        }
    }

    /// The actuators' hard stops.
    pub fn stops(&self) -> Stops {
        match self {
            Mechanism::Cranks(c) => c.stops,
            Mechanism::Struts(s) => s.stops,
        }
    }

    /// Put the actuators at positions `q` (speeds `qdot`), the plate at `plate` moving at
    /// `motion` (its origin's velocity and its angular velocity, world), each body moving
    /// with them; the end stops' limits switched on where an actuator is near one.
    pub fn place(
        &mut self,
        world: &mut PhysicsWorld,
        (q, qdot): (&[f64], &[f64]),
        plate: PlateFrame<'_>,
        motion: [Vector3<f64>; 2],
    ) {
        match self {
            Mechanism::Cranks(c) => c.place(world, q, qdot),
            Mechanism::Struts(s) => s.place(world, plate, motion),
        }
    }
}

/// The two ends a mechanism is built between: the ground and the plate.
#[derive(Debug, Clone, Copy)]
pub(super) struct Ends {
    pub ground: RigidBodyHandle,
    pub plate: RigidBodyHandle,
}

/// The plate's translation and rotation at this tick (world).
pub(super) type PlateFrame<'a> = (&'a Vector3<f64>, &'a Matrix3<f64>);

struct Crank {
    body: RigidBodyHandle,
    joint: ImpulseJointHandle,
    direction: Vector3<f64>,
    /// Plate anchor p_i (plate frame).
    anchor: Vector3<f64>,
    limits_on: bool,
}

/// Cranks on revolute joints to the ground, each joined to the plate by a rod (a force-based
/// spring joint of the rod's length).
pub(super) struct Cranks {
    cranks: Vec<Crank>,
    crank_length: f64,
    rod_length: f64,
    stops: Stops,
}

impl Cranks {
    pub fn insert(
        world: &mut PhysicsWorld,
        ends: Ends,
        legs: &RotaryLegs,
        body: &CrankSection,
        drive: &Drive,
        rod_stiffness: f64,
    ) -> Cranks {
        let a = legs.crank_length;
        let jr = drive.inertia;
        let mut cranks = Vec::with_capacity(legs.legs.len());
        for leg in &legs.legs {
            let axis = leg.axis();
            // Principal frame: x along the crank, y up, z along the shaft (d × z = n).
            let frame = Matrix3::from_columns(&[leg.direction, Vector3::z(), axis]);
            let crank = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .translation(v(leg.pivot))
                    .can_sleep(false)
                    .additional_mass_properties(crank_mass_properties(
                        body,
                        a,
                        jr,
                        leg.direction,
                        &frame,
                    ))
                    .build(),
            );
            let joint = RevoluteJointBuilder::new(v(axis))
                .local_anchor1(v(leg.pivot))
                .local_anchor2(Vector::ZERO)
                .motor_model(MotorModel::ForceBased)
                .motor_velocity(0.0, drive.damping)
                .build();
            let joint = world.insert_impulse_joint(ends.ground, crank, joint);
            // Rod: crank tip ↔ plate anchor.
            let rod = SpringJointBuilder::new(legs.rod_length, rod_stiffness, 0.0)
                .local_anchor1(v(a * leg.direction))
                .local_anchor2(v(leg.anchor))
                .spring_model(MotorModel::ForceBased)
                .build();
            world.insert_impulse_joint(crank, ends.plate, rod);
            cranks.push(Crank {
                body: crank,
                joint,
                direction: leg.direction,
                anchor: leg.anchor,
                limits_on: false,
            });
        }
        let (lo, hi) = drive.end_stops;
        Cranks {
            cranks,
            crank_length: a,
            rod_length: legs.rod_length,
            stops: Stops {
                lo,
                hi,
                at_stop: AT_STOP,
                margin: LIMIT_MARGIN,
            },
        }
    }

    fn angle(&self, bodies: &RigidBodySet, i: usize) -> f64 {
        let c = &self.cranks[i];
        let r = bodies[c.body].rotation();
        let u = na(r.mul_vec3(v(c.direction)));
        u.z.atan2(u.dot(&c.direction))
    }

    fn tip(&self, bodies: &RigidBodySet, i: usize) -> Vector3<f64> {
        let c = &self.cranks[i];
        let body = &bodies[c.body];
        let r = body.rotation();
        na(body.translation()) + na(r.mul_vec3(v(self.crank_length * c.direction)))
    }

    /// Each crank at angle `q[i]` turning at `qdot[i]` about its shaft.
    fn place(&mut self, world: &mut PhysicsWorld, q: &[f64], qdot: &[f64]) {
        for (i, c) in self.cranks.iter_mut().enumerate() {
            let axis = c.direction.cross(&Vector3::z());
            let Some(pivot) = world.bodies.get(c.body).map(|b| na(b.translation())) else {
                continue;
            };
            let turn = Rotation::from_axis_angle(v(axis), q[i]);
            place_body(
                world,
                c.body,
                (pivot, turn),
                Vector3::zeros(),
                axis * qdot[i],
            );
            c.limits_on = switch_limits(
                world,
                c.joint,
                (c.limits_on, self.stops.near(q[i])),
                JointAxis::AngX,
                &self.stops,
            );
        }
    }

    /// The crank angles into the controllers and `s`, then their torques held on the cranks.
    pub fn tick(
        &mut self,
        world: &mut PhysicsWorld,
        control: &mut Controllers,
        (pt, pr): PlateFrame<'_>,
        s: &mut Snapshot,
    ) -> Result<(), SimError> {
        let n = self.cranks.len();
        let mut want_limits = [false; MAX_ACTUATORS];
        for i in 0..n {
            let theta = self.angle(&world.bodies, i);
            control.update(i, theta, &self.stops, s);
            want_limits[i] = self.stops.near(theta);
            let tip = self.tip(&world.bodies, i);
            let anchor = pt + pr * self.cranks[i].anchor;
            s.rod_error = s
                .rod_error
                .max(((anchor - tip).norm() - self.rod_length).abs());
        }
        if !snapshot_is_finite(s) {
            return Err(SimError::Diverged { time: s.time });
        }
        for (i, c) in self.cranks.iter_mut().enumerate() {
            let axis = c.direction.cross(&Vector3::z());
            if let Some(body) = world.bodies.get_mut(c.body) {
                body.reset_torques(false);
                body.add_torque(v(axis * s.torque[i]), false);
            }
            c.limits_on = switch_limits(
                world,
                c.joint,
                (c.limits_on, want_limits[i]),
                JointAxis::AngX,
                &self.stops,
            );
        }
        Ok(())
    }
}

/// How much heavier than the crank's own inertia about its shaft the ghost inertia at the pivot
/// is (see [`crank_mass_properties`]).
const GHOST_RATIO: f64 = 10.0;

/// A crank's mass properties in rapier, in its principal frame `frame` (x along the crank, y up,
/// z along the shaft): the crank itself (mass, centre of mass at `com_fraction·a` along the
/// crank, inertia plus the reflected rotor inertia `jr` about the shaft), plus a ghost at the
/// pivot that the bearing carries.
///
/// The ghost is a point mass M on the shaft axis at the pivot and an inertia ΔI about the two
/// axes across the shaft, none about it. The pivot is fixed and the crank turns about the shaft
/// only, so neither moves the crank: its inertia about the shaft and its gravity torque
/// (M·g acts on the axis) are exactly those of the crank alone. What they change is how the
/// solver sees the crank. Alone, a crank is light across its shaft (2 kg, 0.003 kg·m²) and
/// heavy about it (0.25 kg·m² of rotor): a rod's pull at the tip mostly tries to translate and
/// tilt the crank, which the revolute joint then takes back, and the Gauss–Seidel passes between
/// rod and joint converge by a few per cent per pass (the old 2 × 2 default left the rods
/// 0.085 mm long on saturating motion and cost 0.07–0.7 % NRMSE). With M = 10·J/a² and
/// ΔI = 10·J (J the inertia about the shaft), the tip's locked directions are ten times heavier
/// than its free one, and the passes converge (rods within 0.001–0.003 mm).
fn crank_mass_properties(
    crank: &CrankSection,
    a: f64,
    jr: f64,
    direction: Vector3<f64>,
    frame: &Matrix3<f64>,
) -> MassProperties {
    let (m, ci) = (crank.mass, crank.inertia);
    let r = crank.com_fraction * a;
    let shaft = ci[2] + jr + m * r * r;
    let ghost_mass = GHOST_RATIO * shaft / (a * a);
    let ghost_inertia = GHOST_RATIO * shaft;
    // Centre of mass of crank + ghost (the first moment m·r is kept), and the parallel-axis
    // terms of both about it (across the shaft and about it).
    let rc = m * r / (m + ghost_mass);
    let shift = m * (r - rc) * (r - rc) + ghost_mass * rc * rc;
    MassProperties::with_principal_inertia_frame(
        v(rc * direction),
        m + ghost_mass,
        Vector::new(
            ci[0] + ghost_inertia,
            ci[1] + shift + ghost_inertia,
            ci[2] + jr + shift,
        ),
        rot_from_na(frame),
    )
}

/// One linear actuator's bodies.
struct Strut {
    cylinder: RigidBodyHandle,
    piston: RigidBodyHandle,
    /// The prismatic joint between them.
    joint: ImpulseJointHandle,
    /// Base joint b_i (world).
    base: Vector3<f64>,
    /// Plate anchor p_i (plate frame).
    anchor: Vector3<f64>,
    /// The piston's own centre of mass, piston frame (gravity acts there).
    piston_com: Vector3<f64>,
    /// The cylinder's rotation at home, and the actuator's axis there (world).
    home_rotation: Rotation,
    home_axis: Vector3<f64>,
    limits_on: bool,
}

/// Linear actuators: a cylinder on a universal-type joint at the base, a piston on a spherical
/// joint at the plate, a prismatic joint between them.
pub(super) struct Struts {
    struts: Vec<Strut>,
    /// The piston's own mass (gravity is applied to it explicitly), kg.
    piston_mass: f64,
    stops: Stops,
}

/// The piston's mass properties with the rotor's equivalent mass `mr` on its axis at −`mid`
/// (see the module doc of `sim`): its centre of mass, its total mass and its transverse
/// inertia.
fn piston_with_rotor(piston: &PartSection, mr: f64, mid: f64) -> (f64, f64, f64) {
    let total = piston.mass + mr;
    let zc = (-piston.mass * piston.com - mr * mid) / total;
    let (dp, dr) = (-piston.com - zc, -mid - zc);
    let transverse = piston.transverse_inertia + piston.mass * dp * dp + mr * dr * dr;
    (zc, total, transverse)
}

/// A dynamic body at `at`, turned by `q`, with its centre of mass at `com` on its z axis.
fn axial_body(
    at: Vector3<f64>,
    q: Rotation,
    com: f64,
    mass: f64,
    (transverse, axial): (f64, f64),
) -> RigidBodyBuilder {
    RigidBodyBuilder::dynamic()
        .translation(v(at))
        .rotation(q.to_scaled_axis())
        .can_sleep(false)
        .additional_mass_properties(MassProperties::with_principal_inertia_frame(
            Vector::new(0.0, 0.0, com),
            mass,
            Vector::new(transverse, transverse, axial),
            Rotation::IDENTITY,
        ))
}

impl Struts {
    pub fn insert(
        world: &mut PhysicsWorld,
        ends: Ends,
        legs: &[LinearLeg],
        (cylinder, piston): (&PartSection, &PartSection),
        drive: &Drive,
        home_height: f64,
    ) -> Struts {
        let (lo, hi) = drive.end_stops;
        let mid = 0.5 * (lo + hi);
        let (zc, total, piston_transverse) = piston_with_rotor(piston, drive.inertia, mid);
        let mut struts = Vec::with_capacity(legs.len());
        for leg in legs {
            let top = Vector3::new(0.0, 0.0, home_height) + leg.anchor;
            let u = (top - leg.base).normalize();
            let q = Rotation::from_rotation_arc(Vector::Z, v(u));
            let cyl = world.insert_body(
                axial_body(
                    leg.base,
                    q,
                    cylinder.com,
                    cylinder.mass,
                    (cylinder.transverse_inertia, cylinder.axial_inertia),
                )
                .build(),
            );
            let pis = world.insert_body(
                axial_body(top, q, zc, total, (piston_transverse, piston.axial_inertia))
                    .gravity_scale(0.0)
                    .build(),
            );
            let joint = insert_strut_joints(world, ends, leg, q, (cyl, pis), drive.damping);
            struts.push(Strut {
                cylinder: cyl,
                piston: pis,
                joint,
                base: leg.base,
                anchor: leg.anchor,
                piston_com: Vector3::new(0.0, 0.0, -piston.com),
                home_rotation: q,
                home_axis: u,
                limits_on: false,
            });
        }
        Struts {
            struts,
            piston_mass: piston.mass,
            stops: Stops {
                lo,
                hi,
                at_stop: AT_STOP_LINEAR,
                margin: LIMIT_MARGIN_LINEAR,
            },
        }
    }

    /// Actuator `i`'s true length (the prismatic's coordinate), its axis (world) and the
    /// largest error of its three joints, m.
    fn state(
        &self,
        bodies: &RigidBodySet,
        i: usize,
        (pt, pr): PlateFrame<'_>,
    ) -> (f64, Vector3<f64>, f64) {
        let st = &self.struts[i];
        let c = &bodies[st.cylinder];
        let p = &bodies[st.piston];
        let u = na(c.rotation().mul_vec3(Vector::Z));
        let xc = na(c.translation());
        let xp = na(p.translation());
        let d = xp - xc;
        let len = d.dot(&u);
        let anchor = pt + pr * st.anchor;
        let err = (xc - st.base)
            .norm()
            .max((xp - anchor).norm())
            .max((d - len * u).norm());
        (len, u, err)
    }

    /// Each actuator between its base joint and the plate anchor of `plate` (which moves at
    /// `motion`: its origin's velocity and its angular velocity), swung there from home without
    /// a twist about its own axis (the base joint locks it), both parts swinging with the
    /// anchor's velocity across the axis and the piston sliding with it along the axis.
    fn place(
        &mut self,
        world: &mut PhysicsWorld,
        (pt, pr): PlateFrame<'_>,
        [velocity, spin]: [Vector3<f64>; 2],
    ) {
        for st in &mut self.struts {
            let arm = pr * st.anchor;
            let top = pt + arm;
            let d = top - st.base;
            let len = d.norm();
            let u = d / len;
            let v_top = velocity + spin.cross(&arm);
            let swing = u.cross(&v_top) / len;
            let turn = Rotation::from_rotation_arc(v(st.home_axis), v(u)) * st.home_rotation;
            place_body(world, st.cylinder, (st.base, turn), Vector3::zeros(), swing);
            place_body(world, st.piston, (top, turn), v_top, swing);
            st.limits_on = switch_limits(
                world,
                st.joint,
                (st.limits_on, self.stops.near(len)),
                JointAxis::LinX,
                &self.stops,
            );
        }
    }

    /// How far each actuator has turned about its own axis since home, rad (see
    /// `Sim::strut_twists`).
    pub fn twists(&self, bodies: &RigidBodySet) -> Vec<f64> {
        self.struts
            .iter()
            .map(|st| {
                let c = &bodies[st.cylinder];
                let d = *c.rotation() * st.home_rotation.inverse();
                let along = Vector3::new(d.x, d.y, d.z).dot(&st.home_axis);
                2.0 * along.atan2(d.w)
            })
            .collect()
    }

    /// The lengths into the controllers and `s`, then their forces held along the actuators
    /// (+F on the piston, −F on the cylinder) and the pistons' own weight.
    pub fn tick(
        &mut self,
        world: &mut PhysicsWorld,
        control: &mut Controllers,
        plate: PlateFrame<'_>,
        gravity: &Vector3<f64>,
        s: &mut Snapshot,
    ) -> Result<(), SimError> {
        let n = self.struts.len();
        let mut want_limits = [false; MAX_ACTUATORS];
        let mut axes = [Vector3::zeros(); MAX_ACTUATORS];
        for i in 0..n {
            let (len, u, err) = self.state(&world.bodies, i, plate);
            axes[i] = u;
            control.update(i, len, &self.stops, s);
            want_limits[i] = self.stops.near(len);
            s.rod_error = s.rod_error.max(err);
        }
        if !snapshot_is_finite(s) {
            return Err(SimError::Diverged { time: s.time });
        }
        let weight = gravity * self.piston_mass;
        for (i, st) in self.struts.iter_mut().enumerate() {
            let force = axes[i] * s.torque[i];
            if let Some(body) = world.bodies.get_mut(st.piston) {
                body.reset_forces(false);
                body.reset_torques(false);
                body.add_force(v(force), false);
                let com = na(body.position().transform_point(v(st.piston_com)));
                body.add_force_at_point(v(weight), v(com), false);
            }
            if let Some(body) = world.bodies.get_mut(st.cylinder) {
                body.reset_forces(false);
                body.add_force(v(-force), false);
            }
            st.limits_on = switch_limits(
                world,
                st.joint,
                (st.limits_on, want_limits[i]),
                JointAxis::LinX,
                &self.stops,
            );
        }
        Ok(())
    }
}

/// A linear actuator's three joints: base (ground ↔ cylinder), slide (cylinder ↔ piston, the
/// one returned), plate (piston ↔ plate). `q` turns z onto the actuator's axis at home.
fn insert_strut_joints(
    world: &mut PhysicsWorld,
    ends: Ends,
    leg: &LinearLeg,
    q: Rotation,
    (cylinder, piston): (RigidBodyHandle, RigidBodyHandle),
    damping: f64,
) -> ImpulseJointHandle {
    // A joint frame with its x axis along a body's z axis.
    let x_to_z = Rotation::from_rotation_arc(Vector::X, Vector::Z);
    // Base joint: a universal-type joint. Its frame's x axis is the actuator's axis at home
    // (ground) and the cylinder's z axis; the three translations and the twist about x are
    // locked, so the actuator swings freely but cannot spin about its own axis (rapier locks
    // the twist component of the relative rotation: a zero-twist joint, equal to a Hooke joint
    // to second order).
    let base_joint =
        GenericJointBuilder::new(JointAxesMask::LOCKED_SPHERICAL_AXES | JointAxesMask::ANG_X)
            // Both joint frames given in full (x along the axis, the same y and z at home): from
            // the axis alone rapier picks each frame's y/z by itself, and the twist lock then
            // turned the cylinders ~0.4 rad at the start.
            .local_frame1(rapier3d_f64::math::Pose::from_parts(
                v(leg.base),
                q * x_to_z,
            ))
            .local_frame2(rapier3d_f64::math::Pose::from_parts(Vector::ZERO, x_to_z))
            .build();
    world.insert_impulse_joint(ends.ground, cylinder, base_joint);
    let slide = PrismaticJointBuilder::new(Vector::Z)
        .local_anchor1(Vector::ZERO)
        .local_anchor2(Vector::ZERO)
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, damping)
        .build();
    let joint = world.insert_impulse_joint(cylinder, piston, slide);
    let plate_joint = SphericalJointBuilder::new()
        .local_anchor1(Vector::ZERO)
        .local_anchor2(v(leg.anchor))
        .build();
    world.insert_impulse_joint(piston, ends.plate, plate_joint);
    joint
}

/// Switch a joint's limits on `axis` on or off, `(on, want)`, when they differ; returns the
/// new state.
fn switch_limits(
    world: &mut PhysicsWorld,
    joint: ImpulseJointHandle,
    (on, want): (bool, bool),
    axis: JointAxis,
    stops: &Stops,
) -> bool {
    if want != on {
        if let Some(j) = world.impulse_joints.get_mut(joint, false) {
            if want {
                j.data.set_limits(axis, [stops.lo, stops.hi]);
            } else {
                j.data.limit_axes.remove(JointAxesMask::from(axis));
            }
        }
    }
    want
}
