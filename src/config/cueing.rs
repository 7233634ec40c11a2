//! `[cueing]`: the motion cueing of `vmp cue` and `vmp omct` (docs/cueing.md) — the classical
//! washout per axis, tilt coordination, the perception models and their thresholds.
//!
//! Every key has a default (a named function below; the three translational channels share
//! theirs, as do the three rotational ones); frequencies are in rad/s, as the washout
//! literature writes them. Unknown keys are errors.
//!
//! ```toml
//! [cueing]
//! min_vehicle_rate_hz = 50   # a vehicle log sampled more sparsely is refused
//! [cueing.surge]             # translational channels: surge, sway, heave
//! gain = 0.5                 # on the specific force (less gravity)
//! limit = 4.0                # on the scaled signal, m/s²
//! frequency = 2.5            # the second-order high-pass, rad/s
//! damping = 1.0
//! return_frequency = 0.3     # the first-order return to centre, rad/s (0: none)
//! [cueing.roll]              # rotational channels: roll, pitch, yaw
//! gain = 0.5                 # on the angular velocity
//! limit = 0.5                # on the scaled signal, rad/s
//! order = 1                  # 1 or 2
//! frequency = 1.0            # rad/s
//! damping = 1.0              # second order only
//! [cueing.tilt]              # tilt coordination (surge → pitch, sway → roll)
//! gain = 0.10194             # rad per m/s²: 1/g
//! frequency = 5.0            # the second-order low-pass, rad/s
//! damping = 1.0
//! rate_limit = 0.0436        # rad/s (2.5 °/s, below the rotation thresholds)
//! angle_limit = 0.2618       # rad (15°)
//! [cueing.perception]
//! rotation_threshold = [0.0524, 0.0628, 0.0454]   # roll, pitch, yaw, rad/s
//! force_threshold = [0.17, 0.17, 0.28]           # surge, sway, heave, m/s²
//! ```

use serde::{Deserialize, Serialize};

/// Standard gravity, m/s² (the tilt gain's default is its inverse).
pub const G: f64 = 9.81;

/// The whole `[cueing]` table.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CueingSection {
    /// A vehicle log whose rows are further apart than 1 / this is refused (its held values
    /// would step at the controller rate), Hz.
    #[serde(default = "default_min_vehicle_rate")]
    pub min_vehicle_rate_hz: f64,
    #[serde(default)]
    pub surge: Translational,
    #[serde(default)]
    pub sway: Translational,
    #[serde(default)]
    pub heave: Translational,
    #[serde(default)]
    pub roll: Rotational,
    #[serde(default)]
    pub pitch: Rotational,
    #[serde(default)]
    pub yaw: Rotational,
    #[serde(default)]
    pub tilt: Tilt,
    #[serde(default)]
    pub perception: Perception,
}

impl Default for CueingSection {
    fn default() -> Self {
        CueingSection {
            min_vehicle_rate_hz: default_min_vehicle_rate(),
            surge: Default::default(),
            sway: Default::default(),
            heave: Default::default(),
            roll: Default::default(),
            pitch: Default::default(),
            yaw: Default::default(),
            tilt: Tilt::default(),
            perception: Perception::default(),
        }
    }
}

/// One translational channel: scaled and limited specific force (less gravity), in the
/// platform's frame, through s³ / ((s² + 2ζωs + ω²)(s + ω_b)), integrated twice.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Translational {
    #[serde(default = "default_translational_gain")]
    pub gain: f64,
    /// On the scaled signal, m/s².
    #[serde(default = "default_translational_limit")]
    pub limit: f64,
    /// Natural frequency ω of the second-order high-pass, rad/s.
    #[serde(default = "default_translational_frequency")]
    pub frequency: f64,
    /// Damping ζ of the second-order high-pass.
    #[serde(default = "default_damping")]
    pub damping: f64,
    /// Break frequency ω_b of the first-order return-to-centre term, rad/s (0: none).
    #[serde(default = "default_return_frequency")]
    pub return_frequency: f64,
}

impl Default for Translational {
    fn default() -> Self {
        Translational {
            gain: default_translational_gain(),
            limit: default_translational_limit(),
            frequency: default_translational_frequency(),
            damping: default_damping(),
            return_frequency: default_return_frequency(),
        }
    }
}

/// One rotational channel: scaled and limited angular velocity, into Euler-angle rates,
/// through s / (s + ω) or s² / (s² + 2ζωs + ω²), integrated.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Rotational {
    #[serde(default = "default_rotational_gain")]
    pub gain: f64,
    /// On the scaled signal, rad/s.
    #[serde(default = "default_rotational_limit")]
    pub limit: f64,
    /// 1 or 2.
    #[serde(default = "default_order")]
    pub order: u32,
    /// Break (order 1) or natural (order 2) frequency, rad/s.
    #[serde(default = "default_rotational_frequency")]
    pub frequency: f64,
    /// Damping of the second-order high-pass.
    #[serde(default = "default_damping")]
    pub damping: f64,
}

