//! Cross-crate tests: every adapter on real or generated files, MCAP round trips and streaming,
//! and malformed inputs, each asserting its specific error.

use hoiprior_core::stage::Stage as _;
use hoiprior_datasets::fixtures::{EgodexFixture, write_egodex, write_grab_flat};
use hoiprior_datasets::mcap_io::{McapEpisode, write_episode_file};
use hoiprior_datasets::{DatasetError, inspect, load_episode};
use hoiprior_e2e::{quest3_copy, shared_data};
use hoiprior_schemas::{KEYPOINT_PARENTS, Side, SourceKind};
use std::path::{Path, PathBuf};

fn egodex_file(dir: &Path, fx: &EgodexFixture) -> PathBuf {
    let d = dir.join("basic_pick_place");
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("7.hdf5");
    write_egodex(&p, fx).unwrap();
    p
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Expect an `Invalid` error whose path ends with `file`, field contains `field` and reason contains `reason`.
#[track_caller]
fn expect_invalid(r: hoiprior_datasets::Result<impl std::fmt::Debug>, file: &str, field: &str, reason: &str) {
    match r {
        Err(DatasetError::Invalid { path, field: f, reason: why }) => {
            assert!(path.to_string_lossy().ends_with(file), "path {} should end with {file}", path.display());
            assert!(f.contains(field), "field `{f}` should contain `{field}`");
            assert!(why.contains(reason), "reason `{why}` should contain `{reason}`");
        }
        other => panic!("expected Invalid({file}, {field}, {reason}), got {other:?}"),
    }
}

#[test]
fn egodex_reads_and_maps_joints() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture::default());
    let ep = load_episode(&p).unwrap().episode;
    assert_eq!(ep.len(), 90);
    assert_eq!(ep.meta.id, "egodex/basic_pick_place/7");
    assert_eq!(ep.meta.source, SourceKind::Egodex);
    assert_eq!(ep.valid_frames(Side::Left), 90);
    assert_eq!(ep.meta.annotations["llm_verbs"], "pick up, lift");
    // Middle finger chain: MCP→PIP→DIP→tip bone lengths of the generated hand (5, 3, 2.4 cm).
    let f = &ep.right[0];
    let k = |i: usize| f.keypoints[i].unwrap();
    assert!((dist(k(9), k(10)) - 0.05).abs() < 1e-4);
    assert!((dist(k(11), k(12)) - 0.024).abs() < 1e-4);
    // Tips have lower confidence than the other joints in the fixture.
    assert!(f.confidence[12] < f.confidence[9]);
    // World z is up: head above the hands.
    let cam = ep.camera_poses[0].unwrap();
    assert!(cam.translation[2] > k(0)[2] + 0.3);
    assert!(ep.meta.warnings.iter().any(|w| w.contains("video")));
    // The right wrist is at x > 0 in ARKit and stays so (the y-up rotation keeps x).
    assert!(k(0)[0] > 0.0);
}

#[test]
fn egodex_video_beside_file_is_referenced() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    std::fs::write(p.with_extension("mp4"), b"").unwrap();
    let ep = load_episode(&p).unwrap().episode;
    assert!(ep.camera_frames.iter().all(|f| f.is_some()));
    assert!(!ep.meta.warnings.iter().any(|w| w.contains("video")));
}

#[test]
fn egodex_to_mcap_round_trip_and_inspect_agree() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture::default());
    let loaded = load_episode(&p).unwrap();
    let out = tmp.path().join("out/ep.mcap");
    write_episode_file(&loaded, &out).unwrap();
    let a = inspect::inspect(&p).unwrap();
    let b = inspect::inspect(&out).unwrap();
    assert_eq!(b.source, SourceKind::Mcap);
    assert_eq!(b.origin, SourceKind::Egodex);
    assert_eq!((a.frames, &a.hands), (b.frames, &b.hands));
    let back = McapEpisode::open(&out).unwrap().load().unwrap();
    assert_eq!(back.episode.timestamps_ns, loaded.episode.timestamps_ns);
    assert_eq!(back.episode.right, loaded.episode.right);
    assert_eq!(back.episode.camera_poses, loaded.episode.camera_poses);
    assert_eq!(back.episode.meta.instruction, loaded.episode.meta.instruction);
    // No temp file left behind.
    let names: Vec<_> = std::fs::read_dir(tmp.path().join("out")).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

