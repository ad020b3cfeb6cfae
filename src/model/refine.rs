//! Sampling one model window, with the paper's constraint refinement and the baselines.
//!
//! Method (Goel et al., "Generating Detailed Character Motion from Blocking Poses", sec. 3):
//! denoise with R conditioned on X, the linear interpolation of the key poses. Every N steps also
//! run U on the same noisy motion; for each key k at authored frame f_k find f_k*, the frame of
//! U's prediction within ±0.5 s most similar to the key on its posed joints, and refine the key
//!     X_fk = C_k ⊙ K_k + (1 − C_k) ⊙ Ŷᵁ_fk*     (anchored: K_k is the key as authored)
//! or, in the paper's literal running form, with the current X_fk in place of K_k. Optionally lift
//! the refined key out of the ground, re-orthonormalise its 6D rotations, rebuild X by linear
//! interpolation of the refined keys, and continue denoising R with the new X.
//! R and U are one network (U = the learned null condition); when both run they share one batch.

use anyhow::Result;
use candle_core::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::model::baselines;
use crate::model::diffusion;
use crate::model::key_shaping::{self, amplify_detail, gain_fade, key_nearness, soften_keys};
pub use crate::model::window::{carry_weight, joint_dims, tolerance_row, MethodParams, ModelKey, WindowProblem};
use crate::model::{Cancelled, Denoiser, Prior};
use crate::motion::features::{self, Normalizer, FEATURE_DIM, MODEL_FPS, ROOT_DIMS};
use crate::motion::kinematics::{mat_to_6d, sixd_to_mat};
use crate::motion::skeleton::{leg_joint_indices, NUM_JOINTS};
use crate::motion::{contact, filter};

pub use crate::model::method::SamplerKind;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SamplerConfig {
    pub kind: SamplerKind,
    /// Denoising steps (DDPM always uses every timestep).
    pub steps: usize,
    /// Refinement interval N in steps.
    pub refine_every: usize,
    /// Lift refined keys whose feet go below the floor.
    pub ground_fix: bool,
    /// Cut-off (Hz) of a zero-phase low-pass on the root's horizontal path of each sampled
    /// window; `None` keeps it as sampled. See [`ROOT_PATH_HZ`].
    pub root_path_hz: Option<f64>,
    /// Cut-off (Hz) of the same low-pass on every joint rotation, before the foot lock; `None`
    /// keeps them as sampled. See [`ROTATION_HZ`].
    pub rotation_hz: Option<f64>,
    /// Cut-off (Hz) of the same low-pass on the trunk: the root's height and the hips' world
    /// rotation, after the rotations'; `None` keeps them as the rotation low-pass left them.
    /// See [`TRUNK_HZ`].
    pub trunk_hz: Option<f64>,
    /// Pin feet through their floor contacts ([`contact::lock_feet`]).
    pub foot_lock: bool,
    /// Cut-off (Hz) of the same low-pass on the legs' rotations after the foot lock; `None`
    /// keeps the lock's IK as it is. See [`LEG_HZ`].
    pub leg_hz: Option<f64>,
    /// Cut-off (Hz) of the low-passed copy the output is blended towards near each key, after
    /// the root, rotation and trunk low-passes and before the foot lock; `None` leaves the keys'
    /// neighbourhoods as they are. See
    /// [`key_shaping::KEY_SOFTEN_HZ`].
    pub key_soften_hz: Option<f64>,
    /// Factor on the slow part of the residual over X, faded out at the keys and a long shot's
    /// carried frames (1: as sampled). Every method but U alone. See [`key_shaping::DETAIL_GAIN`].
    pub detail_gain: f32,
}

/// A sampler as reports and benchmarks show it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SamplerSummary {
    pub kind: String,
    /// Denoising steps actually run (DDPM: every timestep of the schedule).
    pub steps: usize,
    pub refine_every: usize,
    pub ground_fix: bool,
    /// Cut-off of the root path's low-pass, Hz (absent: off).
    #[serde(default)]
    pub root_path_hz: Option<f64>,
    /// Cut-off of the rotations' low-pass, Hz (absent: off).
    #[serde(default)]
    pub rotation_hz: Option<f64>,
    /// Cut-off of the trunk's low-pass, Hz (absent: off).
    #[serde(default)]
    pub trunk_hz: Option<f64>,
    #[serde(default)]
    pub foot_lock: bool,
    /// Cut-off of the legs' low-pass after the foot lock, Hz (absent: off).
    #[serde(default)]
    pub leg_hz: Option<f64>,
    /// Cut-off of the key softening's low-pass, Hz (absent: off).
    #[serde(default)]
    pub key_soften_hz: Option<f64>,
    /// The detail gain (absent in reports of builds before it: 1).
    #[serde(default = "unit_gain")]
    pub detail_gain: f32,
}

