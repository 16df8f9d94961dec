//! The HTML report as a reader opens it: `skein sim --out` writes `report.html`, and
//! headless Chromium renders it from the file alone, with every figure the run drew.
//!
//! Chromium is required, not optional: without it this test fails and says how to install
//! it (`.ci/run` does).

mod common;

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use skein::report::figures;
use skein::sim::{self, RunOptions};

/// A browser that does not finish in this time is killed and the test fails.
const CHROMIUM_TIMEOUT: Duration = Duration::from_secs(90);

/// Tall enough for the whole page, so the screenshot shows every figure.
const WINDOW: (u32, u32) = (1280, 9000);

const CANDIDATES: [&str; 4] = [
    "chromium",
    "chromium-browser",
    "google-chrome-stable",
    "google-chrome",
];

/// `SKEIN_CHROMIUM`, or the first of [`CANDIDATES`] on `PATH`.
fn chromium() -> PathBuf {
    if let Some(path) = std::env::var_os("SKEIN_CHROMIUM") {
        return PathBuf::from(path);
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in CANDIDATES {
        for dir in std::env::split_paths(&path) {
            let candidate = dir.join(name);
            if candidate.is_file() {
                return candidate;
            }
        }
    }
    panic!(
        "headless Chromium renders the HTML report in this test, and none was found on PATH \
         (looked for {}). Install it with `sudo apt-get install -y --no-install-recommends chromium` \
         (Debian or Ubuntu; .ci/run does this), or point SKEIN_CHROMIUM at a Chromium or Chrome binary.",
        CANDIDATES.join(", ")
    );
}

/// A `file://` URL for an absolute path.
fn file_url(path: &Path) -> String {
    let mut url = String::from("file://");
    for b in path.to_str().expect("UTF-8 temp path").bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            url.push(b as char);
        } else {
            url.push_str(&format!("%{b:02X}"));
        }
    }
    url
}

/// Runs headless Chromium on `page` with `mode` (`--dump-dom` or `--screenshot=…`) in a
/// throwaway profile under `home`; returns its stdout. The browser runs in its own process
/// group, which is killed on timeout.
fn run_chromium(browser: &Path, home: &Path, mode: &str, page: &Path) -> String {
    let mut child = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-sync",
            "--mute-audio",
            &format!("--window-size={},{}", WINDOW.0, WINDOW.1),
        ])
        .arg(format!("--user-data-dir={}", home.join("profile").display()))
        .arg(mode)
        .arg(file_url(page))
        .env("HOME", home)
        .env("XDG_CONFIG_HOME", home.join("config"))
        .env("XDG_CACHE_HOME", home.join("cache"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", browser.display()));
    let group = child.id() as libc::pid_t;
    let pipe = |mut from: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut text = Vec::new();
            let _ = from.read_to_end(&mut text);
            String::from_utf8_lossy(&text).into_owned()
        })
    };
    let stdout = pipe(Box::new(child.stdout.take().unwrap()));
    let stderr = pipe(Box::new(child.stderr.take().unwrap()));
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if start.elapsed() > CHROMIUM_TIMEOUT {
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // Also ends any helper the browser left behind, so that the pipes close.
    // SAFETY: kill(2) on the process group this test created; no memory is involved.
    unsafe { libc::kill(-group, libc::SIGKILL) };
    let _ = child.wait();
    let (stdout, stderr) = (stdout.join().unwrap(), stderr.join().unwrap());
    match status {
        None => panic!(
            "{} {mode} did not finish within {CHROMIUM_TIMEOUT:?}; killed. stderr:\n{stderr}",
            browser.display()
        ),
        Some(s) if !s.success() => panic!("{} {mode} failed ({s}). stderr:\n{stderr}", browser.display()),
        Some(_) => stdout,
    }
}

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

/// RGB(A) pixels of a PNG, as (width, height, RGB triples).
fn decode_png(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().expect("the screenshot is a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("the screenshot decodes");
    let channels = info.color_type.samples();
    assert!(channels >= 3, "screenshot colour type {:?}", info.color_type);
    let pixels = buf[..info.buffer_size()]
        .chunks_exact(channels)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, pixels)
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
        &s,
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
    let dom = run_chromium(&browser, home.path(), "--dump-dom", &report);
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
        &report,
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
