//! `hoi align` and `hoi eval align`: I/O around the `align` stage.

use crate::render::Render;
use anyhow::{Context, Result};
use hoiprior_align::Config;
use hoiprior_schemas::align::AlignReport;
use nalgebra::Vector3;
use std::path::Path;

pub use hoiprior_align::files::{ObjectSource, parse_pose};
use hoiprior_jobs::eval::align::AlignEval;

/// The stage config from an optional JSON file.
pub fn config(path: Option<&Path>) -> Result<Config> {
    match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
            hoiprior_align::config_from_json(&text).with_context(|| format!("{}: bad align config", p.display()))
        }
        None => Ok(Config::default()),
    }
}

/// `--object` with `--pose`, `--frame` and `--hand`: `episode`, a lift folder, or a mesh file.
pub fn object_source(object: &Path, pose: Option<&str>, frame: Option<usize>, hand: &str) -> Result<ObjectSource> {
    if object.as_os_str() == "episode" {
        return Ok(ObjectSource::Episode);
    }
    if object.is_dir() {
        return Ok(ObjectSource::Lifted(object.to_path_buf()));
    }
    let pose = pose.context("--object is a mesh file: give its pose with --pose x,y,z,qw,qx,qy,qz")?;
    let frame = frame.context("--object is a mesh file: give the grasp frame with --frame")?;
    let hand = crate::args::parse_hand(hand)?;
    Ok(ObjectSource::Mesh { path: object.to_path_buf(), pose: parse_pose(pose)?, frame, hand })
}

/// `hoi align PATH --object ...`: the report (and `OUT/summary.json` when asked). With
/// `--object episode`, the grasps are the episode's own objects at the detected transitions.
pub fn align(path: &Path, src: &ObjectSource, model: &str, cfg: &Config, out: Option<&Path>) -> Result<AlignReport> {
    Ok(hoiprior_jobs::pipeline::align_files(path, src, model, cfg, out)?)
}

impl Render for AlignReport {
    fn text(&self) {
        let r = self;
        println!(
            "align {} (hand model {}, contact ≤ {} mm, voxels {} mm)",
            r.episode,
            r.hand_model,
            1e3 * r.contact_threshold_m,
            1e3 * r.voxel_pitch_m
        );
        println!(
            "hand  frame object           pen cm before→after   vol cm³ before→after   contact ratio   offset mm        iters  IK frames"
        );
        for g in &r.grasps {
            let o = g.object_offset_m;
            println!(
                "{:5} {:5} {:16} {:6.2} → {:5.2}       {:6.2} → {:5.2}        {:.3} → {:.3}   {:5.1} {:5.1} {:5.1}  {:4}  {:9}{}",
                g.hand.as_str(),
                g.frame,
                g.object,
                g.before.penetration_depth_cm,
                g.after.penetration_depth_cm,
                g.before.intersection_volume_cm3,
                g.after.intersection_volume_cm3,
                g.before.contact_ratio,
                g.after.contact_ratio,
                1e3 * o[0],
                1e3 * o[1],
                1e3 * o[2],
                g.iterations,
                g.ik_frames,
                if !g.aligned {
                    "  (not aligned: no contact possible)"
                } else if g.polished {
                    "  (held as given: polished, no offset search)"
                } else {
                    ""
                }
            );
        }
        if let Some(c) = &r.checks {
            println!(
                "holds? ε under μ = {} ({} cone edges); GraspTTA: μ {}, {} steps; strict: μ {}, {} steps per gravity direction (±x ±y ±z); {} kg, threshold {} cm",
                c.epsilon_friction,
                c.epsilon_cone_edges,
                c.grasptta_friction,
                c.grasptta_steps,
                c.strict_friction,
                c.strict_steps,
                c.object_mass_kg,
                100.0 * c.threshold_m
            );
            println!("hand  frame object           ε before→after      GraspTTA before→after        strict before→after");
            for g in &r.grasps {
                let (Some(b), Some(a)) = (&g.check_before, &g.check_after) else { continue };
                println!(
                    "{:5} {:5} {:16} {:6.3} → {:6.3}    {} → {}    {} → {}{}",
                    g.hand.as_str(),
                    g.frame,
                    g.object,
                    b.epsilon,
                    a.epsilon,
                    verdict(b.grasptta_holds, b.grasptta_displacement_cm),
                    verdict(a.grasptta_holds, a.grasptta_displacement_cm),
                    strict_verdict(b),
                    strict_verdict(a),
                    if a.holds() { "" } else { "  (does not hold)" }
                );
            }
        }
        for w in &r.warnings {
            println!("warning [{}]: {}", w.code, w.message);
        }
    }
}

