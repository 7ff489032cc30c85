//! The `xtask` binary answers `--help` and refuses an unknown task with a message.
//!
//! Beside what it checks, this test makes `cargo test --workspace` build the `xtask` binary
//! with the test build's features, so CI runs `target/debug/xtask validate --quick` without
//! recompiling dependencies for a second feature set.

use std::process::Command;

#[test]
fn help_lists_the_tasks_and_an_unknown_task_is_refused() {
    let bin = env!("CARGO_BIN_EXE_xtask");
    let help = Command::new(bin).arg("--help").output().unwrap();
    assert!(help.status.success());
    let text = String::from_utf8_lossy(&help.stdout);
    for task in ["validate", "bench"] {
        assert!(text.contains(task), "--help does not list {task}:\n{text}");
    }
    let bad = Command::new(bin).arg("no-such-task").output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(!bad.stderr.is_empty());
}
