//! The live mission page (`--web ADDR:PORT`): an HTTP server on the companion's tokio
//! runtime, one page whose HTML, CSS and JavaScript are compiled into the binary (no CDN:
//! it works on a boat without internet), fed by server-sent events.
//!
//! Data flow, kept off the control path: the recorder thread (`crate::output::recorder`),
//! which already takes every flown step off the control loop, hands each step and the
//! run loop's few-Hz status ([`Status`]: phase, link, ground truth, pause) to a [`LiveFeed`];
//! the feed keeps the track (thinned to [`TRACK_SPACING_M`]) and the coverage so far, and
//! publishes a [`Live`] snapshot on a `tokio::sync::watch` (the latest value only: a slow
//! page skips updates, nothing queues). Each page connection streams at most
//! [`SSE_PERIOD`] and sends only the track points it has not sent yet.
//!
//! Reading is open; acting is not: `POST /api/pause|resume|abort` needs
//! `Authorization: Bearer TOKEN` (the token printed at start; 401 otherwise, nothing
//! changes). An accepted request goes into the mission supervisor as an operator request
//! from `Requester::Page`, under the same rules as a COMMAND_LONG (a resume needs
//! `[takeover] quiet_s` of quiet since a takeover), and the HTTP answer carries the
//! supervisor's result (200 accepted, 409 otherwise).
//!
//! BlueOS: `GET /register_service` answers the helper's `ServiceMetadata`
//! (`bluerobotics/BlueOS:core/services/helper/main.py`), and `/`'s `<title>` is the name
//! the helper shows.
//!
//! A finished run opens in the same page, read-only ([`finished`]: `companion report
//! RUN_DIR --serve`).

pub mod finished;

use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Json, Response};
use axum::routing::{get, post};
use mavlink::dialects::ardupilotmega::MavResult;
use serde::Serialize;
use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot, watch};

/// The page's default port: 8720 is in none of BlueOS's lists (its own services 81, 2748,
/// 6020, 6030, 6040, 7777, 8000, 8081, 8088, 9000, 9002, 9090, 9100–9150, 27353; skipped
/// 22, 80, 2770, 5201, 5555, 5777, 6021, 7000, 8554).
pub const DEFAULT_PORT: u16 = 8720;

/// The longest a page connection waits between updates... and the shortest: 4 Hz.
pub const SSE_PERIOD: Duration = Duration::from_millis(250);

/// Track points closer than this to the last kept one are not kept (the page's track).
pub const TRACK_SPACING_M: f64 = 0.2;

/// Coverage so far is a polygon union over the whole track: at most this often.
pub const COVERAGE_PERIOD: Duration = Duration::from_secs(1);

/// The run loop hands a [`Status`] over at most this often (wall time).
pub const STATUS_PERIOD: Duration = Duration::from_millis(200);

/// How long an action waits for the supervisor's answer before the page is told so.
const ANSWER_WAIT: Duration = Duration::from_secs(5);

/// What does not change during a mission: served once at `/api/mission`.
#[derive(Debug, Clone, Serialize)]
pub struct MissionView {
    /// The workspace name (report.json's `workspace`).
    pub name: String,
    /// Free water: the outer ring, then the holes (obstacles), local NED [x north, y east], m.
    pub rings: Vec<Vec<[f64; 2]>>,
    /// The planned path, local NED, m.
    pub path: Vec<[f64; 2]>,
    /// Sensor footprint width, m.
    pub footprint_m: f64,
    pub version: &'static str,
    /// Set for a finished run (`companion report RUN_DIR --serve`): why the page is
    /// read-only. The page then hides its controls; actions are refused.
    pub finished: Option<String>,
}

impl MissionView {
    pub fn new(name: &str, water: &geo::Polygon<f64>, path: &[[f64; 2]], footprint_m: f64) -> Self {
        let ring = |l: &geo::LineString<f64>| l.0.iter().map(|c| [c.x, c.y]).collect::<Vec<_>>();
        let mut rings = vec![ring(water.exterior())];
        rings.extend(water.interiors().iter().map(ring));
        MissionView {
            name: name.to_string(),
            rings,
            path: path.to_vec(),
            footprint_m,
            version: env!("CARGO_PKG_VERSION"),
            finished: None,
        }
    }
}

