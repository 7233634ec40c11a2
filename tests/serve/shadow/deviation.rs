//! The comparison: ~0 deviation against an unmodified daemon, a clear one against a daemon
//! whose payload mass differs from the shadow's file; the recordings read by `vmp compare`,
//! `vmp fit` and `vmp view`.

use std::path::Path;
use std::time::{Duration, Instant};

use vmp::client::moog::MoogHost;
use vmp::client::vmp::VmpHost;
use vmp_protocol::moog::Mcw;
use vmp_protocol::vmp::wire::Message;

use super::{moog_config, read_report, vmp_config, worst_pct, Proc};
use crate::serve_common::{pace, tmpdir};

/// How long the real daemon runs before the shadow starts, s (and the model's boot time).
pub(super) const BOOT_S: u64 = 2;

/// Every axis moving, each at its own frequency (Hz) and amplitude (m, rad): no channel is
/// nearly flat (a channel's NRMSE is over its own range).
fn motion(t: f64) -> [f64; 6] {
    const F: [f64; 6] = [0.5, 0.6, 0.7, 0.55, 0.65, 0.45];
    const A: [f64; 6] = [0.04, 0.04, 0.04, 0.05, 0.05, 0.06];
    std::array::from_fn(|i| A[i] * (t * F[i] * std::f64::consts::TAU).sin())
}

/// A Moog host through the shadow: engage, then 3 s of motion on every axis.
pub(super) fn drive_moog(addr: std::net::SocketAddr) {
    use vmp_protocol::moog::frame::vmp_to_moog;
    let host = MoogHost::with_timeout(addr, Duration::from_millis(500)).expect("host");
    host.engage(60.0).expect("ENGAGED through the shadow");
    let neutral_heave = f64::from(host.neutral()[2]);
    let t0 = Instant::now();
    for k in 0..180u64 {
        let v = vmp_to_moog(&motion(k as f64 / 60.0), neutral_heave).map(|x| x as f32);
        let _ = host.exchange(Mcw::NewPosition, v).expect("exchange");
        pace(t0, k, 60.0);
    }
}

/// `vmp serve` with `real_cfg` as the real controller on `transports`, the shadow on
/// `model_cfg` in front of it recording `NAME.csv` and reporting `NAME.json`, and `drive` as
/// the host on the shadow's UDP address; returns the report and the shadow's stdout.
fn session(
    dir: &Path,
    (real_cfg, model_cfg): (&Path, &Path),
    name: &str,
    transports: &[&str],
    drive: fn(std::net::SocketAddr),
) -> (serde_json::Value, String) {
    let daemon = Proc::serve(real_cfg, transports);
    // The machine powers up and settles parked; the shadow's model does the same before it
    // starts (`--model-boot`): a settled park is the same state however long ago it began.
    std::thread::sleep(Duration::from_secs(BOOT_S));
    let rec = dir.join(format!("{name}.csv"));
    let rep = dir.join(format!("{name}.json"));
    let shadow = Proc::shadow(
        model_cfg,
        &daemon.udp.expect("udp").to_string(),
        &[
            "--listen",
            "127.0.0.1:0",
            "--record",
            rec.to_str().expect("utf-8"),
            "--report",
            rep.to_str().expect("utf-8"),
            "--model-boot",
            &BOOT_S.to_string(),
        ],
        transports,
    );
    drive(shadow.udp.expect("udp"));
    let (status, out, err) = shadow.stop();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    (read_report(&rep), out)
}

/// A Moog base (`real_cfg`) through the shadow on `model_cfg`: the report and the stdout.
pub(crate) fn moog_session(
    dir: &Path,
    real_cfg: &Path,
    model_cfg: &Path,
) -> (serde_json::Value, String) {
    session(dir, (real_cfg, model_cfg), "moog", &["udp"], drive_moog)
}

