//! The checks of a parsed platform file, each error naming the key, its line and what was
//! expected; out of them, the kinematics and the drive.
//!
//! The order of the checks is the order of the file's concerns (geometry and legs, plate,
//! bodies, guide, actuators, controller, simulation, sensor, then the kinematics built from
//! them): the first error found is the one reported.

use std::fmt;

use nalgebra::Vector3;

use super::server::{InvalidSetting, ServerSettings};
use super::{
    check_filter, locate_key, locate_table, toml_error_at, BodySection, ConfigError, CrankSection,
    GuideKind, GuideSection, LinearActuators, LinearGeometry, LinearLegSection, LinearMachine,
    LinearPattern, Machine, ParkSection, PartSection, Platform, PlatformFile, RotaryActuators,
    RotaryGeometry, RotaryLegSection, RotaryMachine, RotaryPattern, SensorSection,
};
use super::{Drive, Motor, Transmission};
use crate::kinematics::{Guide, Kinematics, LinearLeg, RotaryLeg};

pub(super) struct Validator<'a> {
    /// The file's text, to find the line of a key (empty for a tree built in memory).
    text: &'a str,
    origin: &'a str,
}

/// The point at `r`, `deg` degrees around the base (or plate) z axis.
fn on_circle(r: f64, deg: f64) -> Vector3<f64> {
    let a = deg.to_radians();
    Vector3::new(r * a.cos(), r * a.sin(), 0.0)
}

