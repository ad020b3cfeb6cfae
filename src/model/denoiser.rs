//! The denoiser network: a small pre-LN transformer over the frames of one window that
//! predicts the clean motion x0 from a noised window x_t, the diffusion timestep and an
//! optional condition. What the network itself outputs is [`Prediction`]: x0 directly (MDM
//! style, the first shipped model) or v of the residual over the condition, from which x0 is
//! recovered so that x̂0 -> x_t as the noise goes to zero (the detail of an almost clean input
//! survives; an x0 network regresses it to the mean).
//!
//! One network serves as both the conditioned model R and the unconditioned model U:
//! where `cond_keep` is 0 the condition is replaced by a learned "null condition" tensor,
//! which is what classifier-free guidance and condition dropout need.
//!
//! Owns: [`ModelConfig`], [`Denoiser`] (construction, forward, deterministic init,
//! save/load of `model.safetensors` + `config.json`) and the analytic FLOP count.
//!
//! Layer norm, softmax and the broadcast adds go through [`crate::model::ops`]: candle 0.11's
//! fused `LayerNorm` and `softmax_last_dim` have no backward pass, and its composed versions
//! spent a third of a training step reducing gradients over broadcast dimensions. Linear layers
//! run on the rows of a 2-D view for the same reason (see [`Dense`]).

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context};
use candle_core::{DType, Device, Tensor};
use candle_nn::{Init, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::model::diffusion::ScheduleConfig;
use crate::model::ops;

/// File names inside a model directory.
pub const MODEL_FILE: &str = "model.safetensors";
pub const CONFIG_FILE: &str = "config.json";

/// Non-linearity inside the feed-forward blocks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    Relu,
    /// tanh-approximated GELU (slowest here: the tanh dominates the FF block on CPU).
    Gelu,
    GeluErf,
    Silu,
}

impl Activation {
    fn apply(self, x: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Activation::Relu => x.relu(),
            Activation::Gelu => x.gelu(),
            Activation::GeluErf => x.gelu_erf(),
            Activation::Silu => x.silu(),
        }
    }
}

/// What the network's output means; [`Denoiser::forward`] always returns x̂0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The output is x̂0 (models saved before this field existed).
    #[default]
    X0,
    /// The output is v (Salimans & Ho 2022) of the residual y = x0 − B over the base B (the
    /// condition X for R, zero — the mean pose — for U). The network sees
    /// y_t = x_t − √ᾱ·B, and x̂0 = B + √ᾱ·y_t − √(1−ᾱ)·v̂.
    VResidual,
}

/// Shape of the denoiser. Serialised into `config.json` beside the weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Features per frame (D).
    pub feature_dim: usize,
    /// Frames per window (F); forward accepts any frame count up to this.
    pub window_len: usize,
    pub d_model: usize,
    pub layers: usize,
    pub heads: usize,
    /// Hidden width of the feed-forward blocks.
    pub d_ff: usize,
    pub activation: Activation,
    #[serde(default)]
    pub prediction: Prediction,
    /// Condition channels after X, one per joint: how much of X there each joint's keys pose
    /// as authored (1 posed, 0 left at the rest pose, interpolated between keys as X is).
    /// Without them R cannot tell an unposed joint's rest pose from a key, so keys it was
    /// trained to doubt it follows loosely. In training an unposed joint's X is the rest pose;
    /// in sampling, refinement moves it towards U's proposal and its channel stays 0. 0: none
    /// (every model before them; left out of `config.json`, so their files and fingerprints
    /// are unchanged).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub posed_dim: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl ModelConfig {
    /// The shipped CPU model: d=128, 4 layers, 4 heads, ff 256 (about 0.6M parameters),
    /// v of the residual over the condition.
    pub fn default_cpu(feature_dim: usize, window_len: usize) -> Self {
        ModelConfig {
            feature_dim,
            window_len,
            d_model: 128,
            layers: 4,
            heads: 4,
            d_ff: 256,
            activation: Activation::Relu,
            prediction: Prediction::VResidual,
            posed_dim: 0,
        }
    }

    /// A very small model for tests (d=32, 1 layer).
    pub fn tiny(feature_dim: usize, window_len: usize) -> Self {
        ModelConfig {
            feature_dim,
            window_len,
            d_model: 32,
            layers: 1,
            heads: 2,
            d_ff: 64,
            activation: Activation::Relu,
            prediction: Prediction::VResidual,
            posed_dim: 0,
        }
    }

    /// Width of the condition the network reads per frame: X, then the posed channels.
    pub fn cond_dim(&self) -> usize {
        self.feature_dim + self.posed_dim
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        if self.feature_dim == 0 || self.window_len == 0 || self.layers == 0 || self.d_ff == 0 {
            bail!("model config has a zero size: {self:?}");
        }
        if self.heads == 0 || self.d_model % self.heads != 0 {
            bail!("d_model {} must be a multiple of heads {}", self.d_model, self.heads);
        }
        if self.d_model % 2 != 0 {
            bail!("d_model {} must be even (sinusoidal time embedding)", self.d_model);
        }
        Ok(())
    }
}

