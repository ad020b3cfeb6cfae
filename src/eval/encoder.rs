//! The motion feature encoder FID is measured in: a small temporal-convolution autoencoder over
//! one model window (60 frames × 117 features, the dataset's normalisation), trained on clean
//! training windows with the dataset's mirror / yaw augmentation.
//!
//! Input per frame: the normalised features `x`, their first difference `v = x(f) - x(f-1)` and
//! second difference `a`, each difference divided by its per-channel RMS over the training
//! windows (so clean motion gives unit-scale inputs and jitter gives large ones), and 16 foot
//! channels from forward kinematics ([`foot_channels`]: world velocity and height above the
//! window's lowest foot point of both ankles and toes, also RMS-scaled), which is what makes foot
//! sliding visible: the rotations and root alone show it only as a root speed that does not match
//! the leg swing. Encoder: frame linear → residual conv (k=3) → stride-2 conv → residual conv → stride-2
//! conv → residual conv → flatten (15 steps) → linear to the embedding (64 dims by default).
//! Decoder: the mirror image, back to `x` and the foot channels. Loss: MSE on `x` and on the foot
//! channels, plus MSE on the scaled `v` and (half weight) `a` of the reconstruction, so the code must carry the motion's dynamics, not only
//! its poses. Temporal convolutions are unfolded (shifted copies concatenated) and run as matmuls.
//!
//! Files: `encoder.safetensors` (weights) and `encoder.json` ([`EncoderMeta`]: config, a copy of
//! the dataset normalisation, the difference scales, steps and losses), each written atomically;
//! the json is written last.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use candle_core::{DType, Device, Tensor, Var, D};
use candle_nn::{Linear, Module, Optimizer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::model::Progress;
use crate::motion::features::{self, Normalizer, FEATURE_DIM};
use crate::motion::features::{MODEL_FPS, WINDOW};
use crate::motion::retarget::CanonicalMotion;
use crate::motion::skeleton::index_of;
use crate::train::dataset::MocapDataset;

/// Foot channels per frame: for left ankle, left toe, right ankle, right toe: world velocity
/// (x, y, z, m/s) and height above the window's lowest foot point (m).
pub const FOOT_CHANNELS: usize = 16;

/// [`FOOT_CHANNELS`] values per frame of a raw (unnormalised) window at [`MODEL_FPS`]: FK of the
/// features; velocity is the backward difference (0 at the first frame).
pub fn foot_channels(raw: &[f32]) -> Vec<f32> {
    let m = features::from_features(raw, MODEL_FPS, [0.0, 0.0]);
    let feet = [index_of("lFoot").unwrap(), index_of("rFoot").unwrap()];
    let pts: Vec<[[f64; 3]; 4]> = (0..m.len())
        .map(|f| {
            let p = m.world_points(f);
            let g = |i: usize| [p[i][0] / 100.0, p[i][1] / 100.0, p[i][2] / 100.0];
            let e = crate::motion::metrics::end_site_point;
            [g(feet[0]), g(e(feet[0])), g(feet[1]), g(e(feet[1]))]
        })
        .collect();
    let floor = pts.iter().flatten().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let mut out = Vec::with_capacity(pts.len() * FOOT_CHANNELS);
    for f in 0..pts.len() {
        for k in 0..4 {
            let prev = pts[f.saturating_sub(1)][k];
            for a in 0..3 {
                out.push(((pts[f][k][a] - prev[a]) * MODEL_FPS) as f32);
            }
            out.push((pts[f][k][1] - floor) as f32);
        }
    }
    out
}

pub const ENCODER_FILE: &str = "encoder.safetensors";
pub const ENCODER_CONFIG_FILE: &str = "encoder.json";

/// Network shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EncoderConfig {
    pub feature_dim: usize,
    /// Frames per window; must be a multiple of 4 (two stride-2 stages).
    pub window: usize,
    /// Channels of the hidden layers.
    pub width: usize,
    /// Embedding size.
    pub embed_dim: usize,
}

