//! Kinematics of crank-and-rod platforms and of linear-actuator (UPS) hexapods: the closed-form
//! inverse and a Newton forward solution.
//!
//! Conventions (`docs/reference-platforms.md`): world z up; a pose is
//! `[x, y, z, roll, pitch, yaw]` of the plate frame relative to home (plate origin at
//! (0, 0, h0), axes parallel to the world's), with R = Rz(yaw)·Ry(pitch)·Rx(roll). Crank i turns
//! about n_i = d_i × z through pivot b_i; its tip is A_i(α) = b_i + a·(cos α·d_i + sin α·z).
//! A rod of fixed length l joins A_i to the plate anchor P_i = t + R·p_i.
//!
//! A linear leg (the U-P-S leg of an electric hexapod) joins a base joint b_i to the plate
//! anchor P_i; its actuator position is its joint-to-joint length l_i = |t + R·p_i − b_i| (m).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// A pose relative to home: [x, y, z, roll, pitch, yaw] (m, rad).
pub type Pose = [f64; 6];

/// Names of the pose axes, in order.
pub const AXES: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

/// One crank-and-rod leg.
#[derive(Debug, Clone, PartialEq)]
pub struct RotaryLeg {
    /// Crank pivot b_i (base frame, z = 0).
    pub pivot: Vector3<f64>,
    /// Unit crank direction d_i at α = 0 (horizontal).
    pub direction: Vector3<f64>,
    /// Plate anchor p_i (plate frame).
    pub anchor: Vector3<f64>,
}

impl RotaryLeg {
    /// The shaft axis n_i = d_i × z.
    pub fn axis(&self) -> Vector3<f64> {
        self.direction.cross(&Vector3::z())
    }
}

/// One linear (ball-screw) leg: a joint on the base and a joint on the plate; the actuator's
/// position is the distance between them.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearLeg {
    /// Base joint b_i (base frame).
    pub base: Vector3<f64>,
    /// Plate anchor p_i (plate frame).
    pub anchor: Vector3<f64>,
}

/// What the actuators of a platform are: the kind of its [`Legs`], without their data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LegKind {
    /// Cranks (positions in rad) and rods of fixed length.
    Rotary,
    /// Linear actuators between base and plate (positions are lengths, m).
    Linear,
}

impl LegKind {
    /// `rotary` or `linear`, as a platform file's `[actuators] kind` writes it.
    pub fn name(self) -> &'static str {
        match self {
            LegKind::Rotary => "rotary",
            LegKind::Linear => "linear",
        }
    }
}

/// The crank-and-rod legs of a platform: one crank length, one rod length.
#[derive(Debug, Clone, PartialEq)]
pub struct RotaryLegs {
    pub legs: Vec<RotaryLeg>,
    /// Crank length a, m.
    pub crank_length: f64,
    /// Rod length l, m.
    pub rod_length: f64,
}

/// The legs of a platform, all of one kind.
#[derive(Debug, Clone, PartialEq)]
pub enum Legs {
    /// Cranks and rods; an actuator's position is its crank angle α (rad).
    Rotary(RotaryLegs),
    /// Linear actuators from a base joint to a plate anchor; an actuator's position is its
    /// joint-to-joint length (m).
    Linear(Vec<LinearLeg>),
}

