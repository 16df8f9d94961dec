//! The self-contained HTML report, `report.html`: the scenario, the expectations, the
//! metrics and every figure of a run in one file that opens in any browser with no network.
//!
//! Nothing in it refers outside the file (no stylesheet, script, font or image by URL), so
//! it can be mailed, archived with the run or opened on a laptop in the field. Figures are
//! inlined as SVG, which stays sharp when zoomed and keeps its text selectable; a figure
//! whose SVG is missing, malformed or over [`MAX_INLINE_SVG_BYTES`] (very long traces) is
//! embedded as its base64 PNG instead. Each figure is a `<figure>` with a `<figcaption>`.
//!
//! [`render`] is pure (text in, text out; the markup is `maud`'s, which escapes every
//! interpolated value); [`write`] reads the figure files and writes.

use std::path::{Path, PathBuf};

use base64::Engine as _;

use maud::{html, Markup, PreEscaped, DOCTYPE};

use crate::report::figures::Drawn;
use crate::report::header::ReportHeader;
use crate::report::metrics::{LinkCounts, Metrics};

/// The report's file name in the output directory.
pub const FILE_NAME: &str = "report.html";

/// Larger SVGs are embedded as PNG.
pub const MAX_INLINE_SVG_BYTES: usize = 3 << 20;

/// A figure's picture as embedded.
#[derive(Debug, Clone, PartialEq)]
pub enum Image {
    /// The `<svg>…</svg>` element.
    Svg(String),
    /// PNG bytes, embedded as a data URI.
    Png(Vec<u8>),
    /// Neither file was usable; the report says so in place of the figure.
    Missing,
}

/// One figure ready for the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Embedded {
    pub stem: String,
    pub title: String,
    pub image: Image,
}

/// Reads `dir/stem.svg`, falling back to `dir/stem.png`.
pub fn load_figure(dir: &Path, drawn: &Drawn) -> Embedded {
    let svg = std::fs::read_to_string(dir.join(format!("{}.svg", drawn.stem)))
        .ok()
        .filter(|text| text.len() <= MAX_INLINE_SVG_BYTES)
        .and_then(|text| svg_element(&text).map(str::to_string));
    let image = match svg {
        Some(svg) => Image::Svg(svg),
        None => match std::fs::read(dir.join(format!("{}.png", drawn.stem))) {
            Ok(png) if png.starts_with(b"\x89PNG\r\n\x1a\n") => Image::Png(png),
            _ => Image::Missing,
        },
    };
    Embedded {
        stem: drawn.stem.clone(),
        title: drawn.title.clone(),
        image,
    }
}

/// The `<svg …>…</svg>` element of an SVG file, without any XML prolog.
fn svg_element(text: &str) -> Option<&str> {
    let start = text.find("<svg")?;
    let body = text[start..].trim_end();
    body.ends_with("</svg>").then_some(body)
}

/// Writes `dir/report.html` for a run whose figures `drawn` are already in `dir`, with the
/// event `markers` (mission time s, label). Returns the report's path.
pub fn write(
    dir: &Path,
    s: &ReportHeader,
    m: &Metrics,
    drawn: &[Drawn],
    markers: &[(f64, String)],
) -> std::io::Result<PathBuf> {
    let figures: Vec<Embedded> = drawn.iter().map(|d| load_figure(dir, d)).collect();
    let path = dir.join(FILE_NAME);
    std::fs::write(&path, render(s, m, &figures, markers))?;
    Ok(path)
}

/// The report as one HTML document.
pub fn render(s: &ReportHeader, m: &Metrics, figures: &[Embedded], markers: &[(f64, String)]) -> String {
    html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                title { (m.scenario) " — Skein report" }
                style { (PreEscaped(STYLE)) }
            }
            body {
                header {
                    h1 { (m.scenario) }
                    p.lede { (s.description) }
                    (verdict(m))
                }
                nav {
                    a href="#scenario" { "Scenario" } " · "
                    a href="#expectations" { "Expectations" } " · "
                    a href="#metrics" { "Metrics" } " · "
                    a href="#figures" { "Figures" }
                }
                (scenario_section(s, m, markers))
                (expectations_section(m))
                (metrics_section(m))
                (figures_section(figures, markers))
                footer { "Written by skein " (env!("CARGO_PKG_VERSION")) ". Self-contained: no network needed." }
            }
        }
    }
    .into_string()
}

