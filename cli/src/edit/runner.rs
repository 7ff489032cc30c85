//! Running edit operations: scenes and features read once, every output folder staged and
//! committed together.

use super::ops::*;
use crate::manifest::{MANIFEST_FILE, RunManifest, frame_path};
use crate::output::OutputDir;
use anyhow::{Context, Result, bail, ensure};
use editing::{Feature, FrameRange, Selection};
use guiding::TargetParticles;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Instant;

/// Run operations in order. Every output folder is created first (so an existing one fails
/// before any work), filled as its operation runs (later operations read earlier outputs from
/// there), and all are committed at the end; on any error none is. Returns the folders.
pub fn run_ops(ops: &[EditOp], force: bool, quiet: bool) -> Result<Vec<PathBuf>> {
    let mut runner = Runner::new();
    let mut names: HashMap<&str, usize> = HashMap::new();
    for (k, op) in ops.iter().enumerate() {
        let name = match op {
            EditOp::Select(s) => s.name.as_deref(),
            EditOp::Extract(e) => e.name.as_deref(),
            EditOp::Fuse(_) => None,
        };
        if let Some(name) = name
            && let Some(first) = names.insert(name, k)
        {
            bail!(
                "operations {} and {} are both named `{name}`",
                first + 1,
                k + 1
            );
        }
        if let EditOp::Select(s) = op {
            ensure!(
                s.name.is_some() || s.out.is_some(),
                "operation {} (select) needs a `name` or an `out` folder",
                k + 1
            );
        }
        if let Some(out) = op.out() {
            ensure!(
                !runner.redirect.contains_key(out),
                "operation {} writes {} again",
                k + 1,
                out.display()
            );
            let dir = OutputDir::create(out, force, &external_inputs(ops))?;
            runner
                .redirect
                .insert(out.to_path_buf(), (dir.path().to_path_buf(), k));
            runner.staged.push(dir);
        }
    }
    for (k, op) in ops.iter().enumerate() {
        let start = Instant::now();
        let what = format!("operation {} ({})", k + 1, op.kind());
        runner.current = k;
        let summary = match op {
            EditOp::Select(s) => runner.select(s),
            EditOp::Extract(e) => runner.extract(e),
            EditOp::Fuse(f) => runner.fuse(f, start),
        }
        .with_context(|| what.clone())?;
        if !quiet {
            println!("{what}: {summary} ({:.2} s)", start.elapsed().as_secs_f64());
        }
    }
    let mut done = Vec::new();
    for dir in runner.staged {
        done.push(dir.commit()?);
    }
    Ok(done)
}

/// The paths the operations read that no earlier operation of the batch writes (scenes,
/// feature and selection folders): inputs no output folder may overlap.
fn external_inputs(ops: &[EditOp]) -> Vec<&Path> {
    let (mut written, mut names, mut inputs) = (Vec::new(), Vec::new(), Vec::new());
    for op in ops {
        let (scene, refs, name) = match op {
            EditOp::Select(s) => (&s.scene, vec![s.selection.as_deref()], s.name.as_deref()),
            EditOp::Extract(e) => (
                &e.scene,
                vec![e.select.selection.as_deref()],
                e.name.as_deref(),
            ),
            EditOp::Fuse(f) => (
                &f.scene,
                vec![Some(f.feature.as_str()), f.area.selection.as_deref()],
                None,
            ),
        };
        let refs = refs
            .into_iter()
            .flatten()
            .filter(|r| !names.contains(r))
            .map(Path::new);
        for path in std::iter::once(scene.as_path()).chain(refs) {
            if !written.contains(&path) {
                inputs.push(path);
            }
        }
        names.extend(name);
        written.extend(op.out());
    }
    inputs
}

/// A scene's surface layers, in memory.
struct Scene {
    /// The folder as the user named it (for messages and manifests).
    name: String,
    /// Where its files are (a staged folder for outputs of this batch).
    dir: PathBuf,
    manifest: RunManifest,
    surfaces: Vec<TargetParticles>,
}

impl Scene {
    fn spacing(&self) -> f32 {
        self.manifest.particles.spacing
    }

    fn sites(&self) -> [usize; 2] {
        self.manifest.particles.sites
    }
}