fn unit_gain() -> f32 {
    1.0
}

impl Default for SamplerSummary {
    /// Nothing run: no steps, every cleanup stage off, gain 1.
    fn default() -> Self {
        SamplerSummary {
            kind: String::new(),
            steps: 0,
            refine_every: 0,
            ground_fix: false,
            root_path_hz: None,
            rotation_hz: None,
            trunk_hz: None,
            foot_lock: false,
            leg_hz: None,
            key_soften_hz: None,
            detail_gain: unit_gain(),
        }
    }
}

impl SamplerSummary {
    /// `sampler` on a schedule of `timesteps`.
    pub fn of(sampler: &SamplerConfig, timesteps: usize) -> SamplerSummary {
        SamplerSummary {
            kind: sampler.kind.name().into(),
            steps: sampler.steps_per_window(timesteps),
            refine_every: sampler.refine_every,
            ground_fix: sampler.ground_fix,
            root_path_hz: sampler.root_path_hz,
            rotation_hz: sampler.rotation_hz,
            trunk_hz: sampler.trunk_hz,
            foot_lock: sampler.foot_lock,
            leg_hz: sampler.leg_hz,
            key_soften_hz: sampler.key_soften_hz,
            detail_gain: sampler.detail_gain,
        }
    }

    /// One line, e.g. "ddim 50 steps, refine every 5, ground fix on, root path 2 Hz, rotations
    /// 6 Hz, trunk 4 Hz, keys softened 4 Hz, detail gain 1.5, foot lock on, legs 4 Hz".
    pub fn describe(&self) -> String {
        let root = self.root_path_hz.map_or("root path as sampled".to_string(), |hz| format!("root path {hz} Hz"));
        let rotations = self.rotation_hz.map_or("rotations as sampled".to_string(), |hz| format!("rotations {hz} Hz"));
        let trunk = self.trunk_hz.map_or("trunk as sampled".to_string(), |hz| format!("trunk {hz} Hz"));
        let keys = self.key_soften_hz.map_or("keys as sampled".to_string(), |hz| format!("keys softened {hz} Hz"));
        let lock = match (self.foot_lock, self.leg_hz) {
            (false, _) => "foot lock off".to_string(),
            (true, None) => "foot lock on, legs as locked".to_string(),
            (true, Some(hz)) => format!("foot lock on, legs {hz} Hz"),
        };
        let on = |b: bool| if b { "on" } else { "off" };
        format!(
            "{} {} steps, refine every {}, ground fix {}, {root}, {rotations}, {trunk}, {keys}, detail gain {}, {lock}",
            self.kind,
            self.steps,
            self.refine_every,
            on(self.ground_fix),
            self.detail_gain,
        )
    }
}

/// Default cut-off of the root's horizontal path. Measured: most of the sampler's jitter is
/// white error left in the root's x and z (their features span metres, so the model's small
/// normalised error is centimetres); the step bounce is in y, left alone. On 20 held-out clips
/// the root's x, z jerk was 700-900 m/s³ as sampled, 150 at 4 Hz and 40-50 at 2 Hz (real: 25-30),
/// while the same 2 Hz filter moves the real clips' root paths by 0.6 cm rms (2.4 cm at most);
/// against 4 Hz it lowered Jitter 364 → 244 and FootSkate 0.28 → 0.21 with joint speed and
/// PS-FD unchanged (README, Results).
pub const ROOT_PATH_HZ: f64 = 2.0;

