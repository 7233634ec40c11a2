//! What the physics pacing can promise on this machine, and how the overruns it could not
//! avoid are logged. Clock-free: the worker and the driver pass the times in.
//!
//! - [`FloorSampler`]: over the worker's first [`FLOOR_TICKS`] ticks, how late each sleep woke
//!   (its overshoot) and how late each tick started. The [`Floor`] it gives is logged once, at
//!   start-up ([`Floor::line`]): what `sleep` or `busy` pacing can promise here, and what no
//!   pacing can (a stall of the machine itself).
//! - [`OverrunLog`]: the overrun lines. At most one summary a minute with the counts since the
//!   last (overruns, stalls, the worst lateness), and a loud line for a stall longer than the
//!   dialect's own timing ([`StallBudget`], its watchdog), at most one a second. The counters
//!   themselves (`/metrics`, the metrics line, the exit summary) stay exact; state transitions
//!   are logged elsewhere and never held back by this.

use vmp_protocol::Instant;

/// Ticks sampled for the pacing floor at start-up (0.2 s at 1 kHz).
pub const FLOOR_TICKS: usize = 200;

/// The shortest time between two overrun summaries.
pub const SUMMARY_PERIOD_NS: u64 = 60_000_000_000;

/// The shortest time between two loud stall lines.
pub const LOUD_PERIOD_NS: u64 = 1_000_000_000;

/// p50, p99 and max of some nanosecond samples.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct Spread {
    pub n: usize,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

impl Spread {
    fn of(samples: &mut [u64]) -> Spread {
        samples.sort_unstable();
        let at = |q: f64| {
            let rank = ((q * samples.len() as f64).ceil() as usize).max(1);
            samples.get(rank - 1).copied().unwrap_or(0)
        };
        Spread {
            n: samples.len(),
            p50_ns: at(0.5),
            p99_ns: at(0.99),
            max_ns: samples.last().copied().unwrap_or(0),
        }
    }
}

/// How the worker paces its ticks (what the floor is measured under).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Pacing {
    pub period_ns: u64,
    /// Sleep until this long before each deadline, then spin.
    pub spin_ns: u64,
    /// Never sleep (`pacing = "busy"`).
    pub busy: bool,
}

/// What the first [`FLOOR_TICKS`] ticks measured.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Floor {
    pub pacing: Pacing,
    /// How late the sleeps woke (none under busy pacing).
    pub sleeps: Spread,
    /// How late the ticks started.
    pub ticks: Spread,
}

/// Collects the floor's samples; allocates once, when made.
#[derive(Debug)]
pub struct FloorSampler {
    pacing: Pacing,
    sleeps: Vec<u64>,
    ticks: Vec<u64>,
}

impl FloorSampler {
    pub fn new(pacing: Pacing) -> FloorSampler {
        FloorSampler {
            pacing,
            sleeps: Vec::with_capacity(FLOOR_TICKS),
            ticks: Vec::with_capacity(FLOOR_TICKS),
        }
    }

    /// One tick: how late its sleep woke (`None`: it did not sleep) and how late it started.
    /// The floor once the last of the [`FLOOR_TICKS`] ticks is in, then `None` again.
    pub fn record(&mut self, overshoot_ns: Option<u64>, late_ns: u64) -> Option<Floor> {
        if self.ticks.len() >= FLOOR_TICKS {
            return None;
        }
        if let Some(o) = overshoot_ns {
            self.sleeps.push(o);
        }
        self.ticks.push(late_ns);
        (self.ticks.len() == FLOOR_TICKS).then(|| Floor {
            pacing: self.pacing,
            sleeps: Spread::of(&mut self.sleeps),
            ticks: Spread::of(&mut self.ticks),
        })
    }
}

fn us(ns: u64) -> String {
    format!("{:.0} µs", ns as f64 / 1e3)
}

