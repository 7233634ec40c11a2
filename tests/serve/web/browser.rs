//! The page in real headless Chromium: the 3D view is drawn, the drawn plate moves with the
//! pose, the charts and the state panel follow; a screenshot of each is saved.

use std::path::PathBuf;
use std::time::Duration;

use serde_json::Value;
use vmp::telemetry::TransportCounters;
use vmp::web::http::HttpConfig;

use super::cdp::{browser_or_skip, Browser};
use super::fake::{platform, Fake};

/// Where the screenshots go (`target/tmp/`).
pub fn shot(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name)
}

/// JavaScript: what the 3D canvas shows. `drawn`: pixels that are not the background;
/// `plate`: pixels of the plate's colour (#3d7fd9) and their centroid.
pub const SCENE_PIXELS: &str = r#"(() => {
  const c = document.getElementById('scene');
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let drawn = 0, plate = 0, sx = 0, sy = 0;
  for (let i = 0; i < d.length; i += 4) {
    const r = d[i], g = d[i + 1], b = d[i + 2];
    if (Math.abs(r - 0x10) + Math.abs(g - 0x14) + Math.abs(b - 0x18) > 24) drawn++;
    if (Math.abs(r - 0x3d) < 10 && Math.abs(g - 0x7f) < 10 && Math.abs(b - 0xd9) < 10) {
      plate++; const p = i / 4; sx += p % c.width; sy += Math.floor(p / c.width);
    }
  }
  return { total: c.width * c.height, drawn, plate, cx: sx / Math.max(plate, 1), cy: sy / Math.max(plate, 1) };
})()"#;

/// JavaScript: a checksum of every chart canvas, and how many of their pixels are lines.
pub const CHART_PIXELS: &str = r#"(() => Array.from(document.querySelectorAll('#charts canvas')).map((c) => {
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let h = 0, ink = 0;
  for (let i = 0; i < d.length; i += 4) {
    h = (h * 31 + d[i] + 7 * d[i + 1] + 13 * d[i + 2]) >>> 0;
    if (d[i] + d[i + 1] + d[i + 2] > 200) ink++;
  }
  return { h, ink };
}))()"#;

pub fn text(b: &mut Browser, id: &str) -> String {
    b.eval(&format!("document.getElementById('{id}').textContent"))
        .as_str()
        .unwrap_or_default()
        .to_string()
}

pub fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or(f64::NAN)
}

/// Wait until the state panel shows `state`.
pub fn wait_state(b: &mut Browser, state: &str, what: &str) {
    b.wait_for(
        &format!("document.getElementById('state').textContent === '{state}'"),
        Duration::from_secs(20),
        what,
    );
}