impl Legs {
    pub fn len(&self) -> usize {
        match self {
            Legs::Rotary(r) => r.legs.len(),
            Legs::Linear(l) => l.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn kind(&self) -> LegKind {
        match self {
            Legs::Rotary(_) => LegKind::Rotary,
            Legs::Linear(_) => LegKind::Linear,
        }
    }
    /// Plate anchor p_i of leg i (plate frame, i 0-based).
    pub fn anchor(&self, i: usize) -> &Vector3<f64> {
        match self {
            Legs::Rotary(r) => &r.legs[i].anchor,
            Legs::Linear(l) => &l[i].anchor,
        }
    }
    /// The fixed end of leg i with its actuator at position `q` (base frame): the crank tip
    /// A_i(q), or the base joint b_i whatever `q`.
    pub fn fixed_end(&self, i: usize, q: f64) -> Vector3<f64> {
        match self {
            Legs::Rotary(r) => r.tip(i, q),
            Legs::Linear(l) => l[i].base,
        }
    }
    /// The distance from a leg's fixed end to its anchor with its actuator at position `q`:
    /// the rod length, or `q` itself for a linear actuator.
    pub fn length(&self, q: f64) -> f64 {
        match self {
            Legs::Rotary(r) => r.rod_length,
            Legs::Linear(_) => q,
        }
    }
    /// The error of an actuator position outside its travel `(lo, hi)`, if it is.
    fn travel_error(&self, i: usize, q: f64, (lo, hi): (f64, f64)) -> Option<IkError> {
        match self {
            Legs::Rotary(_) => (q < lo || q > hi).then(|| IkError::OutOfTravel {
                actuator: i + 1,
                angle_deg: q.to_degrees(),
                min_deg: lo.to_degrees(),
                max_deg: hi.to_degrees(),
            }),
            Legs::Linear(_) => (!(q >= lo && q <= hi)).then_some(IkError::OutOfStroke {
                actuator: i + 1,
                length: q,
                min: lo,
                max: hi,
            }),
        }
    }
}

impl RotaryLegs {
    /// Crank tip A_i(α) in the base frame (i 0-based).
    pub fn tip(&self, i: usize, alpha: f64) -> Vector3<f64> {
        let leg = &self.legs[i];
        let (s, c) = alpha.sin_cos();
        leg.pivot + self.crank_length * (c * leg.direction + s * Vector3::z())
    }

    /// The plate height with every crank at α = 0 (the same for every leg).
    fn home_height(&self) -> Result<f64, GeometryError> {
        let (crank, rod) = (self.crank_length, self.rod_length);
        let heights = self.legs.iter().enumerate().map(|(i, leg)| {
            let tip = leg.pivot + crank * leg.direction;
            let horiz = Vector3::new(leg.anchor.x - tip.x, leg.anchor.y - tip.y, 0.0).norm();
            if horiz >= rod {
                return Err(GeometryError::NoHome {
                    leg: i + 1,
                    rod,
                    offset: horiz,
                });
            }
            Ok((rod * rod - horiz * horiz).sqrt() + tip.z - leg.anchor.z)
        });
        one_height(heights, GeometryError::InconsistentHome)
    }

    /// The crank angles that put the plate at translation `t`, rotation `r`.
    fn inverse(&self, t: &Vector3<f64>, r: &Matrix3<f64>) -> Result<Vec<f64>, IkError> {
        let a = self.crank_length;
        let mut q = Vec::with_capacity(self.legs.len());
        for (i, leg) in self.legs.iter().enumerate() {
            let l = t + r * leg.anchor - leg.pivot;
            let k = l.norm_squared() + a * a - self.rod_length * self.rod_length;
            let m = 2.0 * a * l.z;
            let n = 2.0 * a * l.dot(&leg.direction);
            let reach = (m * m + n * n).sqrt();
            if k.abs() > reach || reach == 0.0 {
                return Err(IkError::NoSolution {
                    actuator: i + 1,
                    k: k.abs(),
                    reach,
                    distance: l.norm(),
                });
            }
            q.push((k / reach).asin() - n.atan2(m));
        }
        Ok(q)
    }
}

/// The plate height with every linear leg at `mid_length` (the same for every leg).
fn linear_home_height(legs: &[LinearLeg], mid_length: f64) -> Result<f64, GeometryError> {
    let heights = legs.iter().enumerate().map(|(i, leg)| {
        let horiz = Vector3::new(leg.anchor.x - leg.base.x, leg.anchor.y - leg.base.y, 0.0).norm();
        if horiz >= mid_length {
            return Err(GeometryError::NoLinearHome {
                leg: i + 1,
                length: mid_length,
                offset: horiz,
            });
        }
        Ok((mid_length * mid_length - horiz * horiz).sqrt() + leg.base.z - leg.anchor.z)
    });
    one_height(heights, GeometryError::InconsistentLinearHome)
}

/// The home height every leg gives (the first error of a leg, in leg order, or `disagree`
/// with the first height and the first one more than 1 nm off it).
fn one_height(
    heights: impl Iterator<Item = Result<f64, GeometryError>>,
    disagree: fn(f64, f64) -> GeometryError,
) -> Result<f64, GeometryError> {
    let mut h0: Option<f64> = None;
    for h in heights {
        let h = h?;
        match h0 {
            None => h0 = Some(h),
            Some(h_first) if (h - h_first).abs() > 1e-9 => return Err(disagree(h_first, h)),
            _ => {}
        }
    }
    Ok(h0.unwrap_or(0.0))
}

/// A platform with `legs` legs needs as many as its guide leaves axes free, and one travel
/// limit per leg.
fn check_leg_count(legs: usize, guide: Option<Guide>, limits: usize) -> Result<(), GeometryError> {
    match guide {
        Some(g) if legs != g.legs() => {
            return Err(GeometryError::GuidedLegCount {
                guide: g.name(),
                expected: g.legs(),
                got: legs,
            })
        }
        None if legs != 6 => return Err(GeometryError::UnguidedLegCount(legs)),
        _ => {}
    }
    if limits != legs {
        return Err(GeometryError::Limits {
            expected: legs,
            got: limits,
        });
    }
    Ok(())
}

/// A centre guide that constrains some axes of the plate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guide {
    /// Prismatic z → revolute y (pitch) → revolute x (roll), meeting at the plate origin: the
    /// plate moves in heave, roll and pitch only.
    HeavePitchRoll,
    /// A universal joint at the plate origin, fixed to the base: revolute y (pitch) → revolute
    /// x (roll). The plate moves in roll and pitch only (the 2-DoF seat mover).
    PitchRoll,
}

impl Guide {
    /// The number of legs a platform with this guide has.
    pub fn legs(self) -> usize {
        match self {
            Guide::HeavePitchRoll => 3,
            Guide::PitchRoll => 2,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Guide::HeavePitchRoll => "heave-pitch-roll",
            Guide::PitchRoll => "pitch-roll",
        }
    }
}

/// Why inverse kinematics has no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    #[error("pose {axis} is not finite ({value})")]
    NotFinite { axis: &'static str, value: f64 },
    #[error(
        "pose {axis} = {value} but this platform cannot move in {axis} (its guide holds it at 0)"
    )]
    AxisNotFree { axis: &'static str, value: f64 },
    #[error("actuator {actuator}: the rod cannot reach the plate anchor (|K| = {k:.6} > √(M²+N²) = {reach:.6}; anchor is {distance:.4} m from the pivot)")]
    NoSolution {
        actuator: usize,
        k: f64,
        reach: f64,
        distance: f64,
    },
    #[error("actuator {actuator}: length {length:.5} m is outside its travel {min:.4}…{max:.4} m")]
    OutOfStroke {
        actuator: usize,
        length: f64,
        min: f64,
        max: f64,
    },
    #[error("actuator {actuator}: crank angle {angle_deg:.2}° is outside its travel {min_deg:.1}…{max_deg:.1}°")]
    OutOfTravel {
        actuator: usize,
        angle_deg: f64,
        min_deg: f64,
        max_deg: f64,
    },
}