/// Default cut-off of the joint rotations' low-pass. What jitter the root path leaves is in the
/// rotations, most in hands and feet (2-3× real's jerk). On 20 held-out clips (root path 2 Hz):
/// 8 Hz took Jitter 244 → 215 and 6 Hz → 191, FootSkate, KE and PS-FD unchanged, joint speed
/// 0.95 → 0.94 / 0.93 × real; on all 100 bench clips 6 Hz left joint speed at 0.896 × real,
/// under the 0.9 the motion should keep, so it was 8 Hz until the detail gain
/// ([`key_shaping::DETAIL_GAIN`]) gave the speed back. With the gain (then still on the hips'
/// rotation) and key softening, on all 100 clips, 8 Hz with legs at 5 Hz gave Jitter 144 and
/// joint speed 0.950; legs at 4 Hz gave 137 and 0.934; rotations at 6 Hz as well gave 134 and
/// 0.932 (README, Results). With the gain off the hips, the defaults give 123 and 0.928. Run after
/// the foot lock it would undo some of the pinning (6 Hz: FootSkate 0.21 → 0.23), so it runs
/// before; only the legs are low-passed again after the lock ([`LEG_HZ`]), with a longer ease
/// to give the pinning back.
pub const ROTATION_HZ: f64 = 6.0;

/// Default cut-off of the trunk's low-pass: the root's height and the hips' world rotation.
/// Every joint's world jerk carries the trunk's, and after the other low-passes the hips' own
/// jerk was still 1.5× real's (30 held-out clips, `examples/jitter_probe.rs`). Neither moves the
/// joints in the hip's frame, so joint speed and pose-speed FD stay as they were. On 30 held-out
/// bench clips (README, Results): height alone at 3 / 4 / 5 Hz took Jitter 197 → 185 / 186 / 187,
/// the hips' rotation as well at 6 / 4 / 3 / 2 Hz → 175 / 170 / 168 / 166, with FootSkate 0.145
/// → 0.145–0.149 and joint speed 0.954 → 0.949–0.954 on those four. Below 4 Hz the gain is
/// small; at 4 Hz the filter moves the real clips' hips by 0.8° rms and their height by 0.2 cm
/// rms (the probe's section on real clips).
pub const TRUNK_HZ: f64 = 4.0;

/// Default cut-off of the legs' low-pass after the foot lock. The lock's two-bone IK makes the
/// legs swing under the hips, but its knee angle changes fastest where the leg is nearly
/// straight, so after every other cleanup the shins' jerk was 2.1× real's and the feet's 1.6×
/// (30 held-out clips, `examples/jitter_probe.rs`); without the lock both are at or under
/// real's. Filtered after the lock, the planted ankles move a little, which the lock's longer
/// ease ([`contact::EASE_S`]) more than gives back. On 30 held-out bench clips at `detail`'s
/// default tolerances (README, Results), 8 / 6 / 5 / 4 Hz took Jitter 148 → 145 / 136 / 130 /
/// 125, FootSkate 0.137 → 0.140 / 0.140 / 0.144 / 0.155 and joint speed 0.918 → 0.916 / 0.909 /
/// 0.901 / 0.884 × real; with the 0.4 s ease, 5 Hz gave 133, 0.096, 0.932. With the detail
/// gain to make up the speed, 4 Hz (see [`ROTATION_HZ`]).
pub const LEG_HZ: f64 = 4.0;

/// A low-pass cut-off as flags and settings spell it: 0 turns the low-pass off.
pub fn low_pass_cutoff(hz: f64) -> Option<f64> {
    (hz > 0.0).then_some(hz)
}

impl SamplerConfig {
    /// 50 DDIM steps, refinement every 5 steps: 10 refinement events, as the paper's N=100 of 1000.
    pub fn fast() -> SamplerConfig {
        SamplerConfig {
            kind: SamplerKind::Ddim,
            steps: 50,
            refine_every: 5,
            ground_fix: true,
            root_path_hz: Some(ROOT_PATH_HZ),
            rotation_hz: Some(ROTATION_HZ),
            trunk_hz: Some(TRUNK_HZ),
            foot_lock: true,
            leg_hz: Some(LEG_HZ),
            key_soften_hz: Some(key_shaping::KEY_SOFTEN_HZ),
            detail_gain: key_shaping::DETAIL_GAIN,
        }
    }
    /// The paper's sampler: 1000 DDPM steps, refinement every 100.
    pub fn paper() -> SamplerConfig {
        SamplerConfig { kind: SamplerKind::Ddpm, steps: 1000, refine_every: 100, ..SamplerConfig::fast() }
    }
    /// This sampler's kind, steps and interval with `other`'s ground fix and cleanup stages.
    pub fn with_cleanup_of(self, other: &SamplerConfig) -> SamplerConfig {
        SamplerConfig { kind: self.kind, steps: self.steps, refine_every: self.refine_every, ..*other }
    }
    /// The defaults of a sampler family.
    pub fn of_kind(kind: SamplerKind) -> SamplerConfig {
        match kind {
            SamplerKind::Ddim => SamplerConfig::fast(),
            SamplerKind::Ddpm => SamplerConfig::paper(),
        }
    }
    /// Denoising steps one window takes (DDPM runs the whole schedule of `timesteps`).
    pub fn steps_per_window(&self, timesteps: usize) -> usize {
        match self.kind {
            SamplerKind::Ddim => self.steps,
            SamplerKind::Ddpm => timesteps,
        }
    }
}

