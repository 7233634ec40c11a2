//! `vmp view`: a `vmp run` output replayed in the page (play, pause, scrub, speed), the
//! command's errors, and the page of a `vmp shadow` recording (which lacks most channels).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use super::browser::{num, poll, shot, text, CHART_PIXELS, SCENE_PIXELS};
use super::cdp::{browser_or_skip, Browser};
use super::fake::get;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn vmp() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vmp"));
    c.current_dir(root());
    c
}

/// `vmp run` of the T1R2's demanding input (10 s) into a temporary file.
fn t1r2_run(dir: &Path) -> PathBuf {
    let out = dir.join("t1r2.csv");
    let status = vmp()
        .args(["run", "--quiet", "--config", "config/t1r2.toml"])
        .args(["--input", "examples/t1r2_demanding.csv", "--output"])
        .arg(&out)
        .status()
        .expect("vmp run");
    assert!(status.success());
    out
}

/// A running `vmp view`, stopped with SIGTERM when dropped.
struct View {
    child: Child,
    addr: std::net::SocketAddr,
}

impl View {
    fn start(file: &Path, config: &str) -> View {
        let mut child = vmp()
            .arg("view")
            .arg(file)
            .args(["--config", config, "--http", "127.0.0.1:0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("vmp view");
        let mut line = String::new();
        let stdout = child.stdout.take().expect("stdout");
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("announce");
        let addr = line
            .trim()
            .strip_prefix("listening http ")
            .unwrap_or_else(|| panic!("announce: {line:?}"))
            .parse()
            .expect("address");
        View { child, addr }
    }

    /// SIGTERM; the exit status.
    fn stop(mut self) -> std::process::ExitStatus {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let status = self.child.wait().expect("wait");
        std::mem::forget(self);
        status
    }
}

impl Drop for View {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// JavaScript: what the page says besides its canvases: the charts' notes (a chart with
/// nothing to draw) and captions (what of a chart is not in the file), the counters, the
/// legend under the 3D view, the host and faults, the panel's `absent` and `derived` rows
/// (null when hidden), and all the text.
const PAGE_FACTS: &str = r#"(() => {
  const all = (s) => Array.from(document.querySelectorAll(s)).map((e) => e.textContent);
  const counters = {};
  for (const tr of document.querySelectorAll('#counters tr')) {
    const td = tr.querySelectorAll('td');
    if (td.length === 2) counters[td[0].textContent] = td[1].textContent;
  }
  return {
    notes: all('#charts .note'), captions: all('#charts .caption'), counters,
    legend: document.getElementById('legend').textContent,
    host: document.getElementById('host').textContent,
    absent: document.getElementById('absent-row').hidden ? null : document.getElementById('absent').textContent,
    derived: document.getElementById('derived-row').hidden ? null : document.getElementById('derived').textContent,
    faults: document.getElementById('faults').textContent,
    state: document.getElementById('state').textContent,
    clock: document.getElementById('clock').textContent,
    text: document.body.innerText,
  };
})()"#;

/// JavaScript: per chart canvas, the pixels of the measured series' colour (#4fc3f7) and of the
/// lengths from the pose (#81c784).
const SERIES_PIXELS: &str = r#"(() => Array.from(document.querySelectorAll('#charts canvas')).map((c) => {
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  const near = (i, r, g, b) => Math.abs(d[i] - r) + Math.abs(d[i + 1] - g) + Math.abs(d[i + 2] - b) < 40;
  let measured = 0, from_pose = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (near(i, 0x4f, 0xc3, 0xf7)) measured++;
    if (near(i, 0x81, 0xc7, 0x84)) from_pose++;
  }
  return { measured, from_pose };
}))()"#;

