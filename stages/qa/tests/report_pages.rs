//! The report's pages and views carry what they claim: the views colour the hand where it
//! touches and where it penetrates (read back from the PNG), every view is captioned with its
//! name, the timeline has one labelled axis per series, and the hold figures and the held
//! fraction are on the pages.

use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::{Solid, signed_distances};
use hoiprior_qa::{Config, GraspFigures, html, render, views};
use hoiprior_schemas::qa::{QaEpisode, QaGrasp, QaReport};
use nalgebra::{Isometry3, Vector3};

fn grasp() -> QaGrasp {
    serde_json::from_value(serde_json::json!({
        "hand": "right", "object": "cube", "object_name": "cube", "transition_frame": 3, "release_frame": 8,
        "grasp_duration_s": 0.17, "metrics": {"penetration_depth_cm": 0.25, "intersection_volume_cm3": 0.1,
        "contact_ratio": 0.1, "fingerpads_in_contact": ["thumb"]}, "align_before": null, "align_after": null,
        "align_offset_mm": 1.0, "max_approach_penetration_cm": 0.0, "max_manipulation_penetration_cm": 0.0,
        "repaired_frames": 0, "sim": {"displacement_cm": 0.4, "success": true, "hulls": 1}, "epsilon": 0.0123,
        "contacts": 7, "sim_strict": {"holds": false, "displacements_cm": [0.1, 0.2, 0.3, 4.5, 0.5, 0.6],
        "max_displacement_cm": 4.5}, "does_not_hold": true, "object_size_cm": 6.9, "object_triangles": 12,
        "object_watertight": true, "images": [], "image_views": []
    }))
    .unwrap()
}

/// A 4 cm cube at the origin and a "hand" of two blocks: one pressing 2.5 mm into its +x face,
/// one 1 mm off its −x face (in the contact band), and, with `far`, both 2 cm farther out.
fn figures(far: bool) -> GraspFigures {
    let cube = TriMesh::cuboid([-0.02; 3], [0.02; 3]);
    let shift = if far { 0.02 } else { 0.0 };
    let press = TriMesh::cuboid([0.0175 + shift, -0.01, -0.01], [0.03 + shift, 0.01, 0.01]);
    let touch = TriMesh::cuboid([-0.03 - shift, -0.01, -0.01], [-0.021 - shift, 0.01, 0.01]);
    let mut hv: Vec<Vector3<f64>> = press.vertices.iter().map(|v| Vector3::from(*v)).collect();
    hv.extend(touch.vertices.iter().map(|v| Vector3::from(*v)));
    let mut ht = press.triangles.clone();
    ht.extend(touch.triangles.iter().map(|t| t.map(|i| i + 8)));
    let solid = Solid::new(&cube, Isometry3::identity()).unwrap();
    GraspFigures {
        grasp: grasp(),
        hand_signed_distance_m: signed_distances(&solid, &hv, Config::default().quality.contact_band_m),
        hand_world: (hv, ht),
        object_world: (cube.vertices.iter().map(|v| Vector3::from(*v)).collect(), cube.triangles.clone()),
    }
}

