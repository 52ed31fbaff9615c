//! `--against`: this build's report against another's — per figure, mean and p95 of both and a
//! verdict; per episode, whether it was added, removed or changed (prior file hash) and how its
//! first grasp's figures moved.

use crate::FIGURES;
use hoiprior_schemas::qa::{EpisodeChange, FigureDelta, QaComparison, QaEpisode, QaReport};
use std::collections::BTreeMap;

/// Relative change under which a figure counts as the same.
const SAME: f64 = 0.01;

fn verdict(this: f64, other: f64, lower_is_better: bool) -> &'static str {
    if !(this.is_finite() && other.is_finite()) || (this - other).abs() <= SAME * other.abs().max(1e-9) {
        return "same";
    }
    if (this < other) == lower_is_better { "better" } else { "worse" }
}

pub fn compare(this: &QaReport, other: &QaReport) -> QaComparison {
    let figures = FIGURES
        .iter()
        .filter_map(|(name, _, lower)| {
            let (a, b) = (this.figures.get(*name)?, other.figures.get(*name)?);
            Some((
                name.to_string(),
                FigureDelta {
                    this_mean: a.mean,
                    other_mean: b.mean,
                    this_p95: a.p95,
                    other_p95: b.p95,
                    lower_is_better: *lower,
                    verdict: verdict(a.mean, b.mean, *lower).into(),
                },
            ))
        })
        .collect();
    let theirs: BTreeMap<&str, &QaEpisode> = other.episodes.iter().map(|e| (e.id.as_str(), e)).collect();
    let ours: BTreeMap<&str, &QaEpisode> = this.episodes.iter().map(|e| (e.id.as_str(), e)).collect();
    let mut episodes = Vec::new();
    for (id, e) in &ours {
        match theirs.get(id) {
            None => {
                episodes.push(EpisodeChange { id: id.to_string(), change: "added".into(), deltas: BTreeMap::new(), verdict: "same".into() })
            }
            Some(o) if o.sha256 != e.sha256 => {
                let mut deltas = BTreeMap::new();
                let (mut better, mut worse) = (0, 0);
                if let (Some(g), Some(h)) = (e.grasps.first(), o.grasps.first()) {
                    for (name, _, lower) in FIGURES {
                        if let (Some(a), Some(b)) = (crate::figure(e, g, name), crate::figure(o, h, name)) {
                            deltas.insert(name.to_string(), a - b);
                            match verdict(a, b, lower) {
                                "better" => better += 1,
                                "worse" => worse += 1,
                                _ => {}
                            }
                        }
                    }
                }
                let v = match (better, worse) {
                    (0, 0) => "same",
                    (_, 0) => "better",
                    (0, _) => "worse",
                    _ => "mixed",
                };
                episodes.push(EpisodeChange { id: id.to_string(), change: "changed".into(), deltas, verdict: v.into() });
            }
            Some(_) => {}
        }
    }
    for id in theirs.keys().filter(|id| !ours.contains_key(*id)) {
        episodes.push(EpisodeChange { id: id.to_string(), change: "removed".into(), deltas: BTreeMap::new(), verdict: "same".into() });
    }
    episodes.sort_by(|a, b| a.id.cmp(&b.id));
    QaComparison { other: other.dataset.clone(), figures, episodes }
}