/// Result of sampling one window.
pub struct SampledWindow {
    /// Raw feature rows, `[valid * FEATURE_DIM]`, root relative to the window origin.
    pub features: Vec<f32>,
    /// The keys as refined at the last refinement event (raw rows), in key order.
    pub refined_keys: Vec<Vec<f32>>,
}

/// Distance added per frame away from the authored frame when matching a key (squared 6D units).
const TIE_BREAK: f32 = 1e-4;

/// U's search range around a key's authored frame: ±0.5 s at 20 fps (the paper's ±10 frames).
pub const SEARCH_FRAMES: i64 = 10;

/// Squared distance between a key and a frame on the key's posed joints (raw features).
pub fn key_distance(key: &ModelKey, row: &[f32]) -> f32 {
    (0..NUM_JOINTS).filter(|&j| key.posed[j]).flat_map(joint_dims).map(|d| (key.pose[d] - row[d]).powi(2)).sum()
}

/// The frame of `rows` within ±`SEARCH_FRAMES` of the key's authored frame that best matches it.
pub fn best_match(key: &ModelKey, rows: &[f32], valid: usize, search: i64) -> usize {
    let lo = (key.frame - search).max(0);
    let hi = (key.frame + search).min(valid as i64 - 1);
    let mut best = key.frame.clamp(0, valid as i64 - 1) as usize;
    let mut best_d = f32::MAX;
    for f in lo..=hi {
        // A tiny pull towards the authored frame settles near-ties (a held pose matches many frames).
        let d =
            key_distance(key, &rows[f as usize * FEATURE_DIM..(f as usize + 1) * FEATURE_DIM]) + TIE_BREAK * (f - key.frame).abs() as f32;
        let f = f as usize;
        if d < best_d {
            best_d = d;
            best = f;
        }
    }
    best
}

/// Where each key landed: for keys in authored order, the frames within ±`search` of each one
/// that best match them jointly under the constraint that the order is kept (strictly
/// increasing frames: two keys never land on one frame, a later key never before an earlier
/// one). Dynamic programming over each key's window, minimising the summed match distance.
pub fn retime(keys: &[ModelKey], rows: &[f32], valid: usize, search: i64) -> Vec<usize> {
    let last = valid as i64 - 1;
    let windows: Vec<(i64, i64)> = keys.iter().map(|k| ((k.frame - search).max(0), (k.frame + search).min(last).max(0))).collect();
    let cost = |i: usize, f: i64| {
        let k = &keys[i];
        key_distance(k, &rows[f as usize * FEATURE_DIM..(f as usize + 1) * FEATURE_DIM]) + TIE_BREAK * (f - k.frame).abs() as f32
    };
    // best[i][f - lo_i] = (total cost, previous frame) of keys 0..=i with key i at f.
    let mut best: Vec<Vec<(f32, i64)>> = Vec::with_capacity(keys.len());
    for i in 0..keys.len() {
        let (lo, hi) = windows[i];
        let row: Vec<(f32, i64)> = (lo..=hi)
            .map(|f| {
                let here = cost(i, f);
                if i == 0 {
                    return (here, -1);
                }
                let (plo, _) = windows[i - 1];
                best[i - 1]
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| plo + (*j as i64) < f)
                    .map(|(j, (c, _))| (c + here, plo + j as i64))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .unwrap_or((f32::INFINITY, -1))
            })
            .collect();
        best.push(row);
    }
    let mut out = vec![0usize; keys.len()];
    let Some(lastrow) = best.last() else { return out };
    let (lo, _) = windows[keys.len() - 1];
    let (mut j, _) = lastrow.iter().enumerate().min_by(|a, b| a.1 .0.total_cmp(&b.1 .0)).unwrap();
    let mut f = lo + j as i64;
    for i in (0..keys.len()).rev() {
        if !best[i][j].0.is_finite() {
            // No ordered assignment inside the windows (keys closer together than frames): authored frames.
            return keys.iter().map(|k| k.frame.clamp(0, last) as usize).collect();
        }
        out[i] = f as usize;
        let prev = best[i][j].1;
        if i > 0 {
            j = (prev - windows[i - 1].0) as usize;
            f = prev;
        }
    }
    out
}

