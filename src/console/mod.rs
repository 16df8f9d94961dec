//! The operator's console (`--console`): a web page and a small JSON API, served with axum
//! from a thread of its own, every asset embedded (no CDN, fonts or tiles: it works
//! on a field laptop with no internet).
//!
//! It reads the fleet through a [`watch`] channel that the bridge's service fills with
//! [`FleetView`] snapshots, and acts through an [`mpsc`] channel of [`OperatorCommand`]s
//! that the service hands to the core's [`Core::operate`](crate::bridge::core::Core::operate),
//! the mission's own path. It never blocks the control loop and never looks at protocol
//! state itself.
//!
//! Security: on 127.0.0.1 (or ::1) it needs nothing; any other address, 127.0.0.2
//! included, needs `--console-remote` and then a token, printed at start, on every API
//! call and stream (`Authorization: Bearer TOKEN` or `?token=TOKEN`). Every request, the
//! page included, must name the console in its `Host` ([`ServedNames`]: the bound address,
//! `localhost` on loopback, or a `--console-name`), and an `Origin`, when sent, must name
//! the same: a page whose name was rebound to 127.0.0.1 (DNS rebinding) sends its own name
//! in both, and is refused. No GET changes anything.

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::Arc;

use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, oneshot, watch};

use crate::bridge::view::{FleetView, OperatorAction, Refusal};

/// The console's default address.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8470";

mod names;
pub mod sitl;
pub mod stream;

pub use names::ServedNames;

const PAGE: &str = include_str!("page.html");

/// What the operator asks of the bridge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// An action on one vehicle (0-based slot).
    Operate { slot: usize, action: OperatorAction },
    /// Dismiss an alert.
    Dismiss { id: u64 },
    /// Play, pause or seek a replay (`skein replay`; refused live).
    Replay(ReplayControl),
}

/// What a replay's operator can do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReplayControl {
    Play,
    Pause,
    /// To log time, s since its first frame.
    Seek(f64),
}

/// The refusal of a replay control by a live bridge.
pub fn not_a_replay() -> Refusal {
    Refusal {
        field: "replay",
        reason: "this console is live; play, pause and seek are for `skein replay`".into(),
    }
}

/// One operator request, and where its result goes.
#[derive(Debug)]
pub struct OperatorCommand {
    pub request: Request,
    pub reply: oneshot::Sender<Result<(), Refusal>>,
}

/// The service's ends of the console's channels.
pub struct ServiceEnds {
    pub views: watch::Sender<Arc<FleetView>>,
    pub commands: mpsc::UnboundedReceiver<OperatorCommand>,
    /// The mission to judge live, for the timeline, the verdicts and the metrics.
    pub mission: Option<crate::mission::live::LiveMission>,
}

#[derive(Clone)]
struct AppState {
    views: watch::Receiver<Arc<FleetView>>,
    commands: mpsc::UnboundedSender<OperatorCommand>,
    token: Option<String>,
    names: Arc<ServedNames>,
    encode_ns: Arc<std::sync::atomic::AtomicU64>,
}

/// A running console: where it listens, and the token it needs (if any).
pub struct Console {
    pub addr: SocketAddr,
    pub token: Option<String>,
    /// CPU time spent encoding its streams' messages, ns (on the console's own thread).
    pub encode_ns: Arc<std::sync::atomic::AtomicU64>,
}

/// The scenario's mission, to be judged while it flies (the console's timeline, verdicts
/// and metrics).
pub fn live_mission(s: &crate::scenario::Scenario) -> crate::mission::live::LiveMission {
    crate::mission::live::LiveMission::new(crate::mission::live::MissionPlan {
        plan: s.plan.clone(),
        graph: s.graph.clone(),
        expects: s.expects.clone(),
        events: s.events.clone(),
        infeasible: s.infeasible.clone(),
        initial_neu_m: s.vehicles.iter().map(|v| v.initial.pos_neu_m).collect(),
        duration_s: s.duration_s,
    })
}

/// Whether `addr` may be served without a token: the loopback default only.
pub fn tokenless(addr: &SocketAddr) -> bool {
    match addr.ip() {
        std::net::IpAddr::V4(ip) => ip == std::net::Ipv4Addr::LOCALHOST,
        std::net::IpAddr::V6(ip) => ip == std::net::Ipv6Addr::LOCALHOST,
    }
}