impl IkError {
    /// The actuator concerned (1-based), where there is one.
    pub fn actuator(&self) -> Option<usize> {
        match self {
            IkError::NoSolution { actuator, .. }
            | IkError::OutOfTravel { actuator, .. }
            | IkError::OutOfStroke { actuator, .. } => Some(*actuator),
            _ => None,
        }
    }
}

/// Why forward kinematics did not converge.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FkError {
    #[error("expected {expected} crank angles, got {got}")]
    Count { expected: usize, got: usize },
    #[error("crank angle {index} is not finite")]
    NotFinite { index: usize },
    #[error("actuator length {index} is not a finite length > 0 ({value})")]
    BadLength { index: usize, value: f64 },
    #[error(
        "Newton iteration did not converge (residual {residual:e} after {iterations} iterations)"
    )]
    NoConvergence { residual: f64, iterations: usize },
    #[error("the kinematic Jacobian is singular at this configuration")]
    Singular,
}

/// Why a geometry is not a platform.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    #[error("a platform with a {guide} guide needs {expected} legs, got {got}")]
    GuidedLegCount {
        guide: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("an unguided platform needs 6 legs, got {0}")]
    UnguidedLegCount(usize),
    #[error("leg {leg}: the rod ({rod} m) cannot reach the plate anchor with the crank at α = 0 (horizontal offset {offset:.4} m)")]
    NoHome { leg: usize, rod: f64, offset: f64 },
    #[error("the home heights of the legs disagree ({0:.6} m vs {1:.6} m): give anchors that put every crank at α = 0 at one height")]
    InconsistentHome(f64, f64),
    #[error("leg {leg}: the mid-stroke length {length} m cannot reach the plate anchor (horizontal offset {offset:.4} m)")]
    NoLinearHome {
        leg: usize,
        length: f64,
        offset: f64,
    },
    #[error("the home heights of the legs disagree ({0:.6} m vs {1:.6} m): give joints that put every actuator at mid-stroke at one height")]
    InconsistentLinearHome(f64, f64),
    #[error("expected {expected} travel limits, got {got}")]
    Limits { expected: usize, got: usize },
}

