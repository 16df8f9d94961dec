//! The figures: the paper's Figs. 3–11 as PNG and SVG, drawn with plotters, plus the top
//! and altitude views of [`views`](crate::report::views).
//!
//! Every time axis carries the scenario's event markers
//! ([`events`](crate::report::events)).

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::report::events::draw_event_markers;
use crate::report::header::{Law, ReportHeader};
use crate::report::metrics::MetricSample;
use crate::report::plot::{draw_legend, draw_line, write_plot, Plot, COLORS, MAX_VEHICLE_LINES};
use crate::report::trace::{col, Trace};
use crate::report::views::{AltitudeView, TopView};

/// One curve.
#[derive(Debug, Clone)]
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// One stacked panel of a figure.
#[derive(Debug, Clone)]
pub struct Panel {
    pub y_label: String,
    pub lines: Vec<Line>,
    /// Horizontal reference lines (value, label), drawn dashed in black.
    pub bounds: Vec<(f64, String)>,
    pub log_y: bool,
}

/// A figure of panels sharing the time axis.
#[derive(Debug, Clone)]
pub struct Figure {
    pub stem: String,
    pub title: String,
    pub panels: Vec<Panel>,
}

/// A figure written to disk as `stem.png` and `stem.svg`.
#[derive(Debug, Clone, PartialEq)]
pub struct Drawn {
    pub stem: String,
    pub title: String,
}

/// A [`Figure`] with the event markers of its time axis.
struct Timed<'a> {
    fig: &'a Figure,
    markers: &'a [(f64, String)],
}

impl Plot for Timed<'_> {
    fn size(&self) -> (u32, u32) {
        (1000, 220 * self.fig.panels.len() as u32 + 60)
    }

    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        draw(root, self.fig, self.markers)
    }
}

/// Writes `stem.png` and `stem.svg` into `dir`, with a dashed line at each marker
/// (mission time s, label).
pub fn render(dir: &Path, fig: &Figure, markers: &[(f64, String)]) -> Result<()> {
    write_plot(dir, &fig.stem, &Timed { fig, markers })
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure,
    markers: &[(f64, String)],
) -> Result<()> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
    root.fill(&WHITE).map_err(err)?;
    let body = root.titled(&fig.title, ("sans-serif", 22)).map_err(err)?;
    let areas = body.split_evenly((fig.panels.len(), 1));
    let t_max = fig
        .panels
        .iter()
        .flat_map(|p| p.lines.iter().flat_map(|l| l.points.last().map(|p| p.0)))
        .fold(1e-9, f64::max);
    for (k, (area, panel)) in areas.iter().zip(&fig.panels).enumerate() {
        let last = k + 1 == fig.panels.len();
        let (lo, hi) = y_range(panel, panel.log_y);
        let events = Events {
            markers,
            y_range: (lo, hi),
            labelled: k == 0,
        };
        if panel.log_y {
            draw_panel(area, panel, t_max, (lo..hi).log_scale(), last, &events)?;
        } else {
            draw_panel(area, panel, t_max, lo..hi, last, &events)?;
        }
    }
    Ok(())
}

/// The y range covering every finite point and bound, with a margin.
fn y_range(panel: &Panel, log: bool) -> (f64, f64) {
    let values = panel
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .chain(panel.bounds.iter().map(|b| b.0))
        .filter(|v| v.is_finite() && (!log || *v > 0.0));
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    if !lo.is_finite() {
        return if log { (1e-3, 1.0) } else { (-1.0, 1.0) };
    }
    if log {
        (lo.max(hi * 1e-8) / 2.0, hi * 2.0)
    } else {
        let pad = ((hi - lo) * 0.05).max(1e-9);
        (lo - pad, hi + pad)
    }
}

/// The event markers of one panel: its y range, and whether it carries their labels.
struct Events<'a> {
    markers: &'a [(f64, String)],
    y_range: (f64, f64),
    labelled: bool,
}

