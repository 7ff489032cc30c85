//! `fluidrec edit serve`: the interactive editor (paper §6.1, §7.5, Fig. 15) as a small local
//! web server and one embedded page.
//!
//! The page shows the top view of a scene's surface targets, height-coloured, with a frame
//! slider; a click with a radius selects a feature S (read from the same software id buffer
//! as [`editing::select`], so the page's count is the library's); a click on a second scene
//! places the edited area M and shows the fused heights of eqs. 12–15 ([`editing::fuse`],
//! computed here) in the top view and a side view. Saving the feature, applying the fusion and
//! writing the batch file run the very [`EditOp`]s of `fluidrec edit batch` through
//! [`run_ops`], and the session's operations are exported as that batch file, so
//! `fluidrec edit batch` repeats every interactive edit with the same output files.
//!
//! # Endpoints
//! | method, path | what |
//! |---|---|
//! | `GET /`, `/editor.js`, `/editor.css` | the embedded page |
//! | `GET /api/scenes` | the scenes (index, name, frames, spacing, sites, bounds), the output folder |
//! | `GET /api/scenes/{s}/frames/{f}` | frame `f`'s surface targets, binary: `b"FRF1"`, `u32 n`, then `x[n]`, `y[n]`, `z[n]` as `f32` and `id[n]` as `u32`, little-endian |
//! | `POST /api/select` | `{scene, frame, x, y, radius}` → `{count, ids, millis}` |
//! | `POST /api/preview` | `{feature: click, area: click, frame, placement}` → fused heights of the area, ζ, a side view |
//! | `POST /api/feature` | `{scene, frame, x, y, radius, name?}`: extract S into `OUT/name` (an `extract` op) |
//! | `POST /api/apply` | `{feature, area, placement, name?}`: fuse a saved feature into `OUT/name` (a `fuse` op) |
//! | `POST /api/export` | `{name?}`: write `OUT/name.toml`, the session's batch file |
//! | `GET /api/session` | the operations so far and their batch file |
//!
//! # Security
//! The server binds a loopback address only. Scenes are referred to by index and frames by
//! number; no request string is ever joined into a path (output names must match
//! `[A-Za-z0-9][A-Za-z0-9_-]{0,63}` and name a new entry of the output folder). Requests
//! whose `Host` is not the bound address (or `localhost`) with its port, whose `Origin` is
//! another, or that a browser marks cross-site (`Sec-Fetch-Site`) get 403; POST bodies must be
//! JSON (415) of at most 1 MiB (413). Nothing is written except by the feature, apply and
//! export endpoints, each into a new folder or file committed atomically.

use crate::edit::{BatchFile, EditOp, ExtractOp, FuseOp, Pick, run_ops};
use crate::manifest::{RunManifest, frame_path};
use crate::ply::read_targets;
use anyhow::{Context, Result, bail, ensure};
use editing::{
    EditError, ExtractParams, Feature, FuseParams, IdBuffer, Placement, Region, SelectParams,
    Selection, TargetParticles, View,
};
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::{HashMap, VecDeque};
use std::io::{Cursor, Read};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The embedded page.
const INDEX_HTML: &str = include_str!("../assets/editor/index.html");
const EDITOR_JS: &str = include_str!("../assets/editor/editor.js");
const EDITOR_CSS: &str = include_str!("../assets/editor/editor.css");

/// The largest POST body accepted.
pub const MAX_BODY: usize = 1 << 20;
/// Threads answering requests.
const WORKERS: usize = 4;
/// Frames (surface layers) kept in memory, over all scenes.
const FRAME_CACHE: usize = 16;
/// Id buffers kept in memory.
const BUFFER_CACHE: usize = 4;
/// The default port of `fluidrec edit serve`.
pub const DEFAULT_PORT: u16 = 8765;

/// What [`serve`] serves.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Scene folders (run.json + targets/NNNN.ply), referred to by their index in this list.
    pub scenes: Vec<PathBuf>,
    /// Where the feature, apply and export endpoints create their new folders and files.
    /// Created when first written.
    pub out: PathBuf,
    /// Address to bind; must be a loopback address. Default 127.0.0.1.
    pub host: IpAddr,
    /// Port; 0 picks a free one. Default [`DEFAULT_PORT`].
    pub port: u16,
}

impl ServeConfig {
    /// Serve `scenes` on 127.0.0.1:[`DEFAULT_PORT`], writing into `out`.
    pub fn new(scenes: Vec<PathBuf>, out: PathBuf) -> Self {
        Self {
            scenes,
            out,
            host: IpAddr::V4(Ipv4Addr::LOCALHOST),
            port: DEFAULT_PORT,
        }
    }
}

