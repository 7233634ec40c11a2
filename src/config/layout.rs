//! The platform file key for key, one layout per kind of actuator: what serde reads and writes.
//!
//! `[actuators] kind` is read first (absent: rotary) and picks the layout the whole file is
//! then read with, from the parsed tree (which keeps every value's place, so that every error
//! keeps its line). A key of the
//! other kind (`lead` in a rotary `[actuators]`, `[crank]` in a linear file, `pivot` in a
//! linear leg) is an unknown key of this layout: serde's error names it, its line, and the keys
//! that were expected.
//!
//! (An internally tagged enum would read the tag and the rest in one pass, but serde buffers the
//! table to do it and the errors inside it lose their line.)

use serde::{Deserialize, Serialize};
use toml::de::{DeTable, Deserializer};
use toml::Spanned;

use super::cueing::CueingSection;
use super::validate::Validator;
use super::{
    BodySection, ConfigError, ControllerSection, CrankSection, GuideSection, LinearActuators,
    LinearGeometry, LinearMachine, Machine, ParkSection, PartSection, PlatformFile,
    PlatformSection, RotaryActuators, RotaryGeometry, RotaryMachine, SensorSection,
    SimulationSection,
};

/// `[actuators] kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
enum ActuatorKind {
    #[default]
    Rotary,
    Linear,
}

/// Only `[actuators] kind`; every other key is left for the layout. (A file without
/// `[actuators]` fails here, as it would in either layout.)
#[derive(Deserialize)]
struct KindProbe {
    actuators: KindOnly,
}

#[derive(Deserialize)]
#[serde(expecting = "the [actuators] table")]
struct KindOnly {
    #[serde(default)]
    kind: ActuatorKind,
}

/// A file with rotary actuators.
#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RotaryLayout {
    #[serde(default)]
    platform: PlatformSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    park: Option<ParkSection>,
    geometry: RotaryGeometry,
    plate: BodySection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    crank: Option<CrankSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    guide: Option<GuideSection>,
    actuators: RotaryActuators,
    controller: ControllerSection,
    #[serde(default)]
    simulation: SimulationSection,
    #[serde(default)]
    sensor: SensorSection,
    #[serde(default)]
    cueing: CueingSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    server: Option<toml::Value>,
}

/// A file with linear actuators.
#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct LinearLayout {
    #[serde(default)]
    platform: PlatformSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    park: Option<ParkSection>,
    geometry: LinearGeometry,
    plate: BodySection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cylinder: Option<PartSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    piston: Option<PartSection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    guide: Option<GuideSection>,
    actuators: LinearActuators,
    controller: ControllerSection,
    #[serde(default)]
    simulation: SimulationSection,
    #[serde(default)]
    sensor: SensorSection,
    #[serde(default)]
    cueing: CueingSection,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    server: Option<toml::Value>,
}

impl RotaryLayout {
    fn into_file(self, v: &Validator) -> Result<PlatformFile, ConfigError> {
        let crank = self
            .crank
            .ok_or_else(|| v.missing("crank", "a [crank] table (mass, com_fraction, inertia)"))?;
        Ok(PlatformFile {
            platform: self.platform,
            park: self.park,
            plate: self.plate,
            guide: self.guide,
            machine: Machine::Rotary(RotaryMachine {
                geometry: self.geometry,
                crank,
                actuators: self.actuators,
            }),
            controller: self.controller,
            simulation: self.simulation,
            sensor: self.sensor,
            cueing: self.cueing,
            server: self.server,
        })
    }
}

impl LinearLayout {
    fn into_file(self, v: &Validator) -> Result<PlatformFile, ConfigError> {
        let cylinder = self.cylinder.ok_or_else(|| {
            v.missing(
                "cylinder",
                "a [cylinder] table (mass, com, transverse_inertia, axial_inertia of each actuator's lower part)",
            )
        })?;
        let piston = self.piston.ok_or_else(|| {
            v.missing(
                "piston",
                "a [piston] table (mass, com, transverse_inertia, axial_inertia of each actuator's upper part)",
            )
        })?;
        Ok(PlatformFile {
            platform: self.platform,
            park: self.park,
            plate: self.plate,
            guide: self.guide,
            machine: Machine::Linear(LinearMachine {
                geometry: self.geometry,
                cylinder,
                piston,
                actuators: self.actuators,
            }),
            controller: self.controller,
            simulation: self.simulation,
            sensor: self.sensor,
            cueing: self.cueing,
            server: self.server,
        })
    }
}