impl EncoderConfig {
    /// The shipped encoder: width 128, 64-dim embedding (~0.7 M parameters for 60 × 117).
    pub fn default_for(feature_dim: usize, window: usize) -> Self {
        EncoderConfig { feature_dim, window, width: 128, embed_dim: 64 }
    }
    /// For tests.
    pub fn tiny(feature_dim: usize, window: usize) -> Self {
        EncoderConfig { feature_dim, window, width: 32, embed_dim: 16 }
    }
    fn validate(&self) -> Result<()> {
        if self.window == 0 || self.window % 4 != 0 || self.width == 0 || self.embed_dim == 0 || self.feature_dim != FEATURE_DIM {
            bail!("invalid encoder config {self:?} (window must be a positive multiple of 4, features {FEATURE_DIM})");
        }
        Ok(())
    }
}

/// Training settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EncoderTrainOptions {
    pub steps: usize,
    pub batch_size: usize,
    /// Peak learning rate after `warmup_steps`, cosine decay to 10% at `steps`.
    pub lr: f64,
    pub warmup_steps: usize,
    pub weight_decay: f64,
    /// Global gradient-norm clip; 0 disables.
    pub grad_clip: f64,
    /// Loss weights of the scaled first and second differences next to the pose MSE.
    pub vel_weight: f64,
    pub acc_weight: f64,
    pub seed: u64,
    /// A progress message every this many steps.
    pub log_every: usize,
    pub config: EncoderConfig,
}

impl EncoderTrainOptions {
    /// Batch 64, lr 1e-3 (100 warmup steps), weight decay 1e-4, clip 1.0, default config.
    pub fn new(steps: usize, seed: u64) -> Self {
        EncoderTrainOptions {
            steps,
            batch_size: 64,
            lr: 1e-3,
            warmup_steps: 100.min(steps / 10),
            weight_decay: 1e-4,
            grad_clip: 1.0,
            vel_weight: 1.0,
            acc_weight: 0.5,
            seed,
            log_every: 100,
            config: EncoderConfig::default_for(FEATURE_DIM, WINDOW),
        }
    }
    fn lr_at(&self, step: usize) -> f64 {
        if self.warmup_steps > 0 && step <= self.warmup_steps {
            return self.lr * step as f64 / self.warmup_steps as f64;
        }
        let span = self.steps.saturating_sub(self.warmup_steps).max(1) as f64;
        let p = ((step - self.warmup_steps.min(step)) as f64 / span).min(1.0);
        self.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * p).cos()))
    }
}

/// Contents of `encoder.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EncoderMeta {
    pub config: EncoderConfig,
    /// The dataset normalisation the input windows must be in (a copy).
    pub norm_mean: Vec<f32>,
    pub norm_std: Vec<f32>,
    /// Per-channel scale of the first and second frame differences of normalised windows.
    pub vel_scale: Vec<f32>,
    pub acc_scale: Vec<f32>,
    /// Per-channel scale of the [`foot_channels`].
    pub foot_scale: Vec<f32>,
    /// (first-difference, second-difference) loss weights used in training.
    pub loss_weights: [f64; 2],
    pub steps: usize,
    pub seed: u64,
    /// Loss of the first step, and the mean over the last 50 steps (or fewer).
    pub initial_loss: f64,
    pub final_loss: f64,
    /// Reconstruction loss on up to 256 held-out windows (no augmentation); None without any.
    pub test_loss: Option<f64>,
    pub wall_s: f64,
    pub train_windows: usize,
}

/// What a training run reports.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EncoderSummary {
    pub steps: usize,
    pub initial_loss: f64,
    pub final_loss: f64,
    pub test_loss: Option<f64>,
    pub wall_s: f64,
    pub params: usize,
}

/// The layers; built from a name -> tensor source so training and loading share the code.
struct Net {
    cfg: EncoderConfig,
    input: Linear,
    enc: [Linear; 3],
    down: [Linear; 2],
    to_z: Linear,
    from_z: Linear,
    dec: [Linear; 3],
    up: [Linear; 2],
    output: Linear,
}