/// The run loop's view of what a flown step does not say (a few Hz, from the control
/// loop's thread but after the setpoint went out, handed over without waiting).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Status {
    /// The supervisor's phase (boot, arm, dive, fly, paused, wind-down, done…).
    pub phase: String,
    pub armed: bool,
    /// Vehicle frames heard, in total.
    pub frames_in: u64,
    /// Wall seconds since the last odometry sample arrived (none yet: none).
    pub odometry_age_s: Option<f64>,
    /// TIMESYNC round trip, ms.
    pub rtt_ms: Option<f64>,
    /// The true position where the vehicle gives it (SIMSTATE), local NED, m.
    pub true_pos_m: Option<[f64; 2]>,
    /// The latest position estimate [x, y, z] m and yaw rad: the pose between flown
    /// steps too (paused, taken over, diving).
    pub pose: Option<[f64; 4]>,
    /// Takeovers by another GCS so far.
    pub takeovers: usize,
}

/// Link health for the page.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LinkHealth {
    pub frames_in: u64,
    pub odometry_age_s: Option<f64>,
    pub rtt_ms: Option<f64>,
    pub armed: bool,
}

/// One snapshot of the mission as the page shows it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Live {
    /// Bumped at every update.
    pub seq: u64,
    /// Vehicle time since the first control step, s.
    pub t_s: f64,
    /// [x north, y east, z down] m, yaw rad.
    pub pose: Option<[f64; 4]>,
    /// The waypoint flown to (the current sweep or transition) and their count.
    pub waypoint: usize,
    pub waypoints: usize,
    /// Coverage so far of the free water (0..1) by the estimated track.
    pub coverage: Option<f64>,
    /// 1 − |e|/ρ_p per axis at the latest step (below 0: outside the funnel).
    pub funnel_margin: [f64; 2],
    /// |τ|/τ_max per axis at the latest step (1: saturated).
    pub saturation: [f64; 2],
    pub max_error_ratio: f64,
    pub steps: u64,
    pub phase: String,
    pub link: LinkHealth,
    pub takeovers: usize,
    /// The verdict, once the mission ended (the binary's last line).
    pub verdict: Option<String>,
    /// Track lengths (points kept so far): estimated and true.
    pub track_len: usize,
    pub true_track_len: usize,
}

/// The shared state of the page's server.
struct Shared {
    mission: MissionView,
    token: String,
    live: watch::Receiver<Live>,
    track: Mutex<Tracks>,
    requests: mpsc::Sender<PageRequest>,
    /// A finished run: every action is refused (the mission is over).
    read_only: bool,
}

#[derive(Default)]
struct Tracks {
    est: Vec<[f64; 2]>,
    truth: Vec<[f64; 2]>,
}

/// What an operator asked for on the page.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PageAction {
    Pause,
    Resume,
    Abort,
}

/// An action from the page with where its answer goes.
pub struct PageRequest {
    pub action: PageAction,
    pub reply: oneshot::Sender<(MavResult, String)>,
}

/// The feed's side: owned by the recorder thread.
pub struct LiveFeed {
    tx: watch::Sender<Live>,
    shared: Arc<Shared>,
    water: Option<(geo::Polygon<f64>, f64)>,
    /// The flown positions for coverage (thinned to a fifth of the footprint radius).
    all: Vec<geo::Coord<f64>>,
    last_coverage: Option<Instant>,
    coverage_len: usize,
    live: Live,
}

