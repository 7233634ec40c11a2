//! Settings of the output-string dialect (`protocol/output-string.md`, "Settings"): the same
//! template, bit count, output type, start and stop strings and period the user types into the
//! motion program, or a preset of them; what each axis means; the watchdog. Read from the
//! daemon's configuration; unknown keys are refused. [`OutputStringSettings::resolve`] checks
//! them against the platform once and gives the [`Resolved`] form the dialect runs on.

use serde::{Deserialize, Serialize};

use super::template::{
    ByteOrder, Channel, Encoding, OutputType, Segment, Template, TemplateError, CHANNELS,
};
use crate::PlatformInfo;

/// The known strings, so a user types one word instead of a template.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Preset {
    /// The SMC3-style string `[A<Axis1a>][B<Axis2a>][C<Axis3a>]`, 10-bit binary (500 000 baud
    /// on the real line); the template has as many axes as the platform has actuators (2 or 3).
    #[serde(rename = "smc3")]
    Smc3,
    /// The FlyPT 6-DoF format of Gabe-H/Simulator-Controller: start `<255><255>S`, frame
    /// `<255><255>F1<Axis1a>2<Axis2a>3<Axis3a>4<Axis4a>5<Axis5a>6<Axis6a>!`, stop
    /// `<255><255>E`, 16-bit binary (115 200 baud).
    #[serde(rename = "flypt-6dof")]
    FlyPt6Dof,
    /// nullCAT (crossthenoughts/nullCAT): text lines `NULLCAT,<p0>,…,<p5>` and a line feed,
    /// 0…65535 (16-bit decimal), centre 32767, over UDP 4444.
    #[serde(rename = "nullcat")]
    NullCat,
    /// The knaufinator 6-DoF ESP32 bridge: 12 bytes, six little-endian u16 (16-bit binary,
    /// little-endian), over UDP 4210.
    #[serde(rename = "esp32-6dof")]
    Esp32SixDof,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Smc3 => "smc3",
            Preset::FlyPt6Dof => "flypt-6dof",
            Preset::NullCat => "nullcat",
            Preset::Esp32SixDof => "esp32-6dof",
        }
    }

    /// (template, bits, output, byte order, start, stop, baud) for a platform of `n` actuators.
    pub fn strings(self, n: usize) -> PresetStrings {
        let axes = |f: &dyn Fn(usize) -> String| (1..=6).map(f).collect::<Vec<_>>().concat();
        match self {
            Preset::Smc3 => PresetStrings {
                template: ["[A<Axis1a>]", "[B<Axis2a>]", "[C<Axis3a>]"][..n.clamp(1, 3)].concat(),
                bits: 10,
                output: OutputType::Binary,
                byte_order: ByteOrder::Big,
                start: String::new(),
                stop: String::new(),
                baud: 500_000,
            },
            Preset::FlyPt6Dof => PresetStrings {
                template: format!("<255><255>F{}!", axes(&|k| format!("{k}<Axis{k}a>"))),
                bits: 16,
                output: OutputType::Binary,
                byte_order: ByteOrder::Big,
                start: "<255><255>S".into(),
                stop: "<255><255>E".into(),
                baud: 115_200,
            },
            Preset::NullCat => PresetStrings {
                template: format!("NULLCAT{}<10>", axes(&|k| format!(",<Axis{k}a>"))),
                bits: 16,
                output: OutputType::Decimal,
                byte_order: ByteOrder::Big,
                start: String::new(),
                stop: String::new(),
                baud: 115_200,
            },
            Preset::Esp32SixDof => PresetStrings {
                template: axes(&|k| format!("<Axis{k}a>")),
                bits: 16,
                output: OutputType::Binary,
                byte_order: ByteOrder::Little,
                start: String::new(),
                stop: String::new(),
                baud: 115_200,
            },
        }
    }
}

/// What a preset stands for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PresetStrings {
    pub template: String,
    pub bits: u8,
    pub output: OutputType,
    pub byte_order: ByteOrder,
    pub start: String,
    pub stop: String,
    pub baud: u32,
}

/// What the controller does when no frame came for `watchdog_ms`, or the stop string came.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WatchdogAction {
    /// Keep the last targets (what most firmwares do).
    #[default]
    Hold,
    /// Drive to the park position; the next frame takes over again.
    Park,
}

/// Frames that come before the start string (when there is one).
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BeforeStart {
    /// Counted and applied (vmp started after the game, the start string was lost).
    #[default]
    Accept,
    /// Counted and refused until the start string comes.
    Refuse,
}

