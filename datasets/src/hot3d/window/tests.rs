use super::*;
use npyz::WriterBuilder;

/// The real fixture (`../shared/data/hot3d/Aria_window/...`), or `None` with a message.
fn fixture() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/hot3d/Aria_window/P0001_4bf4e21a/window_f190_f369.npz");
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipped: {} is absent (the shared HOT3D window fixture)", p.display());
        None
    }
}

/// Arrays of a small synthetic window: `n` frames of both hands and an object.
fn arrays(n: usize) -> BTreeMap<String, (Vec<u64>, Vec<f64>)> {
    let n64 = n as u64;
    let mut m = BTreeMap::new();
    m.insert("t_s".to_string(), (vec![n64], (0..n).map(|i| 6.0 + i as f64 / 30.0).collect()));
    m.insert("object_t_world".into(), (vec![n64, 3], (0..n).flat_map(|i| [0.0, -0.5, -0.6 + 0.01 * i as f64]).collect()));
    m.insert("object_q_wxyz_world".into(), (vec![n64, 4], (0..n).flat_map(|_| [1.0, 0.0, 0.0, 0.0]).collect()));
    for (p, x) in [("left", -0.1), ("right", 0.1)] {
        m.insert(format!("{p}_wrist_t_world"), (vec![n64, 3], (0..n).flat_map(|_| [x, -0.4, -0.5]).collect()));
        m.insert(format!("{p}_wrist_q_wxyz_world"), (vec![n64, 4], (0..n).flat_map(|_| [0.0, 0.0, 0.0, 1.0]).collect()));
        m.insert(format!("{p}_umetrack_joint_angles"), (vec![n64, 22], vec![0.1; n * 22]));
    }
    m
}

fn write(path: &Path, arrays: &BTreeMap<String, (Vec<u64>, Vec<f64>)>) {
    let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
    let opts = zip::write::FileOptions::default();
    for (name, (shape, data)) in arrays {
        let mut w = npz.array::<f64>(name, opts).unwrap().default_dtype().shape(shape).begin_nd().unwrap();
        w.extend(data.iter().copied()).unwrap();
        w.finish().unwrap();
    }
    for (k, v) in [("object_uid", "42"), ("object_name", "toy")] {
        let mut w = npz.array::<u8>(k, opts).unwrap().default_dtype().shape(&[v.len() as u64]).begin_nd().unwrap();
        w.extend(v.bytes()).unwrap();
        w.finish().unwrap();
    }
}

fn generic_model() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data").join(GENERIC_HAND_MODEL);
    p.exists().then_some(p)
}

#[test]
fn the_real_window_reads_into_a_posed_episode_through_load_episode() {
    let Some(path) = fixture() else { return };
    assert!(is_window_npz(&path));
    assert_eq!(crate::detect_source(&path).unwrap(), SourceKind::Hot3d);
    let loaded = crate::load_episode(&path).unwrap();
    let ep = &loaded.episode;
    assert_eq!(ep.len(), 180);
    assert_eq!(ep.meta.id, "hot3d/P0001_4bf4e21a/window_f190_f369");
    assert_eq!(ep.meta.hand_source, "umetrack");
    assert!((ep.meta.fps - 30.0).abs() < 0.5, "{}", ep.meta.fps);
    assert_eq!(ep.meta.annotations.get("recording_frames").map(String::as_str), Some("190..=369"));
    // Both hands posed at every frame, hand-sized (wrist → middle MCP ≈ 9 cm).
    for side in Side::BOTH {
        for f in ep.hand(side) {
            let (w, m) = (f.keypoints[0].unwrap(), f.keypoints[9].unwrap());
            let d = ((w[0] - m[0]).powi(2) + (w[1] - m[1]).powi(2) + (w[2] - m[2]).powi(2)).sqrt();
            assert!((0.06..0.12).contains(&d), "{side:?} wrist→MCP {d}");
            assert!(matches!(&f.params, Some(HandParams::Umetrack { joint_angles }) if joint_angles.len() == 22));
        }
    }
    // The object with its track and its scan from the library.
    let track = &ep.object_poses["106957734975303"];
    assert!(track.iter().all(Option::is_some));
    assert_eq!(ep.meta.objects[0].name, "puzzle_toy");
    assert!(ep.meta.objects[0].mesh.as_ref().is_some_and(|m| !m.watertight));
    assert_eq!(loaded.meshes.len(), 1);
    // The right hand is the mirrored model: in its wrist frame the index knuckle lies on the
    // other side (x) from the left hand's.
    let local_x = |f: &HandFrame| {
        let k = f.keypoints[5].unwrap();
        (iso_from_pose(f.wrist.as_ref().unwrap()).inverse() * nalgebra::Point3::from(k)).x
    };
    for (l, r) in ep.left.iter().zip(&ep.right) {
        assert!(local_x(l) * local_x(r) < 0.0, "{} {}", local_x(l), local_x(r));
    }
}

