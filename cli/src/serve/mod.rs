//! `fluidrec edit serve`: the interactive editor (paper §6.1, §7.5, Fig. 15) as a small local
//! web server and one embedded page.
//!
//! The page shows the top view of a scene's surface targets, height-coloured, with a frame
//! slider; a click with a radius selects a feature S (read from the same software id buffer
//! as [`editing::select`], so the page's count is the library's); a click on a second scene
//! places the edited area M and shows the fused heights of eqs. 12–15 ([`editing::fuse`],
//! computed here) in the top view and a side view. Saving the feature, applying the fusion and
//! writing the batch file run the very [`EditOp`]s of `fluidrec edit batch` through
//! [`run_ops`](crate::edit::run_ops), and the session's operations are exported as that batch file, so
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
//! another, or that a browser marks cross-site (`Sec-Fetch-Site`) get 403, and two `Host`
//! headers 400; POST bodies must be JSON (415) of at most 1 MiB (413). A request must arrive
//! whole within [`ServeConfig::timeout`] (408), so a stalled client holds only its own
//! connection, never a worker; a request that fails (a damaged frame, even a bug that panics)
//! gets its error answer and the server goes on. Nothing is written except by the feature,
//! apply and export endpoints, each into a new folder or file committed atomically.
//!
//! # Modules
//! - `guard`: the TCP front with its timeouts, the Host/Origin checks, the body limits and the
//!   answer (with `catch_unwind`).
//! - `api`: routing and the endpoint handlers.

mod api;
mod guard;

pub use guard::{MAX_CONNECTIONS, MAX_HEAD};

use api::Click;

use crate::edit::EditOp;
use crate::manifest::{RunManifest, frame_path};
use anyhow::{Context, Result, bail, ensure};
use editing::{EditError, IdBuffer, TargetParticles};
use serde_json::Value;
use std::collections::VecDeque;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, RwLock};
use std::thread::JoinHandle;
use std::time::Duration;

/// The embedded page.
const INDEX_HTML: &str = include_str!("../../assets/editor/index.html");
const EDITOR_JS: &str = include_str!("../../assets/editor/editor.js");
const EDITOR_CSS: &str = include_str!("../../assets/editor/editor.css");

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
/// How long a client may take to send one request (head and body), and the longest a write of
/// an answer may block: [`ServeConfig::timeout`]'s default.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(10);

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
    /// How long a client may take to send one request, and each write of an answer may
    /// block. Default [`DEFAULT_TIMEOUT`].
    pub timeout: Duration,
}

impl ServeConfig {
    /// Serve `scenes` on 127.0.0.1:[`DEFAULT_PORT`], writing into `out`.
    pub fn new(scenes: Vec<PathBuf>, out: PathBuf) -> Self {
        Self {
            scenes,
            out,
            host: IpAddr::V4(Ipv4Addr::LOCALHOST),
            port: DEFAULT_PORT,
            timeout: DEFAULT_TIMEOUT,
        }
    }
}

/// A running editor server; [`Server::stop`] (or dropping it) shuts it down.
pub struct Server {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    front: guard::Front,
    workers: Vec<JoinHandle<()>>,
    /// The socket folder's entry in [`crate::cleanup`]: a Ctrl-C (which the banner tells
    /// users to press) or a SIGTERM ends the process without dropping `_socket_dir`.
    _socket_registration: crate::cleanup::Registration,
    /// Holds tiny_http's Unix socket (removed with it).
    _socket_dir: tempfile::TempDir,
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
        self.front.stop();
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
    check_out(&out, &scenes)?;
    let listener = TcpListener::bind(SocketAddr::new(config.host, config.port))
        .with_context(|| format!("cannot listen on {}:{}", config.host, config.port))?;
    let addr = listener.local_addr().context("the server has no address")?;
    // tiny_http answers on a private Unix socket; the guard relays complete requests to it.
    let socket_dir = tempfile::Builder::new()
        .prefix("fluidrec-serve-")
        .tempdir()
        .context("cannot create the server's socket folder")?;
    let socket_registration = crate::cleanup::register(socket_dir.path());
    let socket = socket_dir.path().join("http.sock");
    let http = tiny_http::Server::http_unix(&socket)
        .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", socket.display()))?;
    let front = guard::Front::start(listener, socket, config.timeout)
        .context("cannot start the server's listener")?;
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
                            Ok(Some(request)) => guard::answer(&state, request, api::route),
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
        front,
        workers,
        _socket_registration: socket_registration,
        _socket_dir: socket_dir,
    })
}

/// The editor's `--out` must be a folder (or not exist yet) outside every scene: every save
/// would otherwise fail, after the user's work, with the scene's files in its way.
fn check_out(out: &Path, scenes: &[Arc<SceneEntry>]) -> Result<()> {
    if let Ok(meta) = std::fs::metadata(out) {
        ensure!(
            meta.is_dir(),
            "--out {} is a file, not a folder: the editor writes its new folders into --out",
            out.display()
        );
    }
    let resolved = crate::output::canonical(out).unwrap_or_else(|_| out.to_path_buf());
    for scene in scenes {
        ensure!(
            !resolved.starts_with(&scene.path),
            "--out {} {} the scene {}: the editor never writes into a scene; choose a folder \
             outside it",
            out.display(),
            if resolved == scene.path {
                "is"
            } else {
                "is inside"
            },
            scene.path.display()
        );
    }
    Ok(())
}

/// `fluidrec edit serve`: serve until interrupted, after printing the address (even with
/// `--quiet`: without it the editor cannot be used).
pub fn run(config: ServeConfig) -> Result<()> {
    let out = config.out.clone();
    let server = serve(config)?;
    println!(
        "fluidrec editor on {} (writes into {}; Ctrl-C to stop)",
        server.url(),
        out.display()
    );
    server.wait();
    Ok(())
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
        Ok(TargetParticles::read_ply(&file)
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
