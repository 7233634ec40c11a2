//! `--plot`: one panel per channel, A and B overlaid, B − A in its own thin panel below.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::analysis::{AlignedChannel, Alignment, Report};
use super::format_sig;

/// Why the plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot write the plot: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

const COLOR_A: RGBColor = RGBColor(31, 119, 180);
const COLOR_B: RGBColor = RGBColor(230, 85, 13);
const COLOR_DIFF: RGBColor = RGBColor(117, 60, 160);
const COLOR_WORST: RGBColor = RGBColor(200, 0, 0);
const GRID: RGBColor = RGBColor(225, 225, 225);

const PANEL_W: u32 = 540;
const PANEL_H: u32 = 260;
const HEADER_H: u32 = 64;

/// Labels of the two recordings in the plot's header (usually their file names).
#[derive(Debug, Clone)]
pub struct PlotLabels {
    pub a: String,
    pub b: String,
}

/// Draws `al` (what `report` was computed from) into an SVG file at `path`.
pub fn write_svg(
    path: &Path,
    al: &Alignment,
    report: &Report,
    labels: &PlotLabels,
) -> Result<(), PlotError> {
    let n = al.channels.len().max(1);
    let cols = n.min(3);
    let rows = n.div_ceil(cols);
    let (w, h) = (PANEL_W * cols as u32, HEADER_H + PANEL_H * rows as u32 + 10);
    svg_file(path, (w, h), |root| {
        draw(root, al, report, labels, (rows, cols))
    })
}

/// Why drawing into an SVG failed.
pub type DrawResult<T> = Result<T, DrawingAreaErrorKind<std::io::Error>>;

/// An SVG file of `size` at `path`, drawn by `draw` (also `vmp cue --plot`'s and `vmp omct
/// --plot`'s).
pub fn svg_file(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> DrawResult<()>,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let root = SVGBackend::new(path, size).into_drawing_area();
    draw(&root).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    drop(root);
    // The SVG backend reports write errors only through `present`, which it also calls on drop;
    // make sure a file really is there.
    match std::fs::metadata(path) {
        Ok(m) if m.len() > 0 => Ok(()),
        Ok(_) => Err(err(&"the file is empty")),
        Err(e) => Err(err(&e)),
    }
}

fn draw(
    root: &DrawingArea<SVGBackend<'_>, Shift>,
    al: &Alignment,
    report: &Report,
    labels: &PlotLabels,
    (rows, cols): (usize, usize),
) -> DrawResult<()> {
    root.fill(&WHITE)?;
    let (header, body) = root.split_vertically(HEADER_H);
    draw_header(&header, al, report, labels)?;
    let body = body.margin(0, 10, 0, 0);
    let cells = body.split_evenly((rows, cols));
    for (i, (ch, cell)) in al.channels.iter().zip(cells.iter()).enumerate() {
        let figures = report.channels.get(i);
        let worst = report.worst == Some(i);
        let mut caption = ch.name.clone();
        match figures.and_then(|c| c.nrmse_pct) {
            Some(p) => caption.push_str(&format!(" · NRMSE {p:.3} %")),
            None => caption.push_str(" · flat (not scored)"),
        }
        if let Some(d) = figures.and_then(|c| c.delay) {
            caption.push_str(&format!(" · delay {:+.1} ms", d.seconds * 1e3));
        }
        if let Some(s) = ch.smoothing_s {
            caption.push_str(&format!(" · {} ms avg", format_sig(s * 1e3)));
        }
        if worst {
            caption.push_str(" · WORST");
        }
        draw_panel(cell, (&caption, worst), al, ch)?;
    }
    Ok(())
}

fn draw_header(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    al: &Alignment,
    report: &Report,
    labels: &PlotLabels,
) -> DrawResult<()> {
    let title = match report.worst_channel() {
        Some(c) => format!(
            "B vs A: worst channel {} with NRMSE {:.3} %",
            c.name,
            c.nrmse_pct.unwrap_or(0.0)
        ),
        None => "B vs A: no channel scored (all flat)".to_string(),
    };
    area.draw(&Text::new(
        title,
        (12, 8),
        ("sans-serif", 20).into_font().style(FontStyle::Bold),
    ))?;
    let small = ("sans-serif", 14).into_font();
    let y = 40;
    area.draw(&PathElement::new(
        vec![(12, y), (40, y)],
        COLOR_A.stroke_width(2),
    ))?;
    area.draw(&Text::new(
        format!("A: {}", labels.a),
        (46, y - 8),
        small.clone(),
    ))?;
    let x = 46 + 8 * (labels.a.chars().count() as i32 + 3).clamp(10, 60);
    area.draw(&PathElement::new(
        vec![(x, y), (x + 28, y)],
        COLOR_B.stroke_width(2),
    ))?;
    area.draw(&Text::new(
        format!("B: {}", labels.b),
        (x + 34, y - 8),
        small.clone(),
    ))?;
    let x = x + 34 + 8 * (labels.b.chars().count() as i32 + 3).clamp(10, 60);
    area.draw(&PathElement::new(
        vec![(x, y), (x + 28, y)],
        COLOR_DIFF.stroke_width(2),
    ))?;
    area.draw(&Text::new(
        format!(
            "B − A (lower panel) · time axis in s · overlap {}–{} s",
            format_sig(al.overlap.t_start),
            format_sig(al.overlap.t_end)
        ),
        (x + 34, y - 8),
        small,
    ))?;
    Ok(())
}

