//! Stage `qa` end to end: a job builds a small prior dataset (one bad episode quarantined) and
//! writes its QA report; the report's metrics equal the metrics library's and the simulation's
//! on the same inputs; gates and the comparison of two builds; the HTML renders in headless
//! Chromium with no console errors and every image loaded.

use hoiprior_core::hand::{HandModel, ModelSpec};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::{MetricsConfig, Solid};
use hoiprior_schemas::Side;
use hoiprior_schemas::qa::QaReport;
use std::path::{Path, PathBuf};

fn job(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    let text = format!(
        "[job]\nname = \"{name}\"\n[inputs]\nroot = \"in\"\nkind = \"mcap\"\n[output]\ndataset = \"{name}-prior\"\nstore = \"{name}-store\"\n[execution]\nworkers = 2\n[qa]\nout = \"{name}-qa\"\nfail_on = [\"penetration_depth_cm.p95>50\"]\n[qa.config]\nviews = 2\nimage_size = 160\n{extra}"
    );
    std::fs::write(&p, text).unwrap();
    p
}

fn build(dir: &Path) -> (hoiprior_jobs::driver::Summary, QaReport) {
    let input = dir.join("in");
    let cfg = hoiprior_datasets::synth::SynthConfig { render: false, ..Default::default() };
    for i in 0..2 {
        hoiprior_jobs::job::write_synthetic(&input, 31, i, &cfg).unwrap();
    }
    std::fs::write(input.join("broken.mcap"), b"not an mcap file at all").unwrap();
    let spec = hoiprior_jobs::spec::JobSpec::load(&job(dir, "a", "")).unwrap();
    let o =
        hoiprior_jobs::job::RunOptions { mode: hoiprior_jobs::engine::Mode::All, executor: "local".into(), workers: 2, progress: false };
    let s = hoiprior_jobs::job::run_local(&spec, &o).unwrap();
    let r: QaReport = serde_json::from_slice(&std::fs::read(dir.join("a-qa/report.json")).unwrap()).unwrap();
    (s, r)
}

/// Chromium, where the test setup installed it (`scripts/setup.sh`); required under CI.
fn chromium() -> Option<PathBuf> {
    let found = ["/usr/bin/chromium", "/usr/bin/chromium-browser"].iter().map(PathBuf::from).find(|p| p.exists());
    assert!(found.is_some() || std::env::var_os("CI").is_none(), "chromium missing under CI (scripts/setup.sh installs it)");
    found
}

/// Load `page` headless; (the DOM after load, Chromium's log).
fn load(chrome: &Path, page: &Path, profile: &Path) -> (String, String) {
    let out = std::process::Command::new(chrome)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=10000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--dump-dom")
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap();
    (String::from_utf8_lossy(&out.stdout).to_string(), String::from_utf8_lossy(&out.stderr).to_string())
}

fn images_ok(dom: &str) -> Option<(usize, usize)> {
    let v = dom.split("data-images-ok=\"").nth(1)?.split('"').next()?;
    let (a, b) = v.split_once('/')?;
    Some((a.parse().ok()?, b.parse().ok()?))
}

fn console_errors(log: &str) -> Vec<&str> {
    log.lines()
        .filter(|l| l.contains("CONSOLE") && (l.contains("Uncaught") || l.contains(":ERROR:") || l.contains("Failed to load")))
        .collect()
}

