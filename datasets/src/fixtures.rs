//! Generated fixtures: small EgoDex-layout HDF5 files for tests and benchmarks.
//!
//! The hand is a simple articulated skeleton (adult proportions) whose wrist follows a smooth
//! reach-and-lift path while the fingers close; the camera drifts like a head. Deterministic.

use crate::egodex::{ARKIT_DROPPED, ARKIT_JOINTS, joint_name};
use hoiprior_schemas::Side;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;

/// What to write.
#[derive(Debug, Clone)]
pub struct EgodexFixture {
    pub frames: usize,
    /// Write `confidences/<joint>`.
    pub confidences: bool,
    /// Write the `llm_*`, `task`, `environment` attributes.
    pub attributes: bool,
    /// Multiply every translation (1000 writes millimetres: a unit mix-up).
    pub scale: f64,
}

impl Default for EgodexFixture {
    fn default() -> Self {
        EgodexFixture { frames: 90, confidences: true, attributes: true, scale: 1.0 }
    }
}

/// Joint offsets in the hand frame (ARKit-ish: x toward the thumb for the left hand, y along the
/// fingers), metres, at finger closure `c` in [0, 1].
fn hand_local(joint: &str, c: f64, side: Side) -> Vector3<f64> {
    let mirror = if side == Side::Right { -1.0 } else { 1.0 };
    let (finger_x, base_y, lens): (f64, f64, [f64; 4]) = match joint {
        j if j.starts_with("Thumb") => (0.035, 0.02, [0.0, 0.045, 0.035, 0.03]),
        j if j.starts_with("IndexFinger") => (0.022, 0.085, [0.0, 0.045, 0.025, 0.022]),
        j if j.starts_with("MiddleFinger") => (0.0, 0.09, [0.0, 0.05, 0.03, 0.024]),
        j if j.starts_with("RingFinger") => (-0.02, 0.085, [0.0, 0.045, 0.028, 0.023]),
        j if j.starts_with("LittleFinger") => (-0.038, 0.075, [0.0, 0.035, 0.02, 0.02]),
        _ => return Vector3::zeros(),
    };
    let seg = ["Knuckle", "IntermediateBase", "IntermediateTip", "Tip"];
    if joint.ends_with("Metacarpal") {
        return Vector3::new(mirror * finger_x * 0.6, base_y * 0.4, 0.0);
    }
    let k = seg.iter().position(|s| joint.ends_with(s)).unwrap_or(0);
    // Walk the finger, bending each joint by up to 70° with closure.
    let mut p = Vector3::new(finger_x, base_y, 0.0);
    let mut angle: f64 = 0.0;
    for (i, len) in lens.iter().enumerate().take(k + 1).skip(1) {
        angle += c * 1.2 * (i as f64 / 3.0 + 0.3);
        p += Vector3::new(0.0, angle.cos(), -angle.sin()) * *len;
    }
    Vector3::new(mirror * p.x, p.y, p.z)
}

/// `T_arkit_world_from_wrist` at time `s` in [0, 1] of the episode.
fn wrist_pose(s: f64, side: Side) -> Isometry3<f64> {
    let x0 = if side == Side::Left { -0.2 } else { 0.2 };
    let reach = (1.0 - (std::f64::consts::PI * s.min(0.5) * 2.0).cos()) / 2.0;
    let lift = if s > 0.5 { (s - 0.5) * 0.4 } else { 0.0 };
    let t = Translation3::new(x0 * (1.0 - 0.5 * reach), 1.0 + lift, -0.25 - 0.25 * reach);
    // Palm facing down (−y in ARKit), fingers forward (−z).
    let r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2 * s);
    Isometry3::from_parts(t, r)
}

