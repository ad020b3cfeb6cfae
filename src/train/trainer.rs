//! Training loop for the denoiser: batches from a [`BatchSource`], diffusion noising,
//! masked x0 + velocity (+ jerk) loss, our own AdamW, CSV log, atomic checkpoints and exact resume.
//!
//! Owns: the data interface ([`Split`], [`Batch`], [`BatchSource`]), [`train`] with its
//! [`TrainOptions`] / [`TrainSummary`], the [`AdamW`] optimizer (own implementation because
//! candle_nn's keeps its moments private, so they could not be checkpointed),
//! [`plot_loss`] and the [`measure_speed`] benchmark.
//!
//! Exact resume: every step draws from an rng derived from (seed, step) alone, and the
//! checkpoint holds weights, moments, step and log accumulators, so a run killed and
//! resumed produces the same weights and losses as one that never stopped.

/// Which part of the data a take belongs to and a batch is drawn from: training, validation
/// (held-out losses during training, and every choice of default), test (reported only).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    #[default]
    Train,
    Validation,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Validation, Split::Test];

    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One batch of training windows, flat row-major buffers.
#[derive(Clone, Debug)]
pub struct Batch {
    /// Number of windows in the batch.
    pub batch: usize,
    /// Clean motion, normalised features, shape [batch, frames, dim].
    pub x0: Vec<f32>,
    /// Condition X (linear interpolation of keys), normalised, shape [batch, frames, dim].
    pub cond: Vec<f32>,
    /// The condition's posed channels, shape [batch, frames, posed_dim]; empty when the source
    /// has none ([`BatchSource::posed_dim`] 0).
    pub posed: Vec<f32>,
    /// 1.0 for real frames, 0.0 for padding, shape [batch, frames].
    pub mask: Vec<f32>,
}

/// Anything that can hand out training batches (the mocap dataset, or a synthetic one in tests).
pub trait BatchSource {
    /// Feature size per frame.
    fn feature_dim(&self) -> usize;
    /// Frames per window.
    fn window_len(&self) -> usize;
    /// Per-feature normalisation (mean, std) the batches were normalised with; saved beside the weights.
    fn normalisation(&self) -> (Vec<f32>, Vec<f32>);
    /// Posed channels per frame in each batch's condition ([`ModelConfig::posed_dim`]).
    fn posed_dim(&self) -> usize {
        0
    }
    /// Draws a batch. Must be a pure function of the rng state (for exact resume).
    fn sample(&self, rng: &mut rand_chacha::ChaCha8Rng, batch: usize, split: Split) -> Batch;
}

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use candle_core::{Device, Tensor, Var};
use candle_nn::VarMap;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::atomic::write_with as write_atomic;
use crate::model::diffusion::{randn_tensor, Schedule, ScheduleConfig};
use crate::model::{Denoiser, ModelConfig, ModelMeta, MODEL_FILE};

pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
pub const STATE_FILE: &str = "train_state.json";
pub const LOG_FILE: &str = "log.csv";
const LOG_HEADER: &str = "step,train_loss,test_loss,lr,elapsed_s";

/// Everything that steers a training run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainOptions {
    pub out_dir: PathBuf,
    /// Total target step count (a resumed run continues up to this).
    pub steps: usize,
    /// Continue from the checkpoint in `out_dir` instead of starting fresh.
    pub resume: bool,
    pub batch_size: usize,
    /// Peak learning rate, reached after `warmup_steps`, then cosine decay to
    /// `lr * min_lr_frac` at `steps`.
    pub lr: f64,
    pub warmup_steps: usize,
    pub min_lr_frac: f64,
    /// Decoupled weight decay, applied to matrices only (not biases, norms, embeddings).
    pub weight_decay: f64,
    /// Global gradient-norm clip; 0 disables.
    pub grad_clip: f64,
    /// Probability a sample trains the unconditioned model (cond_keep = 0).
    pub cond_drop: f32,
    /// Weight of the masked velocity (frame difference) MSE next to the x0 MSE.
    pub velocity_weight: f32,
    /// Weight of the masked jerk (third frame difference) MSE. White error in x̂₀ costs 20×
    /// its MSE here and smooth error almost nothing, so this term is what teaches a skip
    /// parameterisation to cancel the noise it would otherwise pass through (jitter).
    #[serde(default)]
    pub jerk_weight: f32,
    /// Timestep from which the jerk term has its full weight; below it the weight falls with the
    /// noise variance 1 − ᾱ_t, to almost 0 at t = 0. Near clean input the denoiser should give back the
    /// detail it sees, which a full jerk term smooths away. 0: full weight at every t.
    #[serde(default)]
    pub jerk_full_at: usize,
    /// Decay of the exponential moving average of the weights kept for sampling (saved in
    /// `out_dir/ema/`); 0 keeps none.
    #[serde(default)]
    pub ema_decay: f64,
    pub seed: u64,
    pub checkpoint_every: usize,
    pub eval_every: usize,
    /// Test batches per evaluation (0 disables evaluation).
    pub eval_batches: usize,
    /// A log row every this many steps (train_loss is the mean since the previous row).
    pub log_every: usize,
    /// Stop with a checkpoint once this step is reached, as if killed there (time-boxed
    /// sessions, resume tests). The lr schedule still follows `steps`.
    pub stop_after: Option<usize>,
    /// Threads a step's batch is split over (data parallel: each runs forward and backward on
    /// its share, the gradients are summed); 0 = every core. The same count gives the same
    /// weights; another count differs only by float rounding.
    #[serde(default)]
    pub threads: usize,
    pub model: ModelConfig,
    pub schedule: ScheduleConfig,
}

