//! Atomic, crash-safe output folders that never replace what they should not.
//!
//! [`OutputDir::create`] checks the target before any work:
//! - it may never be, contain or lie inside an input of the run (the paths are canonicalised
//!   and compared both ways), with or without `--force`;
//! - a regular file or a symbolic link is never replaced;
//! - an existing folder is refused unless `force` is set, and even then it is only replaced when
//!   it is recognisably a fluidrec result ([`is_result`]): a `run.json` that parses as a
//!   [`RunManifest`], an edit's `selection.json` / `feature.json`, or the [`RESULT_MARKER`] that
//!   commands without a `run.json` (`mesh`) write with [`OutputDir::mark`]. An empty folder
//!   may be replaced too: it holds nothing to lose.
//!
//! The results are written into `.NAME.partial-PID` beside the target (same file system, so the
//! renames are atomic), which carries the marker file [`PARTIAL_MARKER`] while it is being
//! filled. [`OutputDir::commit`] then runs these steps; after each one the environment variable
//! `FLUIDREC_CRASH_AT=<step>` makes the process abort there, for testing recovery:
//!
//! | step | done | state if the process dies right after it |
//! |---|---|---|
//! | `partial-written` | all results are in the partial folder | old result in place; the partial is stale |
//! | `journal-written` | the journal `.NAME.swap-PID` names the partial (and the old result's new name) | old result in place; the journal says the new one is complete |
//! | `old-moved` | the old result renamed to `.NAME.old-PID` (only when there is one) | no folder at the target; both results complete beside it |
//! | `new-moved` | the partial renamed to the target | new result in place; the old one beside it |
//! | `old-removed` | the old result deleted | new result in place; only the journal is left |
//!
//! Then the journal is deleted. The next [`OutputDir::create`] for the same target (from any
//! command) finishes what a journal of a dead process started: it moves the complete new
//! result into place and deletes the old one, so at every moment a complete result is either at
//! the target or beside it under a name the journal records. It also deletes stale partial
//! folders of dead processes, but only folders named `.NAME.partial-PID` that carry
//! [`PARTIAL_MARKER`]; nothing else beside the target is touched. A process is dead when
//! `/proc/PID` does not exist (where `/proc` is not available, nothing is recovered).

mod journal;
mod recovery;

use crate::manifest::{MANIFEST_FILE, RunManifest};
use anyhow::{Context, Result, bail};
pub use journal::PARTIAL_MARKER;
use journal::{Journal, Marker, TOOL, exists};
use recovery::{recover, remove_stale_partials};
use std::path::{Path, PathBuf};

/// The marker file of a result folder that has no `run.json` (written by [`OutputDir::mark`]).
pub const RESULT_MARKER: &str = ".fluidrec-result";
/// The environment variable naming the commit step after which the process aborts.
pub const CRASH_VAR: &str = "FLUIDREC_CRASH_AT";
/// The commit steps, in order (see the module docs).
pub const STEPS: [&str; 5] = [
    "partial-written",
    "journal-written",
    "old-moved",
    "new-moved",
    "old-removed",
];

/// Larger `run.json` / marker files are not read (they are not ours).
const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// A results folder being written.
#[derive(Debug)]
pub struct OutputDir {
    target: PathBuf,
    parent: PathBuf,
    /// The target's name as the hidden working names use it ([`working_stem`]).
    stem: String,
    temp: PathBuf,
    force: bool,
    committed: bool,
    /// The partial folder's entry in [`crate::cleanup`] until the commit starts: from then on
    /// the journal makes an interrupted commit recoverable, and the partial must stay.
    registration: Option<crate::cleanup::Registration>,
}

