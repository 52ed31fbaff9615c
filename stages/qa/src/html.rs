//! The static HTML report: `index.html` (summary, quarantine reasons, distributions, flagged
//! episodes worst first, every episode, the comparison, gates, settings), a page per episode
//! (timeline, rendered views, metrics before/after alignment) and `report.json`. Everything is
//! local (inline CSS and SVG, PNG files beside): it opens offline. Each page sets
//! `data-images-ok="loaded/total"` on `<body>` once loaded, which the browser test reads.

use crate::render::{CONTACT_COLOR, DEEP_COLOR, DEEP_M, SHALLOW_COLOR};
use crate::timeline::{Lane, svg as timeline};
use crate::{FIGURES, QaError};
use hoiprior_core::charts::{esc, histogram};
use hoiprior_schemas::qa::{QaComparison, QaEpisode, QaGrasp, QaMetrics, QaReport};
use std::fmt::Write as _;
use std::path::Path;

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}\
table{border-collapse:collapse;margin:8px 0 16px}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right;font-size:13px}\
th{background:#f2f4f7}td.l,th.l{text-align:left}.bad{color:#b00020;font-weight:600}.ok{color:#2e7d32}\
.grid{display:flex;flex-wrap:wrap;gap:12px}.card{border:1px solid #ddd;border-radius:6px;padding:8px;background:#fff}\
img{border:1px solid #ddd;border-radius:4px}figure{margin:0}figcaption{font-size:12px;color:#444;text-align:center}\
.swatch{display:inline-block;width:12px;height:12px;border:1px solid #999;vertical-align:middle;margin:0 4px 0 10px}\
.nohold{background:#b00020;color:#fff;padding:1px 6px;border-radius:3px;font-weight:600}h1{font-size:22px}h2{font-size:18px;margin-top:28px}small{color:#666}";

const CHECK: &str = "<script>window.addEventListener('load',function(){var i=Array.prototype.slice.call(document.images);\
var ok=i.filter(function(x){return x.complete&&x.naturalWidth>0;}).length;document.body.setAttribute('data-images-ok',ok+'/'+i.length);});</script>";

/// One grasp's timeline: (hand, lines (name, per-frame values), markers (frame, label)).
pub type Timeline = (String, Vec<(String, Vec<f64>)>, Vec<(usize, String)>);

fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body>\n{body}\n{CHECK}</body></html>\n",
        esc(title)
    )
}

fn num(v: f64) -> String {
    hoiprior_core::charts::fmt_num(v)
}

fn write_file(path: &Path, text: &str) -> Result<(), QaError> {
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p).map_err(|e| QaError::File { path: p.into(), reason: format!("cannot create: {e}") })?;
    }
    hoiprior_datasets::write_atomic(path, text.as_bytes()).map_err(|e| QaError::File { path: path.into(), reason: e.to_string() })
}

fn metrics_row(label: &str, m: Option<&QaMetrics>) -> String {
    match m {
        Some(m) => format!(
            "<tr><td class=l>{label}</td><td>{}</td><td>{}</td><td>{}</td><td class=l>{}</td></tr>",
            num(m.penetration_depth_cm),
            num(m.intersection_volume_cm3),
            num(m.contact_ratio),
            esc(&m.fingerpads_in_contact.join(", "))
        ),
        None => format!("<tr><td class=l>{label}</td><td colspan=4 class=l>not recorded</td></tr>"),
    }
}

/// A flag as the pages print it: `figure = value (op threshold)`, the `holds` flag as
/// "does not hold".
fn flag_text(f: &hoiprior_schemas::qa::QaFlag, sep: &str) -> String {
    if f.figure == "holds" {
        return "<span class=nohold>does not hold</span>".into();
    }
    format!("{}{sep}{} ({} {})", esc(&f.figure), num(f.value), esc(&f.op), num(f.threshold))
}

fn rgb(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// A grasp's hold figures: ε, the GraspTTA and strict verdicts, the "does not hold" flag.
fn hold_section(b: &mut String, r: &QaReport, g: &QaGrasp) {
    let st = &r.settings;
    let verdict = |ok: bool| if ok { "<span class=ok>holds</span>" } else { "<span class=bad>falls</span>" };
    let strict = match &g.sim_strict {
        Some(s) => format!(
            "{} · largest displacement {} cm (+x {}, −x {}, +y {}, −y {}, +z {}, −z {})",
            verdict(s.holds),
            num(s.max_displacement_cm),
            num(s.displacements_cm[0]),
            num(s.displacements_cm[1]),
            num(s.displacements_cm[2]),
            num(s.displacements_cm[3]),
            num(s.displacements_cm[4]),
            num(s.displacements_cm[5])
        ),
        None => "not in the strict sample".into(),
    };
    let _ = write!(
        b,
        "<p data-hold=\"{}\">{}</p><table><tr><th class=l>does it hold</th><th class=l>value</th></tr>\
<tr><td class=l>Ferrari–Canny ε (μ {}, {} cone edges, {} contacts)</td><td class=l>{}</td></tr>\
<tr><td class=l>GraspTTA protocol ({} steps, μ {}, gravity −z)</td><td class=l>{} · displacement {} cm</td></tr>\
<tr><td class=l>strict protocol ({} steps, μ {}, six gravity directions)</td><td class=l>{}</td></tr></table>",
        if g.does_not_hold { "no" } else { "yes" },
        if g.does_not_hold { "<span class=nohold>does not hold</span>" } else { "<span class=ok>holds</span>" },
        num(st.quality_friction),
        st.quality_cone_edges,
        g.contacts,
        num(g.epsilon),
        st.sim_steps,
        num(st.sim_friction),
        verdict(g.sim.success),
        num(g.sim.displacement_cm),
        st.strict_steps,
        num(st.strict_friction),
        strict
    );
}

/// A grasp's rendered views, each captioned with its name, and the colour legend.
fn views_section(b: &mut String, r: &QaReport, g: &QaGrasp) {
    b.push_str("<div class=grid>");
    for (k, img) in g.images.iter().enumerate() {
        let name = g.image_views.get(k).map(String::as_str).unwrap_or("unnamed view");
        let _ = write!(
            b,
            "<figure class=card><img src=\"../{}\" alt=\"{} hand, view {}: {}\" width=\"320\" height=\"320\"><figcaption>view {}: {}</figcaption></figure>",
            esc(img),
            esc(&g.hand),
            k + 1,
            esc(name),
            k + 1,
            esc(name)
        );
    }
    b.push_str("</div>");
    if !g.images.is_empty() {
        let _ = write!(
            b,
            "<p class=legend><small>hand:<span class=swatch style=\"background:{}\"></span>in contact (outside, within {} mm)\
<span class=swatch style=\"background:{}\"></span>penetrating, shallow<span class=swatch style=\"background:{}\"></span>penetrating {} mm or deeper\
<span class=swatch style=\"background:{}\"></span>free · object<span class=swatch style=\"background:{}\"></span></small></p>",
            rgb(CONTACT_COLOR),
            num(1e3 * r.settings.quality_contact_band_m),
            rgb(SHALLOW_COLOR),
            rgb(DEEP_COLOR),
            num(1e3 * DEEP_M),
            rgb(crate::views::HAND_COLOR),
            rgb(crate::views::OBJECT_COLOR)
        );
    }
}

fn episode_page(r: &QaReport, e: &QaEpisode, series: &[Timeline]) -> String {
    let mut b = String::new();
    let _ = write!(b, "<p><a href=\"../index.html\">← report</a></p><h1>{}</h1>", esc(&e.id));
    let _ = write!(
        b,
        "<p>{} · task {} · split {} · {} frames at {} Hz · tracking confidence {} · <small>{}</small></p>",
        esc(e.instruction.as_deref().unwrap_or("(no instruction)")),
        esc(&e.task),
        esc(&e.split),
        e.frames,
        num(e.fps),
        num(e.tracking_confidence),
        esc(&e.file)
    );
    if !e.flags.is_empty() {
        b.push_str("<p class=bad>Flagged: ");
        let list: Vec<String> = e.flags.iter().map(|f| flag_text(f, " = ")).collect();
        b.push_str(&list.join("; "));
        b.push_str("</p>");
    }
    for (g, (_, lines, markers)) in e.grasps.iter().zip(series) {
        let _ = write!(
            b,
            "<h2>{} hand · {} ({})</h2><p>transition frame {} · release frame {} · grasp {} s · object {} cm, {} triangles, {}</p>",
            esc(&g.hand),
            esc(&g.object_name),
            esc(&g.object),
            g.transition_frame,
            g.release_frame,
            num(g.grasp_duration_s),
            num(g.object_size_cm),
            g.object_triangles,
            if g.object_watertight { "watertight" } else { "<span class=bad>not watertight</span>" }
        );
        hold_section(&mut b, r, g);
        let colors = ["#1f77b4", "#ff7f0e", "#d62728", "#2ca02c"];
        let lanes: Vec<Lane<'_>> =
            lines.iter().zip(colors.iter().cycle()).map(|((label, v), c)| Lane { label, color: c, values: v }).collect();
        b.push_str("<div class=card>");
        b.push_str(&timeline(&format!("{} hand: timeline", g.hand), &lanes, markers));
        b.push_str("</div>");
        views_section(&mut b, r, g);
        let _ = write!(
            b,
            "<table><tr><th class=l>at the transition</th><th>penetration cm</th><th>volume cm³</th><th>contact ratio</th><th class=l>fingerpads in contact</th></tr>{}{}{}</table>",
            metrics_row("before alignment (align)", g.align_before.as_ref()),
            metrics_row("after alignment (align)", g.align_after.as_ref()),
            metrics_row("exported (this report)", Some(&g.metrics))
        );
        let _ = write!(
            b,
            "<table><tr><th class=l>figure</th><th>value</th></tr><tr><td class=l>simulation displacement (cm)</td><td class={}>{}</td></tr><tr><td class=l>max approach penetration (cm)</td><td>{}</td></tr><tr><td class=l>max manipulation penetration (cm)</td><td>{}</td></tr><tr><td class=l>align offset (mm)</td><td>{}</td></tr><tr><td class=l>repaired frames</td><td>{}</td></tr></table>",
            if g.sim.success { "ok" } else { "bad" },
            num(g.sim.displacement_cm),
            num(g.max_approach_penetration_cm),
            num(g.max_manipulation_penetration_cm),
            num(g.align_offset_mm),
            g.repaired_frames
        );
    }
    let _ = write!(b, "<p><small>hoiprior {} · schema {}</small></p>", esc(&r.hoiprior_version), esc(&r.schema_version));
    page(&format!("QA · {}", e.id), &b)
}

/// Write `report.json`, `index.html` and `episodes/*.html` into `out`. `series` gives, per
/// episode and grasp, the timeline lines and markers (from [`crate::series`]).
pub fn write_all(out: &Path, r: &QaReport, series: &[Vec<Timeline>]) -> Result<(), QaError> {
    write_file(&out.join("report.json"), &serde_json::to_string_pretty(r).expect("report serializes"))?;
    let mut b = String::new();
    summary_section(&mut b, r);
    gates_section(&mut b, r);
    distributions_section(&mut b, r);
    flagged_section(&mut b, r);
    episodes_section(&mut b, r);
    if let Some(c) = &r.comparison {
        comparison_section(&mut b, c);
    }
    settings_section(&mut b, r);
    write_file(&out.join("index.html"), &page("QA report", &b))?;
    for (e, s) in r.episodes.iter().zip(series) {
        write_file(&out.join(&e.page), &episode_page(r, e, s))?;
    }
    Ok(())
}

/// The index page's title and summary table, and the quarantined episodes by reason.
fn summary_section(b: &mut String, r: &QaReport) {
    let s = &r.summary;
    let _ = write!(
        b,
        "<h1>QA report</h1><p><small>{} · hoiprior {} · schema {}</small></p>",
        esc(&r.dataset),
        esc(&r.hoiprior_version),
        esc(&r.schema_version)
    );
    let _ = write!(
        b,
        "<h2>Summary</h2><p id=held class={}>Held: {:.0} % of {} grasps hold (GraspTTA protocol {:.0} %; strict protocol {}).</p>\
<table><tr><th>episodes in</th><th>exported</th><th>quarantined</th><th>grasps</th><th>flagged</th><th>simulation success</th></tr><tr><td>{}</td><td>{}</td><td class={}>{}</td><td>{}</td><td class={}>{}</td><td>{:.0} %</td></tr></table>",
        if s.held_fraction < 1.0 { "bad" } else { "ok" },
        100.0 * s.held_fraction,
        s.grasps,
        100.0 * s.sim_success_rate,
        match s.strict_held_fraction {
            Some(f) => format!(
                "{:.0} % of a seeded sample of {} (seed {}, up to {} per dataset)",
                100.0 * f,
                s.strict_simulated,
                r.settings.strict_seed,
                r.settings.strict_sample
            ),
            None => "not simulated".into(),
        },
        s.episodes_in,
        s.exported,
        if s.quarantined > 0 { "bad" } else { "ok" },
        s.quarantined,
        s.grasps,
        if s.flagged > 0 { "bad" } else { "ok" },
        s.flagged,
        100.0 * s.sim_success_rate
    );
    if !s.quarantine_reasons.is_empty() {
        b.push_str("<h2>Quarantined, by reason</h2><table><tr><th class=l>stage</th><th class=l>reason</th><th>episodes</th><th class=l>which</th></tr>");
        for g in &s.quarantine_reasons {
            let _ = write!(
                b,
                "<tr><td class=l>{}</td><td class=l>{}</td><td>{}</td><td class=l>{}</td></tr>",
                esc(&g.stage),
                esc(&g.reason),
                g.count,
                esc(&g.episodes.join(", "))
            );
        }
        b.push_str("</table>");
    }
}

/// The `--fail-on` gates and their results.
fn gates_section(b: &mut String, r: &QaReport) {
    if !r.gates.is_empty() {
        b.push_str("<h2>Gates</h2><table><tr><th class=l>gate</th><th>value</th><th>result</th></tr>");
        for g in &r.gates {
            let _ = write!(
                b,
                "<tr><td class=l>{}</td><td>{}</td><td class={}>{}</td></tr>",
                esc(&g.gate),
                num(g.value),
                if g.failed { "bad" } else { "ok" },
                if g.failed { "FAILED" } else { "passed" }
            );
        }
        b.push_str("</table>");
    }
}

/// The distribution table of every figure and its histogram (with its threshold).
fn distributions_section(b: &mut String, r: &QaReport) {
    b.push_str("<h2>Distributions</h2><table><tr><th class=l>figure</th><th>count</th><th>mean</th><th>min</th><th>p50</th><th>p95</th><th>max</th></tr>");
    for (name, unit, _) in FIGURES {
        if let Some(f) = r.figures.get(name) {
            let _ = write!(
                b,
                "<tr><td class=l>{} <small>({})</small></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                name,
                esc(unit),
                f.count,
                num(f.mean),
                num(f.min),
                num(f.p50),
                num(f.p95),
                num(f.max)
            );
        }
    }
    b.push_str("</table><div class=grid>");
    for (name, unit, _) in FIGURES {
        let vals: Vec<f64> = if crate::per_episode(name) {
            r.episodes.iter().filter_map(|e| crate::episode_figure(e, name)).collect()
        } else {
            r.episodes.iter().flat_map(|e| e.grasps.iter().filter_map(move |g| crate::figure(e, g, name))).collect()
        };
        let t = r.settings.thresholds.get(name).map(|t| t.1);
        let _ = write!(b, "<div class=card>{}</div>", histogram(name, unit, &vals, t));
    }
    b.push_str("</div>");
}

/// The flagged episodes, worst first, with their flags.
fn flagged_section(b: &mut String, r: &QaReport) {
    let by_id: std::collections::BTreeMap<&str, &QaEpisode> = r.episodes.iter().map(|e| (e.id.as_str(), e)).collect();
    let _ = write!(b, "<h2>Flagged episodes, worst first ({})</h2>", r.flagged.len());
    if r.flagged.is_empty() {
        b.push_str("<p class=ok>No episode crosses a threshold.</p>");
    } else {
        b.push_str("<table><tr><th class=l>episode</th><th class=l>flags</th></tr>");
        for id in &r.flagged {
            if let Some(e) = by_id.get(id.as_str()) {
                let list: Vec<String> = e.flags.iter().map(|f| flag_text(f, " ")).collect();
                let _ = write!(
                    b,
                    "<tr><td class=l><a href=\"{}\">{}</a></td><td class=l>{}</td></tr>",
                    esc(&e.page),
                    esc(&e.id),
                    list.join("; ")
                );
            }
        }
        b.push_str("</table>");
    }
}

/// Every episode with its first grasp's metrics.
fn episodes_section(b: &mut String, r: &QaReport) {
    b.push_str("<h2>Episodes</h2><table><tr><th class=l>episode</th><th class=l>task</th><th>split</th><th>grasps</th><th>penetration cm</th><th>volume cm³</th><th>contact ratio</th><th>sim cm</th><th>ε</th><th>GraspTTA</th><th>strict</th><th class=l>hold</th><th>confidence</th></tr>");
    for e in &r.episodes {
        let g = e.grasps.first();
        let f = |x: Option<f64>| x.map(num).unwrap_or_else(|| "–".into());
        let _ = write!(
            b,
            "<tr><td class=l><a href=\"{}\">{}</a></td><td class=l>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=l>{}</td><td>{}</td></tr>",
            esc(&e.page),
            esc(&e.id),
            esc(&e.task),
            esc(&e.split),
            e.grasps.len(),
            f(g.map(|g| g.metrics.penetration_depth_cm)),
            f(g.map(|g| g.metrics.intersection_volume_cm3)),
            f(g.map(|g| g.metrics.contact_ratio)),
            f(g.map(|g| g.sim.displacement_cm)),
            f(g.map(|g| g.epsilon)),
            g.map_or("–", |g| if g.sim.success { "holds" } else { "falls" }),
            g.and_then(|g| g.sim_strict.as_ref()).map_or("–", |s| if s.holds { "holds" } else { "falls" }),
            if e.grasps.iter().any(|g| g.does_not_hold) { "<span class=nohold>does not hold</span>" } else { "holds" },
            num(e.tracking_confidence)
        );
    }
    b.push_str("</table>");
}

/// The `--against` comparison: per figure this and the other report's mean and p95 with a
/// verdict, then the changed episodes.
fn comparison_section(b: &mut String, c: &QaComparison) {
    let _ = write!(
        b,
        "<h2>Against {}</h2><table><tr><th class=l>figure</th><th>this mean</th><th>other mean</th><th>this p95</th><th>other p95</th><th class=l>verdict</th></tr>",
        esc(&c.other)
    );
    for (name, d) in &c.figures {
        let cls = match d.verdict.as_str() {
            "better" => "ok",
            "worse" => "bad",
            _ => "",
        };
        let _ = write!(
            b,
            "<tr><td class=l>{name}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"l {cls}\">{}</td></tr>",
            num(d.this_mean),
            num(d.other_mean),
            num(d.this_p95),
            num(d.other_p95),
            esc(&d.verdict)
        );
    }
    b.push_str("</table>");
    if c.episodes.is_empty() {
        b.push_str("<p>No episode changed.</p>");
    } else {
        b.push_str(
            "<table><tr><th class=l>episode</th><th class=l>change</th><th class=l>verdict</th><th class=l>deltas (this − other)</th></tr>",
        );
        for e in &c.episodes {
            let d: Vec<String> = e.deltas.iter().filter(|(_, v)| v.abs() > 1e-9).map(|(k, v)| format!("{k} {}", num(*v))).collect();
            let _ = write!(
                b,
                "<tr><td class=l>{}</td><td class=l>{}</td><td class=l>{}</td><td class=l>{}</td></tr>",
                esc(&e.id),
                esc(&e.change),
                esc(&e.verdict),
                esc(&d.join(", "))
            );
        }
        b.push_str("</table>");
    }
}

/// The metric, simulation and threshold settings the report was made with.
fn settings_section(b: &mut String, r: &QaReport) {
    let st = &r.settings;
    let _ = write!(
        b,
        "<h2>Settings</h2><p>Metrics (hoiprior-core): contact within {} mm of the surface (share of hand vertices), interpenetration voxels at {} mm, hand model {}. Simulation (rapier, hand fixed, object dynamic from a convex decomposition): time step {} s, {} steps, friction {}, object mass {} kg, gravity ({}, {}, {}) m/s², success when the centre of mass moves less than {} cm (the GraspTTA protocol). Strict protocol: time step {} s, {} steps, friction {}, object mass {} kg, gravity {} m/s² along +x, −x, +y, −y, +z, −z in turn, holds when the centre of mass moves less than {} cm in all six; simulated for {} grasps per dataset at most (seed {}). ε: Ferrari–Canny, friction cone μ {} with {} edges, contacts within {} mm. Thresholds: {}.</p>",
        num(1e3 * st.contact_threshold_m),
        num(1e3 * st.voxel_pitch_m),
        esc(&st.hand_model),
        num(st.sim_timestep_s),
        st.sim_steps,
        num(st.sim_friction),
        num(st.sim_object_mass_kg),
        num(st.sim_gravity_m_s2[0]),
        num(st.sim_gravity_m_s2[1]),
        num(st.sim_gravity_m_s2[2]),
        num(st.sim_success_threshold_cm),
        num(st.strict_timestep_s),
        st.strict_steps,
        num(st.strict_friction),
        num(st.strict_object_mass_kg),
        num(st.strict_gravity_m_s2),
        num(st.strict_success_threshold_cm),
        st.strict_sample,
        st.strict_seed,
        num(st.quality_friction),
        st.quality_cone_edges,
        num(1e3 * st.quality_contact_band_m),
        esc(&st.thresholds.iter().map(|(k, (op, v))| format!("{k} {op} {}", num(*v))).collect::<Vec<_>>().join(", "))
    );
}

/// Write the report into `out`, reading the timelines from the dataset's prior files.
pub fn write(out: &Path, r: &QaReport) -> Result<(), QaError> {
    let root = Path::new(&r.dataset);
    let mut all = Vec::new();
    for e in &r.episodes {
        let ep = hoiprior_datasets::prior::read(&root.join(&e.file))?;
        let per: Vec<_> = ep
            .grasps
            .iter()
            .map(|g| {
                let lines: Vec<(String, Vec<f64>)> = crate::series(g, ep.fps).into_iter().map(|(k, v)| (k.to_string(), v)).collect();
                let markers = vec![
                    (g.window_start, "grasp window".to_string()),
                    (g.transition_frame, "transition".to_string()),
                    (g.release_frame, "release".to_string()),
                ];
                (g.hand.as_str().to_string(), lines, markers)
            })
            .collect();
        all.push(per);
    }
    write_all(out, r, &all)
}
