//! The denoiser probe: the model alone, one forward pass, on noised real windows. Owns: noising
//! held-out windows to fixed timesteps, reading x̂₀ back from R (condition kept) and U (null
//! condition), and scoring it ([`denoiser_probe`]): motion energy ÷ the real window's and the
//! MSE in the normaliser's units, per timestep.
//!
//! What it separates: a sampler that smooths can be the sampler's fault or the denoiser's. At
//! small t, x_t is nearly x₀ and a good denoiser returns it (energy ratio ≈ 1, MSE ≈ 0); a
//! denoiser that already loses motion there (ratio < 1) smooths whatever sampler runs it.
//!
//! ```text
//! x_t = √ᾱ_t · x₀ + √(1 − ᾱ_t) · ε          (q_sample; ε shared by R and U)
//! x̂₀ᴿ = R(x_t, t, X),  x̂₀ᵁ = U(x_t, t, ∅)     (X: 2–10 random keys of x₀, ±0.25 s, linear,
//!                                           as in training: `random_key_condition`)
//! energy(x) = mean_f ‖x[f+1] − x[f]‖₂        (normalised features)
//! ```
//!
//! Deterministic: window i's condition and noise come from `ChaCha8Rng`s seeded with (seed, i).

use anyhow::{bail, Result};
use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::clips::real_clips;
use super::{sig3, with_ext, BenchOptions, BenchProgress};
use crate::model::diffusion::randn_vec;
use crate::model::Prior;
use crate::motion::features::{FEATURE_DIM, WINDOW};
use crate::train::dataset::random_key_condition;

/// Timesteps the probe noises to (of the 1000-step schedule).
pub const PROBE_TIMESTEPS: [usize; 5] = [5, 50, 200, 500, 900];
/// Timesteps up to this one are held to the targets.
pub const PROBE_TARGET_MAX_T: usize = 50;
/// Energy ratio band and MSE bound at t ≤ [`PROBE_TARGET_MAX_T`].
pub const PROBE_ENERGY_BAND: (f64, f64) = (0.97, 1.03);
pub const PROBE_MSE_MAX: f64 = 0.01;

/// What the probe runs.
#[derive(Clone, Debug, PartialEq)]
pub struct ProbeOptions {
    /// Held-out windows to probe.
    pub windows: usize,
    pub timesteps: Vec<usize>,
    /// Windows per forward pass.
    pub batch: usize,
}

impl Default for ProbeOptions {
    /// 200 windows at [`PROBE_TIMESTEPS`], 50 per forward (40 forwards in all).
    fn default() -> Self {
        ProbeOptions { windows: 200, timesteps: PROBE_TIMESTEPS.to_vec(), batch: 50 }
    }
}

/// x̂₀ at one timestep, over every window.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ProbeRow {
    pub t: usize,
    /// R's x̂₀ motion energy ÷ the real windows' (sums over windows).
    pub r_energy_ratio: f64,
    /// R's mean squared error of x̂₀, normaliser units.
    pub r_mse: f64,
    pub u_energy_ratio: f64,
    pub u_mse: f64,
}

/// `STEM.json` of the probe.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ProbeReport {
    pub windows: usize,
    pub seed: u64,
    pub model: String,
    pub data: String,
    /// The condition X's motion energy ÷ the real windows' (how smooth R's input is).
    pub condition_energy_ratio: f64,
    pub rows: Vec<ProbeRow>,
    #[serde(default)]
    pub warnings: Vec<String>,
    /// `STEM.md`.
    #[serde(skip)]
    pub markdown: String,
}

/// Motion energy of feature rows (`dim` values a frame): mean over frame pairs of the L2 norm
/// of the frame-to-frame change. 0 under 2 frames.
pub fn motion_energy(rows: &[f32], dim: usize) -> f64 {
    let frames = rows.len() / dim.max(1);
    if frames < 2 {
        return 0.0;
    }
    let sum: f64 = (0..frames - 1)
        .map(|f| (0..dim).map(|d| (rows[(f + 1) * dim + d] as f64 - rows[f * dim + d] as f64).powi(2)).sum::<f64>().sqrt())
        .sum();
    sum / (frames - 1) as f64
}

fn window_rng(seed: u64, i: usize, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (0x9B0E_u64 << 40) ^ (stream << 32) ^ i as u64)
}

/// R's training condition for each raw window: [`random_key_condition`] (full-pose keys) from a
/// rng seeded with (seed, i). Raw features, like the windows; its posed channels are all 1.
pub fn probe_conditions(windows: &[Vec<f32>], seed: u64) -> Vec<Vec<f32>> {
    windows.iter().enumerate().map(|(i, w)| random_key_condition(&mut window_rng(seed, i, 0), w, w.len() / FEATURE_DIM, 0.0).x).collect()
}

