//! Event markers on time axes: the scenario's timed events (mission time, label) as
//! labelled vertical dashed lines, so a reader sees what the mission did when a curve
//! changes. Every time-axis figure draws them, and the report lists them.

use anyhow::{anyhow, Result};
use plotters::coord::CoordTranslate;
use plotters::prelude::*;

/// The colour of event markers.
pub(crate) const EVENT_COLOR: RGBColor = RGBColor(90, 90, 90);

/// Draws each marker (mission time s, label) with `t` in `t_range` as a vertical dashed
/// line from `y_range.0` to `y_range.1` (spaced evenly in log space when `log_y`), with its
/// label at the top when `labelled`. Labels are staggered so that close events stay legible.
pub(crate) fn draw_event_markers<DB, CT>(
    area: &DrawingArea<DB, CT>,
    markers: &[(f64, String)],
    t_range: (f64, f64),
    y_range: (f64, f64),
    log_y: bool,
    labelled: bool,
) -> Result<()>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
    let (lo, hi) = y_range;
    let at = |a: f64| {
        if log_y {
            lo * (hi / lo).powf(a)
        } else {
            lo + (hi - lo) * a
        }
    };
    const DASHES: usize = 30;
    let shown = markers
        .iter()
        .filter(|(t, _)| t.is_finite() && *t >= t_range.0 && *t <= t_range.1);
    for (k, (t, label)) in shown.enumerate() {
        for d in 0..DASHES {
            let a = d as f64 / DASHES as f64;
            let dash = PathElement::new(
                vec![(*t, at(a)), (*t, at(a + 0.5 / DASHES as f64))],
                EVENT_COLOR.stroke_width(1),
            );
            area.draw(&dash).map_err(err)?;
        }
        if labelled {
            let text = EmptyElement::at((*t, hi))
                + Text::new(
                    label.clone(),
                    (4, 4 + 14 * (k % 3) as i32),
                    ("sans-serif", 12).into_font().color(&EVENT_COLOR),
                );
            area.draw(&text).map_err(err)?;
        }
    }
    Ok(())
}
