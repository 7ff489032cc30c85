//! The README's option tables are the options (issue 30): the same flags in the same groups
//! as `fluidrec reconstruct --help` and `fluidrec targets --help`, every config key of
//! `ReconstructConfig` documented once, and each literal default the config's own.

use fluidrec::pipeline::ReconstructConfig;
use std::collections::{BTreeMap, BTreeSet};

/// The README's `#### Group` tables under "Options of `reconstruct` and `targets`": group →
/// rows of cells.
fn readme_tables() -> BTreeMap<String, Vec<Vec<String>>> {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md"))
        .expect("README.md");
    let section = readme
        .split("### Options of `reconstruct` and `targets`")
        .nth(1)
        .expect("the README's options section");
    let section = section.split("\n## ").next().unwrap();
    let mut tables = BTreeMap::new();
    for part in section.split("\n#### ").skip(1) {
        let (heading, body) = part.split_once('\n').unwrap();
        let rows: Vec<Vec<String>> = body
            .lines()
            .filter(|l| l.starts_with('|'))
            .skip(2) // the header and the rule
            .map(|l| {
                l.trim_matches('|')
                    .split(" | ")
                    .map(|c| c.trim().to_string())
                    .collect()
            })
            .collect();
        tables.insert(heading.trim().to_string(), rows);
    }
    tables
}

/// `fluidrec COMMAND --help`'s long flags by heading (`Options` for the ungrouped).
fn help_groups(command: &str) -> BTreeMap<String, BTreeSet<String>> {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fluidrec"))
        .args([command, "--help"])
        .output()
        .unwrap();
    let help = String::from_utf8(out.stdout).unwrap();
    let mut groups: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut heading = String::new();
    for line in help.lines() {
        if let Some(h) = line.strip_suffix(':').filter(|h| !h.starts_with(' ')) {
            heading = h.to_string();
            continue;
        }
        // An option's first line: `      --fps <FPS>` or `  -h, --help` (not a description
        // that names a flag, nor a `- value:` line).
        let t = line.trim_start();
        let indent = line.len() - t.len();
        let is_option = indent <= 6
            && (t.starts_with("--") || (t.starts_with('-') && t.get(2..4) == Some(", ")));
        if let Some(flag) = t
            .split_whitespace()
            .find(|w| w.starts_with("--"))
            .filter(|_| is_option)
        {
            groups
                .entry(heading.clone())
                .or_default()
                .insert(flag.trim_end_matches(',').to_string());
        }
    }
    groups
}

/// The flag of a table's first cell: `` `--fps F` `` → `--fps`.
fn flag(cell: &str) -> String {
    cell.trim_matches('`')
        .split_whitespace()
        .next()
        .unwrap()
        .to_string()
}

/// The config keys a cell names: `` `start`, `end` `` → [start, end]; `` `previews = false` ``
/// → [previews]; `method.nie2019.delta_h` → [method]; `—` → [].
fn keys(cell: &str) -> Vec<String> {
    cell.split(", ")
        .filter_map(|c| c.strip_prefix('`')?.strip_suffix('`'))
        .map(|c| c.split([' ', '.']).next().unwrap().to_string())
        .collect()
}

#[test]
fn the_readme_tables_are_the_help_and_the_config() {
    let tables = readme_tables();
    let groups: Vec<&str> = ["Input", "Light and camera", "Fluid", "Output"].to_vec();
    for command in ["reconstruct", "targets"] {
        let help = help_groups(command);
        for group in &groups {
            let rows = tables
                .get(*group)
                .unwrap_or_else(|| panic!("README has no #### {group} table"));
            let documented: BTreeSet<String> = rows.iter().map(|r| flag(&r[0])).collect();
            let listed = help.get(*group).cloned().unwrap_or_default();
            assert_eq!(
                documented, listed,
                "README's {group} table against `{command} --help`'s {group} group"
            );
        }
        // Nothing outside the groups but --help itself.
        let others: BTreeSet<String> = help
            .iter()
            .filter(|(h, _)| !groups.contains(&h.as_str()))
            .flat_map(|(_, f)| f.iter().cloned())
            .collect();
        assert_eq!(
            others,
            BTreeSet::from(["--help".to_string()]),
            "ungrouped flags of `{command} --help`"
        );
    }

    // Every config key documented once, in a flag's row or the config-only table, and the
    // literal defaults (in backticks) are the config's.
    let config = serde_json::to_value(ReconstructConfig {
        overlap: Some(0),
        ..ReconstructConfig::default()
    })
    .unwrap();
    let defaults = serde_json::to_value(ReconstructConfig::default()).unwrap();
    let all: BTreeSet<String> = config.as_object().unwrap().keys().cloned().collect();
    let mut documented: BTreeMap<String, usize> = BTreeMap::new();
    let mut check_default = |key_cell: &str, default_cell: &str| {
        let names = keys(key_cell);
        for k in &names {
            *documented.entry(k.clone()).or_default() += 1;
        }
        let (Some(literal), [key]) = (
            default_cell
                .strip_prefix('`')
                .and_then(|c| c.strip_suffix('`')),
            names.as_slice(),
        ) else {
            return;
        };
        let value = &defaults[key.as_str()];
        let same = match value {
            serde_json::Value::Number(n) => literal
                .parse::<f64>()
                .is_ok_and(|l| (l - n.as_f64().unwrap()).abs() <= 1e-6 * l.abs().max(1.0)),
            serde_json::Value::String(s) => literal == s,
            serde_json::Value::Bool(b) => literal == b.to_string(),
            other => *other == *literal,
        };
        assert!(
            same,
            "README says {key} defaults to {literal}, the config {value}"
        );
    };
    for group in &groups {
        for row in &tables[*group] {
            check_default(&row[1], &row[2]);
        }
    }
    for row in tables
        .get("Config file only")
        .expect("the config-only table")
    {
        check_default(&row[0], &row[1]);
    }
    let named: BTreeSet<String> = documented.keys().cloned().collect();
    assert_eq!(
        named, all,
        "config keys in the README against ReconstructConfig's"
    );
    let twice: Vec<_> = documented
        .iter()
        .filter(|&(k, &n)| n > 1 && k != "method")
        .collect();
    assert!(twice.is_empty(), "documented twice: {twice:?}");
}