/// Binds the console on `addr` (any address but the loopback default needs `remote`) and
/// serves it from a thread of its own, to requests whose `Host` is one of its names (the
/// address, `localhost` on loopback, and `names`); returns it and the service's ends of
/// its channels.
pub async fn start(
    addr: SocketAddr,
    remote: bool,
    names: &[String],
) -> anyhow::Result<(Console, ServiceEnds)> {
    let token = if tokenless(&addr) {
        None
    } else if remote {
        let mut bytes = [0u8; 16];
        crate::keyfile::getrandom_fill(&mut bytes)?;
        Some(bytes.iter().map(|b| format!("{b:02x}")).collect())
    } else {
        anyhow::bail!(
            "--console {addr}: only {DEFAULT_ADDR} (or [::1]) is served without a token; add --console-remote to \
             serve another address with one"
        );
    };
    let listener = std::net::TcpListener::bind(addr).map_err(|e| anyhow::anyhow!("--console {addr}: {e}"))?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let names = Arc::new(ServedNames::new(addr, names)?);
    let (views_tx, views_rx) = watch::channel(Arc::new(FleetView::default()));
    let (commands_tx, commands_rx) = mpsc::unbounded_channel();
    let encode_ns = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let state = AppState {
        views: views_rx,
        commands: commands_tx,
        token: token.clone(),
        names,
        encode_ns: encode_ns.clone(),
    };
    let app = router(state);
    // The console serves from a thread of its own: encoding the streams and writing them
    // to their sockets (the kernel's loopback work included) never lands on the control
    // loop's thread, which only builds the views (`ServiceStats::console_cpu_ns`).
    std::thread::Builder::new()
        .name("console".into())
        .spawn(move || {
            let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else {
                tracing::error!("console: no runtime; the console is off");
                return;
            };
            rt.block_on(async move {
                match tokio::net::TcpListener::from_std(listener) {
                    Ok(listener) => {
                        let _ = axum::serve(listener, app).await;
                    }
                    Err(e) => tracing::error!("console: {e}; the console is off"),
                }
            });
        })?;
    Ok((
        Console {
            addr,
            token,
            encode_ns,
        },
        ServiceEnds {
            views: views_tx,
            commands: commands_rx,
            mission: None,
        },
    ))
}

fn router(state: AppState) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/api/v1/state", get(current))
        .route("/api/v1/stream", get(stream))
        .route("/api/v1/vehicles/{slot}/{action}", post(vehicle_command))
        .route("/api/v1/fleet/{action}", post(fleet_command))
        .route("/api/v1/alerts/{id}/dismiss", post(dismiss))
        .route("/api/v1/replay/{action}", post(replay_control))
        .fallback(|| async { error(StatusCode::NOT_FOUND, "path", "no such page or API call") })
        .layer(axum::middleware::from_fn_with_state(state.clone(), admit_names))
        .with_state(state)
}

/// Refuses, before any route (the page, the API, the stream and unknown paths alike), a
/// request whose `Host` is not one of the console's names or whose `Origin` names another.
async fn admit_names(
    State(state): State<AppState>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let headers = request.headers();
    let host = headers.get("host").and_then(|h| h.to_str().ok());
    if !host.is_some_and(|h| state.names.admits_host(h)) {
        return error(
            StatusCode::FORBIDDEN,
            "host",
            &format!(
                "this console answers to {} only (add a name with --console-name)",
                state.names
            ),
        );
    }
    if let Some(origin) = headers.get("origin") {
        if !origin.to_str().is_ok_and(|o| state.names.admits_origin(o)) {
            return error(
                StatusCode::FORBIDDEN,
                "origin",
                "a page of another origin may not use the console",
            );
        }
    }
    next.run(request).await
}

/// A 4xx JSON error naming the field and the reason.
fn error(status: StatusCode, field: &str, reason: &str) -> Response {
    #[derive(Serialize)]
    struct Body<'a> {
        error: &'a str,
        field: &'a str,
    }
    (status, Json(Body { error: reason, field })).into_response()
}

