//! # hoi — the hoiprior command line
//!
//! `hoi inspect`, `hoi convert` and `hoi demo` over every supported episode source (EgoDex
//! `.hdf5`, HOT3D clip folders, flattened GRAB `.npz`, our `.mcap`). Later stages and jobs add
//! their subcommands here. Progress bars go to stderr on a terminal and stay quiet when piped.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use hoiprior_datasets::{detect_source, fixtures, inspect, load_episode, mcap_io};
use hoiprior_schemas::InspectReport;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Duration;

mod align_cmd;
mod export_cmd;
mod gen_cmd;
mod lift_cmd;
mod qa_cmd;
mod run_cmd;
mod transitions_cmd;

#[derive(Parser, Debug)]
#[command(name = "hoi", version, about = "hoiprior: aligned hand-object interaction priors from egocentric recordings")]
struct Cli {
    /// More log output (repeat for more).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Summarize an episode source: kind, frames, fps, hands, camera, objects, warnings.
    Inspect {
        /// EgoDex `.hdf5`, HOT3D clip folder, flattened GRAB `.npz`, or `.mcap`.
        path: PathBuf,
        /// Print one JSON object (keys: source, frames, fps, hands.{left,right}.valid_frames, objects, warnings, ...).
        #[arg(long)]
        json: bool,
    },
    /// Convert any supported source into our canonical MCAP recording.
    Convert {
        /// EgoDex `.hdf5`, HOT3D clip folder, flattened GRAB `.npz`, or `.mcap`.
        path: PathBuf,
        /// Output `.mcap` file (written to a temporary file, then renamed into place).
        #[arg(long, short)]
        out: PathBuf,
        /// Replace an existing output file.
        #[arg(long)]
        force: bool,
    },
    /// Generate synthetic episodes with ground truth: `DIR/<id>.mcap` (tracks, poses, meshes and
    /// ray-cast RGB / depth / instance-mask PNGs) and `DIR/<id>.truth.json`.
    Synth {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Number of episodes.
        #[arg(long, default_value_t = 4)]
        episodes: usize,
        /// Seed: the same seed gives the same episodes on any machine.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Frames per episode (raised to what the script needs, about 4.6 s).
        #[arg(long, default_value_t = 150)]
        frames_per_episode: usize,
        /// Frame rate (Hz).
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Skip ray-casting images (tracks, poses and truth only; much faster).
        #[arg(long)]
        no_render: bool,
        /// Keypoint jitter, standard deviation in millimetres.
        #[arg(long, default_value_t = 2.0)]
        jitter_mm: f64,
        /// Scale range `LO,HI` of the grasped object against its kind as built, drawn per
        /// episode (`1,1`: objects as built; the grasps hold from 0.95 to 1.25).
        #[arg(long, default_value = "1,1")]
        size_range: String,
        /// Rendered image size `WxH`.
        #[arg(long, default_value = "320x240")]
        size: String,
        /// `mcap` (canonical recordings) or `egodex` (`DIR/synthetic/<n>.hdf5` + `<n>.mp4`,
        /// ARKit joint names, y-up world; needs the `ffmpeg` command for the MP4).
        #[arg(long, default_value = "mcap")]
        format: String,
        /// With `--format egodex`: write a deliberate mistake for negative tests: `mm`
        /// (millimetres) or `frame` (z-up world written as ARKit's y-up).
        #[arg(long)]
        mistake: Option<String>,
    },
    /// Detect grasp-to-manipulation transitions per hand (stage `transitions`).
    Transitions {
        /// Any supported episode source.
        path: PathBuf,
        /// `default` (scored on finger closure, approach and carry; cleaned tracks) or `paper`
        /// (FlowHOI's heuristic: speed minima with a direction or orientation change).
        #[arg(long, default_value = "default")]
        mode: String,
        /// Print one JSON object (key `transitions`: list of {hand, frame, timestamp_ns, score, features}).
        #[arg(long)]
        json: bool,
        /// Write an SVG of wrist speed and finger aperture over time with the transitions.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// Lift the grasped object at each transition (stage `lift`): mask, metric depth, mesh and
    /// world pose; writes `DIR/summary.json`, `<hand>-<frame>-<uid>.mesh.ply` (object frame),
    /// `.points.ply` (fused points, world) and the masks as PNGs.
    Lift {
        /// An episode with pixels: `.mcap` with images (e.g. from `hoi synth`), or EgoDex
        /// `.hdf5` with its `.mp4`.
        path: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        opts: LiftArgs,
        /// Lift only this transition frame (default: the transitions the `transitions` stage detects).
        #[arg(long)]
        frame: Option<usize>,
        /// Hand of `--frame`.
        #[arg(long, default_value = "right")]
        hand: String,
        /// Print the summary as JSON (keys: objects[].{mesh, T_world_from_object, quality, method}, warnings).
        #[arg(long)]
        json: bool,
    },
    /// Align hand and object at each grasp (stage `align`): IK fit, then the object's offset
    /// and a hand pose correction so the fingerpads touch without deep penetration.
    Align {
        /// The episode (any supported source).
        path: PathBuf,
        /// A `hoi lift` output folder, a mesh file (PLY/OBJ/GLB, object frame) with `--pose`, or
        /// `episode`: the episode's own object meshes and poses, every frame a hand touches one.
        #[arg(long)]
        object: PathBuf,
        /// With a mesh file: `T_world_from_object` as `x,y,z,qw,qx,qy,qz` (m).
        #[arg(long)]
        pose: Option<String>,
        /// With a mesh file: the grasp frame.
        #[arg(long)]
        frame: Option<usize>,
        /// With a mesh file: the grasping hand.
        #[arg(long, default_value = "right")]
        hand: String,
        /// Hand model: `open` (default), `mano:PATH.npz[,pca=N]` or `umetrack:PATH.json`.
        #[arg(long, default_value = "open")]
        model: String,
        /// JSON config of the stage (every field optional; see the README).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Also write `DIR/summary.json`.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the report as JSON (grasps[].{before, after, object_offset_m, iterations}).
        #[arg(long)]
        json: bool,
    },
    /// Build the prior of one episode and add it to a prior dataset: transitions, align,
    /// propagate (the grasp carried back through the approach, the object along with the hand),
    /// export (`DATASET/task/N.hdf5`, `manifest.jsonl`, `meta/info.json`).
    Export {
        /// The episode (any supported source).
        path: PathBuf,
        /// The dataset folder (created; an existing one gets this episode added or replaced).
        #[arg(long)]
        out: PathBuf,
        /// `episode` (the episode's own object meshes and poses, at each hand's first transition)
        /// or a `hoi lift` output folder.
        #[arg(long, default_value = "episode")]
        object: PathBuf,
        /// Hand model: `open` (default), `mano:PATH.npz[,pca=N]` or `umetrack:PATH.json`.
        #[arg(long, default_value = "open")]
        model: String,
        /// Grasp-window length in frames (default 50, FlowHOI's).
        #[arg(long)]
        window: Option<usize>,
        /// JSON config with optional sections `transitions`, `align`, `propagate`, `export`.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the manifest row and the propagate reports as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run a job (TOML): every stale (episode, stage) task, bad episodes quarantined, the prior
    /// dataset published. Exit code 0: all ok; 3: some episodes quarantined; 2: fatal error.
    Run {
        #[command(flatten)]
        args: run_cmd::RunArgs,
    },
    /// The QA report of a prior dataset: index.html (offline), report.json, a page per episode;
    /// exit code 4 when a `--fail-on` gate fails.
    Qa {
        #[command(flatten)]
        args: qa_cmd::QaArgs,
    },
    /// Train grasp generators on a prior dataset (FlowHOI flow matching, the DDPM baseline,
    /// SNS-Grasp with its intent recognizer): checkpoint folder with safetensors, the config, the
    /// dataset hash and the loss curves; resumes from the last checkpoint.
    Train {
        #[command(flatten)]
        args: gen_cmd::TrainArgs,
    },
    /// Validate a checkpoint's models on a split: penetration, intersection volume, contact,
    /// simulation displacement and success, diversity, intent accuracy, time per sample.
    Validate {
        #[command(flatten)]
        args: gen_cmd::ValidateArgs,
    },
    /// Sample grasps for an object mesh and an instruction into an MCAP recording (Foxglove).
    Sample {
        #[command(flatten)]
        args: gen_cmd::SampleArgs,
    },
    /// Re-run only the episodes whose tasks failed last time (`--failed`).
    Retry {
        /// Required: retry the failed episodes.
        #[arg(long, required = true)]
        failed: bool,
        #[command(flatten)]
        args: run_cmd::RunArgs,
    },
    /// Show what `hoi run` would do and why (new, input changed, config changed, code version
    /// changed, previously failed, ...), running nothing.
    Plan {
        /// The job file (TOML).
        job: PathBuf,
        /// Plan `hoi retry --failed` instead.
        #[arg(long)]
        failed: bool,
        #[arg(long)]
        json: bool,
    },
    /// A run's status from the catalog (default: the latest run).
    Status {
        /// Run id (from `hoi run`).
        run: Option<String>,
        /// The job whose store to read.
        #[arg(long)]
        job: Option<PathBuf>,
        /// The artifact store folder.
        #[arg(long)]
        store: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Drop artifacts no job's latest results refer to.
    Gc {
        #[arg(long)]
        job: Option<PathBuf>,
        #[arg(long)]
        store: Option<PathBuf>,
        /// Only report what would be removed.
        #[arg(long)]
        dry_run: bool,
        #[arg(long)]
        json: bool,
    },
    /// Score a stage against ground truth (`<id>.truth.json` files from `hoi synth`).
    Eval {
        #[command(subcommand)]
        what: EvalWhat,
    },
    /// Fit a hand model to an episode's tracked keypoints (IK) and report the fit per hand.
    Ik {
        /// Any supported episode source.
        path: PathBuf,
        /// `open` (default), `mano:PATH.npz[,pca=N][,flat=false]` or `umetrack:PATH.json`.
        #[arg(long, default_value = "open")]
        model: String,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Write the generated references (`docs/reference/cli.md`, `docs/reference/config.md`);
    /// `--check` fails when they are stale.
    #[command(hide = true)]
    Reference {
        #[arg(long, default_value = "docs/reference")]
        out: PathBuf,
        #[arg(long)]
        check: bool,
    },
    /// Run the demo on embedded data: generate EgoDex- and GRAB-layout episodes and two synthetic
    /// episodes, convert them (and the HOT3D sample clips when `../shared/data/hot3d` is present)
    /// to MCAP, inspect all, and fit the open hand to every tracked hand.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "demo-out")]
        out: PathBuf,
        /// Folder holding HOT3D clips (`Quest3/*`, `Aria/*`); skipped when absent.
        #[arg(long, default_value = "../shared/data/hot3d")]
        hot3d: PathBuf,
    },
}

/// Provider and config options of the lift stage.
#[derive(clap::Args, Debug, Clone)]
struct LiftArgs {
    /// JSON config of the stage (every field optional; see the README).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Depth provider: auto, channel, mvs, or python:module:function.
    #[arg(long)]
    depth: Option<String>,
    /// Mask provider: default, or python:module:function.
    #[arg(long)]
    mask: Option<String>,
    /// Mesh provider: auto (catalog mesh when one fits, else TSDF), tsdf, catalog, or python:module:function.
    #[arg(long)]
    mesh: Option<String>,
    /// Shape prior of the TSDF path: auto, revolve, extrude, none.
    #[arg(long)]
    completion: Option<String>,
}

impl LiftArgs {
    fn opts(&self, frame: Option<usize>, hand: &str) -> Result<lift_cmd::LiftOpts> {
        let hand = match hand {
            "left" => hoiprior_schemas::Side::Left,
            "right" => hoiprior_schemas::Side::Right,
            other => anyhow::bail!("--hand {other:?}: expected left or right"),
        };
        Ok(lift_cmd::LiftOpts {
            config: self.config.clone(),
            depth: self.depth.clone(),
            mask: self.mask.clone(),
            mesh: self.mesh.clone(),
            completion: self.completion.clone(),
            frame,
            hand,
        })
    }
}

#[derive(Subcommand, Debug)]
enum EvalWhat {
    /// Propagation on every episode of DIR with truth: the true grasp aligned, then the object
    /// carried on the hand's tracked motion; object pose error through manipulation, approach
    /// penetration, contacts at the transition, release frame.
    Propagate {
        dir: PathBuf,
        /// JSON config with optional sections `align`, `propagate`.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Alignment on every episode of DIR with truth: the true object moved by a seeded offset,
    /// the hand fitted to the tracked keypoints with articulation noise added; before/after
    /// metrics and the recovered offset.
    Align {
        dir: PathBuf,
        /// Largest object offset (mm); each grasp gets a seeded one of 30–100 % of it.
        #[arg(long, default_value_t = 30.0)]
        max_offset_mm: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Articulation noise added to the IK fit per joint axis (radians, standard deviation).
        #[arg(long, default_value_t = hoiprior_jobs::eval::align::POSE_NOISE_RAD)]
        pose_noise_rad: f64,
        /// Start from the true hand pose, not the IK fit of the tracked keypoints with noise:
        /// the solver's own floor (no tracking, IK or pose error).
        #[arg(long, conflicts_with = "pose_noise_rad")]
        true_hand: bool,
        /// JSON config of the stage.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Shape and pose accuracy of `lift` on every episode of DIR with truth (at the true
    /// transition, against the true mesh at its true pose).
    Lift {
        dir: PathBuf,
        #[command(flatten)]
        opts: LiftArgs,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Precision, recall and F1 of transition detection on every episode of DIR with truth.
    Transitions {
        dir: PathBuf,
        /// `paper`, `default` or `both`.
        #[arg(long, default_value = "both")]
        mode: String,
        /// A detection within this many frames of the true transition is correct (as is one
        /// inside the grasp dwell).
        #[arg(long, default_value_t = 5)]
        tolerance: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// Write `bytes` to a temporary file beside `path`, then rename it into place, so a reader
/// never sees a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(hoiprior_datasets::write_atomic(path, bytes)?)
}

fn spinner(msg: String) -> ProgressBar {
    let pb = if std::io::stderr().is_terminal() { ProgressBar::new_spinner() } else { ProgressBar::hidden() };
    pb.set_style(ProgressStyle::with_template("{spinner} {msg} [{elapsed}]").expect("valid template"));
    pb.set_message(msg);
    pb.enable_steady_tick(Duration::from_millis(100));
    pb
}

fn print_report(r: &InspectReport) {
    println!("{}  ({} via {})", r.id, r.origin.as_str(), r.source.as_str());
    println!("  path:        {}", r.path);
    println!("  frames:      {} at {:.2} fps, {:.2} s", r.frames, r.fps, r.duration_s);
    println!("  world frame: z up, metres (source up {}, {}) — {}", r.source_frame.up_axis, r.source_frame.units, r.source_frame.note);
    if let Some(i) = &r.instruction {
        println!("  instruction: {i}");
    }
    println!("  hands ({}):", r.hand_source);
    for (side, h) in &r.hands {
        let conf = h.mean_confidence.map(|c| format!("{c:.2}")).unwrap_or_else(|| "-".into());
        println!("    {side:<5}  valid {:>6}  complete {:>6}  mean confidence {conf}", h.valid_frames, h.complete_frames);
    }
    match &r.camera {
        Some(c) => {
            println!("  camera:      {} posed frames, {} image frames", c.posed_frames, c.image_frames);
            for k in &c.calibrations {
                println!(
                    "    {:<10} {:<18} {:?} {}×{}  f=({:.1}, {:.1}) c=({:.1}, {:.1})",
                    k.id, k.label, k.model, k.width, k.height, k.fx, k.fy, k.cx, k.cy
                );
            }
        }
        None => println!("  camera:      none"),
    }
    println!("  objects:     {}", r.objects.len());
    for o in &r.objects {
        let mesh = match (&o.mesh, &o.mesh_missing_reason) {
            (Some(m), _) => format!("mesh {} v / {} tri{}", m.vertices, m.triangles, if m.watertight { ", watertight" } else { ", open" }),
            (None, Some(r)) => format!("no mesh: {r}"),
            (None, None) => "no mesh".into(),
        };
        println!("    {:<16} {:<14} {:>5} posed frames, {mesh}", o.uid, o.name, o.posed_frames);
    }
    if r.warnings.is_empty() {
        println!("  warnings:    none");
    } else {
        println!("  warnings:");
        for w in &r.warnings {
            println!("    - {w}");
        }
    }
}

fn convert(path: &Path, out: &Path, force: bool) -> Result<(hoiprior_datasets::LoadedEpisode, InspectReport)> {
    if out.exists() && !force {
        bail!("{}: output exists (pass --force to replace it)", out.display());
    }
    let pb = spinner(format!("reading {}", path.display()));
    let loaded = load_episode(path)?;
    pb.set_message(format!("writing {}", out.display()));
    mcap_io::write_episode_file(&loaded, out)?;
    pb.finish_and_clear();
    let report = inspect::summarize(&loaded, out, hoiprior_schemas::SourceKind::Mcap);
    Ok((loaded, report))
}

/// What `hoi synth` generates.
#[derive(Debug, Clone, Copy)]
struct SynthOpts {
    episodes: usize,
    seed: u64,
    frames: usize,
    fps: f64,
    render: bool,
    jitter_m: f64,
}

/// `--size-range LO,HI`.
fn parse_size_range(text: &str) -> Result<[f64; 2]> {
    let range = text
        .split_once(',')
        .and_then(|(a, b)| Some([a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?]))
        .with_context(|| format!("--size-range {text:?}: expected LO,HI, e.g. 0.95,1.25"))?;
    if let Some(reason) = hoiprior_datasets::synth::check_size_range(range) {
        bail!("--size-range {text:?}: {reason}");
    }
    Ok(range)
}

fn synth(out: &Path, o: &SynthOpts, size_range: [f64; 2], size: &str, format: &str, mistake: Option<&str>) -> Result<()> {
    let (episodes, seed) = (o.episodes, o.seed);
    if !(o.fps.is_finite() && o.fps > 0.0) {
        bail!("--fps {}: expected a positive frame rate", o.fps);
    }
    if !(o.jitter_m.is_finite() && o.jitter_m >= 0.0) {
        bail!("--jitter-mm {}: expected a non-negative number", o.jitter_m * 1000.0);
    }
    if format == "egodex" && !o.render {
        bail!("--format egodex writes the MP4 from rendered frames: drop --no-render");
    }
    use hoiprior_datasets::egodex_export::Mistake;
    if format != "mcap" && format != "egodex" {
        bail!("--format {format:?}: expected mcap or egodex");
    }
    let mistake = match mistake {
        None => None,
        Some("mm") => Some(Mistake::Millimetres),
        Some("frame") => Some(Mistake::ZUpAsYUp),
        Some(other) => bail!("--mistake {other:?}: expected mm or frame"),
    };
    if mistake.is_some() && format != "egodex" {
        bail!("--mistake needs --format egodex");
    }
    let (w, h) = size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .filter(|(w, h)| *w > 0 && *h > 0)
        .with_context(|| format!("--size {size:?}: expected WxH, e.g. 320x240"))?;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let cfg = hoiprior_datasets::synth::SynthConfig {
        frames: o.frames,
        fps: o.fps,
        width: w,
        height: h,
        render: o.render,
        jitter: o.jitter_m,
        size_range,
        ..Default::default()
    };
    let pb = if std::io::stderr().is_terminal() { ProgressBar::new(episodes as u64) } else { ProgressBar::hidden() };
    for i in 0..episodes {
        let ep = hoiprior_datasets::synth::generate(seed, i, &cfg);
        let id = ep.truth.id.clone();
        let (dir, stem) = if format == "egodex" {
            // EgoDex layout: task folder `synthetic`, episodes numbered.
            let dir = out.join("synthetic");
            std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
            hoiprior_datasets::egodex_export::write_hdf5_with(&ep.loaded.episode, &dir.join(format!("{i}.hdf5")), mistake)?;
            let frames: Vec<Vec<u8>> = ep.images.iter().map(|f| f.rgb_png.clone()).collect();
            hoiprior_datasets::egodex_export::write_mp4(&frames, cfg.fps, &dir.join(format!("{i}.mp4")))?;
            (dir, i.to_string())
        } else {
            mcap_io::write_episode_file_with_images(&ep.loaded, &ep.images, &out.join(format!("{id}.mcap")))?;
            (out.to_path_buf(), id.clone())
        };
        let truth = dir.join(format!("{stem}.truth.json"));
        write_atomic(&truth, &serde_json::to_vec_pretty(&ep.truth).expect("truth serializes"))?;
        println!(
            "{id}: {} frames, {} ({}, {} grasp of the {}), transition frame {}",
            ep.loaded.episode.len(),
            ep.truth.instruction,
            ep.truth.intent,
            ep.truth.style,
            ep.truth.region,
            ep.truth.transitions["right"][0]
        );
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(())
}

/// Per-hand IK summary (what `hoi ik --json` prints).
#[derive(Debug, serde::Serialize)]
struct IkSummary {
    side: String,
    frames: usize,
    fitted: usize,
    bridged: usize,
    mean_error_mm: Option<f64>,
    max_error_mm: Option<f64>,
    ms_per_frame: f64,
}

#[derive(Debug, serde::Serialize)]
struct IkReport {
    id: String,
    model: String,
    hands: Vec<IkSummary>,
}

fn ik(path: &Path, model: &str) -> Result<IkReport> {
    ik_episode(&load_episode(path)?.episode, model)
}

fn ik_episode(ep: &hoiprior_schemas::Episode, model: &str) -> Result<IkReport> {
    use hoiprior_core::hand::{ModelSpec, ik as hik};
    let spec = ModelSpec::parse(model)?;
    let mut hands = Vec::new();
    for side in hoiprior_schemas::Side::BOTH {
        let hand = spec.load(side)?;
        let track = ep.hand(side);
        let kp: Vec<f64> = track.iter().flat_map(|f| f.keypoints.iter().flat_map(|k| k.unwrap_or([f64::NAN; 3]))).collect();
        let conf: Vec<f64> = track.iter().flat_map(|f| f.confidence.iter().map(|c| *c as f64)).collect();
        let t = std::time::Instant::now();
        let r = hik::fit_arrays(&hand, &kp, Some(&conf), ep.meta.fps, true, &hik::IkConfig::default());
        let ms = t.elapsed().as_secs_f64() * 1e3 / r.frames.max(1) as f64;
        let errs: Vec<f64> = r.mean_error.iter().copied().filter(|e| e.is_finite()).collect();
        hands.push(IkSummary {
            side: side.as_str().into(),
            frames: r.frames,
            fitted: r.mean_error.iter().zip(&r.observed).filter(|(e, o)| e.is_finite() && **o > 0).count(),
            bridged: r.observed.iter().zip(&r.global).filter(|(o, g)| **o == 0 && g.is_finite()).count(),
            mean_error_mm: (!errs.is_empty()).then(|| errs.iter().sum::<f64>() / errs.len() as f64 * 1e3),
            max_error_mm: errs.iter().copied().reduce(f64::max).map(|e| e * 1e3),
            ms_per_frame: ms,
        });
    }
    Ok(IkReport { id: ep.meta.id.clone(), model: model.to_string(), hands })
}

fn print_ik(r: &IkReport) {
    println!("{}  IK with model {}", r.id, r.model);
    for h in &r.hands {
        let f = |v: Option<f64>| v.map(|x| format!("{x:.2} mm")).unwrap_or_else(|| "-".into());
        println!(
            "  {:<5}  {:>5} frames, {:>5} fitted, {:>3} bridged, mean error {}, max {}, {:.3} ms/frame",
            h.side,
            h.frames,
            h.fitted,
            h.bridged,
            f(h.mean_error_mm),
            f(h.max_error_mm),
            h.ms_per_frame
        );
    }
}

fn demo(out: &Path, hot3d: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create the demo folder", out.display()))?;
    let mut sources: Vec<PathBuf> = Vec::new();
    let egodex_dir = out.join("egodex/basic_pick_place");
    std::fs::create_dir_all(&egodex_dir).with_context(|| format!("{}: cannot create", egodex_dir.display()))?;
    let egodex = egodex_dir.join("0.hdf5");
    fixtures::write_egodex(&egodex, &fixtures::EgodexFixture::default())
        .with_context(|| format!("{}: cannot write the EgoDex demo file", egodex.display()))?;
    sources.push(egodex);
    let grab_dir = out.join("grab/s1");
    std::fs::create_dir_all(&grab_dir).with_context(|| format!("{}: cannot create", grab_dir.display()))?;
    let grab = grab_dir.join("mug_drink_1.npz");
    fixtures::write_grab_flat(&grab, 240).with_context(|| format!("{}: cannot write the GRAB demo file", grab.display()))?;
    sources.push(grab);
    let synth_dir = out.join("synth");
    synth(
        &synth_dir,
        &SynthOpts { episodes: 2, seed: 0, frames: 150, fps: 30.0, render: true, jitter_m: 0.002 },
        [1.0, 1.0],
        "320x240",
        "mcap",
        None,
    )?;
    let mut synth_files: Vec<PathBuf> = std::fs::read_dir(&synth_dir)
        .with_context(|| format!("{}: cannot list", synth_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    synth_files.sort();
    sources.extend(synth_files);
    for headset in ["Quest3", "Aria"] {
        let dir = hot3d.join(headset);
        if let Ok(rd) = std::fs::read_dir(&dir) {
            let mut clips: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
            clips.sort();
            sources.extend(clips);
        }
    }
    let mcap_dir = out.join("mcap");
    let mut failures = 0;
    let mut fits = Vec::new();
    let mut transitions = Vec::new();
    println!("{:<34} {:>7} {:>7} {:>9} {:>9} {:>8}  file", "episode", "source", "frames", "left", "right", "objects");
    for src in &sources {
        let kind = detect_source(src).map(|k| k.as_str()).unwrap_or("?");
        let name = src.file_stem().and_then(|s| s.to_str()).unwrap_or("episode").to_string();
        let target = mcap_dir.join(format!("{kind}-{name}.mcap"));
        // Inspect the written recording (not the source) to show the file reads back; fit the
        // hands on the episode already in memory.
        match convert(src, &target, true).and_then(|(loaded, _)| {
            let tr = transitions_cmd::detect_episode(&loaded.episode, hoiprior_transitions::TransitionMode::Default);
            Ok((inspect::inspect(&target)?, ik_episode(&loaded.episode, "open"), tr))
        }) {
            Ok((r, fit, tr)) => {
                fits.push(fit);
                transitions.push(tr);
                println!(
                    "{:<34} {:>7} {:>7} {:>9} {:>9} {:>8}  {}",
                    r.id,
                    r.origin.as_str(),
                    r.frames,
                    r.hands["left"].valid_frames,
                    r.hands["right"].valid_frames,
                    r.objects.len(),
                    target.display()
                )
            }
            Err(e) => {
                failures += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    println!(
        "\n{} episodes converted into {} ({} failed). Inspect one with `hoi inspect FILE.mcap`.",
        sources.len() - failures,
        mcap_dir.display(),
        failures
    );
    // Hand models: fit the open default hand to every episode that has tracked keypoints.
    println!("\nIK of the open default hand to the tracked keypoints:");
    for fit in fits {
        match fit {
            Ok(r) if r.hands.iter().any(|h| h.fitted > 0) => print_ik(&r),
            Ok(_) => {}
            Err(e) => {
                failures += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    // Stage `transitions` on every episode: the grasp-to-manipulation frames per hand.
    println!("\nGrasp-to-manipulation transitions (stage `transitions`, default mode):");
    for tr in transitions {
        match tr {
            Ok(r) => {
                let list: Vec<String> =
                    r.transitions.iter().map(|t| format!("{} frame {} (score {:.2})", t.hand.as_str(), t.frame, t.score)).collect();
                println!("  {:<34} {}", r.episode, if list.is_empty() { "none".to_string() } else { list.join(", ") });
            }
            Err(e) => {
                failures += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    // Stage `lift` on the synthetic episodes (the ones with pixels): TSDF reconstruction and
    // catalog registration of the grasped object.
    println!(
        "\nGrasped objects (stage `lift`) and hand–object alignment (stage `align`), written under {} and {}:",
        out.join("lift").display(),
        out.join("align").display()
    );
    for src in sources.iter().filter(|s| s.extension().is_some_and(|e| e == "mcap")) {
        let name = src.file_stem().and_then(|s| s.to_str()).unwrap_or("episode").to_string();
        for mesh in ["tsdf", "catalog"] {
            let o = lift_cmd::LiftOpts {
                config: None,
                depth: None,
                mask: None,
                mesh: Some(mesh.into()),
                completion: None,
                frame: None,
                hand: hoiprior_schemas::Side::Right,
            };
            let dir = out.join("lift").join(format!("{name}-{mesh}"));
            match lift_cmd::lift(src, &dir, &o) {
                Ok(r) => lift_cmd::print(&r, &dir),
                Err(e) => {
                    failures += 1;
                    eprintln!("error: {e:#}");
                    continue;
                }
            }
            // Stage `align` on the lifted objects.
            let aligned = out.join("align").join(format!("{name}-{mesh}"));
            match align_cmd::align(src, &align_cmd::ObjectSource::Lifted(dir), "open", &hoiprior_align::Config::default(), Some(&aligned)) {
                Ok(r) => align_cmd::print(&r),
                Err(e) => {
                    failures += 1;
                    eprintln!("error: {e:#}");
                }
            }
        }
    }
    // Stages `propagate` and `export`: the prior dataset of the synthetic episodes (their own
    // object meshes and poses at each detected transition).
    let prior = out.join("prior");
    println!("\nPrior dataset (stages `propagate` and `export`) under {}:", prior.display());
    let settings = hoiprior_jobs::pipeline::Settings::default();
    for src in sources.iter().filter(|s| s.extension().is_some_and(|e| e == "mcap")) {
        match export_cmd::export(src, &hoiprior_jobs::pipeline::Objects::Episode, &settings, &prior) {
            Ok(r) => export_cmd::print(&r, &prior),
            Err(e) => {
                failures += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    if failures > 0 {
        bail!("{failures} demo episodes failed");
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let level = match cli.verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| level.into()))
        .try_init();
    let ran = match &cli.command {
        Command::Run { args } => Some(run_cmd::run(args, hoiprior_jobs::engine::Mode::All)),
        Command::Retry { args, .. } => Some(run_cmd::run(args, hoiprior_jobs::engine::Mode::FailedOnly)),
        Command::Qa { args } => Some(qa_cmd::qa(args)),
        _ => None,
    };
    if let Some(r) = ran {
        return match r {
            Ok(code) => std::process::ExitCode::from(code),
            Err(e) => {
                eprintln!("error: {e:#}");
                std::process::ExitCode::from(hoiprior_jobs::driver::EXIT_FATAL)
            }
        };
    }
    let result = match cli.command {
        Command::Run { .. } | Command::Retry { .. } | Command::Qa { .. } => unreachable!("handled above"),
        Command::Train { args } => gen_cmd::train(&args),
        Command::Validate { args } => gen_cmd::validate(&args),
        Command::Sample { args } => gen_cmd::sample(&args),
        Command::Plan { job, failed, json } => run_cmd::plan(&job, failed, json),
        Command::Status { run, job, store, json } => {
            run_cmd::store_of(job.as_deref(), store.as_deref()).and_then(|s| run_cmd::status(&s, run.as_deref(), json))
        }
        Command::Gc { job, store, dry_run, json } => {
            run_cmd::store_of(job.as_deref(), store.as_deref()).and_then(|s| run_cmd::gc(&s, dry_run, json))
        }
        Command::Inspect { path, json } => inspect::inspect(&path).map_err(anyhow::Error::from).map(|r| {
            if json {
                println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
            } else {
                print_report(&r);
            }
        }),
        Command::Convert { path, out, force } => convert(&path, &out, force).map(|(_, r)| {
            println!(
                "wrote {} ({} frames; valid frames left {}, right {})",
                out.display(),
                r.frames,
                r.hands["left"].valid_frames,
                r.hands["right"].valid_frames
            );
        }),
        Command::Demo { out, hot3d } => demo(&out, &hot3d),
        Command::Reference { out, check } => reference(&out, check),
        Command::Synth { out, episodes, seed, frames_per_episode, fps, no_render, jitter_mm, size_range, size, format, mistake } => {
            let opts = SynthOpts { episodes, seed, frames: frames_per_episode, fps, render: !no_render, jitter_m: jitter_mm / 1000.0 };
            parse_size_range(&size_range).and_then(|r| synth(&out, &opts, r, &size, &format, mistake.as_deref()))
        }
        Command::Transitions { path, mode, json, plot } => {
            transitions_cmd::parse_mode(&mode).and_then(|m| transitions_cmd::detect(&path, m, plot.as_deref())).map(|r| {
                if json {
                    println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
                } else {
                    transitions_cmd::print(&r);
                }
            })
        }
        Command::Eval { what: EvalWhat::Transitions { dir, mode, tolerance, json } } => {
            let modes = if mode == "both" {
                Ok(vec![hoiprior_transitions::TransitionMode::Paper, hoiprior_transitions::TransitionMode::Default])
            } else {
                transitions_cmd::parse_mode(&mode).map(|m| vec![m])
            };
            modes.and_then(|m| Ok(hoiprior_jobs::eval::transitions::eval(&dir, &m, tolerance)?)).map(|r| {
                if json {
                    println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
                } else {
                    transitions_cmd::print_eval(&r);
                }
            })
        }
        Command::Lift { path, out, opts, frame, hand, json } => {
            opts.opts(frame, &hand).and_then(|o| lift_cmd::lift(&path, &out, &o)).map(|r| {
                if json {
                    println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
                } else {
                    lift_cmd::print(&r, &out);
                }
            })
        }
        Command::Eval { what: EvalWhat::Lift { dir, opts, json } } => opts
            .opts(None, "right")
            .and_then(|o| lift_cmd::config(&o))
            .and_then(|cfg| Ok(hoiprior_jobs::eval::lift::eval(&dir, &cfg)?))
            .map(|r| {
                if json {
                    println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
                } else {
                    lift_cmd::print_eval(&r);
                }
            }),
        Command::Align { path, object, pose, frame, hand, model, config, out, json } => (|| {
            let src = if object.as_os_str() == "episode" {
                align_cmd::ObjectSource::Episode
            } else if object.is_dir() {
                align_cmd::ObjectSource::Lifted(object.clone())
            } else {
                let pose = pose.as_deref().context("--object is a mesh file: give its pose with --pose x,y,z,qw,qx,qy,qz")?;
                let frame = frame.context("--object is a mesh file: give the grasp frame with --frame")?;
                let hand = match hand.as_str() {
                    "left" => hoiprior_schemas::Side::Left,
                    "right" => hoiprior_schemas::Side::Right,
                    other => anyhow::bail!("--hand {other:?}: expected left or right"),
                };
                align_cmd::ObjectSource::Mesh { path: object.clone(), pose: align_cmd::parse_pose(pose)?, frame, hand }
            };
            let cfg = align_cmd::config(config.as_deref())?;
            align_cmd::align(&path, &src, &model, &cfg, out.as_deref())
        })()
        .map(|r| {
            if json {
                println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
            } else {
                align_cmd::print(&r);
            }
        }),
        Command::Export { path, out, object, model, window, config, json } => export_cmd::settings(config.as_deref(), &model, window)
            .and_then(|s| export_cmd::objects(&object).and_then(|o| export_cmd::export(&path, &o, &s, &out)))
            .map(|r| {
                if json {
                    let v = serde_json::json!({ "file": r.added.file, "row": r.added.row, "propagate": r.reports, "warnings": r.warnings });
                    println!("{}", serde_json::to_string_pretty(&v).expect("report serializes"));
                } else {
                    export_cmd::print(&r, &out);
                }
            }),
        Command::Eval { what: EvalWhat::Propagate { dir, config, json } } => export_cmd::settings(config.as_deref(), "open", None)
            .and_then(|s| Ok(hoiprior_jobs::eval::propagate::eval(&dir, &s)?))
            .map(|r| {
                if json {
                    println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
                } else {
                    export_cmd::print_eval(&r);
                }
            }),
        Command::Eval { what: EvalWhat::Align { dir, max_offset_mm, seed, pose_noise_rad, true_hand, config, json } } => {
            align_cmd::config(config.as_deref())
                .and_then(|cfg| Ok(hoiprior_jobs::eval::align::eval(&dir, &cfg, max_offset_mm / 1000.0, pose_noise_rad, seed, true_hand)?))
                .map(|r| {
                    if json {
                        println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
                    } else {
                        align_cmd::print_eval(&r);
                    }
                })
        }
        Command::Ik { path, model, json } => ik(&path, &model).map(|r| {
            if json {
                println!("{}", serde_json::to_string_pretty(&r).expect("report serializes"));
            } else {
                print_ik(&r);
            }
        }),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(hoiprior_jobs::driver::EXIT_FATAL)
        }
    }
}

fn reference(out: &Path, check: bool) -> Result<()> {
    use clap::CommandFactory as _;
    let stale = hoiprior_jobs::reference::write_or_check(out, &Cli::command(), check).with_context(|| out.display().to_string())?;
    if !stale.is_empty() {
        bail!("stale generated references (run `hoi reference`): {}", stale.join(", "));
    }
    Ok(())
}