impl LiveFeed {
    /// One flown step: its control.csv row, the waypoint count and max |e|/ρ_p so far.
    pub fn step(
        &mut self,
        r: &crate::output::csvlog::ControlRecord,
        waypoints_total: usize,
        max_error_ratio: f64,
    ) {
        let p = [r.x_m, r.y_m];
        // For coverage: thinned to a fifth of the footprint radius, as the report's.
        let keep = self.water.as_ref().map_or(0.0, |w| w.1 / 5.0);
        if self
            .all
            .last()
            .is_none_or(|q| (q.x - p[0]).hypot(q.y - p[1]) >= keep)
        {
            self.all.push(geo::Coord { x: p[0], y: p[1] });
        }
        {
            let mut t = self.shared.track.lock().unwrap_or_else(|e| e.into_inner());
            if t.est
                .last()
                .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) >= TRACK_SPACING_M)
            {
                t.est.push(p);
            }
            self.live.track_len = t.est.len();
        }
        let l = &mut self.live;
        l.t_s = r.t_s;
        l.pose = Some([r.x_m, r.y_m, r.z_m, r.yaw_rad]);
        l.waypoint = r.waypoint_index;
        l.waypoints = waypoints_total;
        for i in 0..2 {
            l.funnel_margin[i] = if r.rho_p_m[i] > 0.0 {
                1.0 - r.e_m[i].abs() / r.rho_p_m[i]
            } else {
                0.0
            };
            l.saturation[i] = if r.tau_max[i] > 0.0 {
                (r.tau[i].abs() / r.tau_max[i]).min(1.0)
            } else {
                0.0
            };
        }
        l.max_error_ratio = max_error_ratio;
        l.steps += 1;
        if let Some((poly, radius)) = &self.water
            && self.all.len() != self.coverage_len
            && self
                .last_coverage
                .is_none_or(|t| t.elapsed() >= COVERAGE_PERIOD)
        {
            l.coverage = Some(planner::coverage::coverage(poly, &self.all, *radius).coverage);
            self.coverage_len = self.all.len();
            self.last_coverage = Some(Instant::now());
        }
        self.publish();
    }

    /// The run loop's status.
    pub fn status(&mut self, st: &Status) {
        if let Some(p) = st.true_pos_m {
            let mut t = self.shared.track.lock().unwrap_or_else(|e| e.into_inner());
            if t.truth
                .last()
                .is_none_or(|q| (q[0] - p[0]).hypot(q[1] - p[1]) >= TRACK_SPACING_M)
            {
                t.truth.push(p);
            }
            self.live.true_track_len = t.truth.len();
        }
        if st.pose.is_some() {
            self.live.pose = st.pose;
        }
        self.live.phase = st.phase.clone();
        self.live.takeovers = st.takeovers;
        self.live.link = LinkHealth {
            frames_in: st.frames_in,
            odometry_age_s: st.odometry_age_s,
            rtt_ms: st.rtt_ms,
            armed: st.armed,
        };
        self.publish();
    }

    /// The flight is over: the final coverage of the whole track.
    pub fn finish(&mut self) {
        if let Some((poly, radius)) = &self.water
            && !self.all.is_empty()
        {
            self.live.coverage =
                Some(planner::coverage::coverage(poly, &self.all, *radius).coverage);
        }
        self.publish();
    }

    fn publish(&mut self) {
        self.live.seq += 1;
        let v = self.live.clone();
        self.tx.send_replace(v);
    }
}

/// The server's handle, for the driver and the CLI.
pub struct WebHandle {
    pub addr: SocketAddr,
    pub token: String,
    shared: Arc<Shared>,
    tx: watch::Sender<Live>,
    water: Option<(geo::Polygon<f64>, f64)>,
    /// The page's actions, for the run loop.
    pub requests: Option<mpsc::Receiver<PageRequest>>,
    shutdown: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl WebHandle {
    /// The feed for the recorder thread (one per flight).
    pub fn feed(&self) -> LiveFeed {
        LiveFeed {
            tx: self.tx.clone(),
            shared: self.shared.clone(),
            water: self.water.clone(),
            all: Vec::new(),
            last_coverage: None,
            coverage_len: 0,
            live: self.tx.borrow().clone(),
        }
    }

    /// The mission is over: show `verdict` (and the phase "done").
    pub fn verdict(&self, verdict: &str) {
        self.tx.send_modify(|l| {
            l.seq += 1;
            l.phase = "done".into();
            l.verdict = Some(verdict.to_string());
        });
    }

    /// Lets the open pages take the last update (one SSE period and a little), then
    /// stops the server.
    pub async fn shutdown(mut self) {
        tokio::time::sleep(SSE_PERIOD * 3).await;
        if let Some(s) = self.shutdown.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.task.take() {
            let _ = tokio::time::timeout(Duration::from_secs(2), t).await;
        }
    }
}

/// A fresh token: 128 bits from the kernel's random source, hex.
pub fn new_token() -> std::io::Result<String> {
    use std::io::Read;
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut b)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// Binds `addr` and serves the page until [`WebHandle::shutdown`].
pub async fn start(
    addr: SocketAddr,
    mission: MissionView,
    water: Option<(geo::Polygon<f64>, f64)>,
    token: String,
) -> std::io::Result<WebHandle> {
    start_with(addr, mission, water, token, false).await
}

/// [`start`], or with `read_only` a page whose actions are all refused (a finished run).
async fn start_with(
    addr: SocketAddr,
    mission: MissionView,
    water: Option<(geo::Polygon<f64>, f64)>,
    token: String,
    read_only: bool,
) -> std::io::Result<WebHandle> {
    let listener = tokio::net::TcpListener::bind(addr).await?;
    let addr = listener.local_addr()?;
    let (tx, rx) = watch::channel(Live {
        phase: "boot".into(),
        ..Live::default()
    });
    let (req_tx, req_rx) = mpsc::channel(8);
    let shared = Arc::new(Shared {
        mission,
        token: token.clone(),
        live: rx,
        track: Mutex::new(Tracks::default()),
        requests: req_tx,
        read_only,
    });
    let app = router(shared.clone());
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let serve = axum::serve(listener, app).with_graceful_shutdown(async move {
            let _ = stop_rx.await;
        });
        if let Err(e) = serve.await {
            tracing::warn!("the mission page's server stopped: {e}");
        }
    });
    Ok(WebHandle {
        addr,
        token,
        shared,
        tx,
        water,
        requests: Some(req_rx),
        shutdown: Some(stop_tx),
        task: Some(task),
    })
}