impl Floor {
    /// The start-up line: what the pacing can and cannot promise here.
    pub fn line(&self) -> String {
        let p = &self.pacing;
        let t = &self.ticks;
        let cannot = format!(
            "No pacing can hide a stall of the machine itself (load, a virtual machine's host): \
             ticks more than {} late are overruns, counted exactly and summarised at most once \
             a minute",
            us(p.period_ns)
        );
        if p.busy {
            return format!(
                "pacing: busy (never sleeps, one core spinning): a tick is late only when the \
                 OS takes the core away; the first {} ticks started p50 {}, p99 {}, max {} late. \
                 {cannot}",
                t.n,
                us(t.p50_ns),
                us(t.p99_ns),
                us(t.max_ns)
            );
        }
        let s = &self.sleeps;
        let hint = if s.p99_ns >= p.spin_ns {
            "; here the sleeps overshoot the margin: `pacing = \"busy\"` (one core) or a \
             larger `spin_us` takes their part away"
        } else {
            ""
        };
        format!(
            "pacing: sleep, then spin the last {spin} of each {period} tick: a tick starts on \
             time while its sleep wakes less than {spin} late. Here {n} sleeps woke p50 {}, \
             p99 {}, max {} late, and the first {} ticks started p99 {}, max {} late{hint}. \
             {cannot}",
            us(s.p50_ns),
            us(s.p99_ns),
            us(s.max_ns),
            t.n,
            us(t.p99_ns),
            us(t.max_ns),
            spin = us(p.spin_ns),
            period = us(p.period_ns),
            n = s.n,
        )
    }
}

/// The longest stall the dialect's own timing allows: its watchdog (a host that went quiet
/// this long is given up; a controller that stood still this long broke what it promises).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct StallBudget {
    pub ns: u64,
    /// The dialect's name.
    pub dialect: &'static str,
    /// The setting it comes from (`watchdog_ms`).
    pub key: &'static str,
}

/// The worker's running totals.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct Totals {
    pub overruns: u64,
    /// Runs of consecutive overruns (one stall makes every tick due during it late).
    pub stalls: u64,
}

/// A line to log.
#[derive(Clone, Debug, PartialEq)]
pub enum Line {
    /// The counts since the last summary (information).
    Summary(String),
    /// A stall that broke the dialect's timing (a warning).
    Loud(String),
}

/// The overrun lines: a summary at most once a minute, a loud line for a stall over budget.
#[derive(Clone, Debug)]
pub struct OverrunLog {
    budget: Option<StallBudget>,
    seen: Totals,
    /// Since the last summary.
    since: Instant,
    window: Totals,
    worst_ns: u64,
    over_budget: u64,
    next_summary: Instant,
    next_loud: Instant,
    /// Stalls over budget not given a loud line of their own.
    quiet_over_budget: u64,
}

impl OverrunLog {
    pub fn new(budget: Option<StallBudget>) -> OverrunLog {
        OverrunLog {
            budget,
            seen: Totals::default(),
            since: Instant::ZERO,
            window: Totals::default(),
            worst_ns: 0,
            over_budget: 0,
            next_summary: Instant::ZERO,
            next_loud: Instant::ZERO,
            quiet_over_budget: 0,
        }
    }

    /// True when the worker's totals moved since the last [`OverrunLog::observe`].
    pub fn moved(&self, totals: Totals) -> bool {
        totals.overruns > self.seen.overruns
    }

    /// The worker's `totals` at `now`, with the worst lateness since the last call that moved
    /// them (`worst_ns`): the lines to log now, if any.
    pub fn observe(&mut self, now: Instant, totals: Totals, worst_ns: u64) -> Vec<Line> {
        let mut lines = Vec::new();
        if self.moved(totals) {
            self.window.overruns += totals.overruns - self.seen.overruns;
            self.window.stalls += totals.stalls.saturating_sub(self.seen.stalls);
            self.seen = totals;
            self.worst_ns = self.worst_ns.max(worst_ns);
            if let Some(b) = self.budget.filter(|b| worst_ns > b.ns) {
                self.over_budget += 1;
                if now >= self.next_loud {
                    lines.push(Line::Loud(self.loud(b, worst_ns)));
                    self.next_loud = now.add_nanos(LOUD_PERIOD_NS);
                    self.quiet_over_budget = 0;
                } else {
                    self.quiet_over_budget += 1;
                }
            }
        }
        if self.window.overruns > 0 && now >= self.next_summary {
            lines.push(Line::Summary(self.summary(now)));
            self.window = Totals::default();
            self.worst_ns = 0;
            self.over_budget = 0;
            self.since = now;
            self.next_summary = now.add_nanos(SUMMARY_PERIOD_NS);
        }
        lines
    }

