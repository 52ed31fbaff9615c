//! One episode from source to prior dataset: the grasps (transitions on the episode's own objects,
//! or a lift folder), `align`, `propagate` per grasping hand, `export`.

use hoiprior_align::GraspObject;
use hoiprior_core::hand::{HandModel, ModelSpec, SkinnedHand};
use hoiprior_core::stage::Stage as _;
use hoiprior_core::stage::{Collect, Reporter};
use hoiprior_datasets::prior::dataset::Added;
use hoiprior_datasets::{LoadedEpisode, load_episode, sha256_file};
use hoiprior_schemas::prior::{PropagateReport, Provenance, StageProvenance};
use hoiprior_schemas::stage::StageWarning;
use hoiprior_schemas::{SCHEMA_VERSION, Side, SourceKind};
use nalgebra::Isometry3;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where the grasped objects come from.
#[derive(Debug, Clone)]
pub enum Objects {
    /// The episode's own meshes and per-frame poses (HOT3D, GRAB, synthetic): at each hand's
    /// first transition (stage `transitions`), the object its fingertips are nearest.
    Episode,
    /// A `hoi lift` output folder: its lifted objects at their grasps.
    Lifted(PathBuf),
}

/// The align config for `objects` as the job's task key records it: for the episode's own
/// poses, [`hoiprior_align::config_for_source_poses`] (the run itself uses
/// [`align_config_for`], which also reads the source).
pub fn align_config(s: &Settings, objects: &Objects) -> hoiprior_align::Config {
    match objects {
        Objects::Episode => hoiprior_align::config_for_source_poses(&s.align),
        Objects::Lifted(_) => s.align.clone(),
    }
}

/// How far align trusts an episode's own object poses, by source
/// (`docs/decisions/0026-align-squeeze-and-opposition.md`): synthetic poses are exact, so the
/// object is pinned ([`hoiprior_align::config_for_source_poses`]) and the hand correction takes up
/// the tracking error; recorded poses (HOT3D, GRAB, MCAP) are trusted no more than a lifted
/// object: a recorded pose 1–2 cm off must be moved back onto the tracked hand, and a pinned
/// object moved it by 0.4–2.3 mm only, so the offset is free (the config as given).
pub fn align_config_for(cfg: &hoiprior_align::Config, objects: &Objects, source: SourceKind) -> hoiprior_align::Config {
    match (objects, source) {
        (Objects::Episode, SourceKind::Synthetic) => hoiprior_align::config_for_source_poses(cfg),
        _ => cfg.clone(),
    }
}

/// How far the pipeline trusts an episode's own object track against its tracked hands, by
/// source (`docs/decisions/0029-align-track-correction.md`): synthetic tracks are exact and
/// stay as they are; recorded ones (HOT3D, GRAB, MCAP) are corrected from the relation over
/// the held frames ([`hoiprior_align::track`]), the tracked hands being the reference.
pub fn track_config_for(cfg: &hoiprior_align::track::TrackConfig, source: SourceKind) -> hoiprior_align::track::TrackConfig {
    let mut c = cfg.clone();
    if source == SourceKind::Synthetic {
        c.enabled = false;
    }
    c
}

/// The episode with its own object tracks corrected (recorded sources, [`track_config_for`]):
/// each track moved by the offset fitted over the frames the hands hold it, and smoothed. Also
/// the fits, by object. Tracks without a mesh or with too few held frames stay as recorded.
pub fn correct_tracks(
    path: &Path,
    loaded: &LoadedEpisode,
    s: &Settings,
    hands: &Hands,
    reporter: &mut dyn Reporter,
) -> Result<(LoadedEpisode, BTreeMap<String, hoiprior_align::track::TrackFit>), PipelineError> {
    let cfg = track_config_for(&s.track, loaded.episode.meta.source);
    let mut fits = BTreeMap::new();
    if cfg.enabled {
        for (uid, mesh) in loaded.parse_meshes(path)? {
            let fit = hoiprior_align::track::fit_offset(&loaded.episode, &uid, &mesh, [&hands.left, &hands.right], &cfg)
                .map_err(|e| PipelineError::Input { path: path.into(), reason: format!("object {uid}: {e}") })?;
            if let Some(fit) = fit {
                reporter.report(hoiprior_align::track::fit_warning(&uid, &fit));
                fits.insert(uid, fit);
            }
        }
    }
    Ok((apply_track_fits(loaded, &fits, s), fits))
}