/// The kinematics of one platform.
#[derive(Debug, Clone, PartialEq)]
pub struct Kinematics {
    legs: Legs,
    home_height: f64,
    guide: Option<Guide>,
    limits: Vec<(f64, f64)>,
}

/// Rotation R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn rotation(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// Roll, pitch, yaw of a rotation R = Rz(yaw)·Ry(pitch)·Rx(roll) (pitch in [−π/2, π/2]).
pub fn euler(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    (roll, pitch, yaw)
}

/// Partial derivatives of R with respect to roll, pitch and yaw.
fn rotation_derivatives(roll: f64, pitch: f64, yaw: f64) -> [Matrix3<f64>; 3] {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    let drz = Matrix3::new(-sy, -cy, 0.0, cy, -sy, 0.0, 0.0, 0.0, 0.0);
    let dry = Matrix3::new(-sp, 0.0, cp, 0.0, 0.0, 0.0, -cp, 0.0, -sp);
    let drx = Matrix3::new(0.0, 0.0, 0.0, 0.0, -sr, -cr, 0.0, cr, -sr);
    [rz * ry * drx, rz * dry * rx, drz * ry * rx]
}

impl Kinematics {
    /// A crank-and-rod platform. `limits` are the travel of each crank (rad), checked by
    /// [`Kinematics::inverse`]. The home height is derived (cranks at α = 0).
    pub fn rotary(
        legs: Vec<RotaryLeg>,
        crank: f64,
        rod: f64,
        guide: Option<Guide>,
        limits: Vec<(f64, f64)>,
    ) -> Result<Kinematics, GeometryError> {
        check_leg_count(legs.len(), guide, limits.len())?;
        let legs = RotaryLegs {
            legs,
            crank_length: crank,
            rod_length: rod,
        };
        Ok(Kinematics {
            home_height: legs.home_height()?,
            legs: Legs::Rotary(legs),
            guide,
            limits,
        })
    }