/// A value beyond what its bit count holds, or beyond ±1 (the 14-bit case reaches +1.0123).
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BeyondRange {
    /// The frame is refused (counted); the last targets stay.
    #[default]
    Refuse,
    /// The value is clamped to ±1 (counted) and the frame applied.
    Clamp,
}

/// The pose axes' names by their index in a [`crate::Pose`].
pub const POSE_AXIS_NAMES: [&str; 6] = ["surge", "sway", "heave", "roll", "pitch", "yaw"];

/// A pose axis, for firmwares that do the kinematics themselves.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PoseAxis {
    Surge,
    Sway,
    Heave,
    Roll,
    Pitch,
    Yaw,
}

impl PoseAxis {
    /// Index in a [`crate::Pose`].
    pub fn index(self) -> usize {
        self as usize
    }
    pub fn name(self) -> &'static str {
        POSE_AXIS_NAMES[self.index()]
    }
}

/// What one channel of the string means.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisMap {
    /// The channel: `"Axis1a"`…`"Axis6b"`.
    pub channel: String,
    /// A target for actuator k (1-based) as a fraction of its travel: 0 is home, −1 and +1 are
    /// `ends`.
    #[serde(default)]
    pub actuator: Option<usize>,
    /// A pose axis: 0 is home, −1 and +1 are `range`.
    #[serde(default)]
    pub pose: Option<PoseAxis>,
    /// The actuator's positions at −1 and +1 (rad or m). Default: its limits.
    #[serde(default)]
    pub ends: Option<[f64; 2]>,
    /// The pose at −1 and +1 (m or rad). Default: the platform's reach along that axis.
    #[serde(default)]
    pub range: Option<[f64; 2]>,
    /// Reverse the axis (v → −v).
    #[serde(default)]
    pub reverse: bool,
    /// |v| below this is 0; above it the rest of the travel is stretched back to ±1. 0…<1.
    #[serde(default)]
    pub dead_band: f64,
}

/// Settings of the output-string dialect (`[server.output_string]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputStringSettings {
    /// A known string ([`Preset`]) instead of `template`, `bits`, `output`, `byte_order`,
    /// `start` and `stop`.
    #[serde(default)]
    pub preset: Option<Preset>,
    /// The frame template as typed into the motion program.
    #[serde(default)]
    pub template: Option<String>,
    /// Output bits, 7…32. Default 10 (with a template).
    #[serde(default)]
    pub bits: Option<u8>,
    /// `"binary"` (default), `"hex"` or `"decimal"`.
    #[serde(default)]
    pub output: Option<OutputType>,
    /// Of binary values: `"big"` (default, SimTools and FlyPT) or `"little"`.
    #[serde(default)]
    pub byte_order: Option<ByteOrder>,
    /// The start string, sent once when the game starts (template syntax, no axes).
    #[serde(default)]
    pub start: Option<String>,
    /// The stop string, sent once when the game ends.
    #[serde(default)]
    pub stop: Option<String>,
    /// The output period typed into the motion program (ms): frames further apart than
    /// 3 periods are a gap in the conformance report. Default 10.
    #[serde(default = "default_period_ms")]
    pub period_ms: f64,
    /// The serial line's baud rate (the pseudo-terminal takes any; shown by `vmp check`).
    /// Default: the preset's, else 115 200.
    #[serde(default)]
    pub baud: Option<u32>,
    /// No valid frame for this long (ms) runs the watchdog action. Default 1000.
    #[serde(default = "default_watchdog_ms")]
    pub watchdog_ms: u64,
    /// `"hold"` (default) or `"park"`, after the watchdog or the stop string.
    #[serde(default)]
    pub watchdog: WatchdogAction,
    /// `"accept"` (default) or `"refuse"` frames before the start string.
    #[serde(default)]
    pub before_start: BeforeStart,
    /// `"refuse"` (default) or `"clamp"` a value beyond its range.
    #[serde(default)]
    pub beyond_range: BeyondRange,
    /// What each channel means. Empty: `Axis{k}a` is actuator k.
    #[serde(default)]
    pub axes: Vec<AxisMap>,
}

impl Default for OutputStringSettings {
    fn default() -> OutputStringSettings {
        OutputStringSettings {
            preset: None,
            template: None,
            bits: None,
            output: None,
            byte_order: None,
            start: None,
            stop: None,
            period_ms: default_period_ms(),
            baud: None,
            watchdog_ms: default_watchdog_ms(),
            watchdog: WatchdogAction::default(),
            before_start: BeforeStart::default(),
            beyond_range: BeyondRange::default(),
            axes: Vec::new(),
        }
    }
}