struct Runner {
    staged: Vec<OutputDir>,
    /// Output folder → (its staged folder, the operation writing it).
    redirect: HashMap<PathBuf, (PathBuf, usize)>,
    /// The operation running.
    current: usize,
    scenes: HashMap<PathBuf, Rc<Scene>>,
    selections: HashMap<String, (Selection, [usize; 2])>,
    features: HashMap<String, PathBuf>,
}

impl Runner {
    fn new() -> Self {
        Self {
            staged: Vec::new(),
            redirect: HashMap::new(),
            current: 0,
            scenes: HashMap::new(),
            selections: HashMap::new(),
            features: HashMap::new(),
        }
    }

    /// Where the files of `path` are now: the staged folder when an earlier operation of
    /// this batch wrote it, else the path itself (also when this or a later operation is
    /// about to replace it, which `OutputDir::create` refuses when the path is an input).
    fn resolve(&self, path: &Path) -> PathBuf {
        match self.redirect.get(path) {
            Some((staged, writer)) if *writer < self.current => staged.clone(),
            _ => path.to_path_buf(),
        }
    }

    /// The staged folder of an output.
    fn staged(&self, out: &Path) -> PathBuf {
        self.redirect.get(out).expect("created up front").0.clone()
    }

    fn scene(&mut self, path: &Path) -> Result<Rc<Scene>> {
        let dir = self.resolve(path);
        if let Some(s) = self.scenes.get(&dir) {
            return Ok(s.clone());
        }
        let scene = Rc::new(
            load_scene(path, &dir)
                .with_context(|| format!("cannot load the scene {}", path.display()))?,
        );
        self.scenes.insert(dir, scene.clone());
        Ok(scene)
    }

    /// The particles a [`Pick`] selects in a scene.
    fn pick(&self, pick: &Pick, scene: &Scene, what: &str) -> Result<Selection> {
        ensure!(
            pick.selection.is_some() || !pick.regions.is_empty(),
            "{what}: give a region (click, polygon, height) or a selection"
        );
        let mut chosen: Option<Selection> = None;
        if let Some(name) = &pick.selection {
            let (sel, sites) = match self.selections.get(name) {
                Some(s) => s.clone(),
                None => {
                    let m = read_selection(&self.resolve(Path::new(name))).with_context(|| {
                        format!(
                            "{what}: `{name}` is neither an earlier selection nor a selection folder"
                        )
                    })?;
                    (m.ids, m.sites)
                }
            };
            ensure!(
                sites == scene.sites(),
                "{what}: the selection `{name}` was made on a scene of {sites:?} sites, {} has {:?}",
                scene.name,
                scene.sites()
            );
            chosen = Some(sel);
        }
        let frame = scene.surfaces.get(pick.frame).with_context(|| {
            format!(
                "{what}: frame {} is not among the {} frames of {}",
                pick.frame,
                scene.surfaces.len(),
                scene.name
            )
        })?;
        for region in &pick.regions {
            let sel = editing::select(frame, scene.spacing(), region, &pick.render)
                .with_context(|| format!("{what} in {}", scene.name))?;
            chosen = Some(match chosen {
                Some(c) => c.intersection(&sel),
                None => sel,
            });
        }
        let sel = chosen.expect("checked above");
        ensure!(
            !sel.is_empty(),
            "{what} in {}: the selection hits nothing (the regions do not intersect)",
            scene.name
        );
        Ok(sel)
    }

    fn select(&mut self, op: &SelectOp) -> Result<String> {
        let scene = self.scene(&op.scene)?;
        let pick = op.pick();
        let sel = self.pick(&pick, &scene, "the region")?;
        if let Some(out) = &op.out {
            let dir = self.staged(out);
            let manifest = SelectionManifest {
                version: env!("CARGO_PKG_VERSION").into(),
                command: "edit select".into(),
                scene: scene.name.clone(),
                spacing: scene.spacing(),
                sites: scene.sites(),
                pick: pick.clone(),
                ids: sel.clone(),
            };
            write_json(&dir.join(SELECTION_FILE), &manifest)?;
            let frame = &scene.surfaces[pick.frame];
            let keep: Vec<usize> = (0..frame.len())
                .filter(|&k| sel.contains(frame.ids[k]))
                .collect();
            frame.subset(&keep).write_ply(&dir.join("selected.ply"))?;
        }
        if let Some(name) = &op.name {
            self.selections
                .insert(name.clone(), (sel.clone(), scene.sites()));
        }
        Ok(format!(
            "{} particles of {} selected{}",
            sel.len(),
            scene.name,
            op.out
                .as_ref()
                .map(|o| format!(" → {}", o.display()))
                .unwrap_or_default()
        ))
    }