/// What `config.json` holds: the network shape plus what a sampler needs to use it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedModelConfig {
    pub model: ModelConfig,
    /// Per-feature mean the training data was normalised with (empty if unknown).
    pub norm_mean: Vec<f32>,
    /// Per-feature std the training data was normalised with (empty if unknown).
    pub norm_std: Vec<f32>,
    pub schedule: ScheduleConfig,
}

/// Data that travels with the weights but is not part of the network.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ModelMeta {
    pub norm_mean: Vec<f32>,
    pub norm_std: Vec<f32>,
    pub schedule: ScheduleConfig,
}

/// Pre-LN layer norm with learned gain and shift, on the slow (differentiable) path.
struct Norm {
    gain: Tensor,
    shift: Tensor,
}

impl Norm {
    fn new(vb: &mut ParamRecorder, name: &str, dim: usize) -> candle_core::Result<Self> {
        Ok(Norm {
            gain: vb.get(&format!("{name}.gain"), dim, Init::Const(1.0))?,
            shift: vb.get(&format!("{name}.shift"), dim, Init::Const(0.0))?,
        })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        ops::layer_norm(x, &self.gain, &self.shift, 1e-5)
    }
}

/// A linear layer applied to the last dimension. The input's leading dimensions are folded
/// into rows first: candle_nn's `Linear` broadcasts the weight over a 3-D batch instead, and
/// its backward then runs one small matmul per window and sums them (slowly) over the batch.
struct Dense {
    /// [out, in]
    weight: Tensor,
    bias: Tensor,
}

impl Dense {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (inp, out) = (self.weight.dim(1)?, self.weight.dim(0)?);
        let mut shape = x.dims().to_vec();
        let rows = x.elem_count() / inp.max(1);
        let y = ops::add_bias(&x.reshape((rows, inp))?.matmul(&self.weight.t()?)?, &self.bias)?;
        *shape.last_mut().unwrap() = out;
        y.reshape(shape)
    }
}

struct EncoderLayer {
    norm1: Norm,
    /// Fused q, k, v projection: one matmul instead of three (matters at batch 1).
    qkv: Dense,
    out: Dense,
    norm2: Norm,
    ff1: Dense,
    ff2: Dense,
    heads: usize,
    activation: Activation,
}

impl EncoderLayer {
    fn new(vb: &mut ParamRecorder, name: &str, cfg: &ModelConfig) -> candle_core::Result<Self> {
        let d = cfg.d_model;
        Ok(EncoderLayer {
            norm1: Norm::new(vb, &format!("{name}.norm1"), d)?,
            qkv: vb.linear(&format!("{name}.qkv"), d, 3 * d)?,
            out: vb.linear(&format!("{name}.out"), d, d)?,
            norm2: Norm::new(vb, &format!("{name}.norm2"), d)?,
            ff1: vb.linear(&format!("{name}.ff1"), d, cfg.d_ff)?,
            ff2: vb.linear(&format!("{name}.ff2"), cfg.d_ff, d)?,
            heads: cfg.heads,
            activation: cfg.activation,
        })
    }

    /// `key_bias`: optional [B,1,1,F] additive bias (-1e9 on padded frames).
    fn forward(&self, x: &Tensor, key_bias: Option<&Tensor>) -> candle_core::Result<Tensor> {
        let (b, f, d) = x.dims3()?;
        let dh = d / self.heads;
        let h = self.norm1.forward(x)?;
        // [B,F,3d] -> [3,B,H,F,dh]
        let qkv = self.qkv.forward(&h)?.reshape((b, f, 3, self.heads, dh))?.permute((2, 0, 3, 1, 4))?;
        let q = qkv.get(0)?.contiguous()?;
        let k = qkv.get(1)?.contiguous()?;
        let v = qkv.get(2)?.contiguous()?;
        let scale = 1.0 / (dh as f64).sqrt();
        let mut scores = (q.matmul(&k.t()?)? * scale)?;
        if let Some(bias) = key_bias {
            scores = scores.broadcast_add(bias)?;
        }
        let attn = ops::softmax_last_dim(&scores)?;
        let ctx = attn.matmul(&v)?.transpose(1, 2)?.contiguous()?.reshape((b, f, d))?;
        let x = (x + self.out.forward(&ctx)?)?;
        let h = self.norm2.forward(&x)?;
        let h = self.ff2.forward(&self.activation.apply(&self.ff1.forward(&h)?)?)?;
        x + h
    }
}