    fn loud(&self, b: StallBudget, worst_ns: u64) -> String {
        let more = match self.quiet_over_budget {
            0 => String::new(),
            n => format!(" ({n} more such stall(s) since the last of these lines)"),
        };
        format!(
            "PHYSICS STALLED {:.1} ms, longer than the {} dialect's watchdog ({} = {:.0} ms): \
             for that long the platform stood still and its feedback was stale, which the real \
             controller never does{more}",
            worst_ns as f64 / 1e6,
            b.dialect,
            b.key,
            b.ns as f64 / 1e6,
        )
    }

    fn summary(&self, now: Instant) -> String {
        let w = &self.window;
        let over = match (self.budget, self.over_budget) {
            (Some(b), n) if n > 0 => format!(", {n} of them longer than the watchdog ({})", b.key),
            _ => String::new(),
        };
        format!(
            "physics overruns from {:.1} s to {:.1} s: {} tick(s) more than a period late in {} \
             stall(s){over}, the worst {:.1} ms late ({} overruns in {} stalls in all; the next \
             summary in a minute at the earliest)",
            self.since.as_secs_f64(),
            now.as_secs_f64(),
            w.overruns,
            w.stalls,
            self.worst_ns as f64 / 1e6,
            self.seen.overruns,
            self.seen.stalls,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn budget() -> Option<StallBudget> {
        Some(StallBudget {
            ns: 500_000_000,
            dialect: "vmp",
            key: "watchdog_ms",
        })
    }

    fn at(s: f64) -> Instant {
        Instant::from_secs_f64(s)
    }

    /// An overrun a second for ten minutes (the flood of issue 26): the first gets a line at
    /// once, then one summary a minute carrying every count since the one before.
    #[test]
    fn an_overrun_a_second_gives_a_line_a_minute_with_every_count() {
        let mut log = OverrunLog::new(budget());
        let mut totals = Totals::default();
        let mut lines = Vec::new();
        // The driver looks 100 times a second; every second a stall of 3 overruns, 4 ms late.
        for k in 0..60_000u64 {
            let now = Instant(k * 10_000_000);
            let mut worst = 0;
            if k % 100 == 50 {
                totals.overruns += 3;
                totals.stalls += 1;
                worst = 4_000_000;
            }
            lines.extend(
                log.observe(now, totals, worst)
                    .into_iter()
                    .map(|l| (now, l)),
            );
        }
        assert_eq!(lines.len(), 10, "{lines:#?}");
        assert!(lines.iter().all(|(_, l)| matches!(l, Line::Summary(_))));
        let gaps: Vec<u64> = lines.windows(2).map(|w| w[1].0.since(w[0].0)).collect();
        assert!(gaps.iter().all(|&g| g >= 60 * S), "{gaps:?}");
        // The first line is the first overrun's; the counts of every line add up to the total.
        assert_eq!(lines[0].0, at(0.5));
        let counted: u64 = lines
            .iter()
            .map(|(_, l)| match l {
                Line::Summary(m) => m
                    .split(": ")
                    .nth(1)
                    .and_then(|r| r.split(' ').next())
                    .and_then(|n| n.parse::<u64>().ok())
                    .unwrap_or_else(|| panic!("{m}")),
                Line::Loud(m) => panic!("{m}"),
            })
            .sum();
        // The overruns after the last summary wait for the next one.
        let after_last = (599 - 540) * 3;
        assert_eq!(counted + after_last, totals.overruns);
        let Line::Summary(second) = &lines[1].1 else {
            unreachable!()
        };
        assert!(
            second.starts_with(
                "physics overruns from 0.5 s to 60.5 s: 180 tick(s) more than a period late in 60 stall(s), the worst 4.0 ms late"
            ),
            "{second}"
        );
    }

    /// A stall longer than the dialect's watchdog is a loud line at once, even right after a
    /// summary; a burst of them gives one a second, the rest counted in the next.
    #[test]
    fn a_stall_over_the_watchdog_is_loud_at_once_and_bounded() {
        let mut log = OverrunLog::new(budget());
        let t = |o, s| Totals {
            overruns: o,
            stalls: s,
        };
        assert_eq!(log.observe(at(1.0), t(2, 1), 3_000_000).len(), 1);
        let lines = log.observe(at(2.0), t(700, 2), 700_000_000);
        assert_eq!(lines.len(), 1, "{lines:?}");
        let Line::Loud(m) = &lines[0] else {
            panic!("{lines:?}")
        };
        assert!(
            m.starts_with("PHYSICS STALLED 700.0 ms, longer than the vmp dialect's watchdog (watchdog_ms = 500 ms)"),
            "{m}"
        );
        // Two more within the second: no line of their own, named in the next loud one.
        assert!(log.observe(at(2.3), t(1300, 3), 600_000_000).is_empty());
        assert!(log.observe(at(2.9), t(1900, 4), 600_000_000).is_empty());
        let lines = log.observe(at(3.1), t(2500, 5), 600_000_000);
        let [Line::Loud(m)] = &lines[..] else {
            panic!("{lines:?}")
        };
        assert!(
            m.ends_with("(2 more such stall(s) since the last of these lines)"),
            "{m}"
        );
        // The minute's summary counts all four over the watchdog.
        let lines = log.observe(at(61.0), t(2500, 5), 0);
        let [Line::Summary(m)] = &lines[..] else {
            panic!("{lines:?}")
        };
        assert!(
            m.contains("2498 tick(s) more than a period late in 4 stall(s), 4 of them longer than the watchdog (watchdog_ms), the worst 700.0 ms late (2500 overruns in 5 stalls in all"),
            "{m}"
        );
        // No overruns: no line, however long.
        assert!(log.observe(at(1000.0), t(2500, 5), 0).is_empty());
    }

    /// Without a budget (none known) nothing is loud; a stall under the budget is not either.
    #[test]
    fn short_stalls_are_only_summarised() {
        let mut log = OverrunLog::new(budget());
        let t = Totals {
            overruns: 400,
            stalls: 1,
        };
        let lines = log.observe(at(5.0), t, 400_000_000);
        assert!(matches!(&lines[..], [Line::Summary(_)]), "{lines:?}");
        let mut log = OverrunLog::new(None);
        let lines = log.observe(at(5.0), t, 40_000_000_000);
        assert!(matches!(&lines[..], [Line::Summary(_)]), "{lines:?}");
    }

    fn pacing(busy: bool) -> Pacing {
        Pacing {
            period_ns: 1_000_000,
            spin_ns: 200_000,
            busy,
        }
    }

    /// The floor is taken once, from exactly its ticks: quantiles of what was passed in.
    #[test]
    fn the_floor_is_the_first_ticks_quantiles_once() {
        let mut f = FloorSampler::new(pacing(false));
        let mut floor = None;
        for k in 0..FLOOR_TICKS as u64 {
            // Sleeps overshoot 0..199 µs (every tenth tick did not sleep); ticks 0 or 1 µs late.
            let sleep = (k % 10 != 0).then_some(k * 1000);
            if let Some(fl) = f.record(sleep, (k % 2) * 1000) {
                assert!(floor.is_none());
                floor = Some(fl);
            }
        }
        assert!(f.record(Some(5), 5).is_none(), "taken once");
        let fl = floor.expect("a floor after FLOOR_TICKS ticks");
        assert_eq!(fl.sleeps.n, 180);
        assert_eq!(fl.sleeps.max_ns, 199_000);
        assert_eq!(fl.ticks.n, FLOOR_TICKS);
        assert_eq!((fl.ticks.p50_ns, fl.ticks.max_ns), (0, 1000));
        let line = fl.line();
        assert!(
            line.starts_with("pacing: sleep, then spin the last 200 µs of each 1000 µs tick: a tick starts on time while its sleep wakes less than 200 µs late. Here 180 sleeps woke p50 "),
            "{line}"
        );
        assert!(
            !line.contains("busy"),
            "no hint when the margin holds: {line}"
        );
        assert!(line.contains("summarised at most once a minute"), "{line}");
    }

    /// Sleeps that overshoot the spin margin get the remedy named; busy pacing has no sleeps.
    #[test]
    fn the_floor_line_names_the_remedy_when_sleeps_overshoot() {
        let mut f = FloorSampler::new(pacing(false));
        let mut line = String::new();
        for _ in 0..FLOOR_TICKS {
            if let Some(fl) = f.record(Some(900_000), 700_000) {
                line = fl.line();
            }
        }
        assert!(line.contains("p99 900 µs"), "{line}");
        assert!(line.contains("`pacing = \"busy\"`"), "{line}");
        let mut f = FloorSampler::new(pacing(true));
        let mut line = String::new();
        for k in 0..FLOOR_TICKS as u64 {
            if let Some(fl) = f.record(None, k * 10) {
                line = fl.line();
            }
        }
        assert!(
            line.starts_with("pacing: busy (never sleeps, one core spinning)"),
            "{line}"
        );
        assert!(line.contains("max 2 µs late"), "{line}");
    }
}
