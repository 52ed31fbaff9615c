//! The real HOT3D hand-over window (`../shared/data/hot3d/Aria_window/`) through the reader and
//! the `transitions` stage: one transition per hand, each between that hand's first contact (its
//! posed UmeTrack mesh within 3 mm of the object scan, computed here from the data) and the
//! start of its carry (for the receiving hand: the other hand's release), and no other.

use hoiprior_core::frames::iso_from_pose;
use hoiprior_core::hand::umetrack::UmeTrackHand;
use hoiprior_core::metrics::Solid;
use hoiprior_core::stage::{Collect, Stage as _};
use hoiprior_datasets::LoadedEpisode;
use hoiprior_e2e::shared_data;
use hoiprior_schemas::{HandParams, Side};
use hoiprior_transitions::{Config, Input, Transitions};
use nalgebra::Vector3;
use std::path::PathBuf;

/// The window's npz, or `None` with a message when the shared folder is absent.
fn window() -> Option<PathBuf> {
    let p = shared_data()?.join("hot3d/Aria_window/P0001_4bf4e21a/window_f190_f369.npz");
    if !p.exists() {
        eprintln!("skipped: {} is absent (the shared HOT3D window fixture)", p.display());
        return None;
    }
    Some(p)
}

/// Per hand and frame, the unsigned distance (m) between the hand's posed UmeTrack mesh and the
/// object scan: the nearest of the hand's vertices to the scan and the scan's vertices to the
/// hand's mesh (the scan is open, so unsigned).
fn contact_distance(loaded: &LoadedEpisode, model: &UmeTrackHand) -> [Vec<f64>; 2] {
    let ep = &loaded.episode;
    let (uid, scan) = loaded.parse_meshes(std::path::Path::new(&ep.meta.source_path)).unwrap().remove(0);
    let track = &ep.object_poses[&uid];
    let mut out = [Vec::new(), Vec::new()];
    for (h, side) in Side::BOTH.into_iter().enumerate() {
        for (f, hf) in ep.hand(side).iter().enumerate() {
            let Some(HandParams::Umetrack { joint_angles }) = &hf.params else { panic!("frame {f}: no UmeTrack angles") };
            let wrist = iso_from_pose(hf.wrist.as_ref().unwrap());
            let verts: Vec<Vector3<f64>> =
                model.vertices(joint_angles, &wrist, side == Side::Right).unwrap().into_iter().map(Vector3::from).collect();
            let world_from_object = iso_from_pose(track[f].as_ref().unwrap());
            let object = Solid::new(&scan, world_from_object).unwrap();
            let a = verts.iter().map(|v| object.query(v).distance.abs()).fold(f64::INFINITY, f64::min);
            let hand = Solid::from_world(&verts, &model.mesh_triangles).unwrap();
            let b = scan
                .vertices
                .iter()
                .map(|v| hand.query(&(world_from_object * nalgebra::Point3::from(*v)).coords).distance.abs())
                .fold(f64::INFINITY, f64::min);
            out[h].push(a.min(b));
        }
    }
    out
}

/// The window read, with its contact distances per hand.
fn load() -> Option<(LoadedEpisode, [Vec<f64>; 2])> {
    let path = window()?;
    let loaded = hoiprior_datasets::load_episode(&path).expect("the window reads");
    let model_path = loaded.episode.meta.annotations.get("hand_model").expect("the reader names its hand model").clone();
    let model = UmeTrackHand::from_json(&std::fs::read(model_path).unwrap()).unwrap();
    let d = contact_distance(&loaded, &model);
    Some((loaded, d))
}

/// Contact: the posed mesh within 3 mm of the scan.
const CONTACT_M: f64 = 0.003;
/// The carry has started once the object is this far from where it rested at the first frame.
const CARRY_M: f64 = 0.005;

#[test]
fn one_transition_per_hand_between_first_contact_and_the_carry_or_the_hand_over() {
    let Some((loaded, d)) = load() else { return };
    let ep = &loaded.episode;
    let n = ep.len();
    let contact = |h: usize| (0..n).find(|&f| d[h][f] <= CONTACT_M).expect("the hand touches the toy");
    let (first_left, first_right) = (contact(0), contact(1));
    // The left hand picks the toy up first, the right one receives it.
    assert!(first_left < first_right, "first contacts: left {first_left}, right {first_right}");
    let track = ep.object_poses.values().next().unwrap();
    let rest = Vector3::from(track[0].unwrap().translation);
    let carry = (0..n).find(|&f| (Vector3::from(track[f].unwrap().translation) - rest).norm() >= CARRY_M).unwrap();
    // The left hand's release: its first frame out of contact after its first contact.
    let release = (first_left..n).find(|&f| d[0][f] > CONTACT_M).unwrap();
    assert!(first_left < carry && first_right < release, "contact {first_left}/{first_right}, carry {carry}, release {release}");

    let mut rep = Collect::default();
    let out = Transitions::run(&Config::default(), &mut Input::from_episode(ep), &mut rep).unwrap();
    let frames = |side: Side| out.hands[&side].transitions.iter().map(|t| t.frame).collect::<Vec<_>>();
    let (left, right) = (frames(Side::Left), frames(Side::Right));
    eprintln!("left {left:?} in [{first_left}, {carry}], right {right:?} in [{first_right}, {release}]");
    assert_eq!(left.len(), 1, "left: {left:?}");
    assert_eq!(right.len(), 1, "right: {right:?}");
    assert!((first_left..=carry).contains(&left[0]), "left {} outside [{first_left}, {carry}]", left[0]);
    assert!((first_right..=release).contains(&right[0]), "right {} outside [{first_right}, {release}]", right[0]);
    // The right hand's stop after it put the toy down is not a grasp: nothing is carried after it.
    assert!(
        out.hands[&Side::Right].rejected.iter().any(|r| r.reason == "no_object_carried" && r.frame > release),
        "{:?}",
        out.hands[&Side::Right].rejected
    );
}

#[test]
fn the_hand_tracks_alone_still_run_on_the_window() {
    let Some(path) = window() else { return };
    let ep = hoiprior_datasets::load_episode(&path).unwrap().episode;
    let mut rep = Collect::default();
    let input = Input::from_episode(&ep);
    let with = Transitions::run(&Config::default(), &mut { input }, &mut rep).unwrap();
    let without = Transitions::run(&Config::default(), &mut input.hands_only(), &mut rep).unwrap();
    let off = Config { object_evidence: false, ..Config::default() };
    let switched_off = Transitions::run(&off, &mut { input }, &mut rep).unwrap();
    // Without object poses the detector is the hands-only one, and the run keys tell them apart.
    assert_eq!(without.transitions(), switched_off.transitions());
    assert_ne!(with.transitions(), without.transitions());
    assert_ne!(input.digest(), input.hands_only().digest());
}