/// Pixels of the contact colour and of the penetration colours (under any shading) in a PNG.
fn coloured_pixels(png: &[u8]) -> (usize, usize) {
    let dec = png::Decoder::new(std::io::Cursor::new(png.to_vec()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let (mut contact, mut inside) = (0, 0);
    for px in buf[..info.buffer_size()].chunks(3) {
        let [r, g, b] = [px[0] as f64, px[1] as f64, px[2] as f64];
        if g > 1.3 * r && g > 1.3 * b {
            contact += 1;
        }
        if r > 60.0 && b < r / 4.0 {
            inside += 1;
        }
    }
    (contact, inside)
}

#[test]
fn views_colour_contact_and_penetration_and_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("images");
    std::fs::create_dir_all(&images).unwrap();
    let band = Config::default().quality.contact_band_m;
    let written = views::write_views(&figures(false), band, 3, 160, &images, "ep-right").unwrap();
    let names: Vec<&str> = written.iter().map(|w| w.1.as_str()).collect();
    assert_eq!(names, render::VIEW_NAMES[..3].iter().map(|v| v.0).collect::<Vec<_>>());
    assert_eq!(written[0].0, "images/ep-right-0.png");
    // The top view sees both blocks from above: the pressing one in penetration colours, the
    // touching one in the contact colour.
    let (contact, inside) = coloured_pixels(&std::fs::read(images.join("ep-right-2.png")).unwrap());
    assert!(contact > 50 && inside > 50, "contact {contact} px, penetrating {inside} px");
    // The same blocks away from the cube are drawn in the hand's own colour.
    views::write_views(&figures(true), band, 3, 160, &images, "far").unwrap();
    let (contact, inside) = coloured_pixels(&std::fs::read(images.join("far-2.png")).unwrap());
    assert_eq!((contact, inside), (0, 0));
}

fn report(g: QaGrasp) -> QaReport {
    let mut r: QaReport = serde_json::from_value(serde_json::json!({
        "schema_version": "x", "hoiprior_version": "y", "dataset": "/nowhere",
        "settings": {"contact_threshold_m": 0.005, "voxel_pitch_m": 0.005, "sim_timestep_s": 0.004, "sim_steps": 35,
            "sim_friction": 3.0, "sim_object_mass_kg": 1.0, "sim_gravity_m_s2": [0.0, 0.0, -9.81],
            "sim_success_threshold_cm": 3.0, "strict_steps": 240, "strict_friction": 0.7, "strict_sample": 32,
            "strict_seed": 5, "quality_friction": 0.5, "quality_cone_edges": 8, "quality_contact_band_m": 0.002,
            "thresholds": {}, "hand_model": "open"},
        "summary": {"episodes_in": 1, "exported": 1, "quarantined": 0, "grasps": 1, "flagged": 1,
            "sim_success_rate": 1.0, "held_fraction": 0.0, "strict_simulated": 1, "strict_held_fraction": 0.0,
            "quarantine_reasons": []},
        "figures": {}, "episodes": [], "flagged": ["ep"], "comparison": null, "gates": []
    }))
    .unwrap();
    r.episodes.push(QaEpisode {
        id: "ep".into(),
        file: "t/0.hdf5".into(),
        task: "t".into(),
        split: "test".into(),
        instruction: None,
        frames: 10,
        fps: 30.0,
        sha256: String::new(),
        tracking_confidence: 1.0,
        transitions: Some(1),
        grasps: vec![g],
        flags: vec![],
        page: "episodes/ep.html".into(),
    });
    r
}

#[test]
fn pages_show_the_hold_figures_named_views_and_a_labelled_timeline() {
    let dir = tempfile::tempdir().unwrap();
    let mut g = grasp();
    g.images = vec!["images/ep-right-0.png".into(), "images/ep-right-1.png".into()];
    g.image_views = vec![render::VIEW_NAMES[0].0.into(), render::VIEW_NAMES[1].0.into()];
    let r = report(g);
    let lines =
        vec![("penetration (cm)".to_string(), vec![0.0, 0.1, 0.25, 0.2]), ("wrist speed (m/s)".to_string(), vec![0.0, 0.5, 0.1, 0.0])];
    let series = vec![vec![("right".to_string(), lines, vec![(2, "transition".to_string())])]];
    html::write_all(dir.path(), &r, &series).unwrap();
    let index = std::fs::read_to_string(dir.path().join("index.html")).unwrap();
    assert!(
        index.contains(
            "id=held class=bad>Held: 0 % of 1 grasps hold (GraspTTA protocol 100 %; strict protocol 0 % of a seeded sample of 1 (seed 5"
        ),
        "{index}"
    );
    assert!(index.contains("does not hold") && index.contains("six"));
    let page = std::fs::read_to_string(dir.path().join("episodes/ep.html")).unwrap();
    assert!(page.contains("data-hold=\"no\"") && page.contains("does not hold"));
    assert!(page.contains(">0.012<") && page.contains("7 contacts"), "ε and its contacts");
    assert!(page.contains("largest displacement 4.50 cm") && page.contains("−y 4.50"), "strict displacements per direction");
    for (k, (name, _)) in render::VIEW_NAMES[..2].iter().enumerate() {
        assert!(page.contains(&format!("<figcaption>view {}: {}</figcaption>", k + 1, name)), "view {k} captioned");
    }
    assert!(page.contains("in contact (outside, within 2.00 mm)") && page.contains("penetrating 5.00 mm or deeper"), "legend");
    assert_eq!(page.matches("data-axis-label=\"y\"").count(), 2, "one value axis per series");
    assert!(page.contains(">penetration (cm)</text>") && page.contains(">wrist speed (m/s)</text>"));
}

#[test]
fn a_partial_strict_sim_config_keeps_the_strict_protocol() {
    let c: Config = serde_json::from_str(r#"{"strict_sim": {"friction": 0.9}, "strict_sample": 4}"#).unwrap();
    let strict = hoiprior_core::sim::SimConfig::strict();
    assert_eq!(c.strict_sim.friction, 0.9);
    assert_eq!((c.strict_sim.steps, c.strict_sim.object_mass_kg), (strict.steps, strict.object_mass_kg));
    assert_ne!(c.strict_sim.steps, hoiprior_core::sim::SimConfig::default().steps);
    assert_eq!(c.strict_sample, 4);
    assert!(serde_json::from_str::<Config>(r#"{"strict_sim": {"nope": 1}}"#).is_err());
    assert_eq!(Config::default().strict_sim, strict);
}
