//! The comparison while it runs and the report at the end: the per-second line (worst channel
//! by NRMSE over a sliding window, the real controller's reply delay), the real side's
//! silences and its states or faults the model does not share, and the final JSON.

use std::collections::VecDeque;

use serde::Serialize;

/// No reply for longer than this while the host sends: the real side is silent.
pub const SILENCE_NS: u64 = 1_000_000_000;

/// A state that differs from the model's for longer than this is reported (transitions land
/// a tick or a network delay apart on the two sides).
pub const STATE_GRACE_S: f64 = 0.5;

/// Channels whose peak-to-peak range in the window is below this are not scored (as
/// `vmp compare`'s flat channels).
pub const FLAT_BELOW: f64 = 1e-6;

/// The sliding window of both sides' measured channels.
pub struct Window {
    pub span_s: f64,
    names: Vec<String>,
    /// (t, real, model) per channel.
    rows: VecDeque<(f64, Vec<f64>, Vec<f64>)>,
}

/// The worst channel over the window.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Worst {
    pub channel: String,
    pub nrmse_pct: f64,
}

impl Window {
    pub fn new(names: Vec<String>, span_s: f64) -> Window {
        Window {
            span_s,
            names,
            rows: VecDeque::new(),
        }
    }

    pub fn push(&mut self, t: f64, real: Vec<f64>, model: Vec<f64>) {
        self.rows.push_back((t, real, model));
        while self
            .rows
            .front()
            .is_some_and(|(t0, _, _)| t - t0 > self.span_s)
        {
            self.rows.pop_front();
        }
    }

    /// NRMSE % of each channel over the window (RMS(model − real) / peak-to-peak(real)), the
    /// flat ones left out.
    pub fn nrmse(&self) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        for (i, name) in self.names.iter().enumerate() {
            let (mut lo, mut hi, mut ss, mut k) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
            for (_, r, m) in &self.rows {
                let (Some(&a), Some(&b)) = (r.get(i), m.get(i)) else {
                    continue;
                };
                lo = lo.min(a);
                hi = hi.max(a);
                ss += (b - a) * (b - a);
                k += 1;
            }
            if k >= 2 && hi - lo >= FLAT_BELOW {
                out.push((name.clone(), (ss / k as f64).sqrt() / (hi - lo) * 100.0));
            }
        }
        out
    }

    pub fn worst(&self) -> Option<Worst> {
        self.nrmse()
            .into_iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(channel, nrmse_pct)| Worst { channel, nrmse_pct })
    }
}

/// A stretch of time something was wrong on the real side.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Episode {
    /// "silent", "state" or "fault".
    pub kind: &'static str,
    /// Shadow time, s (vmp rows use the controller's time; episodes always the shadow's).
    pub from_s: f64,
    /// None while it lasts.
    pub to_s: Option<f64>,
    pub detail: String,
}

/// The real controller's reply delays (host bytes → the next real bytes to that host), µs.
#[derive(Default)]
pub struct Delays {
    all: Vec<f64>,
    recent: Vec<f64>,
}

/// Delays kept for the final percentiles at most.
const MAX_DELAYS: usize = 1_000_000;

