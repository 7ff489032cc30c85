//! The editor's API: routing and the handlers behind each endpoint (see the table in the
//! module docs of [`super`]). Requests arrive here complete and checked by [`super::guard`].

use super::guard::{body, check};
use super::{
    ApiError, ApiResult, EDITOR_CSS, EDITOR_JS, INDEX_HTML, Reply, SavedFeature, SceneEntry,
    Session, State, check_name, err, lock, output_path, write_new_file,
};
use crate::edit::{BatchFile, EditOp, ExtractOp, FuseOp, Pick, run_ops};
use editing::{
    ExtractParams, Feature, FuseParams, IdBuffer, Placement, Region, SelectParams, Selection,
    TargetParticles,
};
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

/// Check the request ([`check`]), then dispatch it. `warm` is set to a frame whose id buffer
/// should be rendered once the answer is sent.
pub(super) fn route(
    state: &State,
    request: &mut tiny_http::Request,
    warm: &mut Option<(usize, usize)>,
) -> ApiResult {
    check(state, request)?;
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

/// Parse a body into a request struct (unknown fields refused).
fn parse<T: serde::de::DeserializeOwned>(v: &Value) -> Result<T, ApiError> {
    T::deserialize(v).map_err(|e| err(400, format!("malformed request: {e}")))
}

/// A click on a scene's top view.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Click {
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
    pub(super) fn id_buffer(
        &self,
        s: usize,
        f: usize,
    ) -> Result<(Arc<TargetParticles>, Arc<IdBuffer>), ApiError> {
        let (scene, frame) = self.frame(s, f)?;
        if let Some(b) = lock(&self.buffers).get(&(s, f)) {
            return Ok((frame, b));
        }
        let buffer = IdBuffer::of_surface(&frame, scene.spacing(), &SelectParams::default())
            .map_err(|e| err(422, format!("frame {f} of scene {s}: {e}")))?;
        let buffer = Arc::new(buffer);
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
    feature.anchor = editing::selection_anchor(&frame0, &s_sel)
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
    // The fusion report as `edit fuse` writes it (fused here as a one-frame sequence, so its
    // frame numbers are this frame's), and what the editor draws next to it.
    let mut reply = serde_json::to_value(r)
        .map_err(|e| err(500, format!("cannot encode the fusion report: {e}")))?;
    let extra = json!({
        "scene_frame": req.frame,
        "feature_frame": ff,
        "frame": req.frame,
        "feature_count": s_sel.len(),
        "area_count": m_sel.len(),
        "position": pos,
        "ids": ids,
        "z": zs,
        "zeta": ws,
        "side": side,
        "millis": start.elapsed().as_secs_f64() * 1e3,
    });
    if let (Some(map), Value::Object(more)) = (reply.as_object_mut(), extra) {
        map.extend(more);
    }
    Ok(Reply::Json(reply))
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