impl TrainOptions {
    /// Defaults: batch 64, lr 1e-3 with 200 warmup steps and cosine decay to 10%,
    /// weight decay 0.01, clip 1.0, cond_drop 0.15, velocity weight 1.0.
    pub fn new(out_dir: impl Into<PathBuf>, model: ModelConfig, steps: usize) -> Self {
        TrainOptions {
            out_dir: out_dir.into(),
            steps,
            resume: false,
            batch_size: 64,
            lr: 1e-3,
            warmup_steps: 200,
            min_lr_frac: 0.1,
            weight_decay: 0.01,
            grad_clip: 1.0,
            cond_drop: 0.15,
            velocity_weight: 1.0,
            jerk_weight: 0.0,
            jerk_full_at: 0,
            ema_decay: 0.999,
            seed: 0,
            checkpoint_every: 500,
            eval_every: 250,
            eval_batches: 4,
            log_every: 10,
            stop_after: None,
            threads: 0,
            model,
            schedule: ScheduleConfig::default(),
        }
    }

    /// Learning rate used for step `step` (1-based).
    pub fn lr_at(&self, step: usize) -> f64 {
        if self.warmup_steps > 0 && step <= self.warmup_steps {
            return self.lr * step as f64 / self.warmup_steps as f64;
        }
        let span = self.steps.saturating_sub(self.warmup_steps).max(1) as f64;
        let progress = ((step - self.warmup_steps.min(step)) as f64 / span).min(1.0);
        let cos = 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
        self.lr * (self.min_lr_frac + (1.0 - self.min_lr_frac) * cos)
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Steps completed in total (including earlier sessions).
    pub steps: usize,
    pub final_train_loss: f64,
    /// NaN when evaluation is disabled.
    pub final_test_loss: f64,
    /// Wall time of all sessions together.
    pub wall_s: f64,
    pub params: usize,
}

/// Folder (inside a run's directory) holding the EMA weights as a loadable model.
pub const EMA_DIR: &str = "ema";

/// Exponential moving average of the weights, warmed up as min(decay, (1+n)/(10+n)) so early
/// averages are not dominated by the random init.
struct Ema {
    decay: f64,
    /// (name, live parameter, average), sorted by name.
    params: Vec<(String, Tensor, Tensor)>,
}

impl Ema {
    fn new(model: &Denoiser, decay: f64) -> candle_core::Result<Self> {
        let mut params: Vec<(String, Tensor, Tensor)> =
            model.named_params().iter().map(|(n, t)| Ok((n.clone(), t.clone(), t.detach().copy()?))).collect::<candle_core::Result<_>>()?;
        params.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(Ema { decay, params })
    }

    fn update(&mut self, step: usize) -> candle_core::Result<()> {
        let d = self.decay.min((1.0 + step as f64) / (10.0 + step as f64));
        for (_, live, avg) in &mut self.params {
            *avg = ((&*avg * d)? + (live.detach() * (1.0 - d))?)?;
        }
        Ok(())
    }

    fn named(&self) -> Vec<(String, Tensor)> {
        self.params.iter().map(|(n, _, a)| (n.clone(), a.clone())).collect()
    }

    /// Reads averages saved by an earlier session (absent: start from the live weights).
    fn load(&mut self, dir: &Path) -> anyhow::Result<()> {
        let path = dir.join(MODEL_FILE);
        if !path.exists() {
            return Ok(());
        }
        let mut map = candle_core::safetensors::load(&path, &Device::Cpu).with_context(|| format!("reading {}", path.display()))?;
        for (name, live, avg) in &mut self.params {
            let t = map.remove(name.as_str()).with_context(|| format!("{}: no {name}", path.display()))?;
            if t.dims() != live.dims() {
                bail!("{}: {name} has shape {:?}, the model {:?}", path.display(), t.dims(), live.dims());
            }
            *avg = t;
        }
        Ok(())
    }
}

/// `train_state.json`: the commit record of a checkpoint. It is written last, and the
/// fingerprints let resume refuse a checkpoint torn by a kill between file renames.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct TrainState {
    step: usize,
    seed: u64,
    elapsed_s: f64,
    /// Loss accumulated since the last log row (so log rows match an unbroken run).
    loss_sum: f64,
    loss_count: usize,
    last_train_loss: f64,
    last_test_loss: Option<f64>,
    model: ModelConfig,
    model_fingerprint: String,
    optimizer_fingerprint: String,
}