/// One channel's panel: A and B over the overlap (`caption`, bold if it is the `worst`), and
/// below it their difference.
fn draw_panel(
    cell: &DrawingArea<SVGBackend<'_>, Shift>,
    caption: (&str, bool),
    al: &Alignment,
    ch: &AlignedChannel,
) -> DrawResult<()> {
    let cell = cell.margin(4, 6, 4, 4);
    let (_, ch_px) = cell.dim_in_pixel();
    let (top, bottom) = cell.split_vertically(ch_px * 70 / 100);
    let bottom = bottom.margin(6, 0, 0, 0);
    let (t0, t1) = (al.overlap.t_start, al.overlap.t_end);
    let window = Window {
        t0,
        t1: if t1 > t0 { t1 } else { t0 + 1.0 },
        buckets: (PANEL_W as usize).max(2),
    };
    let unit = crate::recording::col::unit(&ch.name).unwrap_or("");
    draw_signals(
        &top,
        (caption.0, caption.1, unit),
        &window,
        (&al.t, &ch.a),
        (&al.b_t, &ch.b_own),
    )?;
    let diff: Vec<f64> = ch.b.iter().zip(&ch.a).map(|(b, a)| b - a).collect();
    draw_difference(&bottom, &window, unit, (&al.t, &diff))
}

/// The time span a panel shows, and how many points a series is decimated to.
struct Window {
    t0: f64,
    t1: f64,
    buckets: usize,
}

/// A (`(t, a)`) and B (`(b_t, b)`, at its own times) in one chart.
fn draw_signals(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    (caption, worst, unit): (&str, bool, &str),
    w: &Window,
    (t, a): (&[f64], &[f64]),
    (b_t, b): (&[f64], &[f64]),
) -> DrawResult<()> {
    let (t0, t1) = (w.t0, w.t1);
    let (lo, hi) = padded_range(a.iter().chain(inside(b_t, b, t0, t1)));
    let span = hi - lo;
    let y_fmt = move |v: &f64| format_axis(*v, span);
    let caption_style = ("sans-serif", 14)
        .into_font()
        .style(if worst {
            FontStyle::Bold
        } else {
            FontStyle::Normal
        })
        .color(if worst { &COLOR_WORST } else { &BLACK });
    let mut chart = ChartBuilder::on(area)
        .caption(caption, caption_style)
        .margin_right(8)
        .x_label_area_size(0)
        .y_label_area_size(58)
        .build_cartesian_2d(t0..t1, lo..hi)?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .bold_line_style(GRID)
        .y_labels(5)
        .x_labels(8)
        .y_desc(unit)
        .y_label_formatter(&y_fmt)
        .label_style(("sans-serif", 11))
        .draw()?;
    chart.draw_series(LineSeries::new(
        decimate(t, a, t0, t1, w.buckets),
        COLOR_A.stroke_width(2),
    ))?;
    chart.draw_series(LineSeries::new(
        decimate(b_t, b, t0, t1, w.buckets),
        COLOR_B.stroke_width(1),
    ))?;
    Ok(())
}

/// B − A on A's times, around a zero line.
fn draw_difference(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    w: &Window,
    unit: &str,
    (t, diff): (&[f64], &[f64]),
) -> DrawResult<()> {
    let (t0, t1) = (w.t0, w.t1);
    let (lo, hi) = symmetric_range(diff);
    let span = hi - lo;
    let y_fmt = move |v: &f64| format_axis(*v, span);
    let x_fmt = move |v: &f64| format_axis(*v, t1 - t0);
    let mut chart = ChartBuilder::on(area)
        .margin_right(8)
        .x_label_area_size(32)
        .y_label_area_size(58)
        .build_cartesian_2d(t0..t1, lo..hi)?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .bold_line_style(GRID)
        .y_labels(3)
        .x_labels(8)
        .x_desc("t (s)")
        .y_desc(unit)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style(("sans-serif", 11))
        .draw()?;
    chart.draw_series(LineSeries::new(
        [(t0, 0.0), (t1, 0.0)],
        BLACK.mix(0.4).stroke_width(1),
    ))?;
    chart.draw_series(LineSeries::new(
        decimate(t, diff, t0, t1, w.buckets),
        COLOR_DIFF.stroke_width(1),
    ))?;
    chart.plotting_area().draw(&Text::new(
        "B − A ",
        (t1, hi),
        ("sans-serif", 11)
            .into_font()
            .color(&COLOR_DIFF)
            .pos(Pos::new(HPos::Right, VPos::Top)),
    ))?;
    Ok(())
}