impl OutputDir {
    /// Prepare to write `target`, a folder that the run's `inputs` (files or folders) must not
    /// overlap. Fails at once, before any work, when the target overlaps an input, is a file or
    /// a symbolic link, exists and `force` is false, exists and is not a fluidrec result, or
    /// when its parent folder cannot be written. Finishes an interrupted replacement of the same
    /// target first, and removes stale partial folders of dead processes.
    pub fn create(target: &Path, force: bool, inputs: &[&Path]) -> Result<Self> {
        // `out/.` and `out/` name the folder `out`: the path is taken by its components, so
        // the final rename goes to the folder the user meant (a trailing `.` made it fail
        // after the whole run).
        let target: PathBuf = target.components().collect();
        let target = target.as_path();
        let name = target
            .file_name()
            .filter(|n| *n != "." && *n != "..")
            .with_context(|| format!("{} is not a folder name", target.display()))?
            .to_string_lossy()
            .into_owned();
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        // A file or a link is refused as such, before it is resolved.
        exists(target)?;
        check_inputs(target, inputs)?;
        let stem = working_stem(&name);
        if parent.is_dir() {
            recover(&parent, &name, &stem)?;
            remove_stale_partials(&parent, &stem);
        }
        if exists(target)? {
            if !force {
                bail!(
                    "output folder {} already exists (use --force to replace it)",
                    target.display()
                );
            }
            check_replaceable(target)?;
        }
        std::fs::create_dir_all(&parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
        let temp = parent.join(format!(".{stem}.partial-{}", std::process::id()));
        if temp.exists() {
            std::fs::remove_dir_all(&temp)
                .with_context(|| format!("cannot clear {}", temp.display()))?;
        }
        // Registered before it exists, so that a signal between the two cannot leave it behind.
        let registration = Some(crate::cleanup::register(&temp));
        std::fs::create_dir(&temp).with_context(|| format!("cannot create {}", temp.display()))?;
        write_marker(&temp.join(PARTIAL_MARKER), "partial")?;
        Ok(Self {
            target: target.to_path_buf(),
            parent,
            stem,
            temp,
            force,
            committed: false,
            registration,
        })
    }

    /// Where to write the results now.
    pub fn path(&self) -> &Path {
        &self.temp
    }

    /// The final location.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Write [`RESULT_MARKER`] into the folder, so that a later `--force` recognises it as a
    /// result of `command`. For results without a `run.json` (e.g. `mesh/`).
    pub fn mark(&self, command: &str) -> Result<()> {
        write_marker(&self.temp.join(RESULT_MARKER), command)
    }

    /// Move the finished results into place, replacing an old result if `force` was given,
    /// in the recoverable steps of the module docs.
    pub fn commit(mut self) -> Result<PathBuf> {
        self.registration = None;
        crash_point("partial-written");
        let replace = exists(&self.target)?;
        if replace {
            if !self.force {
                bail!(
                    "output folder {} appeared while running",
                    self.target.display()
                );
            }
            check_replaceable(&self.target)?;
        }
        let pid = std::process::id();
        let old_name = replace.then(|| format!(".{}.old-{pid}", self.stem));
        let journal = self.parent.join(format!(".{}.swap-{pid}", self.stem));
        let record = Journal {
            tool: TOOL.into(),
            partial: file_name(&self.temp),
            old: old_name.clone(),
        };
        write_atomic(&journal, &serde_json::to_vec_pretty(&record)?)?;
        crash_point("journal-written");
        let _ = std::fs::remove_file(self.temp.join(PARTIAL_MARKER));
        let old = old_name.map(|n| self.parent.join(n));
        if let Some(old) = &old {
            if let Err(e) = std::fs::rename(&self.target, old) {
                let _ = std::fs::remove_file(&journal);
                return Err(e)
                    .with_context(|| format!("cannot move away {}", self.target.display()));
            }
            crash_point("old-moved");
        }
        if let Err(e) = std::fs::rename(&self.temp, &self.target) {
            let restored = old
                .as_ref()
                .is_none_or(|old| std::fs::rename(old, &self.target).is_ok());
            if restored {
                let _ = std::fs::remove_file(&journal);
            } else {
                // Both results are complete beside the target; the journal lets the next run
                // finish the swap.
                self.committed = true;
            }
            return Err(e)
                .with_context(|| format!("cannot rename results to {}", self.target.display()));
        }
        self.committed = true;
        crash_point("new-moved");
        if let Some(old) = &old {
            if std::fs::remove_dir_all(old).is_err() {
                // The new result is in place; the journal makes the next run delete the rest.
                return Ok(self.target.clone());
            }
            crash_point("old-removed");
        }
        let _ = std::fs::remove_file(&journal);
        Ok(self.target.clone())
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.temp);
        }
    }
}

