//! The generated references in `docs/reference/`: the command line (from the clap definition of
//! `hoi`) and the stage configurations (from their JSON schemas). `hoi reference` writes them;
//! `hoi reference --check` (run by `scripts/test.sh`) fails when they are stale.

use schemars::JsonSchema;
use serde_json::Value;
use std::fmt::Write as _;
use std::path::Path;

/// File name of the command-line reference under `docs/reference/`.
pub const CLI_FILE: &str = "cli.md";
/// File name of the configuration reference under `docs/reference/`.
pub const CONFIG_FILE: &str = "config.md";

/// The command-line reference of `cmd` (every subcommand, its arguments and their help).
pub fn cli_markdown(cmd: &clap::Command) -> String {
    let mut out = String::from(
        "# Command-line reference\n\nGenerated from the `hoi` binary's argument definitions by `hoi reference`; do not edit.\n\n",
    );
    let mut cmd = cmd.clone();
    cmd.build();
    write_command(&mut out, &cmd, &[]);
    out
}

fn write_command(out: &mut String, cmd: &clap::Command, parents: &[&str]) {
    if cmd.is_hide_set() {
        return;
    }
    let mut path: Vec<&str> = parents.to_vec();
    path.push(cmd.get_name());
    let level = "#".repeat((path.len() + 1).min(4));
    let _ = writeln!(out, "{level} `{}`\n", path.join(" "));
    if let Some(about) = cmd.get_long_about().or(cmd.get_about()) {
        let _ = writeln!(out, "{}\n", about.to_string().trim());
    }
    let args: Vec<&clap::Arg> =
        cmd.get_arguments().filter(|a| !a.is_hide_set() && a.get_id() != "help" && a.get_id() != "version").collect();
    if !args.is_empty() {
        out.push_str("| argument | default | description |\n|---|---|---|\n");
        for a in args {
            let name = match (a.get_short(), a.get_long()) {
                (_, Some(l)) if a.get_action().takes_values() => format!("`--{l} <{}>`", value_name(a)),
                (_, Some(l)) => format!("`--{l}`"),
                (Some(s), None) => format!("`-{s}`"),
                (None, None) => format!("`<{}>`", value_name(a)),
            };
            let default: Vec<String> = a.get_default_values().iter().map(|v| v.to_string_lossy().into_owned()).collect();
            let help = a.get_long_help().or(a.get_help()).map(|h| h.to_string()).unwrap_or_default();
            let _ = writeln!(
                out,
                "| {name} | {} | {} |",
                if default.is_empty() { String::new() } else { format!("`{}`", default.join(" ")) },
                cell(&help)
            );
        }
        out.push('\n');
    }
    for sub in cmd.get_subcommands() {
        write_command(out, sub, &path);
    }
}

fn value_name(a: &clap::Arg) -> String {
    a.get_value_names().and_then(|v| v.first()).map(|v| v.to_string()).unwrap_or_else(|| a.get_id().as_str().to_uppercase())
}

fn cell(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ").replace('|', "\\|")
}

/// One stage configuration in the reference: the stage, its version, where the config is set,
/// and its schema.
struct Section {
    stage: &'static str,
    version: &'static str,
    set_in: &'static str,
    schema: Value,
}

fn section<T: JsonSchema>(stage: &'static str, version: &'static str, set_in: &'static str) -> Section {
    Section { stage, version, set_in, schema: serde_json::to_value(schemars::schema_for!(T)).expect("schemas serialize") }
}

