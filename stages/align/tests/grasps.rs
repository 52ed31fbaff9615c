//! Alignment on generated grasps: the true object moved by up to 3 cm, the hand fitted by IK
//! to the tracked (noisy) keypoints; degenerate inputs.

use hoiprior_align::eval::{evaluate, perturbation};
use hoiprior_align::{Align, AlignError, Config, GraspObject, Input, Output};
use hoiprior_core::stage::{Reporter, Stage};

/// The stage through its contract.
fn run(cfg: &Config, input: &Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, AlignError> {
    let mut input =
        Input { grasps: input.grasps.clone(), left_parts: input.left_parts.clone(), right_parts: input.right_parts.clone(), ..*input };
    Align::run(cfg, &mut input, reporter)
}
use hoiprior_core::frames::iso_from_pose;
use hoiprior_core::hand::HandPose;
use hoiprior_core::hand::ik::{IkConfig, fit};
use hoiprior_core::hand::open::open_hand_cached;
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::stage::Collect;
use hoiprior_datasets::objects::ObjectKind;
use hoiprior_datasets::synth::{SynthConfig, SynthEpisode, generate};
use hoiprior_schemas::Side;
use nalgebra::{Isometry3, Vector3};

fn episode(seed: u64, index: usize) -> SynthEpisode {
    generate(seed, index, &SynthConfig { render: false, ..Default::default() })
}

fn kind(ep: &SynthEpisode) -> ObjectKind {
    ObjectKind::from_uid(&ep.truth.target).unwrap()
}

fn grasp(ep: &SynthEpisode) -> (usize, HandPose, HandPose, TriMesh, Isometry3<f64>) {
    let t = &ep.truth;
    let frame = t.transitions["right"][0];
    let hand = open_hand_cached(Side::Right);
    let (targets, _) = hoiprior_core::contact::grasp_targets(&Config::default(), &ep.loaded.episode, Side::Right, frame).unwrap();
    let ik = fit(hand, &targets, &IkConfig::default());
    (frame, ik.pose, t.hand_poses["right"][frame].pose(), kind(ep).mesh(), iso_from_pose(&t.object_poses[&t.target][frame]))
}

#[test]
fn perturbed_grasps_are_repaired() {
    let cfg = Config::default();
    let hand = open_hand_cached(Side::Right);
    let (mut pen, mut vol, mut err, mut hit, mut total) = (0.0, 0.0, 0.0, 0, 0);
    let n = 6;
    for i in 0..n {
        let ep = episode(11, i);
        let (_, ik, truth, mesh, pose) = grasp(&ep);
        let (r, constrained, _, _) =
            evaluate(&cfg, hand, &ik, &truth, &mesh, &pose, &ep.truth.contact_fingerpads, perturbation(i as u64, 0.03)).unwrap();
        assert!(r.aligned, "{}: not aligned", ep.truth.id);
        pen += r.after.penetration_depth_m;
        vol += r.after.intersection_volume_m3;
        err += constrained;
        hit += ep.truth.contact_fingerpads.iter().filter(|c| r.after.fingerpads_in_contact.contains(c)).count();
        total += ep.truth.contact_fingerpads.len();
    }
    let n = n as f64;
    assert!(pen / n < 0.003, "mean penetration {} m", pen / n);
    assert!(vol / n < 2e-6, "mean volume {} m³", vol / n);
    assert!(err / n < 0.006, "mean constrained offset error {} m", err / n);
    assert!(hit as f64 >= 0.8 * total as f64, "contact on {hit} of {total} truly touching fingerpads");
}

#[test]
fn a_hand_far_from_the_object_is_reported_not_forced() {
    let ep = episode(11, 0);
    let (frame, _, _, mesh, pose) = grasp(&ep);
    let far = Isometry3::translation(0.3, 0.0, 0.0) * pose;
    let input = Input::skinned(
        &ep.loaded.episode,
        open_hand_cached(Side::Left),
        open_hand_cached(Side::Right),
        vec![GraspObject { hand: Side::Right, frame, uid: "far".into(), mesh, world_from_object: far }],
    );
    let out = run(&Config::default(), &input, &mut Collect::default()).unwrap();
    let (_, r) = &out.grasps[0];
    assert!(!r.aligned);
    assert_eq!(r.offset, Vector3::zeros());
    assert!(out.warnings.iter().any(|w| w.code == "no_contact_possible"), "{:?}", out.warnings);
}

#[test]
fn an_open_object_mesh_is_aligned_with_a_warning() {
    let ep = episode(11, 1);
    let (frame, _, _, mut mesh, pose) = grasp(&ep);
    // Cut a hole: drop 2 % of the triangles.
    let n = mesh.triangles.len();
    mesh.triangles = mesh.triangles.into_iter().enumerate().filter(|(i, _)| i % 50 != 7).map(|(_, t)| t).collect();
    assert!(mesh.triangles.len() < n && !mesh.is_watertight());
    let input = Input::skinned(
        &ep.loaded.episode,
        open_hand_cached(Side::Left),
        open_hand_cached(Side::Right),
        vec![GraspObject { hand: Side::Right, frame, uid: "holey".into(), mesh, world_from_object: pose }],
    );
    let out = run(&Config::default(), &input, &mut Collect::default()).unwrap();
    assert!(out.warnings.iter().any(|w| w.code == "object_not_watertight"));
    let (_, r) = &out.grasps[0];
    assert!(r.aligned && r.after.penetration_depth_m < 0.005, "penetration {}", r.after.penetration_depth_m);
}

#[test]
fn a_thin_object_is_not_pushed_through() {
    // The spatula (seed 7, episode 2): a thin handle and a 3 mm blade. Moved by 1.5 cm, the
    // alignment must bring it back between the fingers, not through one of them.
    let hand = open_hand_cached(Side::Right);
    let ep = episode(7, 2);
    assert_eq!(kind(&ep), ObjectKind::Spatula);
    let (_, ik, truth, mesh, pose) = grasp(&ep);
    let shift = perturbation(3, 0.015);
    let (r, constrained, _, _) =
        evaluate(&Config::default(), hand, &ik, &truth, &mesh, &pose, &ep.truth.contact_fingerpads, shift).unwrap();
    assert!(r.aligned);
    assert!(r.after.penetration_depth_m < 0.003, "penetration {}", r.after.penetration_depth_m);
    assert!(constrained < 0.006, "constrained offset error {constrained} m (shift {shift:?}, offset {:?})", r.offset);
}

#[test]
fn both_hands_on_one_object_share_the_offset() {
    let ep = episode(11, 3);
    let (frame, _, _, mesh, pose) = grasp(&ep);
    let g = |hand| GraspObject { hand, frame, uid: "shared".into(), mesh: mesh.clone(), world_from_object: pose };
    let input = Input::skinned(
        &ep.loaded.episode,
        open_hand_cached(Side::Left),
        open_hand_cached(Side::Right),
        vec![g(Side::Right), g(Side::Left)],
    );
    let out = run(&Config::default(), &input, &mut Collect::default()).unwrap();
    assert_eq!(out.grasps.len(), 2);
    // The left hand is far (a distractor) in the synthetic scene: reported, and the offset is
    // the right hand's.
    let right = out.grasps.iter().find(|g| g.0.hand == Side::Right).unwrap();
    let left = out.grasps.iter().find(|g| g.0.hand == Side::Left).unwrap();
    assert!(right.1.aligned);
    assert_eq!(left.1.offset, right.1.offset);
}

#[test]
fn every_frame_in_contact_is_found_from_the_episodes_own_object_poses() {
    let ep = episode(11, 4);
    let meshes = ep.loaded.parse_meshes(std::path::Path::new("memory")).unwrap();
    let grasps = hoiprior_align::contact_frames(&ep.loaded.episode, &meshes, 0.01);
    let t = &ep.truth;
    let transition = t.transitions["right"][0];
    let release = t.releases["right"][0];
    let right: Vec<usize> = grasps.iter().filter(|g| g.hand == Side::Right && g.uid == t.target).map(|g| g.frame).collect();
    // The hand holds the target from the transition to the release: those frames are found,
    // frames well before the reach are not.
    assert!(right.contains(&transition) && right.contains(&((transition + release) / 2)), "{right:?}");
    assert!(!right.contains(&2), "{right:?}");
    // They align like single grasps.
    let input = Input::skinned(
        &ep.loaded.episode,
        open_hand_cached(Side::Left),
        open_hand_cached(Side::Right),
        grasps.into_iter().filter(|g| g.frame == transition || g.frame == transition + 10).collect(),
    );
    let out = run(&Config::default(), &input, &mut Collect::default()).unwrap();
    assert!(out.grasps.iter().filter(|g| g.0.hand == Side::Right).all(|g| g.1.aligned && g.1.after.penetration_depth_m < 0.004));
}

#[test]
fn with_the_squeeze_off_an_exact_grasp_stays_where_it_is_with_the_contact_band() {
    // The true hand on the true object (seed 3: cans, a box, a bottle; no tracking noise): the
    // synthetic grasps rest their pads 1 mm off the surface. Pulled onto the surface (band 0)
    // the object moves about 2 mm along the constrained directions; with the 2 mm band, less.
    let hand = open_hand_cached(Side::Right);
    let (mut with_band, mut without) = (0.0, 0.0);
    for i in [3usize, 10, 13, 19] {
        let ep = generate(3, i, &SynthConfig { render: false, jitter: 0.0, glitches: false, ..Default::default() });
        let t = &ep.truth;
        let frame = t.transitions["right"][0];
        let truth = t.hand_poses["right"][frame].pose();
        let pose = iso_from_pose(&t.object_poses[&t.target][frame]);
        let mesh = kind(&ep).mesh();
        for (band, sum) in [(0.002, &mut with_band), (0.0, &mut without)] {
            // The band outside applies with the squeeze off.
            let cfg = Config { contact_band_m: band, squeeze_min_m: 0.0, squeeze_max_m: 0.0, ..Config::default() };
            let (_, constrained, k, _) =
                evaluate(&cfg, hand, &truth, &truth, &mesh, &pose, &t.contact_fingerpads, Vector3::zeros()).unwrap();
            assert!(k > 0, "{}: the true contacts constrain a direction", t.id);
            *sum += constrained;
        }
    }
    // Measured: 1.56 mm on average with the band, 2.13 mm without.
    assert!(with_band < 0.8 * without, "band {with_band} m against {without} m (4 grasps summed)");
    assert!(with_band < 4.0 * 0.002, "band: {} mm on average", with_band / 4.0 * 1e3);
    // The band must stay inside the metrics' contact threshold.
    for bad in [-0.001, 0.005, 0.01] {
        let err = hoiprior_align::config_from_json(&format!("{{\"contact_band_m\": {bad}}}")).unwrap_err().to_string();
        assert!(err.contains("contact_band_m"), "{err}");
    }
}

#[test]
fn a_grasp_that_holds_as_given_is_polished_not_slid() {
    // The demo's spatula (seed 0, episode 0), lifted a little short along its length: the
    // fingers already close on the handle. The search and the pre-alignment's long-range pulls
    // slid it 2–4 cm along the handle, the direction its contacts leave open, to bring the
    // little finger onto the blade, pressing the handle into the hand; polished from where it
    // is given, it stays and keeps its contacts.
    let hand = open_hand_cached(Side::Right);
    let ep = episode(0, 0);
    assert_eq!(kind(&ep), ObjectKind::Spatula);
    let (_, ik, _, mesh, pose) = grasp(&ep);
    let given = pose * nalgebra::Translation3::new(-0.009, 0.0, 0.0);
    let object = hoiprior_core::metrics::Solid::new(&mesh, given).unwrap();
    let along = |offset: &Vector3<f64>| given.rotation.inverse_transform_vector(offset).x;
    let polished = hoiprior_core::contact::align_grasp(&Config::default(), hand, &ik, &object, None).unwrap();
    let searched =
        hoiprior_core::contact::align_grasp(&Config { polish_max_penetration_m: -1.0, ..Config::default() }, hand, &ik, &object, None)
            .unwrap();
    assert!(polished.before.fingerpads_in_contact.len() >= 2 && polished.before.penetration_depth_m <= 0.002);
    assert!(along(&polished.offset).abs() < 0.005, "slid {:?}", polished.offset);
    assert!(polished.after.penetration_depth_m < 0.002, "penetration {}", polished.after.penetration_depth_m);
    assert!(polished.after.intersection_volume_m3 < 0.25e-6, "volume {}", polished.after.intersection_volume_m3);
    assert!(polished.after.fingerpads_in_contact.len() >= polished.before.fingerpads_in_contact.len());
    // Searched instead, the same grasp slides along the handle (what the polish prevents):
    // measured 27 mm, penetration 0.24 cm, 1.0 cm³ (polished: 0.02 cm, 0 cm³).
    assert!(along(&searched.offset).abs() > 0.015, "searched {:?}", searched.offset);
}

/// Per attracted fingerpad of `r`, the signed distance (m) of its deepest vertex and the
/// object's outward normal there.
fn pad_contacts(r: &hoiprior_align::GraspResult, object: &hoiprior_core::metrics::Solid) -> Vec<(String, f64, Vector3<f64>)> {
    use hoiprior_core::hand::HandModel;
    let hand = open_hand_cached(Side::Right);
    let verts = hand.vertices(&r.pose);
    r.attracted
        .iter()
        .map(|name| {
            let h = hand.fingerpads()[name]
                .iter()
                .map(|&i| object.query(&(verts[i as usize] - r.offset)))
                .min_by(|a, b| a.distance.total_cmp(&b.distance))
                .unwrap();
            (name.clone(), h.distance, h.gradient)
        })
        .collect()
}

/// The angle (rad) between the thumb's normal and the other pads' mean normal reversed.
fn opposition_angle(pads: &[(String, f64, Vector3<f64>)]) -> Option<f64> {
    let thumb = pads.iter().find(|p| p.0 == "thumb")?;
    let others: Vec<_> = pads.iter().filter(|p| p.0 != "thumb").collect();
    if others.is_empty() || pads.iter().any(|p| p.0 == "palm") {
        return None;
    }
    let mean: Vector3<f64> = others.iter().map(|p| p.2).sum::<Vector3<f64>>() / others.len() as f64;
    Some(thumb.2.angle(&(-mean)))
}

#[test]
fn the_pressing_pads_are_squeezed_into_the_band_and_nothing_else_goes_deeper() {
    let cfg = Config::default();
    let hand = open_hand_cached(Side::Right);
    let (mut in_band, mut pads, mut off_in_band) = (0, 0, 0);
    for i in 0..6 {
        let ep = episode(11, i);
        let (_, ik, truth, mesh, pose) = grasp(&ep);
        let shift = perturbation(i as u64, 0.03);
        let moved = hoiprior_core::metrics::Solid::new(&mesh, nalgebra::Translation3::from(shift) * pose).unwrap();
        let (r, ..) = evaluate(&cfg, hand, &ik, &truth, &mesh, &pose, &ep.truth.contact_fingerpads, shift).unwrap();
        for (_, d, _) in pad_contacts(&r, &moved) {
            pads += 1;
            // The band with a quarter millimetre of solver tolerance.
            in_band += usize::from((-cfg.squeeze_max_m - 2.5e-4..=-cfg.squeeze_min_m + 2.5e-4).contains(&d));
        }
        // Penetration is the squeeze's and no deeper (the band's floor plus a millimetre).
        assert!(r.after.penetration_depth_m <= cfg.squeeze_max_m + 0.001, "{}: penetration {}", ep.truth.id, r.after.penetration_depth_m);
        let off = Config { squeeze_min_m: 0.0, squeeze_max_m: 0.0, ..cfg.clone() };
        let (r, ..) = evaluate(&off, hand, &ik, &truth, &mesh, &pose, &ep.truth.contact_fingerpads, shift).unwrap();
        off_in_band += pad_contacts(&r, &moved).iter().filter(|p| p.1 <= -cfg.squeeze_min_m).count();
    }
    // Measured: 22 of 28 (contact weight 3; 11 of 28 at weight 1).
    assert!(in_band * 4 >= pads * 3, "{in_band} of {pads} attracted pads pressed 1–3 mm in");
    assert!(off_in_band * 3 < pads, "without the squeeze {off_in_band} of {pads} pads press in: the test does not tell");
}

#[test]
fn the_opposition_term_turns_the_thumb_against_the_fingers() {
    let hand = open_hand_cached(Side::Right);
    let on = Config::default();
    let off = Config { opposition_weight: 0.0, ..Config::default() };
    let (mut with, mut without, mut n) = (0.0, 0.0, 0);
    for i in 0..40 {
        let ep = episode(11, i);
        let (_, ik, truth, mesh, pose) = grasp(&ep);
        let shift = perturbation(i as u64, 0.03);
        let moved = hoiprior_core::metrics::Solid::new(&mesh, nalgebra::Translation3::from(shift) * pose).unwrap();
        let (a, ..) = evaluate(&off, hand, &ik, &truth, &mesh, &pose, &ep.truth.contact_fingerpads, shift).unwrap();
        let Some(angle_off) = opposition_angle(&pad_contacts(&a, &moved)) else { continue };
        let (b, ..) = evaluate(&on, hand, &ik, &truth, &mesh, &pose, &ep.truth.contact_fingerpads, shift).unwrap();
        let Some(angle_on) = opposition_angle(&pad_contacts(&b, &moved)) else { continue };
        if angle_off <= on.opposition_tolerance_rad {
            continue;
        }
        with += angle_on;
        without += angle_off;
        n += 1;
    }
    eprintln!(
        "{n} precision grasps beyond the tolerance: opposition {:.1}° with the term, {:.1}° without",
        (with / n as f64).to_degrees(),
        (without / n as f64).to_degrees()
    );
    assert!(n >= 3, "only {n} precision grasps beyond the tolerance");
    // Measured (seed 11, 40 episodes, 3 cm offsets): 23 grasps, 93.6° with the term against
    // 109.6° without. Without the term the two sums are equal and this fails.
    assert!(with < 0.9 * without, "opposition {with} rad with the term against {without} without ({n} grasps)");
}
