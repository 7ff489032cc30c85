//! `fluidrec edit serve`: every endpoint over raw HTTP on small scene folders built here, the
//! security checks (path traversal, foreign Host/Origin, malformed requests: 4xx and nothing
//! written), the selection latency on a 100k-particle frame, and the page end to end in
//! headless Chromium (Node + playwright-core, `cli/tests/e2e/`).

use editing::{Region, SelectParams, TargetParticles};
use fluidrec::edit::parse_batch;
use fluidrec::manifest::{
    DomainInfo, FrameRecord, InputInfo, ParticleInfo, RunManifest, frame_path,
};
use fluidrec::serve::{DEFAULT_TIMEOUT, ServeConfig, Server, serve};
use guiding::{Grid2, multilayer, surface_targets};
use serde_json::{Value, json};
use sph_core::ply::{PlyParticles, read_ply, write_ply};
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const DEPTH: f32 = 0.1;
const D: f32 = 0.01;

/// A scene folder as `fluidrec targets` writes it: run.json and targets/NNNN.ply on
/// `ni × nj` sites of spacing `D`, heights `h(frame, x, y)`, velocities (0.1, 0, 0); all
/// layers (`multilayer`) or the surface layer only.
fn write_scene(
    dir: &Path,
    (ni, nj): (usize, usize),
    frames: usize,
    layers: bool,
    h: impl Fn(usize, f32, f32) -> f32,
) {
    let dx = D / 2.0;
    let (cols, rows) = (2 * ni + 1, 2 * nj + 1);
    let (width, height) = (cols as f32 * dx, rows as f32 * dx);
    assert_eq!(guiding::target_sites(width, height, D), (ni, nj));
    std::fs::create_dir_all(dir.join("targets")).unwrap();
    let mut records = vec![];
    for k in 0..frames {
        let heights = Grid2::from_fn(cols, rows, dx, |x, y| h(k, x, y));
        let u = Grid2::constant(cols, rows, dx, 0.1);
        let zero = Grid2::constant(cols, rows, dx, 0.0);
        let surface = surface_targets(&heights, &u, &zero, &zero, D, DEPTH).unwrap();
        assert_eq!(surface.len(), ni * nj);
        let all = if layers {
            multilayer(&surface, 2.0 * D, 0.5 * D, (ni * nj) as u32)
        } else {
            surface
        };
        write_ply(
            &frame_path(dir, "targets", k, "ply"),
            &PlyParticles {
                positions: &all.positions,
                velocities: &all.velocities,
                densities: None,
                ids: &all.ids,
                layers: Some(&all.layers),
            },
        )
        .unwrap();
        records.push(FrameRecord {
            index: k,
            fluid_particles: 0,
            target_particles: all.len(),
            born: 0,
            died: 0,
            steps: 0,
            simulate_seconds: 0.0,
            ..Default::default()
        });
    }
    let manifest = RunManifest {
        version: "test".into(),
        command: "targets".into(),
        input: InputInfo {
            name: "synthetic".into(),
            cols,
            rows,
            frames,
        },
        domain: DomainInfo {
            width,
            height,
            depth: DEPTH,
            dx,
            origin: [0.0; 3],
            extent: [width, height, 2.0 * DEPTH],
            units: "m".into(),
            axes: fluidrec::manifest::FOLDER_AXES.into(),
        },
        light: None,
        particles: ParticleInfo {
            support_radius: None,
            layer_step: None,
            spacing: D,
            sites: [ni, nj],
            delta_h: DEPTH,
            method: "multilayer".into(),
        },
        parameters: serde_json::json!({ "config": {
            "fps": 25.0, "width": width, "depth": DEPTH, "spacing": D, "previews": false
        } }),
        timings: BTreeMap::new(),
        frames: records,
        outputs: BTreeMap::from([("targets".into(), "targets/NNNN.ply".into())]),
        chunk: None,
    };
    manifest.write(dir).unwrap();
}

/// The 100k-particle scene of the latency and browser tests: a wide fountain on waves.
fn fountain_on_waves(k: usize, x: f32, y: f32) -> f32 {
    let amp = 0.05 + 0.005 * k as f32;
    DEPTH
        + 0.004 * (4.0 * x + 0.3 * k as f32).sin() * (3.0 * y).cos()
        + amp * (-((x - 1.6).powi(2) + (y - 1.5).powi(2)) / 0.004).exp()
}

/// A bump ("fountain") at `(cx, cy)` growing with the frame.
fn fountain(cx: f32, cy: f32) -> impl Fn(usize, f32, f32) -> f32 {
    move |k, x, y| {
        let amp = 0.03 + 0.005 * k as f32;
        DEPTH + amp * (-((x - cx).powi(2) + (y - cy).powi(2)) / 0.0008).exp()
    }
}

fn calm(k: usize, x: f32, y: f32) -> f32 {
    DEPTH + 0.002 * (30.0 * x + 0.5 * k as f32).sin() * (20.0 * y).cos()
}

fn surface(dir: &Path, frame: usize) -> TargetParticles {
    let p = read_ply(&frame_path(dir, "targets", frame, "ply")).unwrap();
    TargetParticles {
        positions: p.positions,
        velocities: p.velocities,
        ids: p.ids,
        layers: p.layers.unwrap(),
    }
    .surface_layer()
}

/// Two scenes (a fountain 40 × 30 sites, a calm one 50 × 40, three frames each) and a server
/// writing into `out/`.
struct Fixture {
    root: tempfile::TempDir,
    server: Server,
}

impl Fixture {
    fn new() -> Self {
        let root = tempfile::tempdir().unwrap();
        write_scene(
            &root.path().join("fountain"),
            (40, 30),
            3,
            true,
            fountain(0.12, 0.15),
        );
        write_scene(&root.path().join("calm"), (50, 40), 3, true, calm);
        let server = serve(ServeConfig {
            scenes: vec![root.path().join("fountain"), root.path().join("calm")],
            out: root.path().join("out"),
            port: 0,
            ..ServeConfig::new(vec![], PathBuf::new())
        })
        .unwrap();
        Self { root, server }
    }