fn build(cfg: &EncoderConfig, get: &mut dyn FnMut(&str, usize, usize) -> Result<Linear>) -> Result<Net> {
    cfg.validate()?;
    let (w, fd, e, t4) = (cfg.width, cfg.feature_dim, cfg.embed_dim, cfg.window / 4);
    Ok(Net {
        cfg: cfg.clone(),
        input: get("input", 3 * fd + FOOT_CHANNELS, w)?,
        enc: [get("enc.0", 3 * w, w)?, get("enc.1", 3 * w, w)?, get("enc.2", 3 * w, w)?],
        down: [get("down.0", 2 * w, w)?, get("down.1", 2 * w, w)?],
        to_z: get("to_z", t4 * w, e)?,
        from_z: get("from_z", e, t4 * w)?,
        dec: [get("dec.0", 3 * w, w)?, get("dec.1", 3 * w, w)?, get("dec.2", 3 * w, w)?],
        up: [get("up.0", w, w)?, get("up.1", w, w)?],
        output: get("output", w, fd + FOOT_CHANNELS)?,
    })
}

/// Kernel-3 temporal convolution (replicate padding) as a matmul over shifted copies, residual.
fn conv_block(layer: &Linear, h: &Tensor) -> candle_core::Result<Tensor> {
    let t = h.dim(1)?;
    let (prev, next) = if t > 1 {
        (
            Tensor::cat(&[&h.narrow(1, 0, 1)?, &h.narrow(1, 0, t - 1)?], 1)?,
            Tensor::cat(&[&h.narrow(1, 1, t - 1)?, &h.narrow(1, t - 1, 1)?], 1)?,
        )
    } else {
        (h.clone(), h.clone())
    };
    let u = Tensor::cat(&[&prev, h, &next], 2)?;
    h + layer.forward(&u)?.silu()?
}

/// Stride-2 kernel-2 convolution: pairs of frames side by side, then a linear layer.
fn downsample(layer: &Linear, h: &Tensor) -> candle_core::Result<Tensor> {
    let (b, t, w) = h.dims3()?;
    layer.forward(&h.reshape((b, t / 2, 2 * w))?)?.silu()
}

/// Each step to two by linear interpolation (frames at i ∓ 1/4), then a linear layer.
fn upsample(layer: &Linear, h: &Tensor) -> candle_core::Result<Tensor> {
    let (b, t, w) = h.dims3()?;
    let (prev, next) = if t > 1 {
        (
            Tensor::cat(&[&h.narrow(1, 0, 1)?, &h.narrow(1, 0, t - 1)?], 1)?,
            Tensor::cat(&[&h.narrow(1, 1, t - 1)?, &h.narrow(1, t - 1, 1)?], 1)?,
        )
    } else {
        (h.clone(), h.clone())
    };
    let even = ((h * 0.75)? + (prev * 0.25)?)?;
    let odd = ((h * 0.75)? + (next * 0.25)?)?;
    let u = Tensor::stack(&[&even, &odd], 2)?.reshape((b, 2 * t, w))?;
    layer.forward(&u)?.silu()
}

/// First difference along time, the first frame's set to 0.
fn diff(x: &Tensor) -> candle_core::Result<Tensor> {
    let (b, t, d) = x.dims3()?;
    let dx = (x.narrow(1, 1, t - 1)? - x.narrow(1, 0, t - 1)?)?;
    Tensor::cat(&[&Tensor::zeros((b, 1, d), x.dtype(), x.device())?, &dx], 1)
}