#[test]
fn a_run_output_is_served_for_replay() {
    let dir = tempfile::tempdir().expect("tmp");
    let file = t1r2_run(dir.path());
    let view = View::start(&file, "config/t1r2.toml");
    let d: serde_json::Value =
        serde_json::from_str(&get(view.addr, "/api/describe").body).expect("json");
    assert_eq!(d["mode"], "replay");
    assert_eq!(d["guide"], "heave-pitch-roll");
    let rec: serde_json::Value =
        serde_json::from_str(&get(view.addr, "/api/recording").body).expect("json");
    // 10 s at 1 kHz, thinned to 200 frames a second.
    assert_eq!(rec["rows"], 10_001);
    assert_eq!(rec["frames"], 2001);
    assert_eq!(rec["theta"].as_array().map(Vec::len), Some(3));
    // `vmp run` writes the virtual IMU: the replay carries it, frame for frame.
    for k in ["specific_force", "angular_velocity"] {
        let axes = rec[k].as_array().unwrap_or_else(|| panic!("no {k}"));
        assert_eq!(axes.len(), 3, "{k}");
        assert!(
            axes.iter()
                .all(|a| a.as_array().map(Vec::len) == Some(2001)),
            "{k}"
        );
    }
    // At rest the specific force is gravity's reaction: about +9.81 m/s² up the sensor's z.
    let fz = rec["specific_force"][2][0].as_f64().unwrap_or(f64::NAN);
    assert!((fz - 9.81).abs() < 0.5, "accel z at t = 0: {fz}");
    assert_eq!(
        get(view.addr, "/api/stream").status,
        404,
        "nothing live in a replay"
    );
    assert_eq!(get(view.addr, "/health").status, 200);
    assert!(view.stop().success(), "SIGTERM ends vmp view cleanly");
}

#[test]
fn bad_view_arguments_are_errors() {
    let out = vmp()
        .args([
            "view",
            "/nonexistent/run.csv",
            "--config",
            "config/t1r2.toml",
        ])
        .output()
        .expect("vmp view");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/run.csv: cannot read: No such file or directory"),
        "{err}"
    );
    assert_eq!(err.matches("No such file").count(), 1, "{err}");

    let dir = tempfile::tempdir().expect("tmp");
    let file = t1r2_run(dir.path());
    // Without --config the embedded T3R3 (6 actuators) does not fit a T1R2 run.
    let out = vmp().arg("view").arg(&file).output().expect("vmp view");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("the file has 3 actuators") && err.contains("--config"),
        "{err}"
    );

    let out = vmp()
        .arg("view")
        .arg(&file)
        .args(["--config", "config/t1r2.toml", "--http", "not-an-address"])
        .output()
        .expect("vmp view");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--http"));
}