/// A running editor server; [`Server::stop`] (or dropping it) shuts it down.
pub struct Server {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    workers: Vec<JoinHandle<()>>,
}

impl Server {
    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's URL.
    pub fn url(&self) -> String {
        format!("http://{}/", host_port(self.addr))
    }

    /// Stop answering and wait for the worker threads.
    pub fn stop(mut self) {
        self.shutdown();
    }

    /// Block until the server stops (it does not by itself: the CLI runs until interrupted).
    pub fn wait(mut self) {
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// `host:port` as it appears in a `Host` header (`[::1]:port` for IPv6).
fn host_port(addr: SocketAddr) -> String {
    match addr.ip() {
        IpAddr::V4(ip) => format!("{ip}:{}", addr.port()),
        IpAddr::V6(ip) => format!("[{ip}]:{}", addr.port()),
    }
}

/// Load the scenes, bind the address and start answering in background threads.
///
/// # Errors
/// A scene folder that cannot be read (no run.json, no frames, a missing or unreadable
/// `targets/NNNN.ply` of frame 0), a non-loopback `host`, or an address that cannot be bound.
pub fn serve(config: ServeConfig) -> Result<Server> {
    ensure!(
        config.host.is_loopback(),
        "the editor serves on a loopback address only (got {}); it has no authentication",
        config.host
    );
    ensure!(!config.scenes.is_empty(), "give at least one scene folder");
    let out = std::path::absolute(&config.out)
        .with_context(|| format!("cannot resolve {}", config.out.display()))?;
    let mut scenes = Vec::with_capacity(config.scenes.len());
    for dir in &config.scenes {
        scenes.push(Arc::new(
            SceneEntry::open(dir).with_context(|| format!("cannot open {}", dir.display()))?,
        ));
    }
    let http = tiny_http::Server::http(SocketAddr::new(config.host, config.port))
        .map_err(|e| anyhow::anyhow!("cannot listen on {}:{}: {e}", config.host, config.port))?;
    let addr = http
        .server_addr()
        .to_ip()
        .context("the server did not bind an IP address")?;
    let hp = host_port(addr);
    let hosts = vec![hp.clone(), format!("localhost:{}", addr.port())];
    let state = Arc::new(State {
        origins: hosts.iter().map(|h| format!("http://{h}")).collect(),
        hosts,
        out,
        scenes: RwLock::new(scenes),
        frames: Mutex::new(Lru::new(FRAME_CACHE)),
        buffers: Mutex::new(Lru::new(BUFFER_CACHE)),
        session: Mutex::new(Session::default()),
    });
    let http = Arc::new(http);
    let stop = Arc::new(AtomicBool::new(false));
    let workers = (0..WORKERS)
        .map(|k| {
            let (http, state, stop) = (http.clone(), state.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("fluidrec-serve-{k}"))
                .spawn(move || {
                    while !stop.load(Ordering::SeqCst) {
                        match http.recv_timeout(Duration::from_millis(50)) {
                            Ok(Some(request)) => answer(&state, request),
                            Ok(None) => {}
                            Err(_) => break,
                        }
                    }
                })
                .context("cannot start a server thread")
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Server {
        addr,
        stop,
        workers,
    })
}

/// One scene folder.
struct SceneEntry {
    /// The folder (absolute), as the operations name it.
    path: PathBuf,
    manifest: RunManifest,
    /// Surface bounds of frame 0 `[x_min, y_min, x_max, y_max]` (site centres).
    bounds: [f32; 4],
}

impl SceneEntry {
    fn open(dir: &Path) -> Result<Self> {
        let path = std::fs::canonicalize(dir)
            .with_context(|| format!("{} does not exist", dir.display()))?;
        let manifest = RunManifest::read(&path)?;
        ensure!(!manifest.frames.is_empty(), "its run.json lists no frames");
        let d = manifest.particles.spacing;
        ensure!(
            d.is_finite() && d > 0.0,
            "its run.json has an invalid particle spacing {d}"
        );
        let mut entry = Self {
            path,
            manifest,
            bounds: [0.0; 4],
        };
        let frame0 = entry.load(0)?;
        entry.bounds = editing::surface_bounds(&frame0)
            .context("frame 0 has no surface-layer target particle")?;
        Ok(entry)
    }

    fn name(&self) -> String {
        self.path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.path.display().to_string())
    }

    fn spacing(&self) -> f32 {
        self.manifest.particles.spacing
    }

    fn frames(&self) -> usize {
        self.manifest.frames.len()
    }

    /// Frame `f`'s surface layer (the path is built from the manifest's frame index).
    fn load(&self, f: usize) -> Result<TargetParticles> {
        let index = self.manifest.frames[f].index;
        let file = frame_path(&self.path, "targets", index, "ply");
        Ok(read_targets(&file)
            .with_context(|| format!("cannot read the targets of frame {f}"))?
            .surface_layer())
    }
}

/// What the session did: the operations run (in order) and the features saved.
#[derive(Default)]
struct Session {
    ops: Vec<EditOp>,
    /// Saved features: folder, source scene and click.
    features: Vec<SavedFeature>,
}

#[derive(Clone)]
struct SavedFeature {
    out: PathBuf,
    click: Click,
    frames: usize,
    particles: usize,
}

/// A tiny least-recently-used cache.
struct Lru<K, V> {
    cap: usize,
    items: VecDeque<(K, V)>,
}

impl<K: PartialEq, V: Clone> Lru<K, V> {
    fn new(cap: usize) -> Self {
        Self {
            cap,
            items: VecDeque::new(),
        }
    }

    fn get(&mut self, key: &K) -> Option<V> {
        let k = self.items.iter().position(|(k, _)| k == key)?;
        let item = self.items.remove(k).expect("found");
        let v = item.1.clone();
        self.items.push_front(item);
        Some(v)
    }

    fn put(&mut self, key: K, value: V) {
        self.items.retain(|(k, _)| k != &key);
        self.items.push_front((key, value));
        self.items.truncate(self.cap);
    }
}

struct State {
    /// Accepted `Host` values.
    hosts: Vec<String>,
    /// Accepted `Origin` values.
    origins: Vec<String>,
    out: PathBuf,
    scenes: RwLock<Vec<Arc<SceneEntry>>>,
    frames: Mutex<Lru<(usize, usize), Arc<TargetParticles>>>,
    buffers: Mutex<Lru<(usize, usize), Arc<IdBuffer>>>,
    session: Mutex<Session>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// An error answer: a status and a message, sent as `{"error": …, "status": …}`.
#[derive(Debug)]
struct ApiError {
    status: u16,
    message: String,
}

fn err(status: u16, message: impl Into<String>) -> ApiError {
    ApiError {
        status,
        message: message.into(),
    }
}

impl From<EditError> for ApiError {
    fn from(e: EditError) -> Self {
        err(422, e.to_string())
    }
}

/// A successful answer.
enum Reply {
    Json(Value),
    Created(Value),
    Bytes(&'static str, Vec<u8>),
}

type ApiResult = Result<Reply, ApiError>;

fn header<'a>(request: &'a tiny_http::Request, name: &str) -> Option<&'a str> {
    request
        .headers()
        .iter()
        .find(|h| h.field.as_str().as_str().eq_ignore_ascii_case(name))
        .map(|h| h.value.as_str())
}

fn answer(state: &State, mut request: tiny_http::Request) {
    let mut warm = None;
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        route(state, &mut request, &mut warm)
    }))
    .unwrap_or_else(|_| Err(err(500, "internal error (a bug: the handler panicked)")));
    let is_html = matches!(&outcome, Ok(Reply::Bytes(t, _)) if t.starts_with("text/html"));
    let (status, content_type, body) = match outcome {
        Ok(Reply::Json(v)) => (200, "application/json", v.to_string().into_bytes()),
        Ok(Reply::Created(v)) => (201, "application/json", v.to_string().into_bytes()),
        Ok(Reply::Bytes(t, b)) => (200, t, b),
        Err(e) => (
            e.status,
            "application/json",
            json!({ "error": e.message, "status": e.status })
                .to_string()
                .into_bytes(),
        ),
    };
    let len = body.len();
    let mut response = tiny_http::Response::new(
        tiny_http::StatusCode(status),
        vec![],
        Cursor::new(body),
        Some(len),
        None,
    )
    .with_chunked_threshold(usize::MAX);
    let mut headers = vec![
        ("Content-Type", content_type),
        ("Cache-Control", "no-store"),
        ("X-Content-Type-Options", "nosniff"),
        ("X-Frame-Options", "DENY"),
        ("Referrer-Policy", "no-referrer"),
        ("Cross-Origin-Resource-Policy", "same-origin"),
    ];
    if is_html {
        headers.push((
            "Content-Security-Policy",
            "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; \
             connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
        ));
    }
    if status == 405 {
        headers.push(("Allow", "GET, POST"));
    }
    for (k, v) in headers {
        if let Ok(h) = tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()) {
            response.add_header(h);
        }
    }
    let _ = request.respond(response);
    // A page that fetched a frame will click on it next: render its id buffer now, so that
    // the first click is as fast as the others.
    if let Some((s, f)) = warm {
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| state.id_buffer(s, f)));
    }
}

