//! How to detail a shot: what the user asked for (command-line flags, the daemon's or the
//! dashboard's overrides) resolved against the shot's sidecar and the defaults, in one place:
//! flag > sidecar > default. The CLI, the daemon and the dashboard's re-run all call
//! [`DetailOptions::resolve`].

use serde::{Deserialize, Serialize};

use crate::detail::blocking::KEY_EXPORT_FPS;
use crate::detail::error::DetailError;
use crate::detail::sidecar::Sidecar;
use crate::detail::Shot;
use crate::model::cleanup::{low_pass_cutoff, Cleanup};
use crate::model::key_shaping::{is_allowed_detail_gain, MAX_DETAIL_GAIN};
use crate::model::method::{Method, SamplerKind};
use crate::model::refine::{MethodParams, SamplerConfig};
use crate::motion::features::MODEL_FPS;

/// Overrides as typed (every field optional: unset means "the sidecar's, else the default").
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DetailRequest {
    pub method: Option<Method>,
    /// The same tolerance C on every joint of every key.
    pub tolerance: Option<f32>,
    pub seed: Option<u64>,
    pub sampler: Option<SamplerKind>,
    pub steps: Option<usize>,
    pub refine_every: Option<usize>,
    /// The paper's literal running blend instead of the anchored one.
    pub running: bool,
    /// Guidance weight w (method guidance).
    pub guidance_weight: Option<f32>,
    /// Soft-mask half width in seconds (method softmask).
    pub softmask_width: Option<f32>,
    pub no_ground_fix: bool,
    /// Retime the shot's first and last keys too (default: the sidecar's `retime_ends`, else
    /// they stay on their frames).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub retime_ends: bool,
    /// Frame rate of the output (default: the input's, or [`KEY_EXPORT_OUTPUT_FPS`] for a key
    /// export below [`KEY_EXPORT_FPS`]).
    #[serde(default)]
    pub fps: Option<f64>,
    /// The cleanup stages' overrides.
    #[serde(flatten)]
    pub cleanup: CleanupRequest,
}

/// Overrides of the cleanup stages ([`Cleanup`]): the flags `detail` and `bench` share (each
/// unset one keeps the default) and the daemon's request. Serialised inline in
/// [`DetailRequest`], whose JSON the watcher hashes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, clap::Args)]
pub struct CleanupRequest {
    /// Low-pass cut-off of the root's horizontal path in Hz (0: as sampled; default 1).
    #[arg(long)]
    #[serde(default)]
    pub root_path_hz: Option<f64>,
    /// Low-pass cut-off of the joint rotations in Hz (0: as sampled; default 4).
    #[arg(long)]
    #[serde(default)]
    pub rotation_hz: Option<f64>,
    /// Low-pass cut-off of the trunk (root height, hips' rotation) in Hz (0: as the rotation
    /// low-pass left it; default 4).
    #[arg(long)]
    #[serde(default)]
    pub trunk_hz: Option<f64>,
    /// Leave the feet where the model put them (no pinning of floor contacts).
    #[arg(long)]
    #[serde(default)]
    pub no_foot_lock: bool,
    /// Low-pass cut-off of the legs' rotations after the foot lock in Hz (0: as the lock's IK
    /// left them; default 4).
    #[arg(long)]
    #[serde(default)]
    pub leg_hz: Option<f64>,
    /// Low-pass cut-off the output is blended towards near each key, against the kink of the
    /// keys' linear interpolation, in Hz (0: off; default 4).
    #[arg(long)]
    #[serde(default)]
    pub key_soften_hz: Option<f64>,
    /// Factor on the motion the model adds between the keys: 1 leaves it as the model made it,
    /// more is livelier, less is closer to the keys' interpolation (default 1; `detail`
    /// takes the sidecar's `[sampler] detail_gain` first; at most 3).
    #[arg(long)]
    #[serde(default)]
    pub detail_gain: Option<f32>,
}

impl CleanupRequest {
    /// Refuses a cut-off outside [0, the model rate's Nyquist) or a gain outside [0,
    /// [`MAX_DETAIL_GAIN`]], naming the setting.
    pub fn validate(&self) -> Result<(), DetailError> {
        for (setting, value) in [
            ("root_path_hz", self.root_path_hz),
            ("rotation_hz", self.rotation_hz),
            ("trunk_hz", self.trunk_hz),
            ("leg_hz", self.leg_hz),
            ("key_soften_hz", self.key_soften_hz),
        ] {
            if let Some(hz) = value {
                // The low-passes run at the model rate: at or past its Nyquist they do nothing.
                let nyquist = MODEL_FPS / 2.0;
                if !(hz.is_finite() && (0.0..nyquist).contains(&hz)) {
                    return bad(
                        setting,
                        format!("must be a frequency in [0, {nyquist}) Hz (0: off; the model runs at {MODEL_FPS} fps), got {hz}"),
                    );
                }
            }
        }
        if let Some(g) = self.detail_gain {
            if !is_allowed_detail_gain(g as f64) {
                return bad("detail_gain", format!("must be in [0, {MAX_DETAIL_GAIN}] (1: as the model made it), got {g}"));
            }
        }
        Ok(())
    }

