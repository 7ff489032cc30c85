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

/// Run ffmpeg with `args`; false when it cannot, which fails the test under
/// `FLUIDREC_REQUIRE_FFMPEG=1` (as `.ci/run` sets) and skips it loudly elsewhere.
pub fn ffmpeg(args: &[&str]) -> bool {
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-y"])
        .args(args)
        .status();
    if !status.as_ref().is_ok_and(|s| s.success()) {
        assert!(
            std::env::var("FLUIDREC_REQUIRE_FFMPEG").is_err(),
            "FLUIDREC_REQUIRE_FFMPEG is set but ffmpeg failed: {status:?}"
        );
        eprintln!("SKIPPED: this test needs ffmpeg ({status:?})");
        return false;
    }
    true
}
