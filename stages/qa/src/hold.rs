//! Whether a grasp holds: its Ferrari–Canny ε (`hoiprior_core::quality`), the GraspTTA
//! simulation (the papers' row) and, for a seeded sample of the dataset's grasps, the strict
//! simulation (six gravity directions, a longer hold, a stated friction; about 40 times the
//! GraspTTA cost).

use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::Solid;
use hoiprior_core::rng::Lcg;
use hoiprior_core::sim::{HAND_CELL_M, SimConfig, SimHand, SimObject};
use hoiprior_schemas::prior::ManifestRow;
use hoiprior_schemas::qa::{QaSim, QaStrictSim};
use nalgebra::{Isometry3, Point3, Vector3};
use std::collections::BTreeSet;

/// The hold figures of one grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct Hold {
    pub epsilon: f64,
    pub contacts: usize,
    pub sim: QaSim,
    pub strict: Option<QaStrictSim>,
}

impl Hold {
    /// The "does not hold" flag: the GraspTTA protocol fails, or the strict one where it ran.
    pub fn does_not_hold(&self) -> bool {
        !self.sim.success || self.strict.as_ref().is_some_and(|s| !s.holds)
    }
}

/// ε, the GraspTTA simulation and (when `strict` is given) the strict simulation of a hand
/// (`hand`, its bone per vertex `parts`) holding `object` at `world_from_object`. The object's
/// decomposition and the hand's convex pieces are built once for both simulations, as
/// `hoiprior_core::sim::simulate_grasp` builds them.
pub fn hold(
    hand: &TriMesh,
    parts: &[u32],
    object: &TriMesh,
    solid: &Solid,
    world_from_object: &Isometry3<f64>,
    cfg: &crate::Config,
    strict: bool,
) -> Result<Hold, String> {
    let obj = SimObject::new(object, cfg.sim.max_convex_hulls).map_err(|e| e.to_string())?;
    let com = world_from_object * Point3::from(obj.local_center_of_mass());
    let hand_world: Vec<Vector3<f64>> = hand.vertices.iter().map(|v| Vector3::from(*v)).collect();
    let q = hoiprior_core::quality::grasp_quality(solid, &com.coords, &hand_world, parts, &cfg.quality);
    let pieces = SimHand::convex_pieces(hand, Some(parts), HAND_CELL_M).map_err(|e| e.to_string())?;
    let sim = hoiprior_core::sim::simulate_with(&obj, &pieces, world_from_object, &cfg.sim).map_err(|e| e.to_string())?;
    let strict = if strict {
        let s = hoiprior_core::sim::simulate_strict_with(&obj, &pieces, world_from_object, &cfg.strict_sim).map_err(|e| e.to_string())?;
        Some(QaStrictSim {
            holds: s.holds,
            displacements_cm: s.displacements_m.map(|d| 100.0 * d),
            max_displacement_cm: 100.0 * s.max_displacement_m,
        })
    } else {
        None
    };
    Ok(Hold {
        epsilon: q.epsilon,
        contacts: q.contacts.len(),
        sim: QaSim { displacement_cm: 100.0 * sim.displacement_m, success: sim.success, hulls: sim.hulls },
        strict,
    })
}

/// The grasps of the strict sample: `n` of the manifest's grasps (row index, grasp index in
/// the row), drawn without replacement with `seed` (all of them when there are at most `n`).
pub fn strict_sample(rows: &[ManifestRow], n: usize, seed: u64) -> BTreeSet<(usize, usize)> {
    let mut all: Vec<(usize, usize)> = rows.iter().enumerate().flat_map(|(r, row)| (0..row.grasps.len()).map(move |g| (r, g))).collect();
    if all.len() > n {
        // A partial Fisher–Yates shuffle: the first n are a uniform sample.
        let mut rng = Lcg::new(seed);
        for i in 0..n {
            let j = i + ((rng.uniform() * (all.len() - i) as f64) as usize).min(all.len() - i - 1);
            all.swap(i, j);
        }
        all.truncate(n);
    }
    all.into_iter().collect()
}

/// A `strict_sim` config read over [`SimConfig::strict`]: the fields given replace the strict
/// protocol's, the others keep it (a plain `SimConfig` would fill them with the GraspTTA
/// defaults).
pub fn strict_over_defaults<'de, D: serde::Deserializer<'de>>(d: D) -> Result<SimConfig, D::Error> {
    use serde::Deserialize as _;
    use serde::de::Error as _;
    let given = serde_json::Value::deserialize(d)?;
    let serde_json::Value::Object(given) = given else {
        return Err(D::Error::custom("strict_sim: expected an object of SimConfig fields"));
    };
    let mut merged = serde_json::to_value(SimConfig::strict()).map_err(D::Error::custom)?;
    if let serde_json::Value::Object(m) = &mut merged {
        m.extend(given);
    }
    serde_json::from_value(merged).map_err(|e| D::Error::custom(format!("strict_sim: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(grasps: usize) -> ManifestRow {
        ManifestRow {
            id: "e".into(),
            file: "e.hdf5".into(),
            task: "t".into(),
            instruction: None,
            frames: 1,
            fps: 30.0,
            grasps: vec![
                hoiprior_schemas::prior::GraspQuality {
                    hand: hoiprior_schemas::Side::Right,
                    object: "o".into(),
                    transition_frame: 0,
                    release_frame: 1,
                    transition_penetration_cm: 0.0,
                    transition_contact_ratio: 0.0,
                    fingerpads_in_contact: vec![],
                    max_approach_penetration_cm: 0.0,
                    max_manipulation_penetration_cm: 0.0,
                    repaired_frames: 0,
                    align_offset_mm: 0.0,
                    align_before: None,
                    align_after: None,
                };
                grasps
            ],
            split: "train".into(),
            split_group: "t/o".into(),
        }
    }

    #[test]
    fn the_strict_sample_is_seeded_and_sized() {
        let rows = vec![row(2), row(1), row(2), row(0), row(2)];
        assert_eq!(strict_sample(&rows, 10, 1).len(), 7, "fewer grasps than the sample: all");
        let a = strict_sample(&rows, 3, 7);
        assert_eq!(a.len(), 3);
        assert_eq!(a, strict_sample(&rows, 3, 7), "same seed, same sample");
        assert!(a.iter().all(|&(r, g)| g < rows[r].grasps.len()));
        let other: Vec<_> = (0..20).map(|s| strict_sample(&rows, 3, s)).collect();
        assert!(other.iter().any(|o| *o != a), "the seed changes the sample");
        assert!(strict_sample(&rows, 0, 1).is_empty());
    }
}