/// Collects every parameter with its full name while the network is built, so a
/// `Denoiser` can save itself no matter which `VarBuilder` backed it.
struct ParamRecorder<'a> {
    vb: VarBuilder<'a>,
    params: Vec<(String, Tensor)>,
}

impl ParamRecorder<'_> {
    fn get<S: Into<candle_core::Shape>>(&mut self, name: &str, shape: S, init: Init) -> candle_core::Result<Tensor> {
        let t = self.vb.get_with_hints(shape, name, init)?;
        let full = if self.vb.prefix().is_empty() { name.to_string() } else { format!("{}.{name}", self.vb.prefix()) };
        self.params.push((full, t.clone()));
        Ok(t)
    }

    /// Linear layer; the weight init here only matters when no seeded init follows
    /// (see [`Denoiser::fresh`]), biases start at zero.
    fn linear(&mut self, name: &str, inp: usize, out: usize) -> candle_core::Result<Dense> {
        let bound = 1.0 / (inp as f64).sqrt();
        let w = self.get(&format!("{name}.weight"), (out, inp), Init::Uniform { lo: -bound, up: bound })?;
        let b = self.get(&format!("{name}.bias"), out, Init::Const(0.0))?;
        Ok(Dense { weight: w, bias: b })
    }
}

/// The x0-predicting denoiser.
pub struct Denoiser {
    cfg: ModelConfig,
    /// Learned condition used where `cond_keep` = 0, shape [F, cond_dim].
    null_cond: Tensor,
    input: Dense,
    /// Learned positional embedding [F, d_model], initialised to the sinusoidal table.
    pos: Tensor,
    time1: Dense,
    time2: Dense,
    layers: Vec<EncoderLayer>,
    final_norm: Norm,
    output: Dense,
    params: Vec<(String, Tensor)>,
    /// Normalisation and schedule settings saved beside the weights (set with [`Denoiser::set_meta`]).
    pub meta: ModelMeta,
    /// √ᾱ_t and √(1−ᾱ_t) of `meta.schedule`, for [`Prediction::VResidual`].
    signal: Vec<f64>,
    noise: Vec<f64>,
}

impl Denoiser {
    /// Builds the network from `vb` (a `VarMap` for training, safetensors for inference).
    pub fn new(vb: VarBuilder, cfg: &ModelConfig) -> anyhow::Result<Self> {
        cfg.validate()?;
        let mut rec = ParamRecorder { vb, params: Vec::new() };
        let (d, fd, f) = (cfg.d_model, cfg.feature_dim, cfg.window_len);
        let null_cond = rec.get("null_cond", (f, cfg.cond_dim()), Init::Randn { mean: 0.0, stdev: 0.02 })?;
        let input = rec.linear("input", fd + cfg.cond_dim(), d)?;
        // Starts as the sinusoid table in `fresh` (VarBuilder hints cannot express it).
        let pos = rec.get("pos", (f, d), Init::Const(0.0))?;
        let time1 = rec.linear("time1", d, d)?;
        let time2 = rec.linear("time2", d, d)?;
        let layers =
            (0..cfg.layers).map(|i| EncoderLayer::new(&mut rec, &format!("layers.{i}"), cfg)).collect::<candle_core::Result<Vec<_>>>()?;
        let final_norm = Norm::new(&mut rec, "final_norm", d)?;
        let output = rec.linear("output", d, fd)?;
        Ok(Denoiser {
            cfg: cfg.clone(),
            null_cond,
            input,
            pos,
            time1,
            time2,
            layers,
            final_norm,
            output,
            params: rec.params,
            meta: ModelMeta::default(),
            signal: Vec::new(),
            noise: Vec::new(),
        }
        .with_meta(ModelMeta::default()))
    }