/// AdamW with decoupled weight decay and explicit, saveable moments.
pub struct AdamW {
    /// Sorted by name so saving, loading and the update order are deterministic.
    params: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    /// Updates applied so far (bias correction uses it).
    pub step: usize,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl AdamW {
    pub fn new(varmap: &VarMap) -> candle_core::Result<Self> {
        let mut params: Vec<(String, Var)> = varmap.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let m = params.iter().map(|(_, p)| p.zeros_like()).collect::<candle_core::Result<_>>()?;
        let v = params.iter().map(|(_, p)| p.zeros_like()).collect::<candle_core::Result<_>>()?;
        Ok(AdamW { params, m, v, step: 0, beta1: 0.9, beta2: 0.999, eps: 1e-8 })
    }

    /// Weight decay only on matrices: decaying norms, biases or embeddings hurts.
    fn decays(name: &str) -> bool {
        name.ends_with(".weight")
    }

    /// Every parameter's gradient, in the optimizer's order. A parameter without one is an
    /// error: it would silently never train.
    pub fn gradients(&self, grads: &candle_core::backprop::GradStore) -> anyhow::Result<Vec<Tensor>> {
        self.params.iter().map(|(name, p)| grads.get(p.as_tensor()).cloned().with_context(|| format!("no gradient for {name}"))).collect()
    }

    /// Applies one update with the gradients in the order of [`AdamW::gradients`]; returns the
    /// global gradient norm before clipping.
    pub fn step(&mut self, gs: &[Tensor], lr: f64, weight_decay: f64, grad_clip: f64) -> anyhow::Result<f64> {
        if gs.len() != self.params.len() {
            bail!("{} gradients for {} parameters", gs.len(), self.params.len());
        }
        let mut sq = 0f64;
        for g in gs {
            sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
        let norm = sq.sqrt();
        let scale = if grad_clip > 0.0 && norm > grad_clip { grad_clip / norm } else { 1.0 };
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step as i32);
        let bc2 = 1.0 - self.beta2.powi(self.step as i32);
        for (i, (name, p)) in self.params.iter().enumerate() {
            let g = if scale != 1.0 { (&gs[i] * scale)? } else { gs[i].clone() };
            let m = ((&self.m[i] * self.beta1)? + (&g * (1.0 - self.beta1))?)?;
            let v = ((&self.v[i] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let update = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + self.eps)?)?;
            let mut theta = p.as_tensor().detach();
            if Self::decays(name) && weight_decay > 0.0 {
                theta = (theta * (1.0 - lr * weight_decay))?;
            }
            p.set(&(theta - (update * lr)?)?)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(norm)
    }

    /// Moments as `m.<name>` / `v.<name>` plus the step count as a u32 scalar `step`.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, _)) in self.params.iter().enumerate() {
            map.insert(format!("m.{name}"), self.m[i].clone());
            map.insert(format!("v.{name}"), self.v[i].clone());
        }
        map.insert("step".into(), Tensor::new(&[self.step as u32], &Device::Cpu)?);
        write_atomic(path, |tmp| Ok(candle_core::safetensors::save(&map, tmp)?))
    }

    pub fn load(&mut self, path: &Path) -> anyhow::Result<()> {
        let mut map = candle_core::safetensors::load(path, &Device::Cpu).with_context(|| format!("reading {}", path.display()))?;
        for (i, (name, p)) in self.params.iter().enumerate() {
            let m = map.remove(&format!("m.{name}")).with_context(|| format!("no m.{name}"))?;
            let v = map.remove(&format!("v.{name}")).with_context(|| format!("no v.{name}"))?;
            if m.dims() != p.dims() || v.dims() != p.dims() {
                bail!("optimizer moment shape mismatch for {name}");
            }
            self.m[i] = m;
            self.v[i] = v;
        }
        let step = map.remove("step").context("optimizer file has no step")?;
        self.step = step.to_vec1::<u32>()?[0] as usize;
        Ok(())
    }
}

/// Model inputs for one batch, drawn the same way in training, evaluation and benchmarks.
struct Prepared {
    x_t: Tensor,
    t: Tensor,
    cond: Tensor,
    keep: Tensor,
    x0: Tensor,
    mask: Tensor,
    /// False when every frame is real: the attention mask can then be skipped.
    has_padding: bool,
    scale: LossScale,
    /// Each window's noise variance 1 − ᾱ_t.
    noise_var: Vec<f64>,
}

/// The loss terms' weights: [`TrainOptions`]'s, with the jerk term's ramp resolved on the schedule.
#[derive(Clone, Copy, Debug)]
struct LossWeights {
    velocity: f32,
    jerk: f32,
    /// Noise variance from which the jerk term has its full weight (0: at every t).
    jerk_full_noise_var: f64,
}

impl LossWeights {
    fn of(opts: &TrainOptions, sched: &Schedule) -> Self {
        let full_at = opts.jerk_full_at.min(sched.timesteps() - 1);
        let jerk_full_noise_var = if opts.jerk_full_at == 0 { 0.0 } else { 1.0 - sched.alphas_cumprod[full_at] };
        LossWeights { velocity: opts.velocity_weight, jerk: opts.jerk_weight, jerk_full_noise_var }
    }

    /// Per-window factors on the jerk term, `None` when every window has the full weight.
    fn jerk_ramp(&self, noise_var: &[f64]) -> Option<Vec<f32>> {
        (self.jerk_full_noise_var > 0.0).then(|| noise_var.iter().map(|v| (v / self.jerk_full_noise_var).min(1.0) as f32).collect())
    }
}

/// Denominators of the loss terms: element counts of the real frames and of the runs of
/// real frames each difference spans. Taken from the whole batch, so that the losses of a
/// batch's shards add up to the batch's loss (and their gradients to its gradient).
#[derive(Clone, Copy, Debug)]
struct LossScale {
    frames: f64,
    /// For the first and third differences.
    velocity: f64,
    jerk: f64,
}

impl LossScale {
    fn of(mask: &[f32], frames: usize, dim: usize) -> Self {
        let runs = |order: usize| -> f64 {
            let windows = mask.chunks_exact(frames);
            let count: usize = windows.map(|w| w.windows(order + 1).filter(|run| run.iter().all(|&m| m != 0.0)).count()).sum();
            (count * dim) as f64
        };
        let real = mask.iter().map(|&m| m as f64).sum::<f64>() * dim as f64;
        LossScale { frames: real.max(1.0), velocity: runs(1).max(1.0), jerk: runs(3).max(1.0) }
    }
}

