//! Folders a run made that must not outlive it when it is interrupted, and the process's
//! handling of signals and internal errors.
//!
//! A Ctrl-C, a `kill` or a `timeout` ends the process without unwinding, so the [`Drop`]s that
//! remove an unfinished output folder or the editor server's socket folder never run. Those
//! folders are [`register`]ed here while they exist; [`install`] sets a handler for SIGINT,
//! SIGTERM and SIGHUP that removes every registered folder and exits with status 130. Only
//! folders this process created are ever registered.
//!
//! [`install`] also sets a panic hook that prints the first panic of the process once, as an
//! internal error: a panic inside a parallel loop otherwise prints one message per worker job
//! (tens of thousands of lines for a large job).

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set by the signal handler before it removes anything: the run's own error (a write into a
/// folder the handler just removed) must then not decide the exit status.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// The folders to remove on a signal, each with its registration number.
static FOLDERS: Mutex<Vec<(u64, PathBuf)>> = Mutex::new(Vec::new());
static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A folder registered for removal on a signal; dropping it unregisters the folder (it does
/// not remove it: that stays its owner's job).
#[derive(Debug)]
pub struct Registration(u64);

impl Drop for Registration {
    fn drop(&mut self) {
        let mut folders = FOLDERS.lock().unwrap_or_else(|e| e.into_inner());
        folders.retain(|(k, _)| *k != self.0);
    }
}

/// Register `folder`, which this process created, for removal when a signal ends it.
pub fn register(folder: &Path) -> Registration {
    let k = NEXT.fetch_add(1, Ordering::Relaxed);
    FOLDERS
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push((k, folder.to_path_buf()));
    Registration(k)
}

/// The folders registered now (for tests).
pub fn registered() -> Vec<PathBuf> {
    FOLDERS
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .iter()
        .map(|(_, p)| p.clone())
        .collect()
}

/// Remove every registered folder (what the signal handler does before it exits).
///
/// The other threads go on writing until the process exits, and a `create_dir_all` of a
/// subfolder would make a removed folder again. So each folder is first moved away under a
/// name no writer knows, as often as it reappears, and an empty file takes its place while the
/// moved copies are deleted: a writer then fails instead of recreating it. The file goes last.
pub fn remove_registered() {
    let folders = std::mem::take(&mut *FOLDERS.lock().unwrap_or_else(|e| e.into_inner()));
    for (_, folder) in folders {
        let Some(name) = folder.file_name().map(|n| n.to_string_lossy().into_owned()) else {
            continue;
        };
        let mut moved = Vec::new();
        let mut placeholder = false;
        for attempt in 0..64 {
            let away = folder.with_file_name(format!("{name}.interrupted-{attempt}"));
            if std::fs::rename(&folder, &away).is_ok() {
                moved.push(away);
            } else if std::fs::File::create_new(&folder).is_ok() {
                placeholder = true;
                break;
            } else if !folder.is_dir() {
                break;
            }
        }
        for away in moved {
            let _ = std::fs::remove_dir_all(away);
        }
        if !placeholder && folder.is_dir() {
            let _ = std::fs::remove_dir_all(&folder);
        }
        if placeholder {
            let _ = std::fs::remove_file(&folder);
        }
    }
}

/// The environment variable that makes the binary panic in every job of a parallel loop at
/// its start, for testing that a panic prints one message (as [`crate::output::CRASH_VAR`]
/// tests the recovery of an interrupted commit).
pub const PANIC_VAR: &str = "FLUIDREC_PANIC_IN_WORKERS";

/// Panic in each of 64 parallel jobs (what [`PANIC_VAR`] asks for).
pub fn panic_in_every_worker() {
    use rayon::prelude::*;
    (0..64).into_par_iter().for_each(|k| {
        std::thread::sleep(std::time::Duration::from_millis(1));
        panic!("{PANIC_VAR}: job {k}");
    });
}

/// Install the signal handler and the panic hook (once, from `main`).
pub fn install() {
    // A second installation (a test calling it twice) is harmless: keep the first.
    let _ = ctrlc::set_handler(|| {
        INTERRUPTED.store(true, Ordering::SeqCst);
        remove_registered();
        eprintln!("interrupted: unfinished results removed");
        std::process::exit(130);
    });
    static PANICKED: AtomicBool = AtomicBool::new(false);
    std::panic::set_hook(Box::new(|info| {
        if PANICKED.swap(true, Ordering::SeqCst) || INTERRUPTED.load(Ordering::SeqCst) {
            return;
        }
        let what = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into());
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        eprintln!(
            "error: internal error (a bug in fluidrec; please report it with the command that \
             caused it): {what}{at}"
        );
    }));
}

/// When a signal has arrived, wait for its handler to exit with status 130 instead of
/// returning: the run's own ending (often an error from writing into a folder the handler has
/// just removed) would otherwise race it to the exit status and print a misleading message.
pub fn wait_if_interrupted() {
    if INTERRUPTED.load(Ordering::SeqCst) {
        loop {
            std::thread::park();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // The signal handler itself is tested end to end (tests/hostile_round2.rs): removing the
    // registered folders here would remove those of the other tests running in this process.
    #[test]
    fn dropping_a_registration_unregisters_its_folder_only() {
        let root = tempfile::tempdir().unwrap();
        let (a, b) = (root.path().join("a"), root.path().join("b"));
        let keep_a = register(&a);
        drop(register(&b));
        assert!(registered().contains(&a));
        assert!(!registered().contains(&b));
        drop(keep_a);
        assert!(!registered().contains(&a));
    }
}