/// Re-orthonormalises every 6D rotation of a raw feature row.
pub fn orthonormalize_row(row: &mut [f32]) {
    for j in 0..NUM_JOINTS {
        let o = features::rot_offset(j);
        let six: Vec<f64> = row[o..o + 6].iter().map(|v| *v as f64).collect();
        for (d, v) in mat_to_6d(&sixd_to_mat(&six)).iter().enumerate() {
            row[o + d] = *v as f32;
        }
    }
}

/// Lifts a pose whose lowest foot point is below the floor (y = 0) by moving the root up.
pub fn lift_out_of_ground(row: &mut [f32]) {
    let motion = features::from_features(row, 20.0, [0.0, 0.0]);
    let lowest = motion.world_points(0).iter().map(|p| p[1]).fold(f64::MAX, f64::min);
    if lowest < 0.0 {
        row[1] -= (lowest / 100.0) as f32;
    }
}

/// The condition X over `frames` frames: the keys linearly interpolated; over the carried
/// overlap of a long shot, a cross-fade from the previous window's frames to that interpolation.
pub fn build_condition(keys: &[(i64, Vec<f32>)], carried: &[(usize, Vec<f32>)], frames: usize) -> Vec<f32> {
    let all: Vec<(f64, &[f32])> = keys.iter().map(|(f, r)| (*f as f64, r.as_slice())).collect();
    let mut x = features::interpolate_keys(&all, frames);
    for (i, (f, row)) in carried.iter().enumerate() {
        let w = carry_weight(i, carried.len());
        for (d, v) in x[f * FEATURE_DIM..(f + 1) * FEATURE_DIM].iter_mut().enumerate() {
            *v = w * row[d] + (1.0 - w) * *v;
        }
    }
    x
}

/// Constraint refinement of every key from U's prediction (raw rows).
fn refine_keys(problem: &WindowProblem, current: &mut [Vec<f32>], u_pred: &[f32], running: bool, ground_fix: bool) {
    for (k, key) in problem.keys.iter().enumerate() {
        if key.frame < 0 || key.frame >= problem.valid as i64 {
            continue;
        }
        let star = best_match(key, u_pred, problem.valid, SEARCH_FRAMES);
        let proposal = &u_pred[star * FEATURE_DIM..(star + 1) * FEATURE_DIM];
        let c = tolerance_row(key);
        let base: Vec<f32> = if running { current[k].clone() } else { key.pose.clone() };
        let mut refined: Vec<f32> = (0..FEATURE_DIM).map(|d| c[d] * base[d] + (1.0 - c[d]) * proposal[d]).collect();
        orthonormalize_row(&mut refined);
        if ground_fix {
            lift_out_of_ground(&mut refined);
        }
        current[k] = refined;
    }
}

fn to_tensor(rows: &[f32], batch: usize, frames: usize) -> Result<Tensor> {
    Ok(Tensor::from_vec(rows.to_vec(), (batch, frames, FEATURE_DIM), &Device::Cpu)?)
}

fn normalized(norm: &Normalizer, rows: &[f32]) -> Vec<f32> {
    let mut v = rows.to_vec();
    norm.normalize(&mut v);
    v
}

fn raw(norm: &Normalizer, t: &Tensor) -> Result<Vec<f32>> {
    let mut v = t.flatten_all()?.to_vec1::<f32>()?;
    norm.denormalize(&mut v);
    Ok(v)
}