/// The longest file name Linux file systems take (`NAME_MAX`).
const NAME_MAX: usize = 255;
/// The most a working name adds to its stem: `.STEM.partial-PID.tmp` with a 10-digit PID.
const WORKING_SUFFIX: usize = ".".len() + ".partial-".len() + 10 + ".tmp".len();

/// The stem of the hidden working names of a target named `name`: the name itself, or, when
/// the name is so long that `.NAME.partial-PID` would pass [`NAME_MAX`] (a 241-byte name did),
/// its first bytes and a hash of the whole name, so that two long names stay apart.
fn working_stem(name: &str) -> String {
    if name.len() + WORKING_SUFFIX <= NAME_MAX {
        return name.to_string();
    }
    // FNV-1a: a fixed hash, so a later run finds the names an interrupted one left.
    let hash = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    let mut keep = NAME_MAX - WORKING_SUFFIX - 17;
    while !name.is_char_boundary(keep) {
        keep -= 1;
    }
    format!("{}~{hash:016x}", &name[..keep])
}

/// True when `dir` is recognisably a fluidrec result: its `run.json` parses as a
/// [`RunManifest`], its `selection.json` / `feature.json` was written by `edit select` /
/// `edit extract`, or it carries [`RESULT_MARKER`].
pub fn is_result(dir: &Path) -> bool {
    let read = |name: &str| -> Option<Vec<u8>> {
        let path = dir.join(name);
        let meta = std::fs::symlink_metadata(&path).ok()?;
        if !meta.is_file() || meta.len() > MAX_MANIFEST_BYTES {
            return None;
        }
        std::fs::read(path).ok()
    };
    if let Some(bytes) = read(MANIFEST_FILE)
        && serde_json::from_slice::<RunManifest>(&bytes).is_ok()
    {
        return true;
    }
    if let Some(bytes) = read(RESULT_MARKER)
        && serde_json::from_slice::<Marker>(&bytes).is_ok_and(|m| m.tool == TOOL)
    {
        return true;
    }
    [
        ("selection.json", "edit select"),
        ("feature.json", "edit extract"),
    ]
    .iter()
    .any(|(file, command)| {
        read(file)
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .is_some_and(|v| v.get("command").and_then(|c| c.as_str()) == Some(command))
    })
}

/// Abort the process when [`CRASH_VAR`] names `step`.
fn crash_point(step: &str) {
    debug_assert!(STEPS.contains(&step), "unknown step {step}");
    if std::env::var_os(CRASH_VAR).is_some_and(|v| v == step) {
        eprintln!("{CRASH_VAR}={step}: aborting");
        std::process::abort();
    }
}

/// `--force` replaces only results and empty folders.
fn check_replaceable(target: &Path) -> Result<()> {
    let empty = std::fs::read_dir(target)
        .with_context(|| format!("cannot read {}", target.display()))?
        .next()
        .is_none();
    if empty || is_result(target) {
        return Ok(());
    }
    bail!(
        "{} exists and is not a fluidrec result (no valid {MANIFEST_FILE} or fluidrec marker), so \
         --force does not replace it; choose another output folder, or move it away yourself",
        target.display()
    )
}

/// Refuse a target that is, contains or is inside an input.
fn check_inputs(target: &Path, inputs: &[&Path]) -> Result<()> {
    let t = canonical(target)
        .with_context(|| format!("cannot resolve the output path {}", target.display()))?;
    for input in inputs {
        // An input that does not exist cannot be damaged (the run fails on it later).
        let Ok(i) = std::fs::canonicalize(input) else {
            continue;
        };
        let how = if t == i {
            "is"
        } else if i.starts_with(&t) {
            "contains"
        } else if t.starts_with(&i) {
            "is inside"
        } else {
            continue;
        };
        bail!(
            "the output {} {how} the input {}: a run never writes over its inputs; choose an \
             output folder outside them",
            target.display(),
            input.display()
        );
    }
    Ok(())
}

