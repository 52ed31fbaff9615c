//! `--fail-on` gates: `FIGURE.STAT OP VALUE` (STAT: count, mean, min, p50, p95, max), or a
//! summary figure `quarantined`, `flagged`, `sim_success_rate`, `exported`, `held` (the share of
//! grasps without the "does not hold" flag), `held_strict` (the share of the strict sample that
//! holds); OP: `>`, `>=`, `<`, `<=`. A gate fails when its condition holds, e.g.
//! `penetration_depth_cm.p95>0.5` or `held<0.9`, and when the report lacks its value (a
//! `held_strict` gate on a report that simulated no grasp strictly).

use crate::QaError;
use hoiprior_schemas::qa::{GateResult, QaReport};

#[derive(Debug, Clone, PartialEq)]
pub struct Gate {
    pub text: String,
    pub lhs: String,
    pub op: String,
    pub value: f64,
}

const SUMMARY: [&str; 6] = ["quarantined", "flagged", "sim_success_rate", "exported", "held", "held_strict"];
const STATS: [&str; 6] = ["count", "mean", "min", "p50", "p95", "max"];

impl Gate {
    pub fn parse(text: &str) -> Result<Gate, QaError> {
        let bad = |reason: String| QaError::Gate { gate: text.into(), reason };
        let t: String = text.chars().filter(|c| !c.is_whitespace()).collect();
        let (pos, op) = [">=", "<=", ">", "<"]
            .iter()
            .find_map(|op| t.find(op).map(|p| (p, *op)))
            .ok_or_else(|| bad("expected FIGURE.STAT>VALUE (or <, >=, <=)".into()))?;
        let (lhs, rhs) = (&t[..pos], &t[pos + op.len()..]);
        let value: f64 = rhs.parse().map_err(|_| bad(format!("{rhs:?} is not a number")))?;
        if !SUMMARY.contains(&lhs) {
            let (fig, stat) =
                lhs.rsplit_once('.').ok_or_else(|| bad(format!("{lhs:?}: expected FIGURE.STAT or one of {}", SUMMARY.join(", "))))?;
            if !crate::FIGURES.iter().any(|f| f.0 == fig) {
                return Err(bad(format!("unknown figure {fig:?} (known: {})", crate::figure_names())));
            }
            if !STATS.contains(&stat) {
                return Err(bad(format!("unknown statistic {stat:?} (known: {})", STATS.join(", "))));
            }
        }
        Ok(Gate { text: text.into(), lhs: lhs.into(), op: op.into(), value })
    }

    /// The gate's value in `r` and whether it failed.
    pub fn evaluate(&self, r: &QaReport) -> GateResult {
        let v = match self.lhs.as_str() {
            "quarantined" => r.summary.quarantined as f64,
            "flagged" => r.summary.flagged as f64,
            "sim_success_rate" => r.summary.sim_success_rate,
            "exported" => r.summary.exported as f64,
            "held" => r.summary.held_fraction,
            "held_strict" => r.summary.strict_held_fraction.unwrap_or(f64::NAN),
            lhs => {
                let (fig, stat) = lhs.rsplit_once('.').unwrap_or((lhs, "mean"));
                r.figures.get(fig).map_or(f64::NAN, |s| match stat {
                    "count" => s.count as f64,
                    "min" => s.min,
                    "p50" => s.p50,
                    "p95" => s.p95,
                    "max" => s.max,
                    _ => s.mean,
                })
            }
        };
        let failed = v.is_nan()
            || match self.op.as_str() {
                ">" => v > self.value,
                ">=" => v >= self.value,
                "<" => v < self.value,
                _ => v <= self.value,
            };
        GateResult { gate: self.text.clone(), value: v, failed }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gates_parse_and_refuse() {
        let g = Gate::parse("penetration_depth_cm.p95 > 0.5").unwrap();
        assert_eq!((g.lhs.as_str(), g.op.as_str(), g.value), ("penetration_depth_cm.p95", ">", 0.5));
        assert_eq!(Gate::parse("quarantined>=1").unwrap().op, ">=");
        for bad in ["penetration_depth_cm.p95", "nope.p95>1", "contact_ratio.p99<1", "flagged>x", "helds<0.9"] {
            assert!(Gate::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(Gate::parse("held < 0.9").unwrap().lhs, "held");
        assert_eq!(Gate::parse("holds.mean<0.9").unwrap().lhs, "holds.mean");
    }

    fn report(held: f64, strict: Option<f64>) -> QaReport {
        let mut figures = std::collections::BTreeMap::new();
        figures.insert("holds".to_string(), hoiprior_schemas::qa::FigureStats { count: 4, mean: held, ..Default::default() });
        QaReport {
            schema_version: String::new(),
            hoiprior_version: String::new(),
            dataset: String::new(),
            settings: serde_json::from_value(serde_json::json!({
                "contact_threshold_m": 0.005, "voxel_pitch_m": 0.005, "sim_timestep_s": 0.004, "sim_steps": 35,
                "sim_friction": 3.0, "sim_object_mass_kg": 1.0, "sim_gravity_m_s2": [0.0, 0.0, -9.81],
                "sim_success_threshold_cm": 3.0, "thresholds": {}, "hand_model": "open"
            }))
            .unwrap(),
            summary: hoiprior_schemas::qa::QaSummary {
                grasps: 4,
                held_fraction: held,
                strict_held_fraction: strict,
                strict_simulated: usize::from(strict.is_some()) * 2,
                ..Default::default()
            },
            figures,
            episodes: vec![],
            flagged: vec![],
            comparison: None,
            gates: vec![],
        }
    }

    #[test]
    fn the_held_gate_trips_below_its_floor_and_passes_above() {
        let gate = Gate::parse("held<0.9").unwrap();
        let tripped = gate.evaluate(&report(0.75, None));
        assert!(tripped.failed && tripped.value == 0.75, "{tripped:?}");
        assert!(!gate.evaluate(&report(1.0, None)).failed);
        let mean = Gate::parse("holds.mean<0.9").unwrap();
        assert!(mean.evaluate(&report(0.75, None)).failed && !mean.evaluate(&report(0.95, None)).failed);
        let strict = Gate::parse("held_strict<0.5").unwrap();
        assert!(strict.evaluate(&report(1.0, Some(0.0))).failed && !strict.evaluate(&report(1.0, Some(1.0))).failed);
        let missing = strict.evaluate(&report(1.0, None));
        assert!(missing.failed && missing.value.is_nan(), "a gate on a value the report lacks fails: {missing:?}");
    }
}