/// The episode with the tracks of `fits` moved by their offsets and smoothed
/// (`smooth_half_window_s` of [`Settings::track`]); the other tracks as they are.
pub fn apply_track_fits(loaded: &LoadedEpisode, fits: &BTreeMap<String, hoiprior_align::track::TrackFit>, s: &Settings) -> LoadedEpisode {
    let half = (s.track.smooth_half_window_s * loaded.episode.meta.fps).round() as usize;
    let mut out = loaded.clone();
    for (uid, fit) in fits {
        if let Some(track) = out.episode.object_poses.get_mut(uid) {
            *track = hoiprior_align::track::correct_track(track, &fit.offset, half);
        }
    }
    out
}

/// The grasps on the episode's own objects at `transitions`: at each, the object nearest the
/// hand's fingertips when one is within `max_contact_distance_m`.
pub fn episode_grasps(
    path: &Path,
    loaded: &LoadedEpisode,
    cfg: &hoiprior_align::Config,
    transitions: &[hoiprior_schemas::transitions::Transition],
) -> Result<Vec<GraspObject>, PipelineError> {
    let meshes = loaded.parse_meshes(path)?;
    if meshes.is_empty() {
        return Err(PipelineError::Input {
            path: path.into(),
            reason: "the episode has no object meshes: lift it first (`hoi lift`) and pass the lift folder with --object".into(),
        });
    }
    Ok(transitions
        .iter()
        .filter_map(|t| hoiprior_align::episode_grasp(&loaded.episode, &meshes, t.hand, t.frame, cfg.max_contact_distance_m))
        .collect())
}

/// `hoi align` and Python's `align`: for the episode's own objects, the grasps at the
/// transitions stage `transitions` detects (default config) with the source's trust
/// ([`align_config_for`]); a lift folder or a mesh file as [`hoiprior_align::files`] reads them.
pub fn align_files(
    path: &Path,
    src: &hoiprior_align::files::ObjectSource,
    model: &str,
    cfg: &hoiprior_align::Config,
    out: Option<&Path>,
) -> Result<hoiprior_schemas::align::AlignReport, PipelineError> {
    let err = |source| PipelineError::Align { path: path.into(), source };
    if !matches!(src, hoiprior_align::files::ObjectSource::Episode) {
        return hoiprior_align::files::align_files(path, src, model, cfg, out).map_err(err);
    }
    let loaded = load_episode(path)?;
    let (transitions, _) = detect_transitions(path, &loaded, &Settings::default(), &mut Collect::default())?;
    let grasps = episode_grasps(path, &loaded, cfg, &transitions)?;
    if grasps.is_empty() {
        return Err(PipelineError::Input {
            path: path.into(),
            reason: format!(
                "no grasp found: {} transitions detected, none with a fingertip within {:.0} mm of an object",
                transitions.len(),
                1e3 * cfg.max_contact_distance_m
            ),
        });
    }
    let acfg = align_config_for(cfg, &Objects::Episode, loaded.episode.meta.source);
    hoiprior_align::files::align_loaded(&loaded, grasps, model, &acfg, out).map_err(err)
}

/// Settings of every stage of the pipeline.
#[derive(Debug, Clone, Default)]
pub struct Settings {
    pub transitions: hoiprior_transitions::Config,
    pub align: hoiprior_align::Config,
    pub propagate: hoiprior_propagate::Config,
    pub export: hoiprior_export::Config,
    /// The correction of recorded object tracks (`--object episode`).
    pub track: hoiprior_align::track::TrackConfig,
    /// Hand model spec: `open` (also when empty), `mano:PATH.npz[,pca=N]`, `umetrack:PATH.json`.
    pub model: String,
}

/// The JSON config of the pipeline: one optional section per stage, each the stage's own config.
#[derive(Debug, Default, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ConfigSections {
    transitions: Option<serde_json::Value>,
    align: Option<serde_json::Value>,
    propagate: Option<serde_json::Value>,
    export: Option<serde_json::Value>,
    track: Option<serde_json::Value>,
}

