//! Platform files with linear actuators, and every shipped file: what loads, and how the bad
//! ones are refused (file, line, key, what was expected).

use crate::common;
use common::*;

use vmp::config::{self, ConfigError};
use vmp::kinematics::{Kinematics, LegKind, Legs, LinearLeg};

const MOOG: &str = config::builtin::MOOG_6DOF2000E;

fn linear_legs(k: &Kinematics) -> &[LinearLeg] {
    match k.legs() {
        Legs::Linear(legs) => legs,
        Legs::Rotary(_) => panic!("expected linear legs"),
    }
}

fn line_of(text: &str, starts: &str) -> usize {
    text.lines()
        .position(|l| l.trim_start().starts_with(starts))
        .unwrap_or_else(|| panic!("no line starting {starts}"))
        + 1
}

#[test]
fn every_shipped_config_parses() {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(root().join("config")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let p = config::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!((2..=6).contains(&p.actuator_count()), "{}", path.display());
        names.push(path.file_name().unwrap().to_string_lossy().to_string());
    }
    names.sort();
    assert!(
        names.contains(&"moog-6dof2000e.toml".to_string()),
        "{names:?}"
    );
    assert!(names.len() >= 3, "{names:?}");
}

#[test]
fn the_moog_file_is_linear_and_served_by_its_dialect() {
    let p = config::parse(MOOG, "moog").unwrap();
    assert!(p.is_linear());
    assert_eq!(p.kinematics.kind(), LegKind::Linear);
    // Its [server] table serves it with the Moog dialect (tests/model/config.rs checks the port).
    let server = p.file.server.as_ref().expect("a [server] table");
    assert_eq!(
        server.get("dialect").and_then(|d| d.as_str()),
        Some("moog-6dof2000e")
    );
    let d = p.drive();
    // 2π·0.9·24 N·m / 0.020 m; 418.88 rad/s · 0.020 m / 2π; 1.1e-3 kg·m² · (2π/0.020)².
    assert!((d.effort_peak - 6785.84).abs() < 0.01, "{}", d.effort_peak);
    assert!(
        (d.no_load_speed - 1.33333).abs() < 1e-4,
        "{}",
        d.no_load_speed
    );
    assert!((d.inertia - 108.566).abs() < 1e-3, "{}", d.inertia);
    assert_eq!(d.end_stops, (1.35 - 0.32, 1.35 + 0.32));
}