/// Check the request's origin, then dispatch it. `warm` is set to a frame whose id buffer
/// should be rendered once the answer is sent.
fn route(
    state: &State,
    request: &mut tiny_http::Request,
    warm: &mut Option<(usize, usize)>,
) -> ApiResult {
    // DNS rebinding and cross-site requests: the Host must be ours, an Origin (browsers send
    // one with every POST and cross-origin fetch) must be ours, and a browser must not mark
    // the request as coming from another site.
    let host = header(request, "Host").ok_or_else(|| err(403, "missing Host header"))?;
    if !state.hosts.iter().any(|h| h.eq_ignore_ascii_case(host)) {
        return Err(err(
            403,
            format!(
                "foreign Host `{host}`: this server answers only to {}",
                state.hosts[0]
            ),
        ));
    }
    if let Some(origin) = header(request, "Origin")
        && !state.origins.iter().any(|o| o.eq_ignore_ascii_case(origin))
    {
        return Err(err(403, format!("foreign Origin `{origin}`")));
    }
    if let Some(site) = header(request, "Sec-Fetch-Site")
        && !(site.eq_ignore_ascii_case("same-origin") || site.eq_ignore_ascii_case("none"))
    {
        return Err(err(
            403,
            format!("cross-origin request (Sec-Fetch-Site: {site})"),
        ));
    }

    let url = request.url().to_owned();
    if !url.starts_with('/') {
        return Err(err(
            400,
            "the request target must be a path starting with `/`",
        ));
    }
    let path = url.split(['?', '#']).next().unwrap_or("");
    let method = request.method().clone();
    use tiny_http::Method::{Get, Post};
    match (&method, path) {
        (Get, "/" | "/index.html") => Ok(Reply::Bytes(
            "text/html; charset=utf-8",
            INDEX_HTML.as_bytes().to_vec(),
        )),
        (Get, "/editor.js") => Ok(Reply::Bytes(
            "text/javascript; charset=utf-8",
            EDITOR_JS.as_bytes().to_vec(),
        )),
        (Get, "/editor.css") => Ok(Reply::Bytes(
            "text/css; charset=utf-8",
            EDITOR_CSS.as_bytes().to_vec(),
        )),
        (Get, "/api/scenes") => Ok(Reply::Json(scene_list(state))),
        (Get, "/api/session") => session_info(state),
        (Post, "/api/select") => select(state, &body(request)?),
        (Post, "/api/preview") => preview(state, &body(request)?),
        (Post, "/api/feature") => save_feature(state, &body(request)?),
        (Post, "/api/apply") => apply(state, &body(request)?),
        (Post, "/api/export") => export(state, &body(request)?),
        (Get, p) if p.starts_with("/api/scenes/") => {
            let parts: Vec<&str> = p["/api/scenes/".len()..].split('/').collect();
            match parts.as_slice() {
                [s, "frames", f] => {
                    let s = number(s, "scene")?;
                    let f = number(f, "frame")?;
                    let reply = frame_bytes(state, s, f)?;
                    *warm = Some((s, f));
                    Ok(reply)
                }
                _ => Err(err(404, format!("no such resource `{p}`"))),
            }
        }
        (Get | Post, _) => {
            let known = [
                "/",
                "/index.html",
                "/editor.js",
                "/editor.css",
                "/api/scenes",
                "/api/session",
                "/api/select",
                "/api/preview",
                "/api/feature",
                "/api/apply",
                "/api/export",
            ];
            if known.contains(&path) {
                Err(err(405, format!("{method} is not allowed on {path}")))
            } else {
                Err(err(404, format!("no such resource `{path}`")))
            }
        }
        _ => Err(err(405, format!("method {method} is not allowed"))),
    }
}