#[test]
fn the_replay_plays_pauses_scrubs_and_changes_speed_in_the_browser() {
    let Some(exe) =
        browser_or_skip("the_replay_plays_pauses_scrubs_and_changes_speed_in_the_browser")
    else {
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let file = t1r2_run(dir.path());
    let view = View::start(&file, "config/t1r2.toml");
    let mut b = Browser::launch(&exe, 1400, 860);
    b.open(&format!("http://{}/", view.addr));
    let long = Duration::from_secs(20);
    b.wait_for(
        "document.getElementById('conn').textContent.startsWith('replay')",
        long,
        "the recording loads",
    );
    let clock = |b: &mut Browser| -> f64 {
        text(b, "clock")
            .split(' ')
            .next()
            .and_then(|s| s.parse().ok())
            .unwrap_or(f64::NAN)
    };
    // It opens playing: the clock moves on its own; pause to scrub.
    assert_eq!(text(&mut b, "play"), "Pause", "the replay opens playing");
    let c0 = clock(&mut b);
    b.wait_for(
        &format!("parseFloat(document.getElementById('clock').textContent) > {c0} + 0.2"),
        long,
        "the replay plays from the start",
    );
    b.eval("document.getElementById('play').click(), true");
    // Scrub to `t`, then wait for the frame that draws it (the clock, the 3D view and the
    // charts are drawn in the same animation frame).
    let scrub = |b: &mut Browser, t: f64| {
        b.eval(&format!(
            "(() => {{ const s = document.getElementById('scrub'); s.value = {t}; s.dispatchEvent(new Event('input')); return true; }})()"
        ));
        b.wait_for(
            &format!("document.getElementById('clock').textContent.startsWith('{t:.3} /')"),
            long,
            "the scrubbed time is drawn",
        );
    };
    // At 0 s the plate is at home; at 3.3 s (the input's heave) it is elsewhere.
    scrub(&mut b, 0.0);
    let home = b.eval(SCENE_PIXELS);
    assert!(
        num(&home, "drawn") > 0.03 * num(&home, "total"),
        "blank: {home}"
    );
    assert!(num(&home, "plate") > 500.0, "no plate: {home}");
    let charts_home = b.eval(CHART_PIXELS);
    let mut moved = 0.0f64;
    for t in [1.5, 3.3, 5.2, 7.7] {
        scrub(&mut b, t);
        let p = b.eval(SCENE_PIXELS);
        moved =
            moved.max((num(&p, "cx") - num(&home, "cx")).hypot(num(&p, "cy") - num(&home, "cy")));
        assert!(
            (clock(&mut b) - t).abs() < 1e-6,
            "the clock shows the scrubbed time"
        );
    }
    assert!(moved > 5.0, "the drawn plate never moved ({moved} px)");
    let charts_later = b.eval(CHART_PIXELS);
    assert_ne!(
        charts_home, charts_later,
        "the charts follow the scrubbed time"
    );

    // The run output has every channel but the host's and the controller state (a `vmp run`
    // has neither): the state says "replay", the IMU
    // charts are drawn, not the "not in this file" note, nothing is derived, every actuator
    // has its flags.
    let facts = b.eval(PAGE_FACTS);
    assert_eq!(facts["notes"], serde_json::json!([]), "{facts}");
    assert_eq!(facts["captions"], serde_json::json!([]), "{facts}");
    assert_eq!(
        facts["absent"], "not in this file: host commands, controller state",
        "{facts}"
    );
    assert!(facts["derived"].is_null(), "{facts}");
    for i in 1..=3 {
        let k = format!("actuator {i} saturated / speed-limited / at stop");
        assert!(
            facts["counters"][&k]
                .as_str()
                .is_some_and(|v| v.ends_with('%')),
            "{k}: {facts}"
        );
    }
    assert!(
        facts["legend"]
            .as_str()
            .is_some_and(|l| l.starts_with("actuators:") && !l.contains("drawn from")),
        "{facts}"
    );
    let charts = charts_later.as_array().expect("charts");
    assert_eq!(
        charts.len(),
        3 + 5,
        "three actuators, effort, two pose, two IMU"
    );
    assert!(
        charts[6..]
            .iter()
            .all(|c| c["ink"].as_u64().unwrap_or(0) > 50),
        "the IMU charts are empty: {charts_later}"
    );

    // Play at 2×: the clock advances about twice as fast as the page's own clock (read in
    // the same call, so the test's and the DevTools pipe's delays do not count); pause
    // stops it.
    scrub(&mut b, 1.0);
    b.eval("(() => { const s = document.getElementById('speed'); s.value = '2'; s.dispatchEvent(new Event('change')); return true; })()");
    b.eval("document.getElementById('play').click(), true");
    let both = |b: &mut Browser| -> (f64, f64) {
        let v = b.eval("[document.getElementById('clock').textContent, performance.now()]");
        let c = v[0]
            .as_str()
            .and_then(|s| s.split(' ').next()?.parse().ok());
        (
            c.unwrap_or(f64::NAN),
            v[1].as_f64().unwrap_or(f64::NAN) / 1e3,
        )
    };
    let (c0, p0) = both(&mut b);
    std::thread::sleep(Duration::from_millis(1500));
    let (c1, p1) = both(&mut b);
    let ratio = (c1 - c0) / (p1 - p0);
    assert!(
        (1.6..=2.4).contains(&ratio),
        "played {} s in {} s of the page's time: {ratio}×",
        c1 - c0,
        p1 - p0
    );
    assert_eq!(text(&mut b, "play"), "Pause");
    b.eval("document.getElementById('play').click(), true");
    let paused = clock(&mut b);
    std::thread::sleep(Duration::from_millis(400));
    assert_eq!(clock(&mut b), paused, "paused");
    scrub(&mut b, 3.3);
    b.screenshot(&shot("web-replay.png"));
    drop(b);
    assert!(view.stop().success());
}

/// The name (by `name`) of the state code in `file`'s last row at or before the time the page's
/// clock shows (`facts`).
fn recorded_state(file: &Path, facts: &serde_json::Value, name: impl Fn(u32) -> String) -> String {
    let shown: f64 = facts["clock"]
        .as_str()
        .and_then(|s| s.split(' ').next()?.parse().ok())
        .expect("the clock");
    let text = std::fs::read_to_string(file).expect("the recording");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).expect(n);
    let (t, st) = (col("t"), col("state"));
    let mut code = None;
    for l in lines {
        let cells: Vec<&str> = l.split(',').collect();
        let at: f64 = cells[t].parse().expect("t");
        if at > shown + 1e-9 {
            break;
        }
        code = Some(cells[st].parse::<f64>().expect("state") as u32);
    }
    name(code.expect("a row before the shown time"))
}