#[test]
fn check_prints_stroke_force_and_speed() {
    let out = run_ok(&[
        "check",
        root().join("config/moog-6dof2000e.toml").to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("6 linear actuators"), "{text}");
    assert!(
        text.contains("stroke 0.6400 m: 1.0300 … 1.6700 m"),
        "{text}"
    );
    assert!(text.contains("6786 N peak force"), "{text}");
    assert!(text.contains("1.333 m/s no-load speed"), "{text}");
    assert!(text.contains("reach from home"), "{text}");
    assert!(!text.contains("crank"), "{text}");
}

#[test]
fn stroke_as_min_max_or_mid_and_half_are_the_same_platform() {
    let a = config::parse(MOOG, "a").unwrap();
    let text = MOOG
        .replace("mid_length = 1.35 ", "stroke = [1.03, 1.67] ")
        .replace("half_stroke = 0.32 ", "# ");
    let b = config::parse(&text, "b").unwrap();
    assert!((a.kinematics.home_height() - b.kinematics.home_height()).abs() < 1e-12);
    let (qa, qb) = (
        a.kinematics
            .inverse(&[0.1, 0.0, 0.05, 0.0, 0.1, 0.0])
            .unwrap(),
        b.kinematics
            .inverse(&[0.1, 0.0, 0.05, 0.0, 0.1, 0.0])
            .unwrap(),
    );
    for (x, y) in qa.iter().zip(&qb) {
        assert!((x - y).abs() < 1e-12);
    }
}

#[test]
fn legs_listed_one_by_one_match_the_pattern() {
    let a = config::parse(MOOG, "a").unwrap();
    let mut listed = String::new();
    for leg in linear_legs(&a.kinematics) {
        listed.push_str(&format!(
            "[[geometry.legs]]\nbase = [{}, {}, {}]\nanchor = [{}, {}, {}]\n",
            leg.base.x, leg.base.y, leg.base.z, leg.anchor.x, leg.anchor.y, leg.anchor.z
        ));
    }
    let start = MOOG.find("[geometry.pattern]").unwrap();
    let end = MOOG.find("[plate]").unwrap();
    let text = format!("{}{}{}", &MOOG[..start], listed, &MOOG[end..]);
    let b = config::parse(&text, "b").unwrap();
    assert_eq!(a.kinematics.legs(), b.kinematics.legs());
    assert_eq!(a.kinematics.home_height(), b.kinematics.home_height());
}

#[test]
fn a_six_three_layout_is_a_pattern_too() {
    let text = MOOG.replace("plate_half_angle_deg = 10.0", "plate_half_angle_deg = 0.0");
    let p = config::parse(&text, "63").unwrap();
    let legs = linear_legs(&p.kinematics);
    // Legs 1 and 4 (pair 0, s = +1, and pair 1, s = −1) share the plate joint at 60°.
    assert!((legs[0].anchor - legs[3].anchor).norm() < 1e-12);
    assert!(p.kinematics.condition_number(&[0.0; 6]).unwrap() < 100.0);
}

#[test]
fn an_unknown_key_is_rejected_naming_it_and_its_line() {
    let text = MOOG.replace("lead = 0.020 ", "leed = 0.020 ");
    let err = config::parse(&text, "bad.toml").unwrap_err().to_string();
    let line = line_of(&text, "leed");
    assert!(err.contains("bad.toml") && err.contains("leed"), "{err}");
    assert!(err.starts_with(&format!("bad.toml:{line}: ")), "{err}");
    // In a part table too.
    let text = MOOG.replace(
        "axial_inertia = 0.004",
        "axial_inertia = 0.004\ncolour = \"red\"",
    );
    let err = config::parse(&text, "bad.toml").unwrap_err().to_string();
    let line = line_of(&text, "colour");
    assert!(
        err.contains("colour") && err.starts_with(&format!("bad.toml:{line}: ")),
        "{err}"
    );
}

#[test]
fn a_bad_value_names_the_key_its_line_and_what_was_expected() {
    let cases = [
        (
            "efficiency = 0.9",
            "efficiency = 1.5",
            "efficiency",
            "actuators.efficiency",
            "(0, 1]",
        ),
        (
            "lead = 0.020 ",
            "lead = -0.02 ",
            "lead",
            "actuators.lead",
            "(0, 1] m",
        ),
        (
            "half_stroke = 0.32 ",
            "half_stroke = 2.0 ",
            "half_stroke",
            "actuators.half_stroke",
            "half stroke",
        ),
        (
            "axial_inertia = 0.004",
            "axial_inertia = 5.0",
            "axial_inertia = 5.0",
            "piston.axial_inertia",
            "not a physical inertia",
        ),
        (
            "plate_radius = 0.65",
            "plate_radius = 0.0",
            "plate_radius",
            "geometry.pattern.plate_radius",
            "> 0",
        ),
        (
            "base_half_angle_deg = 8.0",
            "base_half_angle_deg = 75.0",
            "base_half_angle_deg",
            "geometry.pattern.base_half_angle_deg",
            "(0, 60)",
        ),
        (
            "encoder_counts = 131072",
            "encoder_counts = 2",
            "encoder_counts",
            "actuators.encoder_counts",
            "counts per motor revolution",
        ),
    ];
    for (from, to, at, key, expected) in cases {
        assert!(MOOG.contains(from), "{from}");
        let text = MOOG.replace(from, to);
        let err = config::parse(&text, "v.toml").unwrap_err();
        assert!(matches!(err, ConfigError::Invalid { .. }), "{err}");
        let err = err.to_string();
        let line = line_of(&text, at);
        assert!(
            err.starts_with(&format!("v.toml:{line}: `{key}`")),
            "{to}: {err}"
        );
        assert!(err.contains(expected), "{to}: {err}");
    }
    // A value of the wrong type: the TOML layer names the line.
    let text = MOOG.replace("lead = 0.020 ", "lead = \"fine\" ");
    let err = config::parse(&text, "t.toml").unwrap_err().to_string();
    assert!(
        err.starts_with(&format!("t.toml:{}: ", line_of(&text, "lead"))),
        "{err}"
    );
    // An unknown actuator kind.
    let text = MOOG.replace("kind = \"linear\"", "kind = \"hydraulic\"");
    let err = config::parse(&text, "k.toml").unwrap_err().to_string();
    assert!(
        err.contains("hydraulic")
            && err.starts_with(&format!("k.toml:{}: ", line_of(&text, "kind"))),
        "{err}"
    );
}

/// A key of the other kind is an unknown key of this kind's layout: the error names the file,
/// the key and its line, and lists the keys this kind has (`also` is one of them).
fn refused_as_unknown(text: &str, origin: &str, key: &str, line: usize, also: &str) {
    let err = config::parse(text, origin).unwrap_err();
    assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
    let err = err.to_string();
    assert!(
        err.starts_with(&format!("{origin}:{line}: unknown field `{key}`, expected")),
        "{err}"
    );
    assert!(err.contains(&format!("`{also}`")), "{err}");
}

#[test]
fn keys_of_the_other_kind_are_refused_with_their_line() {
    // A crank's key in a linear file.
    let text = MOOG.replace("lead = 0.020 ", "lead = 0.020\nreflected_inertia = 0.25\n");
    let line = line_of(&text, "reflected_inertia");
    refused_as_unknown(&text, "x.toml", "reflected_inertia", line, "rotor_inertia");
    // A screw's key in a rotary file.
    let text = config::builtin::T3R3.replace("encoder_bits = 16", "encoder_bits = 16\nlead = 0.01");
    let line = line_of(&text, "lead");
    refused_as_unknown(&text, "y.toml", "lead", line, "reflected_inertia");
    // Rod length on a linear platform.
    let text = MOOG.replace("[geometry]\n", "[geometry]\nrod_length = 1.0\n");
    let line = line_of(&text, "rod_length");
    refused_as_unknown(&text, "z.toml", "rod_length", line, "home_height");
    // A crank table on a linear platform: named, with the table's line.
    let text = MOOG.replace(
        "[actuators]\n",
        "[crank]\nmass = 1.0\ninertia = [0.1, 0.1, 0.1]\n\n[actuators]\n",
    );
    let line = line_of(&text, "[crank]");
    refused_as_unknown(&text, "c.toml", "crank", line, "cylinder");
    // A crank pivot in a linear leg, a base joint in a crank leg.
    let a = config::parse(MOOG, "a").unwrap();
    let leg = &linear_legs(&a.kinematics)[0];
    let listed = format!(
        "[[geometry.legs]]\nbase = [{}, {}, {}]\npivot = [0.3, 0.0, 0.0]\nanchor = [0.1, 0.0, 0.0]\n",
        leg.base.x, leg.base.y, leg.base.z
    );
    let start = MOOG.find("[geometry.pattern]").unwrap();
    let text = format!("{}{listed}{}", &MOOG[..start], &MOOG[start..]);
    let line = line_of(&text, "pivot");
    refused_as_unknown(&text, "l.toml", "pivot", line, "base");
    let text = config::builtin::T1R2.replace(
        "[geometry.pattern]\n",
        "[[geometry.legs]]\npivot = [0.4, 0.0, 0.0]\ndirection = [1.0, 0.0, 0.0]\nbase = [0.4, 0.0, 0.0]\nanchor = [0.5, 0.0, 0.0]\n\n[geometry.pattern]\n",
    );
    let line = line_of(&text, "base");
    refused_as_unknown(&text, "r.toml", "base", line, "pivot");
    // A crank pattern for linear actuators.
    let text = MOOG.replace("type = \"hexapod\"", "type = \"radial\"");
    let err = config::parse(&text, "p.toml").unwrap_err().to_string();
    assert!(
        err.starts_with(&format!(
            "p.toml:{}: unknown variant `radial`, expected `hexapod`",
            line_of(&text, "type = \"radial\"")
        )),
        "{err}"
    );
}

#[test]
fn missing_linear_keys_point_at_their_table() {
    let text = MOOG.replace("lead = 0.020 ", "# ");
    let err = config::parse(&text, "m.toml").unwrap_err().to_string();
    let line = line_of(&text, "[actuators]");
    assert!(
        err.starts_with(&format!("m.toml:{line}: `actuators.lead`: missing")),
        "{err}"
    );
    let text = MOOG.replace("mid_length = 1.35 ", "# ");
    let err = config::parse(&text, "m.toml").unwrap_err().to_string();
    assert!(err.contains("`actuators.mid_length`: missing"), "{err}");
    let start = MOOG.find("[piston]").unwrap();
    let end = MOOG.find("[actuators]").unwrap();
    let text = format!("{}{}", &MOOG[..start], &MOOG[end..]);
    let err = config::parse(&text, "m.toml").unwrap_err().to_string();
    assert!(
        err.contains("`piston`: missing") && err.contains("[piston]"),
        "{err}"
    );
}

#[test]
fn a_home_height_that_is_not_mid_stroke_is_refused() {
    let text = MOOG.replace("[geometry]\n", "[geometry]\nhome_height = 1.2\n");
    let err = config::parse(&text, "h.toml").unwrap_err().to_string();
    assert!(
        err.contains("geometry.home_height") && err.contains("mid-stroke"),
        "{err}"
    );
    assert!(err.contains("1.0579725553"), "{err}");
    let text = MOOG.replace("[geometry]\n", "[geometry]\nhome_height = 1.0579725553\n");
    assert!(config::parse(&text, "h.toml").is_ok());
}

#[test]
fn a_missing_file_is_a_clear_error() {
    let err = config::load(std::path::Path::new("/nonexistent/moog.toml")).unwrap_err();
    assert!(matches!(err, ConfigError::Read { .. }));
    let chain = format!("{:#}", anyhow::Error::from(err));
    assert!(
        chain.contains("/nonexistent/moog.toml: cannot read: No such file"),
        "{chain}"
    );
}

#[test]
fn a_linear_file_round_trips_through_a_toml_tree_as_sweeps_use_it() {
    let p = config::parse(MOOG, "moog").unwrap();
    let mut tree = p.file.to_value().unwrap();
    // The defaults are in the tree, so a sweep can set them.
    assert_eq!(
        tree["actuators"]["encoder_counts"].as_integer(),
        Some(131072)
    );
    assert_eq!(tree["actuators"]["kind"].as_str(), Some("linear"));
    let back = config::from_value(tree.clone(), "tree").unwrap();
    assert_eq!(back.kinematics, p.kinematics);
    assert_eq!(back.drive(), p.drive());
    // A changed lead is a changed drive: half the lead, twice the force, half the speed.
    tree["actuators"]["lead"] = toml::Value::Float(0.010);
    let half = config::from_value(tree, "tree").unwrap();
    assert!((half.drive().effort_peak - 2.0 * p.drive().effort_peak).abs() < 1e-6);
    assert!((half.drive().no_load_speed - 0.5 * p.drive().no_load_speed).abs() < 1e-12);
    // A rotary file gets its crank defaults written in.
    let t = config::parse(config::builtin::T1R2, "t1r2").unwrap();
    let tree = t.file.to_value().unwrap();
    assert!(tree["actuators"].get("end_stops_deg").is_some());
    assert!(tree["actuators"].get("lead").is_none());
}
