//! Starting the simulation from a given state, in the middle of a run ([`Sim::from_state`]):
//! what a recording shows at a row, turned into a world whose bodies, joints and controllers
//! are consistent with it.
//!
//! - The actuators' positions are the state. The plate is at the recorded pose, checked
//!   against the one the forward kinematics solves from the positions (to
//!   [`POSE_TOLERANCE`]): the rods' stretch against it, micrometres at their 1e10 N/m, is the
//!   load they carry. Without a recorded pose it is at the solved one, every rod at its rest
//!   length and unloaded for the first tick (the plate sags by that stretch over the first
//!   ticks).
//! - The velocities follow from the actuators' speeds: the plate's twist is the derivative of
//!   the forward kinematics along the speeds (central differences over ±10 µs of motion), each
//!   crank turns at its speed, each linear actuator swings with its plate anchor.
//! - The controller: its targets, its integrators (given, or 0), the encoder reading of the
//!   tick before and the positions of the two ticks before (given, or extrapolated back at the
//!   speed), so that its first tick's speed and derivative term are those of a run that went
//!   through them.
//!
//! - The virtual IMU: given its readings before the filter at the ticks before (a `vmp run`
//!   output's `accel_raw_*`, `gyro_raw_*`), its filter is run over them, as the run through
//!   them left it, and the sensor's velocity a tick before is the one that gives the start
//!   tick's recorded specific force. Without them the filter starts from rest, settled on the
//!   first tick's reading, which is gravity's alone.
//!
//! Not carried over, and why the first ticks of a resumed run are not bit-identical to the run
//! it resumes: rapier's internal state (the joints' warm-start impulses, the solver's position
//! corrections in the bodies' velocities), which no recording shows.

use nalgebra::{UnitQuaternion, Vector3};

use super::actuator::Actuator;
use super::{place_body, rot_from_na, Sim};
use crate::config::Platform;
use crate::kinematics::{self, FkError, Pose};

/// The recorded pose and the one the actuators' positions give may differ by this much (m or
/// rad per axis) and still be one state: an encoder's rounding, a rod's stretch.
pub const POSE_TOLERANCE: f64 = 5e-3;

/// The time over which the velocities are taken from the forward kinematics, s.
const FK_STEP_S: f64 = 1e-5;

/// The pose axes, in [`Pose`] order.
const AXES: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

/// The state of the machine at a tick, as a run that went through it would have it.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// The tick the run goes on from (t = tick·Δt): its first snapshot is of this tick.
    pub tick: u64,
    /// Each actuator's true position (rad or m).
    pub position: Vec<f64>,
    /// Each actuator's speed at the tick (rad/s or m/s).
    pub speed: Vec<f64>,
    /// The positions one and two ticks before, when known (else extrapolated at the speed).
    pub previous: Option<[Vec<f64>; 2]>,
    /// The encoder's readings one tick before, when known (else of the extrapolated position).
    pub previous_measured: Option<Vec<f64>>,
    /// The plate's pose as recorded (the forward kinematics' first guess, and a check).
    pub pose: Option<Pose>,
    /// The plate's recorded poses one tick before and one tick after, when known: its
    /// velocity is their central difference (else the forward kinematics' along the speeds).
    pub pose_around: Option<[Pose; 2]>,
    /// The controller's integrators before this tick's update (`None`: 0).
    pub integral: Option<Vec<f64>>,
    /// The IMU's readings before its filter (specific force, then angular velocity, sensor
    /// frame) at the ticks before this one and at it, one tick apart, oldest first: the filter
    /// is run over the ones before, and the first tick's specific force is the last one.
    /// `None`: the filter starts from rest and the first tick reads gravity alone.
    pub imu_raw: Option<Vec<[f64; 6]>>,
    /// The targets in force.
    pub targets: Vec<f64>,
}

/// Why a state is not one the machine can be in.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StateError {
    #[error("{what}: {got} values for {expected} actuators")]
    Count {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{what} of actuator {actuator} is not finite ({value})")]
    NotFinite {
        what: &'static str,
        actuator: usize,
        value: f64,
    },
    #[error("the recorded pose's `{axis}` is not finite ({value})")]
    PoseNotFinite { axis: &'static str, value: f64 },
    #[error("an IMU reading before the filter is not finite ({value})")]
    ImuNotFinite { value: f64 },
    #[error(
        "actuator {actuator}: position {value} is outside its travel {lo} … {hi} (the end stops)"
    )]
    OutOfTravel {
        actuator: usize,
        value: f64,
        lo: f64,
        hi: f64,
    },
    #[error("no plate pose has these actuator positions")]
    NoPose(#[source] FkError),
    #[error("the recorded pose's `{axis}` = {recorded} is {distance:.3e} from the {solved} the actuators' positions give (more than {POSE_TOLERANCE}): not one state")]
    PoseMismatch {
        axis: &'static str,
        recorded: f64,
        solved: f64,
        distance: f64,
    },
}

