//! The `output-string` dialect: the generic controller that takes a motion program's *output
//! string* (SimTools, FlyPT Mover, SimHub) over a serial line, TCP or UDP, as the Arduino,
//! AASD-servo and ESP32 controllers of DIY and small commercial rigs do. The specification is
//! `protocol/output-string.md`; the conformance vectors are in `protocol/vectors/output-string/`.
//!
//! - [`template`]: the template parser ([`Template`]) and the value encoding ([`Encoding`]).
//! - [`decode`]: framing with resynchronisation ([`Framer`]).
//! - [`OutputStringSettings`] (serde, unknown keys refused), its [`Preset`]s and axis maps,
//!   resolved against the platform into [`Resolved`].
//! - [`OutputStringDialect`]: the controller state machine behind [`crate::Dialect`]; [`Rule`]:
//!   its host conformance rules.
//! - `fuzzing` (feature `testkit`): the fuzz target's body, its fixture and seeds.

pub mod decode;
mod dialect;
#[cfg(feature = "testkit")]
pub mod fuzzing;
mod settings;
pub mod template;

pub use decode::{Framer, Item};
pub use dialect::{
    channel_names, FrameTiming, OutputStringCounters, OutputStringDialect, Rule, State,
    GAP_PERIODS, MAX_PEERS,
};
pub use settings::{
    AxisMap, BeforeStart, BeyondRange, ChannelMap, Meaning, OutputStringSettings,
    OutputStringSettingsError, PoseAxis, Preset, PresetStrings, Resolved, WatchdogAction,
    DEFAULT_BAUD, DEFAULT_BITS, POSE_AXIS_NAMES,
};
pub use template::{
    ByteOrder, Channel, Encoding, OutputType, Segment, Template, TemplateError, CHANNELS, MAX_BITS,
    MIN_BITS,
};