fn draw_panel<DB, Y>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    t_max: f64,
    y_spec: Y,
    show_x_label: bool,
    events: &Events,
) -> Result<()>
where
    DB: DrawingBackend,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(if show_x_label { 36 } else { 22 })
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_max, y_spec)
        .map_err(err)?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(panel.y_label.as_str())
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15));
    if show_x_label {
        mesh.x_desc("time (s)");
    }
    mesh.draw().map_err(err)?;
    for (k, line) in panel.lines.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let points: Vec<(f64, f64)> = line
            .points
            .iter()
            .copied()
            .filter(|p| p.1.is_finite() && (!panel.log_y || p.1 > 0.0))
            .collect();
        draw_line(&mut chart, &points, color, &line.label)?;
    }
    for (value, label) in &panel.bounds {
        let dashes = (0..40).map(|k| {
            let a = t_max * k as f64 / 40.0;
            PathElement::new(
                vec![(a, *value), (a + t_max / 80.0, *value)],
                BLACK.stroke_width(1),
            )
        });
        chart.draw_series(dashes).map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                label.clone(),
                (t_max * 0.82, *value),
                ("sans-serif", 12),
            )))
            .map_err(err)?;
    }
    draw_event_markers(
        chart.plotting_area(),
        events.markers,
        (0.0, t_max),
        events.y_range,
        panel.log_y,
        events.labelled,
    )?;
    draw_legend(&mut chart, panel.lines.len())
}

fn vehicle_panel(trace: &Trace, column: usize, y_label: &str) -> Panel {
    let lines = (0..trace.vehicles().min(MAX_VEHICLE_LINES))
        .map(|k| Line {
            label: format!("UAV{}", k + 1),
            points: trace.series(k, column),
        })
        .collect();
    Panel {
        y_label: y_label.to_string(),
        lines,
        bounds: Vec::new(),
        log_y: false,
    }
}

fn three_panels(trace: &Trace, base: usize, labels: [&str; 3]) -> Vec<Panel> {
    (0..3)
        .map(|j| vehicle_panel(trace, base + j, labels[j]))
        .collect()
}

fn mu_panels(runs: &[(&str, &[MetricSample])], log_y: bool, which: Mu) -> Panel {
    let lines = runs
        .iter()
        .map(|(name, series)| Line {
            label: name.to_string(),
            points: series.iter().map(|s| (s.t_s, which.value(s))).collect(),
        })
        .collect();
    Panel {
        y_label: format!("{} (m){}", which.name(), if log_y { ", log" } else { "" }),
        lines,
        bounds: Vec::new(),
        log_y,
    }
}

#[derive(Debug, Clone, Copy)]
enum Mu {
    One,
    Two,
    Formation,
}

impl Mu {
    fn value(self, s: &MetricSample) -> f64 {
        match self {
            Mu::One => s.mu1_m,
            Mu::Two => s.mu2_m.unwrap_or(f64::NAN),
            Mu::Formation => s.formation_error_m,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Mu::One => "μ1",
            Mu::Two => "μ2",
            Mu::Formation => "formation error",
        }
    }
}