/// Samples one window. `frames` is the model window (padding beyond `problem.valid`).
/// `on_step` runs before every denoising step; returning `false` stops sampling with
/// [`Cancelled`].
pub fn sample_window(
    prior: &Prior,
    problem: &WindowProblem,
    method: MethodParams,
    sampler: &SamplerConfig,
    rng: &mut ChaCha8Rng,
    on_step: &mut dyn FnMut() -> bool,
) -> Result<SampledWindow> {
    let (model, sched, norm) = (&prior.model, &prior.schedule, &prior.normalizer);
    let frames = model.config().window_len;
    let mut refined: Vec<Vec<f32>> = problem.keys.iter().map(|k| k.pose.clone()).collect();
    let keyed =
        |refined: &[Vec<f32>]| -> Vec<(i64, Vec<f32>)> { problem.keys.iter().zip(refined).map(|(k, r)| (k.frame, r.clone())).collect() };
    let mut x_cond = to_tensor(&normalized(norm, &build_condition(&keyed(&refined), &problem.carried, frames)), 1, frames)?;
    let masks = baselines::KeyMasks::new(problem, frames, norm, method);
    let one = Tensor::new(&[1f32], &Device::Cpu)?;
    let zero = Tensor::new(&[0f32], &Device::Cpu)?;
    let both_keep = Tensor::new(&[1f32, 0.0], &Device::Cpu)?;
    // Exact constraints on x̂₀: CondMDI's key imputation, and a long shot's carried frames.
    let constrain = |x0: Tensor| -> Result<Tensor> {
        let x0 = if matches!(method, MethodParams::Inbetween) { masks.impose_keys(&x0)? } else { x0 };
        masks.impose_carried(&x0)
    };

    let mut denoise = |x_t: &Tensor, step: usize, t: usize| -> Result<Tensor> {
        if !on_step() {
            return Err(Cancelled.into());
        }
        let tt = Tensor::new(&[t as f32], &Device::Cpu)?;
        let x0 = match method {
            MethodParams::Refine { running } => {
                if step % sampler.refine_every == 0 {
                    let (r, u) = forward_r_and_u(model, x_t, &x_cond, t, &both_keep)?;
                    let u_raw = raw(norm, &u)?;
                    refine_keys(problem, &mut refined, &u_raw, running, sampler.ground_fix);
                    let x = build_condition(&keyed(&refined), &problem.carried, frames);
                    x_cond = to_tensor(&normalized(norm, &x), 1, frames)?;
                    r
                } else {
                    model.forward(x_t, &tt, Some(&x_cond), &one)?
                }
            }
            MethodParams::NoTolerance | MethodParams::Inbetween => model.forward(x_t, &tt, Some(&x_cond), &one)?,
            MethodParams::Blend | MethodParams::SoftMask { .. } => {
                let (r, u) = forward_r_and_u(model, x_t, &x_cond, t, &both_keep)?;
                masks.blend(&r, &u)?
            }
            MethodParams::Guidance { w } => masks.guided_x0(model, x_t, t, w, &zero)?,
            MethodParams::Prior => model.forward(x_t, &tt, None, &zero)?,
        };
        constrain(x0)
    };

    let x_start = diffusion::randn_tensor(rng, &[1, frames, FEATURE_DIM])?;
    let out = match sampler.kind {
        SamplerKind::Ddim => {
            let ts = diffusion::strided_timesteps(sched.timesteps(), sampler.steps);
            diffusion::ddim_sample(sched, x_start, &ts, 0.0, rng, &mut denoise)?
        }
        SamplerKind::Ddpm => diffusion::ddpm_sample(sched, x_start, sched.timesteps() - 1, rng, &mut denoise)?,
    };
    // Smoothed before the exact constraints, so imposed keys and carried frames stay exact.
    // U alone is not asked for X, so it has no residual over X. Every other method gets the
    // gain, so Table 1 compares them under one cleanup. Away from the keys blend's, soft-mask's
    // and guidance's x̂₀ is mostly U's, so there it scales U's departure from X.
    let out = low_pass_and_shape(&out, (!matches!(method, MethodParams::Prior)).then_some(&x_cond), problem, sampler)?;
    let out = if sampler.foot_lock { lock_feet_in_window(norm, &out, problem.valid, sampler)? } else { out };
    let out = constrain(out)?;
    let mut rows = raw(norm, &out)?;
    rows.truncate(problem.valid * FEATURE_DIM);
    for row in rows.chunks_mut(FEATURE_DIM) {
        orthonormalize_row(row);
    }
    Ok(SampledWindow { features: rows, refined_keys: refined })
}

