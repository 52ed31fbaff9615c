//! The arguments of `hoi`: the commands, their options and help text (also the source of
//! `docs/reference/cli.md`).

use crate::{gen_cmd, lift_cmd, qa_cmd, run_cmd};
use anyhow::Result;
use clap::{Parser, Subcommand};
use hoiprior_schemas::Side;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(name = "hoi", version, about = "hoiprior: aligned hand-object interaction priors from egocentric recordings")]
pub struct Cli {
    /// More log output (repeat for more).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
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
        /// JSON config of the stage (every field optional; docs/reference/config.md).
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
pub struct LiftArgs {
    /// JSON config of the stage (every field optional; docs/reference/config.md).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Depth provider: auto, channel, mvs, or python:module:function.
    #[arg(long)]
    pub depth: Option<String>,
    /// Mask provider: default, or python:module:function.
    #[arg(long)]
    pub mask: Option<String>,
    /// Mesh provider: auto (catalog mesh when one fits, else TSDF), tsdf, catalog, or python:module:function.
    #[arg(long)]
    pub mesh: Option<String>,
    /// Shape prior of the TSDF path: auto, revolve, extrude, none.
    #[arg(long)]
    pub completion: Option<String>,
}

impl LiftArgs {
    /// The lift options with `--frame` and `--hand`.
    pub fn opts(&self, frame: Option<usize>, hand: &str) -> Result<lift_cmd::LiftOpts> {
        let hand = parse_hand(hand)?;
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
pub enum EvalWhat {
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

/// `--hand`: `left` or `right`.
pub fn parse_hand(hand: &str) -> Result<Side> {
    match hand {
        "left" => Ok(Side::Left),
        "right" => Ok(Side::Right),
        other => anyhow::bail!("--hand {other:?}: expected left or right"),
    }
}