impl Net {
    /// Scaled differences [B, T, 2D]: v / vel_scale, a / acc_scale.
    fn dynamics(&self, x: &Tensor, vel: &Tensor, acc: &Tensor) -> candle_core::Result<Tensor> {
        let v = diff(x)?;
        let a = diff(&v)?;
        Tensor::cat(&[&v.broadcast_div(vel)?, &a.broadcast_div(acc)?], 2)
    }
    /// Network input [B, T, 3D + 16]: x, scaled differences, scaled foot channels.
    fn inputs(&self, x: &Tensor, foot: &Tensor, vel: &Tensor, acc: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        let dynamics = self.dynamics(x, vel, acc)?;
        Ok((Tensor::cat(&[x, &dynamics, foot], 2)?, dynamics))
    }
    fn encode_inputs(&self, inp: &Tensor) -> candle_core::Result<Tensor> {
        let b = inp.dim(0)?;
        let mut h = self.input.forward(inp)?.silu()?;
        h = conv_block(&self.enc[0], &h)?;
        h = downsample(&self.down[0], &h)?;
        h = conv_block(&self.enc[1], &h)?;
        h = downsample(&self.down[1], &h)?;
        h = conv_block(&self.enc[2], &h)?;
        self.to_z.forward(&h.reshape((b, ()))?)
    }
    fn decode(&self, z: &Tensor) -> candle_core::Result<Tensor> {
        let b = z.dim(0)?;
        let mut h = self.from_z.forward(z)?.silu()?.reshape((b, self.cfg.window / 4, self.cfg.width))?;
        h = conv_block(&self.dec[0], &h)?;
        h = upsample(&self.up[0], &h)?;
        h = conv_block(&self.dec[1], &h)?;
        h = upsample(&self.up[1], &h)?;
        h = conv_block(&self.dec[2], &h)?;
        self.output.forward(&h)
    }
    /// Reconstruction loss of a batch [B, T, D] of normalised windows with their scaled foot channels.
    fn loss(&self, x: &Tensor, foot: &Tensor, vel: &Tensor, acc: &Tensor, w: [f64; 2]) -> candle_core::Result<Tensor> {
        let (inp, dyn_in) = self.inputs(x, foot, vel, acc)?;
        let out = self.decode(&self.encode_inputs(&inp)?)?;
        let d = self.cfg.feature_dim;
        let x_hat = out.narrow(D::Minus1, 0, d)?;
        let foot_hat = out.narrow(D::Minus1, d, FOOT_CHANNELS)?;
        let dyn_hat = self.dynamics(&x_hat, vel, acc)?;
        let pose = ((&x_hat - x)?.sqr()?.mean_all()? + (foot_hat - foot)?.sqr()?.mean_all()?)?;
        let err = (dyn_hat - dyn_in)?.sqr()?;
        let v = err.narrow(D::Minus1, 0, d)?.mean_all()?;
        let a = err.narrow(D::Minus1, d, d)?.mean_all()?;
        pose + (v * w[0])? + (a * w[1])?
    }
}

/// A trained (or training) encoder.
pub struct MotionEncoder {
    net: Net,
    params: Vec<(String, Tensor)>,
    vel: Tensor,
    acc: Tensor,
    foot: Vec<f32>,
    pub meta: EncoderMeta,
}

/// Scaled foot channels of a raw window.
fn scaled_foot(raw: &[f32], scale: &[f32]) -> Vec<f32> {
    let mut f = foot_channels(raw);
    for row in f.chunks_mut(FOOT_CHANNELS) {
        for (v, s) in row.iter_mut().zip(scale) {
            *v /= s;
        }
    }
    f
}

fn scale_tensor(v: &[f32], d: usize) -> Result<Tensor> {
    if v.len() != d {
        bail!("difference scale has {} values, expected {d}", v.len());
    }
    Ok(Tensor::from_slice(v, (1, 1, d), &Device::Cpu)?)
}

impl MotionEncoder {
    fn from_parts(cfg: &EncoderConfig, params: Vec<(String, Tensor)>, meta: EncoderMeta) -> Result<Self> {
        let map: HashMap<&str, &Tensor> = params.iter().map(|(k, v)| (k.as_str(), v)).collect();
        let net = build(cfg, &mut |name, i, o| {
            let w = map.get(format!("{name}.weight").as_str()).with_context(|| format!("missing {name}.weight"))?;
            let b = map.get(format!("{name}.bias").as_str()).with_context(|| format!("missing {name}.bias"))?;
            if w.dims() != [o, i] || b.dims() != [o] {
                bail!("{name}: shape {:?}/{:?}, expected [{o}, {i}]/[{o}]", w.dims(), b.dims());
            }
            Ok(Linear::new((*w).clone(), Some((*b).clone())))
        })?;
        let d = cfg.feature_dim;
        if meta.foot_scale.len() != FOOT_CHANNELS || meta.norm_mean.len() != d || meta.norm_std.len() != d {
            bail!("encoder.json: normalisation or foot scale of the wrong size");
        }
        Ok(MotionEncoder {
            net,
            vel: scale_tensor(&meta.vel_scale, d)?,
            acc: scale_tensor(&meta.acc_scale, d)?,
            foot: meta.foot_scale.clone(),
            params,
            meta,
        })
    }