fn prepare(batch: &Batch, frames: usize, dim: usize, sched: &Schedule, cond_drop: f32, rng: &mut ChaCha8Rng) -> anyhow::Result<Prepared> {
    let b = batch.batch;
    let posed_dim = batch.posed.len() / (b * frames).max(1);
    if batch.x0.len() != b * frames * dim
        || batch.cond.len() != b * frames * dim
        || batch.posed.len() != b * frames * posed_dim
        || batch.mask.len() != b * frames
    {
        bail!("batch buffers do not match [{b},{frames},{dim}]");
    }
    let dev = Device::Cpu;
    let x0 = Tensor::from_slice(&batch.x0, (b, frames, dim), &dev)?;
    let mut cond = Tensor::from_slice(&batch.cond, (b, frames, dim), &dev)?;
    if posed_dim > 0 {
        cond = Tensor::cat(&[&cond, &Tensor::from_slice(&batch.posed, (b, frames, posed_dim), &dev)?], 2)?;
    }
    let mask = Tensor::from_slice(&batch.mask, (b, frames), &dev)?;
    let ts: Vec<usize> = (0..b).map(|_| rng.gen_range(0..sched.timesteps())).collect();
    let keep: Vec<f32> = (0..b).map(|_| if rng.gen::<f32>() < cond_drop { 0.0 } else { 1.0 }).collect();
    let noise = randn_tensor(rng, &[b, frames, dim])?;
    let x_t = sched.q_sample(&x0, &ts, &noise)?;
    let t = Tensor::from_vec(ts.iter().map(|&v| v as u32).collect::<Vec<_>>(), b, &dev)?;
    let keep = Tensor::from_vec(keep, b, &dev)?;
    Ok(Prepared {
        x_t,
        t,
        cond,
        keep,
        x0,
        mask,
        has_padding: batch.mask.iter().any(|&m| m == 0.0),
        scale: LossScale::of(&batch.mask, frames, dim),
        noise_var: ts.iter().map(|&t| 1.0 - sched.alphas_cumprod[t]).collect(),
    })
}

impl Prepared {
    /// Windows `start..start + len` of the batch, keeping the whole batch's loss scale.
    fn shard(&self, start: usize, len: usize) -> candle_core::Result<Prepared> {
        let mask = self.mask.narrow(0, start, len)?;
        Ok(Prepared {
            x_t: self.x_t.narrow(0, start, len)?,
            t: self.t.narrow(0, start, len)?,
            cond: self.cond.narrow(0, start, len)?,
            keep: self.keep.narrow(0, start, len)?,
            x0: self.x0.narrow(0, start, len)?,
            has_padding: self.has_padding && mask.flatten_all()?.to_vec1::<f32>()?.contains(&0.0),
            mask,
            scale: self.scale,
            noise_var: self.noise_var[start..start + len].to_vec(),
        })
    }
}

/// Loss and every parameter's gradient (in `opt`'s order) for one batch, its windows split
/// over `threads` threads that each run forward and backward on their share.
fn loss_and_gradients(
    model: &Denoiser,
    opt: &AdamW,
    p: &Prepared,
    weights: LossWeights,
    threads: usize,
) -> anyhow::Result<(f64, Vec<Tensor>)> {
    let b = p.x0.dim(0)?;
    let threads = threads.clamp(1, b.max(1));
    let shard = |i: usize| -> anyhow::Result<(f64, Vec<Tensor>)> {
        let (start, end) = (i * b / threads, (i + 1) * b / threads);
        let part = if threads == 1 { None } else { Some(p.shard(start, end - start)?) };
        let loss = loss_of(model, part.as_ref().unwrap_or(p), weights)?;
        let value = loss.to_scalar::<f32>()? as f64;
        Ok((value, opt.gradients(&loss.backward()?)?))
    };
    let parts: Vec<anyhow::Result<(f64, Vec<Tensor>)>> = if threads == 1 {
        vec![shard(0)]
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = (1..threads).map(|i| scope.spawn(move || shard(i))).collect();
            let mut parts = vec![shard(0)];
            parts.extend(handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a training thread panicked")))));
            parts
        })
    };
    let mut parts = parts.into_iter();
    let (mut loss, mut grads) = parts.next().expect("at least one shard")?;
    for part in parts {
        let (l, g) = part?;
        loss += l;
        for (sum, g) in grads.iter_mut().zip(&g) {
            *sum = (&*sum + g)?;
        }
    }
    Ok((loss, grads))
}

