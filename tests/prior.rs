//! Stages `propagate` and `export` across crates: the propagated sequence against synthetic
//! truth, the prior file's round trip and errors, the per-joint signed-distance vectors against
//! a brute-force computation, the dataset folder (manifest, info, splits).

use hoiprior_datasets::mcap_io::write_episode_file;
use hoiprior_datasets::prior::{Data, PriorEpisode, PriorError as ExportError, read, write};
use hoiprior_datasets::synth::{SynthConfig, generate};
use hoiprior_jobs::pipeline::{Objects, Settings, build_prior, prior_episode, propagate_truth};
use nalgebra::Vector3;
use std::path::Path;

fn no_render() -> SynthConfig {
    SynthConfig { render: false, ..SynthConfig::default() }
}

#[test]
fn propagated_sequences_reproduce_the_true_motion() {
    let s = Settings::default();
    // (11, 15): a mug held by its handle on the far side (the reach goes over the mug).
    for (seed, index) in [(3, 0), (3, 1), (3, 2), (4, 0), (4, 1), (4, 2), (11, 15)] {
        let ep = generate(seed, index, &no_render());
        let (sc, report) = propagate_truth(Path::new("synthetic"), &ep.loaded, &ep.truth, &s).unwrap();
        eprintln!("{seed}/{index}: {sc:?}");
        // The object through manipulation within the 3 mm / 2° target at every frame (align's
        // error at the transition included; the README has the held-out figures).
        assert!(sc.scored_frames > 20, "{sc:?}");
        assert!(sc.object_error_mean_mm < 2.0 && sc.object_error_max_mm < 3.0, "{sc:?}");
        assert!(sc.motion_error_max_mm < 3.0, "{sc:?}");
        assert!(sc.rotation_error_mean_deg < 1.5 && sc.rotation_error_max_deg < 2.0, "{sc:?}");
        // No approach frame deeper than 0.3 cm; the touching fingerpads touch at the transition.
        assert!(sc.max_approach_penetration_cm <= 0.3, "{sc:?}");
        // The reference: the true hand itself stays (nearly) out of the object on its approach.
        assert!(sc.true_approach_penetration_cm <= 0.1, "{sc:?}");
        assert!(sc.true_contacts.iter().all(|c| sc.contacts_at_transition.contains(c)), "{sc:?}");
        assert!(sc.release_error_frames.abs() <= 4, "{sc:?}");
        assert_eq!(report.frames.len(), ep.loaded.episode.len());
        assert_eq!(report.transition_frame, ep.truth.transitions["right"][0]);
    }
}

/// An exported synthetic episode (its own object, detected transition).
fn built(dir: &Path, seed: u64, index: usize) -> (std::path::PathBuf, hoiprior_jobs::pipeline::Built) {
    let ep = generate(seed, index, &no_render());
    let path = dir.join(format!("{}.mcap", ep.truth.id));
    write_episode_file(&ep.loaded, &path).unwrap();
    let b = build_prior(&path, &ep.loaded, &Objects::Episode, &Settings::default()).unwrap();
    (path, b)
}

#[test]
fn prior_file_round_trips_and_refuses_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let (_, b) = built(dir.path(), 5, 0);
    let file = dir.path().join("0.hdf5");
    write(&b.prior, &file).unwrap();
    let back = read(&file).unwrap();
    assert_eq!(back, b.prior, "write → read gives identical arrays and attributes");
    let g = &back.grasps[0];
    assert_eq!(g.grasp["root_translation"].shape, vec![50, 3]);
    assert_eq!(g.full["keypoints"].shape, vec![back.transforms["camera"].shape[0], 21, 3]);
    assert!(back.attrs["llm_description"].len() > 3);
    assert!(back.provenance.stages.contains_key("align") && back.provenance.stages.contains_key("propagate"));

    // Another major schema version: a clear error naming the file.
    let mut newer: PriorEpisode = b.prior.clone();
    newer.schema_version = "9.0.0".into();
    let f9 = dir.path().join("9.hdf5");
    write(&newer, &f9).unwrap();
    let e = read(&f9).unwrap_err();
    assert!(matches!(e, ExportError::SchemaVersion { .. }), "{e}");
    assert!(e.to_string().contains("9.hdf5") && e.to_string().contains("9.0.0"), "{e}");

    // Truncated: a clear error naming the file.
    let bytes = std::fs::read(&file).unwrap();
    let cut = dir.path().join("cut.hdf5");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = read(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.hdf5") && e.contains("truncated"), "{e}");

    // Not a prior file at all.
    let junk = dir.path().join("junk.hdf5");
    std::fs::write(&junk, b"not hdf5").unwrap();
    assert!(read(&junk).unwrap_err().to_string().contains("junk.hdf5"));
}

/// Closest point on triangle `abc` to `p` (Ericson, Real-Time Collision Detection 5.1.5).
fn closest_on_triangle(p: Vector3<f64>, a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>) -> Vector3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Generalized winding number of a closed mesh at `p` (1 inside, 0 outside).
fn winding(p: Vector3<f64>, v: &[Vector3<f64>], f: &[[u32; 3]]) -> f64 {
    let mut w = 0.0;
    for t in f {
        let (a, b, c) = (v[t[0] as usize] - p, v[t[1] as usize] - p, v[t[2] as usize] - p);
        let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
        let num = a.dot(&b.cross(&c));
        let den = la * lb * lc + a.dot(&b) * lc + b.dot(&c) * la + c.dot(&a) * lb;
        w += 2.0 * num.atan2(den);
    }
    w / (4.0 * std::f64::consts::PI)
}