#[test]
fn moog_shadow_of_an_unmodified_base_shows_no_deviation_and_of_a_heavier_one_a_clear_one() {
    let dir = tmpdir("shadow-moog-deviation");
    let model = moog_config(&dir, "moog.toml", None);
    let (same, out) = moog_session(&dir, &model, &model);
    let same_pct = worst_pct(&same);
    eprintln!("unmodified: worst {same_pct} %; {}", same["worst_channel"]);
    assert!(same_pct < 1.0, "{same:#}");
    assert_eq!(same["silent"], false, "{same:#}");
    assert_eq!(same["relay"]["queue_drops"], 0);
    assert!(same["rows"].as_u64().unwrap_or(0) > 150, "{same:#}");
    // The `vmp compare` table on stdout.
    assert!(out.contains("NRMSE %") && out.contains("worst:"), "{out}");
    check_recording_reads(&dir.join("moog.csv"), &model, "x");

    let heavy = moog_config(&dir, "moog-heavy.toml", Some(1100.0));
    let (diff, _) = moog_session(&dir, &heavy, &model);
    let diff_pct = worst_pct(&diff);
    eprintln!(
        "payload +500 kg: worst {diff_pct} %; {}",
        diff["worst_channel"]
    );
    assert!(
        diff_pct > 3.0 * same_pct && diff_pct > 0.5,
        "unmodified {same_pct} %, heavier {diff_pct} %: {diff:#}"
    );
}

/// The worst NRMSE % among the report's channels whose names start with one of `prefixes`.
pub(super) fn worst_of(report: &serde_json::Value, prefixes: &[&str]) -> f64 {
    report["compare"]["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .filter(|c| {
            let n = c["name"].as_str().unwrap_or("");
            prefixes.iter().any(|p| n.starts_with(p))
        })
        .filter_map(|c| c["nrmse_pct"].as_f64())
        .fold(0.0, f64::max)
}

/// `vmp compare`, `vmp fit` and `vmp view` read a shadow recording and its model file.
pub(super) fn check_recording_reads(rec: &Path, config: &Path, channel: &str) {
    let model = rec.with_file_name(format!(
        "{}.model.csv",
        rec.file_stem().expect("stem").to_string_lossy()
    ));
    let r = crate::common::Table::read(rec);
    let m = crate::common::Table::read(&model);
    assert_eq!(r.names, m.names);
    assert_eq!(r.names[0], "t");
    assert!(r.names.iter().any(|n| n == channel), "{:?}", r.names);
    assert_eq!(r.rows.len(), m.rows.len());
    assert!(
        r.rows.iter().zip(&m.rows).all(|(a, b)| a[0] == b[0]),
        "same t"
    );
    assert!(r.rows.iter().flatten().all(|v| v.is_finite()));

    let cmp = crate::serve_common::vmp()
        .args(["compare"])
        .arg(rec)
        .arg(&model)
        .output()
        .expect("vmp compare runs");
    assert!(
        cmp.status.success(),
        "{}",
        String::from_utf8_lossy(&cmp.stderr)
    );
    let table = String::from_utf8_lossy(&cmp.stdout);
    assert!(table.contains(channel), "{table}");

    // The fit reads it: with no iteration it scores the file and fits nothing (exit 1, not the
    // error status 2).
    let fit = crate::serve_common::vmp()
        .args(["fit", "--config"])
        .arg(config)
        .arg("--recording")
        .arg(rec)
        .args(["--free", "plate.mass", "--max-iterations", "0"])
        .output()
        .expect("vmp fit runs");
    let ferr = String::from_utf8_lossy(&fit.stderr);
    let fout = String::from_utf8_lossy(&fit.stdout);
    // A host that missed its pace on a loaded machine leaves a gap the fit refuses (a step
    // over 3 × the median): that refusal names a line of the file, so the file was read
    // through to there; anything else must be a scored fit.
    if fit.status.code() == Some(2) {
        assert!(ferr.contains("a gap in time"), "{ferr}{fout}");
    } else {
        assert!(
            fout.contains(channel) || ferr.contains(channel),
            "{ferr}{fout}"
        );
    }

    let platform = vmp::config::load(config).expect("config");
    for f in [rec, model.as_path()] {
        let v = vmp::web::replay::Recording::read(f, &platform).expect("vmp view reads it");
        assert!(v.frames > 10, "{}", v.frames);
        check_replay_channels(&v, &r.names);
    }
}