impl Delays {
    pub fn push(&mut self, us: f64) {
        if self.all.len() < MAX_DELAYS {
            self.all.push(us);
        }
        self.recent.push(us);
    }
    /// p50 of the delays since the last call.
    pub fn take_recent_p50(&mut self) -> Option<f64> {
        let mut r = std::mem::take(&mut self.recent);
        quantile(&mut r, 0.5)
    }
    pub fn summary(&self) -> DelaySummary {
        let mut a = self.all.clone();
        DelaySummary {
            samples: a.len(),
            p50_us: quantile(&mut a, 0.5),
            p99_us: quantile(&mut a, 0.99),
            max_us: a.last().copied(),
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct DelaySummary {
    pub samples: usize,
    pub p50_us: Option<f64>,
    pub p99_us: Option<f64>,
    pub max_us: Option<f64>,
}

/// The `q` quantile (nearest rank) of `v`, sorting it.
pub fn quantile(v: &mut [f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() as f64 * q).ceil() as usize).clamp(1, v.len()) - 1;
    Some(v[i])
}

/// Tracks the real side's silences and its disagreements with the model.
#[derive(Default)]
pub struct Watch {
    pub episodes: Vec<Episode>,
    /// The first host bytes since the last real reply (ns).
    waiting_since: Option<u64>,
    last_reply: Option<u64>,
    silent: Option<usize>,
    state_since: Option<(f64, u32, u32)>,
    state_open: Option<usize>,
    fault_open: Option<usize>,
}

impl Watch {
    /// The host sent at `t_ns`.
    pub fn host(&mut self, t_ns: u64) {
        self.waiting_since.get_or_insert(t_ns);
        self.check_silence(t_ns);
    }

    /// Is the real side silent at `now_ns`? Opens the episode when it starts being so.
    pub fn check_silence(&mut self, now_ns: u64) {
        let Some(w) = self.waiting_since else {
            return;
        };
        if self.silent.is_none() && now_ns.saturating_sub(w) > SILENCE_NS {
            let detail = match self.last_reply {
                Some(r) => format!(
                    "no reply from the real controller for {:.3} s while the host sends (last reply at {:.3} s)",
                    (now_ns - w) as f64 * 1e-9,
                    r as f64 * 1e-9
                ),
                None => "no reply from the real controller at all while the host sends".into(),
            };
            tracing::warn!("shadow: {:.3} s: {detail}", w as f64 * 1e-9);
            self.episodes.push(Episode {
                kind: "silent",
                from_s: w as f64 * 1e-9,
                to_s: None,
                detail,
            });
            self.silent = Some(self.episodes.len() - 1);
        }
    }

    /// The real side sent at `t_ns`.
    pub fn reply(&mut self, t_ns: u64) {
        self.last_reply = Some(t_ns);
        self.waiting_since = None;
        if let Some(i) = self.silent.take() {
            self.episodes[i].to_s = Some(t_ns as f64 * 1e-9);
            tracing::info!(
                "shadow: {:.3} s: the real controller answers again",
                t_ns as f64 * 1e-9
            );
        }
    }

    pub fn is_silent(&self) -> Option<f64> {
        self.silent.map(|i| self.episodes[i].from_s)
    }

    /// A real feedback at shadow time `t` s: its state and faults against the model's.
    pub fn compare_state(
        &mut self,
        t: f64,
        real: (u32, u32),
        model: (u32, u32),
        name: impl Fn(u32) -> String,
    ) {
        let (rs, rf) = real;
        let (ms, mf) = model;
        if rs != ms {
            let (since, _, _) = *self.state_since.get_or_insert((t, rs, ms));
            if self.state_open.is_none() && t - since > STATE_GRACE_S {
                let detail = format!(
                    "the real controller is {}, the model {}",
                    name(rs),
                    name(ms)
                );
                tracing::warn!("shadow: {since:.3} s: {detail}");
                self.episodes.push(Episode {
                    kind: "state",
                    from_s: since,
                    to_s: None,
                    detail,
                });
                self.state_open = Some(self.episodes.len() - 1);
            }
        } else {
            self.state_since = None;
            if let Some(i) = self.state_open.take() {
                self.episodes[i].to_s = Some(t);
            }
        }
        let extra = rf & !mf;
        if extra != 0 {
            if self.fault_open.is_none() {
                let detail = format!(
                    "the real controller reports fault bits {rf:#010x}, the model {mf:#010x}"
                );
                tracing::warn!("shadow: {t:.3} s: {detail}");
                self.episodes.push(Episode {
                    kind: "fault",
                    from_s: t,
                    to_s: None,
                    detail,
                });
                self.fault_open = Some(self.episodes.len() - 1);
            }
        } else if let Some(i) = self.fault_open.take() {
            self.episodes[i].to_s = Some(t);
        }
    }

    /// The open state or fault episode, for the line.
    pub fn open_disagreement(&self) -> Option<&Episode> {
        self.state_open
            .or(self.fault_open)
            .map(|i| &self.episodes[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_scores_channels_and_leaves_flat_ones_out() {
        let mut w = Window::new(vec!["a".into(), "flat".into()], 10.0);
        for k in 0..100 {
            let t = k as f64 * 0.01;
            let a = (t * 6.0).sin();
            w.push(t, vec![a, 1.0], vec![a + 0.01, 1.0]);
        }
        let n = w.nrmse();
        assert_eq!(n.len(), 1, "{n:?}");
        // RMS 0.01 over a peak-to-peak of ~2: 0.5 %.
        assert!((n[0].1 - 0.5).abs() < 0.05, "{n:?}");
        // Rows older than the span fall out.
        w.push(100.0, vec![0.0, 1.0], vec![0.0, 1.0]);
        assert!(w.nrmse().is_empty());
    }

    #[test]
    fn silence_opens_after_a_second_of_host_traffic_and_closes_on_a_reply() {
        let mut w = Watch::default();
        w.reply(0);
        for k in 1..=15u64 {
            w.host(k * 100_000_000);
        }
        assert_eq!(w.is_silent(), Some(0.1));
        w.reply(1_600_000_000);
        assert_eq!(w.is_silent(), None);
        assert_eq!(w.episodes.len(), 1);
        assert_eq!(w.episodes[0].to_s, Some(1.6));
    }

    #[test]
    fn a_state_the_model_does_not_share_is_reported_after_the_grace() {
        let mut w = Watch::default();
        let name = |c: u32| format!("s{c}");
        w.compare_state(0.0, (2, 0), (2, 0), name);
        w.compare_state(1.0, (4, 0), (2, 0), name);
        w.compare_state(1.2, (4, 0), (2, 0), name);
        assert!(w.episodes.is_empty());
        w.compare_state(1.6, (4, 1), (2, 0), name);
        assert_eq!(w.episodes.len(), 2);
        assert_eq!(w.episodes[0].kind, "state");
        assert_eq!(w.episodes[0].from_s, 1.0);
        assert_eq!(w.episodes[1].kind, "fault");
        w.compare_state(2.0, (2, 0), (2, 0), name);
        assert!(w.episodes.iter().all(|e| e.to_s == Some(2.0)));
    }
}
