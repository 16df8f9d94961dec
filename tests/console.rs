//! The operator's console (issue "Ground control") as an operator and a script use it:
//! `skein run --speedup 4 --console` on the paper mission, its JSON API over real HTTP,
//! and its page in headless Chromium (a DOM dump, and live over the DevTools protocol).
//!
//! - The page shows four rows and four aircraft (counted in the DOM), and a screenshot is
//!   not blank; live, it draws at least 10 updates in 2 s, the link rates, the mission's
//!   timeline and standings, zooms, reconnects after a restart, and holds all only once
//!   confirmed.
//! - Hold on vehicle 2 has SITL vehicle 2 in AUTO.LOITER (its acknowledgement) within 2 s;
//!   the other three stay engaged and close up.
//! - Bad calls get a 4xx JSON error naming the field, and change nothing; a GET never
//!   changes anything; another origin is refused; a fleet command needs its targets
//!   confirmed.
//! - Bound to another address of 127.0.0.0/8, it needs `--console-remote`, and then its
//!   token on every call.
//! - `skein sitl --console` switches a vehicle's mode as its pilot.

mod common;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::browser::{chromium, decode_png, run_chromium};
use common::http;

fn json(body: &str) -> serde_json::Value {
    serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"))
}

fn phases(addr: SocketAddr) -> Vec<String> {
    let (code, body) = http(addr, "GET", "/api/v1/state", &[], None);
    assert_eq!(code, 200, "{body}");
    json(&body)["vehicles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["phase"].as_str().unwrap().to_string())
        .collect()
}

/// `skein run` of the paper mission, `duration_s` long at ×4, with `console` flags and
/// the scenario table's `edit`.
fn fly_edited(dir: &Path, duration_s: f64, console: &[&str], edit: impl FnOnce(&mut toml::Table)) -> Child {
    let mut t = common::config_table("paper-backstepping");
    edit(&mut t);
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["scenario"]).insert("duration_s".into(), duration_s.into());
    let file = dir.join("console.toml");
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    Command::new(env!("CARGO_BIN_EXE_skein"))
        .args(["-q", "run"])
        .arg(&file)
        .args(["--speedup", "4", "--out"])
        .arg(dir.join("out"))
        .args(console)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn fly(dir: &Path, duration_s: f64, console: &[&str]) -> Child {
    fly_edited(dir, duration_s, console, |_| {})
}

fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Polls `cond` every 50 ms for at most `limit`; how long it took.
fn within(limit: Duration, mut cond: impl FnMut() -> bool) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if cond() {
            return Some(start.elapsed());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    None
}

/// The flights share the two cores and their timing: one at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn an_operator_holds_one_vehicle_from_the_console() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let addr: SocketAddr = format!("127.0.0.1:{}", free_tcp_port()).parse().unwrap();
    let console = addr.to_string();
    let spawned = Instant::now();
    // Long enough for every check on a loaded machine; ended by a SIGINT when they are done.
    // Vehicle 4's pilot takes it at 40 s of mission time, once the checks below are done:
    // the console's alert.
    let mut child = fly_edited(dir.path(), 400.0, &["--console", &console], |t| {
        let event: toml::Table =
            toml::from_str("id = \"pilot\"\nkind = \"pilot_mode\"\nat_s = 40.0\nvehicle = 4\nmode = \"rtl\"")
                .unwrap();
        t.insert("event".into(), toml::Value::Array(vec![event.into()]));
        common::table(t, &["guard"]).insert("altitude_floor_m".into(), false.into());
    });
    let engaged = within(Duration::from_secs(30), || {
        TcpStream::connect(addr).is_ok() && phases(addr).iter().filter(|p| *p == "Engaged").count() == 4
    });
    assert!(engaged.is_some(), "four vehicles engaged on the console");

    // Bad calls: 4xx JSON naming the field; nothing changes.
    let bad = [
        ("POST", "/api/v1/vehicles/9/hold", None, 404, "slot"),
        ("POST", "/api/v1/vehicles/x/hold", None, 404, "slot"),
        ("POST", "/api/v1/vehicles/1/fly", None, 400, "action"),
        ("POST", "/api/v1/fleet/engage", None, 400, "action"),
        ("POST", "/api/v1/fleet/hold", None, 400, "confirm"),
        (
            "POST",
            "/api/v1/fleet/hold",
            Some(r#"{"confirm": [1, 2]}"#),
            409,
            "confirm",
        ),
        ("POST", "/api/v1/vehicles/1/engage", None, 409, "action"),
        ("POST", "/api/v1/replay/play", None, 409, "replay"),
        ("POST", "/api/v1/replay/seek", None, 400, "t_s"),
    ];
    for (method, path, body, code, field) in bad {
        let (got, text) = http(addr, method, path, &[], body);
        assert_eq!(got, code, "{method} {path}: {text}");
        assert_eq!(json(&text)["field"], field, "{method} {path}: {text}");
    }
    let (got, _) = http(addr, "GET", "/api/v1/vehicles/2/hold", &[], None);
    assert_eq!(got, 405, "a GET of a command does nothing");
    let (got, text) = http(
        addr,
        "POST",
        "/api/v1/vehicles/2/hold",
        &[("Origin", "http://elsewhere.example")],
        None,
    );
    assert_eq!((got, json(&text)["field"].as_str()), (403, Some("origin")));
    // DNS rebinding: a page whose name now resolves to 127.0.0.1 sends its own name as
    // both Host and Origin. Refused on the page, a GET, a POST and the stream.
    let rebound_host = format!("evil.example:{}", addr.port());
    let rebound_origin = format!("http://{rebound_host}");
    let rebound = [
        ("Host", rebound_host.as_str()),
        ("Origin", rebound_origin.as_str()),
    ];
    for (method, path) in [
        ("GET", "/"),
        ("GET", "/api/v1/state"),
        ("GET", "/api/v1/stream"),
        ("POST", "/api/v1/vehicles/3/hold"),
        ("POST", "/api/v1/fleet/hold"),
    ] {
        let (got, text) = http(addr, method, path, &rebound, None);
        assert_eq!(
            (got, json(&text)["field"].as_str()),
            (403, Some("host")),
            "{method} {path}: {text}"
        );
    }
    // The same page with no Origin (a GET from a script tag) is refused by its Host alone;
    // `localhost` on the console's port is one of its names.
    let (got, _) = http(addr, "GET", "/api/v1/state", &rebound[..1], None);
    assert_eq!(got, 403);
    let localhost = format!("localhost:{}", addr.port());
    let (got, text) = http(addr, "GET", "/api/v1/state", &[("Host", &localhost)], None);
    assert_eq!(got, 200, "{text}");
    assert_eq!(phases(addr), ["Engaged"; 4], "nothing changed");

    // Hold on vehicle 2: acknowledged (PX4 AUTO.LOITER), the others fly on.
    let (got, text) = http(addr, "POST", "/api/v1/vehicles/2/hold", &[], None);
    assert_eq!(got, 200, "{text}");
    let held = within(Duration::from_secs(2), || phases(addr)[1] == "Closed");
    let (_, body) = http(addr, "GET", "/api/v1/state", &[], None);
    let command = &json(&body)["vehicles"][1]["command"];
    assert_eq!(
        (command["action"].as_str(), command["state"].as_str()),
        (Some("hold"), Some("acknowledged")),
        "{command}"
    );
    assert!(
        held.is_some(),
        "vehicle 2's hold acknowledged within 2 s: {:?}",
        phases(addr)
    );
    let p = phases(addr);
    assert!([0, 2, 3].iter().all(|&k| p[k] == "Engaged"), "{p:?}");
    // The three fly on in their slots around the gap (the mission's rule for a vehicle
    // that leaves: its neighbours stop counting it): μ1 over them, live, under 1 m.
    let mu1 = || {
        let (_, body) = http(addr, "GET", "/api/v1/state", &[], None);
        json(&body)["metrics"]["mu1_m"].as_f64()
    };
    assert!(
        within(Duration::from_secs(20), || mu1().is_some_and(|m| m < 1.0)).is_some(),
        "the three close up: μ1 {:?}",
        mu1()
    );

    // The stream: at least 5 updates a second (10 are sent).
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    s.write_all(format!("GET /api/v1/stream HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .unwrap();
    let (start, mut text, mut buf) = (Instant::now(), String::new(), [0u8; 65_536]);
    while start.elapsed() < Duration::from_secs(2) {
        if let Ok(n) = s.read(&mut buf) {
            text.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    }
    drop(s);
    let updates = text.matches("data: {").count();
    assert!(updates >= 10, "{updates} updates in 2 s");

    // The page, in a real browser.
    let browser = chromium();
    let home = tempfile::tempdir().unwrap();
    // The live page keeps its stream open, so its load never ends and a headless dump
    // would not wait for an update; `?snapshot` draws one view, fetched during the load,
    // with the same code.
    let url = format!("http://{addr}/?snapshot");
    let budget = ["--timeout=10000"];
    let dom = run_chromium(&browser, home.path(), "--dump-dom", &url, (1600, 700), &budget);
    assert_eq!(dom.matches("class=\"vehicle ").count(), 4, "four rows");
    assert_eq!(
        dom.matches("class=\"vehicle idle\"").count(),
        1,
        "vehicle 2's row says it is held: {:?}",
        phases(addr)
    );
    assert_eq!(
        dom.matches("class=\"aircraft\"").count(),
        4,
        "four aircraft on the map"
    );
    let shot = home.path().join("console.png");
    let mode = format!("--screenshot={}", shot.display());
    let out = run_chromium(&browser, home.path(), &mode, &url, (1600, 700), &budget);
    assert!(
        shot.exists(),
        "no screenshot ({out}); console up: {}, after {:?}",
        TcpStream::connect(addr).is_ok(),
        spawned.elapsed()
    );
    let (_, _, pixels) = decode_png(&shot);
    let distinct: std::collections::HashSet<[u8; 3]> = pixels.iter().copied().collect();
    assert!(
        distinct.len() > 20,
        "the screenshot is blank: {} colours",
        distinct.len()
    );

    // The pilot's switch is an alert, with its time and vehicle, until dismissed.
    let alert_of = |addr| {
        let (_, body) = http(addr, "GET", "/api/v1/state", &[], None);
        json(&body)["alerts"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| a["kind"] == "pilot_override" && a["slot"] == 4)
            .cloned()
    };
    assert!(
        within(Duration::from_secs(20), || alert_of(addr).is_some()).is_some(),
        "the pilot's alert"
    );
    let id = alert_of(addr).unwrap()["id"].as_u64().unwrap();
    let (got, text) = http(addr, "POST", &format!("/api/v1/alerts/{id}/dismiss"), &[], None);
    assert_eq!(got, 200, "{text}");
    // (The next snapshot, within 0.1 s, leaves it out.)
    assert!(
        within(Duration::from_secs(1), || alert_of(addr).is_none()).is_some(),
        "dismissed"
    );
    let (got, text) = http(addr, "POST", "/api/v1/alerts/99999/dismiss", &[], None);
    assert_eq!((got, json(&text)["field"].as_str()), (404, Some("id")));

    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let status = common::wait_within(
        &mut child,
        Duration::from_secs(60),
        Duration::from_millis(100),
        || true,
    );
    let mut stdout = String::new();
    child.stdout.take().unwrap().read_to_string(&mut stdout).unwrap();
    assert_eq!(status.and_then(|s| s.code()), Some(0), "{stdout}");
    assert!(stdout.contains(&format!("console: http://{addr}/")), "{stdout}");
    // The log: the operator's hold, then the autopilot's acknowledgement, in bridge time.
    let events = std::fs::read_to_string(dir.path().join("out/events.csv")).unwrap();
    let at = |what: &str| {
        events
            .lines()
            .find(|l| l.contains(",2,2,") && l.contains(what))
            .map(|l| l.split(',').next().unwrap().parse::<f64>().unwrap())
            .unwrap_or_else(|| panic!("{what} in\n{events}"))
    };
    let acked = at("Closed { acknowledged: true }") - at("Operator { action: 'hold' }");
    assert!(
        events.contains(",4,4,\"Alert { kind: 'pilot_override'"),
        "the alert in the log\n{events}"
    );
    assert!(
        (0.0..=2.0).contains(&acked),
        "AUTO.LOITER {acked} s after the hold\n{events}"
    );
    for slot in [1, 3] {
        assert!(
            !events
                .lines()
                .any(|l| l.starts_with(&format!("{slot},")) && l.contains("Released")),
            "{events}"
        );
    }
}

#[test]
fn another_address_needs_the_flag_and_then_the_token() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let addr: SocketAddr = format!("127.0.0.2:{}", free_tcp_port()).parse().unwrap();
    let console = addr.to_string();
    // Without --console-remote: refused before anything flies.
    let child = fly(dir.path(), 8.0, &["--console", &console]);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--console-remote"), "{stderr}");

    let mut child = fly(dir.path(), 8.0, &["--console", &console, "--console-remote"]);
    let mut stdout = child.stdout.take().unwrap();
    let mut seen = String::new();
    let mut buf = [0u8; 4096];
    let token = loop {
        let n = stdout.read(&mut buf).unwrap();
        assert!(n > 0, "no console line: {seen}");
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
        if let Some(t) = seen
            .split("?token=")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
        {
            if seen.contains('\n') {
                break t.to_string();
            }
        }
    };
    assert_eq!(token.len(), 32, "{seen}");
    assert!(within(Duration::from_secs(10), || TcpStream::connect(addr).is_ok()).is_some());
    let (code, body) = http(addr, "GET", "/api/v1/state", &[], None);
    assert_eq!((code, json(&body)["field"].as_str()), (401, Some("token")));
    let (code, body) = http(addr, "POST", "/api/v1/vehicles/1/hold", &[], None);
    assert_eq!((code, json(&body)["field"].as_str()), (401, Some("token")));
    let (code, _) = http(
        addr,
        "GET",
        "/api/v1/stream",
        &[("Authorization", "Bearer wrong")],
        None,
    );
    assert_eq!(code, 401);
    let bearer = format!("Bearer {token}");
    let (code, body) = http(addr, "GET", "/api/v1/state", &[("Authorization", &bearer)], None);
    assert_eq!(code, 200, "{body}");
    let (code, _) = http(addr, "GET", &format!("/api/v1/state?token={token}"), &[], None);
    assert_eq!(code, 200);
    let _ = child.kill();
    let _ = child.wait();
}

/// `kill -INT`, and the run's exit within a minute: its summary.
fn interrupt(child: &mut Child) -> String {
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    let status = common::wait_within(child, Duration::from_secs(60), Duration::from_millis(100), || {
        true
    });
    let mut stdout = String::new();
    child.stdout.take().unwrap().read_to_string(&mut stdout).unwrap();
    // 1: an expectation failed, as one does when a run is cut short.
    assert!(
        matches!(status.and_then(|s| s.code()), Some(0 | 1)),
        "{status:?}\n{stdout}"
    );
    stdout
}

/// The live page in Chromium, driven over the DevTools protocol: it draws the fleet (rows,
/// aircraft, altitude strip, the mission's timeline, verdicts and metrics), updates at
/// least 5 times a second, zooms under the wheel, reconnects by itself when the server
/// restarts, and holds the fleet only once the operator confirms the targets.
#[test]
fn the_live_page_updates_reconnects_and_asks_before_holding_all() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let addr: SocketAddr = format!("127.0.0.1:{}", free_tcp_port()).parse().unwrap();
    let console = addr.to_string();
    let four_engaged =
        || TcpStream::connect(addr).is_ok() && phases(addr).iter().filter(|p| *p == "Engaged").count() == 4;
    // Two expectations to watch: one whose window closes early, one for the whole run;
    // and an event on the timeline.
    let with_mission = |t: &mut toml::Table| {
        let expects: toml::Table = toml::from_str(
            "[[expect]]\nmetric = \"mu1\"\nbelow = 80.0\nduring_s = [0.0, 30.0]\n\
             [[expect]]\nmetric = \"separation\"\nabove = 5.0",
        )
        .unwrap();
        t.insert("expect".into(), expects["expect"].clone());
        let event: toml::Table =
            toml::from_str("id = \"late\"\nkind = \"pilot_mode\"\nat_s = 390.0\nvehicle = 4\nmode = \"rtl\"")
                .unwrap();
        t.insert("event".into(), toml::Value::Array(vec![event.into()]));
    };
    let mut child = fly_edited(dir.path(), 400.0, &["--console", &console], with_mission);
    assert!(
        within(Duration::from_secs(30), four_engaged).is_some(),
        "four engaged"
    );

    let home = tempfile::tempdir().unwrap();
    let mut browser = common::cdp::Browser::launch(&chromium(), home.path(), (1600, 1000));
    let page = browser.open(&format!("http://{addr}/"));
    let drawn = "document.querySelectorAll('tr.vehicle').length === 4 \
                 && document.querySelectorAll('#planes .aircraft').length === 4 \
                 && document.querySelectorAll('#alt .altmark').length === 4";
    assert!(
        browser.wait_for(&page, drawn, Duration::from_secs(20)).is_some(),
        "four rows, four aircraft and four altitude marks"
    );
    // The update rate, counted in the page: the server sends 10 a second.
    let per_2s = browser.eval(
        &page,
        "new Promise(r => { const a = skeinUpdates(); setTimeout(() => r(skeinUpdates() - a), 2000); })",
    );
    assert!(per_2s.as_u64().unwrap() >= 10, "{per_2s} updates drawn in 2 s");
    // Link health and airspeed in the rows: the rate (Hz) and the loss (%) of each link,
    // its VFR_HUD airspeed; and the centre trajectory ahead on the map.
    let cells = browser.eval(
        &page,
        "[...document.querySelector('tr.vehicle').children].map(td => td.textContent)",
    );
    let cell = |k: usize| cells[k].as_str().unwrap().parse::<f64>().unwrap_or(f64::NAN);
    assert!(
        cell(4) >= 10.0 && cell(5) >= 0.0 && cell(5) < 5.0,
        "Hz and loss %: {cells}"
    );
    assert!(cell(13) > 5.0, "airspeed: {cells}");
    let ahead = browser.eval(&page, "document.getElementById('ahead').points.numberOfItems");
    assert!(ahead.as_u64().unwrap() >= 10, "the centre's next 30 s: {ahead}");
    // The rows' contents change with the fleet, not only the count.
    let clock = |b: &mut common::cdp::Browser| b.eval(&page, "document.getElementById('clock').textContent");
    let before = clock(&mut browser);
    std::thread::sleep(Duration::from_millis(500));
    assert_ne!(clock(&mut browser), before, "the clock moves");
    // The mission: its events on the timeline, each expectation's standing, μ charted.
    let mission = browser.eval(
        &page,
        "({ expects: [...document.querySelectorAll('#expects .expect')].map(e => e.className), \
            series: document.querySelectorAll('#chart .series').length, \
            mu1: document.getElementById('clock').textContent.includes('μ1') })",
    );
    assert_eq!(mission["expects"].as_array().unwrap().len(), 2, "{mission}");
    let standings = "[...document.querySelectorAll('#expects .expect')].map(e => e.className).join()";
    let settled = format!("{standings} === 'expect pass,expect pending'");
    assert!(
        browser
            .wait_for(&page, &settled, Duration::from_secs(20))
            .is_some(),
        "μ1's 0–30 s window passes once closed; the whole-run separation waits: {}",
        browser.eval(&page, standings)
    );
    let events = browser.eval(&page, "document.querySelectorAll('#timeline .event').length");
    assert_eq!(events, 1, "the event on the timeline");
    // The README's screenshot: the live page, with its charts filled.
    let shot = home.path().join("live.png");
    browser.screenshot(&page, &shot);
    let (_, _, pixels) = decode_png(&shot);
    let distinct: std::collections::HashSet<[u8; 3]> = pixels.iter().copied().collect();
    assert!(
        distinct.len() > 20,
        "the screenshot is blank: {} colours",
        distinct.len()
    );
    if let Ok(keep) = std::env::var("SKEIN_CONSOLE_SCREENSHOT") {
        std::fs::copy(&shot, keep).unwrap();
    }
    assert!(
        mission["series"].as_u64().unwrap() >= 1 && mission["mu1"] == true,
        "{mission}"
    );
    // The wheel zooms (and stops following).
    let zoom = browser.eval(
        &page,
        "(() => { const m = document.getElementById('map'); const w = () => m.viewBox.baseVal.width; \
           const a = w(); const r = m.getBoundingClientRect(); \
           m.dispatchEvent(new WheelEvent('wheel', { deltaY: -300, clientX: r.x + r.width / 2, clientY: r.y + r.height / 2, bubbles: true, cancelable: true })); \
           return [a, w(), document.getElementById('follow').checked]; })()",
    );
    let z = zoom.as_array().unwrap();
    assert!(
        z[1].as_f64().unwrap() < z[0].as_f64().unwrap() && z[2] == false,
        "zoomed in: {zoom}"
    );

    // The server restarts: the page says so, and reconnects by itself.
    let summary = interrupt(&mut child);
    assert!(
        summary.contains("[pass] μ1 below 80 m during 0–30 s"),
        "{summary}"
    );
    assert!(
        browser
            .wait_for(
                &page,
                "document.getElementById('link').textContent !== 'connected'",
                Duration::from_secs(10)
            )
            .is_some(),
        "the page sees the server go"
    );
    let mut child = fly_edited(dir.path(), 400.0, &["--console", &console], with_mission);
    assert!(
        within(Duration::from_secs(30), four_engaged).is_some(),
        "four engaged again"
    );
    let back = browser.wait_for(
        &page,
        "document.getElementById('link').textContent === 'connected' && skeinUpdates() > 0",
        Duration::from_secs(10),
    );
    assert!(back.is_some(), "the page reconnected by itself");
    assert!(browser.wait_for(&page, drawn, Duration::from_secs(10)).is_some());

    // Hold all: nothing until confirmed, and the confirmation lists every target.
    browser.eval(
        &page,
        "window.asked = []; window.confirm = m => { asked.push(m); return false; }; \
         document.getElementById('holdall').click(); true",
    );
    std::thread::sleep(Duration::from_millis(1000));
    let asked = browser.eval(&page, "asked");
    assert_eq!(asked.as_array().unwrap().len(), 1, "{asked}");
    let question = asked[0].as_str().unwrap();
    assert!(
        (1..=4).all(|k| question.contains(&format!("slot {k}"))),
        "the question lists every target: {question}"
    );
    assert_eq!(phases(addr), ["Engaged"; 4], "declined: nothing changed");
    browser.eval(
        &page,
        "window.confirm = m => true; document.getElementById('holdall').click(); true",
    );
    let held = within(Duration::from_secs(3), || {
        phases(addr).iter().all(|p| p == "Closed")
    });
    assert!(held.is_some(), "every vehicle held: {:?}", phases(addr));
    assert!(
        browser
            .wait_for(
                &page,
                "document.querySelectorAll('tr.vehicle.idle').length === 4",
                Duration::from_secs(3)
            )
            .is_some(),
        "every row says held"
    );
    drop(browser);
    interrupt(&mut child);
}

/// `skein sitl --console`: the emulated vehicles' true state, and the operator as their
/// pilot: RTL switches the vehicle's mode; engage is the bridge's, and refused.
#[test]
fn the_sitl_console_shows_the_vehicles_and_switches_their_mode() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut t = common::config_table("paper-backstepping");
    common::use_free_ports(&mut t, false);
    let file = dir.path().join("sitl.toml");
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    let addr: SocketAddr = format!("127.0.0.1:{}", free_tcp_port()).parse().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_skein"))
        .args(["-q", "sitl"])
        .arg(&file)
        .args(["--duration", "120", "--console", &addr.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let modes = |addr| {
        let (_, body) = http(addr, "GET", "/api/v1/state", &[], None);
        json(&body)["vehicles"]
            .as_array()
            .map(|v| {
                v.iter()
                    .map(|x| x["mode"].as_str().unwrap_or("").to_string())
                    .collect::<Vec<_>>()
            })
            .unwrap_or_default()
    };
    assert!(
        within(Duration::from_secs(10), || TcpStream::connect(addr).is_ok()
            && modes(addr).len() == 4)
        .is_some(),
        "four vehicles on the SITL's console"
    );
    let (_, body) = http(addr, "GET", "/api/v1/state", &[], None);
    let v = json(&body);
    assert!(
        v["vehicles"][0]["pos_ned_m"][2].as_f64().unwrap() < -50.0,
        "airborne: {v}"
    );
    let before = modes(addr);
    assert!(before.iter().all(|m| m != "Rtl"), "{before:?}");
    let (code, text) = http(addr, "POST", "/api/v1/vehicles/2/rtl", &[], None);
    assert_eq!(code, 200, "{text}");
    assert!(
        within(Duration::from_secs(2), || modes(addr)[1] == "Rtl").is_some(),
        "vehicle 2 in RTL: {:?}",
        modes(addr)
    );
    assert_eq!(
        [&modes(addr)[0], &modes(addr)[2], &modes(addr)[3]],
        [&before[0], &before[2], &before[3]]
    );
    let (code, text) = http(addr, "POST", "/api/v1/vehicles/1/engage", &[], None);
    assert_eq!(
        (code, json(&text)["field"].as_str()),
        (409, Some("action")),
        "{text}"
    );
    let _ = child.kill();
    let _ = child.wait();
}
