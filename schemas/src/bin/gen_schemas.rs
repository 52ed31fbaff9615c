//! Writes (or with `--check`, verifies) `schemas/generated/*.json` from the serde types.
use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let check = std::env::args().any(|a| a == "--check");
    // The runtime value (`cargo run` sets it): a binary built in another checkout sharing the
    // target dir carries that checkout's compile-time path.
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    let dir = manifest.join("generated");
    let mut stale = Vec::new();
    if !check && let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("error: cannot create {}: {e}", dir.display());
        return ExitCode::FAILURE;
    }
    for s in hoiprior_schemas::channel_schemas() {
        let path = dir.join(s.file);
        let text = serde_json::to_string_pretty(&s.schema).expect("schema serializes") + "\n";
        let current = std::fs::read_to_string(&path).ok();
        if current.as_deref() == Some(text.as_str()) {
            continue;
        }
        if check {
            stale.push(path.display().to_string());
        } else {
            let tmp = path.with_extension("json.tmp");
            if let Err(e) = std::fs::write(&tmp, &text).and_then(|_| std::fs::rename(&tmp, &path)) {
                eprintln!("error: cannot write {}: {e}", path.display());
                return ExitCode::FAILURE;
            }
            println!("wrote {}", path.display());
        }
    }
    if !stale.is_empty() {
        eprintln!("error: generated schemas are stale (run `cargo run -p hoiprior-schemas --bin gen-schemas`):\n  {}", stale.join("\n  "));
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}