/// Open `vmp view` of `file` and wait until the recording is loaded and the panel filled; scrub
/// to the middle; what the page says, and the pixels of each chart's series.
fn open_replay(
    b: &mut Browser,
    view: &View,
) -> (serde_json::Value, serde_json::Value, serde_json::Value) {
    let long = Duration::from_secs(20);
    b.open(&format!("http://{}/", view.addr));
    b.wait_for(
        "document.getElementById('conn').textContent.startsWith('replay')",
        long,
        "the recording loads",
    );
    // Paused (it opens playing): the facts are of one time.
    b.eval("(() => { const p = document.getElementById('play'); if (p.textContent === 'Pause') p.click(); return true; })()");
    b.eval(
        "(() => { const s = document.getElementById('scrub'); \
         s.value = (Number(s.min) + Number(s.max)) / 2; s.dispatchEvent(new Event('input')); return true; })()",
    );
    poll(b, PAGE_FACTS, long, "the counters filled", |f| {
        f["counters"].get("rows").is_some()
    });
    let scene = poll(
        b,
        SCENE_PIXELS,
        long,
        "the 3D view drawn, with the plate",
        |s| num(s, "plate") > 500.0,
    );
    // The charts end at the scrubbed time: wait until they have lines.
    poll(b, CHART_PIXELS, long, "the charts drawn", |c| {
        c.as_array()
            .is_some_and(|a| a.iter().any(|c| c["ink"].as_u64().unwrap_or(0) > 50))
    });
    (b.eval(PAGE_FACTS), b.eval(SERIES_PIXELS), scene)
}

