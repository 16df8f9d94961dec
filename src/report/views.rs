//! The trajectory views: every vehicle's true track seen from above (north up, east right,
//! at equal scale, as a map) and its altitude over time, with the formation drawn at a few
//! evenly spaced instants as markers joined by the graph's edges.
//!
//! The error figures say *how far* a vehicle is from its slot; these say *where* the
//! formation was, which is what a reader checks first after a live flight.

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::control::Graph;
use crate::report::events::{draw_event_markers, EVENT_COLOR};
use crate::report::plot::{draw_legend, draw_line, Plot, COLORS, MAX_VEHICLE_LINES};
use crate::report::trace::{col, Trace};

/// The formation is drawn at this many instants, first and last row included.
pub const SNAPSHOTS: usize = 5;

const EDGE_COLOR: RGBColor = RGBColor(120, 120, 120);
const MARGIN: u32 = 8;
const X_LABEL_AREA: u32 = 40;
const Y_LABEL_AREA: u32 = 80;
const WIDTH: u32 = 1000;

/// The row whose time is nearest `t_s` (`times_s` increasing); `None` if there are none.
pub fn nearest_row(times_s: &[f64], t_s: f64) -> Option<usize> {
    let after = times_s.partition_point(|&x| x < t_s);
    match (after.checked_sub(1), times_s.get(after)) {
        (Some(before), Some(&next)) if next - t_s < t_s - times_s[before] => Some(after),
        (Some(before), _) => Some(before),
        (None, Some(_)) => Some(after),
        (None, None) => None,
    }
}

/// The rows nearest `count` evenly spaced times from the first row's time to the last's,
/// each row at most once.
pub fn snapshot_rows(times_s: &[f64], count: usize) -> Vec<usize> {
    let (Some(&first), Some(&last)) = (times_s.first(), times_s.last()) else {
        return Vec::new();
    };
    let mut rows: Vec<usize> = (0..count)
        .filter_map(|k| {
            let a = if count > 1 {
                k as f64 / (count - 1) as f64
            } else {
                0.0
            };
            nearest_row(times_s, first + (last - first) * a)
        })
        .collect();
    rows.dedup();
    rows
}

/// The graph's edges between the first `shown` vehicles.
fn shown_edges(graph: &Graph, shown: usize) -> Vec<(usize, usize)> {
    graph
        .edges()
        .filter(|&(i, j, _)| i < shown && j < shown)
        .map(|(i, j, _)| (i, j))
        .collect()
}

/// (east, north) of vehicle `k` at `row`.
fn east_north(trace: &Trace, row: usize, k: usize) -> (f64, f64) {
    (trace.get(row, k, col::POS + 1), trace.get(row, k, col::POS))
}

fn finite(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// (lo, hi) of the finite values, or `None`.
fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    lo.is_finite().then_some((lo, hi))
}

/// The top view: east right, north up, equal scale on both axes.
#[derive(Debug, Clone, PartialEq)]
pub struct TopView {
    pub title: String,
    /// Per vehicle, its true (east, north) track, m.
    tracks: Vec<Vec<(f64, f64)>>,
    /// (time s, per vehicle (east, north)) at each snapshot.
    snapshots: Vec<(f64, Vec<(f64, f64)>)>,
    edges: Vec<(usize, usize)>,
    /// (label, per vehicle (east, north)) at each event within the trace.
    events: Vec<(String, Vec<(f64, f64)>)>,
    height: u32,
}

impl TopView {
    /// The first [`MAX_VEHICLE_LINES`] vehicles of `trace`, with the formation at
    /// [`SNAPSHOTS`] instants and each vehicle's position at every event marker (mission
    /// time s, label) marked with a cross.
    pub fn new(trace: &Trace, graph: &Graph, title: String, markers: &[(f64, String)]) -> Self {
        let shown = trace.vehicles().min(MAX_VEHICLE_LINES);
        let at_row = |row: usize| (0..shown).map(|k| east_north(trace, row, k)).collect::<Vec<_>>();
        let tracks = (0..shown)
            .map(|k| (0..trace.rows()).map(|r| east_north(trace, r, k)).collect())
            .collect();
        let snapshots = snapshot_rows(&trace.times_s, SNAPSHOTS)
            .into_iter()
            .map(|r| (trace.times_s[r], at_row(r)))
            .collect();
        let span = (
            trace.times_s.first().copied().unwrap_or(0.0),
            trace.times_s.last().copied().unwrap_or(0.0),
        );
        let events = markers
            .iter()
            .filter(|(t, _)| *t >= span.0 && *t <= span.1)
            .filter_map(|(t, label)| Some((label.clone(), at_row(nearest_row(&trace.times_s, *t)?))))
            .collect();
        let mut view = Self {
            title,
            tracks,
            snapshots,
            edges: shown_edges(graph, shown),
            events,
            height: 0,
        };
        view.height = view.fitting_height();
        view
    }