impl State {
    /// Every value present is finite and of `n` actuators.
    fn check(&self, n: usize) -> Result<(), StateError> {
        let mut lists: Vec<(&'static str, &[f64])> = vec![
            ("position", &self.position),
            ("speed", &self.speed),
            ("target", &self.targets),
        ];
        if let Some([a, b]) = &self.previous {
            lists.push(("the position a tick before", a));
            lists.push(("the position two ticks before", b));
        }
        if let Some(m) = &self.previous_measured {
            lists.push(("the encoder reading a tick before", m));
        }
        if let Some(i) = &self.integral {
            lists.push(("the integrator", i));
        }
        for (what, xs) in lists {
            if xs.len() != n {
                return Err(StateError::Count {
                    what,
                    expected: n,
                    got: xs.len(),
                });
            }
            if let Some((i, &value)) = xs.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(StateError::NotFinite {
                    what,
                    actuator: i + 1,
                    value,
                });
            }
        }
        let imu = self.imu_raw.iter().flatten();
        if let Some(value) = imu.flatten().find(|x| !x.is_finite()) {
            return Err(StateError::ImuNotFinite { value: *value });
        }
        let poses = self.pose.iter().chain(self.pose_around.iter().flatten());
        for p in poses {
            if let Some((k, &value)) = p.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(StateError::PoseNotFinite {
                    axis: AXES[k],
                    value,
                });
            }
        }
        Ok(())
    }

    /// The positions `back` ticks of `dt` before (1 or 2): given, or at the speed.
    fn back(&self, ticks: usize, dt: f64) -> Vec<f64> {
        match &self.previous {
            Some(p) => p[ticks - 1].clone(),
            None => self
                .position
                .iter()
                .zip(&self.speed)
                .map(|(q, w)| q - ticks as f64 * dt * w)
                .collect(),
        }
    }
}

impl Sim {
    /// The simulation of `platform` at `state` (module documentation): the next tick is
    /// `state.tick`. Refuses a state with a value that is not finite, an actuator outside its
    /// end stops, positions no pose has, or a recorded pose the positions do not give.
    pub fn from_state(platform: &Platform, state: &State) -> Result<Sim, StateError> {
        let mut sim = Sim::new(platform);
        let n = sim.actuator_count();
        state.check(n)?;
        let stops = sim.mechanism.stops();
        for (i, &q) in state.position.iter().enumerate() {
            if q < stops.lo || q > stops.hi {
                return Err(StateError::OutOfTravel {
                    actuator: i + 1,
                    value: q,
                    lo: stops.lo,
                    hi: stops.hi,
                });
            }
        }
        let kin = sim.kin.clone();
        let guess = state.pose.unwrap_or([0.0; 6]);
        let pose = kin
            .forward(&state.position, &guess)
            .map_err(StateError::NoPose)?;
        if let Some(recorded) = &state.pose {
            for (k, (&r, &s)) in recorded.iter().zip(&pose).enumerate() {
                if (r - s).abs() > POSE_TOLERANCE {
                    return Err(StateError::PoseMismatch {
                        axis: AXES[k],
                        recorded: r,
                        solved: s,
                        distance: (r - s).abs(),
                    });
                }
            }
        }
        let at = |dt: f64| -> Result<Pose, StateError> {
            let q: Vec<f64> = state
                .position
                .iter()
                .zip(&state.speed)
                .map(|(q, w)| q + dt * w)
                .collect();
            kin.forward(&q, &pose).map_err(StateError::NoPose)
        };
        // The recorded poses either side, when there: the plate's own motion, which the
        // actuators' speeds give only through the kinematics' Jacobian (ill-conditioned near a
        // singular pose, where a speed off by rounding is a plate velocity off by far more).
        let (ahead, behind, h) = match (&state.pose_around, &state.pose) {
            (Some([before, after]), Some(_)) => (*after, *before, sim.dt),
            _ => (at(FK_STEP_S)?, at(-FK_STEP_S)?, FK_STEP_S),
        };
        let frame = |p: &Pose| (kin.translation(p), kinematics::rotation(p[3], p[4], p[5]));
        // The recorded pose, when there is one, is where the plate is: the rods' stretch
        // against it (a few µm at 1e10 N/m) is the load they carry. The solved one has every
        // rod at its rest length, unloaded, for the first tick.
        let placed = state.pose.unwrap_or(pose);
        let (pt, pr) = frame(&placed);
        let (ta, ra) = frame(&ahead);
        let (tb, rb) = frame(&behind);
        let velocity = (ta - tb) / (2.0 * h);
        let spin = UnitQuaternion::from_matrix(&(ra * rb.transpose())).scaled_axis() / (2.0 * h);
        let rates: Vec<f64> = ahead
            .iter()
            .zip(&behind)
            .map(|(a, b)| (a - b) / (2.0 * h))
            .collect();
        place_body(
            &mut sim.world,
            sim.plate.body,
            (pt, rot_from_na(&pr)),
            velocity,
            spin,
        );
        if let Some(g) = sim.guide {
            let h = Vector3::new(0.0, 0.0, pt.z);
            let heave = Vector3::new(0.0, 0.0, velocity.z);
            if let Some(slider) = g.slider {
                let still = rot_from_na(&nalgebra::Matrix3::identity());
                place_body(&mut sim.world, slider, (h, still), heave, Vector3::zeros());
            }
            let pitch = kinematics::rotation(0.0, placed[4], 0.0);
            place_body(
                &mut sim.world,
                g.gimbal,
                (h, rot_from_na(&pitch)),
                heave,
                Vector3::new(0.0, rates[4], 0.0),
            );
        }
        sim.mechanism.place(
            &mut sim.world,
            (&state.position, &state.speed),
            (&pt, &pr),
            [velocity, spin],
        );
        sim.resume_history(state, &guess)?;
        Ok(sim)
    }

