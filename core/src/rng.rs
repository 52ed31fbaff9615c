//! A tiny seeded generator for fixtures, tests and benchmarks: deterministic on every machine.
//! (A 64-bit LCG — PCG's multiplier — with Box–Muller for Gaussians; statistical quality is
//! irrelevant for generated test data, reproducibility is not.)

/// Seeded pseudo-random numbers.
#[derive(Debug, Clone)]
pub struct Lcg(u64);

impl Lcg {
    pub fn new(seed: u64) -> Self {
        let mut r = Lcg(seed ^ 0x9E37_79B9_7F4A_7C15);
        r.next_u64();
        r
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        self.0
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [−0.5, 0.5).
    pub fn centered(&mut self) -> f64 {
        self.uniform() - 0.5
    }

    /// Gaussian with standard deviation `sigma`.
    pub fn gauss(&mut self, sigma: f64) -> f64 {
        let u1 = self.uniform().max(1e-12);
        let u2 = self.uniform();
        sigma * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}