/// `vmp view` of real `vmp shadow` recordings (a Moog base and a vmp daemon behind the shadow):
/// every channel the file lacks says "not in this file" and shows no figure; nothing measured
/// is drawn from the targets; what is derived says from what.
#[test]
fn the_page_of_a_shadow_recording_says_what_is_not_in_the_file() {
    let Some(exe) = browser_or_skip("the_page_of_a_shadow_recording_says_what_is_not_in_the_file")
    else {
        return;
    };
    let dir = crate::serve_common::tmpdir("view-shadow");
    let moog = crate::shadow::moog_config(&dir, "moog.toml", None);
    crate::shadow::deviation::moog_session(&dir, &moog, &moog);
    let t3r3 = crate::shadow::vmp_config(&dir, "t3r3.toml", None);
    crate::shadow::deviation::vmp_session(&dir, &t3r3, &t3r3);
    let mut b = Browser::launch(&exe, 1400, 860);
    let text_of = |f: &serde_json::Value| f["text"].as_str().unwrap_or_default().to_string();
    let strings = |v: &serde_json::Value| -> Vec<String> {
        v.as_array()
            .expect("an array")
            .iter()
            .map(|s| s.as_str().unwrap_or_default().to_string())
            .collect()
    };

    // The Moog base reports the pose only.
    let view = View::start(&dir.join("moog.csv"), moog.to_str().expect("utf-8"));
    let (facts, series, _) = open_replay(&mut b, &view);
    b.screenshot(&shot("web-view-moog-shadow.png"));
    let text = text_of(&facts);
    assert_eq!(
        facts["absent"],
        "not in this file: measured lengths, efforts, speeds, actuator flags, IMU, host commands",
        "{facts}"
    );
    assert_eq!(
        facts["derived"],
        "actuator positions by inverse kinematics of the recorded pose (\"from pose\")",
        "{facts}"
    );
    assert_eq!(
        facts["counters"]["actuators saturated / speed-limited / at stop"], "not in this file",
        "{facts}"
    );
    // No share of frames saturated (the file has no flags), no figure for what is absent.
    assert!(!text.contains('%'), "{text}");
    assert!(!text.contains("written before"), "{text}");
    assert_eq!(
        strings(&facts["notes"]),
        ["not in this file"; 3],
        "effort and the two IMU charts: {facts}"
    );
    assert_eq!(
        strings(&facts["captions"]),
        ["not in this file: measured length, flags"; 6],
        "{facts}"
    );
    assert!(
        facts["legend"].as_str().is_some_and(|l| l
            .contains("actuator flags (saturated, speed-limited, at a stop): not in this file")),
        "{facts}"
    );
    assert_eq!(facts["host"], "not in this file");
    assert_eq!(facts["faults"], "not in this file");
    // The base's state as recorded at the shown time, named as the Moog status word names it.
    let want = recorded_state(&dir.join("moog.csv"), &facts, |c| {
        vmp_protocol::moog::wire::MachineState::from_code(c)
            .name()
            .to_string()
    });
    assert_eq!(facts["state"], format!("{want} (recorded)"), "{facts}");
    let series = series.as_array().expect("charts").clone();
    assert_eq!(series.len(), 6 + 5);
    for (i, s) in series[..6].iter().enumerate() {
        assert_eq!(
            s["measured"],
            0,
            "actuator {}: a measured line drawn: {s}",
            i + 1
        );
        assert!(
            s["from_pose"].as_u64().unwrap_or(0) > 20,
            "actuator {}: the lengths from the pose not drawn: {s}",
            i + 1
        );
    }
    assert!(view.stop().success());

    // The vmp daemon reports positions, speeds, efforts and the pose.
    let view = View::start(&dir.join("vmp.csv"), t3r3.to_str().expect("utf-8"));
    let (facts, series, _) = open_replay(&mut b, &view);
    b.screenshot(&shot("web-view-vmp-shadow.png"));
    let text = text_of(&facts);
    assert_eq!(
        facts["absent"], "not in this file: actuator flags, IMU, host commands",
        "{facts}"
    );
    assert_eq!(
        facts["derived"], "actuators drawn at the measured positions",
        "{facts}"
    );
    assert!(
        facts["legend"].as_str().is_some_and(|l| l
            .contains("actuator flags (saturated, speed-limited, at a stop): not in this file")
            && l.contains("cranks at the measured positions")),
        "{facts}"
    );
    assert!(!text.contains('%'), "{text}");
    let want = recorded_state(&dir.join("vmp.csv"), &facts, |c| {
        ["parked", "engaging", "engaged", "parking", "fault"][c as usize].to_string()
    });
    assert_eq!(facts["state"], format!("{want} (recorded)"), "{facts}");
    assert_eq!(
        strings(&facts["notes"]),
        ["not in this file"; 2],
        "the two IMU charts: {facts}"
    );
    assert_eq!(
        strings(&facts["captions"]),
        ["not in this file: flags"; 6],
        "{facts}"
    );
    let series = series.as_array().expect("charts").clone();
    for (i, s) in series[..6].iter().enumerate() {
        assert!(
            s["measured"].as_u64().unwrap_or(0) > 20,
            "actuator {}: the measured line not drawn: {s}",
            i + 1
        );
        assert_eq!(s["from_pose"], 0, "actuator {}: {s}", i + 1);
    }
    // The efforts are the file's: drawn.
    let charts = b.eval(CHART_PIXELS);
    assert!(
        charts[6]["ink"].as_u64().unwrap_or(0) > 50,
        "the effort chart: {charts}"
    );
    drop(b);
    assert!(view.stop().success());
}