    fn extract(&mut self, op: &ExtractOp) -> Result<String> {
        let scene = self.scene(&op.scene)?;
        let sel = self.pick(&op.select, &scene, "the feature S")?;
        let n = scene.surfaces.len();
        let range = op.frames.unwrap_or(FrameRange { start: 0, end: n });
        ensure!(
            range.start < range.end && range.start < n,
            "the extracted frames {}..{} do not overlap the {n} frames of {} (0..{n})",
            range.start,
            if range.end == usize::MAX {
                String::new()
            } else {
                range.end.to_string()
            },
            scene.name
        );
        let frames = &scene.surfaces[range.start..range.end.min(n)];
        let feature = editing::extract(frames, scene.spacing(), &sel, &op.params)
            .with_context(|| format!("cannot extract the feature from {}", scene.name))?;
        let dir = self.staged(&op.out);
        crate::output::create_subdir(&dir.join("frames"), 1)?;
        let mut records = Vec::with_capacity(feature.len());
        for (k, frame) in feature.frames.iter().enumerate() {
            frame.write_ply(&frame_path(&dir, "frames", k, "ply"))?;
            records.push(FeatureFrame {
                index: k,
                source_frame: range.start + k,
                particles: frame.len(),
                base: feature.base[k],
            });
        }
        let manifest = FeatureManifest {
            version: env!("CARGO_PKG_VERSION").into(),
            command: "edit extract".into(),
            scene: scene.name.clone(),
            spacing: scene.spacing(),
            sites: scene.sites(),
            anchor: feature.anchor,
            pick: op.select.clone(),
            params: op.params,
            frames: records,
            outputs: BTreeMap::from([("frames".into(), "frames/NNNN.ply".into())]),
        };
        write_json(&dir.join(FEATURE_FILE), &manifest)?;
        if let Some(name) = &op.name {
            self.features.insert(name.clone(), op.out.clone());
        }
        Ok(format!(
            "{} particles × {} frames of {} → {}",
            sel.len(),
            feature.len(),
            scene.name,
            op.out.display()
        ))
    }

    fn fuse(&mut self, op: &FuseOp, start: Instant) -> Result<String> {
        let scene = self.scene(&op.scene)?;
        let feature_dir = self
            .features
            .get(&op.feature)
            .cloned()
            .unwrap_or_else(|| PathBuf::from(&op.feature));
        let (feature, feature_manifest) =
            load_feature(&self.resolve(&feature_dir)).with_context(|| {
                format!(
                    "`{}` is neither an earlier extract nor a feature folder",
                    op.feature
                )
            })?;
        let area = self.pick(&op.area, &scene, "the edited area M")?;
        let fusion = editing::fuse(
            &scene.surfaces,
            scene.spacing(),
            &area,
            &feature,
            &op.params,
        )
        .map_err(|e| {
            let hint = match e {
                editing::EditError::SpacingMismatch { .. } => {
                    " (pass --resample, or `resample = true` in a batch's fuse params)"
                }
                _ => "",
            };
            anyhow::anyhow!("{e}{hint}")
        })
        .with_context(|| {
            format!(
                "cannot fuse the feature {} into {}",
                feature_dir.display(),
                scene.name
            )
        })?;
        fusion.check_weighted()?;
        let weighted: usize = fusion.report.iter().map(|r| r.weighted).sum();
        let dir = self.staged(&op.out);
        crate::output::create_subdir(&dir.join("targets"), 1)?;
        let particles = &scene.manifest.particles;
        let layout = editing::TargetLayout::for_model_name(
            &particles.method,
            particles.spacing,
            particles.layer_step(),
        );
        let mut manifest = scene.manifest.clone();
        for (k, record) in manifest.frames.iter_mut().enumerate() {
            let path = frame_path(&dir, "targets", record.index, "ply");
            let count = if let Some(targets) = fusion.frame_targets(k, &layout) {
                targets.write_ply(&path)?;
                targets.len()
            } else {
                let source = frame_path(&scene.dir, "targets", record.index, "ply");
                std::fs::copy(&source, &path)
                    .with_context(|| format!("cannot copy {}", source.display()))?;
                record.target_particles
            };
            // The folder holds targets only: no fluid was simulated for it.
            *record = crate::manifest::FrameRecord {
                index: record.index,
                fluid_particles: 0,
                target_particles: count,
                born: 0,
                died: 0,
                steps: 0,
                simulate_seconds: 0.0,
                ..Default::default()
            };
        }
        let report = serde_json::to_value(&fusion.report)?;
        let entry = serde_json::json!({
            "command": "edit fuse",
            "scene": scene.name,
            "feature": {
                "folder": feature_dir.display().to_string(),
                "source_scene": feature_manifest.scene,
                "spacing": feature.spacing,
                "anchor": feature.anchor,
                "frames": feature.len(),
            },
            "area": { "pick": op.area, "particles": area.len() },
            "params": op.params,
            "report": report,
        });
        match &mut manifest.parameters {
            serde_json::Value::Object(map) => {
                let edits = map
                    .entry("edits")
                    .or_insert_with(|| serde_json::Value::Array(vec![]));
                match edits {
                    serde_json::Value::Array(list) => list.push(entry),
                    other => *other = serde_json::Value::Array(vec![entry]),
                }
            }
            other => {
                *other = serde_json::json!({ "source": other.clone(), "edits": [entry] });
            }
        }
        manifest.version = env!("CARGO_PKG_VERSION").into();
        manifest.command = "edit fuse".into();
        manifest.timings = BTreeMap::from([("edit".into(), start.elapsed().as_secs_f64())]);
        manifest.outputs = BTreeMap::from([("targets".into(), "targets/NNNN.ply".into())]);
        manifest.write(&dir)?;
        let fused: usize = fusion.report.iter().map(|r| r.fused).sum();
        Ok(format!(
            "{} frames of {} edited ({} particles fused, {weighted} of them with a weight above \
             0, over {} frames) → {}",
            fusion.report.len(),
            scene.name,
            fused,
            fusion.report.len(),
            op.out.display()
        ))
    }
}