pub(crate) fn default_period_ms() -> f64 {
    10.0
}
pub(crate) fn default_watchdog_ms() -> u64 {
    1000
}
/// Bits when a template is given without them.
pub const DEFAULT_BITS: u8 = 10;
pub const DEFAULT_BAUD: u32 = 115_200;

/// Why settings cannot be used with a platform.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum OutputStringSettingsError {
    #[error("neither `preset` nor `template` is set")]
    NoTemplate,
    #[error("`preset = \"{preset}\"` sets `{key}` too: give one or the other")]
    PresetAnd {
        preset: &'static str,
        key: &'static str,
    },
    #[error("`{key}`: {source}")]
    Template {
        key: &'static str,
        source: TemplateError,
    },
    #[error("the template has no text or <n> bytes between its values, so a byte stream cannot be framed: serve it over UDP only (one frame per datagram)")]
    Unframeable,
    #[error("axes: `{0}` is not a channel (Axis1a…Axis6a, Axis1b…Axis6b)")]
    UnknownChannel(String),
    #[error("axes: `{0}` is mapped twice")]
    ChannelTwice(String),
    #[error("axes: `{0}` is mapped, but the template does not hold it")]
    NotInTemplate(String),
    #[error("the template holds `<{0}>`, which no entry of `axes` maps (the default maps Axis1a…Axis6a to actuators 1…6)")]
    Unmapped(String),
    #[error("axes: `{0}` needs exactly one of `actuator` and `pose`")]
    Meaning(String),
    #[error("axes: either every channel is an actuator or every channel is a pose axis")]
    Mixed,
    #[error("axes: `{channel}` names actuator {actuator}, the platform has {count}")]
    NoActuator {
        channel: String,
        actuator: usize,
        count: usize,
    },
    #[error("axes: actuator {actuator} is the target of both `{first}` and `{second}`")]
    ActuatorTwice {
        actuator: usize,
        first: String,
        second: String,
    },
    #[error("axes: pose axis {axis} is given by both `{first}` and `{second}`")]
    PoseTwice {
        axis: &'static str,
        first: String,
        second: String,
    },
    #[error("axes: `{channel}` is pose axis {axis}, which the platform cannot move")]
    NotFree { channel: String, axis: &'static str },
    #[error("axes: `{channel}`: {key} [{lo}, {hi}] must be finite, with {lo} < {home} < {hi}, within [{min}, {max}]")]
    Ends {
        channel: String,
        key: &'static str,
        lo: f64,
        hi: f64,
        home: f64,
        min: f64,
        max: f64,
    },
    #[error("axes: `{channel}`: dead_band must be within 0 and 1 (not 1), got {value}")]
    DeadBand { channel: String, value: f64 },
    #[error("{key} must be finite and greater than 0, got {value}")]
    NotPositive { key: &'static str, value: f64 },
}

/// What one channel does, checked against the platform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Meaning {
    /// Actuator index (0-based) and its positions at −1, 0 (home) and +1.
    Actuator { index: usize, ends: [f64; 3] },
    /// Pose axis index and the pose at −1 and +1 (0 at home).
    Pose { index: usize, range: [f64; 2] },
}

/// One channel's mapping, resolved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelMap {
    pub meaning: Meaning,
    pub reverse: bool,
    pub dead_band: f64,
}

impl ChannelMap {
    /// The axis value after reversal and dead band.
    pub fn shaped(&self, v: f64) -> f64 {
        let v = if self.reverse { -v } else { v };
        let a = v.abs();
        if a <= self.dead_band {
            0.0
        } else {
            v.signum() * (a - self.dead_band) / (1.0 - self.dead_band)
        }
    }
    /// The position (actuator) or pose value of a shaped axis value: home at 0, the ends at ±1.
    pub fn position(&self, v: f64) -> f64 {
        let (lo, home, hi) = match self.meaning {
            Meaning::Actuator { ends, .. } => (ends[0], ends[1], ends[2]),
            Meaning::Pose { range, .. } => (range[0], 0.0, range[1]),
        };
        if v >= 0.0 {
            home + v * (hi - home)
        } else {
            home + v * (home - lo)
        }
    }
}

/// The settings checked against the platform: what the dialect runs on.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolved {
    pub template: Template,
    pub encoding: Encoding,
    pub start: Vec<u8>,
    pub stop: Vec<u8>,
    pub baud: u32,
    /// Per channel, its map (None: not in the template).
    pub channels: [Option<ChannelMap>; CHANNELS],
    /// True when the channels are pose axes.
    pub pose: bool,
}

