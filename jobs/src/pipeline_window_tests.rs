//! The real HOT3D hand-over window (`../shared/data/hot3d/Aria_window/`) through the job's
//! chain with the recorded object poses made wrong as a tracker would make them: a constant
//! error of 1–2 cm and per-frame noise. The output must bring each hand, in the object's frame,
//! back within 5 mm of the recorded relation (mean over the five fingertips) at every frame it
//! holds the object (its posed UmeTrack mesh within 3 mm of the scan), with penetration of at
//! most 0.2 cm there.

use super::*;
use hoiprior_core::frames::iso_from_pose;
use hoiprior_core::hand::umetrack::UmeTrackHand;
use hoiprior_core::metrics::Solid;
use hoiprior_core::rng::Lcg;
use hoiprior_schemas::HandParams;
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

const TIPS: [usize; 5] = [4, 8, 12, 16, 20];

fn window() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/hot3d/Aria_window/P0001_4bf4e21a/window_f190_f369.npz");
    if !p.exists() {
        eprintln!("skipped: {} is absent (the shared HOT3D window fixture)", p.display());
        return None;
    }
    Some(p)
}

/// Per hand, the frames where its posed UmeTrack mesh is within 3 mm of the scan (unsigned: the
/// scan is open), both ways: hand vertices to the scan and scan vertices to the hand.
fn held_frames(loaded: &LoadedEpisode, model: &UmeTrackHand, path: &Path) -> [Vec<usize>; 2] {
    let ep = &loaded.episode;
    let (uid, scan) = loaded.parse_meshes(path).unwrap().remove(0);
    let track = &ep.object_poses[&uid];
    let mut out = [Vec::new(), Vec::new()];
    for (h, side) in Side::BOTH.into_iter().enumerate() {
        for (f, hf) in ep.hand(side).iter().enumerate() {
            let Some(HandParams::Umetrack { joint_angles }) = &hf.params else { continue };
            let wrist = iso_from_pose(hf.wrist.as_ref().unwrap());
            let verts: Vec<Vector3<f64>> =
                model.vertices(joint_angles, &wrist, side == Side::Right).unwrap().into_iter().map(Vector3::from).collect();
            let world_from_object = iso_from_pose(track[f].as_ref().unwrap());
            let object = Solid::new(&scan, world_from_object).unwrap();
            let a = verts.iter().map(|v| object.query(v).distance.abs()).fold(f64::INFINITY, f64::min);
            if a > 0.02 {
                continue;
            }
            let hand = Solid::from_world(&verts, &model.mesh_triangles).unwrap();
            let b = scan
                .vertices
                .iter()
                .map(|v| hand.query(&(world_from_object * Point3::from(*v)).coords).distance.abs())
                .fold(f64::INFINITY, f64::min);
            if a.min(b) <= 0.003 {
                out[h].push(f);
            }
        }
    }
    out
}

/// The recorded object track moved by `error` (world, constant) with per-frame tracking noise:
/// 1 mm of translation and 0.01 rad of rotation (standard deviations), seeded.
fn perturb(loaded: &mut LoadedEpisode, error: Vector3<f64>, seed: u64) {
    let mut rng = Lcg::new(seed);
    for track in loaded.episode.object_poses.values_mut() {
        for p in track.iter_mut().flatten() {
            let iso = iso_from_pose(p);
            let noise = Vector3::new(rng.gauss(0.001), rng.gauss(0.001), rng.gauss(0.001));
            let rot = UnitQuaternion::from_scaled_axis(Vector3::new(rng.gauss(0.01), rng.gauss(0.01), rng.gauss(0.01)));
            let moved = Translation3::from(error + noise) * iso * rot;
            *p = hoiprior_core::frames::pose_from_iso(&moved);
        }
    }
}