/// The probe with the prior's own model: R keeps the condition, U gets the null condition.
/// `windows` are raw real windows of [`WINDOW`] frames; `progress` hears forwards done / total.
pub fn denoiser_probe(
    prior: &Prior,
    windows: &[Vec<f32>],
    opts: &ProbeOptions,
    seed: u64,
    progress: &BenchProgress,
) -> Result<ProbeReport> {
    let conds = probe_conditions(windows, seed);
    let mut forward = |x_t: &Tensor, t: &[usize], cond: Option<&Tensor>| -> Result<Tensor> {
        let b = t.len();
        let tt = Tensor::from_vec(t.iter().map(|&t| t as f32).collect::<Vec<f32>>(), b, &Device::Cpu)?;
        let keep = Tensor::from_vec(vec![if cond.is_some() { 1f32 } else { 0.0 }; b], b, &Device::Cpu)?;
        match cond {
            Some(x) => Ok(prior.model.forward(x_t, &tt, Some(&prior.model.condition(x, None)?), &keep)?),
            None => Ok(prior.unconditioned_network().forward(x_t, &tt, None, &keep)?),
        }
    };
    denoiser_probe_with(prior, windows, &conds, opts, seed, progress, &mut forward)
}

/// An x̂₀ predictor: `(x_t [B,F,D], t per item, condition [B,F,D] or None for U) -> x̂₀ [B,F,D]`.
pub type Denoise<'a> = dyn FnMut(&Tensor, &[usize], Option<&Tensor>) -> Result<Tensor> + 'a;

/// The probe with any x̂₀ predictor `denoise(x_t [B,F,D], t per item, condition [B,F,D] or None
/// for U) -> x̂₀ [B,F,D]`, all normalised with the prior's normaliser; `conds` are raw
/// conditions, one per window. The prior gives the schedule and the normaliser.
pub fn denoiser_probe_with(
    prior: &Prior,
    windows: &[Vec<f32>],
    conds: &[Vec<f32>],
    opts: &ProbeOptions,
    seed: u64,
    progress: &BenchProgress,
    denoise: &mut Denoise,
) -> Result<ProbeReport> {
    let n = windows.len();
    if n == 0 || conds.len() != n {
        bail!("the probe needs at least one window and one condition per window ({n} windows, {} conditions)", conds.len());
    }
    let len = WINDOW * FEATURE_DIM;
    if let Some(i) = (0..n).find(|&i| windows[i].len() != len || conds[i].len() != len) {
        bail!("window {i} or its condition is not {WINDOW} frames x {FEATURE_DIM} features");
    }
    let steps = prior.schedule.timesteps();
    if let Some(t) = opts.timesteps.iter().find(|&&t| t >= steps) {
        bail!("timestep {t} is past the model's {steps}-step schedule");
    }
    let norm = |w: &[f32]| {
        let mut w = w.to_vec();
        prior.normalizer.normalize(&mut w);
        w
    };
    let x0: Vec<Vec<f32>> = windows.iter().map(|w| norm(w)).collect();
    let xc: Vec<Vec<f32>> = conds.iter().map(|w| norm(w)).collect();
    let real_energy: f64 = x0.iter().map(|w| motion_energy(w, FEATURE_DIM)).sum();
    let cond_energy: f64 = xc.iter().map(|w| motion_energy(w, FEATURE_DIM)).sum();

    let batch = opts.batch.max(1);
    let batches: Vec<std::ops::Range<usize>> = (0..n).step_by(batch).map(|s| s..(s + batch).min(n)).collect();
    let total = batches.len() * opts.timesteps.len() * 2;
    let mut done = 0;
    progress.report(0, total);
    let stack = |rows: &[Vec<f32>], r: &std::ops::Range<usize>| -> Result<Tensor> {
        Ok(Tensor::from_vec(rows[r.clone()].concat(), (r.len(), WINDOW, FEATURE_DIM), &Device::Cpu)?)
    };
    let mut rows = Vec::with_capacity(opts.timesteps.len());
    for (k, &t) in opts.timesteps.iter().enumerate() {
        // [R, U] sums of x̂₀ energy and squared error.
        let (mut energy, mut sq) = ([0.0f64; 2], [0.0f64; 2]);
        for r in &batches {
            let noise: Vec<f32> = r.clone().flat_map(|i| randn_vec(&mut window_rng(seed, i, 1 + k as u64), len)).collect();
            let noise = Tensor::from_vec(noise, (r.len(), WINDOW, FEATURE_DIM), &Device::Cpu)?;
            let ts = vec![t; r.len()];
            let x_t = prior.schedule.q_sample(&stack(&x0, r)?, &ts, &noise)?;
            let cond = stack(&xc, r)?;
            for (m, c) in [Some(&cond), None].into_iter().enumerate() {
                let hat = denoise(&x_t, &ts, c)?.flatten_all()?.to_vec1::<f32>()?;
                if hat.len() != r.len() * len {
                    bail!("the denoiser returned {} values for a batch of {} windows", hat.len(), r.len());
                }
                for (j, i) in r.clone().enumerate() {
                    let h = &hat[j * len..(j + 1) * len];
                    energy[m] += motion_energy(h, FEATURE_DIM);
                    sq[m] += h.iter().zip(&x0[i]).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum::<f64>();
                }
                done += 1;
                progress.report(done, total);
            }
        }
        let cells = (n * len) as f64;
        rows.push(ProbeRow {
            t,
            r_energy_ratio: energy[0] / real_energy,
            r_mse: sq[0] / cells,
            u_energy_ratio: energy[1] / real_energy,
            u_mse: sq[1] / cells,
        });
    }
    let mut report = ProbeReport {
        windows: n,
        seed,
        model: prior.source.clone(),
        data: String::new(),
        condition_energy_ratio: cond_energy / real_energy,
        rows,
        warnings: Vec::new(),
        markdown: String::new(),
    };
    report.markdown = probe_markdown(&report);
    Ok(report)
}