/// A path segment that must be a decimal index.
fn number(s: &str, what: &str) -> Result<usize, ApiError> {
    if s.is_empty() || s.len() > 9 || !s.bytes().all(|b| b.is_ascii_digit()) {
        return Err(err(400, format!("`{s}` is not a {what} number")));
    }
    s.parse()
        .map_err(|_| err(400, format!("`{s}` is not a {what} number")))
}

/// The JSON body of a POST.
fn body(request: &mut tiny_http::Request) -> Result<Value, ApiError> {
    let ct = header(request, "Content-Type").unwrap_or("");
    let mime = ct.split(';').next().unwrap_or("").trim();
    if !mime.eq_ignore_ascii_case("application/json") {
        return Err(err(
            415,
            format!("the body must be application/json (got `{ct}`)"),
        ));
    }
    let too_large = |request: &mut tiny_http::Request| {
        // Read (a bounded amount of) the rest, so that the client gets the answer instead of
        // a connection reset.
        let _ = std::io::copy(
            &mut request.as_reader().take(4 * MAX_BODY as u64),
            &mut std::io::sink(),
        );
        err(413, format!("the body is larger than {MAX_BODY} bytes"))
    };
    if request.body_length().is_some_and(|n| n > MAX_BODY) {
        return Err(too_large(request));
    }
    let mut bytes = Vec::new();
    request
        .as_reader()
        .take(MAX_BODY as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| err(400, format!("cannot read the body: {e}")))?;
    if bytes.len() > MAX_BODY {
        return Err(too_large(request));
    }
    serde_json::from_slice(&bytes).map_err(|e| err(400, format!("the body is not JSON: {e}")))
}

