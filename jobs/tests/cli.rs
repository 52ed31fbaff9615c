//! The `hoi` binary end to end: inspect (text and JSON), convert, errors and exit codes.

use std::path::Path;
use std::process::Command;

fn hoi(args: &[&str]) -> std::process::Output {
    // Tests run in parallel threads: a child spawned while another thread is writing its HDF5
    // fixture inherits that file's descriptor (the HDF5 C library does not set close-on-exec) and
    // with it the writer's lock, so a later reader of that file would fail to lock it. Readers
    // here do not need HDF5's file locking.
    Command::new(env!("CARGO_BIN_EXE_hoi")).env("HDF5_USE_FILE_LOCKING", "FALSE").args(args).output().expect("run hoi")
}

fn egodex(dir: &Path) -> std::path::PathBuf {
    let d = dir.join("task");
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("1.hdf5");
    hoiprior_datasets::fixtures::write_egodex(&p, &hoiprior_datasets::fixtures::EgodexFixture { frames: 30, ..Default::default() })
        .unwrap();
    p
}

#[test]
fn inspect_json_has_the_documented_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex(tmp.path());
    let out = hoi(&["inspect", p.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in ["source", "frames", "fps", "hands", "objects", "warnings"] {
        assert!(v.get(k).is_some(), "missing key {k}");
    }
    assert_eq!(v["source"], "egodex");
    assert_eq!(v["frames"], 30);
    assert_eq!(v["hands"]["left"]["valid_frames"], 30);
    assert_eq!(v["hands"]["right"]["valid_frames"], 30);
    let text = hoi(&["inspect", p.to_str().unwrap()]);
    let s = String::from_utf8(text.stdout).unwrap();
    assert!(s.contains("egodex/task/1") && s.contains("valid     30"), "{s}");
}

#[test]
fn convert_then_inspect_reports_the_same_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex(tmp.path());
    let m = tmp.path().join("x.mcap");
    let out = hoi(&["convert", p.to_str().unwrap(), "--out", m.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("30 frames"));
    // Refuses to overwrite without --force; the existing file stays intact.
    let before = std::fs::read(&m).unwrap();
    let again = hoi(&["convert", p.to_str().unwrap(), "--out", m.to_str().unwrap()]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    assert_eq!(std::fs::read(&m).unwrap(), before);
    let a: serde_json::Value = serde_json::from_slice(&hoi(&["inspect", p.to_str().unwrap(), "--json"]).stdout).unwrap();
    let b: serde_json::Value = serde_json::from_slice(&hoi(&["inspect", m.to_str().unwrap(), "--json"]).stdout).unwrap();
    assert_eq!(b["source"], "mcap");
    assert_eq!(b["origin"], "egodex");
    assert_eq!(a["frames"], b["frames"]);
    assert_eq!(a["hands"], b["hands"]);
}

#[test]
fn bad_input_is_a_clear_error_with_exit_code_2() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("broken.hdf5");
    std::fs::write(&p, b"not hdf5").unwrap();
    let out = hoi(&["inspect", p.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.starts_with("error: ") && err.contains("broken.hdf5") && err.contains("HDF5"), "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn version_and_help() {
    let v = hoi(&["--version"]);
    assert!(String::from_utf8_lossy(&v.stdout).starts_with("hoi "));
    for sub in ["inspect", "convert", "demo", "export"] {
        let h = hoi(&[sub, "--help"]);
        assert!(h.status.success());
        assert!(String::from_utf8_lossy(&h.stdout).contains("Usage: hoi"));
    }
}

#[test]
fn ik_fits_the_open_hand_to_an_episode() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex(tmp.path());
    let out = hoi(&["ik", p.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["model"], "open");
    for h in v["hands"].as_array().unwrap() {
        assert_eq!(h["frames"], 30);
        assert_eq!(h["fitted"], 30);
        // The generated skeleton is not the open hand's, but close: within a centimetre.
        assert!(h["mean_error_mm"].as_f64().unwrap() < 10.0, "{h}");
    }
    let bad = hoi(&["ik", p.to_str().unwrap(), "--model", "smplx"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("smplx"));
}

#[test]
fn synth_writes_recordings_and_truth_deterministically() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |dir: &Path| {
        let out = hoi(&[
            "synth",
            "--out",
            dir.to_str().unwrap(),
            "--episodes",
            "2",
            "--seed",
            "5",
            "--frames-per-episode",
            "150",
            "--size",
            "96x72",
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let mut names: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        names.sort();
        names
    };
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let names = run(&a);
    assert_eq!(names, run(&b));
    assert_eq!(names.len(), 4, "{names:?}");
    for n in names.iter().filter(|n| n.ends_with(".truth.json")) {
        assert_eq!(std::fs::read(a.join(n)).unwrap(), std::fs::read(b.join(n)).unwrap(), "same seed, same truth");
    }
    let mcap = names.iter().find(|n| n.ends_with(".mcap")).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&hoi(&["inspect", a.join(mcap).to_str().unwrap(), "--json"]).stdout).unwrap();
    assert_eq!(v["frames"], 150);
    assert_eq!(v["origin"], "synthetic");
    assert!(v["hands"]["right"]["valid_frames"].as_u64().unwrap() >= 86);
    let bad = hoi(&["synth", "--out", a.to_str().unwrap(), "--size", "big"]);
    assert_eq!(bad.status.code(), Some(2));
    // Sized targets: the truth records the scale, the recording carries the scaled mesh.
    let c = tmp.path().join("c");
    let out = hoi(&["synth", "--out", c.to_str().unwrap(), "--episodes", "2", "--seed", "5", "--no-render", "--size-range", "1.1,1.2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for n in names.iter().filter(|n| n.ends_with(".truth.json")) {
        let t: serde_json::Value = serde_json::from_slice(&std::fs::read(c.join(n)).unwrap()).unwrap();
        let s = t["target_scale"].as_f64().unwrap();
        assert!((1.1..=1.2).contains(&s), "{n}: scale {s}");
        let plain: serde_json::Value = serde_json::from_slice(&std::fs::read(a.join(n)).unwrap()).unwrap();
        assert_eq!(plain["target_scale"].as_f64(), Some(1.0));
    }
    for bad_range in ["1.2,1.1", "big", "0.1,1"] {
        let bad = hoi(&["synth", "--out", c.to_str().unwrap(), "--size-range", bad_range]);
        assert_eq!(bad.status.code(), Some(2), "{bad_range}");
        assert!(String::from_utf8_lossy(&bad.stderr).contains("--size-range"), "{}", String::from_utf8_lossy(&bad.stderr));
    }
}

#[test]
fn synth_egodex_layout_reads_through_the_egodex_adapter() {
    let tmp = tempfile::tempdir().unwrap();
    let out = hoi(&[
        "synth",
        "--out",
        tmp.path().to_str().unwrap(),
        "--episodes",
        "1",
        "--seed",
        "2",
        "--frames-per-episode",
        "150",
        "--size",
        "64x48",
        "--format",
        "egodex",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let dir = tmp.path().join("synthetic");
    assert!(dir.join("0.mp4").metadata().unwrap().len() > 0, "the MP4 is written next to the HDF5");
    assert!(dir.join("0.truth.json").exists());
    let v: serde_json::Value = serde_json::from_slice(&hoi(&["inspect", dir.join("0.hdf5").to_str().unwrap(), "--json"]).stdout).unwrap();
    assert_eq!(v["source"], "egodex");
    assert_eq!(v["frames"], 150);
    assert_eq!(v["camera"]["image_frames"], 150);
    assert!(!v["warnings"].as_array().unwrap().iter().any(|w| w.as_str().unwrap().contains("video")), "{}", v["warnings"]);
    let bad = hoi(&["synth", "--out", tmp.path().to_str().unwrap(), "--format", "avi"]);
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn synth_mistakes_make_negative_test_files() {
    let tmp = tempfile::tempdir().unwrap();
    let make = |name: &str, mistake: &str| {
        let dir = tmp.path().join(name);
        let out = hoi(&[
            "synth",
            "--out",
            dir.to_str().unwrap(),
            "--episodes",
            "1",
            "--frames-per-episode",
            "60",
            "--size",
            "32x24",
            "--format",
            "egodex",
            "--mistake",
            mistake,
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        dir.join("synthetic/0.hdf5")
    };
    // Millimetres: the EgoDex adapter refuses the file, naming it and the unit problem.
    let mm = make("mm", "mm");
    let out = hoi(&["inspect", mm.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("0.hdf5") && err.contains("millimetres"), "{err}");
    // Frame mistake: readable, but the world is rotated: the hands end up beside the head, not below.
    let fr = make("frame", "frame");
    let good = tmp.path().join("good");
    assert!(
        hoi(&[
            "synth",
            "--out",
            good.to_str().unwrap(),
            "--episodes",
            "1",
            "--frames-per-episode",
            "60",
            "--size",
            "32x24",
            "--format",
            "egodex"
        ])
        .status
        .success()
    );
    let height = |p: &Path| {
        let ep = hoiprior_datasets::load_episode(p).unwrap().episode;
        ep.right.iter().find_map(|f| f.keypoints[0]).unwrap()[2]
    };
    let (bad_z, good_z) = (height(&fr), height(&good.join("synthetic/0.hdf5")));
    assert!((bad_z - good_z).abs() > 0.3, "frame mistake should move the hands: {bad_z} vs {good_z}");
    assert_eq!(hoi(&["synth", "--out", good.to_str().unwrap(), "--mistake", "mm"]).status.code(), Some(2));
}

#[test]
fn transitions_json_plot_and_eval_on_generated_episodes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("set");
    let d = dir.to_str().unwrap();
    let out = hoi(&["synth", "--out", d, "--episodes", "6", "--seed", "4", "--no-render"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut mcaps: Vec<_> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
    mcaps.sort();
    let first = mcaps[0].to_str().unwrap();
    let svg = tmp.path().join("plot.svg");
    let out = hoi(&["transitions", first, "--json", "--plot", svg.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let list = v["transitions"].as_array().unwrap();
    assert_eq!(list.len(), 1, "{v}");
    let t = &list[0];
    assert_eq!(t["hand"], "right");
    assert!(t["frame"].as_u64().is_some() && t["timestamp_ns"].as_i64().is_some());
    let score = t["score"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&score));
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
    // Text output and the paper mode.
    let out = hoi(&["transitions", first, "--mode", "paper"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("mode paper"));
    let out = hoi(&["transitions", first, "--mode", "fancy"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("paper or default"));
    let out = hoi(&["transitions", first, "--plot", tmp.path().join("p.png").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "only SVG plots are written");
    // Evaluation against the truth files, both modes.
    let out = hoi(&["eval", "transitions", d, "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["modes"]["default"]["episodes"], 6);
    assert!(v["modes"]["default"]["f1"].as_f64().unwrap() >= 0.95, "{v}");
    assert!(v["modes"]["paper"]["f1"].as_f64().unwrap() < v["modes"]["default"]["f1"].as_f64().unwrap());
    // A corrupt episode is reported and skipped, the rest is scored.
    std::fs::write(&mcaps[1], b"not an mcap").unwrap();
    let out = hoi(&["eval", "transitions", d, "--json", "--mode", "default"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["modes"]["default"]["episodes"], 5);
    assert!(v["errors"][0].as_str().unwrap().contains(mcaps[1].file_name().unwrap().to_str().unwrap()), "{v}");
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = hoi(&["eval", "transitions", empty.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "a folder without truth files is an error");
    assert!(String::from_utf8_lossy(&out.stderr).contains("no episodes with ground truth"));
}

#[test]
fn transitions_reads_egodex_files() {
    let tmp = tempfile::tempdir().unwrap();
    let p = egodex(tmp.path());
    let out = hoi(&["transitions", p.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["transitions"].is_array() && v["stats"]["left"]["frames"] == 30, "{v}");
}

/// One rendered synthetic episode (seed 7, 200×150) in a temporary folder: (folder guard, set
/// folder, episode path).
fn one_rendered_episode() -> (tempfile::TempDir, std::path::PathBuf, std::path::PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("set");
    let out = hoi(&["synth", "--out", dir.to_str().unwrap(), "--episodes", "1", "--seed", "7", "--size", "200x150"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ep = dir.join("synth-7-0000.mcap");
    (tmp, dir, ep)
}

#[test]
fn lift_writes_meshes_masks_and_a_summary_and_eval_scores_them() {
    let (tmp, dir, ep) = one_rendered_episode();
    let lifted = tmp.path().join("lifted");
    let out = hoi(&["lift", ep.to_str().unwrap(), "--out", lifted.to_str().unwrap(), "--mesh", "tsdf", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let on_disk: serde_json::Value = serde_json::from_slice(&std::fs::read(lifted.join("summary.json")).unwrap()).unwrap();
    assert_eq!(v, on_disk);
    let obj = &v["objects"][0];
    for k in ["mesh", "T_world_from_object", "quality", "method", "depth_source", "support_plane", "frames"] {
        assert!(!obj[k].is_null(), "objects[0].{k} missing in {obj}");
    }
    let mesh = lifted.join(obj["mesh"].as_str().unwrap());
    assert!(std::fs::read_to_string(&mesh).unwrap().starts_with("ply"));
    assert!(std::fs::read_to_string(mesh.to_str().unwrap().replace(".mesh.ply", ".points.ply")).unwrap().starts_with("ply"));
    let masks = std::fs::read_dir(mesh.to_str().unwrap().replace(".mesh.ply", ".masks")).unwrap().count();
    assert_eq!(masks, obj["quality"]["views"].as_u64().unwrap() as usize);
    assert!(!std::fs::read_dir(&lifted).unwrap().any(|e| e.unwrap().file_name().to_string_lossy().ends_with(".tmp")));

    let out = hoi(&["eval", "lift", dir.to_str().unwrap(), "--mesh", "tsdf", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let acc = v["groups"]["all"]["accuracy_mm"].as_f64().unwrap();
    assert!(acc > 0.0 && acc < 3.0, "accuracy {acc} mm");

    // A file without pixels is a clear error naming it.
    let grab = tmp.path().join("g.npz");
    hoiprior_datasets::fixtures::write_grab_flat(&grab, 20).unwrap();
    let out = hoi(&["lift", grab.to_str().unwrap(), "--out", lifted.to_str().unwrap(), "--frame", "5"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("g.npz") && err.contains("no pixels"), "{err}");
}

#[test]
fn align_takes_a_lift_folder_and_eval_reports_before_and_after() {
    let (tmp, _dir, ep) = one_rendered_episode();
    let lifted = tmp.path().join("lifted");
    let out = hoi(&["lift", ep.to_str().unwrap(), "--out", lifted.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let aligned = tmp.path().join("aligned");
    let out = hoi(&["align", ep.to_str().unwrap(), "--object", lifted.to_str().unwrap(), "--out", aligned.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let on_disk: serde_json::Value = serde_json::from_slice(&std::fs::read(aligned.join("summary.json")).unwrap()).unwrap();
    assert_eq!(v, on_disk);
    let g = &v["grasps"][0];
    for k in ["before", "after", "object_offset_m", "iterations", "T_world_from_object", "attracted"] {
        assert!(!g[k].is_null(), "grasps[0].{k} missing in {g}");
    }
    for k in ["penetration_depth_cm", "intersection_volume_cm3", "contact_ratio"] {
        assert!(g["after"][k].is_number(), "after.{k}");
    }
    assert!(g["after"]["penetration_depth_cm"].as_f64().unwrap() < 0.3, "{g}");
    // The IK targets average the grasp frame with the held frames after it (0.2 s at 30 fps).
    let ik_frames = g["ik_frames"].as_u64().unwrap();
    assert!((2..=7).contains(&ik_frames), "ik_frames {ik_frames}");
    assert!(g["polished"].is_boolean(), "{g}");

    // The lifted object into a prior dataset (export with the lift folder).
    let ds = tmp.path().join("prior");
    let out = hoi(&["export", ep.to_str().unwrap(), "--object", lifted.to_str().unwrap(), "--out", ds.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let lift: serde_json::Value = serde_json::from_slice(&std::fs::read(lifted.join("summary.json")).unwrap()).unwrap();
    assert_eq!(v["row"]["grasps"][0]["object"], lift["objects"][0]["uid"]);
    let prov = hoiprior_datasets::prior::read(std::path::Path::new(v["file"].as_str().unwrap())).unwrap().provenance;
    assert!(prov.stages.contains_key("lift") && prov.stages.contains_key("export"), "{prov:?}");

    // A mesh file needs its pose; a bad pose is a clear error.
    let mesh = lifted.join("object.ply");
    let out = hoi(&["align", ep.to_str().unwrap(), "--object", mesh.to_str().unwrap(), "--frame", "3"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--pose"), "{}", String::from_utf8_lossy(&out.stderr));

    let out = hoi(&["synth", "--out", tmp.path().join("g").to_str().unwrap(), "--episodes", "3", "--seed", "5", "--no-render"]);
    assert!(out.status.success());
    let out = hoi(&["eval", "align", tmp.path().join("g").to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["grasps"].as_u64(), Some(3));
    assert!(v["after_penetration_cm"].as_f64().unwrap() < v["before_penetration_cm"].as_f64().unwrap() + 0.05);
    assert_eq!(v["articulation_noise_rad"].as_f64(), Some(0.05));
    // The constrained mean is over the grasps with a constrained direction, counted.
    let rows = v["rows"].as_array().unwrap();
    let constrained = rows.iter().filter(|r| r["constrained_directions"].as_u64().unwrap() > 0).count();
    assert_eq!(v["constrained_grasps"].as_u64(), Some(constrained as u64));
    // The pose noise is an option (0: the IK fit of the tracked keypoints as it is); a
    // negative one is refused.
    let out = hoi(&["eval", "align", tmp.path().join("g").to_str().unwrap(), "--json", "--pose-noise-rad", "0"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["articulation_noise_rad"].as_f64(), Some(0.0));
    assert_eq!(v["true_hand"].as_bool(), Some(false));
    // From the true hand (the solver's floor): every grasp aligned, none worse off than the
    // offset it was given.
    let out = hoi(&["eval", "align", tmp.path().join("g").to_str().unwrap(), "--json", "--true-hand"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let t: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(t["true_hand"].as_bool(), Some(true));
    assert_eq!(t["grasps"].as_u64(), Some(3));
    assert!(t["offset_error_full_mm"].as_f64().unwrap() < t["mean_perturbation_mm"].as_f64().unwrap(), "{t}");
    // The true hand on the object not moved: every grasp holds as given and is polished.
    let out = hoi(&["eval", "align", tmp.path().join("g").to_str().unwrap(), "--json", "--true-hand", "--max-offset-mm", "0.001"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let t: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(t["polished"].as_u64(), Some(3), "{t}");
    assert!(t["rows"].as_array().unwrap().iter().all(|r| r["polished"].as_bool() == Some(true)), "{t}");
    let out = hoi(&["eval", "align", tmp.path().join("g").to_str().unwrap(), "--pose-noise-rad=-0.1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--pose-noise-rad"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn export_builds_a_dataset_and_eval_propagate_scores_it() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("synth");
    let ds = tmp.path().join("prior");
    let out = hoi(&["synth", "--out", d.to_str().unwrap(), "--episodes", "2", "--seed", "8", "--no-render"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let ep = d.join("synth-8-0000.mcap");
    let out = hoi(&["export", ep.to_str().unwrap(), "--out", ds.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["row"]["id"], "synth-8-0000");
    assert!(std::path::Path::new(v["file"].as_str().unwrap()).exists());
    assert!(ds.join("manifest.jsonl").exists() && ds.join("meta/info.json").exists());
    let text =
        String::from_utf8_lossy(&hoi(&["export", d.join("synth-8-0001.mcap").to_str().unwrap(), "--out", ds.to_str().unwrap()]).stdout)
            .to_string();
    assert!(text.contains("exported synth-8-0001") && text.contains("split"), "{text}");
    assert_eq!(std::fs::read_to_string(ds.join("manifest.jsonl")).unwrap().lines().count(), 2);
    // Bad inputs: clear errors with exit code 2.
    let bad = hoi(&["export", ep.to_str().unwrap(), "--out", ds.to_str().unwrap(), "--object", "nowhere.ply"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("nowhere.ply"));
    let cfg = tmp.path().join("bad.json");
    std::fs::write(&cfg, r#"{"propagate": {"window_frames": 0}}"#).unwrap();
    let bad = hoi(&["export", ep.to_str().unwrap(), "--out", ds.to_str().unwrap(), "--config", cfg.to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("window_frames"));
    let out = hoi(&["eval", "propagate", d.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["episodes"], 2);
    assert!(v["motion_error_max_mm"].as_f64().unwrap() < 5.0, "{v}");
}