/// Loads the model and `probe.windows` held-out windows, runs [`denoiser_probe`] and writes
/// `STEM.md` / `STEM.json`.
pub fn run_probe(opts: &BenchOptions, probe: &ProbeOptions) -> Result<ProbeReport> {
    let prior = Prior::load(&opts.model_dir)?;
    let set = real_clips(opts.data.as_deref(), opts.split, &opts.cache, probe.windows, opts.seed)?;
    let mut report = denoiser_probe(&prior, &set.windows(), probe, opts.seed, &opts.progress)?;
    report.data = opts.data_label();
    report.warnings = set.warnings;
    report.markdown = probe_markdown(&report);
    crate::atomic::write(&with_ext(&opts.out_stem, "md"), report.markdown.as_bytes())?;
    crate::atomic::write(&with_ext(&opts.out_stem, "json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    Ok(report)
}

/// The probe's table, with the targets judged at t ≤ [`PROBE_TARGET_MAX_T`].
pub fn probe_markdown(r: &ProbeReport) -> String {
    let (lo, hi) = PROBE_ENERGY_BAND;
    let mut s = String::new();
    s.push_str("# Denoiser probe: x̂₀ from one forward pass on noised held-out windows\n\n");
    let data = if r.data.is_empty() { String::new() } else { format!(" ({})", r.data) };
    s.push_str(&format!("- windows: {} real 3 s windows{data}, seed {}; model: {}\n", r.windows, r.seed, r.model));
    s.push_str("- x_t = q_sample(x₀, t, ε), ε shared by R and U; R sees X (2–10 random keys of the window moved up to ±0.25 s, linear, as in training), U the null condition\n");
    s.push_str("- energy ÷ real: mean frame-to-frame change ‖x̂₀[f+1] − x̂₀[f]‖ of the normalised features ÷ the real windows'; MSE: mean (x̂₀ − x₀)² in the normaliser's units\n");
    s.push_str(&format!("- the condition X itself: energy ÷ real = {}\n\n", sig3(r.condition_energy_ratio)));
    s.push_str(&format!(
        "| t | R energy ÷ real | R MSE | U energy ÷ real | U MSE | target (t ≤ {PROBE_TARGET_MAX_T}) |\n|---|---|---|---|---|---|\n"
    ));
    for x in &r.rows {
        let judged = x.t <= PROBE_TARGET_MAX_T;
        let energy =
            |v: f64| if judged { format!("{}: {}", sig3(v), if (lo..=hi).contains(&v) { "pass" } else { "FAIL" }) } else { sig3(v) };
        let mse = |v: f64| if judged { format!("{}: {}", sig3(v), if v <= PROBE_MSE_MAX { "pass" } else { "FAIL" }) } else { sig3(v) };
        let target = if judged { format!("energy {lo}–{hi}, MSE ≤ {PROBE_MSE_MAX}") } else { "-".into() };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {target} |\n",
            x.t,
            energy(x.r_energy_ratio),
            mse(x.r_mse),
            energy(x.u_energy_ratio),
            mse(x.u_mse)
        ));
    }
    s
}