#[test]
fn the_report_uses_the_metrics_library_and_renders_in_chromium() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (s, r) = build(d);
    assert_eq!((s.episodes_ok, s.episodes_failed), (2, 1));
    let qa = s.qa.as_ref().expect("the job wrote its report");
    assert!(qa.gates_failed.is_empty(), "{:?}", qa.gates_failed);
    assert_eq!(s.exit_code(), hoiprior_jobs::driver::EXIT_QUARANTINED);

    // Summary and quarantine reasons.
    assert_eq!((r.summary.episodes_in, r.summary.exported, r.summary.quarantined), (3, 2, 1));
    assert_eq!(r.summary.quarantine_reasons.len(), 1);
    let g = &r.summary.quarantine_reasons[0];
    assert_eq!((g.stage.as_str(), g.count), ("ingest", 1));
    assert!(g.reason.contains("not a supported episode source"), "{}", g.reason);
    assert_eq!(r.gates.len(), 1);
    for f in
        ["penetration_depth_cm", "intersection_volume_cm3", "contact_ratio", "sim_displacement_cm", "object_size_cm", "tracking_confidence"]
    {
        assert_eq!(r.figures[f].count, 2, "{f}");
    }

    // One implementation: the report's metrics and displacement equal the libraries' on the same
    // inputs (the exported hand pose and object at the transition).
    let model = ModelSpec::parse("open").unwrap().load(Side::Right).unwrap();
    for e in &r.episodes {
        let prior = hoiprior_datasets::prior::read(&d.join("a-prior").join(&e.file)).unwrap();
        for (qg, pg) in e.grasps.iter().zip(&prior.grasps) {
            let (pose, world_from_object) = hoiprior_datasets::prior::pose_at(pg, pg.transition_frame).unwrap();
            let mesh = hoiprior_datasets::prior::object_mesh(pg).unwrap();
            let verts = model.vertices(&pose);
            let solid = Solid::new(&mesh, world_from_object).unwrap();
            let m =
                hoiprior_core::metrics::hand_object(&verts, model.faces(), model.fingerpads(), &solid, &MetricsConfig::default()).unwrap();
            assert_eq!(qg.metrics, hoiprior_datasets::prior::qa_metrics(&m), "{}", e.id);
            // The reconstruction is the exported frame: the stored per-frame penetration agrees
            // (to the f32 storage).
            let stored = hoiprior_qa::series(pg, prior.fps)["penetration (cm)"][pg.transition_frame];
            assert!((stored - qg.metrics.penetration_depth_cm).abs() < 0.02, "{}: {stored} vs {}", e.id, qg.metrics.penetration_depth_cm);
            let hand = TriMesh { vertices: verts.iter().map(|v| [v.x, v.y, v.z]).collect(), triangles: model.faces().to_vec() };
            let parts = hoiprior_core::sim::skinned_parts(&model);
            let obj = hoiprior_core::sim::SimObject::new(&mesh, 16).unwrap();
            let sim_hand = hoiprior_core::sim::SimHand::convex_pieces(&hand, Some(&parts), hoiprior_core::sim::HAND_CELL_M).unwrap();
            let sim =
                hoiprior_core::sim::simulate_with(&obj, &sim_hand, &world_from_object, &hoiprior_core::sim::SimConfig::default()).unwrap();
            assert_eq!(qg.sim.displacement_cm, 100.0 * sim.displacement_m, "{}", e.id);
            assert_eq!(qg.images.len(), 2);
            for img in &qg.images {
                assert!(std::fs::read(d.join("a-qa").join(img)).unwrap().starts_with(b"\x89PNG"), "{img}");
            }
        }
        assert!(d.join("a-qa").join(&e.page).exists());
    }

    // Gates: a failing gate is reported (exit code 4 for `hoi qa` and the job).
    let mut rep = hoiprior_core::stage::Collect::default();
    let cfg = hoiprior_qa::Config { views: 1, image_size: 64, ..Default::default() };
    let gated = hoiprior_qa::write_report(
        &d.join("a-prior"),
        &d.join("gated"),
        &cfg,
        None,
        &["exported<5".into(), "contact_ratio.min>2".into()],
        &mut rep,
    )
    .unwrap();
    assert_eq!(gated.gates.iter().map(|g| g.failed).collect::<Vec<_>>(), vec![true, false]);
    assert!(hoiprior_qa::write_report(&d.join("a-prior"), &d.join("gated"), &cfg, None, &["bogus>1".into()], &mut rep).is_err());

    // Two builds: the same episodes through another propagate config.
    let spec_b = hoiprior_jobs::spec::JobSpec::load(&job(d, "b", "[stages.propagate]\nrelease_frames = 6\nfade_out_s = 0.1\n")).unwrap();
    let o =
        hoiprior_jobs::job::RunOptions { mode: hoiprior_jobs::engine::Mode::All, executor: "local".into(), workers: 2, progress: false };
    hoiprior_jobs::job::run_local(&spec_b, &o).unwrap();
    let cmp = hoiprior_qa::write_report(&d.join("a-prior"), &d.join("cmp"), &cfg, Some(&d.join("b-prior")), &[], &mut rep).unwrap();
    let c = cmp.comparison.as_ref().unwrap();
    assert_eq!(c.figures.len(), hoiprior_qa::FIGURES.len());
    assert!(c.episodes.iter().all(|e| e.change == "changed"), "{:?}", c.episodes);
    let same = hoiprior_qa::write_report(&d.join("a-prior"), &d.join("same"), &cfg, Some(&d.join("a-prior")), &[], &mut rep).unwrap();
    assert!(same.comparison.unwrap().episodes.is_empty());
    let index = std::fs::read_to_string(d.join("cmp/index.html")).unwrap();
    assert!(index.contains("Against ") && index.contains("Quarantined, by reason"));

    // Headless Chromium: no console errors, every image loads; a broken image is caught.
    let Some(chrome) = chromium() else { return };
    let profile = tempfile::tempdir().unwrap();
    let (dom, log) = load(&chrome, &d.join("a-qa/index.html"), profile.path());
    assert_eq!(images_ok(&dom).map(|(a, _)| a), images_ok(&dom).map(|(_, b)| b), "index images: {dom:.300}");
    assert!(console_errors(&log).is_empty(), "{:?}", console_errors(&log));
    let page = d.join("a-qa").join(&r.episodes[0].page);
    let (dom, log) = load(&chrome, &page, profile.path());
    assert_eq!(images_ok(&dom), Some((2, 2)), "episode page images");
    assert!(console_errors(&log).is_empty(), "{:?}", console_errors(&log));
    let broken = d.join("a-qa/episodes/broken.html");
    std::fs::write(&broken, std::fs::read_to_string(&page).unwrap().replacen("../images/", "../missing/", 1)).unwrap();
    let (dom, _) = load(&chrome, &broken, profile.path());
    assert_eq!(images_ok(&dom), Some((1, 2)), "the check sees a missing image");
}
