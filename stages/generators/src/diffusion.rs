//! Noise paths and samplers, independent of the network framework: the network is a
//! [`Network`] (batched `predict(x, t, condition)`), the samplers are plain loops over `f32`
//! buffers with the seeded generator of `core`, so sampling is deterministic for a seed.
//!
//! - **Flow matching** (FlowHOI): linear path `x_t = (1 − t)·ε + t·x₁`, t ∈ [0, 1] (0 noise, 1
//!   data); the network predicts the clean target `x̂₁` (x-prediction), the velocity is
//!   `(x̂₁ − x_t)/(1 − t)`; Euler steps at `t_k = k/N`.
//! - **DDPM** (cosine schedule, Nichol & Dhariwal 2021, s = 0.008): the network predicts the
//!   clean sample x₀ (default, as the motion-diffusion models do) or ε ([`Prediction`]);
//!   ancestral sampling through all `T` steps with σ_t² = β̃_t. Per-dimension noise scales
//!   (SNS-Grasp's semantic-guided scaling) multiply `x_T` and every injected noise draw.
//!
//! Why x₀ by default: the window is 2 700 values and the networks are MLPs with a 1 024-wide
//! hidden layer, which cannot carry `x_t` through to the output. ε ≈ x_t over most of a cosine
//! schedule, so ε-prediction asks for exactly that identity; trained this way the baseline's
//! ε-loss stalled at 0.86 (of 1.0) and its samples left the object. The x₀ target is the
//! data's conditional mean, which the same network learns as well as the flow model does.

use hoiprior_core::rng::Lcg;

/// The conditioning of a batch (row-major, one row per sample).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Condition {
    pub batch: usize,
    /// `batch × BPS` object encodings.
    pub bps: Vec<f32>,
    /// `batch × 384` text embeddings (flow, DDPM baseline).
    pub text: Vec<f32>,
    /// `batch × FRAME_DIM` initial hand-object states (flow, DDPM baseline).
    pub init: Vec<f32>,
    /// Intent index per sample (SNS-Grasp).
    pub intent: Vec<usize>,
}

/// What a DDPM network predicts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Prediction {
    /// The clean sample x₀.
    #[default]
    Sample,
    /// The noise ε (Ho et al. 2020).
    Epsilon,
}

/// A trained network: `x` is `batch × dim`, `t` one value per row (flow: t ∈ [0, 1]; DDPM: the
/// step index as f32). Returns `batch × dim` (flow: x̂₁; DDPM: x̂₀ or ε̂, see [`Prediction`]).
pub trait Network {
    fn dim(&self) -> usize;
    fn predict(&self, x: &[f32], t: &[f32], cond: &Condition) -> Vec<f32>;
}

/// Standard normal draws.
pub fn gaussian(rng: &mut Lcg, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.gauss(1.0) as f32).collect()
}

/// Flow matching: Euler integration of the x-prediction velocity from `x0` (noise) at t = 0.
pub fn flow_sample(net: &dyn Network, cond: &Condition, x0: Vec<f32>, steps: usize) -> Vec<f32> {
    let b = cond.batch;
    let mut x = x0;
    for k in 0..steps {
        let t = k as f32 / steps as f32;
        let dt = 1.0 / steps as f32;
        let x1 = net.predict(&x, &vec![t; b], cond);
        for (xi, x1i) in x.iter_mut().zip(&x1) {
            *xi += dt * (*x1i - *xi) / (1.0 - t);
        }
    }
    x
}

/// A point on the flow path and its training target: `x_t = (1 − t)·ε + t·x₁`.
pub fn flow_interpolate(x1: &[f32], eps: &[f32], t: f32) -> Vec<f32> {
    x1.iter().zip(eps).map(|(a, e)| (1.0 - t) * e + t * a).collect()
}

/// The DDPM cosine schedule over `T` steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// `ᾱ_t` for t = 1..=T at index t − 1.
    pub alpha_bar: Vec<f64>,
    pub beta: Vec<f64>,
}