/// Write an EgoDex-layout file. `float32` datasets, as EgoDex stores them.
pub fn write_egodex(path: &Path, fx: &EgodexFixture) -> hdf5::Result<()> {
    let file = hdf5::File::create(path)?;
    let n = fx.frames;
    let cam = file.create_group("camera")?;
    let k: [f32; 9] = [736.6, 0.0, 960.0, 0.0, 736.6, 540.0, 0.0, 0.0, 1.0];
    cam.new_dataset::<f32>().shape([3, 3]).create("intrinsic")?.write_raw(&k)?;
    let tg = file.create_group("transforms")?;
    let cg = file.create_group("confidences")?;
    let s_of = |i: usize| if n > 1 { i as f64 / (n - 1) as f64 } else { 0.0 };
    let mut data = Vec::with_capacity(n * 16);
    for i in 0..n {
        let s = s_of(i);
        let head = Isometry3::from_parts(
            Translation3::new(0.02 * (3.0 * s).sin(), 1.6 + 0.01 * (5.0 * s).sin(), 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.5 - 0.05 * s),
        );
        data.extend_from_slice(&crate::egodex::row_major_f32(&head, fx.scale));
    }
    tg.new_dataset::<f32>().shape([n, 4, 4]).create("camera")?.write_raw(&data)?;
    for side in Side::BOTH {
        for joint in ARKIT_JOINTS.iter().chain(ARKIT_DROPPED.iter()) {
            let name = joint_name(side, joint);
            let mut data = Vec::with_capacity(n * 16);
            let mut conf = Vec::with_capacity(n);
            for i in 0..n {
                let s = s_of(i);
                let closure = ((s - 0.3) / 0.2).clamp(0.0, 1.0);
                let w = wrist_pose(s, side);
                let local = hand_local(joint, closure, side);
                let pose = Isometry3::from_parts(Translation3::from(w.translation.vector + w.rotation * local), w.rotation);
                data.extend_from_slice(&crate::egodex::row_major_f32(&pose, fx.scale));
                conf.push(if joint.ends_with("Tip") { 0.8f32 } else { 0.95 });
            }
            tg.new_dataset::<f32>().shape([n, 4, 4]).create(name.as_str())?.write_raw(&data)?;
            if fx.confidences {
                cg.new_dataset::<f32>().shape([n]).create(name.as_str())?.write_raw(&conf)?;
            }
        }
    }
    if fx.attributes {
        let attrs = [
            ("llm_description", "Pick up the mug from the table with the right hand."),
            ("llm_description2", "The right hand grasps the mug and lifts it."),
            ("which_llm_description", "1"),
            ("llm_verbs", "pick up, lift"),
            ("llm_objects", "mug"),
            ("task", "basic_pick_place"),
            ("environment", "kitchen table"),
        ];
        for (k, v) in attrs {
            let v: hdf5::types::VarLenUnicode = v.parse().expect("ascii text");
            file.new_attr::<hdf5::types::VarLenUnicode>().shape(()).create(k)?.write_scalar(&v)?;
        }
    }
    Ok(())
}

/// Write a flattened GRAB sequence (see [`crate::grab`]) with `n` frames.
pub fn write_grab_flat(path: &Path, n: usize) -> std::io::Result<()> {
    use npyz::WriterBuilder;
    let mut npz = npyz::npz::NpzWriter::create(path)?;
    let opts = zip::write::FileOptions::default();
    let mut floats = |name: &str, shape: &[u64], data: &[f32]| -> std::io::Result<()> {
        let mut w = npz.array::<f32>(name, opts)?.default_dtype().shape(shape).begin_nd()?;
        w.extend(data.iter().copied())?;
        w.finish()
    };
    floats("framerate", &[1], &[120.0])?;
    let transl: Vec<f32> = (0..n).flat_map(|i| [0.1, 0.2, 0.8 + 0.001 * i as f32]).collect();
    let orient: Vec<f32> = (0..n).flat_map(|i| [0.0, 0.0, 0.01 * i as f32]).collect();
    floats("object.params.transl", &[n as u64, 3], &transl)?;
    floats("object.params.global_orient", &[n as u64, 3], &orient)?;
    for prefix in ["rhand", "lhand"] {
        floats(&format!("{prefix}.params.transl"), &[n as u64, 3], &transl)?;
        floats(&format!("{prefix}.params.global_orient"), &[n as u64, 3], &orient)?;
        floats(&format!("{prefix}.params.fullpose"), &[n as u64, 45], &vec![0.1; n * 45])?;
    }
    floats("contact.object", &[n as u64, 4], &(0..n * 4).map(|i| if i / 4 > n / 2 { 1.0 } else { 0.0 }).collect::<Vec<_>>())?;
    for (k, v) in [
        ("obj_name", "mug"),
        ("motion_intent", "drink"),
        ("sbj_id", "s1"),
        ("object.object_mesh", "tools/object_meshes/contact_meshes/mug.ply"),
    ] {
        let mut w = npz.array::<u8>(k, opts)?.default_dtype().shape(&[v.len() as u64]).begin_nd()?;
        w.extend(v.bytes())?;
        w.finish()?;
    }
    Ok(())
}