const STYLE: &str = "\
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,'DejaVu Sans',sans-serif;\
max-width:1060px;margin:0 auto;padding:1em 1.5em 3em;color:#1b1b1b;background:#fff;line-height:1.45}\
h1{font-size:1.7em;margin:.4em 0 .1em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}\
.lede{margin:.2em 0 .8em;color:#444}nav{margin:.6em 0;font-size:.95em}\
table{border-collapse:collapse;margin:.6em 0}th,td{border:1px solid #d4d4d4;padding:.28em .65em;\
text-align:left;vertical-align:top}th{background:#f2f2f2;font-weight:600}\
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}\
.pass{background:#e5f4e9;color:#135c25;font-weight:600}.fail{background:#b3261e;color:#fff;font-weight:700}\
.warn{background:#fff4d6;color:#6b4b00}.none{color:#555;font-style:italic}\
.verdict{display:inline-block;padding:.45em .9em;border-radius:4px;margin:.2em 0}.verdict.none{padding-left:0}\
figure{margin:1.6em 0;padding:.6em;border:1px solid #e2e2e2;border-radius:4px}\
figure svg,figure img{display:block;width:100%;height:auto}\
figcaption{margin-top:.5em;font-size:.93em;color:#333}\
pre{background:#f6f6f6;padding:.8em;overflow-x:auto;font-size:.84em}\
footer{margin-top:3em;font-size:.85em;color:#666}\
@media print{figure{break-inside:avoid}nav{display:none}}";

/// The one-line outcome at the top: divergence and failed expectations first.
fn verdict(m: &Metrics) -> Markup {
    let failed = m.expectations.iter().filter(|e| !e.passed).count();
    let total = m.expectations.len();
    html! {
        @if m.diverged {
            p.verdict.fail { "DIVERGED: " (m.divergence_reason.as_deref().unwrap_or("no reason recorded")) }
        } @else if failed > 0 {
            p.verdict.fail {
                "FAIL: " (failed) " of " (total) " "
                (if total == 1 { "expectation" } else { "expectations" }) " failed"
            }
        } @else if total > 0 {
            p.verdict.pass { "PASS: every expectation met (" (total) " of " (total) ")" }
        } @else {
            p.verdict.none { "No expectations were checked for this run." }
        }
    }
}

/// A table row: a heading and its value.
fn row(k: &str, v: impl maud::Render) -> Markup {
    html! { tr { th { (k) } td { (v) } } }
}

/// A table row with a number, right-aligned.
fn num_row(k: &str, v: impl maud::Render) -> Markup {
    html! { tr { th { (k) } td.num { (v) } } }
}

fn scenario_section(s: &ReportHeader, m: &Metrics, markers: &[(f64, String)]) -> Markup {
    let duration = if (m.duration_s - s.duration_s).abs() > 1e-9 {
        format!("{:.2} s (scenario: {:.2} s)", m.duration_s, s.duration_s)
    } else {
        format!("{:.2} s", m.duration_s)
    };
    let edges: Vec<String> = s
        .graph
        .edges()
        .map(|(i, j, w)| format!("{}–{} ({w})", i + 1, j + 1))
        .collect();
    let exchange = if s.information_exchange {
        "on"
    } else {
        "off (c_ij = 0)"
    };
    let b = s.bounds;
    html! {
        section #scenario {
            h2 { "Scenario" }
            table {
                tr { th { "name" } td { (s.name) " " span.none { "(" (s.source) ")" } } }
                @if !s.description.is_empty() { (row("description", &s.description)) }
                (row("controller", &m.controller))
                (row("vehicles", m.vehicles))
                (row("duration", duration))
                (row("seed", m.seed))
                (row("rates", format!(
                    "plant {} Hz, control {} Hz, trace {} Hz",
                    m.plant_rate_hz, m.control_rate_hz, s.trace_rate_hz
                )))
                (row("graph", format!(
                    "{} edges: {}; information exchange {exchange}",
                    edges.len(),
                    edges.join(", ")
                )))
                (row("force bounds", format!(
                    "F ∈ [{}, {}] × [{}, {}] × [{}, {}] N",
                    b.lo_n.x, b.hi_n.x, b.lo_n.y, b.hi_n.y, b.lo_n.z, b.hi_n.z
                )))
                @if let Some(t) = m.mission_start_s {
                    (row("mission start", format!("{t:.3} s after the vehicles' boot")))
                }
                tr {
                    th { "events" }
                    td {
                        @if markers.is_empty() {
                            span.none { "none" }
                        }
                        @for (k, (t, label)) in markers.iter().enumerate() {
                            @if k > 0 { br; }
                            (format!("{t:.2} s: ")) (label)
                        }
                    }
                }
            }
            details {
                summary { "Full configuration (as " code { "skein check" } " prints it)" }
                pre { (s.configuration) }
            }
        }
    }
}