/// Read a scene folder's surface layers. `name` is the folder as the user gave it, `dir`
/// where its files are.
fn load_scene(name: &Path, dir: &Path) -> Result<Scene> {
    let manifest = RunManifest::read(dir)?;
    ensure!(
        !manifest.frames.is_empty(),
        "{} lists no frames",
        name.join(MANIFEST_FILE).display()
    );
    let d = manifest.particles.spacing;
    ensure!(
        d.is_finite() && d > 0.0,
        "{} has an invalid particle spacing {d}",
        name.join(MANIFEST_FILE).display()
    );
    let mut surfaces = Vec::with_capacity(manifest.frames.len());
    for record in &manifest.frames {
        let path = frame_path(dir, "targets", record.index, "ply");
        ensure!(
            path.exists(),
            "{} is missing: the scene needs its target particles (made by `reconstruct` or \
             `targets`)",
            frame_path(name, "targets", record.index, "ply").display()
        );
        surfaces.push(TargetParticles::read_ply(&path)?.surface_layer());
    }
    Ok(Scene {
        name: name.display().to_string(),
        dir: dir.to_path_buf(),
        manifest,
        surfaces,
    })
}

fn read_selection(path: &Path) -> Result<SelectionManifest> {
    let file = if path.is_dir() {
        path.join(SELECTION_FILE)
    } else {
        path.to_path_buf()
    };
    let text = crate::limits::read_text_capped(&file, crate::limits::MAX_MANIFEST_FILE)?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid", file.display()))
}

/// Read a feature folder written by `edit extract`.
pub fn load_feature(dir: &Path) -> Result<(Feature, FeatureManifest)> {
    let file = dir.join(FEATURE_FILE);
    let text = crate::limits::read_text_capped(&file, crate::limits::MAX_MANIFEST_FILE)?;
    let manifest: FeatureManifest =
        serde_json::from_str(&text).with_context(|| format!("{} is not valid", file.display()))?;
    let mut frames = Vec::with_capacity(manifest.frames.len());
    for f in &manifest.frames {
        frames.push(TargetParticles::read_ply(&frame_path(
            dir, "frames", f.index, "ply",
        ))?);
    }
    let feature = Feature {
        spacing: manifest.spacing,
        anchor: manifest.anchor,
        frames,
        base: manifest.frames.iter().map(|f| f.base).collect(),
    };
    feature
        .validate()
        .with_context(|| format!("{} is not a usable feature", dir.display()))?;
    Ok((feature, manifest))
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("cannot write {}", path.display()))
}