    /// (east, north) ranges of every finite track point.
    fn extents(&self) -> Option<((f64, f64), (f64, f64))> {
        let points = || self.tracks.iter().flatten().filter(|p| finite(p));
        Some((extent(points().map(|p| p.0))?, extent(points().map(|p| p.1))?))
    }

    /// A height that shows the data at equal scale without much blank space.
    fn fitting_height(&self) -> u32 {
        let plot_w = (WIDTH - 2 * MARGIN - Y_LABEL_AREA) as f64;
        let aspect = self.extents().map_or(1.0, |((e0, e1), (n0, n1))| {
            (n1 - n0).max(1.0) / (e1 - e0).max(1.0)
        });
        (plot_w * aspect).clamp(320.0, 760.0) as u32 + 2 * MARGIN + X_LABEL_AREA + 50
    }
}

impl Plot for TopView {
    fn size(&self) -> (u32, u32) {
        (WIDTH, self.height)
    }

    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
        root.fill(&WHITE).map_err(err)?;
        let body = root.titled(&self.title, ("sans-serif", 22)).map_err(err)?;
        let (w, h) = body.dim_in_pixel();
        let plot_w = w.saturating_sub(2 * MARGIN + Y_LABEL_AREA).max(1) as f64;
        let plot_h = h.saturating_sub(2 * MARGIN + X_LABEL_AREA).max(1) as f64;
        // Equal scale: the larger of the two m/px fits the data; the other axis widens.
        let ((e0, e1), (n0, n1)) = self.extents().unwrap_or(((-1.0, 1.0), (-1.0, 1.0)));
        let pad = 0.06 * (e1 - e0).max(n1 - n0).max(10.0);
        let m_per_px = ((e1 - e0 + 2.0 * pad) / plot_w).max((n1 - n0 + 2.0 * pad) / plot_h);
        let (ec, nc) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
        let (half_e, half_n) = (plot_w * m_per_px / 2.0, plot_h * m_per_px / 2.0);
        let mut chart = ChartBuilder::on(&body)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(ec - half_e..ec + half_e, nc - half_n..nc + half_n)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("east y (m)")
            .y_desc("north x (m)")
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        for (k, track) in self.tracks.iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            let points: Vec<(f64, f64)> = track.iter().copied().filter(finite).collect();
            draw_line(&mut chart, &points, color, &format!("UAV{}", k + 1))?;
        }
        for (t, at) in &self.snapshots {
            draw_formation(chart.plotting_area(), at, &self.edges)?;
            if let Some(centre) = centroid(at) {
                let label = EmptyElement::at(centre)
                    + Text::new(format!("t = {t:.1} s"), (4, -16), ("sans-serif", 12));
                chart.plotting_area().draw(&label).map_err(err)?;
            }
        }
        for (label, at) in &self.events {
            for p in at.iter().filter(|p| finite(p)) {
                chart
                    .plotting_area()
                    .draw(&Cross::new(*p, 5, EVENT_COLOR.stroke_width(2)))
                    .map_err(err)?;
            }
            if let Some(&first) = at.iter().find(|p| finite(p)) {
                let text = EmptyElement::at(first)
                    + Text::new(
                        label.clone(),
                        (6, 4),
                        ("sans-serif", 12).into_font().color(&EVENT_COLOR),
                    );
                chart.plotting_area().draw(&text).map_err(err)?;
            }
        }
        draw_legend(&mut chart, self.tracks.len())
    }
}

/// The mean of the finite points, or `None`.
fn centroid(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let (n, e, no) = points
        .iter()
        .filter(|p| finite(p))
        .fold((0usize, 0.0, 0.0), |(n, e, no), p| (n + 1, e + p.0, no + p.1));
    (n > 0).then(|| (e / n as f64, no / n as f64))
}