impl Settings {
    /// Settings from a JSON config with optional sections `transitions`, `align`, `propagate`,
    /// `export` and `track` (unknown sections and fields refused), with hand model `model`.
    pub fn from_json(text: &str, model: &str) -> Result<Self, String> {
        let f: ConfigSections = serde_json::from_str(text).map_err(|e| {
            let what = if e.to_string().starts_with("unknown field") { "unknown section" } else { "not a config" };
            format!("{what} (sections transitions, align, propagate, export, track): {e}")
        })?;
        let mut s = Settings { model: model.to_string(), ..Settings::default() };
        if let Some(v) = f.transitions {
            s.transitions = serde_json::from_value(v).map_err(|e| format!("section transitions: {e}"))?;
        }
        if let Some(v) = f.align {
            s.align = hoiprior_align::config_from_json(&v.to_string()).map_err(|e| format!("section align: {e}"))?;
        }
        if let Some(v) = f.propagate {
            s.propagate = hoiprior_propagate::config_from_json(&v.to_string()).map_err(|e| format!("section propagate: {e}"))?;
        }
        if let Some(v) = f.track {
            s.track = serde_json::from_value(v).map_err(|e| format!("section track: {e}"))?;
        }
        if let Some(v) = f.export {
            s.export = hoiprior_export::config_from_json(&v.to_string()).map_err(|e| format!("section export: {e}"))?;
        }
        Ok(s)
    }