fn router(shared: Arc<Shared>) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/page.css", get(css))
        .route("/page.js", get(js))
        .route("/icon.svg", get(icon))
        .route("/register_service", get(register_service))
        .route("/api/mission", get(mission))
        .route("/api/live", get(live_now))
        .route("/api/events", get(events))
        .route("/api/pause", post(pause))
        .route("/api/resume", post(resume))
        .route("/api/abort", post(abort))
        .with_state(shared)
}

const PAGE_HTML: &str = include_str!("page.html");
const PAGE_CSS: &str = include_str!("page.css");
const PAGE_JS: &str = include_str!("page.js");
const ICON_SVG: &str = include_str!("icon.svg");

fn asset(kind: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, kind)], body).into_response()
}

async fn page() -> Response {
    asset("text/html; charset=utf-8", PAGE_HTML)
}
async fn css() -> Response {
    asset("text/css; charset=utf-8", PAGE_CSS)
}
async fn js() -> Response {
    asset("text/javascript; charset=utf-8", PAGE_JS)
}
async fn icon() -> Response {
    asset("image/svg+xml", ICON_SVG)
}

/// BlueOS's helper `ServiceMetadata` (`bluerobotics/BlueOS:core/services/helper/main.py`):
/// name, description, icon (an mdi icon name), company, version, webpage, api; optional
/// route, new_page, works_in_relative_paths.
#[derive(Debug, Serialize)]
pub struct ServiceMetadata {
    pub name: &'static str,
    pub description: &'static str,
    pub icon: &'static str,
    pub company: &'static str,
    pub version: &'static str,
    pub webpage: &'static str,
    pub api: &'static str,
    pub route: Option<&'static str>,
    pub new_page: Option<bool>,
    pub works_in_relative_paths: Option<bool>,
}

pub const SERVICE: ServiceMetadata = ServiceMetadata {
    name: "subsweep mission",
    description: "Live coverage mission of the subsweep companion: plan, track, coverage, funnels; pause, resume, abort",
    icon: "mdi-map-marker-path",
    company: "subsweep",
    version: env!("CARGO_PKG_VERSION"),
    // No public project page: the mission page itself (relative, as BlueOS proxies it).
    webpage: "/",
    api: "/api/mission",
    route: Some("/"),
    new_page: Some(false),
    // Every asset and API path on the page is relative: it works behind BlueOS's proxy.
    works_in_relative_paths: Some(true),
};

async fn register_service() -> Json<ServiceMetadata> {
    Json(SERVICE)
}

async fn mission(State(s): State<Arc<Shared>>) -> Json<MissionView> {
    Json(s.mission.clone())
}

/// One update as the page takes it: the snapshot and the track points it has not had.
#[derive(Serialize)]
struct Update<'a> {
    #[serde(flatten)]
    live: &'a Live,
    track_from: usize,
    track: &'a [[f64; 2]],
    true_track_from: usize,
    true_track: &'a [[f64; 2]],
}

fn update_json(s: &Shared, live: &Live, sent: &mut (usize, usize)) -> String {
    let t = s.track.lock().unwrap_or_else(|e| e.into_inner());
    let (a, b) = (sent.0.min(t.est.len()), sent.1.min(t.truth.len()));
    let u = Update {
        live,
        track_from: a,
        track: &t.est[a..],
        true_track_from: b,
        true_track: &t.truth[b..],
    };
    *sent = (t.est.len(), t.truth.len());
    serde_json::to_string(&u).unwrap_or_else(|_| "{}".into())
}