impl Default for Rotational {
    fn default() -> Self {
        Rotational {
            gain: default_rotational_gain(),
            limit: default_rotational_limit(),
            order: default_order(),
            frequency: default_rotational_frequency(),
            damping: default_damping(),
        }
    }
}

/// Tilt coordination: the scaled surge and sway specific force through a second-order low-pass,
/// into pitch and roll by `gain`, then a rate and an angle limit.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Tilt {
    /// rad per m/s² (1/g: the platform's tilt puts the low-frequency specific force into the
    /// rider's frame as a component of gravity).
    #[serde(default = "default_tilt_gain")]
    pub gain: f64,
    /// Natural frequency of the low-pass, rad/s.
    #[serde(default = "default_tilt_frequency")]
    pub frequency: f64,
    #[serde(default = "default_damping")]
    pub damping: f64,
    /// rad/s (default below the rotation-perception thresholds).
    #[serde(default = "default_tilt_rate_limit")]
    pub rate_limit: f64,
    /// rad.
    #[serde(default = "default_tilt_angle_limit")]
    pub angle_limit: f64,
}

impl Default for Tilt {
    fn default() -> Self {
        Tilt {
            gain: default_tilt_gain(),
            frequency: default_tilt_frequency(),
            damping: default_damping(),
            rate_limit: default_tilt_rate_limit(),
            angle_limit: default_tilt_angle_limit(),
        }
    }
}

/// The perception models and their thresholds (docs/cueing.md).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Perception {
    /// Semicircular canals, long time constant τ_L, s.
    #[serde(default = "default_scc_long")]
    pub canal_long_s: f64,
    /// Semicircular canals, short time constant τ_S, s.
    #[serde(default = "default_scc_short")]
    pub canal_short_s: f64,
    /// Semicircular canals, adaptation time constant τ_a, s.
    #[serde(default = "default_scc_adaptation")]
    pub canal_adaptation_s: f64,
    /// Otoliths: K (τ_a s + 1) / ((τ_L s + 1)(τ_S s + 1)), the gain K.
    #[serde(default = "default_oto_gain")]
    pub otolith_gain: f64,
    #[serde(default = "default_oto_lead")]
    pub otolith_lead_s: f64,
    #[serde(default = "default_oto_long")]
    pub otolith_long_s: f64,
    #[serde(default = "default_oto_short")]
    pub otolith_short_s: f64,
    /// Roll, pitch, yaw, rad/s.
    #[serde(default = "default_rotation_threshold")]
    pub rotation_threshold: [f64; 3],
    /// Surge, sway, heave, m/s².
    #[serde(default = "default_force_threshold")]
    pub force_threshold: [f64; 3],
}

impl Default for Perception {
    fn default() -> Self {
        Perception {
            canal_long_s: default_scc_long(),
            canal_short_s: default_scc_short(),
            canal_adaptation_s: default_scc_adaptation(),
            otolith_gain: default_oto_gain(),
            otolith_lead_s: default_oto_lead(),
            otolith_long_s: default_oto_long(),
            otolith_short_s: default_oto_short(),
            rotation_threshold: default_rotation_threshold(),
            force_threshold: default_force_threshold(),
        }
    }
}

pub fn default_min_vehicle_rate() -> f64 {
    50.0
}
pub fn default_damping() -> f64 {
    1.0
}
pub fn default_order() -> u32 {
    1
}
/// Translational channels: gain 0.5.
pub fn default_translational_gain() -> f64 {
    0.5
}
/// Translational channels: 4 m/s² on the scaled signal.
pub fn default_translational_limit() -> f64 {
    4.0
}
/// Translational channels: ω = 2.5 rad/s.
pub fn default_translational_frequency() -> f64 {
    2.5
}
/// Translational channels: ω_b = 0.3 rad/s.
pub fn default_return_frequency() -> f64 {
    0.3
}
/// Rotational channels: gain 0.5.
pub fn default_rotational_gain() -> f64 {
    0.5
}
/// Rotational channels: 0.5 rad/s on the scaled signal.
pub fn default_rotational_limit() -> f64 {
    0.5
}
/// Rotational channels: 1 rad/s.
pub fn default_rotational_frequency() -> f64 {
    1.0
}
pub fn default_tilt_gain() -> f64 {
    1.0 / G
}
pub fn default_tilt_frequency() -> f64 {
    5.0
}
/// 2.5 °/s.
pub fn default_tilt_rate_limit() -> f64 {
    2.5_f64.to_radians()
}
/// 15°.
pub fn default_tilt_angle_limit() -> f64 {
    15.0_f64.to_radians()
}
/// Telban & Cardullo (2005): τ_L = 5.73 s.
pub fn default_scc_long() -> f64 {
    5.73
}
/// Telban & Cardullo (2005): τ_S = 0.005 s.
pub fn default_scc_short() -> f64 {
    0.005
}
/// Telban & Cardullo (2005): τ_a = 80 s.
pub fn default_scc_adaptation() -> f64 {
    80.0
}
/// Young & Meiry (1968): K = 0.4.
pub fn default_oto_gain() -> f64 {
    0.4
}
/// Young & Meiry (1968): τ_a = 13.2 s.
pub fn default_oto_lead() -> f64 {
    13.2
}
/// Young & Meiry (1968): τ_L = 5.33 s.
pub fn default_oto_long() -> f64 {
    5.33
}
/// Young & Meiry (1968): τ_S = 0.66 s.
pub fn default_oto_short() -> f64 {
    0.66
}
/// Roll 3.0 °/s, pitch 3.6 °/s, yaw 2.6 °/s (the thresholds Reid & Nahon use).
pub fn default_rotation_threshold() -> [f64; 3] {
    [
        3.0_f64.to_radians(),
        3.6_f64.to_radians(),
        2.6_f64.to_radians(),
    ]
}
/// Surge and sway 0.17 m/s², heave 0.28 m/s² (likewise).
pub fn default_force_threshold() -> [f64; 3] {
    [0.17, 0.17, 0.28]
}