    pub fn config(&self) -> &EncoderConfig {
        &self.net.cfg
    }
    pub fn embed_dim(&self) -> usize {
        self.net.cfg.embed_dim
    }
    pub fn num_params(&self) -> usize {
        self.params.iter().map(|(_, t)| t.elem_count()).sum()
    }
    /// The normalisation input windows must be in (the training dataset's).
    pub fn normalizer(&self) -> Normalizer {
        Normalizer { mean: self.meta.norm_mean.clone(), std: self.meta.norm_std.clone() }
    }

    /// Writes `dir/encoder.safetensors` then `dir/encoder.json`, each atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let map: HashMap<String, Tensor> = self.params.iter().map(|(k, t)| Ok((k.clone(), t.detach().copy()?))).collect::<Result<_>>()?;
        crate::atomic::write_with(&dir.join(ENCODER_FILE), |tmp| Ok(candle_core::safetensors::save(&map, tmp)?))?;
        let json = serde_json::to_string_pretty(&self.meta)?;
        crate::atomic::write_with(&dir.join(ENCODER_CONFIG_FILE), |tmp| Ok(std::fs::write(tmp, json)?))
    }

    /// Reads an encoder written by [`MotionEncoder::save`] / [`train_encoder`].
    pub fn load(dir: &Path) -> Result<Self> {
        let cpath = dir.join(ENCODER_CONFIG_FILE);
        let text = std::fs::read_to_string(&cpath).with_context(|| format!("reading {}", cpath.display()))?;
        let meta: EncoderMeta = serde_json::from_str(&text).with_context(|| format!("parsing {}", cpath.display()))?;
        let wpath = dir.join(ENCODER_FILE);
        let tensors = candle_core::safetensors::load(&wpath, &Device::Cpu).with_context(|| format!("reading {}", wpath.display()))?;
        let mut params: Vec<(String, Tensor)> = tensors.into_iter().collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let cfg = meta.config.clone();
        MotionEncoder::from_parts(&cfg, params, meta).with_context(|| format!("loading {}", wpath.display()))
    }

    /// Tensors (x [B, T, D], scaled foot channels [B, T, 16]) of normalised windows.
    fn batch(&self, windows: &[Vec<f32>], first: usize) -> Result<(Tensor, Tensor)> {
        let (t, d) = (self.net.cfg.window, self.net.cfg.feature_dim);
        let norm = self.normalizer();
        let mut flat = Vec::with_capacity(windows.len() * t * d);
        let mut foot = Vec::with_capacity(windows.len() * t * FOOT_CHANNELS);
        for (i, w) in windows.iter().enumerate() {
            if w.len() != t * d {
                bail!("window {} has {} values, expected {t} x {d}", first + i, w.len());
            }
            flat.extend_from_slice(w);
            let mut raw = w.clone();
            norm.denormalize(&mut raw);
            foot.extend(scaled_foot(&raw, &self.foot));
        }
        let n = windows.len();
        Ok((Tensor::from_vec(flat, (n, t, d), &Device::Cpu)?, Tensor::from_vec(foot, (n, t, FOOT_CHANNELS), &Device::Cpu)?))
    }

    /// Embeddings of windows, each `window × feature_dim` values already in the dataset's
    /// normalisation ([`MotionEncoder::normalizer`]); batches of 256, no gradients.
    pub fn embed(&self, windows: &[Vec<f32>]) -> Result<Vec<Vec<f64>>> {
        let mut out = Vec::with_capacity(windows.len());
        for chunk in windows.chunks(256) {
            let (x, foot) = self.batch(chunk, out.len())?;
            let (inp, _) = self.net.inputs(&x, &foot, &self.vel, &self.acc)?;
            let z = self.net.encode_inputs(&inp)?.to_vec2::<f32>()?;
            out.extend(z.into_iter().map(|r| r.into_iter().map(|v| v as f64).collect()));
        }
        Ok(out)
    }

    /// Mean reconstruction loss over windows (normalised, as for [`MotionEncoder::embed`]).
    pub fn reconstruction_loss(&self, windows: &[Vec<f32>]) -> Result<f64> {
        let (mut sum, mut n) = (0.0, 0usize);
        for chunk in windows.chunks(64) {
            let (x, foot) = self.batch(chunk, n)?;
            sum += self.net.loss(&x, &foot, &self.vel, &self.acc, self.meta.loss_weights)?.to_scalar::<f32>()? as f64 * chunk.len() as f64;
            n += chunk.len();
        }
        Ok(if n == 0 { f64::NAN } else { sum / n as f64 })
    }
}