/// The sampler's low-passes on feature rows [frames × FEATURE_DIM] at the model rate: the root's
/// x, z path at `root_path_hz`, every rotation at `rotation_hz`, then the root's height and the
/// hips' rotation at `trunk_hz`. 6D values are left for the caller to re-orthonormalise.
pub fn low_pass_rows(rows: &mut [f32], sampler: &SamplerConfig) {
    if let Some(hz) = sampler.root_path_hz {
        filter::low_pass(rows, FEATURE_DIM, &[0, 2], hz, MODEL_FPS);
    }
    if let Some(hz) = sampler.rotation_hz {
        let rotations: Vec<usize> = (ROOT_DIMS..FEATURE_DIM).collect();
        filter::low_pass(rows, FEATURE_DIM, &rotations, hz, MODEL_FPS);
    }
    if let Some(hz) = sampler.trunk_hz {
        let hips = features::rot_offset(0);
        let trunk: Vec<usize> = std::iter::once(1).chain(hips..hips + 6).collect();
        filter::low_pass(rows, FEATURE_DIM, &trunk, hz, MODEL_FPS);
    }
}

/// On the first `problem.valid` frames of the normalised window `x` [1, frames, dim], in one
/// pass: the sampler's low-passes ([`low_pass_rows`]), key softening, then the detail gain over
/// the condition `x_cond` when there is one ([`key_shaping`]). Normalisation is affine per
/// feature, so these are the same filters and blends as on raw values; rows are
/// re-orthonormalised later.
fn low_pass_and_shape(x: &Tensor, x_cond: Option<&Tensor>, problem: &WindowProblem, sampler: &SamplerConfig) -> Result<Tensor> {
    let (_, frames, dim) = x.dims3()?;
    let valid = problem.valid * dim;
    let mut rows = x.flatten_all()?.to_vec1::<f32>()?;
    low_pass_rows(&mut rows[..valid], sampler);
    if let Some(hz) = sampler.key_soften_hz {
        soften_keys(&mut rows[..valid], &key_nearness(problem, problem.valid), hz);
    }
    if let Some(x_cond) = x_cond.filter(|_| sampler.detail_gain != 1.0) {
        let x = x_cond.flatten_all()?.to_vec1::<f32>()?;
        amplify_detail(&mut rows[..valid], &x[..valid], &gain_fade(problem, problem.valid), sampler.detail_gain);
    }
    Ok(Tensor::from_vec(rows, (1, frames, dim), x.device())?)
}

/// [`lock_feet_and_smooth_legs`] on the first `valid` frames of the normalised window `x`
/// [1, frames, dim].
fn lock_feet_in_window(norm: &Normalizer, x: &Tensor, valid: usize, sampler: &SamplerConfig) -> Result<Tensor> {
    let frames = x.dim(1)?;
    let mut rows = raw(norm, x)?;
    lock_feet_and_smooth_legs(&mut rows[..valid * FEATURE_DIM], sampler);
    to_tensor(&normalized(norm, &rows), 1, frames)
}

/// The foot lock on raw feature rows [frames × FEATURE_DIM] at the model rate:
/// [`contact::lock_feet`], then the legs' rotations low-passed at `leg_hz`. As with
/// [`low_pass_rows`], 6D values are left for the caller to re-orthonormalise.
pub fn lock_feet_and_smooth_legs(rows: &mut [f32], sampler: &SamplerConfig) {
    // The lock is translation-invariant, so the rows' own origin serves.
    let mut motion = features::from_features(rows, MODEL_FPS, [0.0, 0.0]);
    contact::lock_feet(&mut motion);
    rows.copy_from_slice(&features::to_features(&motion, Some([0.0, 0.0])).0);
    if let Some(hz) = sampler.leg_hz {
        let legs: Vec<usize> = leg_joint_indices().into_iter().flat_map(joint_dims).collect();
        filter::low_pass(rows, FEATURE_DIM, &legs, hz, MODEL_FPS);
    }
}

/// R (with condition X) and U (null condition) on the same noisy motion, as one batch of two.
fn forward_r_and_u(model: &Denoiser, x_t: &Tensor, x_cond: &Tensor, t: usize, keep: &Tensor) -> Result<(Tensor, Tensor)> {
    let x2 = Tensor::cat(&[x_t, x_t], 0)?;
    let c2 = Tensor::cat(&[x_cond, x_cond], 0)?;
    let t2 = Tensor::new(&[t as f32, t as f32], &Device::Cpu)?;
    let out = model.forward(&x2, &t2, Some(&c2), keep)?;
    Ok((out.narrow(0, 0, 1)?, out.narrow(0, 1, 1)?))
}

/// Root planar dims are relative to the window origin; used by callers shifting windows.
pub fn shift_root(rows: &mut [f32], dx: f32, dz: f32) {
    for row in rows.chunks_mut(FEATURE_DIM) {
        row[0] += dx;
        row[2] += dz;
    }
}
