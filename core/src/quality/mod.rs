//! Grasp quality: the Ferrari–Canny ε of a grasp's contacts (force closure).
//!
//! * Contacts ([`Contact`]): a point on the object surface and the object's outward normal
//!   there; the hand pushes along −normal. [`hand_contacts`] finds them for a posed hand: per
//!   hand part (e.g. the bone of each vertex, [`crate::sim::skinned_parts`]) and per cell of
//!   [`QualityConfig::cell_m`], the deepest hand vertex within [`QualityConfig::contact_band_m`]
//!   of the surface (or inside), projected onto the surface.
//! * Wrenches: each contact's friction cone (Coulomb, coefficient [`QualityConfig::friction`])
//!   is linearised into [`QualityConfig::cone_edges`] edge forces of unit normal component; each
//!   edge force `f` at point `p` gives the wrench `(f, (p − c) × f / ρ)`, with `c` the object's
//!   centre of mass and `ρ` a torque length (the largest distance from `c` to the object's
//!   bounding-box corners in [`grasp_quality`]) that makes ε independent of the object's size.
//! * ε ([`epsilon`]): the radius of the largest ball about the origin inside the convex hull of
//!   all wrenches (the "L∞" or sum-of-magnitudes variant of Ferrari and Canny, 1992): the
//!   smallest wrench, of unit norm in this scaled space, that the grasp can resist with a total
//!   normal force of 1. 0 when the origin is not strictly inside: the grasp is not force
//!   closure (too few contacts, all on one side, or friction too low for their opposition).
//!   It is found as the minimum over unit directions `u` of the hull's support function
//!   `max_i w_i·u` (the distance of the nearest facet): many seeded starting directions,
//!   smoothed descent on the sphere, then the exact facets through the wrenches highest along the
//!   best direction; always an
//!   upper bound that tests compare with brute-force facet enumeration
//!   (`docs/decisions/0028-force-closure-epsilon.md`).
//!
//! Units: metres for points and lengths; ε is dimensionless. Deterministic (no global state).

use crate::metrics::{Solid, query_band};
use crate::rng::Lcg;
use nalgebra::{Matrix5, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How contacts are found and the friction cone is modelled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct QualityConfig {
    /// Coulomb friction coefficient μ of the contact cones. Default 0.5 (skin on plastic, wood
    /// or glass: about 0.5–1; the lower end is the conservative statement).
    pub friction: f64,
    /// Edges of the linearised friction cone. Default 8.
    pub cone_edges: usize,
    /// A hand vertex within this distance of the surface (m), or inside, is in contact.
    /// Default 0.002.
    pub contact_band_m: f64,
    /// Contacts of one hand part are grouped in cubic cells of this size (m), one contact per
    /// cell: a pad pressed into the surface (a patch of about a centimetre) is several contacts,
    /// which resist torsion as a soft finger does; a pad that only grazes it is one. Default
    /// 0.005.
    pub cell_m: f64,
}

impl Default for QualityConfig {
    fn default() -> Self {
        QualityConfig { friction: 0.5, cone_edges: 8, contact_band_m: 0.002, cell_m: 0.005 }
    }
}

/// An invalid [`QualityConfig`] field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("quality config: field `{field}`: {reason}")]
pub struct QualityError {
    pub field: &'static str,
    pub reason: String,
}

impl QualityConfig {
    /// Check every field (finite, in range).
    pub fn validate(&self) -> Result<(), QualityError> {
        let bad = |field, reason: String| Err(QualityError { field, reason });
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return bad("friction", format!("must be finite and ≥ 0, got {}", self.friction));
        }
        if !(3..=64).contains(&self.cone_edges) {
            return bad("cone_edges", format!("must be in 3..=64, got {}", self.cone_edges));
        }
        if !(self.contact_band_m.is_finite() && self.contact_band_m >= 0.0) {
            return bad("contact_band_m", format!("must be finite and ≥ 0, got {}", self.contact_band_m));
        }
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return bad("cell_m", format!("must be finite and > 0, got {}", self.cell_m));
        }
        Ok(())
    }
}

/// One contact of the hand on the object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    /// Contact point on the object surface (world, m).
    pub point: Vector3<f64>,
    /// Unit outward normal of the object at `point`; the hand pushes along −normal.
    pub normal: Vector3<f64>,
    /// How deep the hand is inside the object here (m; negative: a gap within the band).
    pub depth_m: f64,
    /// The hand part (e.g. bone) the contact belongs to.
    pub part: u32,
}

/// ε of a grasp and the contacts it was computed from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspQuality {
    /// Ferrari–Canny ε (dimensionless, ≥ 0; 0: not force closure).
    pub epsilon: f64,
    pub contacts: Vec<Contact>,
    /// Torque length ρ used to scale torques (m).
    pub torque_length_m: f64,
}