    /// The histories a tick reads, as a run through `state` left them: the plate's poses and
    /// the positions of the two ticks before, the controllers, the tick index.
    fn resume_history(&mut self, state: &State, guess: &Pose) -> Result<(), StateError> {
        let dt = self.dt;
        let (back1, back2) = (state.back(1, dt), state.back(2, dt));
        let kin = self.kin.clone();
        let frame = |q: &[f64]| -> Result<_, StateError> {
            let p = kin.forward(q, guess).map_err(StateError::NoPose)?;
            let r = kinematics::rotation(p[3], p[4], p[5]);
            Ok((kin.translation(&p), UnitQuaternion::from_matrix(&r)))
        };
        // The twist's history only when it had two ticks behind it.
        if state.tick >= 2 {
            self.plate.history.prev2 = Some(frame(&back2)?);
        }
        if state.tick >= 1 {
            self.plate.history.prev = Some(frame(&back1)?);
        }
        let body = &self.world.bodies[self.plate.body];
        let pr = super::rot_na(body.rotation());
        let pt = super::na(body.translation());
        let sensor_world = pt + pr * self.plate.sensor;
        let v_sensor = super::na(body.velocity_at_point(super::v(sensor_world)));
        self.plate.prev_sensor_velocity = Some(v_sensor);
        if let Some((now, before)) = state.imu_raw.as_ref().and_then(|r| r.split_last()) {
            // The filter as the ticks before left it; the sensor's velocity a tick before, the
            // one that gives this tick's specific force f: a = R·f + g, v[k−1] = v[k] − a·Δt.
            for r in before {
                self.plate.imu.step([r[0], r[1], r[2]], [r[3], r[4], r[5]]);
            }
            let f = Vector3::new(now[0], now[1], now[2]);
            let a = pr * f + self.plate.gravity;
            self.plate.prev_sensor_velocity = Some(v_sensor - a * dt);
        }
        let c = &mut self.control;
        let params = c.params;
        c.targets.copy_from_slice(&state.targets);
        c.prev.copy_from_slice(&back1);
        c.prev2.copy_from_slice(&back2);
        for (i, a) in c.actuators.iter_mut().enumerate() {
            let measured = match &state.previous_measured {
                Some(m) => m[i],
                None => Actuator::quantise(&params, back1[i]),
            };
            let integral = state.integral.as_ref().map_or(0.0, |x| x[i]);
            *a = Actuator::resumed(integral, measured, state.speed[i]);
        }
        self.tick = state.tick;
        Ok(())
    }
}