/// An axis label: about 3 significant digits, trailing zeros dropped, and 0 for values that are
/// 0 but for rounding (|v| below 1e-9 of the axis span).
fn format_axis(v: f64, span: f64) -> String {
    if v.abs() <= 1e-9 * span.abs() {
        return "0".to_string();
    }
    let mag = v.abs().log10().floor();
    if !(-3.0..5.0).contains(&mag) {
        let s = format!("{v:.2e}");
        return match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
            }
            _ => s,
        };
    }
    let decimals = (2.0 - mag).max(0.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The values of `v` whose times lie in `[t0, t1]`.
fn inside<'a>(t: &'a [f64], v: &'a [f64], t0: f64, t1: f64) -> impl Iterator<Item = &'a f64> {
    t.iter()
        .zip(v)
        .filter(move |(x, _)| **x >= t0 && **x <= t1)
        .map(|(_, v)| v)
}

/// The smallest span of a signal axis, in the channel's unit (1 mm, 1 mrad, 1 mN·m): a flat
/// channel is drawn as a flat line, not magnified to its rounding noise.
const MIN_SPAN: f64 = 1e-3;

/// The smallest half-span of a difference axis: compare's default flat threshold
/// ([`super::analysis`]'s `flat_below`, 1e-6), below which it scores nothing.
const MIN_HALF_SPAN_DIFF: f64 = 1e-6;

/// Range of the values with 5 % headroom, at least [`MIN_SPAN`] wide (about their middle).
fn padded_range<'a>(values: impl Iterator<Item = &'a f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    let span = (hi - lo) * 1.1;
    let mid = 0.5 * (lo + hi);
    let half = 0.5 * span.max(MIN_SPAN).max(1e-3 * mid.abs());
    (mid - half, mid + half)
}

/// A range symmetric about 0 holding all values (the difference panel keeps 0 in the middle).
fn symmetric_range(values: &[f64]) -> (f64, f64) {
    let m = values.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let m = (m * 1.1).max(MIN_HALF_SPAN_DIFF);
    (-m, m)
}

/// At most about 2·`buckets` points of `(t, v)` within `[t0, t1]` that keep its look: per time
/// bucket its first, lowest, highest and last point, in time order.
fn decimate(t: &[f64], v: &[f64], t0: f64, t1: f64, buckets: usize) -> Vec<(f64, f64)> {
    let pts: Vec<(f64, f64)> = t
        .iter()
        .copied()
        .zip(v.iter().copied())
        .filter(|(x, _)| *x >= t0 && *x <= t1)
        .collect();
    if pts.len() <= 4 * buckets {
        return pts;
    }
    let width = (t1 - t0) / buckets as f64;
    let mut out = Vec::with_capacity(4 * buckets);
    let mut start = 0;
    while start < pts.len() {
        let bucket = ((pts[start].0 - t0) / width).floor();
        let mut end = start + 1;
        while end < pts.len() && ((pts[end].0 - t0) / width).floor() == bucket {
            end += 1;
        }
        let chunk = &pts[start..end];
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[imin].1 {
                imin = i;
            }
            if p.1 > chunk[imax].1 {
                imax = i;
            }
        }
        let mut keep = [0, imin, imax, chunk.len() - 1];
        keep.sort_unstable();
        let mut last = usize::MAX;
        for k in keep {
            if k != last {
                out.push(chunk[k]);
                last = k;
            }
        }
        start = end;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes_and_order() {
        let t: Vec<f64> = (0..100_000).map(|i| i as f64 * 1e-4).collect();
        let mut v: Vec<f64> = t.iter().map(|x| x.sin()).collect();
        v[54_321] = 50.0;
        let d = decimate(&t, &v, 0.0, 10.0, 100);
        assert!(d.len() <= 400, "{}", d.len());
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(d.iter().any(|p| p.1 == 50.0));
        assert_eq!(d.first(), Some(&(0.0, 0.0)));
    }

    #[test]
    fn axis_labels() {
        assert_eq!(format_axis(-1.388e-17, 0.2), "0");
        assert_eq!(format_axis(0.05, 0.2), "0.05");
        assert_eq!(format_axis(5e-10, 2e-9), "5e-10");
        assert_eq!(format_axis(-1.25e-6, 2e-6), "-1.25e-6");
        assert_eq!(format_axis(12.5, 20.0), "12.5");
    }

    #[test]
    fn ranges() {
        assert_eq!(symmetric_range(&[0.5, -2.0]), (-2.2, 2.2));
        let (lo, hi) = padded_range([3.0, 3.0].iter());
        assert!(lo < 3.0 && hi > 3.0);
        let (lo, hi) = padded_range([0.0, 10.0].iter());
        assert!(
            (lo + 0.5).abs() < 1e-12 && (hi - 10.5).abs() < 1e-12,
            "{lo} {hi}"
        );
        // A flat channel: a span of at least 1e-3 about its value, never its rounding noise.
        assert_eq!(padded_range([0.0, 0.0].iter()), (-5e-4, 5e-4));
        let (lo, hi) = padded_range([2.0, 2.0 + 1e-12].iter());
        assert!(hi - lo >= 1e-3 && lo < 2.0 && hi > 2.0, "{lo} {hi}");
        assert_eq!(symmetric_range(&[0.0; 4]), (-1e-6, 1e-6));
    }
}