impl Schedule {
    pub fn cosine(steps: usize) -> Self {
        let s = 0.008;
        let f = |t: f64| ((t / steps as f64 + s) / (1.0 + s) * std::f64::consts::FRAC_PI_2).cos().powi(2);
        let mut alpha_bar = Vec::with_capacity(steps);
        let mut beta = Vec::with_capacity(steps);
        let mut prev = 1.0;
        for t in 1..=steps {
            let ab = f(t as f64) / f(0.0);
            let b = (1.0 - ab / prev).clamp(0.0, 0.999);
            let ab = prev * (1.0 - b);
            alpha_bar.push(ab);
            beta.push(b);
            prev = ab;
        }
        Schedule { alpha_bar, beta }
    }
    pub fn steps(&self) -> usize {
        self.beta.len()
    }
    /// `x_t = √ᾱ_t·x₀ + √(1 − ᾱ_t)·ε` for step `t` (1-based).
    pub fn noisy(&self, x0: &[f32], eps: &[f32], t: usize) -> Vec<f32> {
        let ab = self.alpha_bar[t - 1];
        let (a, b) = (ab.sqrt() as f32, (1.0 - ab).sqrt() as f32);
        x0.iter().zip(eps).map(|(x, e)| a * x + b * e).collect()
    }
}

/// Range the predicted clean sample is clipped to in the DDPM sampler (data are normalized to
/// zero mean and unit standard deviation per dimension).
pub const X0_CLIP: f32 = 6.0;

/// DDPM ancestral sampling from `x_T = scale ⊙ ε` through every step; `scale` (per dimension,
/// `dim` values for every row or `batch × dim`; `None` = 1) also multiplies every injected
/// noise draw. `prediction` says what `net` returns.
pub fn ddpm_sample(
    net: &dyn Network,
    prediction: Prediction,
    sched: &Schedule,
    cond: &Condition,
    rng: &mut Lcg,
    scale: Option<&[f32]>,
) -> Vec<f32> {
    let (b, d) = (cond.batch, net.dim());
    let scaled = |mut z: Vec<f32>| -> Vec<f32> {
        if let Some(s) = scale {
            // `d` values (every row) or `batch × d` (one scale per row).
            for (i, v) in z.iter_mut().enumerate() {
                *v *= s[i % s.len()];
            }
        }
        z
    };
    let mut x = scaled(gaussian(rng, b * d));
    for t in (1..=sched.steps()).rev() {
        let out = net.predict(&x, &vec![t as f32; b], cond);
        let (ab, beta) = (sched.alpha_bar[t - 1], sched.beta[t - 1]);
        let ab_prev = if t > 1 { sched.alpha_bar[t - 2] } else { 1.0 };
        // Posterior mean from the predicted clean sample, clipped to the data's (normalized)
        // range: the direct ε form multiplies the network's error by 1/√(1 − β_T) ≈ 32 at the
        // first step of a cosine schedule.
        let c0 = (ab_prev.sqrt() * beta / (1.0 - ab)) as f32;
        let ct = ((1.0 - beta).sqrt() * (1.0 - ab_prev) / (1.0 - ab)) as f32;
        let (sa, sb) = (ab.sqrt() as f32, (1.0 - ab).sqrt() as f32);
        for (xi, o) in x.iter_mut().zip(&out) {
            let x0 = match prediction {
                Prediction::Sample => *o,
                Prediction::Epsilon => (*xi - sb * o) / sa,
            }
            .clamp(-X0_CLIP, X0_CLIP);
            *xi = c0 * x0 + ct * *xi;
        }
        if t > 1 {
            let sigma = (beta * (1.0 - ab_prev) / (1.0 - ab)).sqrt() as f32;
            let z = scaled(gaussian(rng, b * d));
            for (xi, zi) in x.iter_mut().zip(&z) {
                *xi += sigma * zi;
            }
        }
    }
    x
}