/// Unit tangents `(t1, t2)` completing `n` to a right-handed frame.
fn tangents(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let t1 = n.cross(&helper).normalize();
    (t1, n.cross(&t1))
}

/// The primitive wrenches of `contacts` (see the module docs).
pub fn wrenches(contacts: &[Contact], center_of_mass: &Vector3<f64>, torque_length_m: f64, cfg: &QualityConfig) -> Vec<Vector6<f64>> {
    let rho = if torque_length_m > 0.0 { torque_length_m } else { 1.0 };
    let mut out = Vec::with_capacity(contacts.len() * cfg.cone_edges);
    for c in contacts {
        let Some(n) = c.normal.try_normalize(1e-12) else { continue };
        let (t1, t2) = tangents(&n);
        let r = c.point - center_of_mass;
        for j in 0..cfg.cone_edges {
            let a = std::f64::consts::TAU * j as f64 / cfg.cone_edges as f64;
            let f = -n + cfg.friction * (a.cos() * t1 + a.sin() * t2);
            let t = r.cross(&f) / rho;
            out.push(Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z));
        }
    }
    out
}

/// Support function of the wrench set along `u`.
fn support(w: &[Vector6<f64>], u: &Vector6<f64>) -> f64 {
    w.iter().map(|x| x.dot(u)).fold(f64::NEG_INFINITY, f64::max)
}

/// Smoothed support (log-sum-exp at sharpness `beta`) and its gradient.
fn smooth_support(w: &[Vector6<f64>], u: &Vector6<f64>, beta: f64) -> (f64, Vector6<f64>) {
    let m = support(w, u);
    let mut z = 0.0;
    let mut g = Vector6::zeros();
    for x in w {
        let e = (beta * (x.dot(u) - m)).exp();
        z += e;
        g += x * e;
    }
    (m + z.ln() / beta, g / z)
}

/// Minimise the support over the unit sphere from `u` by gradient descent on the smoothed
/// support, sharpening it step by step; returns the best direction seen (true support).
fn descend(w: &[Vector6<f64>], mut u: Vector6<f64>, scale: f64) -> (f64, Vector6<f64>) {
    let mut best = (support(w, &u), u);
    for beta in [10.0, 40.0, 160.0, 640.0, 2560.0, 10240.0] {
        let b = beta / scale;
        let mut step = 0.5;
        for _ in 0..40 {
            let (f, g) = smooth_support(w, &u, b);
            let gt = g - u * g.dot(&u);
            if gt.norm() < 1e-12 * scale {
                break;
            }
            let mut moved = false;
            for _ in 0..20 {
                let cand = (u - gt * (step / scale)).normalize();
                if smooth_support(w, &cand, b).0 < f {
                    u = cand;
                    step *= 1.5;
                    moved = true;
                    break;
                }
                step *= 0.5;
            }
            let h = support(w, &u);
            if h < best.0 {
                best = (h, u);
            }
            if !moved {
                break;
            }
        }
    }
    best
}

/// Unit normal of the hyperplane through six wrenches (the generalised cross product of their
/// five differences), `None` when they are affinely dependent.
fn hyperplane(p: [&Vector6<f64>; 6]) -> Option<Vector6<f64>> {
    let d: Vec<Vector6<f64>> = (1..6).map(|k| p[k] - p[0]).collect();
    let mut n = Vector6::zeros();
    for c in 0..6 {
        let m = Matrix5::from_fn(|r, k| d[r][if k < c { k } else { k + 1 }]);
        let det = m.determinant();
        n[c] = if c % 2 == 0 { det } else { -det };
    }
    n.try_normalize(1e-300)
}

/// The nearest facet among the hyperplanes through six of the `top` wrenches highest along
/// `u`: a supporting hyperplane (no wrench beyond it) gives the exact distance of that facet.
fn facet_polish(w: &[Vector6<f64>], u: &Vector6<f64>, scale: f64) -> Option<f64> {
    let mut order: Vec<usize> = (0..w.len()).collect();
    order.sort_by(|&a, &b| w[b].dot(u).total_cmp(&w[a].dot(u)).then(a.cmp(&b)));
    let top = &order[..order.len().min(10)];
    let mut best: Option<f64> = None;
    let k = top.len();
    let mut idx = [0usize, 1, 2, 3, 4, 5];
    loop {
        let pts = idx.map(|i| &w[top[i]]);
        if let Some(mut n) = hyperplane(pts) {
            if n.dot(u) < 0.0 {
                n = -n;
            }
            let e = n.dot(pts[0]);
            if support(w, &n) <= e + 1e-9 * scale {
                best = Some(best.map_or(e, |b: f64| b.min(e)));
            }
        }
        // Next 6-combination of 0..k in lexicographic order.
        let Some(i) = (0..6).rev().find(|&i| idx[i] < k - 6 + i) else { break };
        idx[i] += 1;
        for j in i + 1..6 {
            idx[j] = idx[j - 1] + 1;
        }
    }
    best
}

