//! The virtual IMU: what the wire and the recordings report as the sensor's reading is the
//! simulated specific force and angular velocity through the `[sensor]` Butterworth filter; the
//! unfiltered values stay in the recordings (`accel_raw_*`, `gyro_raw_*`), and `vmp check`
//! states the filter's delay.

use crate::common;
use common::*;

use vmp::config;
use vmp::sim::Sim;

fn record(config_text: &str, name: &str, duration: &str) -> Table {
    let cfg = tmp(&format!("sensor_{name}.toml"));
    std::fs::write(&cfg, config_text).unwrap();
    let out = tmp(&format!("sensor_{name}.csv"));
    vmp_run(
        &cfg,
        &root().join("tests/data/validation/t3r3_a.input.csv"),
        &out,
        &["--duration", duration],
    );
    Table::read(&out)
}

fn t3r3_with(sensor: &str) -> String {
    let text = std::fs::read_to_string(root().join("config/t3r3.toml")).unwrap();
    let (head, _) = text.split_once("[sensor]").unwrap();
    format!("{head}[sensor]\nposition = [0.0, 0.0, 0.8]\n{sensor}\n")
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn smooth(x: &[f64]) -> Vec<f64> {
    let w = 25;
    (0..x.len())
        .map(|i| mean(&x[i.saturating_sub(w)..(i + w + 1).min(x.len())]))
        .collect()
}

/// The chatter: what a 51-tick moving average leaves.
fn chatter_std(x: &[f64]) -> f64 {
    let w = 25;
    let r: Vec<f64> = (w..x.len() - w)
        .map(|i| x[i] - mean(&x[i - w..=i + w]))
        .collect();
    (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt()
}

#[test]
fn at_rest_the_reading_is_the_raw_mean_without_the_chatter() {
    let t = record(&t3r3_with(""), "rest", "2");
    // 1–2 s: at home, the integrators settled.
    let rows = 1000..2000;
    for axis in ["x", "y", "z"] {
        let raw = &t.col(&format!("accel_raw_{axis}"))[rows.clone()];
        let filtered = &t.col(&format!("accel_{axis}"))[rows.clone()];
        // DC gain 1: the same mean.
        assert!(
            (mean(raw) - mean(filtered)).abs() < 2e-3,
            "{axis}: raw mean {} vs filtered {}",
            mean(raw),
            mean(filtered)
        );
        let (cr, cf) = (chatter_std(raw), chatter_std(filtered));
        println!("accel_{axis}: chatter std raw {cr:.4}, filtered {cf:.4} m/s²");
        assert!(cf < 0.25 * cr, "{axis}: chatter {cf} vs raw {cr}");
    }
    let z = mean(&t.col("accel_z")[rows.clone()]);
    assert!(
        (z - 9.81).abs() < 0.01,
        "at rest the accelerometer reads +g up: {z}"
    );
    // The raw chatter is what the issue describes (0.16–0.28 m/s² at rest on z).
    let raw_z = chatter_std(&t.col("accel_raw_z")[rows]);
    assert!(raw_z > 0.1, "raw chatter {raw_z}");
}

#[test]
fn the_reading_lags_the_raw_value_by_the_stated_delay() {
    let p = config::load(&root().join("config/t3r3.toml")).unwrap();
    let (accel_delay, gyro_delay) =
        vmp::sim::sensor::ImuFilter::of(&p.file.sensor, p.dt()).delays();
    // 2nd order, 30 Hz: √2 / (2π·30) = 7.5 ms.
    assert!((accel_delay - 7.5e-3).abs() < 0.1e-3, "{accel_delay}");
    assert!((gyro_delay - 7.5e-3).abs() < 0.1e-3, "{gyro_delay}");
    // `vmp check` states it.
    let out = run_ok(&["check", root().join("config/t3r3.toml").to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    let stated = format!(
        "order-2 Butterworth, accelerometer 30 Hz (delay {:.2} ms), rate gyro 30 Hz (delay {:.2} ms)",
        accel_delay * 1e3,
        gyro_delay * 1e3
    );
    assert!(text.contains(&stated), "{text}");
    // During the motion (3–8 s), the filtered angular rate is the raw one 7.5 ms late: the
    // least-squares shift between them.
    let t = record(&t3r3_with(""), "lag", "8");
    for axis in ["x", "y", "z"] {
        // Both through the same 51-tick moving average (which shifts neither), so that the
        // slope below is the motion's and not the chatter's.
        let raw = smooth(&t.col(&format!("gyro_raw_{axis}")));
        let f = smooth(&t.col(&format!("gyro_{axis}")));
        let (mut num, mut den) = (0.0, 0.0);
        for k in 3000..raw.len() - 30 {
            let d = (raw[k + 1] - raw[k - 1]) / 2e-3;
            num += (f[k] - raw[k]) * d;
            den += d * d;
        }
        let lag = -num / den;
        println!("gyro_{axis}: lags its raw value by {:.3} ms", lag * 1e3);
        assert!((lag - gyro_delay).abs() < 0.5e-3, "{axis}: {lag}");
    }
}

#[test]
fn order_zero_reports_the_raw_values_and_the_raw_values_do_not_depend_on_the_filter() {
    let raw = record(&t3r3_with("filter_order = 0"), "order0", "3");
    let filtered = record(
        &t3r3_with("filter_order = 4\naccel_bandwidth_hz = 20.0"),
        "order4",
        "3",
    );
    for c in ["x", "y", "z"] {
        assert_eq!(
            raw.col(&format!("accel_{c}")),
            raw.col(&format!("accel_raw_{c}"))
        );
        assert_eq!(
            raw.col(&format!("gyro_{c}")),
            raw.col(&format!("gyro_raw_{c}"))
        );
        // The filter is on the sensor only: the physics and the raw values are bit-identical.
        assert_eq!(
            raw.col(&format!("accel_raw_{c}")),
            filtered.col(&format!("accel_raw_{c}"))
        );
        assert_ne!(
            raw.col(&format!("accel_{c}")),
            filtered.col(&format!("accel_{c}"))
        );
    }
    assert_eq!(raw.col("theta1"), filtered.col("theta1"));
}

#[test]
fn the_wire_gets_the_filtered_reading() {
    let p = config::load(&root().join("config/t3r3.toml")).unwrap();
    let mut sim = Sim::new(&p);
    let mut last = None;
    for _ in 0..1500 {
        last = Some(sim.tick().unwrap());
    }
    let s = last.unwrap();
    let plant = s.to_plant_state();
    assert_eq!(plant.specific_force, s.specific_force);
    assert_eq!(plant.angular_velocity, s.angular_velocity);
    assert_ne!(s.specific_force, s.specific_force_raw);
}

#[test]
fn bad_filter_settings_are_errors_naming_the_key() {
    for (sensor, key) in [
        ("filter_order = 3", "sensor.filter_order"),
        ("accel_bandwidth_hz = 600.0", "sensor.accel_bandwidth_hz"),
        ("gyro_bandwidth_hz = 0.0", "sensor.gyro_bandwidth_hz"),
        ("gyro_bandwidth_hz = nan", "sensor.gyro_bandwidth_hz"),
        ("bandwidth_hz = 30.0", "bandwidth_hz"),
    ] {
        let cfg = tmp("sensor_bad.toml");
        std::fs::write(&cfg, t3r3_with(sensor)).unwrap();
        let err = config::load(&cfg).unwrap_err().to_string();
        assert!(err.contains(key), "{sensor}: {err}");
    }
}