/// Read a platform file from its parsed text (the tree keeps every value's place, so errors
/// keep their line).
pub(super) fn from_doc(
    doc: Spanned<DeTable<'_>>,
    v: &Validator,
) -> Result<PlatformFile, ConfigError> {
    let parse_error = |e: toml::de::Error| v.toml_error(&e);
    let probe = KindProbe::deserialize(Deserializer::from(doc.clone())).map_err(parse_error)?;
    let doc = Deserializer::from(doc);
    match probe.actuators.kind {
        ActuatorKind::Rotary => RotaryLayout::deserialize(doc)
            .map_err(parse_error)?
            .into_file(v),
        ActuatorKind::Linear => LinearLayout::deserialize(doc)
            .map_err(parse_error)?
            .into_file(v),
    }
}

/// Read a platform file from a TOML tree.
pub(super) fn from_value(value: toml::Value, v: &Validator) -> Result<PlatformFile, ConfigError> {
    let parse_error = |e: toml::de::Error| v.toml_error(&e);
    let probe: KindProbe = value.clone().try_into().map_err(parse_error)?;
    match probe.actuators.kind {
        ActuatorKind::Rotary => value
            .try_into::<RotaryLayout>()
            .map_err(parse_error)?
            .into_file(v),
        ActuatorKind::Linear => value
            .try_into::<LinearLayout>()
            .map_err(parse_error)?
            .into_file(v),
    }
}

/// The file as a TOML tree, in its kind's layout.
pub(super) fn to_value(f: &PlatformFile) -> Result<toml::Value, toml::ser::Error> {
    let f = f.clone();
    match f.machine {
        Machine::Rotary(m) => toml::Value::try_from(RotaryLayout {
            platform: f.platform,
            park: f.park,
            geometry: m.geometry,
            plate: f.plate,
            crank: Some(m.crank),
            guide: f.guide,
            actuators: m.actuators,
            controller: f.controller,
            simulation: f.simulation,
            sensor: f.sensor,
            cueing: f.cueing,
            server: f.server,
        }),
        Machine::Linear(m) => toml::Value::try_from(LinearLayout {
            platform: f.platform,
            park: f.park,
            geometry: m.geometry,
            plate: f.plate,
            cylinder: Some(m.cylinder),
            piston: Some(m.piston),
            guide: f.guide,
            actuators: m.actuators,
            controller: f.controller,
            simulation: f.simulation,
            sensor: f.sensor,
            cueing: f.cueing,
            server: f.server,
        }),
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{self, builtin, ConfigError};

    #[test]
    fn kind_rotary_written_or_left_out_is_the_same_platform() {
        let implicit = config::parse(builtin::T1R2, "t1r2").unwrap();
        let text = builtin::T1R2.replace("[actuators]\n", "[actuators]\nkind = \"rotary\"\n");
        assert_ne!(text, builtin::T1R2);
        let explicit = config::parse(&text, "t1r2").unwrap();
        assert_eq!(implicit.kinematics, explicit.kinematics);
        assert_eq!(implicit.drive(), explicit.drive());
    }

    #[test]
    fn a_tree_with_a_key_of_the_other_kind_is_refused_naming_it() {
        let p = config::parse(builtin::T1R2, "t1r2").unwrap();
        let mut tree = p.file.to_value().unwrap();
        tree["actuators"]
            .as_table_mut()
            .unwrap()
            .insert("lead".into(), toml::Value::Float(0.01));
        let err = config::from_value(tree.clone(), "tree").unwrap_err();
        assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
        assert!(err.to_string().contains("unknown field `lead`"), "{err}");
        // The same tree read as linear: now a crank key is the unknown one (the first in the
        // tree's order).
        tree["actuators"]
            .as_table_mut()
            .unwrap()
            .insert("kind".into(), toml::Value::String("linear".into()));
        let err = config::from_value(tree, "tree").unwrap_err().to_string();
        assert!(
            err.starts_with("tree: unknown field `encoder_bits`, expected one of `kind`"),
            "{err}"
        );
    }

    #[test]
    fn a_file_without_actuators_is_refused_as_before() {
        let start = builtin::T3R3.find("[actuators]").unwrap();
        let end = builtin::T3R3.find("[controller]").unwrap();
        let text = format!("{}{}", &builtin::T3R3[..start], &builtin::T3R3[end..]);
        let err = config::parse(&text, "a.toml").unwrap_err().to_string();
        assert!(err.contains("missing field `actuators`"), "{err}");
    }
}
