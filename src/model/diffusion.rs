//! Noise schedule and sampler steps for an x0-predicting diffusion model.
//!
//! Owns: the cosine schedule ([`Schedule`], its serialisable [`ScheduleConfig`]), forward
//! noising ([`Schedule::q_sample`]), one reverse step of DDPM ([`Schedule::ddpm_step`]) and
//! DDIM ([`Schedule::ddim_step`]), strided timestep lists, and sampling loops that take a
//! closure producing x0_hat so callers can add conditioning, guidance or blending.
//!
//! Gaussian noise comes from a seeded `ChaCha8Rng` via Box-Muller ([`randn_vec`]), so a
//! sample is a pure function of the seed. Schedule coefficients are kept in f64.

use candle_core::{Device, Result, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Schedule settings as saved in `config.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScheduleConfig {
    /// Only "cosine" exists today; kept as a string so old files stay readable later.
    pub kind: String,
    pub timesteps: usize,
    /// Offset s of Nichol & Dhariwal's cosine schedule.
    pub cosine_s: f64,
    pub max_beta: f64,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        ScheduleConfig { kind: "cosine".into(), timesteps: 1000, cosine_s: 0.008, max_beta: 0.999 }
    }
}

/// Precomputed per-timestep coefficients; index t in 0..T (t = 0 is the least noisy).
#[derive(Clone, Debug)]
pub struct Schedule {
    pub config: ScheduleConfig,
    pub betas: Vec<f64>,
    pub alphas_cumprod: Vec<f64>,
    /// alphas_cumprod[t-1], with 1.0 at t = 0.
    pub alphas_cumprod_prev: Vec<f64>,
    pub sqrt_alphas_cumprod: Vec<f64>,
    pub sqrt_one_minus_alphas_cumprod: Vec<f64>,
    /// Variance of q(x_{t-1} | x_t, x0).
    pub posterior_variance: Vec<f64>,
    /// Posterior mean = coef1 * x0 + coef2 * x_t.
    pub posterior_mean_coef1: Vec<f64>,
    pub posterior_mean_coef2: Vec<f64>,
}

impl Schedule {
    /// Nichol & Dhariwal cosine schedule, s = 0.008, betas clipped at 0.999.
    pub fn cosine(timesteps: usize) -> Self {
        Self::from_config(&ScheduleConfig { timesteps, ..ScheduleConfig::default() })
    }

    pub fn from_config(cfg: &ScheduleConfig) -> Self {
        assert!(cfg.timesteps > 0, "schedule needs at least one timestep");
        let n = cfg.timesteps;
        let f = |t: f64| {
            let x = (t / n as f64 + cfg.cosine_s) / (1.0 + cfg.cosine_s) * std::f64::consts::FRAC_PI_2;
            x.cos().powi(2)
        };
        let betas: Vec<f64> = (0..n).map(|i| (1.0 - f(i as f64 + 1.0) / f(i as f64)).min(cfg.max_beta)).collect();
        let mut alphas_cumprod = Vec::with_capacity(n);
        let mut acc = 1.0;
        for b in &betas {
            acc *= 1.0 - b;
            alphas_cumprod.push(acc);
        }
        let alphas_cumprod_prev: Vec<f64> = (0..n).map(|i| if i == 0 { 1.0 } else { alphas_cumprod[i - 1] }).collect();
        let posterior_variance = (0..n).map(|i| betas[i] * (1.0 - alphas_cumprod_prev[i]) / (1.0 - alphas_cumprod[i])).collect();
        let posterior_mean_coef1 = (0..n).map(|i| betas[i] * alphas_cumprod_prev[i].sqrt() / (1.0 - alphas_cumprod[i])).collect();
        let posterior_mean_coef2 =
            (0..n).map(|i| (1.0 - alphas_cumprod_prev[i]) * (1.0 - betas[i]).sqrt() / (1.0 - alphas_cumprod[i])).collect();
        Schedule {
            config: cfg.clone(),
            sqrt_alphas_cumprod: alphas_cumprod.iter().map(|a| a.sqrt()).collect(),
            sqrt_one_minus_alphas_cumprod: alphas_cumprod.iter().map(|a| (1.0 - a).sqrt()).collect(),
            betas,
            alphas_cumprod,
            alphas_cumprod_prev,
            posterior_variance,
            posterior_mean_coef1,
            posterior_mean_coef2,
        }
    }

    pub fn timesteps(&self) -> usize {
        self.betas.len()
    }

    /// x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise, with one timestep per batch item
    /// (`t.len()` = first dim of `x0`).
    pub fn q_sample(&self, x0: &Tensor, t: &[usize], noise: &Tensor) -> Result<Tensor> {
        let b = x0.dim(0)?;
        if t.len() != b {
            candle_core::bail!("q_sample: {} timesteps for a batch of {b}", t.len());
        }
        let mut shape = vec![1usize; x0.rank()];
        shape[0] = b;
        let coef = |table: &[f64]| -> Result<Tensor> {
            let v: Vec<f32> = t.iter().map(|&ti| table[ti] as f32).collect();
            Tensor::from_vec(v, shape.as_slice(), x0.device())
        };
        let a = coef(&self.sqrt_alphas_cumprod)?;
        let s = coef(&self.sqrt_one_minus_alphas_cumprod)?;
        x0.broadcast_mul(&a)? + noise.broadcast_mul(&s)?
    }

    /// One ancestral DDPM step t -> t-1 from an x0 prediction: posterior mean plus
    /// sqrt(posterior variance) * noise; at t = 0 the mean alone is returned.
    pub fn ddpm_step(&self, x_t: &Tensor, x0_hat: &Tensor, t: usize, noise: &Tensor) -> Result<Tensor> {
        let mean = ((x0_hat * self.posterior_mean_coef1[t])? + (x_t * self.posterior_mean_coef2[t])?)?;
        if t == 0 {
            return Ok(mean);
        }
        mean + (noise * self.posterior_variance[t].sqrt())?
    }

    /// One DDIM step t -> t_prev (None = all the way to clean data) from an x0 prediction.
    /// `eta` = 0 is deterministic DDIM, 1 matches DDPM's variance; `noise` is only read
    /// when the step has non-zero variance.
    pub fn ddim_step(&self, x_t: &Tensor, x0_hat: &Tensor, t: usize, t_prev: Option<usize>, eta: f64, noise: &Tensor) -> Result<Tensor> {
        let a_t = self.alphas_cumprod[t];
        let a_prev = t_prev.map_or(1.0, |p| self.alphas_cumprod[p]);
        // Implied noise of the x0 prediction.
        let eps = ((x_t - (x0_hat * a_t.sqrt())?)? / (1.0 - a_t).sqrt())?;
        let sigma = eta * ((1.0 - a_prev) / (1.0 - a_t) * (1.0 - a_t / a_prev)).max(0.0).sqrt();
        let dir = (1.0 - a_prev - sigma * sigma).max(0.0).sqrt();
        let out = ((x0_hat * a_prev.sqrt())? + (eps * dir)?)?;
        if sigma > 0.0 {
            out + (noise * sigma)?
        } else {
            Ok(out)
        }
    }
}

/// `steps` timesteps evenly spaced over 0..T, descending, always starting at T-1 and
/// ending at 0 (e.g. 50 or 20 for DDIM).
pub fn strided_timesteps(total: usize, steps: usize) -> Vec<usize> {
    let steps = steps.clamp(1, total);
    if steps == 1 {
        return vec![total - 1];
    }
    let mut ts: Vec<usize> = (0..steps).map(|i| ((i as f64) * (total - 1) as f64 / (steps - 1) as f64).round() as usize).collect();
    ts.dedup();
    ts.reverse();
    ts
}

/// Standard normal samples by Box-Muller (no rand_distr dependency).
pub fn randn_vec(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        // 1 - u keeps the log argument in (0, 1].
        let u1: f64 = 1.0 - rng.gen::<f64>();
        let u2: f64 = rng.gen::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        out.push((r * a.cos()) as f32);
        out.push((r * a.sin()) as f32);
    }
    out.truncate(n);
    out
}

/// Standard normal tensor on the CPU.
pub fn randn_tensor(rng: &mut ChaCha8Rng, shape: &[usize]) -> Result<Tensor> {
    let n = shape.iter().product();
    Tensor::from_vec(randn_vec(rng, n), shape, &Device::Cpu)
}

/// Full ancestral DDPM sampling from `x_start` at timestep `t_start` (T-1 for pure noise,
/// lower to start from a noised guess) down to 0.
/// `denoise(x_t, step_index, t)` returns x0_hat; it may modify the prediction freely.
pub fn ddpm_sample<F>(sched: &Schedule, x_start: Tensor, t_start: usize, rng: &mut ChaCha8Rng, mut denoise: F) -> anyhow::Result<Tensor>
where
    F: FnMut(&Tensor, usize, usize) -> anyhow::Result<Tensor>,
{
    let shape = x_start.dims().to_vec();
    let mut x = x_start;
    for (i, t) in (0..=t_start).rev().enumerate() {
        let x0_hat = denoise(&x, i, t)?;
        // Draw noise even at t = 0 so the rng stream does not depend on where we stop.
        let noise = randn_tensor(rng, &shape)?;
        x = sched.ddpm_step(&x, &x0_hat, t, &noise)?;
    }
    Ok(x)
}

/// DDIM sampling over `timesteps` (descending, e.g. from [`strided_timesteps`]); `x_start`
/// is x at `timesteps[0]`. The last step goes to clean data.
/// `denoise(x_t, step_index, t)` returns x0_hat.
pub fn ddim_sample<F>(
    sched: &Schedule,
    x_start: Tensor,
    timesteps: &[usize],
    eta: f64,
    rng: &mut ChaCha8Rng,
    mut denoise: F,
) -> anyhow::Result<Tensor>
where
    F: FnMut(&Tensor, usize, usize) -> anyhow::Result<Tensor>,
{
    let shape = x_start.dims().to_vec();
    let mut x = x_start;
    for (i, &t) in timesteps.iter().enumerate() {
        let x0_hat = denoise(&x, i, t)?;
        let t_prev = timesteps.get(i + 1).copied();
        let noise = if eta > 0.0 { randn_tensor(rng, &shape)? } else { x.zeros_like()? };
        x = sched.ddim_step(&x, &x0_hat, t, t_prev, eta, &noise)?;
    }
    Ok(x)
}