/// Normalised windows of a split, no augmentation (mirror off, yaw 0), padded like training
/// windows.
pub fn dataset_windows(ds: &MocapDataset, split: crate::train::Split) -> Vec<Vec<f32>> {
    ds.windows(split)
        .iter()
        .map(|&(t, s, v)| {
            let (mut w, _) = ds.window(t, s, v, false, 0.0);
            ds.normalizer.normalize(&mut w);
            w
        })
        .collect()
}

/// A motion cut into normalised model windows the way the dataset cuts them: resampled to
/// [`MODEL_FPS`], windows of [`WINDOW`] frames every `stride` frames (plus one ending at the last
/// frame), planar root relative to each window's first frame, short clips padded with their
/// last frame.
pub fn motion_windows(m: &CanonicalMotion, norm: &Normalizer, stride: usize) -> Vec<Vec<f32>> {
    if m.is_empty() {
        return Vec::new();
    }
    let m = if (m.fps - MODEL_FPS).abs() > 1e-9 { features::resample(m, MODEL_FPS) } else { m.clone() };
    let (feats, _) = features::to_features(&m, Some([0.0, 0.0]));
    let frames = m.len();
    let mut starts: Vec<usize> = if frames <= WINDOW { vec![0] } else { (0..=frames - WINDOW).step_by(stride.max(1)).collect() };
    if frames > WINDOW && *starts.last().unwrap() != frames - WINDOW {
        starts.push(frames - WINDOW);
    }
    starts
        .into_iter()
        .map(|s| {
            let valid = WINDOW.min(frames - s);
            let mut w = feats[s * FEATURE_DIM..(s + valid) * FEATURE_DIM].to_vec();
            let (x0, z0) = (w[0], w[2]);
            for row in w.chunks_mut(FEATURE_DIM) {
                row[0] -= x0;
                row[2] -= z0;
            }
            let last = w[(valid - 1) * FEATURE_DIM..].to_vec();
            while w.len() < WINDOW * FEATURE_DIM {
                w.extend_from_slice(&last);
            }
            norm.normalize(&mut w);
            w
        })
        .collect()
}

/// Trains the default encoder (see [`EncoderTrainOptions::new`]) on `ds`'s training windows and
/// writes it to `out_dir`. About 0.7 M parameters.
pub fn train_encoder(ds: &MocapDataset, out_dir: &Path, steps: usize, seed: u64, progress: &mut dyn Progress) -> Result<EncoderSummary> {
    let opts = EncoderTrainOptions::new(steps, seed);
    train_encoder_with_progress(ds, out_dir, &opts, progress)
}

/// Per-channel RMS over rows of `d` values, floored at a tenth of the channel mean.
fn rms_scales(rows: &[Vec<f32>], d: usize) -> Vec<f32> {
    let mut s = vec![0f64; d];
    let mut n = 0usize;
    for r in rows {
        for row in r.chunks(d) {
            for (acc, v) in s.iter_mut().zip(row) {
                *acc += (*v as f64) * (*v as f64);
            }
            n += 1;
        }
    }
    let rms: Vec<f64> = s.iter().map(|x| (x / n.max(1) as f64).sqrt()).collect();
    let floor = (0.1 * rms.iter().sum::<f64>() / d as f64).max(1e-4);
    rms.iter().map(|r| r.max(floor) as f32).collect()
}