/// Parse a body into a request struct (unknown fields refused).
fn parse<T: serde::de::DeserializeOwned>(v: &Value) -> Result<T, ApiError> {
    T::deserialize(v).map_err(|e| err(400, format!("malformed request: {e}")))
}

/// A click on a scene's top view.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct Click {
    scene: usize,
    frame: usize,
    x: f32,
    y: f32,
    radius: f32,
}

impl Click {
    fn region(&self) -> Region {
        Region::Click {
            x: self.x,
            y: self.y,
            radius: self.radius,
        }
    }

    fn pick(&self) -> Pick {
        Pick {
            selection: None,
            regions: vec![self.region()],
            frame: self.frame,
            render: SelectParams::default(),
        }
    }
}

impl State {
    fn scene(&self, s: usize) -> Result<Arc<SceneEntry>, ApiError> {
        let scenes = self.scenes.read().unwrap_or_else(|e| e.into_inner());
        scenes.get(s).cloned().ok_or_else(|| {
            err(
                404,
                format!("there is no scene {s} (scenes 0..{})", scenes.len()),
            )
        })
    }

    fn frame(
        &self,
        s: usize,
        f: usize,
    ) -> Result<(Arc<SceneEntry>, Arc<TargetParticles>), ApiError> {
        let scene = self.scene(s)?;
        if f >= scene.frames() {
            return Err(err(
                404,
                format!("scene {s} has no frame {f} (frames 0..{})", scene.frames()),
            ));
        }
        if let Some(frame) = lock(&self.frames).get(&(s, f)) {
            return Ok((scene, frame));
        }
        let frame = Arc::new(
            scene
                .load(f)
                .map_err(|e| err(500, format!("scene {s}: {e:#}")))?,
        );
        lock(&self.frames).put((s, f), frame.clone());
        Ok((scene, frame))
    }

    /// The id buffer [`editing::select`] renders for a click on this frame (the same view,
    /// pixel and splat radius), kept for the next click.
    fn id_buffer(
        &self,
        s: usize,
        f: usize,
    ) -> Result<(Arc<TargetParticles>, Arc<IdBuffer>), ApiError> {
        let (scene, frame) = self.frame(s, f)?;
        if let Some(b) = lock(&self.buffers).get(&(s, f)) {
            return Ok((frame, b));
        }
        let params = SelectParams::default();
        let d = scene.spacing();
        let bounds = editing::surface_bounds(&frame).ok_or_else(|| {
            err(
                422,
                format!("frame {f} of scene {s} has no surface particle"),
            )
        })?;
        let splat = params.splat_radius * d;
        let view = View::covering(
            [bounds[0] - splat, bounds[1] - splat],
            [bounds[2] + splat, bounds[3] + splat],
            params.pixel * d,
        )?;
        let buffer = Arc::new(IdBuffer::render(&frame, view, splat)?);
        lock(&self.buffers).put((s, f), buffer.clone());
        Ok((frame, buffer))
    }

    /// The ids a click selects (possibly none).
    fn click(&self, c: &Click) -> Result<(Arc<TargetParticles>, Selection), ApiError> {
        if !(c.x.is_finite() && c.y.is_finite()) {
            return Err(err(400, "the click position must be finite"));
        }
        if !(c.radius.is_finite() && c.radius >= 0.0) {
            return Err(err(
                400,
                format!("the radius must be a finite length ≥ 0 (got {})", c.radius),
            ));
        }
        let (frame, buffer) = self.id_buffer(c.scene, c.frame)?;
        let ids = editing::select_click(&buffer, c.x, c.y, c.radius);
        Ok((frame, Selection::from(ids)))
    }
}

fn scene_list(state: &State) -> Value {
    let scenes = state.scenes.read().unwrap_or_else(|e| e.into_inner());
    let list: Vec<Value> = scenes
        .iter()
        .enumerate()
        .map(|(k, s)| {
            json!({
                "index": k,
                "name": s.name(),
                "path": s.path.display().to_string(),
                "frames": s.frames(),
                "spacing": s.spacing(),
                "sites": s.manifest.particles.sites,
                "bounds": s.bounds,
                "command": s.manifest.command,
            })
        })
        .collect();
    json!({ "scenes": list, "out": state.out.display().to_string() })
}

