//! Plotting primitives shared by the figures and the trajectory views: the palette, the
//! font, the legend, and writing a plot as PNG and SVG.
//!
//! Text uses DejaVu Sans from the `dejavu` crate through plotters' ab_glyph backend, so no
//! system font library is needed.

use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

/// Per-vehicle figures show at most this many vehicles.
pub(crate) const MAX_VEHICLE_LINES: usize = 12;

pub(crate) const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            // The bytes are a valid TTF shipped by the dejavu crate.
            let _ = plotters::style::register_font("sans-serif", style, dejavu::sans::regular());
        }
    });
}

/// Something plotters can draw on any backend, in pixels of `size`.
pub(crate) trait Plot {
    fn size(&self) -> (u32, u32);
    fn draw_on<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Writes `plot` as `stem.png` and `stem.svg` into `dir`.
pub(crate) fn write_plot(dir: &Path, stem: &str, plot: &impl Plot) -> Result<()> {
    register_font();
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, plot.size()).into_drawing_area();
        plot.draw_on(&root)
            .with_context(|| format!("drawing {}", png.display()))?;
        root.present()
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("writing {}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, plot.size()).into_drawing_area();
        plot.draw_on(&root)
            .with_context(|| format!("drawing {}", svg.display()))?;
        root.present()
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("writing {}", svg.display()))?;
    }
    Ok(())
}

/// Below this interior angle between two pixel segments of a thick line, a line is
/// split there. plotters joins a thick polyline's segments with an uncapped miter on the
/// inner side of each turn, whose length is (width/2)/sin(θ/2): at a near reversal (a
/// saturated throttle flicking 300 → 0 → 300 N within a pixel column) it shot a spike
/// out of the chart, over the title. At 30° the miter stays within 4 half-widths.
const MIN_JOIN_ANGLE_RAD: f64 = std::f64::consts::PI / 6.0;

/// `points` (already on screen as `pixels`) as runs that plotters can join without a
/// spike: consecutive runs share their end point, so the line looks unbroken.
pub(crate) fn joinable_runs(pixels: &[(i32, i32)]) -> Vec<std::ops::Range<usize>> {
    let mut runs = Vec::new();
    let mut start = 0;
    // The last segment of non-zero length, as (from, to) indices.
    let mut last: Option<(usize, usize)> = None;
    for k in 1..pixels.len() {
        if pixels[k] == pixels[k - 1] {
            continue;
        }
        if let Some((a, b)) = last {
            let d = |i: usize, j: usize| {
                let (x, y) = (
                    f64::from(pixels[j].0 - pixels[i].0),
                    f64::from(pixels[j].1 - pixels[i].1),
                );
                let n = x.hypot(y);
                (x / n, y / n)
            };
            let (u, v) = (d(a, b), d(k - 1, k));
            // The interior angle at the turn is π minus the angle between the directions.
            let interior = std::f64::consts::PI - (u.0 * v.0 + u.1 * v.1).clamp(-1.0, 1.0).acos();
            if interior < MIN_JOIN_ANGLE_RAD {
                runs.push(start..k);
                start = k - 1;
            }
        }
        last = Some((k - 1, k));
    }
    if pixels.len() > start + 1 {
        runs.push(start..pixels.len());
    }
    runs
}

/// Draws `points` as one thick line series of `color` labelled `label`, split by
/// [`joinable_runs`] so that no join spikes out of the chart.
pub(crate) fn draw_line<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    points: &[(f64, f64)],
    color: RGBColor,
    label: &str,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let pixels: Vec<(i32, i32)> = points.iter().map(|p| chart.backend_coord(p)).collect();
    let runs = joinable_runs(&pixels);
    let style = color.stroke_width(2);
    chart
        .draw_series(
            runs.into_iter()
                .map(|r| PathElement::new(points[r].to_vec(), style)),
        )
        .map_err(|e| anyhow!("{e:?}"))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
    Ok(())
}

/// The series legend, upper right, when there is more than one line.
pub(crate) fn draw_legend<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    lines: usize,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    if lines > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 12))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow!("{e:?}"))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reversal_splits_the_line_and_gentle_turns_do_not() {
        // Up, then straight back down the same pixel column: split at the top.
        let runs = joinable_runs(&[(0, 0), (0, -100), (0, 0)]);
        assert_eq!(runs, vec![0..2, 1..3]);
        // A near reversal (a 1-pixel step sideways over 100 pixels).
        assert_eq!(joinable_runs(&[(0, 0), (0, -100), (1, 0)]).len(), 2);
        // A right angle and a straight line stay whole; repeated pixels are not turns.
        assert_eq!(joinable_runs(&[(0, 0), (10, 0), (10, 10)]), vec![0..3]);
        assert_eq!(joinable_runs(&[(0, 0), (5, 0), (5, 0), (10, 0)]), vec![0..4]);
        // Runs cover every point, and consecutive runs share their end point.
        let zigzag: Vec<(i32, i32)> = (0..50)
            .map(|k| (k / 5, if k % 2 == 0 { 0 } else { 80 }))
            .collect();
        let runs = joinable_runs(&zigzag);
        assert_eq!((runs[0].start, runs.last().unwrap().end), (0, 50));
        for w in runs.windows(2) {
            assert_eq!(w[0].end - 1, w[1].start);
        }
        assert!(joinable_runs(&[(3, 3)]).is_empty());
    }
}