/// The figures of one run, each time axis with the event `markers` (mission time s,
/// label). Returns what was written, in reading order.
pub fn run_figures(
    dir: &Path,
    s: &ReportHeader,
    trace: &Trace,
    series: &[MetricSample],
    markers: &[(f64, String)],
) -> Result<Vec<Drawn>> {
    let law = s.law.label();
    let title = |what: &str| format!("{what} — {} — {law}", s.name);
    let shown = if trace.vehicles() > MAX_VEHICLE_LINES {
        format!(" (first {MAX_VEHICLE_LINES} of {})", trace.vehicles())
    } else {
        String::new()
    };
    let keeping = if series.iter().any(|x| x.mu2_m.is_some()) {
        Mu::Two
    } else {
        Mu::Formation
    };
    let runs = [(s.name.as_str(), series)];
    let mut figures = vec![
        Figure {
            stem: "position_errors".into(),
            title: title(&format!("position tracking errors e_i1{shown}")),
            panels: three_panels(trace, col::E1, ["e1 x north (m)", "e1 y east (m)", "e1 z up (m)"]),
        },
        Figure {
            stem: "velocity_errors".into(),
            title: title(&format!("velocity tracking errors e_i2{shown}")),
            panels: three_panels(trace, col::E2, ["e2 x (m/s)", "e2 y (m/s)", "e2 z (m/s)"]),
        },
        Figure {
            stem: "mu".into(),
            title: title("formation tracking μ1 and keeping μ2"),
            panels: vec![mu_panels(&runs, false, Mu::One), mu_panels(&runs, false, keeping)],
        },
        Figure {
            stem: "mu_log".into(),
            title: title("formation tracking μ1 and keeping μ2 (log)"),
            panels: vec![mu_panels(&runs, true, Mu::One), mu_panels(&runs, true, keeping)],
        },
    ];
    let b = s.bounds;
    let mut forces = three_panels(trace, col::APPLIED, ["T (N)", "L sin φ (N)", "L cos φ (N)"]);
    for (j, p) in forces.iter_mut().enumerate() {
        p.bounds = vec![
            (b.hi_n[j], format!("+{:.0} N", b.hi_n[j])),
            (b.lo_n[j], format!("{:.0} N", b.lo_n[j])),
        ];
    }
    figures.push(Figure {
        stem: "forces".into(),
        title: title(&format!("applied force F_i{shown}")),
        panels: forces,
    });
    match s.law {
        Law::Backstepping => {
            figures.push(Figure {
                stem: "command_filter".into(),
                title: title(&format!("command filter ξ_i{shown}")),
                panels: three_panels(trace, col::XI, ["ξ x (N)", "ξ y (N)", "ξ z (N)"]),
            });
            figures.push(Figure {
                stem: "estimates".into(),
                title: title(&format!("mass estimate m̂_i{shown}")),
                panels: vec![vehicle_panel(trace, col::M_HAT, "m̂ (kg)")],
            });
        }
        Law::FaultTolerant => figures.push(Figure {
            stem: "estimates".into(),
            title: title(&format!("adaptive estimates{shown}")),
            panels: vec![
                vehicle_panel(trace, col::M_HAT, "m̂ (kg)"),
                vehicle_panel(trace, col::THETA, "θ̂ x (N)"),
                vehicle_panel(trace, col::D_HAT, "D̂ (N)"),
            ],
        }),
    }
    let mut drawn = Vec::with_capacity(figures.len() + 2);
    for f in &figures {
        render(dir, f, markers)?;
        drawn.push(Drawn {
            stem: f.stem.clone(),
            title: f.title.clone(),
        });
    }
    let top = TopView::new(
        trace,
        &s.graph,
        title(&format!("top view, north up{shown}")),
        markers,
    );
    write_plot(dir, "top_view", &top)?;
    drawn.push(Drawn {
        stem: "top_view".into(),
        title: top.title,
    });
    let altitude = AltitudeView::new(trace, &s.graph, title(&format!("altitude{shown}")), markers);
    write_plot(dir, "altitude", &altitude)?;
    drawn.push(Drawn {
        stem: "altitude".into(),
        title: altitude.title,
    });
    Ok(drawn)
}