#[test]
fn mcap_streams_only_the_chunks_it_needs() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 3000, ..Default::default() });
    let out = tmp.path().join("long.mcap");
    write_episode_file(&load_episode(&p).unwrap(), &out).unwrap();
    let rec = McapEpisode::open(&out).unwrap();
    assert_eq!(rec.frame_count(), 3000);
    assert!(rec.chunk_count() > 4, "expected several chunks, got {}", rec.chunk_count());
    let t = (1500.0 * 1e9 / 30.0f64).round() as i64;
    let mut it = rec.frames_between(t, t + 1);
    let f = it.next().unwrap().unwrap();
    assert_eq!(f.timestamp_ns, t);
    assert!(f.left.is_some() && f.right.is_some() && f.camera_pose.is_some());
    assert!(it.next().is_none());
    assert!(it.chunks_decoded() <= 2, "decoded {} of {} chunks for one frame", it.chunks_decoded(), rec.chunk_count());
    assert_eq!(rec.frame_at(t).unwrap().unwrap(), f);
    // A full pass yields every frame exactly once, in order.
    let ts: Vec<i64> = rec.frames().map(|f| f.unwrap().timestamp_ns).collect();
    assert_eq!(ts.len(), 3000);
    assert!(ts.windows(2).all(|w| w[0] < w[1]));
}

#[test]
fn hot3d_quest3_sample_poses_umetrack_hands() {
    let Some(shared) = shared_data() else { return };
    let clip = shared.join("hot3d/Quest3/P0002_273c2819");
    let loaded = load_episode(&clip).unwrap();
    let ep = &loaded.episode;
    assert_eq!(ep.len(), 15);
    assert_eq!(ep.meta.hand_source, "umetrack");
    assert_eq!(ep.valid_frames(Side::Left), 15);
    assert_eq!(ep.valid_frames(Side::Right), 15);
    assert_eq!(ep.meta.cameras.len(), 2);
    assert_eq!(ep.meta.cameras[0].model, hoiprior_schemas::CameraModelKind::Fisheye624);
    // Bone lengths are stable across frames (a rigid skeleton), and plausible. The thumb CMC
    // pivots about UmeTrack's thumb joint 0, so wrist→CMC may change by micrometres.
    for side in Side::BOTH {
        let track = ep.hand(side);
        for (i, &p) in KEYPOINT_PARENTS.iter().enumerate().skip(1) {
            let lens: Vec<f64> = track.iter().map(|f| dist(f.keypoints[i].unwrap(), f.keypoints[p].unwrap())).collect();
            let (lo, hi) = lens.iter().fold((f64::MAX, f64::MIN), |(a, b), &l| (a.min(l), b.max(l)));
            assert!(hi - lo < if i == 1 { 1e-4 } else { 1e-6 }, "{side:?} bone {i}: {lo}..{hi}");
            assert!((0.005..0.13).contains(&lo), "{side:?} bone {i} length {lo}");
        }
        // The wrist keypoint is the wrist pose's translation.
        for f in track {
            let w = f.wrist.unwrap().translation;
            assert!(dist(w, f.keypoints[0].unwrap()) < 1e-9);
        }
    }
    // Left and right hands are mirror images: the palm normal (index MCP − wrist) × (little MCP −
    // wrist) points the same way relative to the thumb for both, i.e. the thumb lies on the
    // same side of the palm plane once mirrored.
    let side_of_thumb = |f: &hoiprior_schemas::HandFrame| {
        let k = |i: usize| nalgebra::Vector3::from(f.keypoints[i].unwrap());
        let n = (k(5) - k(0)).cross(&(k(17) - k(0)));
        n.dot(&(k(4) - k(0)))
    };
    assert!(side_of_thumb(&ep.left[0]) * side_of_thumb(&ep.right[0]) < 0.0, "mirrored hands flip the palm-frame handedness");
    // Objects: 6 tracked, 4 meshes in the library, 2 reported missing (not fatal).
    assert_eq!(ep.meta.objects.len(), 6);
    assert_eq!(loaded.meshes.len(), 4);
    assert_eq!(ep.meta.objects.iter().filter(|o| o.mesh_missing_reason.is_some()).count(), 2);
    assert!(ep.meta.warnings.iter().any(|w| w.contains("missing from the library")));
    assert!(ep.meta.objects.iter().filter_map(|o| o.mesh.as_ref()).all(|m| !m.watertight), "HOT3D scans are open");
    // z up: objects on the table, below the headset camera.
    let cam_z = ep.camera_poses[0].unwrap().translation[2];
    for track in ep.object_poses.values() {
        assert!(track[0].unwrap().translation[2] < cam_z);
    }
}

