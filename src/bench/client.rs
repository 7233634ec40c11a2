//! The benchmark's host: the dialect measured, engaged, streaming motion commands.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use vmp_protocol::moog::Mcw;
use vmp_protocol::vmp::wire::Message;

use super::{BenchDialect, BenchError};
use crate::client::moog::MoogHost;
use crate::client::vmp::{VmpHost, VmpReply};
use crate::client::ClientError;

/// The vmp host of the benchmark: the platform's description, and per actuator the neutral
/// (home) target, the sine's amplitude and the accepted range.
pub(super) struct VmpBench {
    host: VmpHost,
    pub(super) neutral: Vec<f64>,
    pub(super) amplitude: Vec<f64>,
    pub(super) range: Vec<(f64, f64)>,
    /// Commands answered with an error instead of feedback.
    pub(super) refused: u64,
}

impl VmpBench {
    pub(super) fn new(server: SocketAddr, actuators: usize) -> Result<VmpBench, BenchError> {
        let mut host = VmpHost::new(server)?;
        let d = host.describe()?;
        if d.actuators.len() != actuators {
            return Err(BenchError::Actuators {
                described: d.actuators.len(),
                platform: actuators,
            });
        }
        let mut h = VmpBench {
            host,
            neutral: Vec::new(),
            amplitude: Vec::new(),
            range: Vec::new(),
            refused: 0,
        };
        for (i, a) in d.actuators.iter().enumerate() {
            let finite = a.neutral.is_finite() && a.min.is_finite() && a.max.is_finite();
            if !(finite && a.min <= a.neutral && a.neutral <= a.max) {
                return Err(BenchError::Neutral {
                    index: i,
                    neutral: a.neutral,
                    min: a.min,
                    max: a.max,
                });
            }
            // 2 % of the stroke, kept inside the range and well within the step limit.
            let amp = (0.02 * (a.max - a.min))
                .min(a.max - a.neutral)
                .min(a.neutral - a.min)
                .min(d.max_step);
            h.neutral.push(a.neutral);
            h.amplitude.push(amp.max(0.0));
            h.range.push((a.min, a.max));
        }
        Ok(h)
    }

    /// Targets at time `t` of the stream: per actuator, a 0.5 Hz sine with phases 60° apart,
    /// offset so that it starts exactly at neutral (the first command is no step from the
    /// engage ramp's end), clamped into the actuator's range.
    pub(super) fn targets(&self, t: f64) -> Vec<f64> {
        (0..self.neutral.len())
            .map(|i| {
                let phase0 = std::f64::consts::TAU * i as f64 / 6.0;
                let phase = std::f64::consts::TAU * 0.5 * t + phase0;
                let (lo, hi) = self.range[i];
                let dev = self.amplitude[i] * (phase.sin() - phase0.sin());
                (self.neutral[i] + dev).clamp(lo, hi)
            })
            .collect()
    }
}

/// The benchmark's host, in the dialect measured.
pub(super) enum Client {
    /// With its frame rate (commands/s).
    Moog(MoogHost, f64),
    Vmp(VmpBench),
}

impl Client {
    pub(super) fn connect(
        dialect: BenchDialect,
        server: SocketAddr,
        actuators: usize,
        rate_hz: f64,
    ) -> Result<Client, BenchError> {
        Ok(match dialect {
            BenchDialect::Moog6dof2000e => Client::Moog(MoogHost::new(server)?, rate_hz),
            BenchDialect::Vmp => Client::Vmp(VmpBench::new(server, actuators)?),
            BenchDialect::OutputString => return Err(BenchError::OpenLoop),
        })
    }

    pub(super) fn engage(&mut self) -> Result<(), ClientError> {
        match self {
            Client::Moog(h, rate) => h.engage(*rate).map(|_| ())?,
            Client::Vmp(h) => h.host.engage()?,
        }
        Ok(())
    }

    /// The motion command at stream time `t`; its round trip in µs, `None` when lost.
    pub(super) fn command(&mut self, t: f64) -> Result<Option<f64>, ClientError> {
        match self {
            Client::Moog(h, _) => {
                let mut v = h.neutral();
                v[2] += (0.02 * (std::f64::consts::TAU * 0.5 * t).sin()) as f32;
                v[0] = (0.05 * (std::f64::consts::TAU * 0.3 * t).sin()) as f32;
                Ok(h.exchange(Mcw::NewPosition, v)?.map(|(_, us)| us))
            }
            Client::Vmp(h) => {
                let targets = h.targets(t);
                Ok(match h.host.exchange(Message::Targets(targets))? {
                    Some((VmpReply::Feedback(_), us)) => Some(us),
                    Some((_, us)) => {
                        h.refused += 1;
                        Some(us)
                    }
                    None => None,
                })
            }
        }
    }

    /// What the host saw besides round trips (vmp: refused commands, stray datagrams).
    pub(super) fn notes(&self) -> String {
        match self {
            Client::Moog(..) => String::new(),
            Client::Vmp(h) => format!("  refused {}  stray {}", h.refused, h.host.stray()),
        }
    }
}

/// Sleep until `t` (coarse; the client's own pacing).
fn sleep_until(t: Instant) {
    let now = Instant::now();
    if t > now {
        std::thread::sleep(t - now);
    }
}

/// Where [`stream`] calls its callback: before a command's exchange, or after it with
/// the round trip (`None`: lost).
pub(super) enum Exchange {
    Before,
    After(Option<f64>),
}

/// Stream motion commands ([`Client::command`]: Moog, heave ±20 mm at 0.5 Hz and roll
/// ±0.05 rad at 0.3 Hz; vmp, a 0.5 Hz sine of 2 % of each stroke) at `rate` for `secs`,
/// calling `each` before and after each exchange with the command's index.
pub(super) fn stream(
    host: &mut Client,
    rate: f64,
    secs: f64,
    mut each: impl FnMut(u64, Exchange) -> Result<(), BenchError>,
) -> Result<(), BenchError> {
    let period = Duration::from_secs_f64(1.0 / rate);
    let n = (secs * rate).round() as u64;
    let t0 = Instant::now();
    for k in 0..n {
        let t = k as f64 / rate;
        each(k, Exchange::Before)?;
        let r = host.command(t)?;
        each(k, Exchange::After(r))?;
        sleep_until(t0 + period * (k as u32 + 1));
    }
    Ok(())
}
