//! `--plot` of `vmp cue` and `vmp omct`: SVG panels of lines, one panel per axis (a cue run's
//! perceived motion over time) or per pair and quantity (the OMCT's Bode plots, against the
//! user's boundaries when given, the points outside them ringed).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

pub use crate::batch::compare::plot::PlotError;
use crate::batch::compare::plot::{svg_file, DrawResult};

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub color: RGBColor,
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

/// One panel: its lines, and points to ring (outside a boundary).
#[derive(Debug, Clone, Default)]
pub struct Panel {
    pub caption: String,
    pub x_label: String,
    pub y_label: String,
    /// The x values are log10 of what the axis labels show.
    pub log_x: bool,
    pub series: Vec<Series>,
    pub marks: Vec<(f64, f64)>,
}

pub const BLUE: RGBColor = RGBColor(31, 119, 180);
pub const ORANGE: RGBColor = RGBColor(230, 85, 13);
pub const GREEN: RGBColor = RGBColor(44, 160, 44);
pub const GREY: RGBColor = RGBColor(90, 90, 90);
pub const RED: RGBColor = RGBColor(200, 0, 0);
const GRID: RGBColor = RGBColor(225, 225, 225);

const PANEL_W: u32 = 440;
const PANEL_H: u32 = 250;
const HEADER_H: u32 = 56;

/// Draw `panels` in `cols` columns under `title` (and a legend of the first panel's lines)
/// into an SVG file at `path`.
pub fn write_svg(path: &Path, title: &str, panels: &[Panel], cols: usize) -> Result<(), PlotError> {
    let cols = cols.clamp(1, panels.len().max(1));
    let rows = panels.len().max(1).div_ceil(cols);
    let size = (PANEL_W * cols as u32, HEADER_H + PANEL_H * rows as u32 + 10);
    svg_file(path, size, |root| draw(root, title, panels, (rows, cols)))
}

fn draw(
    root: &DrawingArea<SVGBackend<'_>, Shift>,
    title: &str,
    panels: &[Panel],
    grid: (usize, usize),
) -> DrawResult<()> {
    root.fill(&WHITE)?;
    let (header, body) = root.split_vertically(HEADER_H);
    header.draw(&Text::new(
        title.to_string(),
        (12, 8),
        ("sans-serif", 18).into_font().style(FontStyle::Bold),
    ))?;
    let mut x = 12;
    let first = panels.first().map(|p| p.series.as_slice()).unwrap_or(&[]);
    for s in first.iter().filter(|s| !s.points.is_empty()) {
        header.draw(&PathElement::new(
            vec![(x, 40), (x + 26, 40)],
            s.color.stroke_width(2),
        ))?;
        header.draw(&Text::new(
            s.label.clone(),
            (x + 32, 33),
            ("sans-serif", 13).into_font(),
        ))?;
        x += 44 + 7 * s.label.chars().count() as i32;
    }
    let body = body.margin(0, 10, 0, 0);
    for (panel, cell) in panels.iter().zip(body.split_evenly(grid).iter()) {
        draw_panel(&cell.margin(4, 6, 4, 4), panel)?;
    }
    Ok(())
}

/// The range of `values` (finite only), padded by 5 %, never empty.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 + 1e-6 * lo.abs().max(hi.abs()));
    (lo - pad, hi + pad)
}

fn draw_panel(cell: &DrawingArea<SVGBackend<'_>, Shift>, p: &Panel) -> DrawResult<()> {
    let points = || {
        p.series
            .iter()
            .flat_map(|s| s.points.iter())
            .chain(&p.marks)
    };
    let (x0, x1) = range(points().map(|q| q.0));
    let (y0, y1) = range(points().map(|q| q.1));
    let mut chart = ChartBuilder::on(cell)
        .caption(&p.caption, ("sans-serif", 14))
        .x_label_area_size(30)
        .y_label_area_size(52)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let log_x = p.log_x;
    let x_fmt = move |v: &f64| {
        if log_x {
            format!("{:.3}", 10f64.powf(*v))
        } else {
            format!("{v:.0}")
        }
    };
    chart
        .configure_mesh()
        .light_line_style(GRID)
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .x_label_formatter(&x_fmt)
        .x_labels(6)
        .y_labels(6)
        .label_style(("sans-serif", 11))
        .draw()?;
    for s in &p.series {
        let style = s.color.stroke_width(if s.dashed { 1 } else { 2 });
        if s.dashed {
            chart.draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, style))?;
        } else {
            chart.draw_series(LineSeries::new(s.points.iter().copied(), style))?;
        }
    }
    chart.draw_series(
        p.marks
            .iter()
            .map(|&q| Circle::new(q, 6, RED.stroke_width(2))),
    )?;
    Ok(())
}

/// What a cue run's plot draws: the perceived motion of the vehicle, the simulated machine
/// and the ideal one, every `every`-th tick.
#[derive(Debug, Clone)]
pub struct CueTrace {
    every: u64,
    rate: f64,
    t: Vec<f64>,
    /// Per tick kept: perceived vehicle, simulated head, ideal head.
    perceived: Vec<[[f64; 6]; 3]>,
}