#[test]
fn hot3d_aria_sample_reads_mps_layout() {
    let Some(shared) = shared_data() else { return };
    let ep = load_episode(&shared.join("hot3d/Aria/P0003_c701bd11")).unwrap().episode;
    assert_eq!(ep.len(), 68);
    assert_eq!(ep.meta.annotations["headset"], "Aria");
    assert_eq!(ep.meta.source_frame.name, "aria_mps_world");
    assert_eq!(ep.meta.cameras[0].label, "camera-rgb");
    assert_eq!((ep.meta.cameras[0].width, ep.meta.cameras[0].height), (1408, 1408));
    assert!(ep.camera_poses.iter().all(Option::is_some));
    assert_eq!(ep.valid_frames(Side::Right), 68);
}

#[test]
fn hot3d_and_grab_convert_to_mcap_with_same_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let mut sources = vec![];
    let g = tmp.path().join("s1/mug.npz");
    std::fs::create_dir_all(g.parent().unwrap()).unwrap();
    write_grab_flat(&g, 100).unwrap();
    sources.push(g);
    if let Some(shared) = shared_data() {
        sources.push(shared.join("hot3d/Quest3/P0002_273c2819"));
        sources.push(shared.join("hot3d/Aria/P0003_c701bd11"));
    }
    for (i, src) in sources.iter().enumerate() {
        let out = tmp.path().join(format!("{i}.mcap"));
        let loaded = load_episode(src).unwrap();
        write_episode_file(&loaded, &out).unwrap();
        let a = inspect::inspect(src).unwrap();
        let b = inspect::inspect(&out).unwrap();
        assert_eq!(a.frames, b.frames, "{}", src.display());
        assert_eq!(a.hands, b.hands, "{}", src.display());
        assert_eq!(
            a.objects.iter().map(|o| o.posed_frames).collect::<Vec<_>>(),
            b.objects.iter().map(|o| o.posed_frames).collect::<Vec<_>>()
        );
        let rec = McapEpisode::open(&out).unwrap();
        for m in &loaded.meshes {
            assert_eq!(rec.mesh(&m.uid).unwrap().unwrap().bytes, m.bytes);
        }
    }
}

#[test]
fn grab_flat_reads_objects_and_needs_mano_for_hands() {
    let tmp = tempfile::tempdir().unwrap();
    let g = tmp.path().join("s1/mug.npz");
    std::fs::create_dir_all(g.parent().unwrap()).unwrap();
    write_grab_flat(&g, 100).unwrap();
    let ep = load_episode(&g).unwrap().episode;
    assert_eq!(ep.len(), 100);
    assert_eq!(ep.meta.fps, 120.0);
    assert_eq!(ep.meta.id, "grab/s1/mug");
    assert_eq!(ep.meta.instruction.as_deref(), Some("drink the mug"));
    assert_eq!(ep.valid_frames(Side::Right), 0);
    assert!(matches!(ep.right[0].params, Some(hoiprior_schemas::HandParams::Mano { pca: false, .. })));
    assert!(ep.meta.warnings.iter().any(|w| w.contains("MANO")));
    let obj = &ep.object_poses["mug"];
    assert!((obj[99].unwrap().translation[2] - (0.8 + 0.099)).abs() < 1e-5);
    assert_eq!(ep.meta.annotations["contact_frames"], "49");
}