/// Per-channel RMS of the first and second differences over normalised windows, floored at a
/// tenth of the channel mean so near-constant channels do not blow up.
fn difference_scales(windows: &[Vec<f32>], d: usize) -> (Vec<f32>, Vec<f32>) {
    let mut sv = vec![0f64; d];
    let mut sa = vec![0f64; d];
    let mut n = 0usize;
    for w in windows {
        let t = w.len() / d;
        for f in 2..t {
            for c in 0..d {
                let v1 = (w[f * d + c] - w[(f - 1) * d + c]) as f64;
                let v0 = (w[(f - 1) * d + c] - w[(f - 2) * d + c]) as f64;
                sv[c] += v1 * v1;
                sa[c] += (v1 - v0) * (v1 - v0);
            }
            n += 1;
        }
    }
    let fin = |s: Vec<f64>| -> Vec<f32> {
        let rms: Vec<f64> = s.iter().map(|x| (x / n.max(1) as f64).sqrt()).collect();
        let mean = rms.iter().sum::<f64>() / d as f64;
        let floor = (0.1 * mean).max(1e-4);
        rms.iter().map(|r| r.max(floor) as f32).collect()
    };
    (fin(sv), fin(sa))
}

/// Trains an encoder with explicit options and writes it to `out_dir` (weights, then json).
pub fn train_encoder_with(ds: &MocapDataset, out_dir: &Path, opts: &EncoderTrainOptions) -> Result<EncoderSummary> {
    train_encoder_with_progress(ds, out_dir, opts, &mut crate::model::progress::Silent)
}

/// As [`train_encoder_with`], reporting steps and the loss to `progress`.
pub fn train_encoder_with_progress(
    ds: &MocapDataset,
    out_dir: &Path,
    opts: &EncoderTrainOptions,
    progress: &mut dyn Progress,
) -> Result<EncoderSummary> {
    let (enc, summary) = fit_encoder_with_progress(ds, opts, progress)?;
    enc.save(out_dir)?;
    Ok(summary)
}

/// Trains an encoder in memory (nothing is written). Deterministic given `opts.seed`.
pub fn fit_encoder(ds: &MocapDataset, opts: &EncoderTrainOptions) -> Result<(MotionEncoder, EncoderSummary)> {
    fit_encoder_with_progress(ds, opts, &mut crate::model::progress::Silent)
}