#[test]
fn a_synthetic_window_reads_and_names_the_hand_model() {
    let Some(model) = generic_model() else {
        eprintln!("skipped: the generic UmeTrack model is absent");
        return;
    };
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("w.npz");
    write(&path, &arrays(6));
    assert!(is_window_npz(&path));
    let ep = read_with(&path, &WindowOptions { hand_model: Some(model.clone()) }).unwrap().episode;
    assert_eq!(ep.len(), 6);
    assert_eq!(ep.timestamps_ns[1] - ep.timestamps_ns[0], 33_333_333);
    assert_eq!(ep.meta.annotations["hand_model"], model.to_string_lossy());
    assert!(ep.left.iter().chain(&ep.right).all(|f| f.keypoints.iter().all(Option::is_some)));
    assert_eq!(ep.meta.objects[0].name, "toy");
    assert!(ep.meta.warnings.iter().any(|w| w.contains("object_library") || w.contains("missing")), "{:?}", ep.meta.warnings);
}

#[test]
fn without_a_hand_model_the_hands_keep_wrists_and_angles() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("w.npz");
    write(&path, &arrays(4));
    let ep = read(&path).unwrap().episode;
    assert_eq!(ep.meta.hand_source, "umetrack_needs_model");
    assert!(ep.left.iter().all(|f| f.wrist.is_some() && f.keypoints.iter().all(Option::is_none)));
    assert!(ep.meta.warnings.iter().any(|w| w.contains("no UmeTrack hand model")));
}

#[test]
fn a_grab_npz_is_not_a_window() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("mug.npz");
    crate::fixtures::write_grab_flat(&path, 3).unwrap();
    assert!(!is_window_npz(&path));
    assert_eq!(crate::detect_source(&path).unwrap(), SourceKind::Grab);
}

/// Corrupt one value of one array; the error names the file, the array and the frame.
fn expect_error(edit: impl FnOnce(&mut BTreeMap<String, (Vec<u64>, Vec<f64>)>), field: &str, words: &[&str]) {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("bad.npz");
    let mut a = arrays(5);
    edit(&mut a);
    write(&path, &a);
    let e = read(&path).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(&e, DatasetError::Invalid { field: f, .. } if f == field), "{msg}");
    assert!(msg.contains("bad.npz"), "{msg}");
    for w in words {
        assert!(msg.contains(w), "{msg} lacks {w:?}");
    }
}

#[test]
fn bad_values_are_errors_naming_file_field_and_frame() {
    expect_error(|a| a.get_mut("object_q_wxyz_world").unwrap().1[8..12].fill(0.0), "object_q_wxyz_world", &["frame 2", "zero quaternion"]);
    expect_error(|a| a.get_mut("left_wrist_t_world").unwrap().1[10] = f64::NAN, "left_wrist_t_world", &["frame 3", "non-finite"]);
    expect_error(|a| a.get_mut("t_s").unwrap().1[3] = 6.0, "t_s", &["frame 3", "does not increase"]);
    expect_error(|a| a.get_mut("right_wrist_q_wxyz_world").unwrap().1[0] = 2.0, "right_wrist_q_wxyz_world", &["frame 0", "norm"]);
    expect_error(|a| a.get_mut("object_t_world").unwrap().1[4] = 900.0, "object_t_world", &["frame 1", "millimetres"]);
    expect_error(
        |a| {
            a.insert("right_umetrack_joint_angles".into(), (vec![5, 20], vec![0.0; 100]));
        },
        "right_umetrack_joint_angles",
        &["shape [5, 20]", "(5, 22)"],
    );
    expect_error(
        |a| {
            a.remove("left_wrist_q_wxyz_world");
        },
        "left_wrist_q_wxyz_world",
        &["missing"],
    );
}
