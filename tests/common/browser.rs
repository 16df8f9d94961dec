//! Headless Chromium for the tests that render what Skein serves or writes: the HTML
//! report and the operator's console. Chromium is required, not optional: a test that
//! needs it fails without it and says how to install it (`.ci/run` does).

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A browser that does not finish in this time is killed and the test fails.
const CHROMIUM_TIMEOUT: Duration = Duration::from_secs(90);

const CANDIDATES: [&str; 4] = [
    "chromium",
    "chromium-browser",
    "google-chrome-stable",
    "google-chrome",
];

/// `SKEIN_CHROMIUM`, or the first of [`CANDIDATES`] on `PATH`.
pub fn chromium() -> PathBuf {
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

/// How every test runs Chromium: headless, no sandbox (containers), nothing that reaches
/// the network or a user's profile.
pub const HEADLESS: [&str; 10] = [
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
];

/// A `file://` URL for an absolute path.
pub fn file_url(path: &Path) -> String {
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

/// Runs headless Chromium on `url` with `mode` (`--dump-dom` or `--screenshot=…`) and a
/// window of `window` pixels, plus `extra` flags, in a throwaway profile under `home`;
/// returns its stdout. The browser runs in its own process group, which is killed on
/// timeout.
pub fn run_chromium(
    browser: &Path,
    home: &Path,
    mode: &str,
    url: &str,
    window: (u32, u32),
    extra: &[&str],
) -> String {
    let mut child = Command::new(browser)
        .args(HEADLESS)
        .arg(format!("--window-size={},{}", window.0, window.1))
        .args(extra)
        .arg(format!("--user-data-dir={}", home.join("profile").display()))
        .arg(mode)
        .arg(url)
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

/// RGB(A) pixels of a PNG, as (width, height, RGB triples).
pub fn decode_png(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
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
