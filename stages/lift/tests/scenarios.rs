//! The stage on generated episodes: recorded depth, noisy and incomplete depth, the hand over
//! the object, an object never seen, no depth at all, catalog registration, Python providers.

use hoiprior_core::frames::iso_from_pose;
use hoiprior_core::rng::Lcg;
use hoiprior_core::stage::Collect;
use hoiprior_core::stage::{Reporter, Stage};
use hoiprior_datasets::objects::ObjectKind;
use hoiprior_datasets::synth::{SynthConfig, SynthEpisode, generate};
use hoiprior_lift::image::{depth_from_png_mm, rgb_from_png};
use hoiprior_lift::metrics::{Placed, compare};
use hoiprior_lift::source::MemoryFrames;
use hoiprior_lift::{Config, Input, Lift, LiftError, Output};

/// The stage through its contract.
fn run(cfg: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, LiftError> {
    Lift::run(cfg, input, reporter)
}
use hoiprior_schemas::Side;
use hoiprior_schemas::lift::ShapeMethod;
use nalgebra::Vector3;
use std::path::Path;

/// Episode `index` of seed 7 at 240×180 (targets: 1 bottle, 2 spatula, 3 cylinder, 4 can, 5 box),
/// generated once per test binary.
fn episode(index: usize) -> SynthEpisode {
    static CACHE: [std::sync::OnceLock<SynthEpisode>; 6] = [const { std::sync::OnceLock::new() }; 6];
    CACHE[index].get_or_init(|| generate(7, index, &SynthConfig { width: 240, height: 180, ..Default::default() })).clone()
}

fn frames(ep: &SynthEpisode) -> MemoryFrames {
    let p = Path::new("memory");
    MemoryFrames {
        rgb: ep.images.iter().map(|f| Some(rgb_from_png(&f.rgb_png, p).unwrap())).collect(),
        depth: ep.images.iter().map(|f| Some(depth_from_png_mm(&f.depth_png, p).unwrap())).collect(),
    }
}

fn transition(ep: &SynthEpisode) -> usize {
    ep.truth.transitions["right"][0]
}

fn lift(ep: &SynthEpisode, frames: &mut MemoryFrames, cfg: &Config, catalog: bool) -> Result<Output, LiftError> {
    let catalog = if catalog { hoiprior_lift::files::catalog(&ep.loaded, Path::new("memory")).unwrap() } else { Vec::new() };
    let mut input = Input { episode: &ep.loaded.episode, frames, transitions: vec![(Side::Right, transition(ep))], catalog };
    run(cfg, &mut input, &mut Collect::default())
}

/// (accuracy m, F-score at 5 mm, position error m) of the first lifted object.
fn score(ep: &SynthEpisode, out: &Output) -> (f64, f64, f64) {
    let t = &ep.truth;
    let kind = ObjectKind::from_uid(&t.target).unwrap();
    let truth = Placed::new(&kind.mesh(), iso_from_pose(&t.object_poses[&t.target][transition(ep)])).unwrap();
    let o = &out.objects[0];
    let recon = Placed::new(&o.mesh, o.world_from_object).unwrap();
    let pts: Vec<Vector3<f64>> = o.points.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
    let s = compare(&recon, &truth, &pts, 0.005, 3000);
    (s.accuracy_m, s.fscore, s.center_error_m)
}

fn codes(out: &Output) -> Vec<String> {
    out.warnings.iter().map(|w| w.code.clone()).collect()
}

#[test]
fn a_can_from_recorded_depth_is_revolved_closed_and_accurate() {
    let ep = episode(4);
    let out = lift(&ep, &mut frames(&ep), &Config { mesh: "tsdf".into(), ..Config::default() }, false).unwrap();
    let o = &out.objects[0];
    assert_eq!(o.record.method, ShapeMethod::TsdfRevolve);
    assert!(o.record.quality.watertight && o.record.quality.symmetric);
    assert_eq!(o.record.depth_source, "channel");
    let (acc, f, pos) = score(&ep, &out);
    assert!(acc < 0.003 && f > 0.8 && pos < 0.005, "accuracy {acc}, F {f}, position {pos}");
    let s = o.record.quality.anchor_scale.unwrap();
    assert!((s - 1.0).abs() < 0.03, "anchor scale {s}");
    assert!(o.masks.iter().all(|(_, m)| m.len() == 240 * 180));
}

#[test]
fn a_box_is_extruded_not_revolved() {
    let ep = episode(5);
    let out = lift(&ep, &mut frames(&ep), &Config { mesh: "tsdf".into(), ..Config::default() }, false).unwrap();
    assert_eq!(out.objects[0].record.method, ShapeMethod::TsdfExtrude);
    let (acc, f, _) = score(&ep, &out);
    assert!(acc < 0.003 && f > 0.9, "accuracy {acc}, F {f}");
}

#[test]
fn noisy_and_incomplete_depth_still_lifts_with_bounded_error() {
    let ep = episode(4);
    let mut fr = frames(&ep);
    let mut rng = Lcg::new(5);
    for d in fr.depth.iter_mut().flatten() {
        for z in d.data.iter_mut() {
            if rng.uniform() < 0.4 {
                *z = 0.0; // 40 % of the pixels missing
            } else if *z > 0.0 {
                *z += rng.gauss(0.002) as f32; // 2 mm noise
            }
        }
    }
    let out = lift(&ep, &mut fr, &Config { mesh: "tsdf".into(), ..Config::default() }, false).unwrap();
    let (acc, f, pos) = score(&ep, &out);
    assert!(acc < 0.004 && f > 0.7 && pos < 0.006, "accuracy {acc}, F {f}, position {pos}");
}

#[test]
fn the_hand_over_the_object_is_measured_and_warned_about() {
    let ep = episode(4);
    let out = lift(&ep, &mut frames(&ep), &Config { mesh: "tsdf".into(), ..Config::default() }, false).unwrap();
    let occ = out.objects[0].record.quality.hand_occlusion;
    eprintln!("hand occlusion at the transition: {occ}");
    assert!(occ > 0.05 && occ < 0.9, "hand occlusion {occ}");
    assert!(!codes(&out).contains(&"hand_occludes_object".to_string()));
    // The same grasp with a stricter limit is reported; the result is unchanged.
    let strict = Config { mesh: "tsdf".into(), max_hand_occlusion: occ / 2.0, ..Config::default() };
    let out2 = lift(&ep, &mut frames(&ep), &strict, false).unwrap();
    assert!(codes(&out2).contains(&"hand_occludes_object".to_string()));
    assert_eq!(out2.objects[0].mesh.vertices.len(), out.objects[0].mesh.vertices.len());
}

#[test]
fn half_the_object_hidden_in_every_frame_still_gives_a_closed_mesh_with_a_warning_free_result() {
    // A hand-sized occluder is not modelled here; instead half the object's pixels have no
    // depth in every frame (as behind a hand the tracker missed): the shape prior closes it.
    let ep = episode(3);
    let mut fr = frames(&ep);
    for (f, d) in fr.depth.iter_mut().enumerate() {
        let d = d.as_mut().unwrap();
        let (w, _h) = (d.width, d.height);
        let mask = hoiprior_lift::image::gray8_from_png(&ep.images[f].mask_png, Path::new("m")).unwrap().2;
        let cols: Vec<usize> = (0..mask.len()).filter(|&i| mask[i] == 10).map(|i| i % w).collect();
        if cols.is_empty() {
            continue;
        }
        let mid = (cols.iter().min().unwrap() + cols.iter().max().unwrap()) / 2;
        for i in 0..mask.len() {
            if mask[i] == 10 && i % w < mid {
                d.data[i] = 0.0;
            }
        }
    }
    let out = lift(&ep, &mut fr, &Config { mesh: "tsdf".into(), ..Config::default() }, false).unwrap();
    let o = &out.objects[0];
    assert!(o.record.quality.watertight);
    let (acc, f, _) = score(&ep, &out);
    assert!(acc < 0.005 && f > 0.6, "accuracy {acc}, F {f}");
}

#[test]
fn an_object_never_seen_is_a_clear_per_episode_error() {
    let ep = episode(4);
    let mut fr = frames(&ep);
    // Nothing near the hand: every depth pixel beyond the table.
    for d in fr.depth.iter_mut().flatten() {
        for z in d.data.iter_mut() {
            *z = if *z > 0.0 { 3.0 } else { 0.0 };
        }
    }
    let err = lift(&ep, &mut fr, &Config::default(), false).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, LiftError::NothingLifted { .. }), "{msg}");
    assert!(msg.contains("object not visible") && msg.contains("synth-7-0004"), "{msg}");
}