    /// A linear-actuator platform (6-UPS, or fewer legs with a centre guide). `limits` are the
    /// travel of each actuator (joint-to-joint lengths, m), checked by
    /// [`Kinematics::inverse`]. The home height is derived: every actuator at `mid_length`.
    pub fn linear(
        legs: Vec<LinearLeg>,
        mid_length: f64,
        guide: Option<Guide>,
        limits: Vec<(f64, f64)>,
    ) -> Result<Kinematics, GeometryError> {
        check_leg_count(legs.len(), guide, limits.len())?;
        Ok(Kinematics {
            home_height: linear_home_height(&legs, mid_length)?,
            legs: Legs::Linear(legs),
            guide,
            limits,
        })
    }

    /// The same platform with the home height set exactly (as written in a config).
    pub fn with_home_height(mut self, h: f64) -> Kinematics {
        self.home_height = h;
        self
    }

    /// What the actuators are.
    pub fn kind(&self) -> LegKind {
        self.legs.kind()
    }
    /// The legs.
    pub fn legs(&self) -> &Legs {
        &self.legs
    }
    pub fn home_height(&self) -> f64 {
        self.home_height
    }
    pub fn guide(&self) -> Option<Guide> {
        self.guide
    }
    pub fn limits(&self) -> &[(f64, f64)] {
        &self.limits
    }
    pub fn actuator_count(&self) -> usize {
        self.legs.len()
    }
    /// Degrees of freedom of the plate.
    pub fn dof(&self) -> usize {
        self.free_axes().iter().filter(|f| **f).count()
    }
    /// Which of [x, y, z, roll, pitch, yaw] the plate can move in.
    pub fn free_axes(&self) -> [bool; 6] {
        match self.guide {
            None => [true; 6],
            Some(Guide::HeavePitchRoll) => [false, false, true, true, true, false],
            Some(Guide::PitchRoll) => [false, false, false, true, true, false],
        }
    }

    /// Plate translation t (world) for a pose.
    pub fn translation(&self, pose: &Pose) -> Vector3<f64> {
        Vector3::new(pose[0], pose[1], self.home_height + pose[2])
    }

    /// Plate anchor P_i in the world frame for a pose.
    pub fn anchor_world(&self, i: usize, pose: &Pose) -> Vector3<f64> {
        self.translation(pose) + rotation(pose[3], pose[4], pose[5]) * self.legs.anchor(i)
    }

    /// Closed-form inverse kinematics: the crank angles that put the plate at `pose`, checked
    /// against the travel limits.
    pub fn inverse(&self, pose: &Pose) -> Result<Vec<f64>, IkError> {
        let q = self.inverse_unchecked(pose)?;
        self.check_travel(&q)?;
        Ok(q)
    }

    /// Actuator positions (one per actuator, in its own unit) checked against the travel
    /// limits: the first one outside its travel is the error.
    pub fn check_travel(&self, q: &[f64]) -> Result<(), IkError> {
        for (i, (&alpha, &limit)) in q.iter().zip(&self.limits).enumerate() {
            if let Some(e) = self.legs.travel_error(i, alpha, limit) {
                return Err(e);
            }
        }
        Ok(())
    }

    /// Inverse kinematics without the travel check (still refuses non-finite poses, poses in
    /// axes the guide holds, and poses no crank angle reaches).
    pub fn inverse_unchecked(&self, pose: &Pose) -> Result<Vec<f64>, IkError> {
        let free = self.free_axes();
        for (k, &v) in pose.iter().enumerate() {
            if !v.is_finite() {
                return Err(IkError::NotFinite {
                    axis: AXES[k],
                    value: v,
                });
            }
            if !free[k] && v != 0.0 {
                return Err(IkError::AxisNotFree {
                    axis: AXES[k],
                    value: v,
                });
            }
        }
        let t = self.translation(pose);
        let r = rotation(pose[3], pose[4], pose[5]);
        match &self.legs {
            Legs::Rotary(legs) => legs.inverse(&t, &r),
            Legs::Linear(legs) => Ok(legs
                .iter()
                .map(|leg| (t + r * leg.anchor - leg.base).norm())
                .collect()),
        }
    }

