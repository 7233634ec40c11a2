//! The daemon's log: [`tracing`] events on stderr, one line each.
//!
//! - [`LogFormat::Human`] (default): `vmp: <daemon time, s> <message>`, the daemon time being
//!   the seconds since the serve started (lines without one, at start and exit: `vmp:
//!   <message>`).
//! - [`LogFormat::Json`] (`vmp serve --log-format json` or `[server] log_format = "json"`, for
//!   containers and log collectors): one JSON object per line, with `timestamp` (UTC, RFC 3339),
//!   `level`, `message` and the event's fields: `t` (the daemon time, s), `kind` and
//!   `suppressed` on rate-limited lines.
//!
//! Lines a host can cause at any rate (refusals, rule violations, faults, denied peers, I/O
//! errors) go through a [`Limiter`]: at most one line per second per kind, the rest counted and
//! mentioned in the next (`(+N similar suppressed)`). Physics overruns are summarised at most
//! once a minute (`super::pacing`). A state transition is never suppressed: each one is a
//! line.

use std::fmt;
use std::sync::OnceLock;

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;
use vmp_protocol::Instant;

use crate::config::LogFormat;

/// The format of the subscriber [`init`] installed.
static INSTALLED: OnceLock<LogFormat> = OnceLock::new();

/// True when [`init`] installed the JSON format.
pub fn is_json() -> bool {
    INSTALLED.get() == Some(&LogFormat::Json)
}

/// Install the process's log subscriber (stderr, info and above). False when one was already
/// installed (it is kept: the first one wins).
pub fn init(format: LogFormat) -> bool {
    let builder = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(Level::INFO);
    let installed = match format {
        LogFormat::Human => builder.event_format(Human).try_init().is_ok(),
        LogFormat::Json => builder
            .json()
            .flatten_event(true)
            .with_current_span(false)
            .with_span_list(false)
            .with_target(false)
            .try_init()
            .is_ok(),
    };
    if installed {
        let _ = INSTALLED.set(format);
    }
    installed
}

/// The daemon time of an event, s.
fn secs(now: Instant) -> f64 {
    now.as_secs_f64()
}

/// A line stamped with the daemon's time.
pub fn info(now: Instant, msg: fmt::Arguments) {
    tracing::info!(t = secs(now), "{msg}");
}

/// A warning stamped with the daemon's time.
pub fn warn(now: Instant, msg: fmt::Arguments) {
    tracing::warn!(t = secs(now), "{msg}");
}

/// At most one line per second of one kind; the rest counted and mentioned in the next.
#[derive(Default)]
pub struct Limiter {
    next_ns: u64,
    suppressed: u64,
}

impl Limiter {
    /// Log `msg()` at `level` (as a warning or as information), unless a line of this kind
    /// went out less than a second ago.
    pub fn log(
        &mut self,
        now: Instant,
        kind: &'static str,
        level: Level,
        msg: impl FnOnce() -> String,
    ) {
        if now.nanos() < self.next_ns {
            self.suppressed += 1;
            return;
        }
        let (m, suppressed) = (msg(), self.suppressed);
        if level == Level::WARN {
            tracing::warn!(t = secs(now), kind, suppressed, "{m}");
        } else {
            tracing::info!(t = secs(now), kind, suppressed, "{m}");
        }
        self.next_ns = now.nanos().saturating_add(1_000_000_000);
        self.suppressed = 0;
    }
}

/// The rate-limited kinds of line.
#[derive(Default)]
pub struct Limiters {
    pub rejected: Limiter,
    pub violation: Limiter,
    pub fault: Limiter,
    pub denied: Limiter,
    pub io: Limiter,
    /// ICMP errors naming a UDP peer that does not receive.
    pub unreachable: Limiter,
    /// Datagrams the kernel dropped, datagrams over a source's budget, rate rules excused.
    pub flood: Limiter,
    /// TCP connections refused, evicted or timed out.
    pub tcp: Limiter,
}

/// The human format: `vmp: [t s] message[ (+N similar suppressed)]`.
struct Human;

impl<S, N> FormatEvent<S, N> for Human
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        _ctx: &FmtContext<'_, S, N>,
        mut w: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        let mut f = HumanFields::default();
        event.record(&mut f);
        write!(w, "vmp: ")?;
        if let Some(t) = f.t {
            write!(w, "{t:>10.3} s ")?;
        }
        write!(w, "{}", f.message)?;
        if f.suppressed > 0 {
            write!(w, " (+{} similar suppressed)", f.suppressed)?;
        }
        writeln!(w)
    }
}

#[derive(Default)]
struct HumanFields {
    message: String,
    t: Option<f64>,
    suppressed: u64,
}

impl Visit for HumanFields {
    fn record_f64(&mut self, field: &Field, value: f64) {
        if field.name() == "t" {
            self.t = Some(value);
        }
    }
    fn record_u64(&mut self, field: &Field, value: u64) {
        if field.name() == "suppressed" {
            self.suppressed = value;
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message = value.to_string();
        }
    }
    fn record_debug(&mut self, field: &Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            self.message = format!("{value:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A writer into a shared buffer (what the subscriber printed).
    #[derive(Clone, Default)]
    struct Buf(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Buf {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn capture(format: LogFormat, f: impl FnOnce()) -> String {
        let buf = Buf::default();
        let b2 = buf.clone();
        let builder = tracing_subscriber::fmt()
            .with_writer(move || b2.clone())
            .with_max_level(Level::INFO);
        match format {
            LogFormat::Human => {
                tracing::subscriber::with_default(builder.event_format(Human).finish(), f)
            }
            LogFormat::Json => tracing::subscriber::with_default(
                builder
                    .json()
                    .flatten_event(true)
                    .with_current_span(false)
                    .with_span_list(false)
                    .with_target(false)
                    .finish(),
                f,
            ),
        }
        let out = buf.0.lock().unwrap().clone();
        String::from_utf8(out).unwrap()
    }

    fn burst() {
        let mut l = Limiter::default();
        for k in 0..5u64 {
            // Five faults within 0.4 s, then one 1.5 s later.
            l.log(Instant(k * 100_000_000), "fault", Level::WARN, || {
                format!("fault {k}")
            });
        }
        l.log(Instant(1_500_000_000), "fault", Level::WARN, || {
            "fault 5".into()
        });
        info(
            Instant(2_000_000_000),
            format_args!("state engaged → parking"),
        );
    }

    #[test]
    fn human_lines_carry_the_daemon_time_and_the_suppressed_count() {
        let out = capture(LogFormat::Human, burst);
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(
            lines,
            [
                "vmp:      0.000 s fault 0",
                "vmp:      1.500 s fault 5 (+4 similar suppressed)",
                "vmp:      2.000 s state engaged → parking",
            ],
            "{out}"
        );
    }

    #[test]
    fn json_lines_are_objects_with_the_same_rate_limit() {
        let out = capture(LogFormat::Json, burst);
        let lines: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
            .collect();
        assert_eq!(lines.len(), 3, "{out}");
        assert_eq!(lines[0]["message"], "fault 0");
        assert_eq!(lines[0]["level"], "WARN");
        assert_eq!(lines[0]["kind"], "fault");
        assert_eq!(lines[1]["message"], "fault 5");
        assert_eq!(lines[1]["suppressed"], 4);
        assert_eq!(lines[1]["t"], 1.5);
        assert_eq!(lines[2]["message"], "state engaged → parking");
        assert!(lines[2]["timestamp"].is_string());
    }
}
