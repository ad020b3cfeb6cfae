//! The prior as sampling uses it: the denoiser with its noise schedule and feature normaliser,
//! loaded together from a model folder or from the default model built into the binary.
//!
//! R and U are one network by default (U = its learned null condition). A model folder may also
//! hold a separate U in `u/` (the paper trains them apart): then every unconditioned forward goes
//! to it, and R's stays with the folder's own network.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use candle_core::{Device, Tensor};

use crate::model::diffusion::Schedule;
use crate::model::{Denoiser, CONFIG_FILE, MODEL_FILE};
use crate::motion::features::{Normalizer, FEATURE_DIM};
use crate::motion::skeleton::NUM_JOINTS;

/// The shipped model, compiled in so an installed binary works from any folder.
const BUILTIN_CONFIG: &str = include_str!("../../models/default/config.json");
const BUILTIN_WEIGHTS: &[u8] = include_bytes!("../../models/default/model.safetensors");

/// Subfolder of a model folder that holds a separate unconditioned network U.
pub const UNCONDITIONED_DIR: &str = "u";

/// Denoiser + schedule + normaliser: the values that always travel together.
pub struct Prior {
    pub model: Denoiser,
    /// A separate U, trained on the null condition only (`u/` of the model folder); `None`: U
    /// is `model` with its null condition.
    pub unconditioned: Option<Denoiser>,
    pub schedule: Schedule,
    pub normalizer: Normalizer,
    /// Where it came from (a folder, or "built-in"), for reports.
    pub source: String,
}

impl Prior {
    /// Reads `dir/model.safetensors` and `dir/config.json`, and a separate U from `dir/u/` if
    /// that is a model folder.
    pub fn load(dir: &Path) -> Result<Prior> {
        let model = Denoiser::load(dir).with_context(|| format!("loading model from {}", dir.display()))?;
        let prior = Prior::from_model(model, dir.display().to_string())?;
        let u_dir = dir.join(UNCONDITIONED_DIR);
        if !is_model_dir(&u_dir) {
            return Ok(prior);
        }
        let u = Denoiser::load(&u_dir).with_context(|| format!("loading the unconditioned model from {}", u_dir.display()))?;
        prior.with_unconditioned(u, &u_dir)
    }

    /// This prior with `u` as its separate U. `u` must read and write the same features: the
    /// same window, normalisation and noise schedule.
    pub fn with_unconditioned(mut self, u: Denoiser, from: &Path) -> Result<Prior> {
        let (r, uc) = (self.model.config(), u.config());
        if (uc.feature_dim, uc.window_len) != (r.feature_dim, r.window_len) {
            bail!(
                "{}: U has {} features × {} frames, R {} × {}",
                from.display(),
                uc.feature_dim,
                uc.window_len,
                r.feature_dim,
                r.window_len
            );
        }
        if u.meta.norm_mean != self.model.meta.norm_mean || u.meta.norm_std != self.model.meta.norm_std {
            bail!("{}: U was trained with other normalisation statistics than R", from.display());
        }
        if u.meta.schedule != self.model.meta.schedule {
            bail!("{}: U's noise schedule differs from R's", from.display());
        }
        self.source = format!("{} (U: {})", self.source, from.display());
        self.unconditioned = Some(u);
        Ok(self)
    }

    /// The network that predicts U's x̂₀ (called with the null condition).
    pub fn unconditioned_network(&self) -> &Denoiser {
        self.unconditioned.as_ref().unwrap_or(&self.model)
    }

    /// U's x̂₀ of `x_t` at timestep `t`.
    pub fn forward_unconditioned(&self, x_t: &Tensor, t: usize) -> candle_core::Result<Tensor> {
        let tt = Tensor::new(&[t as f32], &Device::Cpu)?;
        self.unconditioned_network().forward(x_t, &tt, None, &Tensor::new(&[0f32], &Device::Cpu)?)
    }

    /// R's x̂₀ (with its condition, [`Denoiser::condition`]) and U's on the same noisy motion:
    /// one batch of two when they are one network.
    pub fn forward_r_and_u(&self, x_t: &Tensor, r_cond: &Tensor, t: usize) -> candle_core::Result<(Tensor, Tensor)> {
        if self.unconditioned.is_some() {
            let tt = Tensor::new(&[t as f32], &Device::Cpu)?;
            let r = self.model.forward(x_t, &tt, Some(r_cond), &Tensor::new(&[1f32], &Device::Cpu)?)?;
            return Ok((r, self.forward_unconditioned(x_t, t)?));
        }
        let x2 = Tensor::cat(&[x_t, x_t], 0)?;
        let c2 = Tensor::cat(&[r_cond, r_cond], 0)?;
        let t2 = Tensor::new(&[t as f32, t as f32], &Device::Cpu)?;
        let out = self.model.forward(&x2, &t2, Some(&c2), &Tensor::new(&[1f32, 0.0], &Device::Cpu)?)?;
        Ok((out.narrow(0, 0, 1)?, out.narrow(0, 1, 1)?))
    }

    /// The default model the binary was built with.
    pub fn builtin() -> Result<Prior> {
        let model = Denoiser::from_bytes(BUILTIN_CONFIG, BUILTIN_WEIGHTS.to_vec()).context("loading the built-in model")?;
        Prior::from_model(model, "built-in".to_string())
    }

    /// `dir` if given, else `$UNBLOCK_MODEL` if set, else the built-in model.
    pub fn load_or_default(dir: Option<&Path>) -> Result<Prior> {
        match dir.map(Path::to_path_buf).or_else(|| std::env::var_os("UNBLOCK_MODEL").map(PathBuf::from)) {
            Some(d) => Prior::load(&d),
            None => Prior::builtin(),
        }
    }

    fn from_model(model: Denoiser, source: String) -> Result<Prior> {
        if model.meta.norm_mean.len() != FEATURE_DIM {
            bail!("{source}: model has no normalisation statistics for {FEATURE_DIM} features");
        }
        let posed = model.config().posed_dim;
        if posed != 0 && posed != NUM_JOINTS {
            bail!("{source}: model reads {posed} posed channels; refinement gives 0 or one per joint ({NUM_JOINTS})");
        }
        let normalizer = Normalizer { mean: model.meta.norm_mean.clone(), std: model.meta.norm_std.clone() };
        let schedule = Schedule::from_config(&model.meta.schedule);
        Ok(Prior { model, unconditioned: None, schedule, normalizer, source })
    }

    /// A stable fingerprint of the weights and config (FNV-1a), recorded in reports so a
    /// changed model re-runs a job.
    pub fn fingerprint(&self) -> String {
        let mut h: u64 = 0xcbf29ce484222325;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                h ^= *b as u64;
                h = h.wrapping_mul(0x100000001b3);
            }
        };
        let u = self.unconditioned.iter().flat_map(|u| u.named_params());
        for (name, t) in self.model.named_params().iter().chain(u) {
            eat(name.as_bytes());
            if let Ok(v) = t.flatten_all().and_then(|t| t.to_vec1::<f32>()) {
                for x in v {
                    eat(&x.to_le_bytes());
                }
            }
        }
        eat(serde_json::to_string(self.model.config()).unwrap_or_default().as_bytes());
        if let Some(u) = &self.unconditioned {
            eat(serde_json::to_string(u.config()).unwrap_or_default().as_bytes());
        }
        format!("{h:016x}")
    }
}

/// Files a model folder holds.
pub fn is_model_dir(dir: &Path) -> bool {
    dir.join(MODEL_FILE).is_file() && dir.join(CONFIG_FILE).is_file()
}