    /// These overrides over `cleanup`: the foot lock off if they say so, each cut-off they
    /// name (0: off), the gain.
    pub fn apply(&self, cleanup: &mut Cleanup) {
        if self.no_foot_lock {
            cleanup.foot_lock = false;
        }
        for (hz, cutoff) in [
            (self.root_path_hz, &mut cleanup.root_path_hz),
            (self.rotation_hz, &mut cleanup.rotation_hz),
            (self.trunk_hz, &mut cleanup.trunk_hz),
            (self.leg_hz, &mut cleanup.leg_hz),
            (self.key_soften_hz, &mut cleanup.key_soften_hz),
        ] {
            if let Some(hz) = hz {
                *cutoff = low_pass_cutoff(hz);
            }
        }
        cleanup.detail_gain = self.detail_gain.unwrap_or(cleanup.detail_gain);
    }
}

/// The refusal of one setting of a request.
fn bad(setting: &'static str, message: String) -> Result<(), DetailError> {
    Err(DetailError::Options { setting, message })
}

/// Output rate of a key export (one frame per key, below [`KEY_EXPORT_FPS`]) unless `--fps` says.
pub const KEY_EXPORT_OUTPUT_FPS: f64 = 30.0;

/// Resolved settings for one detail run.
#[derive(Clone, Debug, PartialEq)]
pub struct DetailOptions {
    pub method: MethodParams,
    pub sampler: SamplerConfig,
    /// A uniform tolerance C on every joint of every key, if one was asked for.
    pub tolerance: Option<f32>,
    pub seed: u64,
    /// Output frame rate; `None`: the input's, or [`KEY_EXPORT_OUTPUT_FPS`] for a key export.
    pub output_fps: Option<f64>,
}

impl DetailRequest {
    /// Refuses values the sidecar would refuse too (non-finite, out of range), naming the setting.
    pub fn validate(&self) -> Result<(), DetailError> {
        if let Some(c) = self.tolerance {
            if !(c.is_finite() && (0.0..=1.0).contains(&c)) {
                return bad("tolerance", format!("must be in [0, 1], got {c}"));
            }
        }
        if let Some(w) = self.guidance_weight {
            if !(w.is_finite() && w >= 0.0) {
                return bad("guidance_weight", format!("must be a finite number >= 0, got {w}"));
            }
        }
        if let Some(w) = self.softmask_width {
            if !(w.is_finite() && w > 0.0 && w <= 10.0) {
                return bad("softmask_width", format!("must be in (0, 10] seconds, got {w}"));
            }
        }
        if let Some(fps) = self.fps {
            if !(fps.is_finite() && (1.0..=1000.0).contains(&fps)) {
                return bad("fps", format!("must be in [1, 1000] frames per second, got {fps}"));
            }
        }
        self.cleanup.validate()?;
        for (setting, v) in [("steps", self.steps), ("refine_every", self.refine_every)] {
            if let Some(n) = v {
                if !(1..=10_000).contains(&n) {
                    return bad(setting, format!("must be in 1..=10000, got {n}"));
                }
            }
        }
        Ok(())
    }
}

impl DetailOptions {
    /// `request` over the shot's sidecar over the defaults.
    pub fn resolve(shot: &Shot, request: &DetailRequest) -> Result<DetailOptions, DetailError> {
        request.validate()?;
        let defaults = Sidecar::default();
        let side = shot.sidecar.as_ref().unwrap_or(&defaults);
        let method = request.method.unwrap_or(side.method);
        let kind = request.sampler.unwrap_or(side.sampler.kind);
        let mut sampler = SamplerConfig::of_kind(kind);
        let sidecar_sampler = shot.sidecar.as_ref().map(|s| &s.sampler).filter(|s| s.kind == kind);
        sampler.steps = request.steps.or(sidecar_sampler.map(|s| s.steps)).unwrap_or(sampler.steps);
        sampler.refine_every = request.refine_every.or(sidecar_sampler.map(|s| s.refine_every)).unwrap_or(sampler.refine_every);
        sampler.ground_fix = !request.no_ground_fix;
        sampler.retime_ends = request.retime_ends || side.retime_ends;
        sampler.cleanup.detail_gain = side.sampler.detail_gain;
        request.cleanup.apply(&mut sampler.cleanup);
        let width_s = request.softmask_width.unwrap_or(side.sampler.softmask_width);
        let method = match method {
            Method::Refine => MethodParams::Refine { running: request.running },
            Method::NoTolerance => MethodParams::NoTolerance,
            Method::Blend => MethodParams::Blend,
            Method::SoftMask => MethodParams::SoftMask { width_frames: width_s * MODEL_FPS as f32 },
            Method::Guidance => MethodParams::Guidance { w: request.guidance_weight.unwrap_or(side.sampler.guidance_weight) },
            Method::Inbetween => MethodParams::Inbetween,
        };
        Ok(DetailOptions {
            method,
            sampler,
            tolerance: request.tolerance,
            seed: request.seed.or(side.seed).unwrap_or(0),
            output_fps: request.fps,
        })
    }

    /// The output's frame rate for an input at `input_fps`.
    pub fn output_fps(&self, input_fps: f64) -> f64 {
        self.output_fps.unwrap_or(if input_fps < KEY_EXPORT_FPS { KEY_EXPORT_OUTPUT_FPS } else { input_fps })
    }
}