/// DDIM sampling (Song et al. 2021, η = 0) of a network trained on `sched`: deterministic
/// from `x_T` (drawn from `rng`) through `steps` evenly spaced steps of the schedule
/// (`T, T − T/steps, …`), each moving to the next step's noise level along the predicted
/// clean sample and the noise it implies. Clean predictions are clipped as in [`ddpm_sample`].
pub fn ddim_sample(net: &dyn Network, prediction: Prediction, sched: &Schedule, cond: &Condition, rng: &mut Lcg, steps: usize) -> Vec<f32> {
    let (b, d) = (cond.batch, net.dim());
    let big = sched.steps();
    let steps = steps.clamp(1, big);
    let ts: Vec<usize> = (0..steps).map(|i| big - i * big / steps).collect();
    let mut x = gaussian(rng, b * d);
    for (n, &t) in ts.iter().enumerate() {
        let out = net.predict(&x, &vec![t as f32; b], cond);
        let ab = sched.alpha_bar[t - 1];
        let ab_next = ts.get(n + 1).map_or(1.0, |&u| sched.alpha_bar[u - 1]);
        let (sa, sb) = (ab.sqrt(), (1.0 - ab).sqrt());
        for (xi, o) in x.iter_mut().zip(&out) {
            let x0 = match prediction {
                Prediction::Sample => *o as f64,
                Prediction::Epsilon => (*xi as f64 - sb * *o as f64) / sa,
            }
            .clamp(-X0_CLIP as f64, X0_CLIP as f64);
            let eps = (*xi as f64 - sa * x0) / sb;
            *xi = (ab_next.sqrt() * x0 + (1.0 - ab_next).sqrt() * eps) as f32;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A network that knows the answer: the clean target (flow, DDPM x₀) or the exact noise
    /// (DDPM ε, when `sched` is given).
    struct Oracle {
        target: Vec<f32>,
        sched: Option<Schedule>,
    }
    impl Network for Oracle {
        fn dim(&self) -> usize {
            self.target.len()
        }
        fn predict(&self, x: &[f32], t: &[f32], _: &Condition) -> Vec<f32> {
            match &self.sched {
                None => self.target.repeat(t.len()),
                Some(s) => {
                    let ab = s.alpha_bar[t[0] as usize - 1];
                    x.iter()
                        .zip(self.target.iter().cycle())
                        .map(|(x, x0)| ((*x as f64 - ab.sqrt() * *x0 as f64) / (1.0 - ab).sqrt()) as f32)
                        .collect()
                }
            }
        }
    }

    #[test]
    fn flow_sampler_reaches_the_predicted_target() {
        let net = Oracle { target: vec![0.5, -1.0, 2.0], sched: None };
        let cond = Condition { batch: 2, ..Default::default() };
        let x = flow_sample(&net, &cond, gaussian(&mut Lcg::new(1), 6), 8);
        for (a, b) in x.iter().zip(net.target.iter().cycle()) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn cosine_schedule_is_monotone_and_ends_near_noise() {
        let s = Schedule::cosine(1000);
        assert!(s.alpha_bar.windows(2).all(|w| w[1] < w[0]));
        assert!(s.alpha_bar[0] > 0.999 && s.alpha_bar[999] < 1e-3);
        assert!(s.beta.iter().all(|b| *b > 0.0 && *b <= 0.999));
    }

    #[test]
    fn ddpm_with_the_true_noise_recovers_the_data() {
        let sched = Schedule::cosine(100);
        let net = Oracle { target: vec![0.3, -0.7], sched: Some(sched.clone()) };
        let cond = Condition { batch: 3, ..Default::default() };
        let x = ddpm_sample(&net, Prediction::Epsilon, &sched, &cond, &mut Lcg::new(5), None);
        for (a, b) in x.iter().zip(net.target.iter().cycle()) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
    }

    #[test]
    fn ddpm_with_the_true_sample_recovers_the_data() {
        let sched = Schedule::cosine(100);
        let net = Oracle { target: vec![0.3, -0.7], sched: None };
        let cond = Condition { batch: 3, ..Default::default() };
        let x = ddpm_sample(&net, Prediction::Sample, &sched, &cond, &mut Lcg::new(5), None);
        for (a, b) in x.iter().zip(net.target.iter().cycle()) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn ddim_recovers_the_data_with_either_prediction_in_few_steps() {
        let sched = Schedule::cosine(100);
        for (prediction, oracle_sched) in [(Prediction::Sample, None), (Prediction::Epsilon, Some(sched.clone()))] {
            for steps in [1, 7, 100] {
                let data = vec![0.5, -1.25, 2.0, 0.0];
                let net = Oracle { target: data.clone(), sched: oracle_sched.clone() };
                let c = Condition { batch: 1, ..Default::default() };
                let x = ddim_sample(&net, prediction, &sched, &c, &mut Lcg::new(4), steps);
                for (a, b) in x.iter().zip(&data) {
                    assert!((a - b).abs() < 1e-3, "{prediction:?}, {steps} steps: {x:?}");
                }
            }
        }
    }

    #[test]
    fn sampling_is_deterministic_for_a_seed() {
        let sched = Schedule::cosine(50);
        let net = Oracle { target: vec![0.1; 4], sched: Some(sched.clone()) };
        let cond = Condition { batch: 2, ..Default::default() };
        let a = ddpm_sample(&net, Prediction::Epsilon, &sched, &cond, &mut Lcg::new(9), Some(&[1.0, 0.5, 0.5, 1.0]));
        let b = ddpm_sample(&net, Prediction::Epsilon, &sched, &cond, &mut Lcg::new(9), Some(&[1.0, 0.5, 0.5, 1.0]));
        assert_eq!(a, b);
    }
}
