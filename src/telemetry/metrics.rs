//! The Prometheus text exposition format (version 0.0.4): `# HELP`, `# TYPE`, then samples.
//!
//! Names are checked (`[a-zA-Z_:][a-zA-Z0-9_:]*`; a bad one is a bug, and is written with the
//! bad characters replaced by `_` rather than producing a page a scraper refuses); label values
//! are escaped (`\\`, `\"`, `\n`); numbers are Go-style (`+Inf`, `-Inf`, `NaN`).

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};

/// The kind of a metric family.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Kind {
    Counter,
    Gauge,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Counter => "counter",
            Kind::Gauge => "gauge",
        }
    }
}

/// A page of metrics being written.
#[derive(Clone, Debug, Default)]
pub struct Exposition {
    out: String,
}

/// The content type of the format.
pub const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

impl Exposition {
    pub fn new() -> Exposition {
        Exposition::default()
    }

    pub fn into_string(self) -> String {
        self.out
    }

    pub fn as_str(&self) -> &str {
        &self.out
    }

    fn head(&mut self, name: &str, help: &str, kind: &str) {
        let name = clean_name(name);
        let help = help.replace('\\', "\\\\").replace('\n', "\\n");
        let _ = writeln!(self.out, "# HELP {name} {help}");
        let _ = writeln!(self.out, "# TYPE {name} {kind}");
    }

    fn sample(&mut self, name: &str, labels: &[(&str, &str)], value: f64) {
        self.out.push_str(&clean_name(name));
        if !labels.is_empty() {
            self.out.push('{');
            for (i, (k, v)) in labels.iter().enumerate() {
                if i > 0 {
                    self.out.push(',');
                }
                let _ = write!(self.out, "{}=\"{}\"", clean_name(k), escape_label(v));
            }
            self.out.push('}');
        }
        let _ = writeln!(self.out, " {}", number(value));
    }

    /// One metric without labels.
    pub fn single(&mut self, name: &str, help: &str, kind: Kind, value: f64) {
        self.head(name, help, kind.name());
        self.sample(name, &[], value);
    }

    /// One family: a sample per label set.
    pub fn family<'a, I>(&mut self, name: &str, help: &str, kind: Kind, samples: I)
    where
        I: IntoIterator<Item = (Vec<(&'a str, &'a str)>, f64)>,
    {
        self.head(name, help, kind.name());
        for (labels, value) in samples {
            self.sample(name, &labels, value);
        }
    }

    /// A histogram: `buckets` are (upper bound, count in that bucket alone), in increasing
    /// order; written cumulatively with the `+Inf` bucket, `_sum` and `_count`.
    pub fn histogram(&mut self, name: &str, help: &str, buckets: &[(f64, u64)], sum: f64) {
        self.histogram_with_overflow(name, help, buckets, 0, sum);
    }

    /// A histogram with `over` samples above the last bound (counted only in `+Inf`).
    pub fn histogram_with_overflow(
        &mut self,
        name: &str,
        help: &str,
        buckets: &[(f64, u64)],
        over: u64,
        sum: f64,
    ) {
        self.head(name, help, "histogram");
        let bucket = format!("{name}_bucket");
        let mut total = 0u64;
        for &(le, n) in buckets {
            total = total.saturating_add(n);
            let le = number(le);
            self.sample(&bucket, &[("le", &le)], total as f64);
        }
        total = total.saturating_add(over);
        self.sample(&bucket, &[("le", "+Inf")], total as f64);
        self.sample(&format!("{name}_sum"), &[], sum);
        self.sample(&format!("{name}_count"), &[], total as f64);
    }

    /// `process_resident_memory_bytes` and `process_virtual_memory_bytes` of this process
    /// (Linux `/proc/self/statm`; nothing where it cannot be read).
    pub fn process_memory(&mut self) {
        if let Some(m) = process_memory() {
            self.single(
                "process_resident_memory_bytes",
                "Resident memory size in bytes.",
                Kind::Gauge,
                m.resident as f64,
            );
            self.single(
                "process_virtual_memory_bytes",
                "Virtual memory size in bytes.",
                Kind::Gauge,
                m.virtual_ as f64,
            );
        }
    }
}

/// A histogram the physics thread records into without locks (relaxed atomic adds: two per
/// sample) and the HTTP side reads: fixed upper bounds in ns, one bucket past the last.
#[derive(Debug)]
pub struct AtomicHistogram {
    bounds_ns: &'static [u64],
    buckets: Vec<AtomicU64>,
    sum_ns: AtomicU64,
}

/// Bounds for tick lateness: 1 µs … 100 ms.
pub const LATENESS_BOUNDS_NS: &[u64] = &[
    1_000,
    2_000,
    5_000,
    10_000,
    20_000,
    50_000,
    100_000,
    200_000,
    500_000,
    1_000_000,
    2_000_000,
    5_000_000,
    10_000_000,
    100_000_000,
];
/// Bounds for the step time (one tick's physics): 5 µs … 10 ms.
pub const STEP_BOUNDS_NS: &[u64] = &[
    5_000, 10_000, 15_000, 20_000, 30_000, 50_000, 75_000, 100_000, 200_000, 500_000, 1_000_000,
    10_000_000,
];

impl AtomicHistogram {
    pub fn new(bounds_ns: &'static [u64]) -> AtomicHistogram {
        AtomicHistogram {
            bounds_ns,
            buckets: (0..=bounds_ns.len()).map(|_| AtomicU64::new(0)).collect(),
            sum_ns: AtomicU64::new(0),
        }
    }

    /// One sample (wait-free).
    pub fn record(&self, ns: u64) {
        let i = self
            .bounds_ns
            .iter()
            .position(|&b| ns <= b)
            .unwrap_or(self.bounds_ns.len());
        self.buckets[i].fetch_add(1, Ordering::Relaxed);
        self.sum_ns.fetch_add(ns, Ordering::Relaxed);
    }