/// The thread count a run uses: `threads`, or every core for 0.
pub fn training_threads(threads: usize) -> usize {
    if threads > 0 {
        threads
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// Masked MSE on x0, plus the velocity weight times the masked MSE of first frame differences
/// and the jerk weight (ramped per window by its noise level) times that of third differences.
fn loss_of(model: &Denoiser, p: &Prepared, weights: LossWeights) -> candle_core::Result<Tensor> {
    let mask = if p.has_padding { Some(&p.mask) } else { None };
    let x0_hat = model.forward_masked(&p.x_t, &p.t, Some(&p.cond), &p.keep, mask)?;
    let error = (&x0_hat - &p.x0)?;
    let mut loss = (error.sqr()?.broadcast_mul(&p.mask.unsqueeze(2)?)?.sum_all()? / p.scale.frames)?;
    let jerk_ramp = weights.jerk_ramp(&p.noise_var).map(|r| Tensor::from_vec(r, p.noise_var.len(), p.mask.device())).transpose()?;
    for (order, weight, count, window_weights) in
        [(1, weights.velocity, p.scale.velocity, None), (3, weights.jerk, p.scale.jerk, jerk_ramp.as_ref())]
    {
        if weight != 0.0 {
            loss = (loss + (difference_sq_sum(&error, &p.mask, order, window_weights)? * (weight as f64 / count))?)?;
        }
    }
    Ok(loss)
}

/// Sum of squares of the `order`-th frame difference of `error` [b, f, d], over runs of
/// `order + 1` frames that are all real (mask [b, f]), each window's times its weight in
/// `window_weights` [b] if given; zero when the window is too short.
fn difference_sq_sum(error: &Tensor, mask: &Tensor, order: usize, window_weights: Option<&Tensor>) -> candle_core::Result<Tensor> {
    let f = error.dim(1)?;
    if f <= order {
        return Tensor::zeros((), error.dtype(), error.device());
    }
    let (mut diff, mut valid) = (error.clone(), mask.clone());
    for k in 0..order {
        let n = f - k - 1;
        diff = (diff.narrow(1, 1, n)? - diff.narrow(1, 0, n)?)?;
        valid = (valid.narrow(1, 1, n)? * valid.narrow(1, 0, n)?)?;
    }
    if let Some(w) = window_weights {
        valid = valid.broadcast_mul(&w.unsqueeze(1)?)?;
    }
    diff.sqr()?.broadcast_mul(&valid.unsqueeze(2)?)?.sum_all()
}

/// Keeps freed buffers in the heap instead of returning them to the OS.
///
/// candle allocates a fresh Vec for every op result; training tensors (a few MB) exceed
/// glibc's mmap threshold, so each one is mmapped, page-faulted in and unmapped again.
/// Raising the thresholds (the same as GLIBC_TUNABLES=glibc.malloc.mmap_threshold=1G:
/// glibc.malloc.trim_threshold=4G) took a batch-64 step from 1.34 s to 0.81 s here.
/// Process-wide and idempotent; costs only memory that stays reserved.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn mallopt(param: std::os::raw::c_int, value: std::os::raw::c_int) -> std::os::raw::c_int;
        }
        const M_TRIM_THRESHOLD: std::os::raw::c_int = -1;
        const M_MMAP_THRESHOLD: std::os::raw::c_int = -3;
        // SAFETY: mallopt only changes allocator tunables; any value is accepted or refused.
        unsafe {
            // glibc caps the mmap threshold at HEAP_MAX/2 (32 MiB on 64-bit).
            mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024);
            mallopt(M_TRIM_THRESHOLD, i32::MAX);
        }
    }
}

/// splitmix64 finaliser: decorrelates nearby (seed, step) pairs.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The rng of training step `step`: a pure function of (seed, step), which is what makes
/// resume exact without saving rng state.
pub fn step_rng(seed: u64, step: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix64(seed ^ mix64(step as u64)))
}

/// Fixed rng for evaluation so held-out (validation) losses are comparable across steps and sessions.
fn eval_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix64(seed ^ 0x7E57_7E57_7E57_7E57))
}

fn evaluate(model: &Denoiser, source: &dyn BatchSource, opts: &TrainOptions, sched: &Schedule) -> anyhow::Result<f64> {
    let mut rng = eval_rng(opts.seed);
    let (mut total, weights) = (0.0, LossWeights::of(opts, sched));
    for _ in 0..opts.eval_batches {
        let batch = source.sample(&mut rng, opts.batch_size, Split::Validation);
        let p = prepare(&batch, source.window_len(), source.feature_dim(), sched, opts.cond_drop, &mut rng)?;
        total += loss_of(model, &p, weights)?.to_scalar::<f32>()? as f64;
    }
    Ok(total / opts.eval_batches as f64)
}

/// FNV-1a over the file bytes; cheap and enough to detect a torn checkpoint.
fn fingerprint(path: &Path) -> anyhow::Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in &bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    Ok(format!("{:016x}-{}", h, bytes.len()))
}

fn read_state(dir: &Path) -> anyhow::Result<Option<TrainState>> {
    let path = dir.join(STATE_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)?;
    Ok(Some(serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?))
}

