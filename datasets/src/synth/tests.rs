use super::*;
use hoiprior_core::frames::iso_from_pose;

#[test]
fn reaches_stay_outside_the_target() {
    // Seed 11 draws mugs grasped by the handle on the far side (episodes 0 and 15), whose
    // straight reach went through the mug; the others reach straight.
    // Also at other sizes (the reach is planned against the scaled target).
    let plain = SynthConfig { render: false, ..Default::default() };
    let sized = SynthConfig { size_range: [0.95, 1.25], ..plain.clone() };
    let hand = open_hand_cached(Side::Right);
    let cases = (0..20).map(|i| (11, i, &plain)).chain((0..8).map(|i| (7, i, &plain))).chain((0..20).map(|i| (11, i, &sized)));
    for (seed, index, cfg) in cases {
        let t = generate(seed, index, cfg).truth;
        let kind = t.target_object().expect("a synthetic uid");
        let object = iso_from_pose(&t.object_poses[&t.target][0]);
        let [touch, _] = t.dwells["right"][0];
        let worst = (0..touch)
            .map(|f| (grasp::clearance(hand, kind, &object, &t.hand_poses["right"][f].pose()), f))
            .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a });
        assert!(worst.0 > 0.0, "{}: the hand is {:.2} mm inside {} at frame {} of the approach", t.id, -1e3 * worst.0, t.target, worst.1);
    }
}

#[test]
fn episodes_are_deterministic_and_physically_consistent() {
    let cfg = SynthConfig { render: false, ..Default::default() };
    for index in 0..16 {
        let a = generate(7, index, &cfg);
        let b = generate(7, index, &cfg);
        assert_eq!(a.truth, b.truth, "deterministic for a seed");
        let t = &a.truth;
        let tr = t.transitions["right"][0];
        let rel = t.releases["right"][0];
        assert!(tr < rel && rel < a.loaded.episode.len(), "{}: transition {tr}, release {rel}", t.id);
        let [touch, end] = t.dwells["right"][0];
        assert!(touch < end && end == tr, "{}: dwell {touch}..{end} ends at the transition {tr}", t.id);
        for [p0, p1] in &t.pauses["right"] {
            assert!(p1 < &touch && p0 < p1, "{}: the hesitation comes before the grasp", t.id);
        }
        // Contact at the transition: the grasp touches with fingerpads, without penetration.
        assert!(t.contact_fingerpads.len() >= 2, "{}: contacts {:?}", t.id, t.contact_fingerpads);
        assert!(t.transition_penetration <= 0.002, "{}: penetration {}", t.id, t.transition_penetration);
        // The object does not move before the grasp, and moves during the carry.
        let track = &t.object_poses[&t.target];
        for f in 0..tr {
            assert_eq!(track[f], track[0], "{}: object moved at frame {f}", t.id);
        }
        let lifted = iso_from_pose(&track[(tr + rel) / 2]).translation.vector - iso_from_pose(&track[0]).translation.vector;
        assert!(lifted.norm() > 0.05, "{}: object should move with the hand", t.id);
        // The hand at the transition is exactly the synthesized grasp (keypoints are stored).
        assert_eq!(t.hand_poses["right"][tr].keypoints.len(), 21);
        // Noise: glitches and dropouts stay outside the grasp window.
        for f in t.glitch_frames["right"].iter().chain(&t.dropout_frames["right"]) {
            assert!(*f + 5 < tr || *f > rel, "{}: corruption at {f} near the grasp ({tr}..{rel})", t.id);
        }
    }
}