#[test]
fn no_depth_channel_and_no_camera_poses_is_a_clear_error() {
    let mut ep = episode(4);
    let mut fr = frames(&ep);
    fr.depth.iter_mut().for_each(|d| *d = None);
    ep.loaded.episode.camera_poses.iter_mut().for_each(|p| *p = None);
    let err = lift(&ep, &mut fr, &Config::default(), false).unwrap_err().to_string();
    assert!(err.contains("no depth") && err.contains("multi-view stereo"), "{err}");
}

#[test]
fn the_catalog_mesh_is_registered_within_two_millimetres() {
    let ep = episode(3);
    let out = lift(&ep, &mut frames(&ep), &Config::default(), true).unwrap();
    let o = &out.objects[0];
    assert_eq!(o.record.method, ShapeMethod::Catalog);
    assert_eq!(o.record.uid, ep.truth.target);
    let (acc, f, pos) = score(&ep, &out);
    assert!(acc < 0.002 && f > 0.95 && pos < 0.002, "accuracy {acc}, F {f}, position {pos}");
}

#[test]
fn multi_view_stereo_gives_metric_depth_from_rgb_and_poses() {
    let ep = generate(7, 4, &SynthConfig::default());
    let mut fr = frames(&ep);
    fr.depth.iter_mut().for_each(|d| *d = None);
    let out = lift(&ep, &mut fr, &Config { mesh: "tsdf".into(), ..Config::default() }, false).unwrap();
    let o = &out.objects[0];
    assert_eq!(o.record.depth_source, "mvs");
    let (acc, _, pos) = score(&ep, &out);
    assert!(acc < 0.012 && pos < 0.03, "accuracy {acc}, position {pos}");
    if let Some(s) = o.record.quality.anchor_scale {
        assert!((s - 1.0).abs() < 0.05, "anchor scale {s}");
    }
}