fn fit_encoder_with_progress(
    ds: &MocapDataset,
    opts: &EncoderTrainOptions,
    progress: &mut dyn Progress,
) -> Result<(MotionEncoder, EncoderSummary)> {
    let cfg = &opts.config;
    cfg.validate()?;
    if cfg.feature_dim != FEATURE_DIM || cfg.window != WINDOW {
        bail!("encoder config must be {WINDOW} frames x {FEATURE_DIM} features for the mocap dataset");
    }
    if opts.steps == 0 || opts.batch_size == 0 {
        bail!("encoder training needs steps > 0 and batch_size > 0");
    }
    let full: Vec<(usize, usize, usize)> = ds.train_windows.iter().copied().filter(|w| w.2 == WINDOW).collect();
    let pool = if full.is_empty() { ds.train_windows.clone() } else { full };
    if pool.is_empty() {
        bail!("the dataset has no training windows");
    }
    let start = Instant::now();
    let (t, d) = (cfg.window, cfg.feature_dim);
    // (normalised window, unscaled foot channels)
    let draw = |rng: &mut ChaCha8Rng| -> (Vec<f32>, Vec<f32>) {
        let (tk, s, v) = pool[rng.gen_range(0..pool.len())];
        let (mut w, _) = ds.window(tk, s, v, rng.gen_bool(0.5), rng.gen_range(0.0..std::f32::consts::TAU));
        let foot = foot_channels(&w);
        ds.normalizer.normalize(&mut w);
        (w, foot)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x5CA1E);
    let (sample, sample_feet): (Vec<Vec<f32>>, Vec<Vec<f32>>) = (0..1000.min(8 * pool.len())).map(|_| draw(&mut rng)).unzip();
    let (vel_scale, acc_scale) = difference_scales(&sample, d);
    let foot_scale = rms_scales(&sample_feet, FOOT_CHANNELS);

    // Parameters: uniform(±1/sqrt(fan_in)) weights from a seeded rng, zero biases.
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut vars: Vec<(String, Var)> = Vec::new();
    let net = build(cfg, &mut |name, i, o| {
        let bound = 1.0 / (i as f32).sqrt();
        let w: Vec<f32> = (0..i * o).map(|_| rng.gen_range(-bound..bound)).collect();
        let w = Var::from_tensor(&Tensor::from_vec(w, (o, i), &Device::Cpu)?)?;
        let b = Var::from_tensor(&Tensor::zeros(o, DType::F32, &Device::Cpu)?)?;
        let lin = Linear::new(w.as_tensor().clone(), Some(b.as_tensor().clone()));
        vars.push((format!("{name}.weight"), w));
        vars.push((format!("{name}.bias"), b));
        Ok(lin)
    })?;
    let vel = scale_tensor(&vel_scale, d)?;
    let acc = scale_tensor(&acc_scale, d)?;
    let mut opt = candle_nn::AdamW::new(
        vars.iter().map(|(_, v)| v.clone()).collect(),
        candle_nn::ParamsAdamW { lr: opts.lr, weight_decay: opts.weight_decay, ..Default::default() },
    )?;

    let mut losses = Vec::with_capacity(opts.steps);
    for step in 1..=opts.steps {
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ step as u64);
        let mut flat = Vec::with_capacity(opts.batch_size * t * d);
        let mut feet = Vec::with_capacity(opts.batch_size * t * FOOT_CHANNELS);
        for _ in 0..opts.batch_size {
            let (w, f) = draw(&mut rng);
            flat.extend(w);
            feet.extend(f.chunks(FOOT_CHANNELS).flat_map(|r| r.iter().zip(&foot_scale).map(|(v, s)| v / s)));
        }
        let x = Tensor::from_vec(flat, (opts.batch_size, t, d), &Device::Cpu)?;
        let foot = Tensor::from_vec(feet, (opts.batch_size, t, FOOT_CHANNELS), &Device::Cpu)?;
        let loss = net.loss(&x, &foot, &vel, &acc, [opts.vel_weight, opts.acc_weight])?;
        let value = loss.to_scalar::<f32>()? as f64;
        if !value.is_finite() {
            bail!("encoder loss became {value} at step {step}");
        }
        losses.push(value);
        let mut grads = loss.backward()?;
        if opts.grad_clip > 0.0 {
            let mut sq = 0f64;
            for (_, v) in &vars {
                if let Some(g) = grads.get(v.as_tensor()) {
                    sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
                }
            }
            let norm = sq.sqrt();
            if norm > opts.grad_clip {
                let s = opts.grad_clip / norm;
                for (_, v) in &vars {
                    if let Some(g) = grads.remove(v.as_tensor()) {
                        grads.insert(v.as_tensor(), (g * s)?);
                    }
                }
            }
        }
        opt.set_learning_rate(opts.lr_at(step));
        opt.step(&grads)?;
        if step % opts.log_every.max(1) == 0 || step == opts.steps {
            let k = opts.log_every.max(1).min(losses.len());
            let recent = losses[losses.len() - k..].iter().sum::<f64>() / k as f64;
            progress.message(&format!("loss {recent:.4} ({:.0} s)", start.elapsed().as_secs_f64()));
        }
        progress.advance(step, opts.steps);
    }

    let tail = 50.min(losses.len());
    let final_loss = losses[losses.len() - tail..].iter().sum::<f64>() / tail as f64;
    let params: Vec<(String, Tensor)> = vars.iter().map(|(k, v)| (k.clone(), v.as_tensor().detach())).collect();
    let meta = EncoderMeta {
        config: cfg.clone(),
        norm_mean: ds.normalizer.mean.clone(),
        norm_std: ds.normalizer.std.clone(),
        vel_scale,
        acc_scale,
        foot_scale,
        loss_weights: [opts.vel_weight, opts.acc_weight],
        steps: opts.steps,
        seed: opts.seed,
        initial_loss: losses[0],
        final_loss,
        test_loss: None,
        wall_s: 0.0,
        train_windows: pool.len(),
    };
    let mut enc = MotionEncoder::from_parts(cfg, params, meta)?;
    let test: Vec<Vec<f32>> = dataset_windows(ds, crate::train::Split::Validation).into_iter().take(256).collect();
    enc.meta.test_loss = if test.is_empty() { None } else { Some(enc.reconstruction_loss(&test)?) };
    enc.meta.wall_s = start.elapsed().as_secs_f64();
    let summary = EncoderSummary {
        steps: opts.steps,
        initial_loss: enc.meta.initial_loss,
        final_loss,
        test_loss: enc.meta.test_loss,
        wall_s: enc.meta.wall_s,
        params: enc.num_params(),
    };
    Ok((enc, summary))
}