#[test]
fn sized_targets_are_grasped_and_their_meshes_scaled() {
    let plain = SynthConfig { render: false, ..Default::default() };
    let sized = SynthConfig { size_range: [0.95, 1.25], ..plain.clone() };
    let mut scales = Vec::new();
    for index in 0..24 {
        let a = generate(5, index, &sized);
        let t = &a.truth;
        assert!((0.95..=1.25).contains(&t.target_scale), "{}: scale {}", t.id, t.target_scale);
        scales.push(t.target_scale);
        // The same grasp checks as for objects as built (the mug's handle is hooked by the
        // fingers' sides, not their pads, at any size: `contacts` is empty for it).
        let hook = t.region == "handle" && t.target.starts_with("mug");
        assert!(hook || t.contact_fingerpads.len() >= 2, "{} (scale {:.3}): contacts {:?}", t.id, t.target_scale, t.contact_fingerpads);
        assert!(t.transition_penetration <= 0.002, "{}: penetration {}", t.id, t.transition_penetration);
        // The recorded mesh is the kind's mesh scaled; the truth names it.
        let object = t.target_object().unwrap();
        let blob = a.loaded.meshes.iter().find(|m| m.uid == t.target).unwrap();
        let mesh = hoiprior_core::mesh::TriMesh::from_obj(std::str::from_utf8(&blob.bytes).unwrap()).unwrap();
        let built = object.kind.mesh();
        let ratio = (mesh.signed_volume() / built.signed_volume()).cbrt();
        assert!((ratio - t.target_scale).abs() < 1e-6, "{}: mesh scaled by {ratio}, truth says {}", t.id, t.target_scale);
        // The size is drawn from its own stream: the task and the scene are those of the
        // episode made without it.
        if index < 4 {
            let b = generate(5, index, &plain).truth;
            assert_eq!(b.target_scale, 1.0);
            assert_eq!((&b.target, &b.intent, &b.instruction), (&t.target, &t.intent, &t.instruction));
            assert_eq!(b.object_poses[&b.target][0], t.object_poses[&t.target][0]);
        }
    }
    let spread = scales.iter().copied().fold(f64::NEG_INFINITY, f64::max) - scales.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(spread > 0.2, "scales {scales:?}");
    assert!(check_size_range([0.95, 1.25]).is_none() && check_size_range([1.0, 1.0]).is_none());
    for bad in [[1.2, 1.0], [0.0, 1.0], [1.0, 3.0], [f64::NAN, 1.0]] {
        assert!(check_size_range(bad).is_some(), "{bad:?}");
    }
}

#[test]
fn egodex_layout_reads_back_to_the_same_tracks() {
    let ep = generate(4, 1, &SynthConfig { frames: 60, render: false, ..Default::default() });
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("synthetic");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("1.hdf5");
    crate::egodex_export::write_hdf5(&ep.loaded.episode, &path).unwrap();
    let back = crate::egodex::read(&path).unwrap().episode;
    let src = &ep.loaded.episode;
    assert_eq!(back.len(), src.len());
    assert_eq!(back.meta.instruction, src.meta.instruction);
    for side in Side::BOTH {
        for (a, b) in src.hand(side).iter().zip(back.hand(side)) {
            if !a.is_valid() {
                assert!(b.confidence.iter().all(|c| *c == 0.0), "a dropout reads back with confidence 0");
                continue;
            }
            for (p, q) in a.keypoints.iter().zip(&b.keypoints) {
                let (p, q) = (p.unwrap(), q.unwrap());
                let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                assert!(d < 1e-5, "{side:?}: keypoint moved by {d} m through the EgoDex layout");
            }
        }
    }
    for (a, b) in src.camera_poses.iter().zip(&back.camera_poses) {
        let (a, b) = (iso_from_pose(&a.unwrap()), iso_from_pose(&b.unwrap()));
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-5 && a.rotation.angle_to(&b.rotation) < 1e-5);
    }
}

#[test]
fn mcap_round_trip_reports_frames_and_hands() {
    let ep = generate(3, 0, &SynthConfig { frames: 60, width: 80, height: 60, ..Default::default() });
    let n = ep.loaded.episode.len();
    assert!((60..=150).contains(&n), "the script needs about 4.6 s: {n} frames");
    assert_eq!(ep.images.len(), n);
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join(format!("{}.mcap", ep.truth.id));
    crate::mcap_io::write_episode_file_with_images(&ep.loaded, &ep.images, &path).unwrap();
    let r = crate::inspect::inspect(&path).unwrap();
    assert_eq!(r.frames, n);
    assert_eq!(r.origin, SourceKind::Synthetic);
    let dropped = ep.truth.dropout_frames["right"].len();
    assert_eq!(r.hands["right"].valid_frames, n - dropped);
    assert_eq!(r.camera.as_ref().unwrap().image_frames, n, "every frame references its rendered image");
    assert_eq!(r.objects.len(), ep.loaded.episode.meta.objects.len());
    assert!(r.objects.iter().all(|o| o.mesh.as_ref().is_some_and(|m| m.watertight)));
}