/// What `vmp view` replays of a shadow recording with the columns `names`: a channel the file
/// lacks is absent (null), never zeros or the targets; the positions drawn are the measured
/// ones where the file has them, else (Moog: the pose only) the pose's inverse kinematics.
fn check_replay_channels(v: &vmp::web::replay::Recording, names: &[String]) {
    let has = |c: &str| names.iter().any(|n| n == c);
    let json: serde_json::Value = serde_json::from_str(&v.to_json()).expect("json");
    let ch = &json["channels"];
    let (measured, pose) = (has("thetam1"), has("x"));
    let file_or_absent = |b: bool| if b { "file" } else { "absent" };
    assert!(!has("theta1"), "a shadow recording has no true positions");
    let theta = if measured { "measured" } else { "pose" };
    assert_eq!(ch["theta"], theta, "{ch}");
    assert_eq!(ch["measured"], file_or_absent(measured), "{ch}");
    assert_eq!(ch["effort"], file_or_absent(has("tau1")), "{ch}");
    assert_eq!(ch["speed"], file_or_absent(has("omega1")), "{ch}");
    assert_eq!(ch["pose"], if pose { "file" } else { "measured" }, "{ch}");
    // No shadow recording has the flags, the IMU or the host columns.
    for k in ["flags", "imu", "host"] {
        assert_eq!(ch[k], "absent", "{k}: {ch}");
    }
    for (k, present) in [
        ("measured", measured),
        ("effort", has("tau1")),
        ("speed", has("omega1")),
        ("flags", false),
        ("specific_force", false),
        ("angular_velocity", false),
        ("host_kind", false),
        ("host_count", false),
    ] {
        assert_eq!(json[k].is_array(), present, "`{k}`: {}", json[k]);
        assert_eq!(json[k].is_null(), !present, "`{k}`");
    }
    let n = v.n;
    let frames = v.frames;
    // What is drawn is never the targets: the measured positions, or the pose's lengths,
    // which lag the demand while the platform moves.
    let same_as_target = (0..frames)
        .filter(|&k| (0..n).all(|i| (v.theta[i][k] - v.target[i][k]).abs() < 1e-7))
        .count();
    assert!(
        same_as_target < frames / 2,
        "{same_as_target} of {frames} frames drawn at the targets"
    );
    match &v.measured {
        Some(m) => assert!((0..n).all(|i| m[i] == v.theta[i]), "drawn at the measured"),
        None => assert!(
            v.theta.iter().flatten().all(|q| q.is_finite()),
            "the recorded poses are reachable: every length derived"
        ),
    }
}

/// A vmp host through the shadow over UDP: engage, then 3 s of heave and roll as poses.
pub(super) fn drive_vmp(addr: std::net::SocketAddr) {
    let mut host = VmpHost::with_timeout(addr, Duration::from_millis(500)).expect("host");
    host.engage().expect("engaged through the shadow");
    let t0 = Instant::now();
    for k in 0..300u64 {
        let pose = motion(k as f64 / 100.0).map(|x| 0.5 * x);
        let _ = host.exchange(Message::Pose(pose)).expect("exchange");
        pace(t0, k, 100.0);
    }
}

pub(crate) fn vmp_session(dir: &Path, real_cfg: &Path, model_cfg: &Path) -> serde_json::Value {
    session(
        dir,
        (real_cfg, model_cfg),
        "vmp",
        &["udp", "tcp"],
        drive_vmp,
    )
    .0
}

