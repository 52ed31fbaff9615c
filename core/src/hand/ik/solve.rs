//! The damped linear solve of one Levenberg–Marquardt step: the articulation block structure of
//! `H`, the arrow-structured solve (per-block Cholesky and a 6×6 Schur complement) and its small
//! dense Cholesky kernels.

use nalgebra::{DMatrix, DVector};

/// Block structure of the articulation part of `H`: parameters coupled (directly or through
/// other articulation parameters) end up in one block. For the MANO-tree and UmeTrack models
/// with a diagonal prior these are the five digit chains; with a PCA basis it is one block.
pub(super) fn articulation_blocks(h: &DMatrix<f64>) -> Vec<Vec<usize>> {
    let n = h.nrows();
    let m = n - 6;
    let mut parent: Vec<usize> = (0..m).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for i in 0..m {
        for j in i + 1..m {
            if h[(6 + i, 6 + j)] != 0.0 {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a] = b;
                }
            }
        }
    }
    let mut blocks: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
    for i in 0..m {
        let r = find(&mut parent, i);
        blocks.entry(r).or_default().push(6 + i);
    }
    blocks.into_values().collect()
}

/// Solve the damped normal equations `(H + λ diag(H)) δ = −g` exploiting the arrow structure
/// (6 global parameters coupled to independent articulation blocks): Cholesky per block and a
/// 6×6 Schur complement, instead of one dense factorization. Falls back to dense Cholesky when
/// there is a single block.
pub(super) fn solve_damped(h: &DMatrix<f64>, g: &DVector<f64>, lambda: f64, blocks: &[Vec<usize>]) -> Option<DVector<f64>> {
    let n = h.nrows();
    let damp = |i: usize| h[(i, i)] + lambda * h[(i, i)].max(1e-9) + 1e-12;
    if blocks.len() <= 1 || blocks.iter().any(|b| b.len() > 64) {
        let mut a = h.clone();
        for d in 0..n {
            a[(d, d)] = damp(d);
        }
        return a.cholesky().map(|c| c.solve(&(-g)));
    }
    // Small dense kernels on flat row-major buffers: the blocks are 4–9 wide, where nalgebra's
    // dynamic-size allocations would cost more than the arithmetic.
    let mut s = [0.0f64; 36];
    for r in 0..6 {
        for c in 0..6 {
            s[r * 6 + c] = h[(r, c)];
        }
        s[r * 6 + r] = damp(r);
    }
    let mut rhs_g = [0.0f64; 6];
    for i in 0..6 {
        rhs_g[i] = -g[i];
    }
    // Per block with D = L Lᵀ: W = L⁻¹ C_bᵀ (k×6) and z = L⁻¹ g_b give
    // C_b D⁻¹ C_bᵀ = Wᵀ W and C_b D⁻¹ g_b = Wᵀ z (forward substitutions only).
    // One scratch buffer holds every block's L, W and z: no per-block allocation.
    let total: usize = blocks.iter().map(|b| b.len() * (b.len() + 7)).sum();
    let mut scratch = vec![0.0f64; total];
    let mut off = 0;
    for b in blocks {
        let k = b.len();
        let (l, rest) = scratch[off..off + k * (k + 7)].split_at_mut(k * k);
        let (w, z) = rest.split_at_mut(6 * k);
        off += k * (k + 7);
        for i in 0..k {
            for j in 0..=i {
                l[i * k + j] = if i == j { damp(b[i]) } else { h[(b[i], b[j])] };
            }
        }
        if !chol_in_place(l, k) {
            return None;
        }
        for i in 0..k {
            for c in 0..6 {
                w[i * 6 + c] = h[(b[i], c)];
            }
            z[i] = g[b[i]];
        }
        for i in 0..k {
            let d = l[i * k + i];
            for p in 0..i {
                let lip = l[i * k + p];
                for c in 0..6 {
                    w[i * 6 + c] -= lip * w[p * 6 + c];
                }
                z[i] -= lip * z[p];
            }
            for c in 0..6 {
                w[i * 6 + c] /= d;
            }
            z[i] /= d;
        }
        for i in 0..k {
            let wi = &w[i * 6..i * 6 + 6];
            for r in 0..6 {
                for c in 0..6 {
                    s[r * 6 + c] -= wi[r] * wi[c];
                }
                rhs_g[r] += wi[r] * z[i];
            }
        }
    }
    if !chol_in_place(&mut s, 6) {
        return None;
    }
    chol_solve(&s, 6, &mut rhs_g);
    let mut out = DVector::zeros(n);
    for i in 0..6 {
        out[i] = rhs_g[i];
    }
    let mut off = 0;
    let mut v = [0.0f64; 64];
    for b in blocks {
        // δ_b = −L⁻ᵀ (z + W δ_g)
        let k = b.len();
        let (l, rest) = scratch[off..off + k * (k + 7)].split_at(k * k);
        let (w, z) = rest.split_at(6 * k);
        off += k * (k + 7);
        let v = &mut v[..k];
        for i in 0..k {
            v[i] = z[i] + (0..6).map(|c| w[i * 6 + c] * rhs_g[c]).sum::<f64>();
        }
        for i in (0..k).rev() {
            let mut x = v[i];
            for p in i + 1..k {
                x -= l[p * k + i] * v[p];
            }
            v[i] = x / l[i * k + i];
        }
        for (i, &col) in b.iter().enumerate() {
            out[col] = -v[i];
        }
    }
    Some(out)
}

/// In-place Cholesky of a symmetric positive definite k×k row-major matrix (lower triangle
/// holds L afterwards). False if not positive definite.
fn chol_in_place(a: &mut [f64], k: usize) -> bool {
    for j in 0..k {
        let mut d = a[j * k + j];
        for p in 0..j {
            d -= a[j * k + p] * a[j * k + p];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * k + j] = d;
        for i in j + 1..k {
            let mut v = a[i * k + j];
            for p in 0..j {
                v -= a[i * k + p] * a[j * k + p];
            }
            a[i * k + j] = v / d;
        }
    }
    true
}

/// Solve `L Lᵀ x = b` in place with the factor of [`chol_in_place`].
fn chol_solve(l: &[f64], k: usize, b: &mut [f64]) {
    for i in 0..k {
        let mut v = b[i];
        for p in 0..i {
            v -= l[i * k + p] * b[p];
        }
        b[i] = v / l[i * k + i];
    }
    for i in (0..k).rev() {
        let mut v = b[i];
        for p in i + 1..k {
            v -= l[p * k + i] * b[p];
        }
        b[i] = v / l[i * k + i];
    }
}