fn expectations_section(m: &Metrics) -> Markup {
    // The "measured" column only when some expectation has a detail.
    let details = m.expectations.iter().any(|e| !e.detail.is_empty());
    html! {
        section #expectations {
            h2 { "Expectations" }
            @if m.expectations.is_empty() {
                p.none { "No expectations: this run checked none." }
            } @else {
                table {
                    tr { th { "result" } th { "expectation" } @if details { th { "measured" } } }
                    @for e in &m.expectations {
                        tr.expectation {
                            @if e.passed { td.pass { "pass" } } @else { td.fail { "FAIL" } }
                            td { (e.text) }
                            @if details { td { (e.detail) } }
                        }
                    }
                }
            }
        }
    }
}

fn metres(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.4} m")
    } else {
        format!("{x}")
    }
}

fn opt_metres(x: Option<f64>) -> String {
    x.map_or("n/a (not four vehicles)".to_string(), metres)
}

/// A settle time: the last time at or above the threshold.
fn settle(x: Option<f64>) -> String {
    match x {
        None => "not settled (above at the end)".to_string(),
        Some(0.0) => "always below".to_string(),
        Some(t) => format!("{t:.2} s"),
    }
}

fn metrics_section(m: &Metrics) -> Markup {
    html! {
        section #metrics {
            h2 { "Metrics" }
            table {
                (num_row("μ1 initial", metres(m.mu1_initial_m)))
                (num_row("μ1 final", metres(m.mu1_final_m)))
                (num_row("μ2 final", opt_metres(m.mu2_final_m)))
                (num_row("formation error final", metres(m.formation_error_final_m)))
                (num_row("formation error, run mean", metres(m.formation_error_m)))
                (num_row("μ1 last ≥ 1 m", settle(m.mu1_settle_1m_s)))
                (num_row("μ1 last ≥ 0.1 m", settle(m.mu1_settle_0p1m_s)))
                @if m.mu2_final_m.is_some() {
                    (num_row("μ2 last ≥ 1 m", settle(m.mu2_settle_1m_s)))
                    (num_row("μ2 last ≥ 0.1 m", settle(m.mu2_settle_0p1m_s)))
                }
                (num_row("saturated until", m.saturated_until_s
                    .map_or("never saturated".to_string(), |t| format!("{t:.2} s"))))
                (num_row("min speed", format!("{:.2} m/s", m.min_speed_mps)))
                tr {
                    th { "diverged" }
                    td.num {
                        @match (&m.divergence_reason, m.diverged) {
                            (Some(why), _) => span.fail { "DIVERGED: " (why) },
                            (None, true) => span.fail { "DIVERGED" },
                            (None, false) => "no",
                        }
                    }
                }
            }
            h3 { "Applied force against its bound" }
            table {
                tr { th { "component" } th { "max |F| (N)" } th { "bound (N)" } th { "use" } }
                @for (k, name) in ["T (x)", "L sin φ (y)", "L cos φ (z)"].iter().enumerate() {
                    @let (f, b) = (m.max_abs_force_n[k], m.force_bound_n[k]);
                    @let at_bound = f >= b * (1.0 - 1e-9);
                    tr {
                        td { (name) }
                        td.num { (format!("{f:.1}")) }
                        td.num { (format!("{b:.1}")) }
                        td.num.warn[at_bound] {
                            (format!("{:.0} %", 100.0 * f / b))
                            @if at_bound { ", at the bound" }
                        }
                    }
                }
            }
            @if let Some(l) = &m.link { (link_table(l)) }
            h3 { "Checkpoints" }
            @if m.checkpoints.is_empty() {
                p.none { "No checkpoint within the run." }
            } @else {
                table {
                    tr { th { "t (s)" } th { "μ1" } th { "μ2" } }
                    @for c in &m.checkpoints {
                        tr {
                            td.num { (format!("{:.0}", c.t_s)) }
                            td.num { (metres(c.mu1_m)) }
                            td.num { (c.mu2_m.map_or("n/a".to_string(), metres)) }
                        }
                    }
                }
            }
        }
    }
}

