//! The crate layers hold (`ARCHITECTURE.md`): no crate under `stages/` depends on another crate
//! under `stages/` (normal, dev or build dependency), and the shared floors (`schemas`, `core`,
//! `datasets`) depend on no stage. Read from `cargo metadata`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Workspace crates by name: (folder relative to the workspace root, path dependencies by kind).
fn workspace() -> BTreeMap<String, (PathBuf, Vec<(String, String)>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline"])
        .current_dir(&root)
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let mut crates = BTreeMap::new();
    for p in v["packages"].as_array().expect("packages") {
        let manifest = PathBuf::from(p["manifest_path"].as_str().expect("manifest_path"));
        let dir = manifest.parent().expect("crate folder").strip_prefix(&root).expect("inside the workspace").to_path_buf();
        let deps = p["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter(|d| d["path"].is_string())
            .map(|d| (d["name"].as_str().unwrap().to_string(), d["kind"].as_str().unwrap_or("normal").to_string()))
            .collect();
        crates.insert(p["name"].as_str().expect("name").to_string(), (dir, deps));
    }
    crates
}

fn is_stage(dir: &Path) -> bool {
    dir.starts_with("stages")
}

#[test]
fn stages_live_on_one_floor() {
    let crates = workspace();
    let stages: Vec<&String> = crates.iter().filter(|(_, (d, _))| is_stage(d)).map(|(n, _)| n).collect();
    assert!(stages.len() >= 7, "expected the seven stage crates, found {stages:?}");
    let mut bad = Vec::new();
    for (name, (dir, deps)) in &crates {
        let floor = is_stage(dir) || ["schemas", "core", "datasets"].iter().any(|f| dir == Path::new(f));
        if !floor {
            continue;
        }
        for (dep, kind) in deps {
            if crates.get(dep).is_some_and(|(d, _)| is_stage(d)) {
                bad.push(format!("{name} ({}) -> {dep} ({kind})", dir.display()));
            }
        }
    }
    assert!(bad.is_empty(), "a stage or shared crate depends on a stage crate:\n{}", bad.join("\n"));
}

#[test]
fn the_shared_floors_are_ordered() {
    // schemas depends on no workspace crate; core only on schemas; datasets on schemas and core.
    let crates = workspace();
    let allowed: [(&str, &[&str]); 3] = [
        ("hoiprior-schemas", &[]),
        ("hoiprior-core", &["hoiprior-schemas"]),
        ("hoiprior-datasets", &["hoiprior-schemas", "hoiprior-core"]),
    ];
    for (name, ok) in allowed {
        let (_, deps) = &crates[name];
        for (dep, kind) in deps {
            assert!(ok.contains(&dep.as_str()), "{name} depends on {dep} ({kind}), which sits above it");
        }
    }
}