#[test]
fn joint_signed_distance_vectors_match_brute_force() {
    let dir = tempfile::tempdir().unwrap();
    let (_, b) = built(dir.path(), 5, 1);
    let g = &b.prior.grasps[0];
    let f32s = |name: &str, part: &std::collections::BTreeMap<String, hoiprior_datasets::prior::Array>| -> Vec<f64> {
        part[name].f32_values().unwrap().iter().map(|&x| x as f64).collect()
    };
    let verts: Vec<Vector3<f64>> = f32s("vertices", &g.object_arrays).chunks(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect();
    let Data::U32(faces) = &g.object_arrays["faces"].data else { panic!("faces are uint32") };
    let faces: Vec<[u32; 3]> = faces.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let (kp, t, r6, vecs, sdf) = (
        f32s("keypoints", &g.full),
        f32s("object_translation", &g.full),
        f32s("object_rot_6d", &g.full),
        f32s("joint_sdf_vectors", &g.full),
        f32s("joint_sdf", &g.full),
    );
    let n = g.full["phase"].shape[0];
    let mut worst = 0.0f64;
    // Every 7th frame, all 21 joints.
    for f in (0..n).step_by(7) {
        let r: [f64; 6] = r6[f * 6..f * 6 + 6].try_into().unwrap();
        let rot = hoiprior_core::frames::rotation_from_6d(&r).unwrap();
        let pos = Vector3::new(t[f * 3], t[f * 3 + 1], t[f * 3 + 2]);
        for k in 0..21 {
            let o = (f * 21 + k) * 3;
            let p = Vector3::new(kp[o], kp[o + 1], kp[o + 2]);
            let local = rot.inverse() * (p - pos);
            let closest = faces
                .iter()
                .map(|tr| closest_on_triangle(local, verts[tr[0] as usize], verts[tr[1] as usize], verts[tr[2] as usize]))
                // Degenerate (zero-area) triangles give NaN; their edges belong to neighbours.
                .filter(|c| c.iter().all(|x| x.is_finite()))
                .min_by(|a, b| (local - a).norm().total_cmp(&(local - b).norm()))
                .unwrap();
            let expected = rot * (local - closest);
            let got = Vector3::new(vecs[o], vecs[o + 1], vecs[o + 2]);
            worst = worst.max((got - expected).norm());
            let inside = winding(local, &verts, &faces) > 0.5;
            let d = sdf[f * 21 + k];
            assert!((d.abs() - expected.norm()).abs() < 2e-4, "frame {f} joint {k}: |sdf| {d} vs {}", expected.norm());
            if expected.norm() > 1e-4 {
                assert_eq!(d < 0.0, inside, "frame {f} joint {k}: sign of {d}");
            }
        }
    }
    // float32 storage and the mesh's own float32 BVH: agreement to a fraction of a millimetre.
    assert!(worst < 2e-4, "worst vector difference {worst} m");
}

#[test]
fn dataset_folder_has_manifest_info_and_stable_splits() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("prior");
    let mut ids = Vec::new();
    for i in 0..2 {
        let ep = generate(6, i, &no_render());
        let path = dir.path().join(format!("{}.mcap", ep.truth.id));
        write_episode_file(&ep.loaded, &path).unwrap();
        let r = prior_episode(&path, &Objects::Episode, &Settings::default(), &root).unwrap();
        assert!(r.added.file.starts_with(&root) && r.added.file.exists());
        ids.push((path, r.added.row));
    }
    let rows = hoiprior_datasets::prior::dataset::read_manifest(&root).unwrap();
    assert_eq!(rows.len(), 2);
    assert!(rows[0].id < rows[1].id);
    for r in &rows {
        assert!(["train", "val", "test"].contains(&r.split.as_str()));
        assert_eq!(r.split, hoiprior_datasets::prior::dataset::split_of(&r.split_group, &hoiprior_export::Config::default()));
        assert!(root.join(&r.file).exists());
    }
    let info = hoiprior_datasets::prior::dataset::read_info(&root).unwrap();
    assert_eq!(info.window, 50);
    assert_eq!(info.hand.fingerpads.len(), info.fields.iter().find(|f| f.name == "fingerpad_contact").unwrap().shape[0]);
    let basis: Vec<[f64; 3]> = serde_json::from_str(&std::fs::read_to_string(root.join("meta/bps_basis.json")).unwrap()).unwrap();
    assert_eq!(basis.len(), info.bps.points);
    // Re-exporting an episode replaces its row; another window is refused for this dataset.
    prior_episode(&ids[0].0, &Objects::Episode, &Settings::default(), &root).unwrap();
    assert_eq!(hoiprior_datasets::prior::dataset::read_manifest(&root).unwrap().len(), 2);
    let mut other = Settings::default();
    other.export.window_frames = 30;
    let e = prior_episode(&ids[0].0, &Objects::Episode, &other, &root).unwrap_err().to_string();
    assert!(e.contains("info.json") && e.contains("new folder"), "{e}");
}