impl OutputStringSettings {
    /// The template, encoding and strings, from the preset or the keys.
    #[allow(clippy::type_complexity)]
    fn strings(
        &self,
        n: usize,
    ) -> Result<(Template, Encoding, Vec<u8>, Vec<u8>, u32), OutputStringSettingsError> {
        let err = |key| move |source| OutputStringSettingsError::Template { key, source };
        let p = match self.preset {
            Some(preset) => {
                let given = [
                    ("template", self.template.is_some()),
                    ("bits", self.bits.is_some()),
                    ("output", self.output.is_some()),
                    ("byte_order", self.byte_order.is_some()),
                    ("start", self.start.is_some()),
                    ("stop", self.stop.is_some()),
                ];
                if let Some((key, _)) = given.iter().find(|(_, g)| *g) {
                    return Err(OutputStringSettingsError::PresetAnd {
                        preset: preset.name(),
                        key,
                    });
                }
                preset.strings(n)
            }
            None => PresetStrings {
                template: self
                    .template
                    .clone()
                    .ok_or(OutputStringSettingsError::NoTemplate)?,
                bits: self.bits.unwrap_or(DEFAULT_BITS),
                output: self.output.unwrap_or_default(),
                byte_order: self.byte_order.unwrap_or_default(),
                start: self.start.clone().unwrap_or_default(),
                stop: self.stop.clone().unwrap_or_default(),
                baud: DEFAULT_BAUD,
            },
        };
        let template = Template::parse(&p.template).map_err(err("template"))?;
        let encoding = Encoding {
            bits: p.bits,
            output: p.output,
            byte_order: p.byte_order,
        };
        encoding.check().map_err(err("bits"))?;
        template
            .check_encoding(&encoding)
            .map_err(err("template"))?;
        let start = Template::parse_literal(&p.start, "the start string").map_err(err("start"))?;
        let stop = Template::parse_literal(&p.stop, "the stop string").map_err(err("stop"))?;
        Ok((template, encoding, start, stop, self.baud.unwrap_or(p.baud)))
    }

    /// Check the settings against the platform.
    pub fn resolve(&self, info: &PlatformInfo) -> Result<Resolved, OutputStringSettingsError> {
        use OutputStringSettingsError as E;
        let n = info.actuators.len();
        let (template, encoding, start, stop, baud) = self.strings(n)?;
        self.check_timing()?;
        let in_template: Vec<Channel> = template.channels().collect();
        let default_maps: Vec<AxisMap>;
        let maps: &[AxisMap] = if self.axes.is_empty() {
            default_maps = default_axes(&in_template);
            &default_maps
        } else {
            &self.axes
        };
        let mut channels: [Option<ChannelMap>; CHANNELS] = [None; CHANNELS];
        let mut claims = Claims::new(info);
        for m in maps {
            let ch = Channel::from_name(&m.channel).ok_or(E::UnknownChannel(m.channel.clone()))?;
            if channels[ch.index()].is_some() {
                return Err(E::ChannelTwice(m.channel.clone()));
            }
            if !in_template.contains(&ch) {
                return Err(E::NotInTemplate(m.channel.clone()));
            }
            if !(m.dead_band.is_finite() && (0.0..1.0).contains(&m.dead_band)) {
                return Err(E::DeadBand {
                    channel: m.channel.clone(),
                    value: m.dead_band,
                });
            }
            let meaning = match (m.actuator, m.pose) {
                (Some(k), None) => claims.actuator(m, k)?,
                (None, Some(axis)) => claims.pose(m, axis)?,
                _ => return Err(E::Meaning(m.channel.clone())),
            };
            channels[ch.index()] = Some(ChannelMap {
                meaning,
                reverse: m.reverse,
                dead_band: m.dead_band,
            });
        }
        if claims.any_pose && claims.any_actuator {
            return Err(E::Mixed);
        }
        if let Some(c) = in_template.iter().find(|c| channels[c.index()].is_none()) {
            if self.axes.is_empty() && c.index() < 6 {
                return Err(E::NoActuator {
                    channel: c.to_string(),
                    actuator: c.index() + 1,
                    count: n,
                });
            }
            return Err(E::Unmapped(c.to_string()));
        }
        Ok(Resolved {
            template,
            encoding,
            start,
            stop,
            baud,
            channels,
            pose: claims.any_pose,
        })
    }

    /// `period_ms` finite and positive, `watchdog_ms` not zero.
    fn check_timing(&self) -> Result<(), OutputStringSettingsError> {
        use OutputStringSettingsError as E;
        if !(self.period_ms.is_finite() && self.period_ms > 0.0) {
            return Err(E::NotPositive {
                key: "period_ms",
                value: self.period_ms,
            });
        }
        if self.watchdog_ms == 0 {
            return Err(E::NotPositive {
                key: "watchdog_ms",
                value: 0.0,
            });
        }
        Ok(())
    }
}

