//! Diagnostic for the multi-view stereo depth: on synthetic MCAP episodes (which carry the
//! rendered depth), compare the stereo depth of every STEP-th frame of the WINDOW_S seconds
//! before the true transition with the rendered depth, on the object's pixels (rendered
//! points within 2 mm of the true mesh). Usage: `mvs_diag DIR [STEP] [WINDOW_S]`; MVS
//! settings as JSON in the `MVS` environment variable.
use hoiprior_core::frames::iso_from_pose;
use hoiprior_datasets::load_episode;
use hoiprior_datasets::synth::Truth;
use hoiprior_lift::MvsConfig;
use hoiprior_lift::geometry::{Pinhole, pt};
use hoiprior_lift::metrics::Placed;
use hoiprior_lift::provider::{DepthProvider, DepthRequest, MvsDepth};
use nalgebra::{Isometry3, Vector3};

fn main() {
    let dir = std::env::args().nth(1).unwrap();
    let step: usize = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(9);
    let win_s: f64 = std::env::args().nth(3).map(|s| s.parse().unwrap()).unwrap_or(1.5);
    let cfg: MvsConfig = std::env::var("MVS").ok().map(|s| serde_json::from_str(&s).unwrap()).unwrap_or_default();
    let mut paths: Vec<_> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "mcap")).collect();
    paths.sort();
    let (mut tot_obj, mut tot_cov, mut errs) = (0usize, 0usize, Vec::new());
    for p in paths {
        let t: Truth = serde_json::from_str(&std::fs::read_to_string(p.with_extension("truth.json")).unwrap()).unwrap();
        let frame = t.transitions["right"][0];
        let loaded = load_episode(&p).unwrap();
        let ep = &loaded.episode;
        let k = Pinhole::from_calibration(ep.meta.cameras.first().unwrap());
        let kind = hoiprior_datasets::objects::ObjectKind::from_uid(&t.target).unwrap();
        let truth = Placed::new(&kind.mesh(), iso_from_pose(&t.object_poses[&t.target][frame])).unwrap();
        let mut frames = hoiprior_lift::source::open_frames(&p, ep).unwrap();
        let first = frame.saturating_sub((win_s * 30.0) as usize);
        let window: Vec<(usize, Isometry3<f64>)> =
            (first..=frame).filter_map(|f| ep.camera_poses[f].map(|q| (f, iso_from_pose(&q)))).collect();
        let all: Vec<usize> = window.iter().map(|w| w.0).collect();
        frames.prepare(&all).unwrap();
        let tips: Vec<Vector3<f64>> = [4, 8, 12, 16, 20]
            .iter()
            .filter_map(|&i| ep.hand(hoiprior_schemas::Side::Right)[frame].keypoints[i].map(Vector3::from))
            .collect();
        let hand_bones: std::collections::BTreeMap<usize, hoiprior_lift::geometry::Bones> = window
            .iter()
            .map(|(f, _)| {
                let bones = hoiprior_schemas::Side::BOTH
                    .iter()
                    .flat_map(|s| ep.hand(*s).get(*f).map(|h| hoiprior_lift::geometry::hand_segments(h, 0.3)).unwrap_or_default())
                    .collect();
                (*f, bones)
            })
            .collect();
        let mut mvs = MvsDepth::new(cfg.clone());
        let (mut e_obj, mut e_cov, mut e_err, mut e_sgn) = (0, 0, Vec::new(), Vec::new());
        for &(f, pose) in window.iter().step_by(step) {
            let req = DepthRequest { frame: f, k: &k, world_from_camera: pose, window: &window, anchors: &tips, hand_bones: &hand_bones };
            let Ok(d) = mvs.depth(&req, frames.as_mut()) else { continue };
            let ch = frames.depth(f).unwrap().unwrap();
            for v in 0..k.height {
                for u in 0..k.width {
                    let z = ch.at(u, v) as f64;
                    if z <= 0.0 {
                        continue;
                    }
                    let x = (pose * pt(&k.unproject(u, v, z))).coords;
                    if truth.distance(&x) > 0.002 {
                        continue;
                    }
                    e_obj += 1;
                    let m = d.at(u, v) as f64;
                    if m > 0.0 {
                        e_cov += 1;
                        e_err.push((m - z).abs());
                        e_sgn.push(m - z);
                    }
                }
            }
        }
        e_err.sort_by(f64::total_cmp);
        e_sgn.sort_by(f64::total_cmp);
        let sm = e_sgn.get(e_sgn.len() / 2).copied().unwrap_or(f64::NAN);
        print!(
            "signed median {:6.1} mm q10 {:6.1} q90 {:6.1} | ",
            1000.0 * sm,
            1000.0 * e_sgn.get(e_sgn.len() / 10).copied().unwrap_or(0.0),
            1000.0 * e_sgn.get(9 * e_sgn.len() / 10).copied().unwrap_or(0.0)
        );
        let med = e_err.get(e_err.len() / 2).copied().unwrap_or(f64::NAN);
        let big = e_err.iter().filter(|e| **e > 0.01).count() as f64 / e_err.len().max(1) as f64;
        println!(
            "{} {:8} obj px {:6} covered {:5.1}% median err {:5.1} mm  >1cm {:4.1}%",
            t.id,
            kind.name(),
            e_obj,
            100.0 * e_cov as f64 / e_obj.max(1) as f64,
            1000.0 * med,
            100.0 * big
        );
        tot_obj += e_obj;
        tot_cov += e_cov;
        errs.extend(e_err);
    }
    errs.sort_by(f64::total_cmp);
    let big = errs.iter().filter(|e| **e > 0.01).count() as f64 / errs.len().max(1) as f64;
    println!(
        "ALL covered {:5.1}% median err {:5.1} mm >1cm {:4.1}%",
        100.0 * tot_cov as f64 / tot_obj.max(1) as f64,
        1000.0 * errs.get(errs.len() / 2).copied().unwrap_or(f64::NAN),
        100.0 * big
    );
}
