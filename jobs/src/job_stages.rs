//! The hoiprior stages as job-engine [`Stage`]s: `ingest` → `transitions` → [`lift`] → `align` →
//! `propagate` → `export`. Each reads its inputs' artifact folders and writes its own (JSON
//! records, or the lift folder, or the prior HDF5 with its manifest row); the computation is the
//! same code as `hoi export` ([`crate::pipeline`]).

use crate::engine::{Stage, TaskCtx};
use crate::pipeline::{self, Hands, Objects, Propagated, Settings};
use hoiprior_schemas::prior::StageProvenance;
use hoiprior_schemas::transitions::Transition;
use std::collections::BTreeMap;
use std::path::Path;

/// Version of the `ingest` stage (the episode model's schema is part of it).
pub const INGEST_VERSION: &str = "1.0.0";

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    serde_json::from_slice(&bytes).map_err(|e| format!("{}: not a valid artifact: {e}", path.display()))
}

fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<(), String> {
    let bytes = serde_json::to_vec(v).map_err(|e| format!("{}: {e}", path.display()))?;
    std::fs::write(path, bytes).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

/// `ingest`: read the source into the episode model (unit and frame checks are the adapters'),
/// check its kind, and record its summary (`inspect.json`).
#[derive(Debug)]
pub struct Ingest {
    pub kind: String,
}

impl Stage for Ingest {
    fn name(&self) -> &'static str {
        "ingest"
    }
    fn version(&self) -> String {
        format!("{INGEST_VERSION}+schema.{}", hoiprior_schemas::SCHEMA_VERSION)
    }
    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "kind": self.kind })
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec![]
    }
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), String> {
        let kind = hoiprior_datasets::detect_source(ctx.source).map_err(|e| e.to_string())?;
        let k = kind.as_str();
        if self.kind != "auto" && k != self.kind && !(self.kind == "mcap" && k == "synthetic") {
            return Err(format!("{}: a {k} source, but the job reads {} inputs", ctx.source.display(), self.kind));
        }
        let loaded = ctx.episode()?;
        if loaded.episode.is_empty() {
            return Err(format!("{}: the episode has no frames", ctx.source.display()));
        }
        let report = hoiprior_datasets::inspect::summarize(loaded, ctx.source, kind);
        ctx.warnings.extend(report.warnings.iter().cloned());
        write_json(&ctx.out.join("inspect.json"), &report)
    }
}

/// `transitions`: the grasp-to-manipulation transitions (`transitions.json`).
#[derive(Debug)]
pub struct Transitions {
    pub settings: Settings,
}

impl Stage for Transitions {
    fn name(&self) -> &'static str {
        hoiprior_transitions::NAME
    }
    fn version(&self) -> String {
        hoiprior_transitions::VERSION.into()
    }
    fn config(&self) -> serde_json::Value {
        serde_json::to_value(&self.settings.transitions).expect("config serializes")
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["ingest"]
    }
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), String> {
        let (t, _) = pipeline::detect_transitions(ctx.source, ctx.episode()?, &self.settings).map_err(|e| e.to_string())?;
        write_json(&ctx.out.join("transitions.json"), &t)
    }
}

/// `lift`: the grasped objects at the detected transitions (a `hoi lift` folder).
#[derive(Debug)]
pub struct Lift {
    pub config: hoiprior_lift::Config,
}

impl Stage for Lift {
    fn name(&self) -> &'static str {
        hoiprior_lift::NAME
    }
    fn version(&self) -> String {
        hoiprior_lift::VERSION.into()
    }
    fn config(&self) -> serde_json::Value {
        serde_json::to_value(&self.config).expect("config serializes")
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["transitions"]
    }
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), String> {
        let t: Vec<Transition> = read_json(&ctx.input("transitions")?.join("transitions.json"))?;
        let loaded = ctx.episode()?;
        let (out, key) = hoiprior_lift::files::run_loaded(ctx.source, loaded, &self.config, t.iter().map(|t| (t.hand, t.frame)).collect())
            .map_err(|e| format!("{}: lift: {e}", ctx.source.display()))?;
        ctx.warnings.extend(out.warnings.iter().map(|w| format!("lift [{}]: {}", w.code, w.message)));
        hoiprior_lift::files::write(&ctx.out, loaded, &out, key).map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// `align`'s artifact (`align.json`).
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Aligned {
    output: hoiprior_align::Output,
    run_key: String,
}

/// `align`: the grasps (first per hand) aligned.
#[derive(Debug)]
pub struct Align {
    pub settings: Settings,
    /// Objects from `lift` (else the episode's own meshes and poses).
    pub lifted: bool,
}

impl Align {
    fn objects(&self) -> Objects {
        if self.lifted { Objects::Lifted(Default::default()) } else { Objects::Episode }
    }
}

impl Stage for Align {
    fn name(&self) -> &'static str {
        hoiprior_align::NAME
    }
    fn version(&self) -> String {
        hoiprior_align::VERSION.into()
    }
    fn config(&self) -> serde_json::Value {
        serde_json::json!({
            "align": pipeline::align_config(&self.settings, &self.objects()),
            "model": self.settings.model,
            "objects": if self.lifted { "lift" } else { "episode" },
        })
    }
    fn inputs(&self) -> Vec<&'static str> {
        if self.lifted { vec!["lift"] } else { vec!["transitions"] }
    }
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), String> {
        let loaded = ctx.episode()?;
        let (objects, transitions) = if self.lifted {
            (Objects::Lifted(ctx.input("lift")?.to_path_buf()), Vec::new())
        } else {
            (Objects::Episode, read_json::<Vec<Transition>>(&ctx.input("transitions")?.join("transitions.json"))?)
        };
        let e = |e: pipeline::PipelineError| e.to_string();
        let hands = Hands::load(&self.settings, ctx.source).map_err(e)?;
        let grasps = pipeline::select_grasps(ctx.source, loaded, &objects, &self.settings, &transitions).map_err(e)?;
        let (output, run_key) = pipeline::align_grasps(ctx.source, loaded, grasps, &objects, &self.settings, &hands).map_err(e)?;
        ctx.warnings.extend(output.warnings.iter().map(|w| format!("align [{}]: {}", w.code, w.message)));
        write_json(&ctx.out.join("align.json"), &Aligned { output, run_key })
    }
}

