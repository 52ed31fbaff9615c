//! The generators' representations, built from the exported prior (DESIGN.md §6).
//!
//! Everything is expressed in the **object frame at the transition** (the frame the object's
//! BPS encoding is computed in), so a grasp does not depend on where the object stood:
//!
//! - **window frame** (flow model and DDPM baseline), 54 values per frame: wrist position relative
//!   to the object (3, m), wrist rotation as 6D (6, first two matrix columns), articulation (45,
//!   rad, the hand model's axis-angle per joint); a window is `W` such frames ending at the
//!   transition, flattened frame-major;
//! - **single-frame grasp** (SNS-Grasp), 99 values: per-joint 6D rotations (wrist, then the 15
//!   finger joints in the model's order: 16 × 6) followed by the wrist translation (3, m).

use hoiprior_core::frames::{rotation_6d, rotation_from_6d};
use hoiprior_core::hand::HandPose;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Values per window frame.
pub const FRAME_DIM: usize = 54;
/// Finger joints with a 3-D axis-angle each (45 articulation values).
pub const FINGER_JOINTS: usize = 15;
/// Values of a single-frame grasp.
pub const GRASP_DIM: usize = 6 * (FINGER_JOINTS + 1) + 3;

/// A hand pose in the object frame as one window frame.
pub fn frame_of(pose: &HandPose, world_from_object: &Isometry3<f64>) -> [f32; FRAME_DIM] {
    let obj_from_wrist = world_from_object.inverse() * pose.world_from_wrist();
    let mut out = [0f32; FRAME_DIM];
    for a in 0..3 {
        out[a] = obj_from_wrist.translation.vector[a] as f32;
    }
    for (i, v) in rotation_6d(&obj_from_wrist.rotation).iter().enumerate() {
        out[3 + i] = *v as f32;
    }
    for (i, v) in pose.articulation.iter().take(45).enumerate() {
        out[9 + i] = *v as f32;
    }
    out
}

/// The hand pose (world) of a window frame, placing the object at `world_from_object`.
/// `None` when the 6D part is degenerate.
pub fn pose_of_frame(frame: &[f32], world_from_object: &Isometry3<f64>) -> Option<HandPose> {
    let r6: [f64; 6] = std::array::from_fn(|i| frame[3 + i] as f64);
    let rot = rotation_from_6d(&r6)?;
    let t = Vector3::new(frame[0] as f64, frame[1] as f64, frame[2] as f64);
    let world_from_wrist = world_from_object * Isometry3::from_parts(Translation3::from(t), rot);
    Some(HandPose {
        global: world_from_wrist.rotation.scaled_axis(),
        translation: world_from_wrist.translation.vector,
        articulation: frame[9..FRAME_DIM].iter().map(|v| *v as f64).collect(),
    })
}

/// A hand pose in the object frame as a single-frame grasp.
pub fn grasp_of(pose: &HandPose, world_from_object: &Isometry3<f64>) -> [f32; GRASP_DIM] {
    let obj_from_wrist = world_from_object.inverse() * pose.world_from_wrist();
    let mut out = [0f32; GRASP_DIM];
    let mut put = |j: usize, q: &UnitQuaternion<f64>| {
        for (i, v) in rotation_6d(q).iter().enumerate() {
            out[6 * j + i] = *v as f32;
        }
    };
    put(0, &obj_from_wrist.rotation);
    for j in 0..FINGER_JOINTS {
        let aa = Vector3::new(pose.articulation[3 * j], pose.articulation[3 * j + 1], pose.articulation[3 * j + 2]);
        put(j + 1, &UnitQuaternion::from_scaled_axis(aa));
    }
    for a in 0..3 {
        out[6 * (FINGER_JOINTS + 1) + a] = obj_from_wrist.translation.vector[a] as f32;
    }
    out
}