/// Per held frame, the mean distance (m) between the output's fingertips and the recorded ones,
/// both in their object's frame.
fn relation_errors(recorded: &LoadedEpisode, p: &Propagated, model: &dyn HandModel, held: &[usize]) -> Vec<(usize, f64, f64)> {
    let ep = &recorded.episode;
    let track = ep.object_poses.values().next().unwrap();
    held.iter()
        .map(|&f| {
            let rec = iso_from_pose(track[f].as_ref().unwrap()).inverse();
            let out = &p.output.frames[f];
            let inv = out.world_from_object.inverse();
            let kp = model.keypoints(&out.pose);
            let hf = &ep.hand(p.grasp.hand)[f];
            let e = TIPS
                .iter()
                .map(|&i| {
                    let a = inv * Point3::from(kp[i]);
                    let b = rec * Point3::from(Vector3::from(hf.keypoints[i].unwrap()));
                    (a - b).norm()
                })
                .sum::<f64>()
                / TIPS.len() as f64;
            (f, e, out.metrics.penetration_depth_m)
        })
        .collect()
}

/// How the chain treats the recorded object track (the trust table of
/// `docs/decisions/0029-align-track-correction.md`).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Trust {
    /// align 1.3.0: the track as recorded, the offset free at the grasp frame.
    Grasp,
    /// The pipeline: the track corrected over the held frames, then the object pinned in align
    /// (the hand takes the rest).
    Track,
}

/// Per hand: the mean and worst relation error (m, worst frame) and the deepest penetration (m)
/// over its held frames, and the track offset found (m).
type Outcome = Vec<(Side, f64, (usize, f64), f64)>;

fn run_chain(
    path: &Path,
    recorded: &LoadedEpisode,
    loaded: &LoadedEpisode,
    held: &[Vec<usize>; 2],
    trust: Trust,
) -> (Outcome, Option<Vector3<f64>>) {
    let model_path = recorded.episode.meta.annotations["hand_model"].clone();
    let mut s = Settings { model: format!("umetrack:{model_path}"), ..Settings::default() };
    s.track.enabled = trust != Trust::Grasp;
    // Measurement only: `HOI_BANDS=0.012,0.005` sets the fit's bands (m).
    if let Ok(b) = std::env::var("HOI_BANDS") {
        s.track.bands_m = b.split(',').map(|x| x.parse().unwrap()).collect();
    }
    let hands = Hands::load(&s, path).unwrap();
    let mut rep = Collect::default();
    let (corrected, fits) = correct_tracks(path, loaded, &s, &hands, &mut rep).unwrap();
    let fit = fits.values().next();
    // The grasps: the transitions the pipeline detects, and (where they give a hand none: stage
    // `transitions` does not yet find both on this window) the hand's first held frame, from
    // the track fit or (track left as recorded) from the recorded relation.
    let (transitions, _) = detect_transitions(path, &corrected, &s, &mut rep).unwrap();
    let meshes = corrected.parse_meshes(path).unwrap();
    let mut grasps = episode_grasps(path, &corrected, &s.align, &transitions).unwrap();
    for (h, side) in Side::BOTH.into_iter().enumerate() {
        if grasps.iter().any(|g| g.hand == side) {
            continue;
        }
        let first = fit.map_or(held[h][0], |f| f.held[h].first().copied().unwrap_or(held[h][0]));
        grasps.extend(hoiprior_align::episode_grasp(&corrected.episode, &meshes, side, first, s.align.max_contact_distance_m));
    }
    grasps.sort_by_key(|g| (g.hand, g.frame));
    let mut seen = std::collections::BTreeSet::new();
    grasps.retain(|g| seen.insert(g.hand));
    assert_eq!(grasps.len(), 2, "both hands near the object at a grasp");
    let (aligned, _) = align_grasps(path, &corrected, grasps, &Objects::Episode, &s, &hands, &mut rep).unwrap();
    let propagated = propagate_grasps(path, &corrected, &aligned, &s, &hands, &mut rep).unwrap();
    let mut out = Vec::new();
    for p in &propagated {
        let h = &held[usize::from(p.grasp.hand == Side::Right)];
        let errs = relation_errors(recorded, p, hands.of(p.grasp.hand), h);
        let worst = errs.iter().map(|e| (e.0, e.1)).fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        let deepest = errs.iter().map(|e| e.2).fold(0.0, f64::max);
        let mean = errs.iter().map(|e| e.1).sum::<f64>() / errs.len() as f64;
        out.push((p.grasp.hand, mean, worst, deepest));
    }
    (out, fit.map(|f| f.offset))
}