/// `propagate`: every aligned grasp through the episode (`propagate.json`).
#[derive(Debug)]
pub struct Propagate {
    pub settings: Settings,
}

impl Stage for Propagate {
    fn name(&self) -> &'static str {
        hoiprior_propagate::NAME
    }
    fn version(&self) -> String {
        hoiprior_propagate::VERSION.into()
    }
    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "propagate": pipeline::propagate_config(&self.settings), "model": self.settings.model })
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["align"]
    }
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), String> {
        let a: Aligned = read_json(&ctx.input("align")?.join("align.json"))?;
        let e = |e: pipeline::PipelineError| e.to_string();
        let hands = Hands::load(&self.settings, ctx.source).map_err(e)?;
        let p = pipeline::propagate_grasps(ctx.source, ctx.episode()?, &a.output, &self.settings, &hands).map_err(e)?;
        for g in &p {
            ctx.warnings.extend(g.output.warnings.iter().map(|w| format!("propagate [{}]: {}", w.code, w.message)));
        }
        write_json(&ctx.out.join("propagate.json"), &p)
    }
}

/// `export`: the prior episode (`prior.hdf5`), its manifest row (`row.json`) and the dataset
/// info it belongs in (`info.json`). Provenance names every stage's task key.
#[derive(Debug)]
pub struct Export {
    pub settings: Settings,
    pub lifted: bool,
}

impl Stage for Export {
    fn name(&self) -> &'static str {
        hoiprior_export::NAME
    }
    fn version(&self) -> String {
        hoiprior_export::VERSION.into()
    }
    fn config(&self) -> serde_json::Value {
        serde_json::json!({
            "export": self.settings.export,
            "model": self.settings.model,
            "contact_threshold_m": self.settings.propagate.metrics.contact_threshold_m,
        })
    }
    fn inputs(&self) -> Vec<&'static str> {
        let mut v = vec!["ingest", "transitions"];
        if self.lifted {
            v.push("lift");
        }
        v.extend(["align", "propagate"]);
        v
    }
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), String> {
        let p: Vec<Propagated> = read_json(&ctx.input("propagate")?.join("propagate.json"))?;
        let e = |e: pipeline::PipelineError| e.to_string();
        let hands = Hands::load(&self.settings, ctx.source).map_err(e)?;
        let versions = BTreeMap::from([
            ("ingest", INGEST_VERSION),
            ("transitions", hoiprior_transitions::VERSION),
            ("lift", hoiprior_lift::VERSION),
            ("align", hoiprior_align::VERSION),
            ("propagate", hoiprior_propagate::VERSION),
        ]);
        let stages: BTreeMap<String, StageProvenance> = ctx
            .input_keys
            .iter()
            .map(|(name, key)| {
                (name.clone(), StageProvenance { version: versions.get(name.as_str()).copied().unwrap_or("").into(), run_key: key.clone() })
            })
            .collect();
        let detected: Vec<Transition> = read_json(&ctx.input("transitions")?.join("transitions.json"))?;
        let (prior, info, warnings) =
            pipeline::export_prior(ctx.source, ctx.episode()?, &p, &self.settings, &hands, stages, Some(&detected)).map_err(e)?;
        ctx.warnings.extend(warnings);
        hoiprior_export::write(&prior, &ctx.out.join("prior.hdf5")).map_err(|e| e.to_string())?;
        write_json(&ctx.out.join("row.json"), &hoiprior_export::dataset::row_of(&prior, &self.settings.export))?;
        write_json(&ctx.out.join("info.json"), &info)
    }
}