    /// The left and right hand models of [`Settings::model`]; `path` names the episode in errors.
    fn hand_models(&self, path: &Path) -> Result<(SkinnedHand, SkinnedHand), PipelineError> {
        let bad = |e: String| PipelineError::Input { path: path.into(), reason: format!("hand model: {e}") };
        let spec = ModelSpec::parse(if self.model.is_empty() { "open" } else { &self.model }).map_err(|e| bad(e.to_string()))?;
        Ok((spec.load(Side::Left).map_err(|e| bad(e.to_string()))?, spec.load(Side::Right).map_err(|e| bad(e.to_string()))?))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Dataset(#[from] hoiprior_datasets::DatasetError),
    #[error("{path}: transitions: {source}")]
    Transitions { path: PathBuf, source: hoiprior_transitions::Error },
    #[error("{path}: lift: {source}")]
    Lift { path: PathBuf, source: hoiprior_lift::LiftError },
    #[error("{path}: {source}")]
    Align { path: PathBuf, source: hoiprior_align::AlignError },
    #[error("{path}: {source}")]
    Propagate { path: PathBuf, source: hoiprior_propagate::PropagateError },
    #[error("{path}: {source}")]
    Export { path: PathBuf, source: hoiprior_export::ExportError },
    #[error("{path}: {reason}")]
    Input { path: PathBuf, reason: String },
}

/// What one episode gave.
#[derive(Debug, Clone)]
pub struct EpisodeResult {
    pub id: String,
    pub added: Added,
    pub reports: Vec<PropagateReport>,
    /// Every stage's warnings, structured.
    pub warnings: Vec<StageWarning>,
}

/// SHA-256 of a source: the file, or a folder's `metadata.json` (HOT3D clips).
pub fn source_hash(path: &Path) -> Result<String, PipelineError> {
    let p = if path.is_dir() { path.join("metadata.json") } else { path.to_path_buf() };
    Ok(sha256_file(&p)?)
}

/// The transitions of stage `transitions` on `loaded`, with the stage's run key.
pub fn detect_transitions(
    path: &Path,
    loaded: &LoadedEpisode,
    s: &Settings,
    reporter: &mut dyn Reporter,
) -> Result<(Vec<hoiprior_schemas::transitions::Transition>, String), PipelineError> {
    let mut input = hoiprior_transitions::Input::from_episode(&loaded.episode);
    let key = hoiprior_transitions::Transitions::run_key(&s.transitions, &input);
    let out = hoiprior_transitions::Transitions::run(&s.transitions, &mut input, reporter)
        .map_err(|source| PipelineError::Transitions { path: path.into(), source })?;
    Ok((out.transitions(), key))
}

/// Stage `lift` on the episode loaded from `path`: at `transitions`, or (none given) at every
/// transition stage `transitions` detects with its default config, by frame then hand. Returns
/// the output and its run key. `hoi lift`, Python and the job's `lift` stage run this.
pub fn lift_episode(
    path: &Path,
    loaded: &LoadedEpisode,
    cfg: &hoiprior_lift::Config,
    transitions: Option<Vec<(Side, usize)>>,
    reporter: &mut dyn Reporter,
) -> Result<(hoiprior_lift::Output, String), PipelineError> {
    let transitions = match transitions {
        Some(t) => t,
        None => {
            let s = Settings::default();
            let (t, _) = detect_transitions(path, loaded, &s, &mut Collect::default())?;
            t.iter().map(|t| (t.hand, t.frame)).collect()
        }
    };
    hoiprior_lift::files::run_loaded(path, loaded, cfg, transitions, reporter)
        .map_err(|source| PipelineError::Lift { path: path.into(), source })
}

/// The grasps to align: per hand its first one (by frame). For [`Objects::Episode`], the object
/// nearest the fingertips at each of `transitions`; for a lift folder, its lifted objects.
pub fn select_grasps(
    path: &Path,
    loaded: &LoadedEpisode,
    objects: &Objects,
    s: &Settings,
    transitions: &[hoiprior_schemas::transitions::Transition],
) -> Result<Vec<GraspObject>, PipelineError> {
    let mut all = match objects {
        Objects::Episode => episode_grasps(path, loaded, &s.align, transitions)?,
        Objects::Lifted(dir) => {
            hoiprior_align::files::grasps(&hoiprior_align::files::ObjectSource::Lifted(dir.clone()), loaded, path, &s.align)
                .map_err(|source| PipelineError::Align { path: path.into(), source })?
        }
    };
    all.sort_by_key(|g| (g.hand, g.frame));
    let mut seen = std::collections::BTreeSet::new();
    all.retain(|g| seen.insert(g.hand));
    if all.is_empty() {
        return Err(PipelineError::Input {
            path: path.into(),
            reason: "no grasp found (no transition near an object): nothing to export".into(),
        });
    }
    Ok(all)
}

/// Hand models of both sides.
#[derive(Debug)]
pub struct Hands {
    pub left: SkinnedHand,
    pub right: SkinnedHand,
}

impl Hands {
    pub fn load(s: &Settings, path: &Path) -> Result<Hands, PipelineError> {
        let (left, right) = s.hand_models(path)?;
        Ok(Hands { left, right })
    }

    fn of(&self, side: Side) -> &dyn HandModel {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

/// Stage `align` on `grasps`, with its run key. On the episode's own objects the object is
/// pinned where the source's poses are exact (synthetic) or its tracks were corrected
/// ([`track_config_for`]); elsewhere as [`align_config_for`] says.
pub fn align_grasps(
    path: &Path,
    loaded: &LoadedEpisode,
    grasps: Vec<GraspObject>,
    objects: &Objects,
    s: &Settings,
    hands: &Hands,
    reporter: &mut dyn Reporter,
) -> Result<(hoiprior_align::Output, String), PipelineError> {
    let mut input = hoiprior_align::Input::skinned(&loaded.episode, &hands.left, &hands.right, grasps);
    let source = loaded.episode.meta.source;
    // A recorded track the pipeline corrects over the held frames is trusted as a synthetic one
    // is: the object pinned, the hand correction taking the rest (decision 0029).
    let acfg = if matches!(objects, Objects::Episode) && track_config_for(&s.track, source).enabled {
        hoiprior_align::config_for_source_poses(&s.align)
    } else {
        align_config_for(&s.align, objects, source)
    };
    let key = hoiprior_align::Align::run_key(&acfg, &input);
    let aligned =
        hoiprior_align::Align::run(&acfg, &mut input, reporter).map_err(|source| PipelineError::Align { path: path.into(), source })?;
    Ok((aligned, key))
}

/// One grasp carried through the episode by stage `propagate`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Propagated {
    pub grasp: hoiprior_datasets::prior::AlignedGrasp,
    pub output: hoiprior_propagate::Output,
    pub report: PropagateReport,
    pub run_key: String,
    /// `align`'s metrics at the transition, before and after alignment.
    #[serde(default)]
    pub align_metrics: Option<(hoiprior_core::metrics::HandObjectMetrics, hoiprior_core::metrics::HandObjectMetrics)>,
}

/// The propagate config the pipeline runs: the export's grasp window for both stages.
pub fn propagate_config(s: &Settings) -> hoiprior_propagate::Config {
    hoiprior_propagate::Config { window_frames: s.export.window_frames, ..s.propagate.clone() }
}

/// Stage `propagate` on every aligned grasp of `aligned`.
pub fn propagate_grasps(
    path: &Path,
    loaded: &LoadedEpisode,
    aligned: &hoiprior_align::Output,
    s: &Settings,
    hands: &Hands,
    reporter: &mut dyn Reporter,
) -> Result<Vec<Propagated>, PipelineError> {
    let ep = &loaded.episode;
    let pcfg = propagate_config(s);
    let mut propagated = Vec::new();
    for (g, r) in aligned.grasps.iter().filter(|(_, r)| r.aligned) {
        let grasp = hoiprior_align::aligned_grasp(g, r);
        let mut pin = hoiprior_propagate::Input { episode: ep, model: hands.of(g.hand), grasp: grasp.clone() };
        let key = hoiprior_propagate::Propagate::run_key(&pcfg, &pin);
        let output = hoiprior_propagate::Propagate::run(&pcfg, &mut pin, reporter)
            .map_err(|source| PipelineError::Propagate { path: path.into(), source })?;
        let report = hoiprior_propagate::report(&output, ep, &pcfg, key.clone());
        propagated.push(Propagated { grasp, output, report, run_key: key, align_metrics: Some((r.before.clone(), r.after.clone())) });
    }
    if propagated.is_empty() {
        return Err(PipelineError::Input {
            path: path.into(),
            reason: "no grasp could be aligned (no contact possible): nothing to export".into(),
        });
    }
    Ok(propagated)
}

/// Root attribute of a prior file listing every transition `transitions` detected
/// (`[{"hand", "frame", ...}]`, JSON), also those not exported (only each hand's first is).
pub const TRANSITIONS_ATTR: &str = "hoi_transitions";

/// What stage `export` records of the stages before it.
#[derive(Debug, Clone, Default)]
pub struct Upstream<'a> {
    /// Their provenance (version and run or task key) by stage name; export adds its own.
    pub stages: BTreeMap<String, StageProvenance>,
    /// The transitions `transitions` detected, when known: kept in the [`TRANSITIONS_ATTR`]
    /// attribute (only each hand's first is exported).
    pub transitions: Option<&'a [hoiprior_schemas::transitions::Transition]>,
}

/// Stage `export`: the prior file's contents from the propagated grasps.
pub fn export_prior(
    path: &Path,
    loaded: &LoadedEpisode,
    propagated: &[Propagated],
    s: &Settings,
    hands: &Hands,
    upstream: Upstream<'_>,
    reporter: &mut dyn Reporter,
) -> Result<(hoiprior_datasets::prior::PriorEpisode, hoiprior_schemas::prior::PriorInfo), PipelineError> {
    let ep = &loaded.episode;
    let name_of = |uid: &str| ep.meta.objects.iter().find(|o| o.uid == uid).map(|o| o.name.clone()).unwrap_or_else(|| uid.to_string());
    let grasp_inputs: Vec<hoiprior_export::GraspInput<'_>> = propagated
        .iter()
        .map(|p| hoiprior_export::GraspInput {
            propagated: &p.output,
            report: p.report.clone(),
            mesh: &p.grasp.mesh,
            object_name: name_of(&p.grasp.uid),
            align_offset_m: p.grasp.offset,
            align_metrics: p.align_metrics.clone(),
        })
        .collect();
    let mut provenance = Provenance {
        source_path: path.display().to_string(),
        source_sha256: source_hash(path)?,
        schema_version: SCHEMA_VERSION.to_string(),
        hoiprior_version: env!("CARGO_PKG_VERSION").to_string(),
        stages: BTreeMap::new(),
    };
    let xin = hoiprior_export::Input {
        episode: ep,
        left: &hands.left,
        right: &hands.right,
        grasps: grasp_inputs,
        provenance: provenance.clone(),
    };
    let Upstream { mut stages, transitions } = upstream;
    let export_key = hoiprior_export::Export::run_key(&s.export, &xin);
    stages.insert(hoiprior_export::NAME.into(), StageProvenance { version: hoiprior_export::VERSION.into(), run_key: export_key });
    provenance.stages = stages;
    let mut xin = hoiprior_export::Input { provenance, ..xin };
    let mut prior = hoiprior_export::Export::run(&s.export, &mut xin, reporter)
        .map_err(|source| PipelineError::Export { path: path.into(), source })?;
    if let Some(t) = transitions {
        prior.attrs.insert(TRANSITIONS_ATTR.into(), serde_json::to_string(t).expect("transitions serialize"));
    }
    let info = hoiprior_datasets::prior::dataset::info(&s.export, &hands.right, s.propagate.metrics.contact_threshold_m);
    Ok((prior, info))
}

/// A built prior (nothing written yet).
#[derive(Debug, Clone)]
pub struct Built {
    pub prior: hoiprior_datasets::prior::PriorEpisode,
    pub info: hoiprior_schemas::prior::PriorInfo,
    pub reports: Vec<PropagateReport>,
    pub warnings: Vec<StageWarning>,
}

/// Run the pipeline on the episode at `path` and add it to the dataset at `root`.
pub fn prior_episode(path: &Path, objects: &Objects, s: &Settings, root: &Path) -> Result<EpisodeResult, PipelineError> {
    let loaded = load_episode(path)?;
    let b = build_prior(path, &loaded, objects, s)?;
    let added = hoiprior_datasets::prior::dataset::add(root, &b.prior, &s.export, &b.info)
        .map_err(|source| PipelineError::Export { path: path.into(), source: source.into() })?;
    Ok(EpisodeResult { id: b.prior.id.clone(), added, reports: b.reports, warnings: b.warnings })
}

/// The stages on an episode already loaded from `path`: the prior file's contents.
pub fn build_prior(path: &Path, loaded: &LoadedEpisode, objects: &Objects, s: &Settings) -> Result<Built, PipelineError> {
    let hands = Hands::load(s, path)?;
    let mut rep = Collect::default();
    let corrected;
    let loaded = match objects {
        Objects::Episode => {
            corrected = correct_tracks(path, loaded, s, &hands, &mut rep)?.0;
            &corrected
        }
        Objects::Lifted(_) => loaded,
    };
    let mut stages = BTreeMap::new();
    let transitions = match objects {
        Objects::Episode => {
            let (t, key) = detect_transitions(path, loaded, s, &mut rep)?;
            stages
                .insert(hoiprior_transitions::NAME.into(), StageProvenance { version: hoiprior_transitions::VERSION.into(), run_key: key });
            t
        }
        Objects::Lifted(dir) => {
            if let Ok(r) = std::fs::read_to_string(dir.join("summary.json"))
                .map_err(|e| e.to_string())
                .and_then(|t| serde_json::from_str::<hoiprior_schemas::lift::LiftReport>(&t).map_err(|e| e.to_string()))
            {
                stages.insert("lift".into(), StageProvenance { version: r.stage_version, run_key: r.run_key });
            }
            Vec::new()
        }
    };
    let grasps = select_grasps(path, loaded, objects, s, &transitions)?;
    let (aligned, align_key) = align_grasps(path, loaded, grasps, objects, s, &hands, &mut rep)?;
    stages.insert(hoiprior_align::NAME.into(), StageProvenance { version: hoiprior_align::VERSION.into(), run_key: align_key });
    let propagated = propagate_grasps(path, loaded, &aligned, s, &hands, &mut rep)?;
    let keys: Vec<String> = propagated.iter().map(|p| p.run_key.clone()).collect();
    stages.insert(
        hoiprior_propagate::NAME.into(),
        StageProvenance { version: hoiprior_propagate::VERSION.into(), run_key: hoiprior_core::stage::RunKey::combine(&keys) },
    );
    let detected = matches!(objects, Objects::Episode).then_some(transitions.as_slice());
    let (prior, info) = export_prior(path, loaded, &propagated, s, &hands, Upstream { stages, transitions: detected }, &mut rep)?;
    Ok(Built { prior, info, reports: propagated.into_iter().map(|p| p.report).collect(), warnings: rep.0 })
}

/// Propagation of one synthetic episode against its truth: the true grasp (the episode's object
/// at its pose at the true transition) aligned, propagated with the object riding on the hand
/// (the source's poses are not used), and scored ([`hoiprior_propagate::eval::score`]).
pub fn propagate_truth(
    path: &Path,
    loaded: &LoadedEpisode,
    truth: &hoiprior_datasets::synth::Truth,
    s: &Settings,
) -> Result<(hoiprior_propagate::eval::Score, PropagateReport), PipelineError> {
    let ep = &loaded.episode;
    let bad = |reason: String| PipelineError::Input { path: path.into(), reason };
    let frame = *truth.transitions.get("right").and_then(|v| v.first()).ok_or_else(|| bad("truth has no right-hand transition".into()))?;
    let release = *truth.releases.get("right").and_then(|v| v.first()).ok_or_else(|| bad("truth has no right-hand release".into()))?;
    let meshes = loaded.parse_meshes(path)?;
    let g = hoiprior_align::episode_grasp(ep, &meshes, Side::Right, frame, s.align.max_contact_distance_m)
        .ok_or_else(|| bad(format!("no object near the right hand at the true transition {frame}")))?;
    let (left, right) = s.hand_models(path)?;
    let mut input = hoiprior_align::Input::skinned(ep, &left, &right, vec![g]);
    let aligned =
        hoiprior_align::Align::run(&align_config_for(&s.align, &Objects::Episode, ep.meta.source), &mut input, &mut Collect::default())
            .map_err(|source| PipelineError::Align { path: path.into(), source })?;
    let (g, r) = aligned.grasps.first().ok_or_else(|| bad("the grasp was not aligned (hand not tracked)".into()))?;
    let grasp = hoiprior_align::aligned_grasp(g, r);
    let cfg = hoiprior_propagate::Config { object_motion: hoiprior_propagate::ObjectMotion::Hand, ..s.propagate.clone() };
    let mut pin = hoiprior_propagate::Input { episode: ep, model: &right, grasp };
    let key = hoiprior_propagate::Propagate::run_key(&cfg, &pin);
    let out = hoiprior_propagate::Propagate::run(&cfg, &mut pin, &mut Collect::default())
        .map_err(|source| PipelineError::Propagate { path: path.into(), source })?;
    let poses: Vec<Isometry3<f64>> = truth
        .object_poses
        .get(&truth.target)
        .ok_or_else(|| bad(format!("truth has no poses of {}", truth.target)))?
        .iter()
        .map(hoiprior_core::frames::iso_from_pose)
        .collect();
    let (lo, hi) = g.mesh.bbox().ok_or_else(|| bad("empty object mesh".into()))?;
    let centre = (nalgebra::Vector3::from(lo) + nalgebra::Vector3::from(hi)) / 2.0;
    let mut score = hoiprior_propagate::eval::score(&out, &poses, release, &truth.contact_fingerpads, centre);
    // The reference: how deep the true hand itself goes into the true object over the same
    // approach frames (a generator that passed the hand through the object would show here).
    let solid = hoiprior_core::metrics::Solid::new(&g.mesh, Isometry3::identity()).map_err(|e| bad(format!("object mesh: {e}")))?;
    let true_hand = truth.hand_poses.get("right").ok_or_else(|| bad("truth has no right-hand poses".into()))?;
    let mut deepest = 0.0f64;
    for f in out.window_start..frame.min(true_hand.len()).min(poses.len()) {
        let inv = poses[f].inverse();
        let verts: Vec<nalgebra::Vector3<f64>> =
            right.vertices(&true_hand[f].pose()).iter().map(|v| (inv * nalgebra::Point3::from(*v)).coords).collect();
        let m = hoiprior_core::metrics::hand_object(&verts, right.faces(), right.fingerpads(), &solid, &cfg.metrics)
            .map_err(|e| bad(format!("true hand: {e}")))?;
        deepest = deepest.max(m.penetration_depth_m);
    }
    score.true_approach_penetration_cm = 100.0 * deepest;
    Ok((score, hoiprior_propagate::report(&out, ep, &cfg, key)))
}

#[cfg(test)]
#[path = "pipeline_window_tests.rs"]
mod window_tests;