fn frame_bytes(state: &State, s: usize, f: usize) -> ApiResult {
    let (_, frame) = state.frame(s, f)?;
    let n = frame.len();
    let mut out = Vec::with_capacity(8 + 16 * n);
    out.extend_from_slice(b"FRF1");
    out.extend_from_slice(&(n as u32).to_le_bytes());
    for c in 0..3 {
        for p in &frame.positions {
            out.extend_from_slice(&p[c].to_le_bytes());
        }
    }
    for id in &frame.ids {
        out.extend_from_slice(&id.to_le_bytes());
    }
    Ok(Reply::Bytes("application/octet-stream", out))
}

fn select(state: &State, body: &Value) -> ApiResult {
    let c: Click = parse(body)?;
    let start = Instant::now();
    let (_, sel) = state.click(&c)?;
    let millis = start.elapsed().as_secs_f64() * 1e3;
    Ok(Reply::Json(json!({
        "count": sel.len(),
        "ids": sel.ids(),
        "millis": millis,
    })))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PreviewRequest {
    /// The feature S: a click on its scene (its frame is the frame it is read on).
    feature: Click,
    /// The edited area M: a click on the scene to edit.
    area: Click,
    /// The frame of M's scene to preview.
    frame: usize,
    /// Position (default: the area's click), rotation and scale of the feature.
    #[serde(default)]
    placement: Placement,
}

/// The fused heights of one frame, as `fluidrec edit fuse` would write them: S extracted from
/// the feature frame that `fuse` pairs with `frame` (all frames extracted, looped), laid onto
/// M with the dynamic weight.
fn preview(state: &State, body: &Value) -> ApiResult {
    let req: PreviewRequest = parse(body)?;
    let start = Instant::now();
    let (_, s_sel) = state.click(&req.feature)?;
    if s_sel.is_empty() {
        return Err(err(422, "the feature's click selects no particle"));
    }
    let (_, m_sel) = state.click(&req.area)?;
    if m_sel.is_empty() {
        return Err(err(422, "the edited area's click selects no particle"));
    }
    let source = state.scene(req.feature.scene)?;
    let target = state.scene(req.area.scene)?;
    let (_, frame) = state.frame(req.area.scene, req.frame)?;
    // `fuse` over all scene frames pairs scene frame s with feature frame s mod (frames of
    // the feature), and `extract` over all source frames takes the anchor from frame 0.
    let ff = req.frame % source.frames();
    let (_, sframe) = state.frame(req.feature.scene, ff)?;
    let (_, frame0) = state.frame(req.feature.scene, 0)?;
    let mut feature: Feature = editing::extract(
        std::slice::from_ref(&*sframe),
        source.spacing(),
        &s_sel,
        &ExtractParams::default(),
    )?;
    feature.anchor = anchor(&frame0, &s_sel)
        .ok_or_else(|| err(422, "the feature is not present in frame 0 of its scene"))?;
    let mut placement = req.placement;
    placement.position = Some(placement.position.unwrap_or([req.area.x, req.area.y]));
    let params = FuseParams {
        placement,
        ..FuseParams::default()
    };
    let fusion = editing::fuse(
        std::slice::from_ref(&*frame),
        target.spacing(),
        &m_sel,
        &feature,
        &params,
    )?;
    let fused = &fusion.frames[0];
    let r = &fusion.report[0];
    let zeta: HashMap<u32, f32> = r.zeta.iter().copied().collect();
    let (mut ids, mut zs, mut ws) = (vec![], vec![], vec![]);
    for (k, id) in fused.ids.iter().enumerate() {
        if let Some(&w) = zeta.get(id) {
            ids.push(*id);
            zs.push(fused.positions[k].z);
            ws.push(w);
        }
    }
    // The side view: the row of sites through the placed position, before and after.
    let pos = placement.position.expect("set above");
    let row_y = frame
        .positions
        .iter()
        .map(|p| p.y)
        .min_by(|a, b| (a - pos[1]).abs().total_cmp(&(b - pos[1]).abs()))
        .unwrap_or(pos[1]);
    let d = target.spacing();
    let mut row: Vec<usize> = (0..frame.len())
        .filter(|&k| (frame.positions[k].y - row_y).abs() < 0.25 * d)
        .collect();
    row.sort_by(|&a, &b| frame.positions[a].x.total_cmp(&frame.positions[b].x));
    let side = json!({
        "y": row_y,
        "x": row.iter().map(|&k| frame.positions[k].x).collect::<Vec<_>>(),
        "before": row.iter().map(|&k| frame.positions[k].z).collect::<Vec<_>>(),
        "after": row.iter().map(|&k| fused.positions[k].z).collect::<Vec<_>>(),
        "zeta": row.iter().map(|&k| zeta.get(&frame.ids[k]).copied().unwrap_or(0.0)).collect::<Vec<_>>(),
    });
    Ok(Reply::Json(json!({
        "frame": req.frame,
        "feature_frame": ff,
        "feature_count": s_sel.len(),
        "area_count": m_sel.len(),
        "fused": r.fused,
        "weighted": r.weighted,
        "max_zeta": r.max_zeta,
        "varpi": r.varpi,
        "tau": r.tau,
        "base": r.base,
        "position": pos,
        "ids": ids,
        "z": zs,
        "zeta": ws,
        "side": side,
        "millis": start.elapsed().as_secs_f64() * 1e3,
    })))
}

/// The centroid of the selected surface particles of a frame, summed as [`editing::extract`]
/// sums it.
fn anchor(frame: &TargetParticles, sel: &Selection) -> Option<[f32; 2]> {
    let (mut sx, mut sy, mut n) = (0.0f64, 0.0f64, 0usize);
    for (k, p) in frame.positions.iter().enumerate() {
        if frame.layers[k] == 0 && sel.contains(frame.ids[k]) {
            (sx, sy, n) = (sx + p.x as f64, sy + p.y as f64, n + 1);
        }
    }
    (n > 0).then(|| [(sx / n as f64) as f32, (sy / n as f64) as f32])
}

/// Check an output name: a plain folder or file stem, never a path.
fn check_name(name: &str) -> Result<(), ApiError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name.as_bytes()[0].is_ascii_alphanumeric()
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok {
        Ok(())
    } else {
        Err(err(
            400,
            format!(
                "`{name}` is not a valid name: use 1 to 64 letters, digits, `-` or `_`, \
                 starting with a letter or digit"
            ),
        ))
    }
}