    /// Sets normalisation and schedule (and the schedule coefficients the output needs).
    pub fn set_meta(&mut self, meta: ModelMeta) {
        let sched = crate::model::diffusion::Schedule::from_config(&meta.schedule);
        self.signal = sched.sqrt_alphas_cumprod;
        self.noise = sched.sqrt_one_minus_alphas_cumprod;
        self.meta = meta;
    }

    fn with_meta(mut self, meta: ModelMeta) -> Self {
        self.set_meta(meta);
        self
    }

    /// A freshly initialised, trainable model whose weights are a pure function of `seed`
    /// (candle's CPU rng cannot be seeded, so every random var is re-drawn here).
    pub fn fresh(cfg: &ModelConfig, seed: u64) -> anyhow::Result<(Self, VarMap)> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let model = Denoiser::new(vb, cfg)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Sorted order so the draw sequence does not depend on HashMap iteration.
        let mut params = model.params.clone();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        for (name, t) in &params {
            let dims = t.dims().to_vec();
            let n: usize = dims.iter().product();
            let values: Option<Vec<f32>> = if name.ends_with(".weight") && dims.len() == 2 {
                let bound = 1.0 / (dims[1] as f32).sqrt();
                Some((0..n).map(|_| rng.gen_range(-bound..bound)).collect())
            } else if name == "pos" {
                Some(sinusoid_table(dims[0], dims[1]))
            } else if name == "null_cond" {
                Some(crate::model::diffusion::randn_vec(&mut rng, n).iter().map(|v| v * 0.02).collect())
            } else {
                None // constants (norm gain/shift, biases) are already fixed
            };
            if let Some(v) = values {
                set_param(t, &Tensor::from_vec(v, dims, &Device::Cpu)?)?;
            }
        }
        Ok((model, varmap))
    }

    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// Every parameter with its full name (the names used in `model.safetensors`).
    pub fn named_params(&self) -> &[(String, Tensor)] {
        &self.params
    }

    pub fn num_params(&self) -> usize {
        self.params.iter().map(|(_, t)| t.elem_count()).sum()
    }

    /// Analytic matmul FLOPs (2 per multiply-add) of one forward pass over full windows.
    /// Element-wise ops, norms and softmax are left out: they are a few percent here.
    pub fn flops_per_forward(&self, batch: usize) -> u64 {
        flops_per_forward(&self.cfg, batch)
    }

    /// The condition the network reads: X [B,F,D], then, if this model has posed channels,
    /// `posed` [B,F,posed_dim] (`None`: every joint of every key posed).
    pub fn condition(&self, x: &Tensor, posed: Option<&Tensor>) -> candle_core::Result<Tensor> {
        if self.cfg.posed_dim == 0 {
            return Ok(x.clone());
        }
        let (b, f, _) = x.dims3()?;
        let ones;
        let posed = match posed {
            Some(p) => p,
            None => {
                ones = Tensor::ones((b, f, self.cfg.posed_dim), DType::F32, x.device())?;
                &ones
            }
        };
        Tensor::cat(&[x, posed], 2)
    }

    /// Predicts x0 for every frame; all frames are treated as real.
    ///
    /// * `x_t`: [B,F,D] noised motion, `t`: [B] timesteps (u32 or f32, 0..T-1),
    /// * `cond`: [B,F,cond_dim] condition ([`Denoiser::condition`]) or `None` (= null
    ///   condition everywhere),
    /// * `cond_keep`: [B] f32, 1 = use `cond`, 0 = use the learned null condition.
    pub fn forward(&self, x_t: &Tensor, t: &Tensor, cond: Option<&Tensor>, cond_keep: &Tensor) -> candle_core::Result<Tensor> {
        self.forward_masked(x_t, t, cond, cond_keep, None)
    }

    /// As [`Denoiser::forward`], with an optional [B,F] frame mask (1 real, 0 padding):
    /// padded frames are hidden from attention so they cannot leak into real frames.
    pub fn forward_masked(
        &self,
        x_t: &Tensor,
        t: &Tensor,
        cond: Option<&Tensor>,
        cond_keep: &Tensor,
        mask: Option<&Tensor>,
    ) -> candle_core::Result<Tensor> {
        let (b, f, fd) = x_t.dims3()?;
        if fd != self.cfg.feature_dim || f > self.cfg.window_len {
            candle_core::bail!("x_t is [{b},{f},{fd}], model expects [B,<={},{}]", self.cfg.window_len, self.cfg.feature_dim);
        }
        let null = self.null_cond.narrow(0, 0, f)?;
        // The residual base B: the condition where it is kept, zero (the mean pose) elsewhere.
        let mut base = None;
        let cd = self.cfg.cond_dim();
        let cond = match cond {
            None => null.unsqueeze(0)?.broadcast_as((b, f, cd))?,
            Some(c) => {
                if c.dims3()? != (b, f, cd) {
                    candle_core::bail!("cond is {:?}, model expects [{b},{f},{cd}]", c.dims());
                }
                // keep*cond + (1-keep)*null, per sample; the null part as a [B,1]x[1,F*C]
                // product so its gradient is one matmul rather than a sum over the batch.
                let keep = cond_keep.to_dtype(DType::F32)?.reshape((b, 1, 1))?;
                let drop = (1.0 - &keep)?.reshape((b, 1))?;
                let kept = c.broadcast_mul(&keep)?;
                let nulls = drop.matmul(&null.reshape((1, f * cd))?)?.reshape((b, f, cd))?;
                let mixed = (&kept + nulls)?;
                base = Some(if cd == fd { kept } else { kept.narrow(2, 0, fd)? });
                mixed
            }
        };
        let ts = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
        if ts.len() != b {
            candle_core::bail!("t has {} entries for a batch of {b}", ts.len());
        }
        let (signal, noise) = match self.cfg.prediction {
            Prediction::X0 => (None, None),
            Prediction::VResidual => {
                let at = |table: &[f64]| -> candle_core::Result<Tensor> {
                    let v: Vec<f32> = ts.iter().map(|&tv| table[(tv.round().max(0.0) as usize).min(table.len() - 1)] as f32).collect();
                    Tensor::from_vec(v, (b, 1, 1), &Device::Cpu)
                };
                (Some(at(&self.signal)?), Some(at(&self.noise)?))
            }
        };
        let y_t = match (&signal, &base) {
            (Some(sig), Some(base)) => (x_t - base.broadcast_mul(sig)?)?,
            _ => x_t.clone(),
        };
        let inp = Tensor::cat(&[&y_t, &cond], 2)?;
        let temb = self.time_embedding(&ts)?; // [B,d]
        let pos = self.pos.narrow(0, 0, f)?;
        // Timestep is added to every token rather than given as an extra token: same
        // effect for this size, and avoids a concat/narrow pair and a 61st attention row.
        let mut h = ops::add_per_block(&ops::add_bias(&self.input.forward(&inp)?, &pos)?, &temb)?;
        let key_bias = match mask {
            None => None,
            Some(m) => Some(((m.to_dtype(DType::F32)? - 1.0)? * 1e9)?.reshape((b, 1, 1, f))?),
        };
        for layer in &self.layers {
            h = layer.forward(&h, key_bias.as_ref())?;
        }
        let out = self.output.forward(&self.final_norm.forward(&h)?)?;
        match (signal, noise) {
            (Some(sig), Some(noise)) => {
                let y0 = (y_t.broadcast_mul(&sig)? - out.broadcast_mul(&noise)?)?;
                match base {
                    Some(base) => base + y0,
                    None => Ok(y0),
                }
            }
            _ => Ok(out),
        }
    }

    /// Sinusoidal embedding of the timesteps, then a 2-layer MLP: [B] -> [B,d].
    fn time_embedding(&self, ts: &[f32]) -> candle_core::Result<Tensor> {
        let d = self.cfg.d_model;
        let b = ts.len();
        let half = d / 2;
        let mut emb = Vec::with_capacity(b * d);
        for &tv in ts {
            for i in 0..half {
                let freq = (-(10000f32.ln()) * i as f32 / half as f32).exp();
                emb.push((tv * freq).sin());
            }
            for i in 0..half {
                let freq = (-(10000f32.ln()) * i as f32 / half as f32).exp();
                emb.push((tv * freq).cos());
            }
        }
        let emb = Tensor::from_vec(emb, (b, d), &Device::Cpu)?;
        let h = self.time1.forward(&emb)?.silu()?;
        self.time2.forward(&h)
    }

    /// Writes `dir/model.safetensors` and `dir/config.json` (each atomically).
    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        self.save_weights(dir, &self.params)
    }

    /// As [`Denoiser::save`] with other values for this network's parameters (an EMA of them).
    pub fn save_weights(&self, dir: &Path, params: &[(String, Tensor)]) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let map: HashMap<String, Tensor> = params.iter().cloned().collect();
        crate::atomic::write_with(&dir.join(MODEL_FILE), |tmp| {
            candle_core::safetensors::save(&map, tmp)?;
            Ok(())
        })?;
        let saved = SavedModelConfig {
            model: self.cfg.clone(),
            norm_mean: self.meta.norm_mean.clone(),
            norm_std: self.meta.norm_std.clone(),
            schedule: self.meta.schedule.clone(),
        };
        let json = serde_json::to_string_pretty(&saved)?;
        crate::atomic::write_with(&dir.join(CONFIG_FILE), |tmp| Ok(std::fs::write(tmp, &json)?))?;
        Ok(())
    }

    /// Reads a model written by [`Denoiser::save`] (or by a training checkpoint).
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let saved = read_saved_config(dir)?;
        let path = dir.join(MODEL_FILE);
        let data = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_saved(saved, data).with_context(|| format!("loading {}", path.display()))
    }

    /// A model from the text of its `config.json` and the bytes of its `model.safetensors`.
    pub fn from_bytes(config_json: &str, weights: Vec<u8>) -> anyhow::Result<Self> {
        let saved: SavedModelConfig = serde_json::from_str(config_json).context("parsing config.json")?;
        Self::from_saved(saved, weights)
    }

    fn from_saved(saved: SavedModelConfig, weights: Vec<u8>) -> anyhow::Result<Self> {
        let vb = VarBuilder::from_buffered_safetensors(weights, DType::F32, &Device::Cpu)?;
        let mut model = Denoiser::new(vb, &saved.model)?;
        model.set_meta(ModelMeta { norm_mean: saved.norm_mean, norm_std: saved.norm_std, schedule: saved.schedule });
        Ok(model)
    }
}