/// `vmp cue` of a 3 s braking step with a pitch rate on the T3R3 into a temporary file.
fn t3r3_cue(dir: &Path) -> PathBuf {
    let log = dir.join("brake.vehicle.csv");
    let mut s = String::from("t,fx,fy,fz,p,q,r\n");
    for i in 0..=300 {
        let t = i as f64 / 100.0;
        let step = if t >= 0.5 { 1.0 } else { 0.0 };
        s.push_str(&format!("{t},{},0,9.81,0,{},0\n", -3.0 * step, 0.1 * step));
    }
    std::fs::write(&log, s).expect("log");
    let out = dir.join("brake.cue.csv");
    let o = vmp()
        .args(["cue", "--config", "config/t3r3.toml", "--vehicle"])
        .arg(&log)
        .arg("--output")
        .arg(&out)
        .output()
        .expect("vmp cue");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// A `vmp cue` output replays as a recording (the 3-D machine from its positions) with, per
/// axis, the vehicle's motion, the delivered one and what is perceived of each: the values of
/// the file's rows at the kept frames, specific force less rest.
#[test]
fn a_cue_output_is_served_with_vehicle_delivered_and_perceived() {
    let dir = tempfile::tempdir().expect("tmp");
    let file = t3r3_cue(dir.path());
    let view = View::start(&file, "config/t3r3.toml");
    let rec: serde_json::Value =
        serde_json::from_str(&get(view.addr, "/api/recording").body).expect("json");
    assert_eq!(rec["rows"], 3001);
    assert_eq!(rec["channels"]["theta"], "file");
    let frames = rec["frames"].as_u64().expect("frames") as usize;
    let t: Vec<f64> = rec["t"]
        .as_array()
        .expect("t")
        .iter()
        .map(|v| v.as_f64().unwrap_or(f64::NAN))
        .collect();
    let cue = &rec["cue"];
    let text = std::fs::read_to_string(&file).expect("the cue output");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|c| c.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    for (key, prefix) in [
        ("vehicle", "veh_"),
        ("delivered", "head_"),
        ("perceived_vehicle", "perc_veh_"),
        ("perceived_delivered", "perc_head_"),
    ] {
        let axes = cue[key]
            .as_array()
            .unwrap_or_else(|| panic!("no cue.{key}"));
        assert_eq!(axes.len(), 6, "{key}");
        for (a, name) in ["fx", "fy", "fz", "p", "q", "r"].iter().enumerate() {
            let got = axes[a].as_array().expect("an axis");
            assert_eq!(got.len(), frames, "{key} {name}");
            let c = col(&format!("{prefix}{name}"));
            let rest = if *name == "fz" && !prefix.starts_with("perc") {
                9.81
            } else {
                0.0
            };
            for k in [0, frames / 3, frames - 1] {
                let row = rows.iter().find(|r| r[0] >= t[k] - 1e-9).expect("a row");
                let want = (row[c] - rest) as f32;
                let v = got[k].as_f64().unwrap_or(f64::NAN) as f32;
                assert!(
                    (v - want).abs() <= 1e-4 * want.abs().max(1.0),
                    "{key} {name} frame {k}: {v} vs {want}"
                );
            }
        }
    }
    // The braking is there: the vehicle's surge at the end is −3 m/s².
    let end = cue["vehicle"][0][frames - 1].as_f64().unwrap_or(f64::NAN);
    assert!((end + 3.0).abs() < 1e-6, "{end}");
    drop(view);
    // A `vmp run` output has no cue channels.
    let run = t1r2_run(dir.path());
    let view = View::start(&run, "config/t1r2.toml");
    let rec: serde_json::Value =
        serde_json::from_str(&get(view.addr, "/api/recording").body).expect("json");
    assert!(rec["cue"].is_null(), "{}", rec["cue"]);
}

/// In the browser, a cue output's page has six more charts (one per axis), each with lines.
#[test]
fn the_page_of_a_cue_output_draws_each_axis() {
    let Some(exe) = browser_or_skip("the_page_of_a_cue_output_draws_each_axis") else {
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let run = t1r2_run(dir.path());
    let cue = t3r3_cue(dir.path());
    let mut b = Browser::launch(&exe, 1400, 1400);
    let plain = View::start(&run, "config/t1r2.toml");
    let (_, _, _) = open_replay(&mut b, &plain);
    let plain_charts = b.eval(CHART_PIXELS).as_array().map_or(0, Vec::len);
    drop(plain);
    let view = View::start(&cue, "config/t3r3.toml");
    let (_, _, _) = open_replay(&mut b, &view);
    let charts = poll(
        &mut b,
        CHART_PIXELS,
        Duration::from_secs(20),
        "the cue charts drawn",
        |c| {
            c.as_array().is_some_and(|a| {
                a.len() >= 6
                    && a[a.len() - 6..]
                        .iter()
                        .all(|c| c["ink"].as_u64().unwrap_or(0) > 50)
            })
        },
    );
    let n = charts.as_array().map_or(0, Vec::len);
    // The T1R2 has 3 actuator charts, the T3R3 6: 3 more, and the 6 of the cue.
    assert_eq!(n, plain_charts + 3 + 6, "{charts}");
}