#[test]
fn vmp_shadow_of_an_unmodified_daemon_shows_no_deviation_and_of_a_heavier_one_a_clear_one() {
    let dir = tmpdir("shadow-vmp-deviation");
    let model = vmp_config(&dir, "t3r3.toml", None);
    let same = vmp_session(&dir, &model, &model);
    let same_pct = worst_pct(&same);
    let same_motion = worst_of(&same, &["thetam", "x", "y", "z", "roll", "pitch", "yaw"]);
    eprintln!(
        "unmodified: worst {same_pct} % ({}), positions and pose {same_motion} %",
        same["worst_channel"]
    );
    // The positions and the pose agree to a fraction of a percent. The torques less well: a
    // command takes effect a tick earlier or later on either side when it lands near a tick
    // (a loaded machine's late ticks on the daemon), and each command is a torque kick.
    assert!(same_motion < 1.0, "{same:#}");
    assert!(same_pct < 20.0, "{same:#}");
    assert_eq!(same["silent"], false);
    check_recording_reads(&dir.join("vmp.csv"), &model, "thetam1");

    let heavy = vmp_config(&dir, "t3r3-heavy.toml", Some(400.0));
    let diff = vmp_session(&dir, &heavy, &model);
    let diff_pct = worst_pct(&diff);
    eprintln!(
        "payload +200 kg: worst {diff_pct} %; {}",
        diff["worst_channel"]
    );
    assert!(
        diff_pct > 3.0 * same_pct && diff_pct > 20.0,
        "unmodified {same_pct} %, heavier {diff_pct} %: {diff:#}"
    );
}

/// A vmp host over TCP, on raw frames: one reply per message.
struct TcpHost {
    s: std::net::TcpStream,
    asm: vmp_protocol::vmp::wire::Reassembler,
    seq: u32,
}

impl TcpHost {
    fn exchange(&mut self, m: Message) -> vmp_protocol::vmp::wire::Frame {
        use std::io::{Read, Write};
        use vmp_protocol::vmp::wire::{self as vw, Reassembled};
        self.seq += 1;
        let bytes = vw::Frame::new(self.seq, u64::from(self.seq), m).emit_framed();
        self.s.write_all(&bytes).expect("write");
        let mut buf = [0u8; 9000];
        loop {
            let n = self.s.read(&mut buf).expect("a reply through the shadow");
            assert!(n > 0, "closed");
            if let Some(Reassembled::Message(m)) = self.asm.push(&buf[..n]).into_iter().last() {
                return vw::parse(&m).expect("a vmp message");
            }
        }
    }
}

#[test]
fn vmp_over_tcp_through_the_shadow_shows_no_deviation() {
    let dir = tmpdir("shadow-vmp-tcp-deviation");
    let cfg = vmp_config(&dir, "t3r3.toml", None);
    let daemon = Proc::serve(&cfg, &["udp", "tcp"]);
    std::thread::sleep(Duration::from_secs(BOOT_S));
    let rep = dir.join("tcp.json");
    let shadow = Proc::shadow(
        &cfg,
        &daemon.tcp.expect("tcp").to_string(),
        &[
            "--listen",
            "127.0.0.1:0",
            "--report",
            rep.to_str().expect("utf-8"),
            "--model-boot",
            &BOOT_S.to_string(),
        ],
        &["udp", "tcp"],
    );
    let s = std::net::TcpStream::connect(shadow.tcp.expect("tcp")).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(5)))
        .expect("timeout");
    s.set_nodelay(true).expect("nodelay");
    let mut host = TcpHost {
        s,
        asm: vmp_protocol::vmp::wire::Reassembler::new(),
        seq: 0,
    };
    host.exchange(Message::Engage);
    super::poll_until_engaged(|m| host.exchange(m));
    let t0 = Instant::now();
    for k in 0..300u64 {
        let pose = motion(k as f64 / 100.0).map(|x| 0.5 * x);
        host.exchange(Message::Pose(pose));
        pace(t0, k, 100.0);
    }
    drop(host);
    let (status, _, err) = shadow.stop();
    assert!(status.success(), "{err}");
    let r = read_report(&rep);
    let motion_pct = worst_of(&r, &["thetam", "x", "y", "z", "roll", "pitch", "yaw"]);
    eprintln!(
        "vmp over TCP: positions and pose {motion_pct} %, {}",
        r["worst_channel"]
    );
    assert!(r["rows"].as_u64().unwrap_or(0) > 250, "{r:#}");
    assert!(motion_pct < 1.0, "{r:#}");
    assert_eq!(r["relay"]["tcp_connections"], 1, "{r:#}");
}