// ---- malformed inputs: each asserts its specific error ----

fn modify_h5(path: &Path, f: impl FnOnce(&hdf5::File)) {
    let file = hdf5::File::open_rw(path).unwrap();
    f(&file);
}

#[test]
fn bad_egodex_missing_joint() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    modify_h5(&p, |f| f.unlink("transforms/rightThumbTip").unwrap());
    expect_invalid(load_episode(&p), "7.hdf5", "transforms/rightThumbTip", "missing");
}

#[test]
fn bad_egodex_wrong_shape() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    modify_h5(&p, |f| {
        f.unlink("transforms/leftHand").unwrap();
        f.new_dataset::<f32>().shape([10, 3, 4]).create("transforms/leftHand").unwrap().write_raw(&[0f32; 120]).unwrap();
    });
    expect_invalid(load_episode(&p), "7.hdf5", "transforms/leftHand", "expected (N, 4, 4)");
}

#[test]
fn bad_egodex_intrinsics_shape() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    modify_h5(&p, |f| {
        f.unlink("camera/intrinsic").unwrap();
        f.new_dataset::<f32>().shape([9]).create("camera/intrinsic").unwrap().write_raw(&[1f32; 9]).unwrap();
    });
    expect_invalid(load_episode(&p), "7.hdf5", "camera/intrinsic", "expected (3, 3)");
}

#[test]
fn bad_egodex_nan() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    modify_h5(&p, |f| {
        let ds = f.dataset("transforms/leftIndexFingerTip").unwrap();
        let mut v: Vec<f32> = ds.read_raw().unwrap();
        v[5 * 16 + 3] = f32::NAN;
        ds.write_raw(&v).unwrap();
    });
    expect_invalid(load_episode(&p), "7.hdf5", "transforms/leftIndexFingerTip", "non-finite");
}

#[test]
fn bad_egodex_millimetres() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, scale: 1000.0, ..Default::default() });
    expect_invalid(load_episode(&p), "7.hdf5", "hand joints", "millimetres");
}

#[test]
fn bad_egodex_frame_count_mismatch() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    modify_h5(&p, |f| {
        f.unlink("transforms/rightHand").unwrap();
        f.new_dataset::<f32>().shape([9, 4, 4]).create("transforms/rightHand").unwrap().write_raw(&[0f32; 144]).unwrap();
    });
    expect_invalid(load_episode(&p), "7.hdf5", "transforms/rightHand", "9 frames, but transforms/camera has 10");
}

#[test]
fn bad_egodex_not_rigid() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    modify_h5(&p, |f| {
        let ds = f.dataset("transforms/camera").unwrap();
        let mut v: Vec<f32> = ds.read_raw().unwrap();
        v[2 * 16] = 2.0; // scale the x axis of frame 2
        ds.write_raw(&v).unwrap();
    });
    expect_invalid(load_episode(&p), "7.hdf5", "transforms/camera", "frame 2: not a rigid transform");
}

#[test]
fn bad_egodex_confidence_range() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    modify_h5(&p, |f| {
        let ds = f.dataset("confidences/leftThumbTip").unwrap();
        ds.write_raw(&[1.5f32; 10]).unwrap();
    });
    expect_invalid(load_episode(&p), "7.hdf5", "confidences/leftThumbTip", "outside [0, 1]");
}