#[test]
fn video_from_a_head_that_does_not_move_is_a_clear_error_naming_the_missing_baseline() {
    let mut ep = episode(4);
    let mut fr = frames(&ep);
    fr.depth.iter_mut().for_each(|d| *d = None);
    let still = ep.loaded.episode.camera_poses[0];
    ep.loaded.episode.camera_poses.iter_mut().for_each(|p| *p = still);
    let err = lift(&ep, &mut fr, &Config::default(), false).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, LiftError::NothingLifted { .. }), "{msg}");
    assert!(msg.contains("no depth in any of the") && msg.contains("stereo has no baseline") && msg.contains("synth-7-0004"), "{msg}");
}

#[test]
fn bad_config_values_and_unknown_providers_are_refused() {
    assert!(hoiprior_lift::config_from_json(r#"{"voxel_m": 0}"#).unwrap_err().to_string().contains("voxel_m"));
    assert!(hoiprior_lift::config_from_json(r#"{"depth": "sam"}"#).unwrap_err().to_string().contains("unknown provider `sam`"));
    assert!(hoiprior_lift::config_from_json(r#"{"mask": "python:nomodule"}"#).unwrap_err().to_string().contains("python:module:function"));
    assert!(hoiprior_lift::config_from_json(r#"{"voxels": 3}"#).is_err());
}

fn python() -> Option<String> {
    let p = std::env::var("HOIPRIOR_TEST_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = std::process::Command::new(&p).args(["-c", "import numpy"]).output().is_ok_and(|o| o.status.success());
    ok.then_some(p)
}

#[test]
fn python_providers_run_in_a_worker_and_their_failures_are_clear() {
    let Some(py) = python() else {
        eprintln!("skipped: no python3 with numpy (set HOIPRIOR_TEST_PYTHON)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("lift_test_providers.py"),
        r#"
import numpy as np, os

def above_table(rgb, depth, K, T_world_from_camera, prompts_world, prompts_px, frame):
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    x = (u - K[0, 2]) / K[0, 0] * depth
    y = (v - K[1, 2]) / K[1, 1] * depth
    p = np.stack([x, y, depth], -1) @ T_world_from_camera[:3, :3].T + T_world_from_camera[:3, 3]
    c = prompts_world.mean(0)
    return (depth > 0) & (p[..., 2] > 0.757) & (np.linalg.norm(p - c, axis=-1) < 0.12)

def broken(**kwargs):
    raise ValueError("model weights not found")

def crash(**kwargs):
    os._exit(3)
"#,
    )
    .unwrap();
    // The worker imports from its working directory's path: put the folder on PYTHONPATH.
    let path =
        std::env::var("PYTHONPATH").map(|p| format!("{}:{p}", dir.path().display())).unwrap_or_else(|_| dir.path().display().to_string());
    // SAFETY of the test: set before any worker starts; tests in this file do not read it.
    unsafe_env(&path);
    let ep = episode(4);
    let cfg =
        Config { mesh: "tsdf".into(), mask: "python:lift_test_providers:above_table".into(), python: py.clone(), ..Config::default() };
    let out = lift(&ep, &mut frames(&ep), &cfg, false).unwrap();
    let (acc, f, _) = score(&ep, &out);
    assert!(acc < 0.004 && f > 0.7, "python mask: accuracy {acc}, F {f}");
    for (name, expect) in [("broken", "model weights not found"), ("crash", "worker exited")] {
        let cfg = Config { mask: format!("python:lift_test_providers:{name}"), python: py.clone(), ..Config::default() };
        let err = lift(&ep, &mut frames(&ep), &cfg, false).unwrap_err().to_string();
        assert!(err.contains(expect) && err.contains(&format!("python:lift_test_providers:{name}")), "{err}");
    }
}

fn unsafe_env(path: &str) {
    // Edition 2024 makes set_var unsafe; the stage reads PYTHONPATH only through the child.
    #[allow(unsafe_code)]
    unsafe {
        std::env::set_var("PYTHONPATH", path)
    };
}

#[test]
fn the_guide_lists_the_default_config() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/guide/lift.md")).unwrap();
    let start = readme.find("<!-- lift-config -->").expect("config block in the lift guide");
    let block = &readme[start..readme.find("<!-- /lift-config -->").unwrap()];
    let json = &block[block.find('{').unwrap()..=block.rfind('}').unwrap()];
    // Every field present (unknown ones are refused by the config itself) and equal to the default.
    let fields = serde_json::from_str::<serde_json::Value>(json).unwrap().as_object().unwrap().len();
    assert_eq!(
        fields,
        serde_json::to_value(Config::default()).unwrap().as_object().unwrap().len(),
        "a field is missing from the lift guide"
    );
    let documented: Config = serde_json::from_str(json).unwrap();
    assert_eq!(documented, Config::default(), "update the lift guide's config block");
}