/// Ferrari–Canny ε of `contacts` (see the module docs): 0 without force closure.
pub fn epsilon(contacts: &[Contact], center_of_mass: &Vector3<f64>, torque_length_m: f64, cfg: &QualityConfig) -> f64 {
    epsilon_of_wrenches(&wrenches(contacts, center_of_mass, torque_length_m, cfg))
}

/// ε of a wrench set: the distance from the origin to the boundary of its convex hull, 0 when
/// the origin is not strictly inside.
pub fn epsilon_of_wrenches(w: &[Vector6<f64>]) -> f64 {
    search(w, 32)
}

/// [`epsilon_of_wrenches`] descending from the `kept` best starting directions.
fn search(w: &[Vector6<f64>], kept: usize) -> f64 {
    // Six dimensions need at least seven wrenches to enclose the origin.
    if w.len() < 7 {
        return 0.0;
    }
    let scale = w.iter().map(|x| x.norm()).fold(0.0, f64::max);
    if scale <= 0.0 {
        return 0.0;
    }
    // Starting directions: against each wrench (a facet of a hull is often nearly opposite to
    // an unsupported wrench), the axes, and seeded random ones.
    let mut starts: Vec<Vector6<f64>> = w.iter().filter_map(|x| (-x).try_normalize(1e-12)).collect();
    for i in 0..6 {
        let mut e = Vector6::zeros();
        e[i] = 1.0;
        starts.push(e);
        starts.push(-e);
    }
    let mut rng = Lcg::new(0x0065_7073_696c_6f6e);
    for _ in 0..256.max(kept) {
        let v = Vector6::from_fn(|_, _| rng.gauss(1.0));
        if let Some(v) = v.try_normalize(1e-12) {
            starts.push(v);
        }
    }
    let mut scored: Vec<(f64, usize)> = starts.iter().enumerate().map(|(i, u)| (support(w, u), i)).collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut best = scored[0].0;
    for &(_, i) in scored.iter().take(kept) {
        let (h, u) = descend(w, starts[i], scale);
        best = best.min(h);
        if let Some(e) = facet_polish(w, &u, scale) {
            best = best.min(e);
        }
        if best <= 0.0 {
            return 0.0;
        }
    }
    best.max(0.0)
}

/// Contacts of a posed hand on `object`: per hand part (`parts[v]`, the part of vertex `v`) and
/// cell of [`QualityConfig::cell_m`], the deepest vertex within the contact band (or inside),
/// with the closest surface point and the outward normal there. Sorted by part, then cell.
pub fn hand_contacts(object: &Solid, hand_vertices: &[Vector3<f64>], parts: &[u32], cfg: &QualityConfig) -> Vec<Contact> {
    let mut best: BTreeMap<(u32, [i64; 3]), Contact> = BTreeMap::new();
    for (v, p) in hand_vertices.iter().enumerate() {
        let Some(hit) = query_band(object, p, cfg.contact_band_m) else { continue };
        if hit.distance > cfg.contact_band_m {
            continue;
        }
        let part = parts.get(v).copied().unwrap_or(0);
        let cell = [0, 1, 2].map(|i| (p[i] / cfg.cell_m).floor() as i64);
        // The outward normal at the surface point: the gradient points out of the solid from
        // outside points and toward the surface from inside ones, in both cases outward there.
        let normal = hit.gradient;
        let c = Contact { point: hit.closest, normal, depth_m: -hit.distance, part };
        match best.get(&(part, cell)) {
            Some(old) if old.depth_m >= c.depth_m => {}
            _ => {
                best.insert((part, cell), c);
            }
        }
    }
    best.into_values().collect()
}

/// Contacts of the posed hand ([`hand_contacts`]) and their ε about `center_of_mass`, torques
/// scaled by the largest distance from it to the object's bounding-box corners.
pub fn grasp_quality(
    object: &Solid,
    center_of_mass: &Vector3<f64>,
    hand_vertices: &[Vector3<f64>],
    parts: &[u32],
    cfg: &QualityConfig,
) -> GraspQuality {
    let contacts = hand_contacts(object, hand_vertices, parts, cfg);
    let (lo, hi) = object.bbox();
    let torque_length_m = (0..8)
        .map(|k| {
            Vector3::new(if k & 1 == 0 { lo.x } else { hi.x }, if k & 2 == 0 { lo.y } else { hi.y }, if k & 4 == 0 { lo.z } else { hi.z })
        })
        .map(|c| (c - center_of_mass).norm())
        .fold(0.0, f64::max);
    let epsilon = epsilon(&contacts, center_of_mass, torque_length_m, cfg);
    GraspQuality { epsilon, contacts, torque_length_m }
}

#[cfg(test)]
mod tests;