#[derive(Deserialize)]
struct TokenQuery {
    token: Option<String>,
}

/// Refuses a request without the token, when one is needed (its Host and Origin were
/// checked before any route, by [`admit_names`]).
fn admit(state: &AppState, headers: &HeaderMap, query: &TokenQuery) -> Result<(), Response> {
    let Some(token) = &state.token else { return Ok(()) };
    let bearer = headers
        .get("authorization")
        .and_then(|h| h.to_str().ok())
        .and_then(|h| h.strip_prefix("Bearer "));
    if bearer == Some(token.as_str()) || query.token.as_deref() == Some(token.as_str()) {
        Ok(())
    } else {
        Err(error(
            StatusCode::UNAUTHORIZED,
            "token",
            "this console needs its token",
        ))
    }
}

async fn page() -> Html<&'static str> {
    Html(PAGE)
}

async fn current(State(state): State<AppState>, headers: HeaderMap, Query(q): Query<TokenQuery>) -> Response {
    if let Err(r) = admit(&state, &headers, &q) {
        return r;
    }
    let view = state.views.borrow().clone();
    Json(&*view).into_response()
}

async fn stream(State(state): State<AppState>, headers: HeaderMap, Query(q): Query<TokenQuery>) -> Response {
    if let Err(r) = admit(&state, &headers, &q) {
        return r;
    }
    let mut rx = state.views.clone();
    rx.mark_changed();
    // Each client has its own encoder: it is sent what changed since its own last message.
    // Its encoding time is counted (`Console::encode_ns`): the console's cost, measured.
    let cost = state.encode_ns.clone();
    let events = futures_util::stream::unfold((rx, stream::Encoder::default()), move |(mut rx, mut enc)| {
        let cost = cost.clone();
        async move {
            rx.changed().await.ok()?;
            let view = rx.borrow_and_update().clone();
            let cpu0 = crate::cpu::thread_cpu_s();
            let event = Event::default()
                .retry(std::time::Duration::from_secs(1))
                .data(enc.encode(&view));
            let spent = (crate::cpu::thread_cpu_s() - cpu0).max(0.0);
            cost.fetch_add((spent * 1e9) as u64, std::sync::atomic::Ordering::Relaxed);
            Some((Ok::<_, Infallible>(event), (rx, enc)))
        }
    });
    Sse::new(events).keep_alive(KeepAlive::default()).into_response()
}

/// Sends one request to the service and waits for its answer.
async fn ask(state: &AppState, request: Request) -> Result<(), Refusal> {
    let (reply, answer) = oneshot::channel();
    let gone = || Refusal {
        field: "bridge",
        reason: "the bridge has stopped".into(),
    };
    state
        .commands
        .send(OperatorCommand { request, reply })
        .map_err(|_| gone())?;
    answer.await.unwrap_or_else(|_| Err(gone()))
}

#[derive(Serialize)]
struct Done {
    slot: usize,
    action: &'static str,
    ok: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
}

async fn vehicle_command(
    State(state): State<AppState>,
    headers: HeaderMap,
    Query(q): Query<TokenQuery>,
    Path((slot, action)): Path<(String, String)>,
) -> Response {
    if let Err(r) = admit(&state, &headers, &q) {
        return r;
    }
    let n = state.views.borrow().vehicles.len();
    let Some(slot) = slot.parse::<usize>().ok().filter(|s| (1..=n).contains(s)) else {
        return error(
            StatusCode::NOT_FOUND,
            "slot",
            &format!("no vehicle {slot} (the fleet has 1..={n})"),
        );
    };
    let Some(action) = OperatorAction::parse(&action) else {
        return error(
            StatusCode::BAD_REQUEST,
            "action",
            &format!("unknown action `{action}` (hold, release, loiter, rtl, engage)"),
        );
    };
    match ask(
        &state,
        Request::Operate {
            slot: slot - 1,
            action,
        },
    )
    .await
    {
        Ok(()) => Json(Done {
            slot,
            action: action.name(),
            ok: true,
            reason: None,
        })
        .into_response(),
        Err(r) => error(StatusCode::CONFLICT, r.field, &r.reason),
    }
}