/// `path` with its longest existing prefix canonicalised (the rest appended as it is).
pub(crate) fn canonical(path: &Path) -> Result<PathBuf> {
    let abs = std::path::absolute(path)?;
    let mut rest = Vec::new();
    let mut head = abs.as_path();
    loop {
        match std::fs::canonicalize(head) {
            Ok(mut c) => {
                for part in rest.iter().rev() {
                    c.push(part);
                }
                return Ok(c);
            }
            Err(_) => {
                let (Some(parent), Some(name)) = (head.parent(), head.file_name()) else {
                    return Ok(abs);
                };
                rest.push(name.to_os_string());
                head = parent;
            }
        }
    }
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn write_marker(path: &Path, command: &str) -> Result<()> {
    let marker = Marker {
        tool: TOOL.into(),
        command: command.into(),
        pid: std::process::id(),
    };
    std::fs::write(path, serde_json::to_vec_pretty(&marker)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Write `bytes` to `path` through a temporary file and a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_file_name(format!("{}.tmp", file_name(path)));
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

/// Create the folder `path` inside an output folder, and its parents up to `levels − 1` above
/// it, but never the output folder itself: unlike `create_dir_all`, a writer still running
/// after an interrupt's handler removed the unfinished output folder then fails instead of
/// making it again (the handler removes it before the process exits).
pub fn create_subdir(path: &Path, levels: usize) -> std::io::Result<()> {
    if levels > 1
        && let Some(parent) = path.parent()
    {
        create_subdir(parent, levels - 1)?;
    }
    match std::fs::create_dir(path) {
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && path.is_dir() => Ok(()),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::recovery::entries;
    use super::*;

    #[test]
    fn a_subfolder_is_made_only_inside_a_folder_that_exists() {
        let root = tempfile::tempdir().unwrap();
        let out = root.path().join("out");
        // The output folder itself is never made again (an interrupt removed it).
        assert!(create_subdir(&out.join("preview/maps"), 2).is_err());
        assert!(!out.exists());
        std::fs::create_dir(&out).unwrap();
        create_subdir(&out.join("preview/maps"), 2).unwrap();
        create_subdir(&out.join("preview/maps"), 2).unwrap();
        assert!(out.join("preview/maps").is_dir());
        // A file in the way is an error, not a folder.
        std::fs::write(out.join("fluid"), "").unwrap();
        assert!(create_subdir(&out.join("fluid"), 1).is_err());
    }

    /// A PID that no process has (above Linux's `pid_max` limit of 2^22).
    const DEAD: u32 = 4_000_000_000;

    fn names(dir: &Path) -> Vec<String> {
        let mut v = entries(dir);
        v.sort();
        v
    }

    #[test]
    fn names_up_to_the_limit_and_trailing_dots_land_where_meant() {
        let root = tempfile::tempdir().unwrap();
        for len in [240, 241, 255] {
            // Multi-byte characters where the working name cuts a long one.
            let name = format!("{}{}", "é".repeat(110), "x".repeat(len - 220));
            assert_eq!(name.len(), len);
            let target = root.path().join(&name);
            let out = OutputDir::create(&target, false, &[]).unwrap();
            assert!(file_name(out.path()).len() <= NAME_MAX);
            std::fs::write(out.path().join("a.txt"), "x").unwrap();
            out.mark("test").unwrap();
            out.commit().unwrap();
            assert!(target.join("a.txt").is_file(), "{len}");
            // Replaced with --force: the journal and the old result fit too.
            let out = OutputDir::create(&target, true, &[]).unwrap();
            out.mark("test").unwrap();
            out.commit().unwrap();
        }
        assert_ne!(
            working_stem(&"a".repeat(250)),
            working_stem(&format!("{}b", "a".repeat(249)))
        );
        let target = root.path().join("dotted").join(".");
        let out = OutputDir::create(&target, false, &[]).unwrap();
        out.mark("test").unwrap();
        assert_eq!(out.commit().unwrap(), root.path().join("dotted"));
        assert!(root.path().join("dotted").join(RESULT_MARKER).is_file());
        let mut left = names(root.path());
        left.retain(|n| n.starts_with('.'));
        assert!(left.is_empty(), "{left:?}");
    }

    #[test]
    fn failed_runs_leave_nothing_and_keep_old_results() {
        let root = tempfile::tempdir().unwrap();
        let target = root.path().join("out");
        {
            let out = OutputDir::create(&target, false, &[]).unwrap();
            std::fs::write(out.path().join("a.txt"), "half").unwrap();
            // dropped without commit: a failed run
        }
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 0);

        let out = OutputDir::create(&target, false, &[]).unwrap();
        std::fs::write(out.path().join("a.txt"), "first").unwrap();
        out.mark("test").unwrap();
        out.commit().unwrap();
        let err = OutputDir::create(&target, false, &[])
            .unwrap_err()
            .to_string();
        assert!(err.contains("already exists"), "{err}");
        {
            let out = OutputDir::create(&target, true, &[]).unwrap();
            std::fs::write(out.path().join("a.txt"), "second").unwrap();
        }
        assert_eq!(
            std::fs::read_to_string(target.join("a.txt")).unwrap(),
            "first"
        );
        let out = OutputDir::create(&target, true, &[]).unwrap();
        std::fs::write(out.path().join("a.txt"), "third").unwrap();
        out.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(target.join("a.txt")).unwrap(),
            "third"
        );
        assert!(!target.join(PARTIAL_MARKER).exists());
        assert_eq!(names(root.path()), ["out"]);
    }

    #[test]
    fn force_replaces_only_results_and_never_inputs() {
        let root = tempfile::tempdir().unwrap();
        let proj = root.path().join("proj");
        std::fs::create_dir_all(proj.join("frames")).unwrap();
        std::fs::write(proj.join("notes.txt"), "thesis").unwrap();
        let frames = proj.join("frames");
        // Not a result: refused even with --force.
        let err = format!("{:#}", OutputDir::create(&proj, true, &[]).unwrap_err());
        assert!(err.contains("not a fluidrec result"), "{err}");
        // The input itself, a folder that contains it, one inside it.
        for (target, how) in [
            (frames.clone(), "is the input"),
            (proj.clone(), "contains the input"),
            (frames.join("out"), "is inside the input"),
        ] {
            let err = format!(
                "{:#}",
                OutputDir::create(&target, true, &[&frames]).unwrap_err()
            );
            assert!(err.contains(how), "{err}");
        }
        // Spelled differently (with `..`) it is still the input.
        let err = OutputDir::create(&proj.join("frames/../frames"), true, &[&frames])
            .unwrap_err()
            .to_string();
        assert!(err.contains("is the input"), "{err}");
        // A file or a link is never replaced.
        let file = root.path().join("file");
        std::fs::write(&file, "x").unwrap();
        let err = OutputDir::create(&file, true, &[]).unwrap_err().to_string();
        assert!(err.contains("is a file"), "{err}");
        let link = root.path().join("link");
        std::os::unix::fs::symlink(&proj, &link).unwrap();
        let err = OutputDir::create(&link, true, &[]).unwrap_err().to_string();
        assert!(err.contains("symbolic link"), "{err}");
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
        assert_eq!(
            std::fs::read_to_string(proj.join("notes.txt")).unwrap(),
            "thesis"
        );
        // An empty folder and a marked result are replaced.
        let empty = root.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        OutputDir::create(&empty, true, &[])
            .unwrap()
            .commit()
            .unwrap();
        let sel = root.path().join("sel");
        std::fs::create_dir(&sel).unwrap();
        std::fs::write(sel.join("selection.json"), r#"{"command": "edit select"}"#).unwrap();
        assert!(is_result(&sel));
        std::fs::write(sel.join("selection.json"), r#"{"command": "mine"}"#).unwrap();
        assert!(!is_result(&sel));
    }

    /// Lay out the state a dead process left after `step`, with `old` the previous result.
    fn crashed_state(parent: &Path, step: usize) {
        let partial = parent.join(format!(".out.partial-{DEAD}"));
        let old = parent.join(format!(".out.old-{DEAD}"));
        let journal = parent.join(format!(".out.swap-{DEAD}"));
        let target = parent.join("out");
        std::fs::create_dir(&partial).unwrap();
        std::fs::write(partial.join("a.txt"), "new").unwrap();
        write_marker(&partial.join(RESULT_MARKER), "test").unwrap();
        let marker = Marker {
            tool: TOOL.into(),
            command: "partial".into(),
            pid: DEAD,
        };
        std::fs::write(
            partial.join(PARTIAL_MARKER),
            serde_json::to_vec(&marker).unwrap(),
        )
        .unwrap();
        if step >= 1 {
            let j = Journal {
                tool: TOOL.into(),
                partial: file_name(&partial),
                old: Some(file_name(&old)),
            };
            std::fs::write(&journal, serde_json::to_vec(&j).unwrap()).unwrap();
            std::fs::remove_file(partial.join(PARTIAL_MARKER)).unwrap();
        }
        if step >= 2 {
            std::fs::rename(&target, &old).unwrap();
        }
        if step >= 3 {
            std::fs::rename(&partial, &target).unwrap();
        }
        if step >= 4 {
            std::fs::remove_dir_all(&old).unwrap();
        }
    }

    #[test]
    fn a_swap_interrupted_at_any_step_is_finished_by_the_next_run() {
        for (step, name) in STEPS.iter().enumerate() {
            let root = tempfile::tempdir().unwrap();
            let target = root.path().join("out");
            let out = OutputDir::create(&target, false, &[]).unwrap();
            std::fs::write(out.path().join("a.txt"), "old").unwrap();
            out.mark("test").unwrap();
            out.commit().unwrap();
            crashed_state(root.path(), step);
            // Something else of the user's beside it, named like ours but without a marker.
            let foreign = root.path().join(format!(".out.partial-{}", DEAD - 1));
            std::fs::create_dir(&foreign).unwrap();

            let next = OutputDir::create(&target, true, &[]).unwrap();
            // Rolled forward once the journal was written, else the old result stays.
            let expect = if step == 0 { "old" } else { "new" };
            assert_eq!(
                std::fs::read_to_string(target.join("a.txt")).unwrap(),
                expect,
                "after {name}"
            );
            drop(next);
            assert_eq!(
                names(root.path()),
                [file_name(&foreign), "out".into()],
                "after {name}"
            );
            assert!(!target.join(PARTIAL_MARKER).exists());
        }
    }

    #[test]
    fn live_processes_are_left_alone() {
        let root = tempfile::tempdir().unwrap();
        let me = std::process::id();
        let partial = root.path().join(format!(".out.partial-{}", me + 1));
        std::fs::create_dir(&partial).unwrap();
        // PID 1 is always alive.
        let live = root.path().join(".out.partial-1");
        std::fs::create_dir(&live).unwrap();
        let marker = |pid: u32| {
            serde_json::to_vec(&Marker {
                tool: TOOL.into(),
                command: "partial".into(),
                pid,
            })
            .unwrap()
        };
        std::fs::write(live.join(PARTIAL_MARKER), marker(1)).unwrap();
        // A marker whose PID does not match the name is not ours either.
        std::fs::write(partial.join(PARTIAL_MARKER), marker(1)).unwrap();
        let out = OutputDir::create(&root.path().join("out"), false, &[]).unwrap();
        out.commit().unwrap();
        assert!(live.exists() && partial.exists());
    }
}
