//! Helpers shared by the end-to-end tests.

use std::path::Path;
use std::process::Command;

/// Run the `fluidrec` binary with `args`: whether it succeeded, and its stderr then stdout.
pub fn fluidrec_output(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_fluidrec"))
        .args(args)
        .output()
        .expect("run fluidrec");
    let text =
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    (out.status.success(), text)
}

/// A path as the `&str` an argument list takes.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