/// Evaluate `expr` (JSON) in the page until `ok` accepts it; the last value. Panics naming
/// `what` and the last value past `timeout` (which only bounds a hang: the page redraws at
/// every animation frame, a loaded machine just takes longer).
pub fn poll(
    b: &mut Browser,
    expr: &str,
    timeout: Duration,
    what: &str,
    mut ok: impl FnMut(&Value) -> bool,
) -> Value {
    let t0 = std::time::Instant::now();
    loop {
        let v = b.eval(expr);
        if ok(&v) {
            return v;
        }
        assert!(
            t0.elapsed() < timeout,
            "{what}: not within {timeout:?}: {v}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Open `url`, wait for the live stream and the state panel showing `state`, and for the 3D
/// view drawn (not blank, a plate); then what the view and the charts show.
pub fn open_live(b: &mut Browser, url: &str, state: &str) -> (Value, Value) {
    b.open(url);
    b.wait_for(
        "document.getElementById('conn').textContent.startsWith('live')",
        Duration::from_secs(20),
        "the page connects",
    );
    wait_state(b, state, "the state panel shows the state");
    let scene = poll(
        b,
        SCENE_PIXELS,
        Duration::from_secs(20),
        "the 3D view drawn, with the plate",
        |s| num(s, "drawn") > 0.03 * num(s, "total") && num(s, "plate") > 1000.0,
    );
    (scene, b.eval(CHART_PIXELS))
}

/// Wait until the drawn plate moved up (its centroid, > 8 px) and every chart changed and has
/// lines.
pub fn wait_moved_up(b: &mut Browser, scene_before: &Value, charts_before: &Value) {
    let long = Duration::from_secs(20);
    poll(
        b,
        SCENE_PIXELS,
        long,
        "the drawn plate moves up 8 px",
        |after| num(scene_before, "cy") - num(after, "cy") > 8.0,
    );
    let cb = charts_before.as_array().expect("charts");
    assert_eq!(
        cb.len(),
        6 + 5,
        "six actuator charts, effort, two pose, two IMU"
    );
    poll(
        b,
        CHART_PIXELS,
        long,
        "every chart changed and has lines",
        |after| {
            let ca = after.as_array().map(Vec::as_slice).unwrap_or_default();
            ca.len() == cb.len()
                && cb.iter().zip(ca).all(|(x, y)| x["h"] != y["h"])
                && ca.iter().all(|c| c["ink"].as_u64().unwrap_or(0) > 50)
        },
    );
}

#[test]
fn the_live_page_draws_the_platform_and_follows_the_pose() {
    let Some(exe) = browser_or_skip("the_live_page_draws_the_platform_and_follows_the_pose") else {
        return;
    };
    let fake = Fake::new(&platform("t3r3.toml"));
    let server = fake.serve(HttpConfig::default());
    let url = format!("http://{}/", server.local_addr());
    let mut b = Browser::launch(&exe, 1400, 860);
    let (before, charts_before) = open_live(&mut b, &url, "parked");

    // Heave up 6 cm, roll a little; the controller engages; a rule is broken.
    fake.set(|s| {
        s.pose = [0.0, 0.0, 0.06, 0.05, 0.0, 0.0];
        s.status.state = "engaged".into();
        s.status.host = Some("udp:127.0.0.1:40000".into());
        s.status.transports.insert(
            "udp".into(),
            TransportCounters {
                messages_in: 1234,
                messages_out: 1230,
                bytes_in: 98_720,
                bytes_out: 123_000,
            },
        );
        s.status.counters.insert("overruns".into(), 2);
        s.status.violations.insert("declared_rate".into(), 3);
        s.flags[1] = 1;
    });
    fake.event(
        "violation",
        "declared_rate",
        "sent at 20 Hz, declared 60 Hz",
    );
    wait_state(&mut b, "engaged", "the state panel follows");
    wait_moved_up(&mut b, &before, &charts_before);
    assert!(text(&mut b, "host").contains("udp:127.0.0.1:40000"));
    let counters = text(&mut b, "counters");
    assert!(
        counters.contains("udp in / out1234 / 1230") && counters.contains("overruns2"),
        "{counters}"
    );
    assert!(text(&mut b, "violations").contains("declared_rate"));
    assert!(text(&mut b, "events").contains("sent at 20 Hz"));
    b.screenshot(&shot("web-live-fake.png"));

    // Zoom in with the wheel: the plate grows; drag to orbit: it moves; reset: as before.
    let rect = b.eval("(() => { const r = document.getElementById('scene').getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; })()");
    let (x, y) = (
        rect[0].as_f64().unwrap_or(0.0),
        rect[1].as_f64().unwrap_or(0.0),
    );
    let long = Duration::from_secs(10);
    let base = b.eval(SCENE_PIXELS);
    b.mouse("mouseWheel", x, y, -600.0);
    let zoomed = poll(&mut b, SCENE_PIXELS, long, "zoom: the plate grows", |z| {
        num(z, "plate") > 1.3 * num(&base, "plate")
    });
    b.mouse("mousePressed", x, y, 0.0);
    b.mouse("mouseMoved", x + 150.0, y + 60.0, 0.0);
    b.mouse("mouseReleased", x + 150.0, y + 60.0, 0.0);
    poll(&mut b, SCENE_PIXELS, long, "orbit: the plate moves", |o| {
        let moved = (num(o, "cx") - num(&zoomed, "cx")).hypot(num(o, "cy") - num(&zoomed, "cy"));
        moved > 5.0 || (num(o, "plate") - num(&zoomed, "plate")).abs() > 500.0
    });
    b.eval("document.getElementById('reset').click(), true");
    poll(
        &mut b,
        SCENE_PIXELS,
        long,
        "reset: the view as before",
        |r| r["plate"] == base["plate"],
    );
    server.stop();
}
