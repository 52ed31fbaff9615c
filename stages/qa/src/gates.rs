//! `--fail-on` gates: `FIGURE.STAT OP VALUE` (STAT: count, mean, min, p50, p95, max), or a
//! summary figure `quarantined`, `flagged`, `sim_success_rate`, `exported`; OP: `>`, `>=`, `<`,
//! `<=`. A gate fails when its condition holds, e.g. `penetration_depth_cm.p95>0.5`.

use crate::QaError;
use hoiprior_schemas::qa::{GateResult, QaReport};

#[derive(Debug, Clone, PartialEq)]
pub struct Gate {
    pub text: String,
    pub lhs: String,
    pub op: String,
    pub value: f64,
}

const SUMMARY: [&str; 4] = ["quarantined", "flagged", "sim_success_rate", "exported"];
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
        let failed = match self.op.as_str() {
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
        for bad in ["penetration_depth_cm.p95", "nope.p95>1", "contact_ratio.p99<1", "flagged>x"] {
            assert!(Gate::parse(bad).is_err(), "{bad}");
        }
    }
}