/// Markers at each vehicle's position joined by the graph's edges.
fn draw_formation<DB, CT>(
    area: &DrawingArea<DB, CT>,
    at: &[(f64, f64)],
    edges: &[(usize, usize)],
) -> Result<()>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
    for &(i, j) in edges {
        if finite(&at[i]) && finite(&at[j]) {
            area.draw(&PathElement::new(vec![at[i], at[j]], EDGE_COLOR.stroke_width(1)))
                .map_err(err)?;
        }
    }
    for (k, p) in at.iter().enumerate().filter(|(_, p)| finite(p)) {
        let color = COLORS[k % COLORS.len()];
        area.draw(&Circle::new(*p, 4, color.filled())).map_err(err)?;
        area.draw(&Circle::new(*p, 4, BLACK.stroke_width(1)))
            .map_err(err)?;
    }
    Ok(())
}

/// Altitude over time, with the formation's altitudes joined by the graph's edges at each
/// snapshot and the event markers on the time axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AltitudeView {
    pub title: String,
    /// Per vehicle, (time s, altitude m).
    lines: Vec<Vec<(f64, f64)>>,
    /// (time s, per vehicle altitude m) at each snapshot.
    snapshots: Vec<(f64, Vec<f64>)>,
    edges: Vec<(usize, usize)>,
    markers: Vec<(f64, String)>,
}

impl AltitudeView {
    /// The first [`MAX_VEHICLE_LINES`] vehicles of `trace`, with the formation at
    /// [`SNAPSHOTS`] instants and a dashed line at each event marker (mission time s, label).
    pub fn new(trace: &Trace, graph: &Graph, title: String, markers: &[(f64, String)]) -> Self {
        let shown = trace.vehicles().min(MAX_VEHICLE_LINES);
        let up = col::POS + 2;
        Self {
            title,
            lines: (0..shown).map(|k| trace.series(k, up)).collect(),
            snapshots: snapshot_rows(&trace.times_s, SNAPSHOTS)
                .into_iter()
                .map(|r| {
                    (
                        trace.times_s[r],
                        (0..shown).map(|k| trace.get(r, k, up)).collect(),
                    )
                })
                .collect(),
            edges: shown_edges(graph, shown),
            markers: markers.to_vec(),
        }
    }
}

impl Plot for AltitudeView {
    fn size(&self) -> (u32, u32) {
        (WIDTH, 480)
    }

    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
        root.fill(&WHITE).map_err(err)?;
        let body = root.titled(&self.title, ("sans-serif", 22)).map_err(err)?;
        let t_max = self
            .lines
            .iter()
            .filter_map(|l| l.last().map(|p| p.0))
            .fold(1e-9, f64::max);
        let (lo, hi) = extent(self.lines.iter().flatten().map(|p| p.1)).unwrap_or((-1.0, 1.0));
        let pad = ((hi - lo) * 0.06).max(1.0);
        let (lo, hi) = (lo - pad, hi + pad);
        let mut chart = ChartBuilder::on(&body)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(0.0..t_max, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("altitude z up (m)")
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        for (k, line) in self.lines.iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            let points: Vec<(f64, f64)> = line.iter().copied().filter(finite).collect();
            draw_line(&mut chart, &points, color, &format!("UAV{}", k + 1))?;
        }
        for (t, alt) in &self.snapshots {
            let at: Vec<(f64, f64)> = alt.iter().map(|z| (*t, *z)).collect();
            draw_formation(chart.plotting_area(), &at, &self.edges)?;
        }
        draw_event_markers(
            chart.plotting_area(),
            &self.markers,
            (0.0, t_max),
            (lo, hi),
            false,
            true,
        )?;
        draw_legend(&mut chart, self.lines.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_row_picks_the_closer_neighbour() {
        let t = [0.0, 1.0, 2.0, 3.0];
        assert_eq!(nearest_row(&t, -5.0), Some(0));
        assert_eq!(nearest_row(&t, 0.4), Some(0));
        assert_eq!(nearest_row(&t, 0.6), Some(1));
        assert_eq!(nearest_row(&t, 2.0), Some(2));
        assert_eq!(nearest_row(&t, 9.0), Some(3));
        assert_eq!(nearest_row(&[], 1.0), None);
    }

    #[test]
    fn snapshots_span_the_trace_evenly_without_repeats() {
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.1).collect();
        assert_eq!(snapshot_rows(&t, 5), vec![0, 25, 50, 75, 100]);
        assert_eq!(snapshot_rows(&t[..2], 5), vec![0, 1]);
        assert_eq!(snapshot_rows(&t[..1], 5), vec![0]);
        assert!(snapshot_rows(&[], 5).is_empty());
    }
}