/// The output path for `name` (checked) or the first free `{stem}-N{ext}`; 409 when taken.
fn output_path(
    state: &State,
    name: Option<&str>,
    stem: &str,
    ext: &str,
) -> Result<PathBuf, ApiError> {
    match name {
        Some(name) => {
            check_name(name)?;
            let path = state.out.join(format!("{name}{ext}"));
            if path.symlink_metadata().is_ok() {
                return Err(err(
                    409,
                    format!("{} already exists; choose another name", path.display()),
                ));
            }
            Ok(path)
        }
        None => (1..100_000)
            .map(|k| state.out.join(format!("{stem}-{k}{ext}")))
            .find(|p| p.symlink_metadata().is_err())
            .ok_or_else(|| err(409, "no free output name")),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FeatureRequest {
    scene: usize,
    frame: usize,
    x: f32,
    y: f32,
    radius: f32,
    #[serde(default)]
    name: Option<String>,
}

/// Run one operation as `fluidrec edit batch` would, and log it.
fn run_logged(session: &mut Session, op: EditOp) -> Result<(), ApiError> {
    run_ops(std::slice::from_ref(&op), false, true)
        .map_err(|e| err(422, format!("the edit failed: {e:#}")))?;
    session.ops.push(op);
    Ok(())
}

fn save_feature(state: &State, body: &Value) -> ApiResult {
    let req: FeatureRequest = parse(body)?;
    let click = Click {
        scene: req.scene,
        frame: req.frame,
        x: req.x,
        y: req.y,
        radius: req.radius,
    };
    let (_, sel) = state.click(&click)?;
    if sel.is_empty() {
        return Err(err(422, "the click selects no particle: nothing to save"));
    }
    let scene = state.scene(req.scene)?;
    // One writer at a time: names are checked and taken under the lock.
    let mut session = lock(&state.session);
    let out = output_path(state, req.name.as_deref(), "feature", "")?;
    let op = EditOp::Extract(ExtractOp {
        scene: scene.path.clone(),
        name: None,
        out: out.clone(),
        select: click.pick(),
        frames: None,
        params: ExtractParams::default(),
    });
    run_logged(&mut session, op)?;
    session.features.push(SavedFeature {
        out: out.clone(),
        click,
        frames: scene.frames(),
        particles: sel.len(),
    });
    Ok(Reply::Created(json!({
        "feature": session.features.len() - 1,
        "out": out.display().to_string(),
        "frames": scene.frames(),
        "particles": sel.len(),
        "ops": session.ops.len(),
    })))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ApplyRequest {
    /// Index of a feature saved in this session.
    feature: usize,
    /// The edited area M.
    area: Click,
    #[serde(default)]
    placement: Placement,
    #[serde(default)]
    name: Option<String>,
}

fn apply(state: &State, body: &Value) -> ApiResult {
    let req: ApplyRequest = parse(body)?;
    let (_, m_sel) = state.click(&req.area)?;
    if m_sel.is_empty() {
        return Err(err(422, "the edited area's click selects no particle"));
    }
    let scene = state.scene(req.area.scene)?;
    let mut session = lock(&state.session);
    let feature = session.features.get(req.feature).cloned().ok_or_else(|| {
        err(
            404,
            format!(
                "there is no saved feature {} ({} saved in this session)",
                req.feature,
                session.features.len()
            ),
        )
    })?;
    let out = output_path(state, req.name.as_deref(), "fused", "")?;
    let mut placement = req.placement;
    placement.position = Some(placement.position.unwrap_or([req.area.x, req.area.y]));
    let op = EditOp::Fuse(FuseOp {
        scene: scene.path.clone(),
        feature: feature.out.to_string_lossy().into_owned(),
        out: out.clone(),
        area: req.area.pick(),
        params: FuseParams {
            placement,
            ..FuseParams::default()
        },
    });
    run_logged(&mut session, op)?;
    // The edited scene can be viewed (and edited further) at once.
    let entry = SceneEntry::open(&out).map_err(|e| err(500, format!("{e:#}")))?;
    let frames = entry.frames();
    let index = {
        let mut scenes = state.scenes.write().unwrap_or_else(|e| e.into_inner());
        scenes.push(Arc::new(entry));
        scenes.len() - 1
    };
    Ok(Reply::Created(json!({
        "out": out.display().to_string(),
        "scene": index,
        "frames": frames,
        "area_count": m_sel.len(),
        "feature": { "out": feature.out.display().to_string(), "particles": feature.particles, "frames": feature.frames, "click": { "scene": feature.click.scene, "frame": feature.click.frame, "x": feature.click.x, "y": feature.click.y, "radius": feature.click.radius } },
        "ops": session.ops.len(),
    })))
}

/// The session's batch file.
fn batch_toml(ops: &[EditOp]) -> Result<String, ApiError> {
    let text = toml::to_string(&BatchFile { ops: ops.to_vec() })
        .map_err(|e| err(500, format!("cannot write the batch file: {e}")))?;
    Ok(format!(
        "# Written by `fluidrec edit serve`: the session's edits, in order.\n\
         # `fluidrec edit batch FILE` repeats them (move or remove the output folders first).\n\n{text}"
    ))
}

fn session_info(state: &State) -> ApiResult {
    let session = lock(&state.session);
    let features: Vec<Value> = session
        .features
        .iter()
        .map(|f| json!({ "out": f.out.display().to_string(), "particles": f.particles, "frames": f.frames }))
        .collect();
    Ok(Reply::Json(json!({
        "ops": session.ops.len(),
        "features": features,
        "toml": if session.ops.is_empty() { String::new() } else { batch_toml(&session.ops)? },
    })))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExportRequest {
    #[serde(default)]
    name: Option<String>,
}

fn export(state: &State, body: &Value) -> ApiResult {
    let req: ExportRequest = parse(body)?;
    if let Some(name) = &req.name {
        check_name(name)?;
    }
    let session = lock(&state.session);
    if session.ops.is_empty() {
        return Err(err(
            409,
            "nothing to export: save a feature or apply a fusion first",
        ));
    }
    let path = output_path(state, req.name.as_deref(), "session", ".toml")?;
    let text = batch_toml(&session.ops)?;
    write_new_file(&path, text.as_bytes()).map_err(|e| err(500, format!("{e:#}")))?;
    Ok(Reply::Created(json!({
        "out": path.display().to_string(),
        "toml": text,
        "ops": session.ops.len(),
    })))
}

/// Write a new file atomically: a temporary file beside it, linked into place only if the
/// name is still free.
fn write_new_file(path: &Path, bytes: &[u8]) -> Result<()> {
    let parent = path.parent().context("the output has no folder")?;
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create {}", parent.display()))?;
    let name = path
        .file_name()
        .context("the output has no file name")?
        .to_string_lossy()
        .into_owned();
    let temp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    std::fs::write(&temp, bytes).with_context(|| format!("cannot write {}", temp.display()))?;
    let linked = std::fs::hard_link(&temp, path);
    let _ = std::fs::remove_file(&temp);
    match linked {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            bail!("{} already exists", path.display())
        }
        Err(e) => Err(e).with_context(|| format!("cannot write {}", path.display())),
    }
}