/// `holds (0.4 cm)` or `falls (5.1 cm)`.
fn verdict(holds: bool, displacement_cm: f64) -> String {
    format!("{} ({:4.1} cm)", if holds { "holds" } else { "falls" }, displacement_cm)
}

fn strict_verdict(c: &hoiprior_schemas::align::GraspCheck) -> String {
    match (c.strict_holds, c.strict_max_displacement_cm) {
        (Some(h), Some(d)) => verdict(h, d),
        _ => "not run".into(),
    }
}

impl Render for AlignEval {
    fn text(&self) {
        let e = self;
        println!(
            "align on {} synthetic grasps (object moved by up to {:.0} mm, mean {:.1} mm; {}; contact ≤ {} mm, voxels {} mm)",
            e.grasps,
            1e3 * e.max_offset_m,
            e.mean_perturbation_mm,
            if e.true_hand { "from the true hand".to_string() } else { format!("articulation noise {} rad", e.articulation_noise_rad) },
            1e3 * e.contact_threshold_m,
            1e3 * e.voxel_pitch_m
        );
        println!("episode        object     pert mm  err mm (constrained/full)  pen cm  vol cm³  true contacts → after");
        for r in &e.rows {
            println!(
                "{:14} {:10} {:6.1}   {:6.2} / {:6.2} ({}D)        {:5.2}→{:4.2}  {:5.2}→{:4.2}  {:?} → {:?}",
                r.episode,
                r.object,
                1e3 * Vector3::from(r.perturbation_m).norm(),
                1e3 * r.constrained_offset_error_m,
                1e3 * r.offset_error_m,
                r.constrained_directions,
                r.before_penetration_cm,
                r.after_penetration_cm,
                r.before_volume_cm3,
                r.after_volume_cm3,
                r.true_contacts,
                r.after_contacts
            );
        }
        println!("                         before    after");
        println!("penetration (cm)         {:7.3}  {:7.3}", e.before_penetration_cm, e.after_penetration_cm);
        println!("intersection (cm³)       {:7.3}  {:7.3}", e.before_volume_cm3, e.after_volume_cm3);
        println!("contact ratio (vertices) {:7.3}  {:7.3}", e.before_contact_ratio, e.after_contact_ratio);
        println!("true fingerpads touching {:6.1}%  {:6.1}%", 100.0 * e.before_true_contact, 100.0 * e.after_true_contact);
        println!(
            "offset error: {:.2} mm along the constrained directions (p90 {:.2}; {} of {} grasps constrain one or more), {:.2} mm in full; {} polished as given; {:.1} ms per grasp",
            e.offset_error_constrained_mm,
            e.offset_error_constrained_p90_mm,
            e.constrained_grasps,
            e.grasps,
            e.offset_error_full_mm,
            e.polished,
            e.ms_per_grasp
        );
        if e.checked > 0 {
            println!(
                "hold (of {} checked): GraspTTA {:.1}% → {:.1}%, strict {:.1}% → {:.1}%; ε {:.4} → {:.4}; constrained offset error median {:.2} mm",
                e.checked,
                100.0 * e.before_held_grasptta,
                100.0 * e.after_held_grasptta,
                100.0 * e.before_held_strict,
                100.0 * e.after_held_strict,
                e.before_epsilon,
                e.after_epsilon,
                e.offset_error_constrained_median_mm
            );
        }
        for err in &e.errors {
            println!("error: {err}");
        }
    }
}