impl CueTrace {
    /// A trace of a run at `rate` Hz keeping about `per_s` ticks a second.
    pub fn new(rate: f64, per_s: f64) -> CueTrace {
        CueTrace {
            every: ((rate / per_s).round() as u64).max(1),
            rate,
            t: Vec::new(),
            perceived: Vec::new(),
        }
    }

    pub fn add(&mut self, tick: &super::cue::Tick<'_>) {
        let k = tick.snapshot.tick;
        if k % self.every == 0 {
            self.t.push(k as f64 / self.rate);
            self.perceived.push([
                tick.perceived_vehicle,
                tick.perceived_head,
                tick.perceived_ideal,
            ]);
        }
    }

    /// The plot: one panel per axis, the vehicle's perceived motion against the machine's
    /// and the ideal one's, each caption with the axis's scores.
    pub fn write_svg(
        &self,
        path: &Path,
        title: &str,
        report: &super::cue::CueReport,
    ) -> Result<(), PlotError> {
        let lines = [
            ("perceived in the vehicle", BLUE, false),
            ("perceived on the machine", ORANGE, false),
            ("perceived on the ideal machine", GREEN, true),
        ];
        let panels: Vec<Panel> = super::score::AXES
            .iter()
            .enumerate()
            .map(|(a, axis)| {
                let s = &report.machine.axes[a];
                Panel {
                    caption: format!(
                        "{axis} · rms {:.3} · false {:.1} % · missing {:.1} %",
                        s.rms, s.false_pct, s.missing_pct
                    ),
                    x_label: "t (s)".into(),
                    y_label: if a < 3 { "m/s² less rest" } else { "rad/s" }.into(),
                    log_x: false,
                    series: lines
                        .iter()
                        .enumerate()
                        .map(|(k, &(label, color, dashed))| Series {
                            label: label.into(),
                            color,
                            dashed,
                            points: self
                                .t
                                .iter()
                                .zip(&self.perceived)
                                .map(|(&t, p)| (t, p[k][a]))
                                .collect(),
                        })
                        .collect(),
                    marks: Vec::new(),
                }
            })
            .collect();
        write_svg(path, title, &panels, 3)
    }
}

/// The OMCT's Bode plots: per pair a gain panel (log gain) and a phase panel over log ω, the
/// simulated machine, the ideal one and the washout's transfer function, the user's
/// boundaries dashed and the tests outside them ringed.
pub fn omct_svg(
    path: &Path,
    title: &str,
    points: &[super::omct::Point],
    boundaries: Option<&super::boundary::Boundaries>,
    outside: &[super::boundary::Outside],
) -> Result<(), PlotError> {
    use super::omct::{gain_phase, pair_name, unit, PAIRS};
    let mut panels = Vec::new();
    for &pair in &PAIRS {
        let of: Vec<&super::omct::Point> = points.iter().filter(|p| p.pair == pair).collect();
        for (q, name) in [(0usize, "gain"), (1, "phase")] {
            let value = |h: nalgebra::Complex<f64>| {
                let (g, ph) = gain_phase(h);
                if q == 0 {
                    g.max(1e-12).log10()
                } else {
                    ph
                }
            };
            let line = |label: &str, color, dashed, h: &dyn Fn(&super::omct::Point) -> Option<nalgebra::Complex<f64>>| Series {
                label: label.to_string(),
                color,
                dashed,
                points: of
                    .iter()
                    .filter_map(|p| h(p).map(|h| (p.omega.log10(), value(h))))
                    .collect(),
            };
            let mut series = vec![
                line("simulated machine", ORANGE, false, &|p| p.machine),
                line("ideal machine", GREEN, false, &|p| Some(p.ideal)),
                line("washout transfer function", BLUE, true, &|p| {
                    Some(p.expected)
                }),
            ];
            if let Some(b) = boundaries {
                for (k, label) in [(2 * q, "boundary min"), (2 * q + 1, "boundary max")] {
                    let pts: Vec<(f64, f64)> = b
                        .rows
                        .iter()
                        .filter(|r| r.pair == pair)
                        .filter_map(|r| {
                            r.bounds[k]
                                .map(|v| (r.omega.log10(), if q == 0 { v.log10() } else { v }))
                        })
                        .collect();
                    if !pts.is_empty() {
                        series.push(Series {
                            label: label.into(),
                            color: GREY,
                            dashed: true,
                            points: pts,
                        });
                    }
                }
            }
            let marks = outside
                .iter()
                .filter(|o| o.pair == pair && o.quantity == name)
                .map(|o| {
                    let v = if q == 0 {
                        o.value.max(1e-12).log10()
                    } else {
                        o.value
                    };
                    (o.omega.log10(), v)
                })
                .collect();
            panels.push(Panel {
                caption: format!("{} {name}", pair_name(pair)),
                x_label: "ω (rad/s)".into(),
                y_label: if q == 0 {
                    format!("log10 gain ({})", unit(pair))
                } else {
                    "phase (°)".into()
                },
                log_x: true,
                series,
                marks,
            });
        }
    }
    write_svg(path, title, &panels, 4)
}