/// A `[cueing]` value that cannot be used: the key below `cueing.` and why.
#[derive(Debug, Clone, PartialEq)]
pub struct InvalidCueing {
    pub key: String,
    pub message: String,
}

fn check(ok: bool, key: &str, message: impl FnOnce() -> String) -> Result<(), InvalidCueing> {
    if ok {
        Ok(())
    } else {
        Err(InvalidCueing {
            key: key.to_string(),
            message: message(),
        })
    }
}

fn positive(key: &str, v: f64) -> Result<(), InvalidCueing> {
    check(v.is_finite() && v > 0.0, key, || {
        format!("expected a finite number > 0, got {v}")
    })
}

fn non_negative(key: &str, v: f64) -> Result<(), InvalidCueing> {
    check(v.is_finite() && v >= 0.0, key, || {
        format!("expected a finite number ≥ 0, got {v}")
    })
}

impl CueingSection {
    /// The translational channels: surge, sway, heave.
    pub fn translational(&self) -> [&Translational; 3] {
        [&self.surge, &self.sway, &self.heave]
    }
    /// The rotational channels: roll, pitch, yaw.
    pub fn rotational(&self) -> [&Rotational; 3] {
        [&self.roll, &self.pitch, &self.yaw]
    }

    /// Every value usable: the first that is not, by its key below `cueing.`.
    pub fn check(&self) -> Result<(), InvalidCueing> {
        positive("min_vehicle_rate_hz", self.min_vehicle_rate_hz)?;
        for (name, c) in ["surge", "sway", "heave"].iter().zip(self.translational()) {
            non_negative(&format!("{name}.gain"), c.gain)?;
            non_negative(&format!("{name}.limit"), c.limit)?;
            positive(&format!("{name}.frequency"), c.frequency)?;
            positive(&format!("{name}.damping"), c.damping)?;
            non_negative(&format!("{name}.return_frequency"), c.return_frequency)?;
        }
        for (name, c) in ["roll", "pitch", "yaw"].iter().zip(self.rotational()) {
            non_negative(&format!("{name}.gain"), c.gain)?;
            non_negative(&format!("{name}.limit"), c.limit)?;
            check(
                c.order == 1 || c.order == 2,
                &format!("{name}.order"),
                || format!("expected 1 or 2, got {}", c.order),
            )?;
            positive(&format!("{name}.frequency"), c.frequency)?;
            positive(&format!("{name}.damping"), c.damping)?;
        }
        let t = &self.tilt;
        non_negative("tilt.gain", t.gain)?;
        positive("tilt.frequency", t.frequency)?;
        positive("tilt.damping", t.damping)?;
        non_negative("tilt.rate_limit", t.rate_limit)?;
        check(
            t.angle_limit.is_finite() && (0.0..1.5).contains(&t.angle_limit),
            "tilt.angle_limit",
            || format!("expected 0 ≤ angle < 1.5 rad, got {}", t.angle_limit),
        )?;
        let p = &self.perception;
        positive("perception.canal_long_s", p.canal_long_s)?;
        positive("perception.canal_short_s", p.canal_short_s)?;
        positive("perception.canal_adaptation_s", p.canal_adaptation_s)?;
        positive("perception.otolith_gain", p.otolith_gain)?;
        non_negative("perception.otolith_lead_s", p.otolith_lead_s)?;
        positive("perception.otolith_long_s", p.otolith_long_s)?;
        positive("perception.otolith_short_s", p.otolith_short_s)?;
        for (key, v) in [
            ("perception.rotation_threshold", p.rotation_threshold),
            ("perception.force_threshold", p.force_threshold),
        ] {
            check(v.iter().all(|x| x.is_finite() && *x >= 0.0), key, || {
                format!("expected three finite numbers ≥ 0, got {v:?}")
            })?;
        }
        Ok(())
    }
}