    fn addr(&self) -> SocketAddr {
        self.server.addr()
    }

    fn out(&self) -> PathBuf {
        self.root.path().join("out")
    }

    fn scene(&self, name: &str) -> PathBuf {
        std::fs::canonicalize(self.root.path().join(name)).unwrap()
    }

    /// Everything under the temporary root, to check that nothing was written.
    fn listing(&self) -> Vec<PathBuf> {
        fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
            for e in std::fs::read_dir(dir).unwrap() {
                let p = e.unwrap().path();
                out.push(p.clone());
                if p.is_dir() {
                    walk(&p, out);
                }
            }
        }
        let mut out = vec![];
        walk(self.root.path(), &mut out);
        out.sort();
        out
    }
}

// ---- a raw HTTP client (so that malformed requests can be sent as they are) --------------

#[derive(Debug)]
struct Resp {
    status: u16,
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

impl Resp {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| {
            panic!(
                "not JSON ({e}): {} {}",
                self.status,
                String::from_utf8_lossy(&self.body)
            )
        })
    }

    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    /// A 4xx with a JSON `{error}` message.
    fn assert_client_error(&self, status: u16, what: &str) {
        assert_eq!(self.status, status, "{what}: {}", self.text());
        let j = self.json();
        assert!(
            j["error"].as_str().is_some_and(|e| !e.is_empty()),
            "{what}: {j}"
        );
    }
}

fn raw(addr: SocketAddr, request: &[u8]) -> Resp {
    raw_maybe(addr, request).expect("the server closed the connection without an answer")
}

/// `None` when the server closes the connection without answering.
fn raw_maybe(addr: SocketAddr, request: &[u8]) -> Option<Resp> {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    s.write_all(request).unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).unwrap();
    if buf.is_empty() {
        return None;
    }
    let split = buf
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or_else(|| panic!("no header end in {:?}", String::from_utf8_lossy(&buf)));
    let head = String::from_utf8_lossy(&buf[..split]).into_owned();
    let mut lines = head.split("\r\n");
    let status = lines
        .next()
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect();
    let mut body = buf[split + 4..].to_vec();
    if headers
        .iter()
        .any(|(k, v)| k.eq_ignore_ascii_case("transfer-encoding") && v.contains("chunked"))
    {
        let mut out = vec![];
        let mut rest = &body[..];
        loop {
            let nl = rest.windows(2).position(|w| w == b"\r\n").unwrap();
            let n = usize::from_str_radix(std::str::from_utf8(&rest[..nl]).unwrap().trim(), 16)
                .unwrap();
            if n == 0 {
                break;
            }
            out.extend_from_slice(&rest[nl + 2..nl + 2 + n]);
            rest = &rest[nl + 2 + n + 2..];
        }
        body = out;
    }
    Some(Resp {
        status,
        headers,
        body,
    })
}

fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    extra: &[(&str, &str)],
    body: &[u8],
) -> Resp {
    let mut r = format!("{method} {path} HTTP/1.1\r\nConnection: close\r\n");
    if !extra.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        r += &format!("Host: {addr}\r\n");
    }
    for (k, v) in extra {
        r += &format!("{k}: {v}\r\n");
    }
    if !body.is_empty() || method == "POST" {
        r += &format!("Content-Length: {}\r\n", body.len());
    }
    r += "\r\n";
    let mut bytes = r.into_bytes();
    bytes.extend_from_slice(body);
    raw(addr, &bytes)
}

fn get(addr: SocketAddr, path: &str) -> Resp {
    request(addr, "GET", path, &[], b"")
}

fn post(addr: SocketAddr, path: &str, body: &Value) -> Resp {
    request(
        addr,
        "POST",
        path,
        &[("Content-Type", "application/json")],
        body.to_string().as_bytes(),
    )
}

fn decode_frame(body: &[u8]) -> (Vec<[f32; 3]>, Vec<u32>) {
    assert_eq!(&body[..4], b"FRF1");
    let n = u32::from_le_bytes(body[4..8].try_into().unwrap()) as usize;
    assert_eq!(body.len(), 8 + 16 * n);
    let word = |k: usize| <[u8; 4]>::try_from(&body[8 + 4 * k..12 + 4 * k]).unwrap();
    let pos = (0..n)
        .map(|k| {
            [
                f32::from_le_bytes(word(k)),
                f32::from_le_bytes(word(n + k)),
                f32::from_le_bytes(word(2 * n + k)),
            ]
        })
        .collect();
    let ids = (0..n)
        .map(|k| u32::from_le_bytes(word(3 * n + k)))
        .collect();
    (pos, ids)
}

/// What the library selects for a click (empty where `select` reports an empty or outside
/// click).
fn library_select(frame: &TargetParticles, x: f32, y: f32, radius: f32) -> Vec<u32> {
    match editing::select(
        frame,
        D,
        &Region::Click { x, y, radius },
        &SelectParams::default(),
    ) {
        Ok(s) => s.ids().to_vec(),
        Err(editing::EditError::EmptySelection(_) | editing::EditError::OutsideScene { .. }) => {
            vec![]
        }
        Err(e) => panic!("{e}"),
    }
}

fn ids_of(v: &Value) -> Vec<u32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u32)
        .collect()
}

/// All files under `dir`, relative.
fn files(dir: &Path) -> Vec<PathBuf> {
    fn walk(base: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.push(p.strip_prefix(base).unwrap().to_path_buf());
            }
        }
    }
    let mut out = vec![];
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// Compare two output folders: the same files, byte for byte, except the wall-clock
/// `timings` of run.json.
fn assert_same_outputs(served: &Path, batch: &Path) {
    let (a, b) = (files(served), files(batch));
    assert_eq!(a, b, "{} vs {}", served.display(), batch.display());
    assert!(!a.is_empty());
    for f in &a {
        let (x, y) = (
            std::fs::read(served.join(f)).unwrap(),
            std::fs::read(batch.join(f)).unwrap(),
        );
        if f.file_name().unwrap() == "run.json" {
            let mut x: Value = serde_json::from_slice(&x).unwrap();
            let mut y: Value = serde_json::from_slice(&y).unwrap();
            x.as_object_mut().unwrap().remove("timings");
            y.as_object_mut().unwrap().remove("timings");
            assert_eq!(x, y, "{}", f.display());
        } else {
            assert!(x == y, "{} differs from the batch's", f.display());
        }
    }
}

