//! The hoiprior stages as job-engine stages: `ingest` → `transitions` → [`lift`] → `align` →
//! `propagate` → `export`.
//!
//! One generic adapter, [`Task`], turns a [`JobStage`] into an engine [`Stage`]: its name and
//! version come from the stage contract ([`hoiprior_core::stage::Stage`]), and its warnings go
//! through a [`Reporter`] into the task's structured warnings. A [`JobStage`] says only what is
//! particular to the job: the config that keys the task, the upstream artifacts it reads, and
//! the artifact it writes. The computation is the per-episode chain of [`crate::pipeline`], the
//! same code `hoi export` and Python run.

use crate::engine::{Stage, TaskCtx, TaskError};
use crate::pipeline::{self, Hands, Objects, Propagated, Settings, Upstream};
use hoiprior_core::stage::{Collect, Reporter, Stage as Contract};
use hoiprior_datasets::LoadedEpisode;
use hoiprior_datasets::ingest::{Ingest as IngestStage, IngestConfig, IngestInput};
use hoiprior_schemas::prior::StageProvenance;
use hoiprior_schemas::transitions::Transition;
use std::collections::BTreeMap;
use std::path::Path;

/// Version of the `ingest` stage as the job keys it (the episode model's schema is part of it).
pub fn ingest_version() -> String {
    format!("{}+schema.{}", hoiprior_datasets::ingest::VERSION, hoiprior_schemas::SCHEMA_VERSION)
}

/// What is particular to one stage in a job.
pub trait JobStage: Send + Sync + std::fmt::Debug {
    /// The pipeline stage the task runs (its name, version and `run`).
    type Contract: Contract;
    /// The version that keys the task (the stage's own, unless the job adds to it).
    fn version(&self) -> String {
        <Self::Contract as Contract>::VERSION.into()
    }
    /// The config the task key hashes.
    fn config(&self) -> serde_json::Value;
    /// Upstream stages whose artifacts it reads.
    fn inputs(&self) -> Vec<&'static str>;
    /// Read the inputs from `ctx`, run the stage through its contract, write the artifact into
    /// `ctx.out`; warnings go to `reporter`.
    fn execute(&self, ctx: &TaskCtx<'_>, reporter: &mut dyn Reporter) -> Result<(), TaskError>;
}

/// The generic adapter of a [`JobStage`] to the engine.
#[derive(Debug)]
pub struct Task<J>(pub J);

impl<J: JobStage> Stage for Task<J> {
    fn name(&self) -> &'static str {
        <J::Contract as Contract>::NAME
    }
    fn version(&self) -> String {
        self.0.version()
    }
    fn config(&self) -> serde_json::Value {
        self.0.config()
    }
    fn inputs(&self) -> Vec<&'static str> {
        self.0.inputs()
    }
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), TaskError> {
        let mut reporter = Collect::default();
        let r = self.0.execute(ctx, &mut reporter);
        ctx.warnings.extend(reporter.0);
        r
    }
}

/// The episode of the task's unit, loaded once for all its stages.
fn episode<'a>(ctx: &TaskCtx<'a>) -> Result<&'a LoadedEpisode, String> {
    let source = ctx.source;
    ctx.cache.get_or_init(|| hoiprior_datasets::load_episode(source).map_err(|e| e.to_string()))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    serde_json::from_slice(&bytes).map_err(|e| format!("{}: not a valid artifact: {e}", path.display()))
}

fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<(), String> {
    let bytes = serde_json::to_vec(v).map_err(|e| format!("{}: {e}", path.display()))?;
    std::fs::write(path, bytes).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

/// `ingest`: the summary of the source (`inspect.json`).
#[derive(Debug)]
pub struct Ingest {
    pub config: IngestConfig,
}

impl JobStage for Ingest {
    type Contract = IngestStage;
    fn version(&self) -> String {
        ingest_version()
    }
    fn config(&self) -> serde_json::Value {
        serde_json::to_value(&self.config).expect("config serializes")
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec![]
    }
    fn execute(&self, ctx: &TaskCtx<'_>, reporter: &mut dyn Reporter) -> Result<(), TaskError> {
        // The kind first: a source of the wrong kind fails before it is read.
        let kind = hoiprior_datasets::ingest::source_kind(&self.config, ctx.source)?;
        let loaded = episode(ctx)?;
        let report = IngestStage::run(&self.config, &mut IngestInput { source: ctx.source, kind, loaded }, reporter)?;
        Ok(write_json(&ctx.out.join("inspect.json"), &report)?)
    }
}

/// `transitions`: the grasp-to-manipulation transitions (`transitions.json`).
#[derive(Debug)]
pub struct Transitions {
    pub settings: Settings,
}

impl JobStage for Transitions {
    type Contract = hoiprior_transitions::Transitions;
    fn config(&self) -> serde_json::Value {
        serde_json::to_value(&self.settings.transitions).expect("config serializes")
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["ingest"]
    }
    fn execute(&self, ctx: &TaskCtx<'_>, reporter: &mut dyn Reporter) -> Result<(), TaskError> {
        let (t, _) = pipeline::detect_transitions(ctx.source, episode(ctx)?, &self.settings, reporter)?;
        Ok(write_json(&ctx.out.join("transitions.json"), &t)?)
    }
}

/// `lift`: the grasped objects at the detected transitions (a `hoi lift` folder).
#[derive(Debug)]
pub struct Lift {
    pub config: hoiprior_lift::Config,
}

impl JobStage for Lift {
    type Contract = hoiprior_lift::Lift;
    fn config(&self) -> serde_json::Value {
        serde_json::to_value(&self.config).expect("config serializes")
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["transitions"]
    }
    fn execute(&self, ctx: &TaskCtx<'_>, reporter: &mut dyn Reporter) -> Result<(), TaskError> {
        let t: Vec<Transition> = read_json(&ctx.input("transitions")?.join("transitions.json"))?;
        let loaded = episode(ctx)?;
        let at = t.iter().map(|t| (t.hand, t.frame)).collect();
        let (out, key) = pipeline::lift_episode(ctx.source, loaded, &self.config, Some(at), reporter)?;
        hoiprior_lift::files::write(&ctx.out, loaded, &out, key)?;
        Ok(())
    }
}

/// `align`'s artifact (`align.json`).
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Aligned {
    output: hoiprior_align::Output,
    run_key: String,
    /// The recorded object tracks' corrections (`--object episode`), by object: `propagate` and
    /// `export` read the episode with them applied.
    #[serde(default)]
    tracks: BTreeMap<String, hoiprior_align::track::TrackFit>,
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

impl JobStage for Align {
    type Contract = hoiprior_align::Align;
    fn config(&self) -> serde_json::Value {
        serde_json::json!({
            "align": pipeline::align_config(&self.settings, &self.objects()),
            "track": if self.lifted { None } else { Some(&self.settings.track) },
            "model": self.settings.model,
            "objects": if self.lifted { "lift" } else { "episode" },
        })
    }
    fn inputs(&self) -> Vec<&'static str> {
        if self.lifted { vec!["lift"] } else { vec!["transitions"] }
    }
    fn execute(&self, ctx: &TaskCtx<'_>, reporter: &mut dyn Reporter) -> Result<(), TaskError> {
        let loaded = episode(ctx)?;
        let (objects, transitions) = if self.lifted {
            (Objects::Lifted(ctx.input("lift")?.to_path_buf()), Vec::new())
        } else {
            (Objects::Episode, read_json::<Vec<Transition>>(&ctx.input("transitions")?.join("transitions.json"))?)
        };
        let hands = Hands::load(&self.settings, ctx.source)?;
        let (corrected, tracks) = if self.lifted {
            (loaded.clone(), BTreeMap::new())
        } else {
            pipeline::correct_tracks(ctx.source, loaded, &self.settings, &hands, reporter)?
        };
        let loaded = &corrected;
        let grasps = pipeline::select_grasps(ctx.source, loaded, &objects, &self.settings, &transitions)?;
        let (output, run_key) = pipeline::align_grasps(ctx.source, loaded, grasps, &objects, &self.settings, &hands, reporter)?;
        Ok(write_json(&ctx.out.join("align.json"), &Aligned { output, run_key, tracks })?)
    }
}

/// `propagate`: every aligned grasp through the episode (`propagate.json`).
#[derive(Debug)]
pub struct Propagate {
    pub settings: Settings,
}

impl JobStage for Propagate {
    type Contract = hoiprior_propagate::Propagate;
    fn config(&self) -> serde_json::Value {
        serde_json::json!({ "propagate": pipeline::propagate_config(&self.settings), "model": self.settings.model })
    }
    fn inputs(&self) -> Vec<&'static str> {
        vec!["align"]
    }
    fn execute(&self, ctx: &TaskCtx<'_>, reporter: &mut dyn Reporter) -> Result<(), TaskError> {
        let a: Aligned = read_json(&ctx.input("align")?.join("align.json"))?;
        let hands = Hands::load(&self.settings, ctx.source)?;
        let loaded = pipeline::apply_track_fits(episode(ctx)?, &a.tracks, &self.settings);
        let p = pipeline::propagate_grasps(ctx.source, &loaded, &a.output, &self.settings, &hands, reporter)?;
        Ok(write_json(&ctx.out.join("propagate.json"), &p)?)
    }
}

/// `export`: the prior episode (`prior.hdf5`), its manifest row (`row.json`) and the dataset
/// info it belongs in (`info.json`). Provenance names every stage's task key.
#[derive(Debug)]
pub struct Export {
    pub settings: Settings,
    pub lifted: bool,
}

impl JobStage for Export {
    type Contract = hoiprior_export::Export;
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
    fn execute(&self, ctx: &TaskCtx<'_>, reporter: &mut dyn Reporter) -> Result<(), TaskError> {
        let p: Vec<Propagated> = read_json(&ctx.input("propagate")?.join("propagate.json"))?;
        let hands = Hands::load(&self.settings, ctx.source)?;
        let versions = BTreeMap::from([
            ("ingest", hoiprior_datasets::ingest::VERSION),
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
        let a: Aligned = read_json(&ctx.input("align")?.join("align.json"))?;
        let loaded = pipeline::apply_track_fits(episode(ctx)?, &a.tracks, &self.settings);
        let (prior, info) = pipeline::export_prior(
            ctx.source,
            &loaded,
            &p,
            &self.settings,
            &hands,
            Upstream { stages, transitions: Some(&detected) },
            reporter,
        )?;
        hoiprior_datasets::prior::write(&prior, &ctx.out.join("prior.hdf5"))?;
        write_json(&ctx.out.join("row.json"), &hoiprior_datasets::prior::dataset::row_of(&prior, &self.settings.export))?;
        Ok(write_json(&ctx.out.join("info.json"), &info)?)
    }
}