#[test]
fn bad_truncated_hdf5() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 10, ..Default::default() });
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    match load_episode(&p) {
        Err(DatasetError::Corrupt { path, format, .. }) => {
            assert_eq!(format, "HDF5");
            assert!(path.ends_with("7.hdf5"));
        }
        other => panic!("expected Corrupt HDF5, got {other:?}"),
    }
}

#[test]
fn bad_hot3d_timestamps_not_increasing() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(clip) = quest3_copy(tmp.path()) else { return };
    let f = clip.join("umetrack_hand_pose_trajectory.jsonl");
    let text = std::fs::read_to_string(&f).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.swap(3, 4);
    std::fs::write(&f, lines.join("\n")).unwrap();
    expect_invalid(load_episode(&clip), "umetrack_hand_pose_trajectory.jsonl", "timestamp_ns", "not strictly increasing at index 4");
}

#[test]
fn bad_hot3d_csv_value_and_quaternion() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(clip) = quest3_copy(tmp.path()) else { return };
    let f = clip.join("dynamic_objects.csv");
    let orig = std::fs::read_to_string(&f).unwrap();
    let mut lines: Vec<String> = orig.lines().map(String::from).collect();
    let mut cols: Vec<String> = lines[2].split(',').map(String::from).collect();
    cols[3] = "abc".into();
    lines[2] = cols.join(",");
    std::fs::write(&f, lines.join("\n")).unwrap();
    expect_invalid(load_episode(&clip), "dynamic_objects.csv", "row 2: t_wo_y[m]", "not a number");
    // Non-unit quaternion.
    let mut lines: Vec<String> = orig.lines().map(String::from).collect();
    let mut cols: Vec<String> = lines[1].split(',').map(String::from).collect();
    cols[5] = "3.0".into();
    lines[1] = cols.join(",");
    std::fs::write(&f, lines.join("\n")).unwrap();
    expect_invalid(load_episode(&clip), "dynamic_objects.csv", "row 1: q_wo", "quaternion norm");
}

#[test]
fn bad_hot3d_millimetre_wrist_and_unknown_headset() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(clip) = quest3_copy(tmp.path()) else { return };
    let f = clip.join("umetrack_hand_pose_trajectory.jsonl");
    let text = std::fs::read_to_string(&f).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let t = &mut v["hand_poses"]["0"]["wrist_xform"]["t_xyz"];
    for k in 0..3 {
        t[k] = serde_json::json!(t[k].as_f64().unwrap() * 1000.0 + 100.0);
    }
    let rest: Vec<&str> = text.lines().skip(1).collect();
    std::fs::write(&f, format!("{}\n{}", v, rest.join("\n"))).unwrap();
    expect_invalid(load_episode(&clip), "umetrack_hand_pose_trajectory.jsonl", "line 1: hand 0: wrist_xform.t_xyz", "millimetres");
    std::fs::write(&f, text).unwrap();
    std::fs::write(clip.join("metadata.json"), r#"{"headset": "Vive"}"#).unwrap();
    expect_invalid(load_episode(&clip), "metadata.json", "headset", "neither");
}

#[test]
fn bad_hot3d_broken_profile() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(clip) = quest3_copy(tmp.path()) else { return };
    std::fs::write(clip.join("umetrack_hand_user_profile.json"), r#"{"hand_model": {"joint_rotation_axes": []}}"#).unwrap();
    expect_invalid(load_episode(&clip), "umetrack_hand_user_profile.json", "hand_model", "invalid hand model");
}

#[test]
fn bad_mcap_truncated_and_foreign() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex_file(tmp.path(), &EgodexFixture { frames: 50, ..Default::default() });
    let out = tmp.path().join("a.mcap");
    write_episode_file(&load_episode(&p).unwrap(), &out).unwrap();
    let bytes = std::fs::read(&out).unwrap();
    let cut = tmp.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    match load_episode(&cut) {
        Err(DatasetError::Corrupt { path, format: "MCAP", .. }) => assert!(path.ends_with("cut.mcap")),
        other => panic!("expected Corrupt MCAP, got {other:?}"),
    }
    // A valid MCAP that is not one of ours.
    let foreign = tmp.path().join("foreign.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&foreign).unwrap())).unwrap();
    w.finish().unwrap();
    drop(w);
    expect_invalid(load_episode(&foreign), "foreign.mcap", "hoiprior.episode", "not a hoiprior recording");
    let garbage = tmp.path().join("g.mcap");
    std::fs::write(&garbage, b"definitely not mcap").unwrap();
    assert!(matches!(load_episode(&garbage), Err(DatasetError::UnknownSource { .. })));
}