/// A live run's ingress counters, and the signing refusals by reason.
fn link_table(l: &LinkCounts) -> Markup {
    html! {
        h3 { "Link" }
        table {
            (num_row("frames in / out", format!("{} / {}", l.frames_in, l.frames_out)))
            (num_row("byte runs not frames", l.frames_rejected))
            (num_row("unknown systems", l.unknown_systems))
            (num_row("ground-station frames", l.ground_station_frames))
            (num_row("duplicate sysids", l.duplicate_sysids))
            (num_row("clock claims refused", l.clock_claims_refused))
            (num_row("samples restamped", l.samples_restamped))
            (num_row("inconsistent heartbeats", l.inconsistent_heartbeats))
            @match &l.signing_refused {
                None => (num_row("MAVLink 2 signing", "off")),
                Some(c) => (num_row("signing: frames refused", c.to_string())),
            }
            (num_row("sources refused", l.sources_refused))
            @if let Some(f) = l.setpoints_on_time {
                (num_row("setpoints on time", format!("{:.2} %", f * 100.0)))
            }
        }
    }
}

/// What to look for in each figure (the README's "Reading the figures").
fn guide(stem: &str) -> &'static str {
    match stem {
        "position_errors" => "Paper Fig. 3 (20), Fig. 8 (26): e_i1 per axis and vehicle, as the controller sees it (with noise); it should go to 0.",
        "velocity_errors" => "Paper Fig. 4, Fig. 9: e_i2 → 0; the first second is saturated.",
        "mu" => "Paper Fig. 5: μ1 (tracking) and μ2 (keeping) from the true state.",
        "mu_log" => "Paper Fig. 5 on a log scale, which shows the noise floor.",
        "forces" => "Paper Fig. 7: applied F_i = [T, L sin φ, L cos φ] with the ±y0 bounds dashed; never beyond them.",
        "command_filter" => "Paper Fig. 6: ξ_i is large while saturated, then decays at rate k2/m̂.",
        "estimates" => "m̂_i (and θ̂_i, D̂_i for (26)); θ̂ and D̂ only grow.",
        "top_view" => "True tracks seen from above at equal scale, north up and east right; the formation at evenly spaced instants, joined by the graph's edges; crosses mark the vehicles at each event.",
        "altitude" => "True altitude over time; the formation at evenly spaced instants, joined by the graph's edges.",
        _ => "",
    }
}