/// The separation figure (issue #18): the smallest distance between two vehicles against
/// D_s, and how many vehicles' safety filters acted, over mission time.
pub fn separation_figure(
    dir: &Path,
    s: &ReportHeader,
    series: &[crate::report::separation::SeparationSample],
    min_separation_m: f64,
    markers: &[(f64, String)],
) -> Result<Drawn> {
    let fig = Figure {
        stem: "separation".into(),
        title: format!("separation and the safety filter — {}", s.name),
        panels: vec![
            Panel {
                y_label: "closest pair (m)".into(),
                lines: vec![Line {
                    label: "min separation".into(),
                    points: series
                        .iter()
                        .filter(|x| x.min_separation_m.is_finite())
                        .map(|x| (x.t_s, x.min_separation_m))
                        .collect(),
                }],
                bounds: vec![(min_separation_m, format!("D_s = {min_separation_m} m"))],
                log_y: false,
            },
            Panel {
                y_label: "vehicles filtering".into(),
                lines: vec![Line {
                    label: "filter active".into(),
                    points: series.iter().map(|x| (x.t_s, x.filtering as f64)).collect(),
                }],
                bounds: Vec::new(),
                log_y: false,
            },
        ],
    };
    render(dir, &fig, markers)?;
    Ok(Drawn {
        stem: fig.stem,
        title: fig.title,
    })
}

/// μ1 and μ2 of several runs on shared axes (the paper's Figs. 10–11), with the event
/// `markers` on the time axis.
pub fn comparison(
    dir: &Path,
    runs: &[(&str, &[MetricSample])],
    markers: &[(f64, String)],
) -> Result<Vec<String>> {
    let keeping = if runs.iter().all(|(_, s)| s.iter().any(|x| x.mu2_m.is_some())) {
        Mu::Two
    } else {
        Mu::Formation
    };
    let names: Vec<&str> = runs.iter().map(|r| r.0).collect();
    let figures = [
        Figure {
            stem: "compare_mu1".into(),
            title: format!("formation tracking μ1: {}", names.join(" vs ")),
            panels: vec![mu_panels(runs, false, Mu::One), mu_panels(runs, true, Mu::One)],
        },
        Figure {
            stem: "compare_mu2".into(),
            title: format!("formation keeping {}: {}", keeping.name(), names.join(" vs ")),
            panels: vec![mu_panels(runs, false, keeping), mu_panels(runs, true, keeping)],
        },
    ];
    for f in &figures {
        render(dir, f, markers)?;
    }
    Ok(figures.into_iter().map(|f| f.stem).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{self, RunOptions};

    fn drawn_with_markers(config: &str, markers: &[(f64, String)]) -> (tempfile::TempDir, Vec<Drawn>) {
        let s = crate::scenario::parse(config, "test.toml").unwrap();
        let options = RunOptions {
            duration_s: Some(3.0),
            seed: None,
            record_trace: true,
        };
        let result = sim::run(&s, &options);
        let dir = tempfile::tempdir().unwrap();
        let trace = result.trace.as_ref().unwrap();
        let drawn = run_figures(dir.path(), &s.report_header(), trace, &result.series, markers).unwrap();
        (dir, drawn)
    }

    #[test]
    fn every_figure_marks_the_events_within_the_run() {
        let markers = [
            (1.0, "gust on".to_string()),
            (2.5, "UAV3 fault".to_string()),
            (99.0, "after the end".to_string()),
        ];
        for (config, count) in [
            (include_str!("../../configs/paper-backstepping.toml"), 9),
            (include_str!("../../configs/paper-fault-tolerant.toml"), 8),
        ] {
            let (dir, drawn) = drawn_with_markers(config, &markers);
            let stems: Vec<&str> = drawn.iter().map(|d| d.stem.as_str()).collect();
            assert_eq!(stems.len(), count, "{stems:?}");
            assert!(stems.contains(&"top_view") && stems.contains(&"altitude"));
            for stem in stems {
                assert!(dir.path().join(format!("{stem}.png")).is_file(), "{stem}.png");
                let svg = std::fs::read_to_string(dir.path().join(format!("{stem}.svg"))).unwrap();
                assert!(
                    svg.contains("gust on") && svg.contains("UAV3 fault"),
                    "{stem} lacks a marker"
                );
                assert!(
                    !svg.contains("after the end"),
                    "{stem} draws a marker outside the run"
                );
            }
        }
    }
}