#[test]
fn bad_paths_unknown_and_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let txt = tmp.path().join("notes.txt");
    std::fs::write(&txt, "x").unwrap();
    match load_episode(&txt) {
        Err(e @ DatasetError::UnknownSource { .. }) => assert!(e.to_string().starts_with(&txt.display().to_string())),
        other => panic!("{other:?}"),
    }
    let missing = tmp.path().join("nope.hdf5");
    match load_episode(&missing) {
        Err(DatasetError::Io { path, source, .. }) => {
            assert_eq!(path, missing);
            assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(load_episode(tmp.path()), Err(DatasetError::UnknownSource { .. })));
}

#[test]
fn bad_grab_pickled_original_gets_a_helpful_error() {
    let tmp = tempfile::tempdir().unwrap();
    // An npz whose arrays are pickled objects (dtype `|O`), like GRAB's own files.
    let p = tmp.path().join("orig.npz");
    {
        use std::io::Write;
        let f = std::fs::File::create(&p).unwrap();
        let mut z = zip::ZipWriter::new(f);
        z.start_file("rhand.npy", zip::write::FileOptions::default()).unwrap();
        let header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }";
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend((h.len() as u16).to_le_bytes());
        bytes.extend(h.as_bytes());
        bytes.extend(b"\x80\x02N.");
        z.write_all(&bytes).unwrap();
        z.finish().unwrap();
    }
    match load_episode(&p) {
        Err(e @ DatasetError::NeedsInput { .. }) => assert!(e.to_string().contains("python -m hoiprior.grab")),
        other => panic!("expected NeedsInput, got {other:?}"),
    }
}

#[test]
fn inspect_report_snapshot_hot3d_quest3() {
    let Some(shared) = shared_data() else { return };
    let mut r = inspect::inspect(&shared.join("hot3d/Quest3/P0002_273c2819")).unwrap();
    r.path = "<shared>/hot3d/Quest3/P0002_273c2819".into();
    for o in &mut r.objects {
        if let Some(m) = &mut o.mesh {
            m.uri = format!("<shared>/hot3d/object_library/{}.glb", o.uid);
        }
    }
    insta::assert_json_snapshot!(r);
}

#[test]
fn transitions_run_on_the_real_hot3d_clips() {
    let Some(shared) = shared_data() else { return };
    for clip in ["hot3d/Quest3/P0002_273c2819", "hot3d/Aria/P0003_c701bd11"] {
        let path = shared.join(clip);
        if !path.exists() {
            continue;
        }
        let ep = hoiprior_datasets::load_episode(&path).expect("clip loads").episode;
        let mut rep = hoiprior_core::stage::Collect::default();
        let out = hoiprior_transitions::Transitions::run(
            &hoiprior_transitions::Config::default(),
            &mut hoiprior_transitions::Input::from_episode(&ep),
            &mut rep,
        )
        .expect("transitions run");
        // Both clips run at about 30 frames per second of time; the Aria sample interleaves
        // near-duplicate frames (pairs 90 µs apart), which the stage averages to ~61 fps.
        assert!(out.fps > 25.0 && out.fps < 70.0, "{clip}: fps {}", out.fps);
        for h in out.hands.values() {
            assert_eq!(h.stats.frames, ep.len());
            for t in &h.transitions {
                assert!(t.frame < ep.len() && (0.0..=1.0).contains(&t.score));
            }
        }
    }
}