fn figures_section(figures: &[Embedded], markers: &[(f64, String)]) -> Markup {
    html! {
        section #figures {
            h2 { "Figures" }
            @if figures.is_empty() {
                p.none { "No trace was recorded, so there are no figures." }
            } @else {
                @if !markers.is_empty() {
                    p { "Dashed vertical lines mark the scenario's events on every time axis." }
                }
                @for f in figures {
                    figure id=(format!("fig-{}", f.stem)) {
                        @match &f.image {
                            // `svg` starts with "<svg"; it is labelled for screen readers.
                            Image::Svg(svg) => {
                                (PreEscaped("<svg role=\"img\" aria-label=\""))
                                (f.title)
                                (PreEscaped("\""))
                                (PreEscaped(&svg[4..]))
                            }
                            Image::Png(png) => img alt=(f.title) src=(format!(
                                "data:image/png;base64,{}",
                                base64::engine::general_purpose::STANDARD.encode(png)
                            ));,
                            Image::Missing => p.fail { (f.stem) ".svg and " (f.stem) ".png could not be read." },
                        }
                        figcaption {
                            strong { (f.title) } " (" (f.stem) ".svg, " (f.stem) ".png). " (guide(&f.stem))
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::Expectation;
    use crate::report::metrics::MetricsRecorder;
    use crate::scenario::Scenario;

    fn scenario() -> Scenario {
        crate::scenario::parse(
            include_str!("../../configs/paper-backstepping.toml"),
            "paper-backstepping.toml",
        )
        .unwrap()
    }

    fn metrics(s: &Scenario) -> Metrics {
        MetricsRecorder::default().finish(s.run_header(5.0, 1), None)
    }

    fn svg_figure(stem: &str) -> Embedded {
        Embedded {
            stem: stem.to_string(),
            title: format!("{stem} title"),
            image: Image::Svg("<svg viewBox=\"0 0 10 10\"><line x1=\"0\"/></svg>".to_string()),
        }
    }

    #[test]
    fn every_figure_is_a_figure_element_with_a_caption() {
        let s = scenario();
        let figures = [
            svg_figure("mu"),
            Embedded {
                stem: "forces".into(),
                title: "forces".into(),
                image: Image::Png(b"\x89PNG\r\n\x1a\nrest".to_vec()),
            },
            svg_figure("top_view"),
        ];
        let html = render(&s.report_header(), &metrics(&s), &figures, &[]);
        assert_eq!(html.matches("<figure ").count(), 3);
        assert_eq!(html.matches("<figcaption>").count(), 3);
        assert!(html.contains("<svg role=\"img\" aria-label=\"mu title\" viewBox="));
        assert!(html.contains("src=\"data:image/png;base64,iVBORw0KGgpyZXN0\""));
        assert!(html.starts_with("<!DOCTYPE html>") && html.trim_end().ends_with("</html>"));
    }

    #[test]
    fn nothing_is_fetched_from_outside_the_file() {
        let s = scenario();
        let html = render(&s.report_header(), &metrics(&s), &[svg_figure("mu")], &[]);
        let without_namespaces = html.replace("xmlns=\"http://www.w3.org/2000/svg\"", "");
        for needle in ["http:", "https:", "//", "<script", "<link", "@import", "url("] {
            assert!(!without_namespaces.contains(needle), "report contains {needle}");
        }
    }

    #[test]
    fn a_live_runs_signing_refusals_are_in_the_report() {
        let s = scenario();
        let mut m = metrics(&s);
        m.link = Some(crate::report::metrics::LinkCounts {
            signing_refused: Some(skein_protocol::signing::RejectCounts {
                unsigned: 3,
                bad_signature: 2,
                replay: 1,
                stale: 0,
            }),
            ..Default::default()
        });
        let html = render(&s.report_header(), &m, &[], &[]);
        assert!(
            html.contains("6 (unsigned 3, bad signature 2, replayed 1, stale 0)"),
            "{html}"
        );
        m.link = Some(crate::report::metrics::LinkCounts::default());
        assert!(render(&s.report_header(), &m, &[], &[])
            .contains("<th>MAVLink 2 signing</th><td class=\"num\">off"));
    }

    #[test]
    fn no_expectations_is_said_explicitly() {
        let s = scenario();
        let html = render(&s.report_header(), &metrics(&s), &[], &[]);
        assert!(html.contains("No expectations: this run checked none."));
        assert!(html.contains("No trace was recorded"));
        assert!(!html.contains("class=\"expectation\""));
    }

    #[test]
    fn failed_expectations_are_styled_and_escaped() {
        let s = scenario();
        let mut m = metrics(&s);
        m.expectations = vec![
            Expectation {
                text: "every vehicle engaged".into(),
                passed: true,
                detail: String::new(),
            },
            Expectation {
                text: "μ1 < 1 m <script>".into(),
                passed: false,
                detail: "μ1 = 1.42 m & rising".into(),
            },
        ];
        let html = render(&s.report_header(), &m, &[], &[]);
        assert!(html.contains("FAIL: 1 of 2 expectations failed"));
        assert!(html.contains("<td class=\"fail\">FAIL</td><td>μ1 &lt; 1 m &lt;script&gt;</td><td>μ1 = 1.42 m &amp; rising</td>"));
        assert!(html.contains("<td class=\"pass\">pass</td><td>every vehicle engaged</td><td></td>"));
        m.expectations.truncate(1);
        let html = render(&s.report_header(), &m, &[], &[]);
        assert!(html.contains("PASS: every expectation met (1 of 1)") && !html.contains("<th>measured</th>"));
        assert!(!html.contains("<script"));
    }

    #[test]
    fn events_are_listed_and_divergence_is_the_headline() {
        let s = scenario();
        let mut m = metrics(&s);
        m.diverged = true;
        m.divergence_reason = Some("μ1 > 1000 m".into());
        let markers = [(2.0, "wind on".to_string()), (4.5, "UAV3 fault".to_string())];
        let html = render(&s.report_header(), &m, &[svg_figure("mu")], &markers);
        assert!(html.contains("DIVERGED: μ1 &gt; 1000 m"));
        assert!(html.contains("2.00 s: wind on<br>4.50 s: UAV3 fault"));
        assert!(html.contains("Dashed vertical lines mark"));
    }

    #[test]
    fn a_figure_falls_back_to_png_then_to_a_visible_gap() {
        let dir = tempfile::tempdir().unwrap();
        let drawn = |stem: &str| Drawn {
            stem: stem.into(),
            title: stem.into(),
        };
        std::fs::write(
            dir.path().join("a.svg"),
            "<?xml version=\"1.0\"?>\n<svg x=\"1\"></svg>\n",
        )
        .unwrap();
        std::fs::write(dir.path().join("b.svg"), "<svg truncated").unwrap();
        std::fs::write(dir.path().join("b.png"), b"\x89PNG\r\n\x1a\n...").unwrap();
        assert_eq!(
            load_figure(dir.path(), &drawn("a")).image,
            Image::Svg("<svg x=\"1\"></svg>".into())
        );
        assert!(matches!(
            load_figure(dir.path(), &drawn("b")).image,
            Image::Png(_)
        ));
        assert_eq!(load_figure(dir.path(), &drawn("c")).image, Image::Missing);
    }
}