/// The hand pose (world) of a single-frame grasp.
pub fn pose_of_grasp(g: &[f32], world_from_object: &Isometry3<f64>) -> Option<HandPose> {
    let rot = |j: usize| -> Option<UnitQuaternion<f64>> {
        let r6: [f64; 6] = std::array::from_fn(|i| g[6 * j + i] as f64);
        rotation_from_6d(&r6)
    };
    let o = 6 * (FINGER_JOINTS + 1);
    let t = Vector3::new(g[o] as f64, g[o + 1] as f64, g[o + 2] as f64);
    let world_from_wrist = world_from_object * Isometry3::from_parts(Translation3::from(t), rot(0)?);
    let mut articulation = Vec::with_capacity(45);
    for j in 0..FINGER_JOINTS {
        let aa = rot(j + 1)?.scaled_axis();
        articulation.extend([aa.x, aa.y, aa.z]);
    }
    Some(HandPose { global: world_from_wrist.rotation.scaled_axis(), translation: world_from_wrist.translation.vector, articulation })
}

/// The last window frame of a window as a single-frame grasp (for scoring the flow model's grasp
/// at the transition with the same code as SNS-Grasp's).
pub fn window_last_pose(window: &[f32], world_from_object: &Isometry3<f64>) -> Option<HandPose> {
    let n = window.len() / FRAME_DIM;
    pose_of_frame(&window[(n - 1) * FRAME_DIM..n * FRAME_DIM], world_from_object)
}

/// Per-joint parameter columns of [`HandPose`] as `HandModel::vertices_jacobian` orders them
/// (global rotation 0..3, translation 3..6, articulation 6..51): the columns of joint `j` of the
/// single-frame grasp (0 = wrist rotation, 1..=15 the finger joints, 16 = wrist translation).
pub fn joint_columns(j: usize) -> [usize; 3] {
    match j {
        0 => [0, 1, 2],
        16 => [3, 4, 5],
        j => [6 + 3 * (j - 1), 7 + 3 * (j - 1), 8 + 3 * (j - 1)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn rot(axis: Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle))
    }

    fn pose() -> HandPose {
        HandPose {
            global: Vector3::new(0.3, -0.2, 1.1),
            translation: Vector3::new(0.4, -0.1, 0.82),
            articulation: (0..45).map(|i| 0.02 * i as f64 - 0.3).collect(),
        }
    }

    #[test]
    fn window_frame_round_trips() {
        let obj = Isometry3::from_parts(Translation3::new(0.42, -0.12, 0.75), rot(Vector3::z(), 0.7));
        let p = pose();
        let back = pose_of_frame(&frame_of(&p, &obj), &obj).unwrap();
        assert!((back.translation - p.translation).norm() < 1e-6);
        assert!((UnitQuaternion::from_scaled_axis(back.global).angle_to(&UnitQuaternion::from_scaled_axis(p.global))) < 1e-5);
        for (a, b) in back.articulation.iter().zip(&p.articulation) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn single_frame_grasp_round_trips() {
        let obj = Isometry3::from_parts(Translation3::new(0.4, 0.1, 0.75), rot(Vector3::new(0.2, 0.1, 1.0), -0.4));
        let p = pose();
        let g = grasp_of(&p, &obj);
        assert_eq!(g.len(), 99);
        let back = pose_of_grasp(&g, &obj).unwrap();
        assert!((back.translation - p.translation).norm() < 1e-6);
        for j in 0..FINGER_JOINTS {
            let a = UnitQuaternion::from_scaled_axis(Vector3::from_column_slice(&back.articulation[3 * j..3 * j + 3]));
            let b = UnitQuaternion::from_scaled_axis(Vector3::from_column_slice(&p.articulation[3 * j..3 * j + 3]));
            assert!(a.angle_to(&b) < 1e-5, "joint {j}");
        }
    }

    #[test]
    fn joint_columns_cover_every_parameter_once() {
        let mut all: Vec<usize> = (0..17).flat_map(joint_columns).collect();
        all.sort();
        assert_eq!(all, (0..51).collect::<Vec<_>>());
    }
}