    /// Rod length errors |P_i − A_i| − l (m) for a pose and crank angles; for a linear platform
    /// the leg length errors |P_i − b_i| − l_i.
    pub fn rod_length_errors(&self, q: &[f64], pose: &Pose) -> Vec<f64> {
        (0..self.legs.len().min(q.len()))
            .map(|i| {
                (self.anchor_world(i, pose) - self.legs.fixed_end(i, q[i])).norm()
                    - self.legs.length(q[i])
            })
            .collect()
    }

    /// Forward kinematics by Newton's method from measured crank angles (or actuator lengths,
    /// m, for a linear platform), starting at `guess` (the previous pose, or home). Converges to
    /// |Δpose| < 1e-13.
    pub fn forward(&self, q: &[f64], guess: &Pose) -> Result<Pose, FkError> {
        let n = self.actuator_count();
        if q.len() != n {
            return Err(FkError::Count {
                expected: n,
                got: q.len(),
            });
        }
        if let Some(index) = q.iter().position(|x| !x.is_finite()) {
            return Err(FkError::NotFinite { index });
        }
        if let Legs::Linear(_) = self.legs {
            if let Some(index) = q.iter().position(|&x| x <= 0.0) {
                return Err(FkError::BadLength {
                    index,
                    value: q[index],
                });
            }
        }
        let free: Vec<usize> = (0..6).filter(|&k| self.free_axes()[k]).collect();
        let mut pose = [0.0; 6];
        for &k in &free {
            pose[k] = if guess[k].is_finite() { guess[k] } else { 0.0 };
        }
        // Each leg: a fixed end (crank tip, or base joint) and a length (rod, or actuator).
        let tips: Vec<Vector3<f64>> = (0..n).map(|i| self.legs.fixed_end(i, q[i])).collect();
        let lengths: Vec<f64> = q.iter().map(|&x| self.legs.length(x)).collect();
        const MAX_ITER: usize = 60;
        let mut last_residual = f64::INFINITY;
        for iter in 0..MAX_ITER {
            let t = self.translation(&pose);
            let r = rotation(pose[3], pose[4], pose[5]);
            let dr = rotation_derivatives(pose[3], pose[4], pose[5]);
            // Rows: legs; columns: free axes.
            let mut jac = nalgebra::DMatrix::<f64>::zeros(n, free.len());
            let mut res = nalgebra::DVector::<f64>::zeros(n);
            for i in 0..n {
                let p = self.legs.anchor(i);
                let l = t + r * p - tips[i];
                res[i] = l.norm_squared() - lengths[i] * lengths[i];
                for (c, &k) in free.iter().enumerate() {
                    let dl = match k {
                        0 => Vector3::x(),
                        1 => Vector3::y(),
                        2 => Vector3::z(),
                        _ => dr[k - 3] * p,
                    };
                    jac[(i, c)] = 2.0 * l.dot(&dl);
                }
            }
            last_residual = res.amax();
            let Some(step) = jac.lu().solve(&res) else {
                return Err(FkError::Singular);
            };
            let mut biggest: f64 = 0.0;
            for (c, &k) in free.iter().enumerate() {
                pose[k] -= step[c];
                biggest = biggest.max(step[c].abs());
            }
            if !biggest.is_finite() {
                return Err(FkError::Singular);
            }
            if biggest < 1e-13 || (biggest < 1e-11 && iter > 8) {
                return Ok(pose);
            }
        }
        Err(FkError::NoConvergence {
            residual: last_residual,
            iterations: MAX_ITER,
        })
    }