/// The configuration reference: every stage's config, field by field (type, default, meaning).
pub fn config_markdown() -> String {
    let sections = [
        section::<hoiprior_transitions::Config>(
            hoiprior_transitions::NAME,
            hoiprior_transitions::VERSION,
            "`[stages.transitions]` of a job file; section `transitions` of `--config`",
        ),
        section::<hoiprior_lift::Config>(hoiprior_lift::NAME, hoiprior_lift::VERSION, "`[stages.lift]` of a job file; `hoi lift --config`"),
        section::<hoiprior_align::Config>(
            hoiprior_align::NAME,
            hoiprior_align::VERSION,
            "`[stages.align]` of a job file; section `align` of `--config`",
        ),
        section::<hoiprior_propagate::Config>(
            hoiprior_propagate::NAME,
            hoiprior_propagate::VERSION,
            "`[stages.propagate]` of a job file; section `propagate` of `--config`",
        ),
        section::<hoiprior_export::Config>(
            hoiprior_export::NAME,
            hoiprior_export::VERSION,
            "`[stages.export]` of a job file; section `export` of `--config`",
        ),
        section::<hoiprior_qa::Config>(hoiprior_qa::NAME, hoiprior_qa::VERSION, "`[qa]` of a job file; `hoi qa --config`"),
        section::<hoiprior_generators::TrainConfig>(
            hoiprior_generators::NAME,
            hoiprior_generators::VERSION,
            "the training file of `hoi train` (TOML)",
        ),
    ];
    let mut out = String::from(
        "# Configuration reference\n\nGenerated from the stages' config schemas by `hoi reference`; do not edit. Unknown fields are refused everywhere; lengths are metres, angles radians, times seconds unless a field's name says otherwise.\n\n",
    );
    for s in &sections {
        let _ = writeln!(out, "## `{}` (stage version {})\n\nSet in: {}.\n", s.stage, s.version, s.set_in);
        write_object(&mut out, &s.schema);
        let mut defs: Vec<(&String, &Value)> =
            s.schema.get("$defs").and_then(Value::as_object).map(|m| m.iter().collect()).unwrap_or_default();
        defs.sort_by_key(|(k, _)| k.as_str());
        for (name, def) in defs {
            let _ = writeln!(out, "### `{}.{name}`\n", s.stage);
            write_object(&mut out, def);
        }
    }
    out
}

fn write_object(out: &mut String, schema: &Value) {
    if let Some(d) = schema.get("description").and_then(Value::as_str) {
        let _ = writeln!(out, "{}\n", d.trim());
    }
    if let Some(variants) = schema.get("oneOf").or(schema.get("enum")).and_then(Value::as_array) {
        let names: Vec<String> = variants.iter().map(variant_name).collect();
        let _ = writeln!(out, "One of: {}.\n", names.join(", "));
        return;
    }
    let Some(props) = schema.get("properties").and_then(Value::as_object) else { return };
    out.push_str("| field | type | default | description |\n|---|---|---|---|\n");
    for (field, p) in props {
        let default = p.get("default").map(|d| format!("`{d}`")).unwrap_or_default();
        let desc = p.get("description").and_then(Value::as_str).unwrap_or("");
        let _ = writeln!(out, "| `{field}` | {} | {} | {} |", type_of(p), cell(&default), cell(desc));
    }
    out.push('\n');
}

fn variant_name(v: &Value) -> String {
    if let Some(s) = v.as_str() {
        return format!("`{s}`");
    }
    if let Some(c) = v.get("const") {
        return format!("`{}`", c.as_str().map(str::to_string).unwrap_or_else(|| c.to_string()));
    }
    if let Some(e) = v.get("enum").and_then(Value::as_array) {
        return e.iter().map(variant_name).collect::<Vec<_>>().join(", ");
    }
    v.get("description").and_then(Value::as_str).map(str::to_string).unwrap_or_else(|| "(object)".into())
}

fn type_of(p: &Value) -> String {
    if let Some(r) = p.get("$ref").and_then(Value::as_str) {
        return format!("`{}`", r.rsplit('/').next().unwrap_or(r));
    }
    if let Some(all) = p.get("allOf").or(p.get("anyOf")).and_then(Value::as_array) {
        return all.iter().map(type_of).collect::<Vec<_>>().join(" or ");
    }
    match p.get("type") {
        Some(Value::String(t)) if t == "array" => format!("array of {}", p.get("items").map(type_of).unwrap_or_default()),
        Some(Value::String(t)) => t.clone(),
        Some(Value::Array(ts)) => ts.iter().filter_map(Value::as_str).collect::<Vec<_>>().join(" or "),
        _ => String::from("any"),
    }
}

/// Write both references into `dir`, or with `check`, compare and list the stale ones.
pub fn write_or_check(dir: &Path, cli: &clap::Command, check: bool) -> Result<Vec<String>, std::io::Error> {
    let files = [(CLI_FILE, cli_markdown(cli)), (CONFIG_FILE, config_markdown())];
    let mut stale = Vec::new();
    if !check {
        std::fs::create_dir_all(dir)?;
    }
    for (name, text) in files {
        let path = dir.join(name);
        if check {
            if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
                stale.push(path.display().to_string());
            }
        } else {
            hoiprior_datasets::write_atomic(&path, text.as_bytes()).map_err(std::io::Error::other)?;
        }
    }
    Ok(stale)
}
