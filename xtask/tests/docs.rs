//! README.md and ARCHITECTURE.md name only files and folders that exist: every path that starts
//! with one of the workspace's top-level folders (`cli/src/output/mod.rs`, `sfs/tests/`, …)
//! is looked up in the tree. A renamed or deleted file then fails here instead of sending a
//! reader to nothing.

use std::path::Path;

/// The top-level folders of the workspace a documented path may start with.
const ROOTS: [&str; 11] = [
    "cli", "sfs", "optflow", "guiding", "emitters", "editing", "sph-core", "xtask", "examples",
    ".ci", ".cargo",
];

/// The workspace paths named in `text`: words that start with `ROOT/` for one of [`ROOTS`],
/// up to the first character that cannot be part of a path, without a trailing `.` or `,`.
fn named_paths(text: &str) -> Vec<String> {
    let is_path_char = |c: char| c.is_ascii_alphanumeric() || "_./-*".contains(c);
    let mut found = Vec::new();
    for (start, _) in text.char_indices() {
        let before = text[..start].chars().next_back();
        if before.is_some_and(|c| is_path_char(c) || c == '$') {
            continue;
        }
        let rest = &text[start..];
        if !ROOTS
            .iter()
            .any(|r| rest.starts_with(r) && rest[r.len()..].starts_with('/'))
        {
            continue;
        }
        let end = rest.find(|c: char| !is_path_char(c)).unwrap_or(rest.len());
        let path = rest[..end].trim_end_matches(['.', ',']);
        found.push(path.to_string());
    }
    found
}

#[test]
fn every_path_the_docs_name_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut missing = Vec::new();
    let mut checked = 0;
    for doc in ["README.md", "ARCHITECTURE.md"] {
        let text = std::fs::read_to_string(root.join(doc)).unwrap();
        for path in named_paths(&text) {
            checked += 1;
            // A glob (`sfs/tests/*.rs`) stands for its folder.
            let lookup = path.split('*').next().unwrap_or(&path);
            if !root.join(lookup).exists() {
                missing.push(format!("{doc}: {path}"));
            }
        }
    }
    assert!(
        checked > 10,
        "only {checked} paths found: is the scan broken?"
    );
    assert!(
        missing.is_empty(),
        "named but not in the tree:\n{}",
        missing.join("\n")
    );
}

#[test]
fn the_scan_finds_paths_in_prose_and_code_spans() {
    let text = "see `cli/src/output/mod.rs`, and sfs/tests/scenes.rs. Not target/cli/x nor \
                $cli/y; a glob xtask/src/*.rs";
    assert_eq!(
        named_paths(text),
        [
            "cli/src/output/mod.rs",
            "sfs/tests/scenes.rs",
            "xtask/src/*.rs"
        ]
    );
}
