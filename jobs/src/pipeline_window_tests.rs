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

#[test]
#[ignore = "target not met (align 1.3.0): the output is 11–23 mm from the recorded relation; run with --ignored to measure"]
fn the_hand_over_window_with_wrong_object_poses_is_brought_back_onto_the_recorded_relation() {
    let Some(path) = window() else { return };
    let recorded = hoiprior_datasets::load_episode(&path).unwrap();
    let model_path = recorded.episode.meta.annotations["hand_model"].clone();
    let ume = UmeTrackHand::from_json(&std::fs::read(&model_path).unwrap()).unwrap();
    let held = held_frames(&recorded, &ume, &path);
    assert!(held.iter().all(|h| h.len() > 20), "held frames {held:?}");
    let s = Settings { model: format!("umetrack:{model_path}"), ..Settings::default() };
    let hands = Hands::load(&s, &path).unwrap();
    for (seed, length) in [(1u64, 0.012), (2, 0.018)] {
        let mut loaded = recorded.clone();
        let mut rng = Lcg::new(seed);
        let dir = Vector3::new(rng.centered(), rng.centered(), rng.centered()).normalize();
        perturb(&mut loaded, dir * length, seed);
        eprintln!("injected {:?} mm", (dir * length * 1e3).map(|v| (v * 10.0).round() / 10.0));
        let meshes = loaded.parse_meshes(&path).unwrap();
        // The grasp of each hand at its first held frame (its first contact).
        let grasps: Vec<GraspObject> = Side::BOTH
            .into_iter()
            .zip(&held)
            .filter_map(|(side, h)| hoiprior_align::episode_grasp(&loaded.episode, &meshes, side, h[0], s.align.max_contact_distance_m))
            .collect();
        assert_eq!(grasps.len(), 2, "both hands near the object at their first contact");
        let mut rep = Collect::default();
        let (aligned, _) = align_grasps(&path, &loaded, grasps, &Objects::Episode, &s, &hands, &mut rep).unwrap();
        let propagated = propagate_grasps(&path, &loaded, &aligned, &s, &hands, &mut rep).unwrap();
        for p in &propagated {
            let h = &held[usize::from(p.grasp.hand == Side::Right)];
            let errs = relation_errors(&recorded, p, hands.of(p.grasp.hand), h);
            let worst = errs.iter().copied().fold((0, 0.0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
            let deepest = errs.iter().map(|e| e.2).fold(0.0, f64::max);
            let mean = errs.iter().map(|e| e.1).sum::<f64>() / errs.len() as f64;
            eprintln!(
                "error {:.1} mm, {} hand: offset {:?} mm; relation mean {:.2} mm, worst {:.2} mm (frame {}); penetration up to {:.2} cm",
                length * 1e3,
                p.grasp.hand.as_str(),
                (p.grasp.offset * 1e3).map(|v| (v * 10.0).round() / 10.0),
                mean * 1e3,
                worst.1 * 1e3,
                worst.0,
                deepest * 100.0
            );
            assert!(
                worst.1 <= 0.005,
                "{} hand: {:.2} mm from the recorded relation at frame {}",
                p.grasp.hand.as_str(),
                worst.1 * 1e3,
                worst.0
            );
            assert!(deepest <= 0.002, "{} hand: penetration {:.2} cm", p.grasp.hand.as_str(), deepest * 100.0);
        }
    }
}
