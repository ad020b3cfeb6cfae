//! The prior as sampling uses it: the denoiser with its noise schedule and feature normaliser,
//! loaded together from a model folder or from the default model built into the binary.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::model::diffusion::Schedule;
use crate::model::{Denoiser, CONFIG_FILE, MODEL_FILE};
use crate::motion::features::{Normalizer, FEATURE_DIM};
use crate::motion::skeleton::NUM_JOINTS;

/// The shipped model, compiled in so an installed binary works from any folder.
const BUILTIN_CONFIG: &str = include_str!("../../models/default/config.json");
const BUILTIN_WEIGHTS: &[u8] = include_bytes!("../../models/default/model.safetensors");

/// Denoiser + schedule + normaliser: the values that always travel together.
pub struct Prior {
    pub model: Denoiser,
    pub schedule: Schedule,
    pub normalizer: Normalizer,
    /// Where it came from (a folder, or "built-in"), for reports.
    pub source: String,
}

impl Prior {
    /// Reads `dir/model.safetensors` and `dir/config.json`.
    pub fn load(dir: &Path) -> Result<Prior> {
        let model = Denoiser::load(dir).with_context(|| format!("loading model from {}", dir.display()))?;
        Prior::from_model(model, dir.display().to_string())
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
        Ok(Prior { model, schedule, normalizer, source })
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
        for (name, t) in self.model.named_params() {
            eat(name.as_bytes());
            if let Ok(v) = t.flatten_all().and_then(|t| t.to_vec1::<f32>()) {
                for x in v {
                    eat(&x.to_le_bytes());
                }
            }
        }
        eat(serde_json::to_string(self.model.config()).unwrap_or_default().as_bytes());
        format!("{h:016x}")
    }
}

/// Files a model folder holds.
pub fn is_model_dir(dir: &Path) -> bool {
    dir.join(MODEL_FILE).is_file() && dir.join(CONFIG_FILE).is_file()
}
