//! Samples of the unconditioned prior U, and the motion statistics they are compared to real
//! clips with (foot height and contact, joint speed, jitter, foot skate).

use std::path::Path;

use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::model::refine::{self, MethodParams, SamplerConfig, WindowProblem};
use crate::model::Prior;
use crate::motion::bvh::Bvh;
use crate::motion::features::{self, MODEL_FPS};
use crate::motion::metrics;
use crate::motion::retarget::{BindPose, CanonicalMotion, RigMapping};
use crate::motion::skeleton;

/// Frame rate the samples are written at.
pub const SAMPLE_FPS: f64 = 30.0;

/// One sample of U: on the canonical body at the model rate, and as a BVH on the template rig.
pub struct PriorSample {
    pub seed: u64,
    pub motion: CanonicalMotion,
    pub bvh: Bvh,
}

/// `count` samples of U, one window each, seeds `seed`, `seed + 1`, ...
pub fn prior_samples(prior: &Prior, count: usize, seed: u64) -> Result<Vec<PriorSample>> {
    let window = prior.model.config().window_len;
    let template = skeleton::template_bvh(1, SAMPLE_FPS);
    let mapping = RigMapping::new(&template, &BindPose::Zero, &Default::default(), Path::new("template"))?;
    let frames = ((window - 1) as f64 * SAMPLE_FPS / MODEL_FPS).round() as usize + 1;
    (0..count as u64)
        .map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed + i);
            let problem = WindowProblem { valid: window, keys: vec![], carried: vec![] };
            let s = refine::sample_window(prior, &problem, MethodParams::Prior, &SamplerConfig::fast(), &mut rng, &mut || true)?;
            let motion = features::from_features(&s.features, MODEL_FPS, [0.0, 0.0]);
            let bvh = mapping.from_canonical(&template, &features::resample_to(&motion, SAMPLE_FPS, frames));
            Ok(PriorSample { seed: seed + i, motion, bvh })
        })
        .collect()
}

/// Mean statistics of a set of clips.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionStats {
    pub clips: usize,
    /// Lowest foot point above the floor (m).
    pub lowest_foot_m: f64,
    /// Share of foot-frames in contact.
    pub foot_contact: f64,
    /// Mean joint speed (m/s).
    pub joint_speed: f64,
    /// m/s³.
    pub jitter: f64,
    pub foot_skate: f64,
}

impl MotionStats {
    pub fn of(motions: &[CanonicalMotion]) -> MotionStats {
        let n = motions.len().max(1) as f64;
        let mean = |f: &dyn Fn(&CanonicalMotion) -> f64| motions.iter().map(f).sum::<f64>() / n;
        let feet: Vec<_> = motions.iter().map(metrics::foot_height_stats).collect();
        let mean_feet = |f: &dyn Fn(&metrics::FootHeightStats) -> f64| feet.iter().map(f).sum::<f64>() / n;
        MotionStats {
            clips: motions.len(),
            lowest_foot_m: mean_feet(&|s| s.mean_lowest_m),
            foot_contact: mean_feet(&|s| s.contact_fraction),
            joint_speed: mean(&metrics::mean_joint_speed),
            jitter: mean(&metrics::jitter),
            foot_skate: mean(&metrics::foot_skate),
        }
    }

    /// Header of the markdown table [`MotionStats::row`] fills.
    pub const TABLE_HEADER: &'static str = "| set | clips | lowest foot above floor (m) | foot contact | joint speed (m/s) | jitter (m/s^3) | foot skate |\n|---|---|---|---|---|---|---|";

    pub fn row(&self, label: &str) -> String {
        format!(
            "| {label} | {} | {:.3} | {:.2} | {:.2} | {:.1} | {:.3} |",
            self.clips, self.lowest_foot_m, self.foot_contact, self.joint_speed, self.jitter, self.foot_skate
        )
    }
}
