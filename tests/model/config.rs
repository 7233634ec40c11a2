//! Platform files: the shipped ones load, bad ones are refused with the file, line and key.

use crate::common;
use common::*;

use vmp::config;

#[test]
fn every_shipped_config_loads_and_checks() {
    let mut n = 0;
    for entry in std::fs::read_dir(root().join("config")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let out = run_ok(&["check", path.to_str().unwrap()]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("OK"), "{}: {text}", path.display());
        assert!(text.contains("reach from home"), "{text}");
        n += 1;
    }
    assert!(n >= 2);
}

#[test]
fn check_prints_dof_actuators_and_reach() {
    let out = run_ok(&["check", root().join("config/t3r3.toml").to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("6 DoF"), "{text}");
    assert!(text.contains("6 rotary actuators"), "{text}");
    // yaw reach ±32.4° (docs/reference-platforms.md)
    assert!(text.contains("yaw    -32.4"), "{text}");
    let out = run_ok(&["check", root().join("config/t1r2.toml").to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("3 DoF (z, roll, pitch)"), "{text}");
}

#[test]
fn an_unknown_key_is_rejected_naming_it_and_its_line() {
    let text = config::builtin::T3R3.replace("kd = 100.0", "kd = 100.0\nkf = 3.0");
    let err = config::parse(&text, "bad.toml").unwrap_err().to_string();
    assert!(err.contains("bad.toml"), "{err}");
    assert!(err.contains("kf"), "{err}");
    let line = text.lines().position(|l| l.starts_with("kf")).unwrap() + 1;
    assert!(err.starts_with(&format!("bad.toml:{line}: ")), "{err}");
}

#[test]
fn a_bad_value_names_the_key_line_and_what_was_expected() {
    let text = config::builtin::T1R2.replace("torque_peak = 300.0", "torque_peak = -3.0");
    let err = config::parse(&text, "neg.toml").unwrap_err().to_string();
    let line = text
        .lines()
        .position(|l| l.starts_with("torque_peak"))
        .unwrap()
        + 1;
    assert!(
        err.starts_with(&format!("neg.toml:{line}: `actuators.torque_peak`")),
        "{err}"
    );
    assert!(err.contains("expected a finite number > 0"), "{err}");

    let text = config::builtin::T1R2.replace("home_height = 0.50 ", "home_height = 0.55 ");
    let err = config::parse(&text, "h.toml").unwrap_err().to_string();
    assert!(
        err.contains("geometry.home_height") && err.contains("0.5000000000"),
        "{err}"
    );

    let text = config::builtin::T1R2.replace("mass = 150.0", "mass = \"heavy\"");
    let err = config::parse(&text, "s.toml").unwrap_err().to_string();
    let line = text.lines().position(|l| l.contains("\"heavy\"")).unwrap() + 1;
    assert!(
        err.starts_with(&format!("s.toml:{line}: invalid type")),
        "{err}"
    );

    let text =
        config::builtin::T3R3.replace("inertia = [16.0, 18.0, 14.0]", "inertia = [1.0, 18.0, 1.0]");
    let err = config::parse(&text, "i.toml").unwrap_err().to_string();
    assert!(
        err.contains("plate.inertia") && err.contains("not a physical inertia"),
        "{err}"
    );
}

#[test]
fn a_missing_file_is_a_clear_error() {
    let out = vmp()
        .args(["check", "/nonexistent/p.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/p.toml: cannot read: No such file"),
        "{err}"
    );
}

#[test]
fn the_container_config_is_the_default_on_every_interface() {
    // config/container.toml (the image's command) differs from config/server-default.toml only
    // in its listen addresses (the live view's included): 0.0.0.0, so that a published port
    // reaches it.
    let container = std::fs::read_to_string(root().join("config/container.toml")).unwrap();
    let default = std::fs::read_to_string(root().join("config/server-default.toml")).unwrap();
    let strip = |s: &str| {
        s.lines()
            .filter(|l| {
                !l.starts_with('#')
                    && !l.starts_with("udp =")
                    && !l.starts_with("tcp =")
                    && !l.starts_with("http =")
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&container), strip(&default));
    assert!(container.contains("udp = [\"0.0.0.0:7400\"]"));
    assert!(container.contains("tcp = [\"0.0.0.0:7400\"]"));
    assert!(container.contains("http = \"0.0.0.0:7480\""));
    let a = config::parse(&container, "container").unwrap().file;
    let b = config::parse(config::builtin::T3R3, "t3r3").unwrap().file;
    assert_eq!(a.plate.mass, b.plate.mass);
}

#[test]
fn the_moog_platform_is_served_with_the_moog_dialect_on_udp_991() {
    let path = root().join("config/moog-6dof2000e.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let s = vmp::config::ServerSettings::from_platform_toml(&text, "moog-6dof2000e.toml").unwrap();
    assert_eq!(s.dialect.name(), "moog-6dof2000e");
    assert_eq!(s.udp.len(), 1);
    assert_eq!(s.udp[0].port(), 991);
    assert!(s.tcp.is_empty());
}

/// `[park] heave` must be reachable straight down from home; the error names the key, its
/// line and the actuator that cannot get there. The shipped Moog base parks at the bottom of
/// the published heave stroke; a file without `[park]` parks as before.
#[test]
fn a_park_heave_beyond_the_reach_is_refused_naming_it() {
    let moog = config::parse(config::builtin::MOOG_6DOF2000E, "moog").unwrap();
    assert_eq!(moog.file.park.map(|p| p.heave), Some(-0.2286));
    let t3r3 = config::parse(config::builtin::T3R3, "t3r3").unwrap();
    assert!(t3r3.file.park.is_none());
    for (heave, why) in [("-0.5", "cannot park 0.5000 m below home"), ("0.1", "≤ 0")] {
        let text = format!("[park]\nheave = {heave}\n\n{}", config::builtin::T3R3);
        let err = config::parse(&text, "p.toml").unwrap_err().to_string();
        assert!(err.starts_with("p.toml:2: `park.heave`"), "{err}");
        assert!(err.contains(why), "{err}");
    }
    let text = format!("[park]\nheave = -0.1\nat = 1\n\n{}", config::builtin::T3R3);
    let err = config::parse(&text, "p.toml").unwrap_err().to_string();
    assert!(err.contains("unknown field `at`"), "{err}");
}

/// The reference platforms keep exactly the controller `docs/reference-platforms.md` defines:
/// no anti-windup beyond the integral clamp, no derivative filter. The seat mover uses both.
#[test]
fn reference_platforms_keep_the_reference_controller() {
    use vmp::config::AntiWindup;
    for (text, name) in [
        (config::builtin::T1R2, "t1r2"),
        (config::builtin::T3R3, "t3r3"),
    ] {
        let c = config::parse(text, name).unwrap().file.controller;
        assert_eq!(c.anti_windup, AntiWindup::None, "{name}");
        assert_eq!(c.derivative_filter_s, 0.0, "{name}");
    }
    let seat = config::load(&root().join("config/smc3-2dof.toml")).unwrap();
    assert_eq!(seat.file.controller.anti_windup, AntiWindup::Conditional);
    assert!(seat.file.controller.derivative_filter_s > 0.0);
    let text = config::builtin::T1R2.replace("kd = 100.0", "kd = 100.0\nanti_windup = \"clamp\"");
    let err = config::parse(&text, "a.toml").unwrap_err().to_string();
    assert!(
        err.contains("anti_windup") || err.contains("unknown variant"),
        "{err}"
    );
    let text =
        config::builtin::T1R2.replace("kd = 100.0", "kd = 100.0\nderivative_filter_s = -1.0");
    let err = config::parse(&text, "f.toml").unwrap_err().to_string();
    assert!(err.contains("controller.derivative_filter_s"), "{err}");
}

/// `vmp check` prints, for each shipped output-string file, the exact bytes a host sends for
/// "every axis at centre" (written out here from the format: 511 at 10 bits, 32767 at 16).
#[test]
fn check_prints_the_centre_frame_of_every_output_string_config() {
    for (file, lines) in [
        (
            "output-string-2dof.toml",
            vec![
                "  output string: [A<Axis1a>][B<Axis2a>]  (10-bit binary, 500000 baud)",
                "  every axis at centre (10 bytes): 5b 41 01 ff 5d 5b 42 01 ff 5d",
                "    as text: [A<1><255>][B<1><255>]",
            ],
        ),
        (
            "t3r3-flypt.toml",
            vec![
                "  output string: <255><255>F1<Axis1a>2<Axis2a>3<Axis3a>4<Axis4a>5<Axis5a>6<Axis6a>!  (16-bit binary, 115200 baud)",
                "  every axis at centre (22 bytes): ff ff 46 31 7f ff 32 7f ff 33 7f ff 34 7f ff 35 7f ff 36 7f ff 21",
                "  start string: ff ff 53 (<255><255>S)",
                "  stop string: ff ff 45 (<255><255>E)",
            ],
        ),
        (
            "t3r3-nullcat.toml",
            vec![
                "  every axis at centre (44 bytes): 4e 55 4c 4c 43 41 54 2c 33 32 37 36 37 2c 33 32 37 36 37 2c 33 32 37 36 37 2c 33 32 37 36 37 2c 33 32 37 36 37 2c 33 32 37 36 37 0a",
                "    as text: NULLCAT,32767,32767,32767,32767,32767,32767<10>",
            ],
        ),
    ] {
        let out = run_ok(&["check", root().join("config").join(file).to_str().unwrap()]);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("the output-string dialect"), "{file}: {text}");
        for l in lines {
            assert!(text.lines().any(|x| x == l), "{file}: no line {l:?} in\n{text}");
        }
    }
}

/// An output-string `[server]` that does not fit is refused on loading, naming the key and why:
/// a template without literals on a byte stream, an actuator the platform does not have.
#[test]
fn a_bad_output_string_server_is_refused_naming_it() {
    for (server, why) in [
        (
            "[server]\ndialect = \"output-string\"\n[server.output_string]\npreset = \"esp32-6dof\"\n",
            "cannot be framed",
        ),
        (
            "[server]\ndialect = \"output-string\"\ntcp = []\n[server.output_string]\ntemplate = \"[A<Axis7a>]\"\n",
            "unknown token `<Axis7a>` at column 3",
        ),
        (
            "[server]\ndialect = \"output-string\"\n[server.output_string]\ntemplate = \"A<Axis1a>B<Axis2a>C\"\nbits = 40\n",
            "bits must be within 7…32",
        ),
    ] {
        let text = format!("{}\n{server}", config::builtin::T3R3);
        let err = config::parse(&text, "s.toml").unwrap_err().to_string();
        assert!(err.contains("output_string") && err.contains(why), "{err}");
    }
    let ok = format!(
        "{}\n[server]\ndialect = \"output-string\"\nudp = [\"127.0.0.1:0\"]\ntcp = []\n[server.output_string]\npreset = \"esp32-6dof\"\n",
        config::builtin::T3R3
    );
    let p = config::parse(&ok, "s.toml").unwrap();
    assert_eq!(p.server.dialect.name(), "output-string");
}