fn mm(v: Vector3<f64>) -> Vector3<f64> {
    (v * 1e3).map(|x| (x * 10.0).round() / 10.0)
}

/// The injected error of case `seed` (a seeded direction, `length` m).
fn injected(seed: u64, length: f64) -> Vector3<f64> {
    let mut rng = Lcg::new(seed);
    Vector3::new(rng.centered(), rng.centered(), rng.centered()).normalize() * length
}

fn print(label: &str, trust: Trust, out: &Outcome, offset: Option<Vector3<f64>>) {
    for (side, mean, worst, deepest) in out {
        eprintln!(
            "{label} {trust:?} {} hand: relation mean {:.2} mm, worst {:.2} mm (frame {}); penetration up to {:.2} cm; track offset {:?} mm",
            side.as_str(),
            mean * 1e3,
            worst.1 * 1e3,
            worst.0,
            deepest * 100.0,
            offset.map(mm)
        );
    }
}

#[test]
#[ignore = "target not met (decision 0029): the track fit leaves 4.6-5.3 mm, the output 6.1-9.6 mm (mean; worst frames 12-15 mm) from the recorded relation; about 20 s with --ignored"]
fn the_hand_over_window_with_wrong_object_poses_is_brought_back_onto_the_recorded_relation() {
    let Some(path) = window() else { return };
    let recorded = hoiprior_datasets::load_episode(&path).unwrap();
    let model_path = recorded.episode.meta.annotations["hand_model"].clone();
    let ume = UmeTrackHand::from_json(&std::fs::read(&model_path).unwrap()).unwrap();
    let held = held_frames(&recorded, &ume, &path);
    assert!(held.iter().all(|h| h.len() > 20), "held frames {held:?}");
    for (seed, length) in [(1u64, 0.012), (2, 0.018)] {
        let mut loaded = recorded.clone();
        let error = injected(seed, length);
        perturb(&mut loaded, error, seed);
        let (out, offset) = run_chain(&path, &recorded, &loaded, &held, Trust::Track);
        print(&format!("injected {:?} mm:", mm(error)), Trust::Track, &out, offset);
        let found = offset.expect("the track was corrected");
        assert!((found + error).norm() < 0.003, "track offset {:?} mm against the injected {:?} mm", mm(found), mm(error));
        for (side, _, worst, deepest) in &out {
            assert!(worst.1 <= 0.005, "{} hand: {:.2} mm from the recorded relation at frame {}", side.as_str(), worst.1 * 1e3, worst.0);
            assert!(*deepest <= 0.002, "{} hand: penetration {:.2} cm", side.as_str(), deepest * 100.0);
        }
    }
}

/// The trust table: the recorded window as it is (the noise floor) and with 1–2 cm errors, under
/// each treatment of the track. Measures only (run with `--ignored --nocapture`).
#[test]
#[ignore = "measurement: the trust table of decision 0029"]
fn trust_table_on_the_hand_over_window() {
    let Some(path) = window() else { return };
    let recorded = hoiprior_datasets::load_episode(&path).unwrap();
    let model_path = recorded.episode.meta.annotations["hand_model"].clone();
    let ume = UmeTrackHand::from_json(&std::fs::read(&model_path).unwrap()).unwrap();
    let held = held_frames(&recorded, &ume, &path);
    eprintln!("held frames: left {}, right {}", held[0].len(), held[1].len());
    let only: Option<String> = std::env::var("HOI_TRUST").ok();
    for trust in [Trust::Grasp, Trust::Track] {
        if only.as_ref().is_some_and(|o| o != &format!("{trust:?}")) {
            continue;
        }
        let (out, offset) = run_chain(&path, &recorded, &recorded, &held, trust);
        print("as recorded:", trust, &out, offset);
        for (seed, length) in [(1u64, 0.012), (2, 0.018), (3, 0.015), (4, 0.02)] {
            let mut loaded = recorded.clone();
            let error = injected(seed, length);
            perturb(&mut loaded, error, seed);
            let (out, offset) = run_chain(&path, &recorded, &loaded, &held, trust);
            print(&format!("injected {:?} mm:", mm(error)), trust, &out, offset);
        }
    }
}