/// Matmuls with fewer multiply-adds per block than this run on one thread.
///
/// candle hands every matmul to gemm with 2-way rayon parallelism; gemm's own default
/// threshold (48*48*256) splits even batch-1 matmuls (60 x 384 x 128), and the thread
/// hand-off costs more than the split saves (batch-1 forward, interleaved A/B on the
/// 2-core box: 2.68 ms with gemm's default, 2.48 ms with this; RAYON_NUM_THREADS=1, which
/// makes candle skip rayon entirely, gives 1.97 ms). 16M keeps batches up to ~4 windows
/// serial while batch-64 training matmuls (~190M) stay parallel.
pub const MATMUL_THREADING_THRESHOLD: usize = 16 << 20;

/// Applies [`MATMUL_THREADING_THRESHOLD`] (process-wide, idempotent, results unchanged:
/// gemm splits output blocks, never the reduction). Called once by `main`.
pub fn tune_matmul_threading() {
    gemm::set_threading_threshold(MATMUL_THREADING_THRESHOLD);
}

/// Reads `dir/config.json`.
pub fn read_saved_config(dir: &Path) -> anyhow::Result<SavedModelConfig> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// Analytic matmul FLOPs of one forward pass of `cfg` over `batch` full windows.
pub fn flops_per_forward(cfg: &ModelConfig, batch: usize) -> u64 {
    let (b, f, d, fd, ff) = (batch as u64, cfg.window_len as u64, cfg.d_model as u64, cfg.feature_dim as u64, cfg.d_ff as u64);
    let tokens = b * f;
    let input = 2 * tokens * (fd + cfg.cond_dim() as u64) * d;
    let time = 2 * b * d * d * 2;
    let per_layer = 2 * tokens * d * (3 * d) // qkv
        + 2 * b * f * f * d // scores, all heads
        + 2 * b * f * f * d // attn @ v
        + 2 * tokens * d * d // out projection
        + 2 * tokens * d * ff * 2; // ff1 + ff2
    let output = 2 * tokens * d * fd;
    input + time + cfg.layers as u64 * per_layer + output
}

/// The classic transformer sinusoid table, [rows, dim] row-major.
fn sinusoid_table(rows: usize, dim: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * dim);
    for p in 0..rows {
        for i in 0..dim {
            let freq = (-(10000f32.ln()) * (2 * (i / 2)) as f32 / dim as f32).exp();
            let a = p as f32 * freq;
            out.push(if i % 2 == 0 { a.sin() } else { a.cos() });
        }
    }
    out
}

/// Overwrites a parameter tensor in place; works because a `VarMap` hands out tensors
/// that share storage with their `Var`.
fn set_param(t: &Tensor, value: &Tensor) -> candle_core::Result<()> {
    if !t.is_variable() {
        // Var::from_tensor would silently copy a non-variable and the write would be lost.
        candle_core::bail!("parameter is not a variable");
    }
    let var = candle_core::Var::from_tensor(t)?;
    var.set(value)
}
