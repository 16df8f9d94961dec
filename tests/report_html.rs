//! The HTML report as a reader opens it: `skein sim --out` writes `report.html`, and
//! headless Chromium renders it from the file alone, with every figure the run drew.
//!
//! Chromium is required, not optional: without it this test fails and says how to install
//! it (`.ci/run` does).

mod common;

use std::process::Command;

use common::browser::{chromium, decode_png, file_url, run_chromium};
use skein::report::figures;
use skein::sim::{self, RunOptions};

/// Tall enough for the whole page, so the screenshot shows every figure.
const WINDOW: (u32, u32) = (1280, 9000);

/// `<figure …>…</figure>` elements of a serialised DOM.
fn figure_elements(dom: &str) -> Vec<&str> {
    dom.match_indices("<figure")
        .filter(|(at, _)| matches!(dom.as_bytes().get(at + 7), Some(b' ' | b'>')))
        .map(|(at, _)| {
            let end = dom[at..].find("</figure>").expect("figure closes") + at;
            &dom[at..end]
        })
        .collect()
}

/// Whether a figure element holds a drawn plot: an SVG with polylines of many points, or
/// a PNG data URI of real size; and a caption.
fn check_figure(figure: &str) -> Result<(), String> {
    if !figure.contains("<figcaption>") {
        return Err("no figcaption".into());
    }
    if let Some(at) = figure.find("src=\"data:image/png;base64,") {
        let data = &figure[at..];
        let len = data[27..].find('"').unwrap_or(0);
        return if len > 2000 {
            Ok(())
        } else {
            Err(format!("PNG data URI of only {len} characters"))
        };
    }
    if !figure.contains("<svg") {
        return Err("neither an inline SVG nor a PNG".into());
    }
    let polylines = figure.matches("<polyline").count();
    let longest = figure
        .split("points=\"")
        .skip(1)
        .map(|p| p.split('"').next().unwrap_or("").split_whitespace().count())
        .max()
        .unwrap_or(0);
    let texts = figure.matches("<text").count();
    if polylines == 0 || longest < 20 || texts < 5 {
        return Err(format!(
            "SVG looks empty: {polylines} polylines, longest {longest} points, {texts} texts"
        ));
    }
    Ok(())
}

#[test]
fn sim_report_renders_offline_with_every_figure() {
    let browser = chromium();
    let out = tempfile::tempdir().unwrap();
    let config = common::config_path("paper-backstepping");
    let run = Command::new(env!("CARGO_BIN_EXE_skein"))
        .arg("sim")
        .arg(&config)
        .arg("--out")
        .arg(out.path())
        .args(["--duration", "5"])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let report = out.path().join(skein::report::html::FILE_NAME);
    let html = std::fs::read_to_string(&report).expect("skein sim --out writes report.html");

    // What the code draws for this run, in order.
    let s = common::load("paper-backstepping");
    let result = sim::run(
        &s,
        &RunOptions {
            duration_s: Some(5.0),
            seed: None,
            record_trace: true,
        },
    );
    let scratch = tempfile::tempdir().unwrap();
    let drawn = figures::run_figures(
        scratch.path(),
        &s.report_header(),
        result.trace.as_ref().unwrap(),
        &result.series,
        &s.event_markers(),
    )
    .unwrap();
    let stems: Vec<&str> = drawn.iter().map(|d| d.stem.as_str()).collect();
    for stem in &stems {
        for ext in ["svg", "png"] {
            assert!(
                out.path().join(format!("{stem}.{ext}")).is_file(),
                "{stem}.{ext} missing"
            );
        }
    }

    // Self-contained: nothing by URL but the SVG namespace.
    let local = html.replace("xmlns=\"http://www.w3.org/2000/svg\"", "");
    for needle in ["http:", "https:", "<script", "<link", "url("] {
        assert!(
            !local.contains(needle),
            "report.html refers outside itself ({needle})"
        );
    }

    let home = tempfile::tempdir().unwrap();
    let dom = run_chromium(
        &browser,
        home.path(),
        "--dump-dom",
        &file_url(&report),
        WINDOW,
        &[],
    );
    assert!(dom.contains("paper-backstepping"), "DOM lacks the scenario name");
    for section in ["scenario", "expectations", "metrics", "figures"] {
        assert!(
            dom.contains(&format!("id=\"{section}\"")),
            "DOM lacks section {section}"
        );
    }
    let figures = figure_elements(&dom);
    assert_eq!(
        figures.len(),
        stems.len(),
        "report shows {} figures, run_figures draws {stems:?}",
        figures.len()
    );
    for (figure, stem) in figures.iter().zip(&stems) {
        assert!(
            figure.starts_with(&format!("<figure id=\"fig-{stem}\"")),
            "expected figure {stem}, found {}",
            &figure[..figure.len().min(60)]
        );
        if let Err(why) = check_figure(figure) {
            panic!("figure {stem}: {why}");
        }
    }

    let shot = home.path().join("report.png");
    run_chromium(
        &browser,
        home.path(),
        &format!("--screenshot={}", shot.display()),
        &file_url(&report),
        WINDOW,
        &[],
    );
    let (w, h, pixels) = decode_png(&shot);
    assert_eq!((w, h), WINDOW, "screenshot size");
    let background = [255, 255, 255];
    let inked = pixels.iter().filter(|p| **p != background).count();
    let share = inked as f64 / pixels.len() as f64;
    assert!(
        share > 0.03,
        "screenshot is nearly blank: {:.2} % non-white",
        100.0 * share
    );
    let mut distinct: Vec<[u8; 3]> = pixels.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert!(distinct.len() > 64, "only {} distinct colours", distinct.len());
    // The plotted vehicle lines: at least the first four series colours.
    for (name, rgb) in [
        ("blue", [31, 119, 180]),
        ("red", [214, 39, 40]),
        ("green", [44, 160, 44]),
        ("orange", [255, 127, 14]),
    ] {
        let near = |p: &[u8; 3]| (0..3).all(|k| p[k].abs_diff(rgb[k]) <= 12);
        let count = pixels.iter().filter(|p| near(p)).count();
        assert!(count > 2000, "only {count} {name} pixels: are the figures drawn?");
    }
}