#[derive(Deserialize)]
struct Confirm {
    /// The slots the operator confirmed (1-based): exactly those under formation control.
    confirm: Vec<usize>,
}

/// Hold or RTL for every vehicle under formation control. The body must list exactly
/// those vehicles (`{"confirm": [1, 2, 3, 4]}`): what the operator confirmed is what is
/// done, or nothing.
async fn fleet_command(
    State(state): State<AppState>,
    headers: HeaderMap,
    Query(q): Query<TokenQuery>,
    Path(action): Path<String>,
    body: Option<Json<Confirm>>,
) -> Response {
    if let Err(r) = admit(&state, &headers, &q) {
        return r;
    }
    let action = match OperatorAction::parse(&action) {
        Some(a @ (OperatorAction::Hold | OperatorAction::Rtl)) => a,
        _ => {
            return error(
                StatusCode::BAD_REQUEST,
                "action",
                &format!("`{action}` is not a fleet action (hold, rtl)"),
            )
        }
    };
    let targets: Vec<usize> = state
        .views
        .borrow()
        .vehicles
        .iter()
        .filter(|v| v.under_control)
        .map(|v| v.slot)
        .collect();
    let Some(Json(Confirm { mut confirm })) = body else {
        return error(
            StatusCode::BAD_REQUEST,
            "confirm",
            &format!("confirm the targets: send {{\"confirm\": {targets:?}}}"),
        );
    };
    confirm.sort_unstable();
    if confirm != targets {
        return error(
            StatusCode::CONFLICT,
            "confirm",
            &format!("the vehicles under formation control are {targets:?}, not {confirm:?}"),
        );
    }
    let mut done = Vec::new();
    for slot in targets {
        let r = ask(
            &state,
            Request::Operate {
                slot: slot - 1,
                action,
            },
        )
        .await;
        done.push(Done {
            slot,
            action: action.name(),
            ok: r.is_ok(),
            reason: r.err().map(|r| r.reason),
        });
    }
    Json(done).into_response()
}

async fn dismiss(
    State(state): State<AppState>,
    headers: HeaderMap,
    Query(q): Query<TokenQuery>,
    Path(id): Path<String>,
) -> Response {
    if let Err(r) = admit(&state, &headers, &q) {
        return r;
    }
    let Ok(id) = id.parse::<u64>() else {
        return error(
            StatusCode::BAD_REQUEST,
            "id",
            &format!("`{id}` is not an alert id"),
        );
    };
    match ask(&state, Request::Dismiss { id }).await {
        Ok(()) => Json(serde_json::json!({ "id": id, "dismissed": true })).into_response(),
        Err(r) => error(StatusCode::NOT_FOUND, r.field, &r.reason),
    }
}

#[derive(Deserialize)]
struct SeekBody {
    t_s: f64,
}

/// `POST /api/v1/replay/{play|pause|seek}`; a seek's body is `{"t_s": 12.5}`.
async fn replay_control(
    State(state): State<AppState>,
    headers: HeaderMap,
    Query(q): Query<TokenQuery>,
    Path(action): Path<String>,
    body: axum::body::Bytes,
) -> Response {
    if let Err(r) = admit(&state, &headers, &q) {
        return r;
    }
    // Play and pause take no body (the page sends an empty one as JSON).
    let seek = serde_json::from_slice::<SeekBody>(&body).ok();
    let control = match (action.as_str(), seek) {
        ("play", _) => ReplayControl::Play,
        ("pause", _) => ReplayControl::Pause,
        ("seek", Some(SeekBody { t_s })) if t_s.is_finite() && t_s >= 0.0 => ReplayControl::Seek(t_s),
        ("seek", _) => {
            return error(
                StatusCode::BAD_REQUEST,
                "t_s",
                "send {\"t_s\": s}, a log time of 0 s or more",
            )
        }
        _ => {
            return error(
                StatusCode::BAD_REQUEST,
                "action",
                &format!("unknown replay action `{action}` (play, pause, seek)"),
            )
        }
    };
    match ask(&state, Request::Replay(control)).await {
        Ok(()) => Json(serde_json::json!({ "action": action, "ok": true })).into_response(),
        Err(r) => error(StatusCode::CONFLICT, r.field, &r.reason),
    }
}