/// Move the served outputs aside, run `fluidrec edit batch` on the exported file (which
/// names the same output folders) and compare what both wrote.
fn repeat_with_batch(out: &Path, toml_name: &str, folders: &[&str]) {
    let served = out.with_file_name("served");
    std::fs::rename(out, &served).unwrap();
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_fluidrec"))
        .args(["--quiet", "edit", "batch"])
        .arg(served.join(toml_name))
        .status()
        .unwrap();
    assert!(status.success());
    for f in folders {
        assert_same_outputs(&served.join(f), &out.join(f));
    }
}

// ---- endpoints ---------------------------------------------------------------------------

#[test]
fn serves_the_page_and_the_scene_list() {
    let fx = Fixture::new();
    let a = fx.addr();
    assert!(a.ip().is_loopback());
    let page = get(a, "/");
    assert_eq!(page.status, 200);
    assert!(
        page.header("Content-Type")
            .unwrap()
            .starts_with("text/html")
    );
    let csp = page.header("Content-Security-Policy").unwrap();
    assert!(csp.contains("default-src 'none'") && csp.contains("frame-ancestors 'none'"));
    assert!(page.text().contains("/editor.js"));
    assert_eq!(page.header("X-Content-Type-Options"), Some("nosniff"));
    for (path, ty) in [
        ("/editor.js", "text/javascript"),
        ("/editor.css", "text/css"),
    ] {
        let r = get(a, path);
        assert_eq!(r.status, 200, "{path}");
        assert!(r.header("Content-Type").unwrap().starts_with(ty));
        assert!(r.body.len() > 500);
    }
    assert_eq!(get(a, "/index.html").body, page.body);

    let list = get(a, "/api/scenes").json();
    let scenes = list["scenes"].as_array().unwrap();
    assert_eq!(scenes.len(), 2);
    assert_eq!(scenes[0]["name"], "fountain");
    assert_eq!(scenes[0]["frames"], 3);
    assert_eq!(scenes[0]["sites"], json!([40, 30]));
    assert_eq!(scenes[1]["sites"], json!([50, 40]));
    assert!((scenes[0]["spacing"].as_f64().unwrap() - D as f64).abs() < 1e-9);
    let b: Vec<f64> = scenes[0]["bounds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (b[0] - 0.005).abs() < 1e-6 && (b[2] - 0.395).abs() < 1e-6,
        "{b:?}"
    );
    assert_eq!(list["out"], fx.out().display().to_string());
    let session = get(a, "/api/session").json();
    assert_eq!(session["ops"], 0);
    assert_eq!(session["toml"], "");
    // Serving wrote nothing.
    assert!(!fx.out().exists());
}

#[test]
fn frames_are_the_surface_layer() {
    let fx = Fixture::new();
    for (s, name) in [(0, "fountain"), (1, "calm")] {
        for f in [0, 2] {
            let r = get(fx.addr(), &format!("/api/scenes/{s}/frames/{f}"));
            assert_eq!(r.status, 200);
            assert_eq!(r.header("Content-Type"), Some("application/octet-stream"));
            let (pos, ids) = decode_frame(&r.body);
            let want = surface(&fx.scene(name), f);
            assert_eq!(ids, want.ids);
            for (p, q) in pos.iter().zip(&want.positions) {
                assert_eq!(p, &[q.x, q.y, q.z]);
            }
        }
    }
}

#[test]
fn select_equals_the_library_selection() {
    let fx = Fixture::new();
    let frame = surface(&fx.scene("fountain"), 1);
    let mut clicks = 0;
    for (x, y) in [
        (0.12, 0.15),
        (0.0, 0.0),
        (0.2031, 0.0977),
        (0.395, 0.295),
        (0.5, 0.1),
    ] {
        for radius in [0.0, 0.004, 0.02, 0.0537, 0.3] {
            let r = post(
                fx.addr(),
                "/api/select",
                &json!({ "scene": 0, "frame": 1, "x": x, "y": y, "radius": radius }),
            );
            assert_eq!(r.status, 200, "{}", r.text());
            let j = r.json();
            let ids = ids_of(&j["ids"]);
            assert_eq!(j["count"].as_u64().unwrap() as usize, ids.len());
            assert_eq!(
                ids,
                library_select(&frame, x, y, radius),
                "({x}, {y}) r {radius}"
            );
            assert!(j["millis"].as_f64().unwrap() >= 0.0);
            clicks += usize::from(!ids.is_empty());
        }
    }
    assert!(clicks >= 15, "{clicks}");
}