impl<'a> Validator<'a> {
    pub(super) fn new(text: &'a str, origin: &'a str) -> Validator<'a> {
        Validator { text, origin }
    }

    /// The validated platform of a parsed file, with its validated `[server]` table (whose
    /// dialect settings must fit the platform).
    pub(super) fn platform(
        &self,
        file: PlatformFile,
        server: ServerSettings,
    ) -> Result<Platform, ConfigError> {
        let (kinematics, drive) = match &file.machine {
            Machine::Rotary(m) => self.rotary(&file, m)?,
            Machine::Linear(m) => self.linear(&file, m)?,
        };
        if let Some(park) = &file.park {
            self.park(park, &kinematics)?;
        }
        if let Err(e) = file.cueing.check() {
            return Err(self.err(&format!("cueing.{}", e.key), e.message));
        }
        let platform = Platform {
            origin: self.origin.to_string(),
            file,
            kinematics,
            drive,
            server,
        };
        platform
            .server
            .check_fit(&platform)
            .map_err(|e| self.invalid_setting(e))?;
        Ok(platform)
    }

    fn rotary(
        &self,
        f: &PlatformFile,
        m: &RotaryMachine,
    ) -> Result<(Kinematics, Drive), ConfigError> {
        let (crank_length, rod_length) = self.crank_and_rod(&m.geometry)?;
        let legs = self.rotary_legs(&m.geometry)?;
        self.plate(&f.plate)?;
        self.crank(&m.crank)?;
        let guide = self.guide(f.guide.as_ref())?;
        let drive = self.rotary_actuators(&m.actuators)?;
        self.controller_and_simulation(f)?;
        let limits = vec![drive.travel; legs.len()];
        let kin = Kinematics::rotary(legs, crank_length, rod_length, guide, limits)
            .map_err(|e| self.err("geometry", e))?;
        let kin = self.home_height(kin, m.geometry.home_height, || {
            format!("the cranks at α = 0 with rods of {rod_length} m")
        })?;
        Ok((kin, drive))
    }

    fn linear(
        &self,
        f: &PlatformFile,
        m: &LinearMachine,
    ) -> Result<(Kinematics, Drive), ConfigError> {
        let legs = self.linear_legs(&m.geometry)?;
        self.plate(&f.plate)?;
        self.part("cylinder", &m.cylinder)?;
        self.part("piston", &m.piston)?;
        let guide = self.guide(f.guide.as_ref())?;
        let drive = self.linear_actuators(&m.actuators)?;
        self.controller_and_simulation(f)?;
        let limits = vec![drive.travel; legs.len()];
        let (lo, hi) = drive.end_stops;
        let kin = Kinematics::linear(legs, 0.5 * (lo + hi), guide, limits)
            .map_err(|e| self.err("geometry", e))?;
        let kin = self.home_height(kin, m.geometry.home_height, || {
            "every actuator at mid-stroke".to_string()
        })?;
        match kin.condition_number(&[0.0; 6]) {
            Some(c) if c.is_finite() && c < 1e6 => Ok((kin, drive)),
            _ => Err(self.err(
                "geometry",
                "the legs are singular at home (the plate could move with every actuator held): move the joints",
            )),
        }
    }

    /// `[park] heave`: finite, not above home, and reachable straight down from home.
    fn park(&self, park: &ParkSection, kin: &Kinematics) -> Result<(), ConfigError> {
        let h = park.heave;
        if !(h.is_finite() && h <= 0.0) {
            return Err(self.err(
                "park.heave",
                format!("expected a finite number ≤ 0 (m below home), got {h}"),
            ));
        }
        match kin.inverse(&[0.0, 0.0, h, 0.0, 0.0, 0.0]) {
            Ok(_) => Ok(()),
            Err(e) => Err(self.err(
                "park.heave",
                format!("the plate cannot park {:.4} m below home: {e}", -h),
            )),
        }
    }

    /// The file (or tree) is not a platform file: a TOML or serde error, at its line.
    pub(super) fn toml_error(&self, e: &toml::de::Error) -> ConfigError {
        let (line, message) = toml_error_at(e, self.text);
        ConfigError::Parse {
            origin: self.origin.to_string(),
            line,
            message,
        }
    }

    /// A `[server]` value that cannot be used, at its line. A dialect's own check
    /// (`[server.moog]`, …) names the field in its message: the error points at that field's
    /// line where the file has it, else at the table's.
    pub(super) fn invalid_setting(&self, e: InvalidSetting) -> ConfigError {
        let key = format!("server.{}", e.key);
        let field = e
            .message
            .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .filter(|w| !w.is_empty())
            .map(|w| format!("{key}.{w}"))
            .find(|k| locate_key(self.text, k).is_some());
        self.err(field.as_deref().unwrap_or(&key), e.message)
    }

    fn err(&self, key: &str, message: impl fmt::Display) -> ConfigError {
        ConfigError::Invalid {
            origin: self.origin.to_string(),
            line: locate_key(self.text, key).or_else(|| locate_table(self.text, key)),
            key: key.to_string(),
            message: message.to_string(),
        }
    }

    fn positive(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.err(key, format!("expected a finite number > 0, got {v}")))
        }
    }

    fn non_negative(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(self.err(key, format!("expected a finite number ≥ 0, got {v}")))
        }
    }

    fn finite3(&self, key: &str, v: &[f64; 3]) -> Result<(), ConfigError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(self.err(key, format!("expected three finite numbers, got {v:?}")))
        }
    }

    fn inertia(&self, key: &str, v: &[f64; 3]) -> Result<(), ConfigError> {
        for &x in v {
            if !(x.is_finite() && x > 0.0) {
                return Err(self.err(key, format!("expected three moments > 0, got {v:?}")));
            }
        }
        // Triangle inequality of principal moments (a physical rigid body).
        let [a, b, c] = *v;
        if a > b + c + 1e-12 || b > a + c + 1e-12 || c > a + b + 1e-12 {
            return Err(self.err(
                key,
                format!("{v:?} is not a physical inertia: each moment must be ≤ the sum of the other two"),
            ));
        }
        Ok(())
    }

    /// A key that must be there, but is not: the error points at its table's header.
    pub(super) fn missing(&self, key: &str, what: &str) -> ConfigError {
        let table = key.rsplit_once('.').map(|(t, _)| t).unwrap_or("");
        ConfigError::Invalid {
            origin: self.origin.to_string(),
            line: locate_table(self.text, table),
            key: key.to_string(),
            message: format!("missing: expected {what}"),
        }
    }

    fn required<T: Copy>(&self, key: &str, v: Option<T>, what: &str) -> Result<T, ConfigError> {
        v.ok_or_else(|| self.missing(key, what))
    }

    fn crank_and_rod(&self, g: &RotaryGeometry) -> Result<(f64, f64), ConfigError> {
        let crank_length = self.required(
            "geometry.crank_length",
            g.crank_length,
            "the crank length a, m",
        )?;
        let rod_length =
            self.required("geometry.rod_length", g.rod_length, "the rod length l, m")?;
        self.positive("geometry.crank_length", crank_length)?;
        self.positive("geometry.rod_length", rod_length)?;
        if rod_length <= crank_length {
            return Err(self.err(
                "geometry.rod_length",
                format!(
                    "expected a rod longer than the crank ({} m), got {} m",
                    crank_length, rod_length
                ),
            ));
        }
        Ok((crank_length, rod_length))
    }

    /// The legs, listed one by one (each read by `one`) or by a pattern (`generate`): one of
    /// the two, not both, and as many as a platform has.
    fn legs<L, P, T>(
        &self,
        (listed, pattern): (&[L], &Option<P>),
        one: impl Fn(usize, &L) -> Result<T, ConfigError>,
        generate: impl FnOnce(&P) -> Result<Vec<T>, ConfigError>,
    ) -> Result<Vec<T>, ConfigError> {
        let legs = match (pattern, listed.is_empty()) {
            (Some(_), false) => {
                return Err(self.err(
                    "geometry.pattern",
                    "expected either [geometry.pattern] or [[geometry.legs]], not both",
                ))
            }
            (None, true) => {
                return Err(self.missing(
                    "geometry.legs",
                    "the legs: [[geometry.legs]] entries or a [geometry.pattern]",
                ))
            }
            (Some(p), true) => generate(p)?,
            (None, false) => listed
                .iter()
                .enumerate()
                .map(|(i, l)| one(i, l))
                .collect::<Result<Vec<_>, _>>()?,
        };
        self.leg_count(legs.len())?;
        Ok(legs)
    }

    fn leg_count(&self, n: usize) -> Result<(), ConfigError> {
        if (2..=6).contains(&n) {
            Ok(())
        } else {
            Err(self.err(
                "geometry.legs",
                format!(
                    "expected 6 legs, or 3 (heave-pitch-roll guide) or 2 (pitch-roll guide), got {n}"
                ),
            ))
        }
    }

    fn rotary_legs(&self, g: &RotaryGeometry) -> Result<Vec<RotaryLeg>, ConfigError> {
        self.legs(
            (&g.legs, &g.pattern),
            |i, l| self.rotary_leg(i, l),
            |p| match p {
                RotaryPattern::Radial {
                    pivot_radius,
                    anchor_radius,
                    angles_deg,
                } => self.radial(*pivot_radius, *anchor_radius, angles_deg),
                RotaryPattern::Paired {
                    pivot_radius,
                    pivot_half_angle_deg,
                    anchor_radius,
                    anchor_half_angle_deg,
                } => self.paired(
                    (*pivot_radius, *pivot_half_angle_deg),
                    (*anchor_radius, *anchor_half_angle_deg),
                ),
            },
        )
    }

    fn linear_legs(&self, g: &LinearGeometry) -> Result<Vec<LinearLeg>, ConfigError> {
        self.legs(
            (&g.legs, &g.pattern),
            |i, l| self.linear_leg(i, l),
            |LinearPattern::Hexapod {
                 base_radius,
                 base_half_angle_deg,
                 plate_radius,
                 plate_half_angle_deg,
             }| {
                self.hexapod(
                    (*base_radius, *base_half_angle_deg),
                    (*plate_radius, *plate_half_angle_deg),
                )
            },
        )
    }

    /// Leg `i` of `[[geometry.legs]]` (0-based), a crank leg.
    fn rotary_leg(&self, i: usize, l: &RotaryLegSection) -> Result<RotaryLeg, ConfigError> {
        let key = |k: &str| format!("geometry.legs[{i}].{k}");
        let pivot = l.pivot.ok_or_else(|| {
            self.err(
                &key("anchor"),
                "missing `pivot`: expected the crank pivot [x, y, 0], m, next to the anchor",
            )
        })?;
        let direction = l.direction.ok_or_else(|| {
            self.err(
                &key("anchor"),
                "missing `direction`: expected the crank direction at α = 0, next to the anchor",
            )
        })?;
        self.finite3(&key("pivot"), &pivot)?;
        self.finite3(&key("direction"), &direction)?;
        self.finite3(&key("anchor"), &l.anchor)?;
        if pivot[2].abs() > 1e-12 {
            return Err(self.err(
                &key("pivot"),
                "expected z = 0: motor shafts lie in the base plane",
            ));
        }
        let d = Vector3::from(direction);
        let horiz = Vector3::new(d.x, d.y, 0.0);
        if d.z.abs() > 1e-9 || horiz.norm() < 1e-9 {
            return Err(self.err(
                &key("direction"),
                format!(
                    "expected a horizontal, non-zero direction, got {:?}",
                    direction
                ),
            ));
        }
        Ok(RotaryLeg {
            pivot: Vector3::from(pivot),
            direction: horiz.normalize(),
            anchor: Vector3::from(l.anchor),
        })
    }

    /// Leg `i` of `[[geometry.legs]]` (0-based), a linear leg.
    fn linear_leg(&self, i: usize, l: &LinearLegSection) -> Result<LinearLeg, ConfigError> {
        let key = |k: &str| format!("geometry.legs[{i}].{k}");
        let base = l.base.ok_or_else(|| {
            self.err(
                &key("anchor"),
                "missing `base`: expected the base joint [x, y, z], m, next to the anchor",
            )
        })?;
        self.finite3(&key("base"), &base)?;
        self.finite3(&key("anchor"), &l.anchor)?;
        Ok(LinearLeg {
            base: Vector3::from(base),
            anchor: Vector3::from(l.anchor),
        })
    }

    /// The `radial` pattern: one leg per angle, its crank pointing outward.
    fn radial(
        &self,
        pivot_radius: f64,
        anchor_radius: f64,
        angles_deg: &[f64],
    ) -> Result<Vec<RotaryLeg>, ConfigError> {
        self.positive("geometry.pattern.pivot_radius", pivot_radius)?;
        self.positive("geometry.pattern.anchor_radius", anchor_radius)?;
        if angles_deg.iter().any(|a| !a.is_finite()) {
            return Err(self.err("geometry.pattern.angles_deg", "expected finite angles"));
        }
        Ok(angles_deg
            .iter()
            .map(|&phi| RotaryLeg {
                pivot: on_circle(pivot_radius, phi),
                direction: on_circle(1.0, phi),
                anchor: on_circle(anchor_radius, phi),
            })
            .collect())
    }

    /// The `paired` pattern from (radius, half angle) of the pivots and of the anchors.
    fn paired(
        &self,
        (pivot_radius, pivot_half_angle_deg): (f64, f64),
        (anchor_radius, anchor_half_angle_deg): (f64, f64),
    ) -> Result<Vec<RotaryLeg>, ConfigError> {
        self.positive("geometry.pattern.pivot_radius", pivot_radius)?;
        self.positive("geometry.pattern.anchor_radius", anchor_radius)?;
        for (k, v) in [
            (
                "geometry.pattern.pivot_half_angle_deg",
                pivot_half_angle_deg,
            ),
            (
                "geometry.pattern.anchor_half_angle_deg",
                anchor_half_angle_deg,
            ),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 60.0) {
                return Err(self.err(k, format!("expected an angle in (0, 60) degrees, got {v}")));
            }
        }
        let mut legs = Vec::with_capacity(6);
        for k in 0..3 {
            let theta = 120.0 * k as f64;
            for s in [1.0, -1.0] {
                let phi = theta + s * pivot_half_angle_deg;
                let psi = theta + s * anchor_half_angle_deg;
                let pr = phi.to_radians();
                legs.push(RotaryLeg {
                    pivot: on_circle(pivot_radius, phi),
                    direction: Vector3::new(-s * pr.sin(), s * pr.cos(), 0.0),
                    anchor: on_circle(anchor_radius, psi),
                });
            }
        }
        Ok(legs)
    }

    /// The `hexapod` pattern from (radius, half angle β) of the base joints and (radius, half
    /// angle γ) of the plate joints.
    fn hexapod(
        &self,
        (base_radius, beta): (f64, f64),
        (plate_radius, gamma): (f64, f64),
    ) -> Result<Vec<LinearLeg>, ConfigError> {
        self.positive("geometry.pattern.base_radius", base_radius)?;
        self.positive("geometry.pattern.plate_radius", plate_radius)?;
        if !(beta.is_finite() && beta > 0.0 && beta < 60.0) {
            return Err(self.err(
                "geometry.pattern.base_half_angle_deg",
                format!("expected an angle in (0, 60) degrees, got {beta}"),
            ));
        }
        if !(gamma.is_finite() && (0.0..60.0).contains(&gamma)) {
            return Err(self.err(
                "geometry.pattern.plate_half_angle_deg",
                format!("expected an angle in [0, 60) degrees (0: a 6-3 layout), got {gamma}"),
            ));
        }
        let mut legs = Vec::with_capacity(6);
        for k in 0..3 {
            let theta = 120.0 * k as f64;
            for s in [1.0, -1.0] {
                legs.push(LinearLeg {
                    base: on_circle(base_radius, theta + s * beta),
                    anchor: on_circle(plate_radius, theta + s * (60.0 - gamma)),
                });
            }
        }
        Ok(legs)
    }

    fn plate(&self, p: &BodySection) -> Result<(), ConfigError> {
        self.positive("plate.mass", p.mass)?;
        self.finite3("plate.com", &p.com)?;
        self.inertia("plate.inertia", &p.inertia)
    }

    fn crank(&self, crank: &CrankSection) -> Result<(), ConfigError> {
        self.positive("crank.mass", crank.mass)?;
        if !(crank.com_fraction.is_finite() && (0.0..=1.0).contains(&crank.com_fraction)) {
            return Err(self.err(
                "crank.com_fraction",
                format!("expected a fraction in 0..=1, got {}", crank.com_fraction),
            ));
        }
        self.inertia("crank.inertia", &crank.inertia)
    }

    /// `[cylinder]` or `[piston]`.
    fn part(&self, name: &str, p: &PartSection) -> Result<(), ConfigError> {
        self.positive(&format!("{name}.mass"), p.mass)?;
        self.non_negative(&format!("{name}.com"), p.com)?;
        self.positive(&format!("{name}.transverse_inertia"), p.transverse_inertia)?;
        self.positive(&format!("{name}.axial_inertia"), p.axial_inertia)?;
        if p.axial_inertia > 2.0 * p.transverse_inertia + 1e-12 {
            return Err(self.err(
                &format!("{name}.axial_inertia"),
                format!(
                    "{} kg·m² is not a physical inertia for a body with a transverse inertia of {} kg·m²: expected at most twice that",
                    p.axial_inertia, p.transverse_inertia
                ),
            ));
        }
        Ok(())
    }

    fn guide(&self, g: Option<&GuideSection>) -> Result<Option<Guide>, ConfigError> {
        let Some(gs) = g else {
            return Ok(None);
        };
        match (gs.kind, gs.slider_mass, gs.slider_inertia) {
            (GuideKind::HeavePitchRoll, Some(m), Some(i)) => {
                self.positive("guide.slider_mass", m)?;
                self.inertia("guide.slider_inertia", &i)?;
            }
            (GuideKind::HeavePitchRoll, _, _) => {
                return Err(self.err(
                    "guide.slider_mass",
                    "a heave-pitch-roll guide needs slider_mass and slider_inertia",
                ))
            }
            (GuideKind::PitchRoll, None, None) => {}
            (GuideKind::PitchRoll, _, _) => {
                return Err(self.err(
                    "guide.slider_mass",
                    "a pitch-roll guide has no slider: remove slider_mass and slider_inertia",
                ))
            }
        }
        self.positive("guide.gimbal_mass", gs.gimbal_mass)?;
        self.inertia("guide.gimbal_inertia", &gs.gimbal_inertia)?;
        Ok(Some(match gs.kind {
            GuideKind::HeavePitchRoll => Guide::HeavePitchRoll,
            GuideKind::PitchRoll => Guide::PitchRoll,
        }))
    }

    /// The figures every motor has.
    fn motor_peaks(&self, torque_peak: f64, no_load_speed: f64) -> Result<(), ConfigError> {
        self.positive("actuators.torque_peak", torque_peak)?;
        self.positive("actuators.no_load_speed", no_load_speed)
    }

    fn rotary_actuators(&self, a: &RotaryActuators) -> Result<Drive, ConfigError> {
        self.motor_peaks(a.torque_peak, a.no_load_speed)?;
        let jr = self.required(
            "actuators.reflected_inertia",
            a.reflected_inertia,
            "the rotor inertia reflected through the gearbox, kg·m²",
        )?;
        self.non_negative("actuators.reflected_inertia", jr)?;
        self.non_negative("actuators.viscous_friction", a.viscous_friction)?;
        let [s0, s1] = a.end_stops_deg;
        if !(s0.is_finite() && s1.is_finite() && s0 < 0.0 && s1 > 0.0 && s1 - s0 < 360.0) {
            return Err(self.err(
                "actuators.end_stops_deg",
                format!(
                    "expected [low, high] with low < 0 < high, got {:?}",
                    [s0, s1]
                ),
            ));
        }
        let [t0, t1] = a.travel_deg;
        if !(t0.is_finite() && t1.is_finite() && t0 < 0.0 && t1 > 0.0 && t0 >= s0 && t1 <= s1) {
            return Err(self.err(
                "actuators.travel_deg",
                format!(
                    "expected [low, high] with low < 0 < high, inside the end stops {:?}, got {:?}",
                    [s0, s1],
                    [t0, t1]
                ),
            ));
        }
        let bits = a.encoder_bits;
        if !(8..=32).contains(&bits) {
            return Err(self.err(
                "actuators.encoder_bits",
                format!("expected 8..=32 bits, got {bits}"),
            ));
        }
        Ok(Drive::new(
            Motor {
                torque_peak: a.torque_peak,
                no_load_speed: a.no_load_speed,
                inertia: jr,
                viscous_friction: a.viscous_friction,
                counts_per_rev: (2f64).powi(bits as i32),
            },
            Transmission::Shaft,
            (s0.to_radians(), s1.to_radians()),
            (t0.to_radians(), t1.to_radians()),
        ))
    }

    fn linear_actuators(&self, a: &LinearActuators) -> Result<Drive, ConfigError> {
        self.motor_peaks(a.torque_peak, a.no_load_speed)?;
        let lead = self.required(
            "actuators.lead",
            a.lead,
            "the screw lead, m per motor revolution",
        )?;
        if !(lead.is_finite() && lead > 0.0 && lead <= 1.0) {
            return Err(self.err(
                "actuators.lead",
                format!("expected a lead in (0, 1] m per revolution, got {lead}"),
            ));
        }
        let efficiency = self.required(
            "actuators.efficiency",
            a.efficiency,
            "the screw efficiency, in (0, 1]",
        )?;
        if !(efficiency.is_finite() && efficiency > 0.0 && efficiency <= 1.0) {
            return Err(self.err(
                "actuators.efficiency",
                format!("expected an efficiency in (0, 1], got {efficiency}"),
            ));
        }
        let j = self.required(
            "actuators.rotor_inertia",
            a.rotor_inertia,
            "the inertia of rotor, coupling and screw at the motor, kg·m²",
        )?;
        self.non_negative("actuators.rotor_inertia", j)?;
        self.non_negative("actuators.viscous_friction", a.viscous_friction)?;
        let counts = a.encoder_counts;
        if !(4..=(1u64 << 32)).contains(&counts) {
            return Err(self.err(
                "actuators.encoder_counts",
                format!("expected 4..=4294967296 counts per motor revolution, got {counts}"),
            ));
        }
        let stroke = self.stroke(a)?;
        let (lo, hi) = stroke;
        let (t0, t1) = a.travel_lengths(stroke);
        let mid = 0.5 * (lo + hi);
        if !(t0.is_finite() && t1.is_finite() && t0 >= lo && t1 <= hi && t0 < mid && t1 > mid) {
            return Err(self.err(
                "actuators.travel",
                format!(
                    "expected [min, max] inside the stroke {lo}…{hi} m and around mid-stroke ({mid} m, the home), got {:?}",
                    [t0, t1]
                ),
            ));
        }
        Ok(Drive::new(
            Motor {
                torque_peak: a.torque_peak,
                no_load_speed: a.no_load_speed,
                inertia: j,
                viscous_friction: a.viscous_friction,
                counts_per_rev: counts as f64,
            },
            Transmission::Screw { lead, efficiency },
            stroke,
            (t0, t1),
        ))
    }

    /// The lengths at the hard stops, from `stroke` or `mid_length` ± `half_stroke`.
    fn stroke(&self, a: &LinearActuators) -> Result<(f64, f64), ConfigError> {
        match (a.stroke, a.mid_length, a.half_stroke) {
            (Some([lo, hi]), None, None) => {
                if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
                    return Err(self.err(
                        "actuators.stroke",
                        format!("expected [min, max] joint-to-joint lengths with 0 < min < max, got {:?}", [lo, hi]),
                    ));
                }
                Ok((lo, hi))
            }
            (None, Some(mid), Some(half)) => {
                self.positive("actuators.mid_length", mid)?;
                if !(half.is_finite() && half > 0.0 && half < mid) {
                    return Err(self.err(
                        "actuators.half_stroke",
                        format!("expected a half stroke in (0, mid_length = {mid}) m, got {half}"),
                    ));
                }
                Ok((mid - half, mid + half))
            }
            (Some(_), _, _) => Err(self.err(
                "actuators.stroke",
                "expected either stroke = [min, max] or mid_length and half_stroke, not both",
            )),
            (None, None, None) => Err(self.missing(
                "actuators.stroke",
                "stroke = [min, max] (joint-to-joint lengths at the hard stops, m), or mid_length and half_stroke",
            )),
            (None, None, Some(_)) => Err(self.missing(
                "actuators.mid_length",
                "the mid-stroke length, m (with half_stroke)",
            )),
            (None, Some(_), None) => Err(self.missing(
                "actuators.half_stroke",
                "half the stroke, m (with mid_length)",
            )),
        }
    }

    fn controller_and_simulation(&self, f: &PlatformFile) -> Result<(), ConfigError> {
        let c = &f.controller;
        if !(c.rate_hz.is_finite() && (10.0..=100_000.0).contains(&c.rate_hz)) {
            return Err(self.err(
                "controller.rate_hz",
                format!("expected a rate in 10..=100000 Hz, got {}", c.rate_hz),
            ));
        }
        self.non_negative("controller.kp", c.kp)?;
        self.non_negative("controller.ki", c.ki)?;
        self.non_negative("controller.kd", c.kd)?;
        self.non_negative("controller.derivative_filter_s", c.derivative_filter_s)?;

        let s = &f.simulation;
        if !(1..=64).contains(&s.substeps) {
            return Err(self.err(
                "simulation.substeps",
                format!("expected 1..=64, got {}", s.substeps),
            ));
        }
        if s.internal_iterations > 16 {
            return Err(self.err(
                "simulation.internal_iterations",
                format!("expected 0..=16, got {}", s.internal_iterations),
            ));
        }
        if s.stabilization_passes > 16 {
            return Err(self.err(
                "simulation.stabilization_passes",
                format!("expected 0..=16, got {}", s.stabilization_passes),
            ));
        }
        self.positive("simulation.rod_stiffness", s.rod_stiffness)?;
        self.finite3("simulation.gravity", &s.gravity)?;
        self.sensor(&f.sensor, 1.0 / c.rate_hz)
    }

    /// `[sensor]`: a finite sensing point, and filters that exist at the controller's rate.
    fn sensor(&self, sensor: &SensorSection, dt: f64) -> Result<(), ConfigError> {
        self.finite3("sensor.position", &sensor.position)?;
        if let Err(e) = check_filter(sensor.filter_order, 1.0, dt) {
            return Err(self.err("sensor.filter_order", e.to_string()));
        }
        for (key, hz) in [
            ("sensor.accel_bandwidth_hz", sensor.accel_bandwidth_hz),
            ("sensor.gyro_bandwidth_hz", sensor.gyro_bandwidth_hz),
        ] {
            if let Err(e) = check_filter(sensor.filter_order, hz, dt) {
                return Err(self.err(key, e.to_string()));
            }
        }
        Ok(())
    }

    /// The kinematics with `given`, the home height written in the file, if any: checked
    /// against the derived one (`home` says what puts the plate there).
    fn home_height(
        &self,
        kin: Kinematics,
        given: Option<f64>,
        home: impl FnOnce() -> String,
    ) -> Result<Kinematics, ConfigError> {
        let Some(h) = given else {
            return Ok(kin);
        };
        if !(h.is_finite() && h > 0.0) {
            return Err(self.err(
                "geometry.home_height",
                format!("expected a finite height > 0, got {h}"),
            ));
        }
        let derived = kin.home_height();
        if (h - derived).abs() > 1e-6 {
            return Err(self.err(
                "geometry.home_height",
                format!(
                    "{h} m does not put {}: the geometry gives {derived:.10} m",
                    home()
                ),
            ));
        }
        Ok(kin.with_home_height(h))
    }
}