/// Keeps the header and the rows up to `max_step`, dropping rows a killed run wrote past
/// its last checkpoint; creates the file with a header when absent.
fn truncate_log(path: &Path, max_step: usize) -> anyhow::Result<()> {
    let mut out = String::from(LOG_HEADER);
    out.push('\n');
    if let Ok(text) = std::fs::read_to_string(path) {
        for line in text.lines().skip(1) {
            let step = line.split(',').next().and_then(|s| s.parse::<usize>().ok());
            if matches!(step, Some(s) if s <= max_step) {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    write_atomic(path, |tmp| Ok(std::fs::write(tmp, &out)?))
}

/// Trains (or resumes training of) the denoiser on `source` and checkpoints to `out_dir`.
pub fn train(source: &dyn BatchSource, opts: &TrainOptions) -> anyhow::Result<TrainSummary> {
    train_with_progress(source, opts, &mut crate::model::progress::Silent)
}

/// As [`train`], reporting steps, losses and warnings to `progress`; `false` from it stops the
/// run after a checkpoint (as a kill would, but clean).
pub fn train_with_progress(
    source: &dyn BatchSource,
    opts: &TrainOptions,
    progress: &mut dyn crate::model::Progress,
) -> anyhow::Result<TrainSummary> {
    tune_allocator();
    let dir = &opts.out_dir;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    if opts.batch_size == 0 || opts.checkpoint_every == 0 || opts.log_every == 0 || opts.eval_every == 0 {
        bail!("batch_size, checkpoint_every, log_every and eval_every must be positive");
    }
    if source.feature_dim() != opts.model.feature_dim || source.window_len() > opts.model.window_len {
        bail!(
            "data is [{} frames, {} features] but the model is [{}, {}]",
            source.window_len(),
            source.feature_dim(),
            opts.model.window_len,
            opts.model.feature_dim
        );
    }
    let sched = Schedule::from_config(&opts.schedule);
    let previous = read_state(dir)?;
    if previous.is_some() && !opts.resume {
        bail!(
            "{} already holds a checkpoint (step {}); resume it or use another directory",
            dir.display(),
            previous.as_ref().unwrap().step
        );
    }
    let model_cfg = match &previous {
        Some(s) if s.model != opts.model => {
            progress.warn("resume: using the checkpoint's model config, not the one given");
            s.model.clone()
        }
        Some(s) => s.model.clone(),
        None => opts.model.clone(),
    };
    if source.posed_dim() != model_cfg.posed_dim {
        bail!(
            "the data gives {} posed channels but the model reads {} (`unblock train --posed-channels` gives them; a run resumes with the flag it started with)",
            source.posed_dim(),
            model_cfg.posed_dim
        );
    }
    let (mut model, mut varmap) = Denoiser::fresh(&model_cfg, opts.seed)?;
    let (mean, std) = source.normalisation();
    model.set_meta(ModelMeta { norm_mean: mean, norm_std: std, schedule: opts.schedule.clone() });
    let mut opt = AdamW::new(&varmap)?;
    let mut ema = if opts.ema_decay > 0.0 { Some(Ema::new(&model, opts.ema_decay)?) } else { None };

    let mut step = 0usize;
    let mut elapsed_before = 0.0;
    let mut loss_sum = 0.0;
    let mut loss_count = 0usize;
    let mut last_train = f64::NAN;
    let mut last_test: Option<f64> = None;
    let log_path = dir.join(LOG_FILE);
    if let Some(state) = &previous {
        if state.seed != opts.seed {
            bail!("checkpoint was trained with seed {}, not {}", state.seed, opts.seed);
        }
        if fingerprint(&dir.join(MODEL_FILE))? != state.model_fingerprint
            || fingerprint(&dir.join(OPTIMIZER_FILE))? != state.optimizer_fingerprint
        {
            bail!("checkpoint in {} is torn (files from different steps)", dir.display());
        }
        varmap.load(dir.join(MODEL_FILE))?;
        opt.load(&dir.join(OPTIMIZER_FILE))?;
        if let Some(ema) = &mut ema {
            *ema = Ema::new(&model, opts.ema_decay)?;
            ema.load(&dir.join(EMA_DIR))?;
        }
        if opt.step != state.step {
            bail!("optimizer is at step {} but train_state says {}", opt.step, state.step);
        }
        step = state.step;
        elapsed_before = state.elapsed_s;
        loss_sum = state.loss_sum;
        loss_count = state.loss_count;
        last_train = state.last_train_loss;
        last_test = state.last_test_loss;
    }
    truncate_log(&log_path, step)?;
    let mut log = std::fs::OpenOptions::new().append(true).open(&log_path)?;

    let end = opts.stop_after.map_or(opts.steps, |s| s.min(opts.steps));
    let threads = training_threads(opts.threads);
    let started = Instant::now();
    let (frames, dim) = (source.window_len(), source.feature_dim());

    let checkpoint = |model: &Denoiser, opt: &AdamW, ema: Option<&Ema>, state: TrainState| -> anyhow::Result<()> {
        model.save(dir)?;
        if let Some(ema) = ema {
            model.save_weights(&dir.join(EMA_DIR), &ema.named())?;
        }
        opt.save(&dir.join(OPTIMIZER_FILE))?;
        let state = TrainState {
            model_fingerprint: fingerprint(&dir.join(MODEL_FILE))?,
            optimizer_fingerprint: fingerprint(&dir.join(OPTIMIZER_FILE))?,
            ..state
        };
        let json = serde_json::to_string_pretty(&state)?;
        write_atomic(&dir.join(STATE_FILE), |tmp| Ok(std::fs::write(tmp, &json)?))
    };

    let weights = LossWeights::of(opts, &sched);
    while step < end {
        let s = step + 1;
        let lr = opts.lr_at(s);
        let mut rng = step_rng(opts.seed, s);
        let batch = source.sample(&mut rng, opts.batch_size, Split::Train);
        let p = prepare(&batch, frames, dim, &sched, opts.cond_drop, &mut rng)?;
        let (loss_v, grads) = loss_and_gradients(&model, &opt, &p, weights, threads)?;
        if !loss_v.is_finite() {
            bail!("loss became {loss_v} at step {s}");
        }
        opt.step(&grads, lr, opts.weight_decay, opts.grad_clip)?;
        if let Some(ema) = &mut ema {
            ema.update(s)?;
        }
        step = s;
        loss_sum += loss_v;
        loss_count += 1;

        let is_last = step == end;
        let do_eval = opts.eval_batches > 0 && (step % opts.eval_every == 0 || is_last);
        let test = if do_eval { Some(evaluate(&model, source, opts, &sched)?) } else { None };
        if test.is_some() {
            last_test = test;
        }
        if step % opts.log_every == 0 || test.is_some() || is_last {
            last_train = loss_sum / loss_count as f64;
            let elapsed = elapsed_before + started.elapsed().as_secs_f64();
            let test_s = test.map_or(String::new(), |v| format!("{v:.6}"));
            writeln!(log, "{step},{last_train:.6},{test_s},{lr:.6e},{elapsed:.3}")?;
            log.flush()?;
            loss_sum = 0.0;
            loss_count = 0;
            progress.message(&match last_test {
                Some(t) => format!("loss {last_train:.4} test {t:.4}"),
                None => format!("loss {last_train:.4}"),
            });
        }
        let go_on = progress.advance(step, opts.steps);
        if step % opts.checkpoint_every == 0 || is_last || !go_on {
            let state = TrainState {
                step,
                seed: opts.seed,
                elapsed_s: elapsed_before + started.elapsed().as_secs_f64(),
                loss_sum,
                loss_count,
                last_train_loss: last_train,
                last_test_loss: last_test,
                model: model_cfg.clone(),
                model_fingerprint: String::new(),
                optimizer_fingerprint: String::new(),
            };
            checkpoint(&model, &opt, ema.as_ref(), state)?;
        }
        if !go_on {
            break;
        }
    }
    // A resumed run that was already complete still reports its last numbers.
    Ok(TrainSummary {
        steps: step,
        final_train_loss: last_train,
        final_test_loss: last_test.unwrap_or(f64::NAN),
        wall_s: elapsed_before + started.elapsed().as_secs_f64(),
        params: model.num_params(),
    })
}

/// One parsed log row; `None` where the CSV cell is blank.
#[derive(Clone, Debug, PartialEq)]
pub struct LogRow {
    pub step: usize,
    pub train_loss: Option<f64>,
    pub test_loss: Option<f64>,
    pub lr: Option<f64>,
    pub elapsed_s: Option<f64>,
}

/// Reads `log.csv` as written by [`train`].
pub fn read_log(csv: &Path) -> anyhow::Result<Vec<LogRow>> {
    let text = std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let cell = |c: Option<&str>| c.and_then(|s| s.trim().parse::<f64>().ok());
    let mut rows = Vec::new();
    for line in text.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let mut it = line.split(',');
        let step = it.next().unwrap_or("").trim().parse::<usize>().with_context(|| format!("bad log row {line:?}"))?;
        rows.push(LogRow {
            step,
            train_loss: cell(it.next()),
            test_loss: cell(it.next()),
            lr: cell(it.next()),
            elapsed_s: cell(it.next()),
        });
    }
    Ok(rows)
}

/// Draws train and test loss against step (log y) into a PNG. If text rendering fails
/// (no usable font), the curves are drawn without labels.
pub fn plot_loss(csv: &Path, png: &Path) -> anyhow::Result<()> {
    let rows = read_log(csv)?;
    let train: Vec<(f64, f64)> = rows.iter().filter_map(|r| r.train_loss.filter(|v| *v > 0.0).map(|v| (r.step as f64, v))).collect();
    let test: Vec<(f64, f64)> = rows.iter().filter_map(|r| r.test_loss.filter(|v| *v > 0.0).map(|v| (r.step as f64, v))).collect();
    if train.is_empty() && test.is_empty() {
        bail!("{} has no loss values to plot", csv.display());
    }
    if draw_loss(png, &train, &test, true).is_err() {
        draw_loss(png, &train, &test, false)?;
    }
    Ok(())
}

fn draw_loss(png: &Path, train: &[(f64, f64)], test: &[(f64, f64)], text: bool) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let all = train.iter().chain(test);
    let (mut x_max, mut y_min, mut y_max) = (1.0f64, f64::INFINITY, 0.0f64);
    for &(x, y) in all {
        x_max = x_max.max(x);
        y_min = y_min.min(y);
        y_max = y_max.max(y);
    }
    let (y_lo, y_hi) = (y_min * 0.9, (y_max * 1.1).max(y_min * 1.2));
    let root = BitMapBackend::new(png, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut builder = ChartBuilder::on(&root);
    builder.margin(15);
    if text {
        builder.caption("training loss", ("sans-serif", 24)).x_label_area_size(40).y_label_area_size(70);
    }
    let mut chart = builder.build_cartesian_2d(0f64..x_max, (y_lo..y_hi).log_scale()).map_err(|e| anyhow::anyhow!("{e}"))?;
    if text {
        chart.configure_mesh().x_desc("step").y_desc("loss").draw().map_err(|e| anyhow::anyhow!("{e}"))?;
    } else {
        chart.configure_mesh().disable_x_mesh().disable_y_mesh().x_labels(0).y_labels(0).draw().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let train_series = chart.draw_series(LineSeries::new(train.iter().copied(), &BLUE)).map_err(|e| anyhow::anyhow!("{e}"))?;
    if text {
        train_series.label("train").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    }
    let test_series = chart.draw_series(LineSeries::new(test.iter().copied(), RED.stroke_width(2))).map_err(|e| anyhow::anyhow!("{e}"))?;
    if text {
        test_series.label("validation").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Timings of one model configuration on this machine.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SpeedReport {
    pub params: usize,
    pub flops_per_forward: u64,
    /// Median wall time of one batch-1 forward over a full window.
    pub forward_ms_median: f64,
    /// Median wall time of one batch-64 training step (forward, loss, backward, AdamW).
    pub train_step_ms_median: f64,
    /// Threads the training step ran on (see [`TrainOptions::threads`]).
    pub train_threads: usize,
    pub gflops_forward: f64,
    /// Counting a training step as 3 forwards' worth of matmul FLOPs.
    pub gflops_train: f64,
}

/// Times `reps` batch-1 forwards and max(reps / 5, 3) batch-64 training steps on random
/// data (after one warm-up each; training as `unblock train` runs it, on `threads` threads,
/// 0 = every core) and reports medians.
pub fn measure_speed(cfg: &ModelConfig, reps: usize, threads: usize) -> anyhow::Result<SpeedReport> {
    let reps = reps.max(1);
    tune_allocator();
    let (model, varmap) = Denoiser::fresh(cfg, 0)?;
    let sched = Schedule::cosine(1000);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (f, d) = (cfg.window_len, cfg.feature_dim);
    let x = randn_tensor(&mut rng, &[1, f, d])?;
    let c = model.condition(&randn_tensor(&mut rng, &[1, f, d])?, None)?;
    let t = Tensor::new(&[500u32], &Device::Cpu)?;
    let keep = Tensor::new(&[1f32], &Device::Cpu)?;
    let median = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v[v.len() / 2]
    };
    let mut fwd = Vec::with_capacity(reps);
    for i in 0..=reps {
        let t0 = Instant::now();
        // candle's CPU backend is eager: the output is fully computed on return.
        let _y = model.forward(&x, &t, Some(&c), &keep)?;
        if i > 0 {
            fwd.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let b = 64;
    let batch = Batch {
        batch: b,
        x0: crate::model::diffusion::randn_vec(&mut rng, b * f * d),
        cond: crate::model::diffusion::randn_vec(&mut rng, b * f * d),
        posed: vec![1.0; b * f * cfg.posed_dim],
        mask: vec![1.0; b * f],
    };
    let mut opt = AdamW::new(&varmap)?;
    let threads = training_threads(threads);
    let train_reps = (reps / 5).max(3);
    let mut steps = Vec::with_capacity(train_reps);
    for i in 0..=train_reps {
        let t0 = Instant::now();
        let p = prepare(&batch, f, d, &sched, 0.15, &mut rng)?;
        let (_, grads) = loss_and_gradients(&model, &opt, &p, LossWeights { velocity: 1.0, jerk: 1.0, jerk_full_noise_var: 0.0 }, threads)?;
        opt.step(&grads, 1e-4, 0.01, 1.0)?;
        if i > 0 {
            steps.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let forward_ms = median(fwd);
    let step_ms = median(steps);
    let flops = model.flops_per_forward(1);
    Ok(SpeedReport {
        params: model.num_params(),
        flops_per_forward: flops,
        forward_ms_median: forward_ms,
        train_step_ms_median: step_ms,
        train_threads: threads,
        gflops_forward: flops as f64 / (forward_ms * 1e-3) / 1e9,
        gflops_train: 3.0 * model.flops_per_forward(b) as f64 / (step_ms * 1e-3) / 1e9,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shards' losses and gradients add up to the whole batch's (the padded window lands in
    /// the last shard, so the batch-wide loss scale matters).
    #[test]
    fn sharded_gradients_equal_the_whole_batch() -> anyhow::Result<()> {
        let (b, f, d) = (5, 12, 6);
        let cfg = ModelConfig::tiny(d, f);
        let (model, varmap) = Denoiser::fresh(&cfg, 3)?;
        let opt = AdamW::new(&varmap)?;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut mask = vec![1.0; b * f];
        mask[b * f - 3..].iter_mut().for_each(|m| *m = 0.0);
        let batch = Batch {
            batch: b,
            x0: crate::model::diffusion::randn_vec(&mut rng, b * f * d),
            cond: crate::model::diffusion::randn_vec(&mut rng, b * f * d),
            posed: Vec::new(),
            mask,
        };
        let sched = Schedule::cosine(1000);
        let mut p = prepare(&batch, f, d, &sched, 0.3, &mut rng)?;
        // Windows on both sides of the jerk ramp's end (t = 200), so that the shards' factors
        // differ and each shard must get its own windows' ones.
        p.noise_var = [10, 100, 500, 50, 900].map(|t| 1.0 - sched.alphas_cumprod[t]).to_vec();
        let opts = TrainOptions { jerk_weight: 1.0, jerk_full_at: 200, ..TrainOptions::new("unused", cfg.clone(), 1) };
        let weights = LossWeights::of(&opts, &sched);
        let (whole, whole_grads) = loss_and_gradients(&model, &opt, &p, weights, 1)?;
        let (split, split_grads) = loss_and_gradients(&model, &opt, &p, weights, 3)?;
        assert!((whole - split).abs() < 1e-5 * whole, "loss {whole} whole, {split} in shards");
        for (g1, g3) in whole_grads.iter().zip(&split_grads) {
            let scale = g1.abs()?.max_all()?.to_scalar::<f32>()?.max(1e-3);
            let diff = (g1 - g3)?.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(diff < 1e-4 * scale, "a gradient differs by {diff} (scale {scale})");
        }
        Ok(())
    }

    /// The jerk ramp: 0 at t = 0, rising with the noise variance, full from `jerk_full_at` on;
    /// off (no per-window factors) when `jerk_full_at` is 0.
    #[test]
    fn jerk_weight_ramps_with_the_noise_variance() {
        let sched = Schedule::cosine(1000);
        let opts = TrainOptions { jerk_weight: 1.0, jerk_full_at: 200, ..TrainOptions::new("unused", ModelConfig::tiny(6, 12), 1) };
        let var = |t: usize| 1.0 - sched.alphas_cumprod[t];
        let ramp = LossWeights::of(&opts, &sched).jerk_ramp(&[var(0), var(50), var(200), var(900)]).unwrap();
        assert!(ramp[0] < 0.01, "t = 0: {}", ramp[0]);
        assert!(ramp[1] > 0.0 && ramp[1] < 0.2, "t = 50: {}", ramp[1]);
        assert_eq!(&ramp[2..], &[1.0, 1.0]);
        let off = TrainOptions { jerk_full_at: 0, ..opts };
        assert!(LossWeights::of(&off, &sched).jerk_ramp(&[var(5)]).is_none());
    }
}
