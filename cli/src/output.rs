//! Atomic output folders.
//!
//! [`OutputDir::create`] refuses an existing target unless `force` is set, and hands out a
//! temporary folder beside the target (same file system, so the final rename is atomic).
//! [`OutputDir::commit`] renames it into place; dropping an uncommitted `OutputDir` removes the
//! temporary folder. A previous result is only replaced once the new one is complete.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// A results folder being written.
#[derive(Debug)]
pub struct OutputDir {
    target: PathBuf,
    temp: PathBuf,
    force: bool,
    committed: bool,
}

impl OutputDir {
    /// Prepare to write `target`. Fails at once (before any work) if it exists and `force`
    /// is false, or if its parent folder cannot be written.
    pub fn create(target: &Path, force: bool) -> Result<Self> {
        if target.exists() && !force {
            bail!(
                "output folder {} already exists (use --force to replace it)",
                target.display()
            );
        }
        let name = target
            .file_name()
            .with_context(|| format!("{} is not a folder name", target.display()))?
            .to_string_lossy()
            .into_owned();
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
        let temp = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if temp.exists() {
            std::fs::remove_dir_all(&temp)
                .with_context(|| format!("cannot clear {}", temp.display()))?;
        }
        std::fs::create_dir(&temp).with_context(|| format!("cannot create {}", temp.display()))?;
        Ok(Self {
            target: target.to_path_buf(),
            temp,
            force,
            committed: false,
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

    /// Move the finished results into place, replacing an old folder if `force` was given.
    pub fn commit(mut self) -> Result<PathBuf> {
        if self.target.exists() {
            if !self.force {
                bail!(
                    "output folder {} appeared while running",
                    self.target.display()
                );
            }
            let old = self.temp.with_extension("old");
            std::fs::rename(&self.target, &old)
                .with_context(|| format!("cannot move away {}", self.target.display()))?;
            std::fs::rename(&self.temp, &self.target)
                .with_context(|| format!("cannot rename results to {}", self.target.display()))?;
            std::fs::remove_dir_all(&old)
                .with_context(|| format!("cannot remove old results {}", old.display()))?;
        } else {
            std::fs::rename(&self.temp, &self.target)
                .with_context(|| format!("cannot rename results to {}", self.target.display()))?;
        }
        self.committed = true;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_runs_leave_nothing_and_keep_old_results() {
        let root = tempfile::tempdir().unwrap();
        let target = root.path().join("out");
        {
            let out = OutputDir::create(&target, false).unwrap();
            std::fs::write(out.path().join("a.txt"), "half").unwrap();
            // dropped without commit: a failed run
        }
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 0);

        let out = OutputDir::create(&target, false).unwrap();
        std::fs::write(out.path().join("a.txt"), "first").unwrap();
        out.commit().unwrap();
        let err = OutputDir::create(&target, false).unwrap_err().to_string();
        assert!(err.contains("already exists"), "{err}");
        {
            let out = OutputDir::create(&target, true).unwrap();
            std::fs::write(out.path().join("a.txt"), "second").unwrap();
        }
        assert_eq!(
            std::fs::read_to_string(target.join("a.txt")).unwrap(),
            "first"
        );
        let out = OutputDir::create(&target, true).unwrap();
        std::fs::write(out.path().join("a.txt"), "third").unwrap();
        out.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(target.join("a.txt")).unwrap(),
            "third"
        );
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);
    }
}