async fn live_now(State(s): State<Arc<Shared>>) -> Response {
    let live = s.live.borrow().clone();
    let body = update_json(&s, &live, &mut (0, 0));
    ([(header::CONTENT_TYPE, "application/json")], body).into_response()
}

async fn events(
    State(s): State<Arc<Shared>>,
) -> Sse<impl futures::Stream<Item = Result<SseEvent, Infallible>>> {
    let rx = s.live.clone();
    let stream = futures::stream::unfold(
        (s, rx, (0usize, 0usize), true),
        |(s, mut rx, mut sent, first)| async move {
            if !first {
                // At most every SSE_PERIOD, and only when something changed.
                tokio::time::sleep(SSE_PERIOD).await;
                if rx.changed().await.is_err() {
                    return None;
                }
            }
            let live = rx.borrow_and_update().clone();
            let data = update_json(&s, &live, &mut sent);
            Some((Ok(SseEvent::default().data(data)), (s, rx, sent, false)))
        },
    );
    Sse::new(stream).keep_alive(KeepAlive::default())
}

fn authorized(s: &Shared, headers: &HeaderMap) -> bool {
    headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .is_some_and(|t| constant_time_eq(t.trim().as_bytes(), s.token.as_bytes()))
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[derive(Serialize)]
struct ActionAnswer {
    accepted: bool,
    result: String,
    text: String,
}

fn answer(code: StatusCode, accepted: bool, result: &str, text: &str) -> Response {
    (
        code,
        Json(ActionAnswer {
            accepted,
            result: result.into(),
            text: text.into(),
        }),
    )
        .into_response()
}

async fn act(s: Arc<Shared>, headers: HeaderMap, action: PageAction) -> Response {
    if s.read_only {
        return answer(
            StatusCode::CONFLICT,
            false,
            "MISSION_OVER",
            "the mission is over: this is the report of a finished run, read-only",
        );
    }
    if !authorized(&s, &headers) {
        return answer(
            StatusCode::UNAUTHORIZED,
            false,
            "UNAUTHORIZED",
            "this needs the token printed when the companion started (Authorization: Bearer TOKEN)",
        );
    }
    let (reply, rx) = oneshot::channel();
    if s.requests.try_send(PageRequest { action, reply }).is_err() {
        return answer(
            StatusCode::SERVICE_UNAVAILABLE,
            false,
            "UNAVAILABLE",
            "the mission is not taking requests (over, or too many at once)",
        );
    }
    match tokio::time::timeout(ANSWER_WAIT, rx).await {
        Ok(Ok((result, text))) => {
            let ok = result == MavResult::MAV_RESULT_ACCEPTED;
            let code = if ok {
                StatusCode::OK
            } else {
                StatusCode::CONFLICT
            };
            answer(code, ok, &format!("{result:?}"), &text)
        }
        _ => answer(
            StatusCode::GATEWAY_TIMEOUT,
            false,
            "NO_ANSWER",
            "the mission did not answer (it may have ended)",
        ),
    }
}

async fn pause(State(s): State<Arc<Shared>>, h: HeaderMap) -> Response {
    act(s, h, PageAction::Pause).await
}
async fn resume(State(s): State<Arc<Shared>>, h: HeaderMap) -> Response {
    act(s, h, PageAction::Resume).await
}
async fn abort(State(s): State<Arc<Shared>>, h: HeaderMap) -> Response {
    act(s, h, PageAction::Abort).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_token_compares_whole() {
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"ab", b"abc"));
        let t = new_token().unwrap();
        assert_eq!(t.len(), 32);
        assert_ne!(t, new_token().unwrap());
    }

    #[test]
    fn the_default_port_is_none_of_blueos() {
        let taken = [
            22, 80, 81, 2748, 2770, 5201, 5555, 5777, 6020, 6021, 6030, 6040, 7000, 7777, 8000,
            8081, 8088, 8554, 9000, 9002, 9090, 9100, 9101, 9110, 9111, 9120, 9134, 9150, 27353,
        ];
        assert!(!taken.contains(&DEFAULT_PORT));
    }

    #[test]
    fn the_page_has_its_title_and_no_remote_assets() {
        assert!(PAGE_HTML.contains("<title>subsweep mission</title>"));
        for a in [PAGE_HTML, PAGE_CSS, PAGE_JS] {
            assert!(!a.contains("http://") && !a.contains("https://"));
        }
    }
}