#[test]
fn preview_equals_the_applied_fusion_and_the_batch_file_repeats_the_session() {
    let fx = Fixture::new();
    let a = fx.addr();
    let feature = json!({ "scene": 0, "frame": 1, "x": 0.12, "y": 0.15, "radius": 0.06 });
    let area = json!({ "scene": 1, "frame": 0, "x": 0.3, "y": 0.2, "radius": 0.09 });
    let placement = json!({ "rotation_deg": 30.0, "scale": 1.0, "height_scale": 1.5 });
    let mut previews = vec![];
    for f in 0..3 {
        let r = post(
            a,
            "/api/preview",
            &json!({ "feature": feature, "area": area, "frame": f, "placement": placement }),
        );
        assert_eq!(r.status, 200, "{}", r.text());
        let p = r.json();
        assert_eq!(p["feature_frame"], f);
        assert!(p["fused"].as_u64().unwrap() > 100, "{p}");
        assert!(p["max_zeta"].as_f64().unwrap() > 0.99);
        let side = &p["side"];
        let n = side["x"].as_array().unwrap().len();
        assert_eq!(n, 50, "a row of the calm scene");
        assert_eq!(side["after"].as_array().unwrap().len(), n);
        assert!(
            (side["y"].as_f64().unwrap() - 0.205).abs() < 1e-4,
            "{}",
            side["y"]
        );
        previews.push(p);
    }
    // Nothing written by previews.
    assert!(!fx.out().exists());

    let mut body = feature.clone();
    body["name"] = json!("fountain-s");
    let saved = post(a, "/api/feature", &body);
    assert_eq!(saved.status, 201, "{}", saved.text());
    let saved = saved.json();
    assert_eq!(saved["feature"], 0);
    assert_eq!(saved["frames"], 3);
    assert!(fx.out().join("fountain-s/feature.json").exists());
    // The same name again is a conflict.
    let again = post(a, "/api/feature", &body);
    again.assert_client_error(409, "name taken");

    let r = post(
        a,
        "/api/apply",
        &json!({ "feature": 0, "area": area, "placement": placement }),
    );
    assert_eq!(r.status, 201, "{}", r.text());
    let applied = r.json();
    assert_eq!(applied["scene"], 2, "the fused scene is served too");
    let fused = fx.out().join("fused-1");
    assert_eq!(applied["out"], fused.display().to_string());
    // The written surface layer is the preview, frame by frame.
    for (f, p) in previews.iter().enumerate() {
        let written = surface(&fused, f);
        let ids = ids_of(&p["ids"]);
        let z: Vec<f32> = p["z"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        for (id, z) in ids.iter().zip(&z) {
            let k = written.ids.iter().position(|w| w == id).unwrap();
            assert_eq!(written.positions[k].z, *z, "frame {f} id {id}");
        }
    }
    // The fused scene's frames come back through the frame endpoint.
    let (_, ids) = decode_frame(&get(a, "/api/scenes/2/frames/1").body);
    assert_eq!(ids.len(), 2000);

    let e = post(a, "/api/export", &json!({}));
    assert_eq!(e.status, 201, "{}", e.text());
    let e = e.json();
    assert_eq!(e["ops"], 2);
    let toml_path = fx.out().join("session-1.toml");
    assert_eq!(e["out"], toml_path.display().to_string());
    let text = std::fs::read_to_string(&toml_path).unwrap();
    assert_eq!(text, e["toml"].as_str().unwrap());
    let batch = parse_batch(&text).unwrap();
    assert_eq!(batch.ops.len(), 2);
    assert!(text.contains("kind = \"extract\"") && text.contains("kind = \"fuse\""));
    let session = get(a, "/api/session").json();
    assert_eq!(session["toml"], text);
    assert_eq!(session["features"].as_array().unwrap().len(), 1);
    // Exporting under a taken name is refused.
    post(a, "/api/export", &json!({ "name": "session-1" })).assert_client_error(409, "taken");

    repeat_with_batch(&fx.out(), "session-1.toml", &["fountain-s", "fused-1"]);
}

// ---- security ----------------------------------------------------------------------------

#[test]
fn path_traversal_is_refused() {
    let fx = Fixture::new();
    let a = fx.addr();
    let before = fx.listing();
    let run_json = std::fs::read_to_string(fx.scene("fountain").join("run.json")).unwrap();
    let targets = [
        "/../run.json",
        "/../../../../etc/passwd",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/%2E%2E%2Frun.json",
        "/..%2f..%2fetc%2fpasswd",
        "/api/scenes/0/../../run.json",
        "/api/scenes/0/frames/..%2f..%2frun.json",
        "/api/scenes/%2e%2e/frames/0",
        "/api/scenes/../frames/0",
        "/api/scenes/0/frames/../../targets/0000.ply",
        "/api/scenes/0/frames/0/../../../run.json",
        "/api/scenes/0/frames/%30",
        "/api/scenes/0/frames/-1",
        "/api/scenes/0/frames/+1",
        "/api/scenes/0/frames/1e0",
        "/api/scenes/0/frames/0x1",
        "/api/scenes/0/frames/99999999999",
        "/api/scenes/0/targets/0000.ply",
        "/api/scenes/0/run.json",
        "//etc/passwd",
        "/etc/passwd",
        "/run.json",
        "/targets/0000.ply",
        "/editor.js/../run.json",
        "/editor.js%00.ply",
        "/C:/Windows/win.ini",
        "/\\..\\..\\run.json",
    ];
    for t in targets {
        let r = get(a, t);
        assert!(
            (400..500).contains(&r.status),
            "{t}: {} {}",
            r.status,
            r.text()
        );
        let body = r.text();
        assert!(
            !body.contains("root:") && !body.contains("\"domain\""),
            "{t}: {body}"
        );
        assert!(
            !run_json.is_empty() && !body.contains(&run_json[..40]),
            "{t}"
        );
        assert!(r.json()["error"].is_string(), "{t}");
    }
    // Absolute-form and asterisk request targets.
    for t in [
        format!("http://{a}/api/scenes/0/frames/0"),
        "file:///etc/passwd".to_string(),
        "*".to_string(),
    ] {
        let r = raw(
            a,
            format!("GET {t} HTTP/1.1\r\nHost: {a}\r\nConnection: close\r\n\r\n").as_bytes(),
        );
        assert!((400..500).contains(&r.status), "{t}: {}", r.status);
    }
    // Output names are names, never paths.
    let click = json!({ "scene": 0, "frame": 0, "x": 0.12, "y": 0.15, "radius": 0.05 });
    for name in [
        "../evil",
        "..",
        ".",
        ".hidden",
        "a/b",
        "a\\b",
        "/tmp/evil",
        "%2e%2e",
        "evil.toml",
        "a b",
        "",
        "-leading-dash",
        &"x".repeat(65),
        "ünïcode",
        "nul\u{0}byte",
    ] {
        let mut body = click.clone();
        body["name"] = json!(name);
        post(a, "/api/feature", &body).assert_client_error(400, name);
        post(a, "/api/export", &json!({ "name": name })).assert_client_error(400, name);
    }
    assert_eq!(fx.listing(), before, "nothing was written");
}

#[test]
fn foreign_host_and_origin_are_refused() {
    let fx = Fixture::new();
    let a = fx.addr();
    let before = fx.listing();
    let body = json!({ "scene": 0, "frame": 0, "x": 0.12, "y": 0.15, "radius": 0.05 }).to_string();
    let other_port = format!("127.0.0.1:{}", a.port() + 1);
    let evil_origin = format!("http://evil.example:{}", a.port());
    let other_origin = format!("http://{other_port}");
    let https_origin = format!("https://{a}");
    let cases: Vec<Vec<(&str, &str)>> = vec![
        vec![("Host", "evil.example")],
        vec![("Host", &evil_origin[7..])],
        vec![("Host", &other_port)],
        vec![("Host", "127.0.0.1")],
        vec![("Host", "localhost")],
        vec![("Host", "0.0.0.0")],
        vec![("Origin", "http://evil.example")],
        vec![("Origin", "null")],
        vec![("Origin", &evil_origin)],
        vec![("Origin", &other_origin)],
        vec![("Origin", &https_origin)],
        vec![("Sec-Fetch-Site", "cross-site")],
        vec![("Sec-Fetch-Site", "same-site")],
    ];
    for extra in &cases {
        for (method, path) in [
            ("GET", "/"),
            ("GET", "/api/scenes"),
            ("GET", "/api/scenes/0/frames/0"),
            ("POST", "/api/select"),
            ("POST", "/api/feature"),
            ("POST", "/api/export"),
        ] {
            let mut headers = extra.clone();
            headers.push(("Content-Type", "application/json"));
            let r = request(a, method, path, &headers, body.as_bytes());
            r.assert_client_error(403, &format!("{method} {path} with {extra:?}"));
        }
    }
    // No Host at all (HTTP/1.0 allows leaving it out).
    let r = raw(a, b"GET /api/scenes HTTP/1.0\r\n\r\n");
    r.assert_client_error(403, "no Host");
    assert_eq!(fx.listing(), before, "nothing was written");
    // The own origin, `localhost` and a same-origin fetch are fine.
    let own = format!("http://{a}");
    let localhost = format!("localhost:{}", a.port());
    let local_origin = format!("http://{localhost}");
    for extra in [
        vec![("Origin", own.as_str())],
        vec![
            ("Host", localhost.as_str()),
            ("Origin", local_origin.as_str()),
        ],
        vec![("Sec-Fetch-Site", "same-origin"), ("Origin", own.as_str())],
    ] {
        let r = request(a, "GET", "/api/scenes", &extra, b"");
        assert_eq!(r.status, 200, "{extra:?}: {}", r.text());
    }
}

#[test]
fn malformed_requests_get_clear_4xx_and_write_nothing() {
    let fx = Fixture::new();
    let a = fx.addr();
    let before = fx.listing();
    let json_ct = [("Content-Type", "application/json")];
    let send =
        |method: &str, path: &str, body: &str| request(a, method, path, &json_ct, body.as_bytes());
    let click = r#"{"scene": 0, "frame": 0, "x": 0.12, "y": 0.15, "radius": 0.05}"#;
    let cases: Vec<(&str, &str, String, u16)> = vec![
        ("POST", "/api/select", "{".into(), 400),
        ("POST", "/api/select", "".into(), 400),
        ("POST", "/api/select", "[]".into(), 400),
        ("POST", "/api/select", "null".into(), 400),
        (
            "POST",
            "/api/select",
            r#"{"scene": 0, "frame": 0, "x": 0.1}"#.into(),
            400,
        ),
        (
            "POST",
            "/api/select",
            click.replace("\"radius\"", "\"radios\""),
            400,
        ),
        (
            "POST",
            "/api/select",
            click.replace("0.05}", "0.05, \"extra\": 1}"),
            400,
        ),
        (
            "POST",
            "/api/select",
            click.replace("0.12", "\"0.12\""),
            400,
        ),
        ("POST", "/api/select", click.replace("0.05", "-0.05"), 400),
        ("POST", "/api/select", click.replace("0.05", "1e999"), 400),
        (
            "POST",
            "/api/select",
            click.replace("\"scene\": 0", "\"scene\": -1"),
            400,
        ),
        (
            "POST",
            "/api/select",
            click.replace("\"scene\": 0", "\"scene\": 7"),
            404,
        ),
        (
            "POST",
            "/api/select",
            click.replace("\"frame\": 0", "\"frame\": 3"),
            404,
        ),
        (
            "POST",
            "/api/select",
            click.replace("\"frame\": 0", "\"frame\": 1.5"),
            400,
        ),
        ("POST", "/api/preview", click.into(), 400),
        (
            "POST",
            "/api/preview",
            format!(r#"{{"feature": {click}, "area": {click}, "frame": 9}}"#),
            404,
        ),
        (
            "POST",
            "/api/preview",
            format!(
                r#"{{"feature": {click}, "area": {}, "frame": 0}}"#,
                click.replace("0.12", "5.0")
            ),
            422,
        ),
        (
            "POST",
            "/api/preview",
            format!(
                r#"{{"feature": {click}, "area": {click}, "frame": 0, "placement": {{"scale": 0}}}}"#
            ),
            422,
        ),
        ("POST", "/api/feature", click.replace("0.12", "5.0"), 422),
        (
            "POST",
            "/api/feature",
            click.replace("0.05}", "0.05, \"name\": 3}"),
            400,
        ),
        (
            "POST",
            "/api/apply",
            format!(r#"{{"feature": 0, "area": {click}}}"#),
            404,
        ),
        ("POST", "/api/apply", r#"{"feature": 0}"#.into(), 400),
        ("POST", "/api/export", "{}".into(), 409),
        ("POST", "/api/export", r#"{"nmae": "x"}"#.into(), 400),
        ("PUT", "/api/select", click.into(), 405),
        ("DELETE", "/api/scenes", String::new(), 405),
        ("GET", "/api/select", String::new(), 405),
        ("POST", "/api/scenes", "{}".into(), 405),
        ("GET", "/api/nothing", String::new(), 404),
        ("GET", "/api/scenes/0", String::new(), 404),
        ("GET", "/api/scenes/0/frames", String::new(), 404),
        ("GET", "/api/scenes/5/frames/0", String::new(), 404),
        ("GET", "/api/scenes/0/frames/3", String::new(), 404),
    ];
    for (method, path, body, status) in &cases {
        send(method, path, body).assert_client_error(*status, &format!("{method} {path} {body}"));
    }
    // Not JSON.
    for ct in [
        "text/plain",
        "application/x-www-form-urlencoded",
        "multipart/form-data",
    ] {
        request(
            a,
            "POST",
            "/api/feature",
            &[("Content-Type", ct)],
            click.as_bytes(),
        )
        .assert_client_error(415, ct);
    }
    request(a, "POST", "/api/feature", &[], click.as_bytes()).assert_client_error(415, "no type");
    // Too large.
    let big = format!(r#"{{"name": "{}"}}"#, "a".repeat(fluidrec::serve::MAX_BODY));
    send("POST", "/api/export", &big).assert_client_error(413, "too large");
    // A click beside the scene selects nothing (not an error: the page shows 0).
    let r = send("POST", "/api/select", &click.replace("0.12", "5.0"));
    assert_eq!(r.status, 200);
    assert_eq!(r.json()["count"], 0);
    // Garbage on the wire: a 400 or a closed connection.
    for garbage in [
        &b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03garbage\r\n\r\n"[..],
        b"GET\r\n\r\n",
        b"GET / HTTP/1.1\r\nno colon here\r\n\r\n",
    ] {
        if let Some(r) = raw_maybe(a, garbage) {
            assert!((400..500).contains(&r.status), "{}", r.status);
        }
    }
    assert_eq!(fx.listing(), before, "nothing was written");
    // The server still answers.
    assert_eq!(get(a, "/api/scenes").status, 200);
}

/// A server on one small scene (`frames` frames of 10 × 10 surface sites) with a short
/// request timeout.
fn small_server(root: &Path, frames: usize, timeout: Duration) -> Server {
    write_scene(&root.join("s"), (10, 10), frames, false, calm);
    serve(ServeConfig {
        scenes: vec![root.join("s")],
        out: root.join("out"),
        port: 0,
        timeout,
        ..ServeConfig::new(vec![], PathBuf::new())
    })
    .unwrap()
}

/// The status of the answer on `s`, `None` when the server closed without one.
fn status_of(mut s: TcpStream) -> Option<u16> {
    let mut buf = Vec::new();
    let _ = s.read_to_end(&mut buf);
    let line = String::from_utf8_lossy(&buf).lines().next()?.to_owned();
    line.split(' ').nth(1)?.parse().ok()
}

#[test]
fn stalled_uploads_do_not_block_the_workers() {
    let root = tempfile::tempdir().unwrap();
    let timeout = Duration::from_secs(2);
    let server = small_server(root.path(), 1, timeout);
    let a = server.addr();
    // More stalled uploads than worker threads: headers announcing 500 kB, one byte of body,
    // then nothing.
    let start = Instant::now();
    let stalled: Vec<TcpStream> = (0..6)
        .map(|_| {
            let mut s = TcpStream::connect(a).unwrap();
            let head = format!(
                "POST /api/select HTTP/1.1\r\nHost: {a}\r\nContent-Type: application/json\r\n\
                 Content-Length: 500000\r\n\r\n{{"
            );
            s.write_all(head.as_bytes()).unwrap();
            s.set_read_timeout(Some(4 * timeout)).unwrap();
            s
        })
        .collect();
    // And one that trickles a byte every 100 ms: a deadline per request, not per read.
    let trickle = std::thread::spawn(move || {
        let mut s = TcpStream::connect(a).unwrap();
        let head = format!("POST /api/select HTTP/1.1\r\nHost: {a}\r\nContent-Length: 900\r\n\r\n");
        s.write_all(head.as_bytes()).unwrap();
        let t0 = Instant::now();
        while t0.elapsed() < 3 * timeout && s.write_all(b" ").is_ok() {
            std::thread::sleep(Duration::from_millis(100));
        }
        s.set_read_timeout(Some(timeout)).unwrap();
        (status_of(s), t0.elapsed())
    });
    std::thread::sleep(Duration::from_millis(300));
    // While they are open, the API answers at once.
    for _ in 0..4 {
        let t = Instant::now();
        let r = get(a, "/api/scenes");
        assert_eq!(r.status, 200, "{}", r.text());
        assert!(
            t.elapsed() < Duration::from_millis(500),
            "GET /api/scenes took {:?} with stalled uploads open",
            t.elapsed()
        );
    }
    let r = post(
        a,
        "/api/select",
        &json!({ "scene": 0, "frame": 0, "x": 0.05, "y": 0.05, "radius": 0.02 }),
    );
    assert_eq!(r.status, 200, "{}", r.text());
    assert!(start.elapsed() < timeout, "the checks ran into the timeout");
    // At their deadline the stalled uploads get 408 and are closed.
    for s in stalled {
        assert_eq!(status_of(s), Some(408));
    }
    let waited = start.elapsed();
    assert!(
        waited >= timeout && waited < timeout + Duration::from_secs(2),
        "408 after {waited:?}"
    );
    // (Its 408 may be lost: bytes it sent after the answer make the close a reset.)
    let (status, took) = trickle.join().unwrap();
    assert!(matches!(status, Some(408) | None), "{status:?}");
    assert!(
        took < timeout + Duration::from_secs(1),
        "the trickle was cut after {took:?}"
    );
    assert!(!root.path().join("out").exists());
    server.stop();
}

#[test]
fn a_damaged_frame_answers_an_error_and_the_server_goes_on() {
    let root = tempfile::tempdir().unwrap();
    let server = small_server(root.path(), 3, DEFAULT_TIMEOUT);
    let a = server.addr();
    let scene = root.path().join("s");
    // Frame 1 declares 2^59 vertices (its size overflows), frame 2 is cut short.
    let f1 = frame_path(&scene, "targets", 1, "ply");
    let text = std::fs::read(&f1).unwrap();
    let at = text
        .windows(15)
        .position(|w| w == b"element vertex ")
        .unwrap()
        + 15;
    let end = at + text[at..].iter().position(|&b| b == b'\n').unwrap();
    let mut damaged = text[..at].to_vec();
    damaged.extend_from_slice(b"576460752303423488");
    damaged.extend_from_slice(&text[end..]);
    std::fs::write(&f1, damaged).unwrap();
    let f2 = frame_path(&scene, "targets", 2, "ply");
    let bytes = std::fs::read(&f2).unwrap();
    std::fs::write(&f2, &bytes[..bytes.len() / 2]).unwrap();
    for f in [1, 2] {
        let r = get(a, &format!("/api/scenes/0/frames/{f}"));
        assert_eq!(r.status, 500, "{}", r.text());
        let message = r.json()["error"].as_str().unwrap().to_owned();
        assert!(message.contains(&format!("frame {f}")), "{message}");
        assert!(message.contains("truncated"), "{message}");
        let click = json!({ "scene": 0, "frame": f, "x": 0.05, "y": 0.05, "radius": 0.02 });
        let r = post(a, "/api/select", &click);
        assert_eq!(r.status, 500, "{}", r.text());
    }
    // The server goes on with the good frame.
    assert_eq!(get(a, "/api/scenes").status, 200);
    let r = get(a, "/api/scenes/0/frames/0");
    assert_eq!(r.status, 200);
    assert_eq!(decode_frame(&r.body).1.len(), 100);
    server.stop();
}

#[test]
fn two_host_headers_are_refused() {
    let root = tempfile::tempdir().unwrap();
    let server = small_server(root.path(), 1, DEFAULT_TIMEOUT);
    let a = server.addr();
    let own = a.to_string();
    for hosts in [[own.as_str(), own.as_str()], [own.as_str(), "evil.example"]] {
        let extra = [("Host", hosts[0]), ("Host", hosts[1])];
        request(a, "GET", "/api/scenes", &extra, b"")
            .assert_client_error(400, &format!("{hosts:?}"));
    }
    assert_eq!(get(a, "/api/scenes").status, 200);
    server.stop();
}

#[test]
fn binds_loopback_only() {
    let root = tempfile::tempdir().unwrap();
    write_scene(&root.path().join("s"), (10, 10), 1, false, calm);
    let mut config = ServeConfig::new(vec![root.path().join("s")], root.path().join("out"));
    config.port = 0;
    config.host = "0.0.0.0".parse().unwrap();
    let e = serve(config.clone()).err().unwrap().to_string();
    assert!(e.contains("loopback"), "{e}");
    config.host = "::1".parse().unwrap();
    if let Ok(s) = serve(config.clone()) {
        assert!(s.addr().ip().is_loopback());
        assert!(s.url().starts_with("http://[::1]:"));
        s.stop();
    }
    config.host = "127.0.0.1".parse().unwrap();
    let s = serve(config.clone()).unwrap();
    assert_eq!(s.addr().ip().to_string(), "127.0.0.1");
    s.stop();
    config.scenes = vec![root.path().join("missing")];
    assert!(serve(config).is_err());
}

#[test]
fn the_cli_prints_its_address_and_serves() {
    let root = tempfile::tempdir().unwrap();
    write_scene(&root.path().join("s"), (10, 10), 1, false, calm);
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_fluidrec"))
        .args(["edit", "serve", "--port", "0", "--out"])
        .arg(root.path().join("out"))
        .arg(root.path().join("s"))
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    std::io::BufRead::read_line(&mut out, &mut line).unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://127.0.0.1:"))
        .unwrap_or_else(|| panic!("{line}"));
    let addr: SocketAddr = url["http://".len()..]
        .trim_end_matches('/')
        .parse()
        .unwrap();
    let r = get(addr, "/api/scenes");
    // SIGTERM, as `kill` sends it: the server removes its socket folder on the way out (a
    // SIGKILL would leave it in the temporary folder).
    let killed = std::process::Command::new("kill")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(killed.success());
    assert_eq!(child.wait().unwrap().code(), Some(130));
    assert_eq!(r.status, 200);
    assert_eq!(r.json()["scenes"][0]["sites"], json!([10, 10]));
    assert!(!root.path().join("out").exists());
}

// ---- responsiveness ------------------------------------------------------------------------

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Sites of the 100k-particle frames (317² = 100,489).
const BIG: (usize, usize) = (317, 317);

#[test]
fn selection_is_fast_on_a_100k_particle_frame() {
    let root = tempfile::tempdir().unwrap();
    write_scene(&root.path().join("big"), BIG, 1, false, fountain_on_waves);
    let mut config = ServeConfig::new(vec![root.path().join("big")], root.path().join("out"));
    config.port = 0;
    let server = serve(config).unwrap();
    let a = server.addr();
    let frame = surface(&root.path().join("big"), 0);
    assert_eq!(frame.len(), 100_489);
    let click = |x: f32, y: f32, r: f32| {
        let t = Instant::now();
        let resp = post(
            a,
            "/api/select",
            &json!({ "scene": 0, "frame": 0, "x": x, "y": y, "radius": r }),
        );
        let rt = t.elapsed().as_secs_f64() * 1e3;
        assert_eq!(resp.status, 200);
        let j = resp.json();
        (
            j["millis"].as_f64().unwrap(),
            rt,
            j["count"].as_u64().unwrap(),
        )
    };
    let (first_server, first_rt, _) = click(1.6, 1.5, 0.2);
    let (mut server_ms, mut rt_ms) = (vec![], vec![]);
    for k in 0..30 {
        let (x, y) = (0.3 + 0.09 * k as f32, 2.9 - 0.08 * k as f32);
        let r = 0.05 + 0.01 * (k % 10) as f32;
        let (s, rt, n) = click(x, y, r);
        assert!(n > 0);
        if k < 3 {
            let want = library_select(&frame, x, y, r);
            assert_eq!(n as usize, want.len());
        }
        server_ms.push(s);
        rt_ms.push(rt);
    }
    let (s, rt) = (median(server_ms.clone()), median(rt_ms.clone()));
    let worst = rt_ms.iter().copied().fold(0.0, f64::max);
    println!(
        "selection on a 100,489-particle frame: first click (renders the id buffer) {first_server:.1} ms \
         server / {first_rt:.1} ms round trip; then median {s:.2} ms server / {rt:.2} ms round trip \
         (worst {worst:.1} ms) over 30 clicks"
    );
    assert!(first_rt < 1000.0, "{first_rt}");
    assert!(rt < 100.0, "median round trip {rt} ms");
}

// ---- the page in a browser -----------------------------------------------------------------

fn chromium() -> Option<PathBuf> {
    let path = std::env::var_os("FLUIDREC_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    path.exists().then_some(path)
}

/// Missing browser pieces: SKIPPED loudly, or a failure when FLUIDREC_REQUIRE_BROWSER=1.
fn skip_or_fail(why: &str) {
    if std::env::var("FLUIDREC_REQUIRE_BROWSER").is_ok_and(|v| v == "1") {
        panic!("FLUIDREC_REQUIRE_BROWSER=1 but {why}");
    }
    eprintln!(
        "\n==================================================================\n\
         SKIPPED browser_end_to_end: {why}\n\
         (install: apt-get install -y chromium; npm ci --prefix cli/tests/e2e)\n\
         ==================================================================\n"
    );
}

#[test]
fn browser_end_to_end() {
    let start = Instant::now();
    let e2e = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/e2e");
    let Some(chromium) = chromium() else {
        return skip_or_fail("chromium is not installed (/usr/bin/chromium, or FLUIDREC_CHROMIUM)");
    };
    if std::process::Command::new("node")
        .arg("--version")
        .output()
        .is_err()
    {
        return skip_or_fail("node is not installed");
    }
    if !e2e.join("node_modules/playwright-core").exists() {
        return skip_or_fail("playwright-core is not installed in cli/tests/e2e");
    }

    // Scene S: a 100k-particle frame pair with a fountain; scene M: a calm 60 × 40 one.
    let root = tempfile::tempdir().unwrap();
    let (big, small) = (root.path().join("fountain"), root.path().join("calm"));
    write_scene(&big, BIG, 2, false, fountain_on_waves);
    write_scene(&small, (60, 40), 3, true, calm);
    let out = root.path().join("out");
    let mut config = ServeConfig::new(vec![big.clone(), small.clone()], out.clone());
    config.port = 0;
    let server = serve(config).unwrap();
    let shots = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap()
        .join("e2e");
    std::fs::create_dir_all(&shots).unwrap();
    let screenshot = shots.join("editor.png");
    let _ = std::fs::remove_file(&screenshot);
    let latency: Vec<Value> = (0..6)
        .map(|k| json!({ "x": 1.3 + 0.1 * k as f32, "y": 1.4 + 0.04 * k as f32 }))
        .collect();
    let plan = json!({
        "url": server.url(),
        "chromium": chromium,
        "screenshot": screenshot,
        "feature": { "x": 1.6, "y": 1.5, "radius": 0.13 },
        "area": { "scene": 1, "x": 0.3, "y": 0.2, "radius": 0.17 },
        "latency": latency,
    });
    let plan_path = root.path().join("plan.json");
    std::fs::write(&plan_path, plan.to_string()).unwrap();
    let setup = start.elapsed().as_secs_f64();

    let mut child = std::process::Command::new("node")
        .arg(e2e.join("editor.mjs"))
        .arg(&plan_path)
        .current_dir(&e2e)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            child.kill().unwrap();
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let output = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "the browser script failed ({}):\n{stdout}\n{stderr}",
        output.status
    );
    let res: Value = serde_json::from_str(stdout.lines().last().unwrap())
        .unwrap_or_else(|e| panic!("{e}: {stdout}"));
    let browser = start.elapsed().as_secs_f64() - setup;

    // The page highlighted exactly what the library selects for the click it sent.
    let feature = &res["feature"];
    let c = &feature["click"];
    let f32_of = |v: &Value| f32::deserialize_from(v);
    let (x, y, r) = (f32_of(&c["x"]), f32_of(&c["y"]), f32_of(&c["radius"]));
    let frame = surface(&big, c["frame"].as_u64().unwrap() as usize);
    let want = library_select(&frame, x, y, r);
    assert!(want.len() > 100, "{}", want.len());
    assert_eq!(feature["count"].as_u64().unwrap() as usize, want.len());
    assert_eq!(
        feature["highlighted"].as_u64().unwrap() as usize,
        want.len()
    );
    assert_eq!(res["shownText"], want.len().to_string());
    assert!(
        res["preview"]["fused"].as_u64().unwrap() > 100,
        "{}",
        res["preview"]
    );
    let lat = res["latency"].as_array().unwrap();
    let ms = |k: &str| median(lat.iter().skip(1).map(|l| l[k].as_f64().unwrap()).collect());
    println!(
        "browser, 100,489-particle frame: first click {:.1} ms (server {:.2} ms: the id buffer \
         was rendered when the frame was fetched); then median server {:.2} ms, fetch {:.1} ms, \
         click → highlight painted {:.1} ms; preview {:.1} ms (server {:.1} ms)",
        lat[0]["feedbackMs"].as_f64().unwrap(),
        lat[0]["serverMs"].as_f64().unwrap(),
        ms("serverMs"),
        ms("roundTripMs"),
        ms("feedbackMs"),
        res["preview"]["feedbackMs"].as_f64().unwrap(),
        res["preview"]["serverMs"].as_f64().unwrap(),
    );
    assert!(ms("feedbackMs") < 100.0, "{}", ms("feedbackMs"));
    assert!(screenshot.exists(), "{}", screenshot.display());
    println!("screenshot: {}", screenshot.display());

    // The exported batch file repeats the session.
    let toml_name = Path::new(res["export"]["out"].as_str().unwrap())
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    let fused = Path::new(res["apply"]["out"].as_str().unwrap())
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    let saved = Path::new(res["saved"]["out"].as_str().unwrap())
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    server.stop();
    repeat_with_batch(&out, &toml_name, &[&saved, &fused]);
    println!(
        "browser_end_to_end: setup {setup:.1} s, browser {browser:.1} s, total {:.1} s",
        start.elapsed().as_secs_f64()
    );
}

/// `f32` as serde reads it from a JSON number (as the server does).
trait FromJson {
    fn deserialize_from(v: &Value) -> Self;
}

impl FromJson for f32 {
    fn deserialize_from(v: &Value) -> Self {
        serde::Deserialize::deserialize(v).unwrap()
    }
}
