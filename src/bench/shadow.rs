//! `vmp bench-serve --through-shadow`: what `vmp shadow` adds to a host's round trip.
//!
//! Two daemons in this process, alike (the benchmark's settings, `--dialect`), and a shadow
//! ([`crate::shadow::Session`], its model running as in `vmp shadow`) in front of the second.
//! Two hosts, one straight to the first daemon, one through the shadow to the second, send
//! the same commands at 100 Hz for `--duration` s, interleaved (the direct one first on even
//! commands, second on odd ones, so both see the same load and wake-ups). Printed: both round
//! trips (p50, p99, max, lost), the p50 and p99 the shadow adds (target: p99 ≤ 50 µs), the
//! copies the shadow's model did not get (queue drops), its worst channel, and the load
//! average before and after.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

use super::{bench_settings, loadavg, start, BenchArgs, Client, Samples};
use crate::config::Platform;
use crate::shadow::{Session, ShadowArgs};

pub fn run(platform: &Platform, args: &BenchArgs) -> anyhow::Result<()> {
    let duration = if args.long { 60.0 } else { args.duration };
    if !(duration.is_finite() && duration > 0.0) {
        bail!("--duration must be finite and > 0");
    }
    let rate = 100.0;
    let mut settings = bench_settings(rate, args);
    // One host engages while the other waits: the watchdogs must outlast that.
    settings.vmp.watchdog_ms = 10_000;
    settings.moog.watchdog_s = 10.0;
    settings.validate().context("bench-serve options")?;
    let n = platform.actuator_count();
    println!(
        "bench-serve --through-shadow: dialect {}, {} ({n} actuators), load average before {}",
        args.dialect.kind().name(),
        platform.name(),
        loadavg()
    );
    let direct = start(platform, settings.clone())?;
    let behind = start(platform, settings.clone())?;
    let mut p = platform.clone();
    p.server = settings;
    let sargs = ShadowArgs {
        config: PathBuf::from(&p.origin),
        real: behind.addr.to_string(),
        listen: vec!["127.0.0.1:0".into()],
        record: None,
        report: None,
        window: 10.0,
        queue: 65_536,
        quiet: true,
        model_boot: None,
    };
    let shadow = Session::start(&p, &sargs)?;
    let Some(&shadow_addr) = shadow.udp.first() else {
        bail!("the shadow listens on no UDP address");
    };
    let mut h_direct = Client::connect(args.dialect, direct.addr, n, rate)?;
    let mut h_shadow = Client::connect(args.dialect, shadow_addr, n, rate)?;
    h_direct.engage().context("engaging directly")?;
    h_shadow.engage().context("engaging through the shadow")?;

    println!("latency phase: 100 commands/s to each host for {duration} s …");
    let (mut d, mut s) = (Samples::default(), Samples::default());
    let (mut lost_d, mut lost_s) = (0u64, 0u64);
    let total = (duration * rate).round() as u64;
    let t0 = Instant::now();
    for k in 0..total {
        let t = k as f64 / rate;
        let one = |h: &mut Client, out: &mut Samples, lost: &mut u64| -> anyhow::Result<()> {
            match h.command(t)? {
                Some(us) => out.0.push(us),
                None => *lost += 1,
            }
            Ok(())
        };
        if k % 2 == 0 {
            one(&mut h_direct, &mut d, &mut lost_d)?;
            one(&mut h_shadow, &mut s, &mut lost_s)?;
        } else {
            one(&mut h_shadow, &mut s, &mut lost_s)?;
            one(&mut h_direct, &mut d, &mut lost_d)?;
        }
        let due = t0 + Duration::from_secs_f64((k + 1) as f64 / rate);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
    let drops = shadow.queue_drops();
    let report = shadow.finish(false)?;
    direct.finish()?;
    behind.finish()?;

    println!("{}", d.line("direct to a daemon", lost_d));
    println!("{}", s.line("through the shadow", lost_s));
    println!(
        "added by the shadow    p50 {:>7.1} µs  p99 {:>7.1} µs   (target: p99 ≤ 50 µs)",
        s.q(0.5) - d.q(0.5),
        s.q(0.99) - d.q(0.99)
    );
    println!(
        "shadow: {} rows compared, worst {} {} %, {} queue drops{}{}",
        report["rows"],
        report["worst_channel"]["name"],
        report["worst_channel"]["nrmse_pct"],
        drops,
        h_direct.notes(),
        h_shadow.notes()
    );
    println!("load average after {}", loadavg());
    Ok(())
}