    pub fn count(&self) -> u64 {
        self.buckets.iter().map(|b| b.load(Ordering::Relaxed)).sum()
    }

    /// The upper bound (µs) of the bucket holding the q-quantile (0 when empty; past the last
    /// bound, the last bound).
    pub fn quantile_us(&self, q: f64) -> f64 {
        let counts: Vec<u64> = self
            .buckets
            .iter()
            .map(|b| b.load(Ordering::Relaxed))
            .collect();
        let total: u64 = counts.iter().sum();
        if total == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let i = i.min(self.bounds_ns.len() - 1);
                return self.bounds_ns[i] as f64 / 1e3;
            }
        }
        self.bounds_ns[self.bounds_ns.len() - 1] as f64 / 1e3
    }

    /// Write it in seconds (the samples past the last bound are only in `+Inf`).
    pub fn write(&self, e: &mut Exposition, name: &str, help: &str) {
        let buckets: Vec<(f64, u64)> = self
            .bounds_ns
            .iter()
            .zip(&self.buckets)
            .map(|(&b, c)| (b as f64 / 1e9, c.load(Ordering::Relaxed)))
            .collect();
        let over = self.buckets[self.bounds_ns.len()].load(Ordering::Relaxed);
        let sum = self.sum_ns.load(Ordering::Relaxed) as f64 / 1e9;
        e.histogram_with_overflow(name, help, &buckets, over, sum);
    }
}

/// This process's memory, bytes.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct ProcessMemory {
    pub resident: u64,
    pub virtual_: u64,
}

/// Read `/proc/self/statm` (pages) and convert with the page size.
pub fn process_memory() -> Option<ProcessMemory> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let mut it = s.split_whitespace().map(|x| x.parse::<u64>().ok());
    let size = it.next()??;
    let resident = it.next()??;
    let page = crate::sys::resource::page_size()?;
    Some(ProcessMemory {
        resident: resident * page,
        virtual_: size * page,
    })
}

/// A number as Prometheus reads it.
pub fn number(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v == f64::INFINITY {
        "+Inf".into()
    } else if v == f64::NEG_INFINITY {
        "-Inf".into()
    } else {
        format!("{v}")
    }
}

fn clean_name(name: &str) -> String {
    name.char_indices()
        .map(|(i, c)| {
            if c.is_ascii_alphabetic() || c == '_' || c == ':' || (i > 0 && c.is_ascii_digit()) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn escape_label(v: &str) -> String {
    let mut s = String::with_capacity(v.len());
    for c in v.chars() {
        match c {
            '\\' => s.push_str("\\\\"),
            '"' => s.push_str("\\\""),
            '\n' => s.push_str("\\n"),
            c => s.push(c),
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_histogram_is_cumulative_with_inf_sum_and_count() {
        let mut e = Exposition::new();
        e.histogram(
            "vmp_x_seconds",
            "X.",
            &[(1e-5, 3), (1e-4, 2), (1e-3, 0)],
            0.25,
        );
        let text = e.into_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(
            lines,
            [
                "# HELP vmp_x_seconds X.",
                "# TYPE vmp_x_seconds histogram",
                "vmp_x_seconds_bucket{le=\"0.00001\"} 3",
                "vmp_x_seconds_bucket{le=\"0.0001\"} 5",
                "vmp_x_seconds_bucket{le=\"0.001\"} 5",
                "vmp_x_seconds_bucket{le=\"+Inf\"} 5",
                "vmp_x_seconds_sum 0.25",
                "vmp_x_seconds_count 5",
            ]
        );
    }

    #[test]
    fn label_values_are_escaped_and_names_cleaned() {
        let mut e = Exposition::new();
        e.family(
            "vmp refusals",
            "Refusals\nby reason.",
            Kind::Counter,
            [(vec![("reason", "a \"b\"\\c\nd")], 2.0)],
        );
        let text = e.into_string();
        assert!(text.contains("# HELP vmp_refusals Refusals\\nby reason.\n"));
        assert!(text.contains("vmp_refusals{reason=\"a \\\"b\\\"\\\\c\\nd\"} 2\n"));
    }

    #[test]
    fn special_numbers_are_go_style() {
        assert_eq!(number(f64::INFINITY), "+Inf");
        assert_eq!(number(f64::NEG_INFINITY), "-Inf");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(1.5), "1.5");
    }

    #[test]
    fn an_atomic_histogram_counts_into_its_buckets() {
        let h = AtomicHistogram::new(&[1_000, 10_000]);
        for ns in [0, 1_000, 1_001, 10_000, 50_000] {
            h.record(ns);
        }
        assert_eq!(h.count(), 5);
        let mut e = Exposition::new();
        h.write(&mut e, "vmp_lateness_seconds", "L.");
        let text = e.into_string();
        assert!(
            text.contains("vmp_lateness_seconds_bucket{le=\"0.000001\"} 2\n"),
            "{text}"
        );
        assert!(
            text.contains("vmp_lateness_seconds_bucket{le=\"0.00001\"} 4\n"),
            "{text}"
        );
        assert!(
            text.contains("vmp_lateness_seconds_bucket{le=\"+Inf\"} 5\n"),
            "{text}"
        );
        assert!(text.contains("vmp_lateness_seconds_count 5\n"), "{text}");
        assert!(
            text.contains("vmp_lateness_seconds_sum 0.000062001\n"),
            "{text}"
        );
    }

    #[test]
    fn process_memory_is_read() {
        let m = process_memory().expect("/proc/self/statm on Linux");
        assert!(m.resident > 0 && m.virtual_ >= m.resident);
    }
}