/// The maps when the settings give no `[[axes]]`: channel `a`..`f` drives actuator 1..6 over
/// its whole travel.
fn default_axes(in_template: &[Channel]) -> Vec<AxisMap> {
    in_template
        .iter()
        .filter(|c| c.index() < 6)
        .map(|c| AxisMap {
            channel: c.to_string(),
            actuator: Some(c.index() + 1),
            pose: None,
            ends: None,
            range: None,
            reverse: false,
            dead_band: 0.0,
        })
        .collect()
}

/// Which channel has claimed each actuator and pose axis so far, while the maps are checked
/// one by one.
struct Claims<'a> {
    info: &'a PlatformInfo,
    actuator_of: Vec<Option<String>>,
    pose_of: [Option<String>; 6],
    any_pose: bool,
    any_actuator: bool,
}

impl<'a> Claims<'a> {
    fn new(info: &'a PlatformInfo) -> Self {
        Self {
            info,
            actuator_of: vec![None; info.actuators.len()],
            pose_of: Default::default(),
            any_pose: false,
            any_actuator: false,
        }
    }

    /// Map `m` drives actuator `k` (1-based): it exists, no other channel has it, and the ends
    /// lie within its travel on either side of its home.
    fn actuator(&mut self, m: &AxisMap, k: usize) -> Result<Meaning, OutputStringSettingsError> {
        use OutputStringSettingsError as E;
        let info = self.info;
        let n = info.actuators.len();
        self.any_actuator = true;
        if k == 0 || k > n {
            return Err(E::NoActuator {
                channel: m.channel.clone(),
                actuator: k,
                count: n,
            });
        }
        if let Some(first) = &self.actuator_of[k - 1] {
            return Err(E::ActuatorTwice {
                actuator: k,
                first: first.clone(),
                second: m.channel.clone(),
            });
        }
        self.actuator_of[k - 1] = Some(m.channel.clone());
        let a = &info.actuators[k - 1];
        let home = info.neutral.get(k - 1).copied().unwrap_or(0.0);
        let [lo, hi] = m.ends.unwrap_or([a.min, a.max]);
        if !(lo.is_finite()
            && hi.is_finite()
            && lo < home
            && home < hi
            && lo >= a.min
            && hi <= a.max)
        {
            return Err(E::Ends {
                channel: m.channel.clone(),
                key: "ends",
                lo,
                hi,
                home,
                min: a.min,
                max: a.max,
            });
        }
        Ok(Meaning::Actuator {
            index: k - 1,
            ends: [lo, home, hi],
        })
    }

    /// Map `m` drives pose axis `axis`: the platform moves in it, no other channel has it, and
    /// the range holds zero inside.
    fn pose(&mut self, m: &AxisMap, axis: PoseAxis) -> Result<Meaning, OutputStringSettingsError> {
        use OutputStringSettingsError as E;
        self.any_pose = true;
        let i = axis.index();
        if !self.info.free_axes[i] {
            return Err(E::NotFree {
                channel: m.channel.clone(),
                axis: axis.name(),
            });
        }
        if let Some(first) = &self.pose_of[i] {
            return Err(E::PoseTwice {
                axis: axis.name(),
                first: first.clone(),
                second: m.channel.clone(),
            });
        }
        self.pose_of[i] = Some(m.channel.clone());
        let [lo, hi] = m.range.unwrap_or(self.info.reach[i]);
        if !(lo.is_finite() && hi.is_finite() && lo < 0.0 && 0.0 < hi) {
            return Err(E::Ends {
                channel: m.channel.clone(),
                key: "range",
                lo,
                hi,
                home: 0.0,
                min: f64::NEG_INFINITY,
                max: f64::INFINITY,
            });
        }
        Ok(Meaning::Pose {
            index: i,
            range: [lo, hi],
        })
    }
}

impl Resolved {
    /// True when a byte stream can be framed (the template has a literal).
    pub fn frames_streams(&self) -> bool {
        self.template.has_literal()
    }

    /// The frame a host sends for "every axis at centre".
    pub fn centre_frame(&self) -> Vec<u8> {
        self.template.encode(&self.encoding, &[0.0; CHANNELS])
    }

    /// The template's first literal byte, where frames start (None: it starts with a value).
    pub fn first_byte(&self) -> Option<u8> {
        match self.template.segments().first() {
            Some(Segment::Literal(b)) => b.first().copied(),
            _ => None,
        }
    }
}