    /// Reach from home along one axis at a time, [min, max] per axis, with the cranks within
    /// their travel. Axes the platform cannot move in are [0, 0].
    pub fn reach(&self) -> [[f64; 2]; 6] {
        let mut out = [[0.0; 2]; 6];
        let free = self.free_axes();
        for axis in 0..6 {
            if !free[axis] {
                continue;
            }
            let max_extent = match (&self.legs, axis < 3) {
                (Legs::Rotary(legs), true) => 2.0 * legs.rod_length,
                (Legs::Linear(_), true) => {
                    2.0 * self.limits.iter().map(|l| l.1).fold(0.0, f64::max)
                }
                (_, false) => 1.5,
            };
            for (side, sign) in [(0usize, -1.0), (1usize, 1.0)] {
                let ok = |v: f64| {
                    let mut p = [0.0; 6];
                    p[axis] = sign * v;
                    self.inverse(&p).is_ok()
                };
                // Walk out in small steps (the reachable set along an axis from home is an
                // interval for these machines, but walking keeps it connected), then bisect.
                let step = max_extent / 400.0;
                let mut lo = 0.0;
                let mut hi = None;
                let mut v = step;
                while v <= max_extent {
                    if ok(v) {
                        lo = v;
                    } else {
                        hi = Some(v);
                        break;
                    }
                    v += step;
                }
                let mut hi = hi.unwrap_or(max_extent);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if ok(mid) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                out[axis][side] = sign * lo;
            }
        }
        out
    }

    /// The Jacobian ∂α/∂pose over the free axes at a pose (by central differences of the IK).
    pub fn jacobian(&self, pose: &Pose) -> Result<nalgebra::DMatrix<f64>, IkError> {
        let free: Vec<usize> = (0..6).filter(|&k| self.free_axes()[k]).collect();
        let n = self.actuator_count();
        let mut j = nalgebra::DMatrix::<f64>::zeros(n, free.len());
        let h = 1e-6;
        for (c, &k) in free.iter().enumerate() {
            let mut p = *pose;
            p[k] += h;
            let qp = self.inverse_unchecked(&p)?;
            p[k] -= 2.0 * h;
            let qm = self.inverse_unchecked(&p)?;
            for i in 0..n {
                j[(i, c)] = (qp[i] - qm[i]) / (2.0 * h);
            }
        }
        Ok(j)
    }

    /// Condition number of the kinematic Jacobian at a pose (pose in m and rad).
    pub fn condition_number(&self, pose: &Pose) -> Option<f64> {
        let j = self.jacobian(pose).ok()?;
        let sv = j.singular_values();
        let max = sv.max();
        let min = sv.min();
        (min > 0.0).then(|| max / min)
    }
}

/// A fixed-size 6-vector, for callers that want nalgebra types.
pub type Pose6 = SVector<f64, 6>;
/// A 6×6 matrix.
pub type Matrix6 = SMatrix<f64, 6, 6>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_matches_its_euler_angles() {
        let (r, p, y) = (0.3, -0.2, 0.7);
        let m = rotation(r, p, y);
        let (r2, p2, y2) = euler(&m);
        assert!((r - r2).abs() < 1e-14 && (p - p2).abs() < 1e-14 && (y - y2).abs() < 1e-14);
        // R is Rz·Ry·Rx: a roll alone turns y toward z.
        let rx = rotation(0.5, 0.0, 0.0);
        let v = rx * Vector3::y();
        assert!((v.z - 0.5f64.sin()).abs() < 1e-15);
    }

    #[test]
    fn rotation_derivatives_match_differences() {
        let (r, p, y) = (0.1, 0.25, -0.4);
        let d = rotation_derivatives(r, p, y);
        let h = 1e-7;
        let num = [
            (rotation(r + h, p, y) - rotation(r - h, p, y)) / (2.0 * h),
            (rotation(r, p + h, y) - rotation(r, p - h, y)) / (2.0 * h),
            (rotation(r, p, y + h) - rotation(r, p, y - h)) / (2.0 * h),
        ];
        for k in 0..3 {
            assert!((d[k] - num[k]).amax() < 1e-8, "axis {k}");
        }
    }
}
