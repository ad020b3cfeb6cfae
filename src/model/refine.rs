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
//! R and U are one network (U = the learned null condition; when both run they share one batch),
//! or two when the model folder holds a separate U ([`Prior::forward_r_and_u`]).
//!
//! Shot ends: only inner keys are retimed. The shot's first and last keys search U's prediction
//! at their own frame only, and the sampled window is eased onto them there ([`pin_end_keys`]),
//! so a shot starts and ends on its keys; `retime_ends` restores the free search.

use anyhow::Result;
use candle_core::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use crate::model::baselines;
use crate::model::cleanup::Cleanup;
use crate::model::diffusion;
use crate::model::key_shaping::{amplify_detail, gain_fade, key_nearness, soften_keys};
pub use crate::model::window::{carry_weight, joint_dims, posed_channels, tolerance_row, MethodParams, ModelKey, WindowProblem};
use crate::model::{Cancelled, Prior};
use crate::motion::features::{self, Normalizer, FEATURE_DIM, MODEL_FPS, ROOT_DIMS};
use crate::motion::kinematics::{axis_rotation, mat_mul, mat_to_6d, sixd_to_mat, Mat3};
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
    /// U's search range for f_k* around each key, in model frames (the paper's ±10).
    pub search_frames: i64,
    /// Lift refined keys whose feet go below the floor.
    pub ground_fix: bool,
    /// Let the shot's first and last keys move in time as inner keys do (off: they stay on
    /// their authored frames).
    pub retime_ends: bool,
    /// The stages run on each sampled window after denoising.
    pub cleanup: Cleanup,
}

/// A sampler as reports and benchmarks show it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SamplerSummary {
    pub kind: String,
    /// Denoising steps actually run (DDPM: every timestep of the schedule).
    pub steps: usize,
    pub refine_every: usize,
    #[serde(default = "default_search_frames")]
    pub search_frames: i64,
    pub ground_fix: bool,
    /// False in reports written before shot ends were pinned (they retimed them).
    #[serde(default)]
    pub retime_ends: bool,
    /// Its fields sit beside the others, as in reports written before they were grouped.
    #[serde(flatten)]
    pub cleanup: Cleanup,
}

impl Default for SamplerSummary {
    /// Nothing run: no steps, every cleanup stage off.
    fn default() -> Self {
        SamplerSummary {
            kind: String::new(),
            steps: 0,
            refine_every: 0,
            search_frames: SEARCH_FRAMES,
            ground_fix: false,
            retime_ends: false,
            cleanup: Cleanup::OFF,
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
            search_frames: sampler.search_frames,
            ground_fix: sampler.ground_fix,
            retime_ends: sampler.retime_ends,
            cleanup: sampler.cleanup,
        }
    }

    /// One line, e.g. "ddim 50 steps, refine every 5, ground fix on, root path 1 Hz, rotations
    /// 4 Hz, trunk 4 Hz, keys softened 4 Hz, detail gain 1, foot lock on, legs 4 Hz".
    pub fn describe(&self) -> String {
        let ground_fix = if self.ground_fix { "on" } else { "off" };
        let ends = if self.retime_ends { ", shot ends retimed" } else { "" };
        let search = if self.search_frames != SEARCH_FRAMES { format!(", search ±{}", self.search_frames) } else { String::new() };
        format!(
            "{} {} steps, refine every {}{search}, ground fix {ground_fix}{ends}, {}",
            self.kind,
            self.steps,
            self.refine_every,
            self.cleanup.describe()
        )
    }
}

impl SamplerConfig {
    /// 50 DDIM steps, refinement every 5 steps: 10 refinement events, as the paper's N=100 of 1000.
    pub fn fast() -> SamplerConfig {
        SamplerConfig {
            kind: SamplerKind::Ddim,
            steps: 50,
            refine_every: 5,
            search_frames: SEARCH_FRAMES,
            ground_fix: true,
            retime_ends: false,
            cleanup: Cleanup::default(),
        }
    }
    /// The paper's sampler: 1000 DDPM steps, refinement every 100.
    pub fn paper() -> SamplerConfig {
        SamplerConfig { kind: SamplerKind::Ddpm, steps: 1000, refine_every: 100, ..SamplerConfig::fast() }
    }
    /// This sampler's kind, steps and interval with `other`'s ground fix, shot ends and cleanup stages.
    pub fn with_cleanup_of(self, other: &SamplerConfig) -> SamplerConfig {
        SamplerConfig { ground_fix: other.ground_fix, retime_ends: other.retime_ends, cleanup: other.cleanup, ..self }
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

fn default_search_frames() -> i64 {
    SEARCH_FRAMES
}

/// Squared distance between a key and a frame on the key's posed joints (raw features).
pub fn key_distance(key: &ModelKey, row: &[f32]) -> f32 {
    (0..NUM_JOINTS).filter(|&j| key.posed[j]).flat_map(joint_dims).map(|d| (key.pose[d] - row[d]).powi(2)).sum()
}

/// The frames within ±`search` of the key's authored frame, inside the `valid` ones.
fn search_range(key: &ModelKey, valid: usize, search: i64) -> std::ops::RangeInclusive<i64> {
    (key.frame - search).max(0)..=(key.frame + search).min(valid as i64 - 1)
}

/// The frame of `rows` within ±`SEARCH_FRAMES` of the key's authored frame that best matches it.
pub fn best_match(key: &ModelKey, rows: &[f32], valid: usize, search: i64) -> usize {
    let mut best = key.frame.clamp(0, valid as i64 - 1) as usize;
    let mut best_d = f32::MAX;
    for f in search_range(key, valid, search) {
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
/// Unless `retime_ends`, the first and last keys stay on their authored frames (the sampler
/// pins them there, [`pin_end_keys`]).
pub fn retime(keys: &[ModelKey], rows: &[f32], valid: usize, search: i64, retime_ends: bool) -> Vec<usize> {
    let last = valid as i64 - 1;
    let is_end = |i: usize| !retime_ends && (i == 0 || i + 1 == keys.len());
    let windows: Vec<(i64, i64)> = keys
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let reach = if is_end(i) { 0 } else { search };
            ((k.frame - reach).max(0).min(last.max(0)), (k.frame + reach).min(last).max(0))
        })
        .collect();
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

/// The keys of `problem` that are the shot's first or last key and fall inside this window
/// (a long shot's windows each hold every key, at window-relative frames).
pub fn end_keys(problem: &WindowProblem) -> Vec<usize> {
    let n = problem.keys.len();
    let inside = |k: usize| (0..problem.valid as i64).contains(&problem.keys[k].frame);
    let mut ends: Vec<usize> = [0, n.saturating_sub(1)].into_iter().filter(|&k| k < n && inside(k)).collect();
    ends.dedup();
    ends
}

/// Frames over which a pinned end key's correction fades out: 1 s at the model rate, or less
/// where the shot's other end key is nearer (its frame keeps its own pin). On the validation
/// split (issue 26, `bench/val/sweep3.sh`), with the pins on every step's x̂₀ and the root's path
/// at 1 Hz, 20 frames against 10 took Jitter 1.03 → 0.95 × real, FootSkate 0.72 → 0.57 × and
/// PS-FD 0.656 → 0.618.
pub const PIN_EASE_FRAMES: usize = 20;

/// Eases raw rows [frames × FEATURE_DIM] onto each pinned key: at the key's frame the root takes
/// the key's authored values and the key's posed joints its refined ones (`refined`; the refined
/// key's ground-fix lift would raise the hips off their keyed height, and the output's own ground
/// fix bends the knees instead), and the correction fades to 0 over [`PIN_EASE_FRAMES`] on either
/// side (a raised cosine), so the motion's own detail is kept. The sampler pins every step's x̂₀
/// as well as the finished window, so the motion is built up to the ends, not pulled onto them.
/// 6D values are left for the caller to re-orthonormalise.
pub fn pin_end_keys(rows: &mut [f32], valid: usize, pins: &[(&ModelKey, &[f32])]) {
    for (key, refined) in pins {
        let f = key.frame as usize;
        let nearest_other = pins.iter().map(|(other, _)| other.frame.abs_diff(key.frame) as usize).filter(|&d| d > 0).min();
        let ease = nearest_other.map_or(PIN_EASE_FRAMES, |d| d.min(PIN_EASE_FRAMES));
        let target = |d: usize| if d < ROOT_DIMS { key.pose[d] } else { refined[d] };
        let dims: Vec<usize> = (0..ROOT_DIMS).chain((0..NUM_JOINTS).filter(|&j| key.posed[j]).flat_map(joint_dims)).collect();
        let delta: Vec<f32> = dims.iter().map(|&d| target(d) - rows[f * FEATURE_DIM + d]).collect();
        let lo = f.saturating_sub(ease);
        let hi = (f + ease).min(valid.saturating_sub(1));
        for g in lo..=hi {
            let x = (g as f32 - f as f32).abs() / ease as f32;
            let w = 0.5 * (1.0 + (std::f32::consts::PI * x).cos());
            for (&d, dv) in dims.iter().zip(&delta) {
                rows[g * FEATURE_DIM + d] += w * dv;
            }
        }
    }
}

/// Heading (radians about the vertical) of a world rotation: where its local forward axis (+z)
/// points on the floor, or its local +x turned back a quarter when the forward axis is near
/// vertical (a body lying or bent double).
fn heading(m: &Mat3) -> f64 {
    let (fx, fz) = (m[0][2], m[2][2]);
    if fx.hypot(fz) > 0.2 {
        fx.atan2(fz)
    } else {
        m[0][0].atan2(m[2][0]) - std::f64::consts::FRAC_PI_2
    }
}

/// U's predicted frame `row` put in the place of the key `base` (raw rows). U is unconditioned
/// and trained on windows turned to every heading, so where its root stands on the floor and
/// which way its hips face are arbitrary: blended in, they would move and turn the key by a
/// share of a random offset. They take the key's own; U gives the height, the hips' tilt and
/// every joint below them.
pub fn proposal_in_place_of(base: &[f32], row: &[f32]) -> Vec<f32> {
    let mut out = row.to_vec();
    out[0] = base[0];
    out[2] = base[2];
    let hips = features::rot_offset(0);
    let six = |r: &[f32]| -> Vec<f64> { r[hips..hips + 6].iter().map(|&v| v as f64).collect() };
    let (key_rot, u_rot) = (sixd_to_mat(&six(base)), sixd_to_mat(&six(row)));
    let turn = axis_rotation(1, (heading(&key_rot) - heading(&u_rot)).to_degrees());
    for (d, v) in mat_to_6d(&mat_mul(&turn, &u_rot)).iter().enumerate() {
        out[hips + d] = *v as f32;
    }
    out
}

/// [`pin_end_keys`] on a normalised window [1 × frames × FEATURE_DIM]: the keys `pinned` of
/// `problem`, at their `refined` rows.
fn pin_end_keys_normalized(
    norm: &Normalizer,
    x: &Tensor,
    problem: &WindowProblem,
    refined: &[Vec<f32>],
    pinned: &[usize],
) -> Result<Tensor> {
    if pinned.is_empty() {
        return Ok(x.clone());
    }
    let mut rows = raw(norm, x)?;
    let pins: Vec<(&ModelKey, &[f32])> = pinned.iter().map(|&k| (&problem.keys[k], refined[k].as_slice())).collect();
    pin_end_keys(&mut rows, problem.valid, &pins);
    to_tensor(&normalized(norm, &rows), 1, x.dim(1)?)
}

/// Constraint refinement of every key from U's prediction (raw rows), each of U's frames put in
/// the key's place first ([`proposal_in_place_of`]). Keys in `pinned` take U's proposal at their
/// own frame (no search).
fn refine_keys(
    problem: &WindowProblem,
    current: &mut [Vec<f32>],
    u_pred: &[f32],
    running: bool,
    sampler: &SamplerConfig,
    pinned: &[usize],
) {
    for (k, key) in problem.keys.iter().enumerate() {
        if key.frame < 0 || key.frame >= problem.valid as i64 {
            continue;
        }
        let search = if pinned.contains(&k) { 0 } else { sampler.search_frames };
        let base: Vec<f32> = if running { current[k].clone() } else { key.pose.clone() };
        // Only the frames the search reaches are put in the key's place.
        let mut in_place = u_pred.to_vec();
        for f in search_range(key, problem.valid, search).map(|f| f as usize) {
            let row = f * FEATURE_DIM..(f + 1) * FEATURE_DIM;
            in_place[row.clone()].copy_from_slice(&proposal_in_place_of(&base, &u_pred[row]));
        }
        let star = best_match(key, &in_place, problem.valid, search);
        let proposal = &in_place[star * FEATURE_DIM..(star + 1) * FEATURE_DIM];
        let c = tolerance_row(key);
        let mut refined: Vec<f32> = (0..FEATURE_DIM).map(|d| c[d] * base[d] + (1.0 - c[d]) * proposal[d]).collect();
        orthonormalize_row(&mut refined);
        if sampler.ground_fix {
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
    let pinned = if sampler.retime_ends { Vec::new() } else { end_keys(problem) };
    let keyed =
        |refined: &[Vec<f32>]| -> Vec<(i64, Vec<f32>)> { problem.keys.iter().zip(refined).map(|(k, r)| (k.frame, r.clone())).collect() };
    let mut x_cond = to_tensor(&normalized(norm, &build_condition(&keyed(&refined), &problem.carried, frames)), 1, frames)?;
    // What R reads: X, and the posed channels if the model has them (they do not change).
    let posed = if model.config().posed_dim > 0 {
        let keys: Vec<(f64, [bool; NUM_JOINTS])> = problem.keys.iter().map(|k| (k.frame as f64, k.posed)).collect();
        let carried: Vec<usize> = problem.carried.iter().map(|(f, _)| *f).collect();
        Some(Tensor::from_vec(posed_channels(&keys, &carried, frames), (1, frames, NUM_JOINTS), &Device::Cpu)?)
    } else {
        None
    };
    let mut r_cond = model.condition(&x_cond, posed.as_ref())?;
    let masks = baselines::KeyMasks::new(problem, frames, norm, method);
    let one = Tensor::new(&[1f32], &Device::Cpu)?;
    let zero = Tensor::new(&[0f32], &Device::Cpu)?;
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
                    let (r, u) = prior.forward_r_and_u(x_t, &r_cond, t)?;
                    let u_raw = raw(norm, &u)?;
                    refine_keys(problem, &mut refined, &u_raw, running, sampler, &pinned);
                    let x = build_condition(&keyed(&refined), &problem.carried, frames);
                    x_cond = to_tensor(&normalized(norm, &x), 1, frames)?;
                    r_cond = model.condition(&x_cond, posed.as_ref())?;
                    r
                } else {
                    model.forward(x_t, &tt, Some(&r_cond), &one)?
                }
            }
            MethodParams::NoTolerance | MethodParams::Inbetween => model.forward(x_t, &tt, Some(&r_cond), &one)?,
            MethodParams::Blend | MethodParams::SoftMask { .. } => {
                let (r, u) = prior.forward_r_and_u(x_t, &r_cond, t)?;
                masks.blend(&r, &u)?
            }
            MethodParams::Guidance { w } => masks.guided_x0(prior.unconditioned_network(), x_t, t, w, &zero)?,
            MethodParams::Prior => prior.forward_unconditioned(x_t, t)?,
        };
        // The shot starts and ends on its end keys: imposed on every step's x̂₀, so the denoiser
        // builds its motion up to them rather than a pin pulling the finished motion there.
        constrain(pin_end_keys_normalized(norm, &x0, problem, &refined, &pinned)?)
    };

    let x_start = diffusion::randn_tensor(rng, &[1, frames, FEATURE_DIM])?;
    let out = match sampler.kind {
        SamplerKind::Ddim => {
            let ts = diffusion::strided_timesteps(sched.timesteps(), sampler.steps);
            diffusion::ddim_sample(sched, x_start, &ts, 0.0, rng, &mut denoise)?
        }
        SamplerKind::Ddpm => diffusion::ddpm_sample(sched, x_start, sched.timesteps() - 1, rng, &mut denoise)?,
    };
    // Both samplers' last output is their last x̂₀, already pinned, so this pin changes the rows
    // only by the normalisation's round trip (float rounding, which the foot lock's thresholds
    // can tip: validation Jitter 0.99 × real with it, 1.00 without). It stays so that the
    // reported tables (bench/table1.md, bench/val/defaults.md) are this binary's to the bit.
    let out = pin_end_keys_normalized(norm, &out, problem, &refined, &pinned)?;
    // Smoothed before the exact constraints, so imposed keys and carried frames stay exact.
    // U alone is not asked for X, so it has no residual over X. Every other method gets the
    // gain, so Table 1 compares them under one cleanup. Away from the keys blend's, soft-mask's
    // and guidance's x̂₀ is mostly U's, so there it scales U's departure from X.
    let out = low_pass_and_shape(&out, (!matches!(method, MethodParams::Prior)).then_some(&x_cond), problem, &sampler.cleanup)?;
    let out = if sampler.cleanup.foot_lock { lock_feet_in_window(norm, &out, problem.valid, &sampler.cleanup)? } else { out };
    // Pinned again after the cleanup, which takes up only what the cleanup moved.
    let out = pin_end_keys_normalized(norm, &constrain(out)?, problem, &refined, &pinned)?;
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
pub fn low_pass_rows(rows: &mut [f32], cleanup: &Cleanup) {
    if let Some(hz) = cleanup.root_path_hz {
        filter::low_pass(rows, FEATURE_DIM, &[0, 2], hz, MODEL_FPS);
    }
    if let Some(hz) = cleanup.rotation_hz {
        let rotations: Vec<usize> = (ROOT_DIMS..FEATURE_DIM).collect();
        filter::low_pass(rows, FEATURE_DIM, &rotations, hz, MODEL_FPS);
    }
    if let Some(hz) = cleanup.trunk_hz {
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
fn low_pass_and_shape(x: &Tensor, x_cond: Option<&Tensor>, problem: &WindowProblem, cleanup: &Cleanup) -> Result<Tensor> {
    let (_, frames, dim) = x.dims3()?;
    let valid = problem.valid * dim;
    let mut rows = x.flatten_all()?.to_vec1::<f32>()?;
    low_pass_rows(&mut rows[..valid], cleanup);
    if let Some(hz) = cleanup.key_soften_hz {
        soften_keys(&mut rows[..valid], &key_nearness(problem, problem.valid), hz);
    }
    if let Some(x_cond) = x_cond.filter(|_| cleanup.detail_gain != 1.0) {
        let x = x_cond.flatten_all()?.to_vec1::<f32>()?;
        amplify_detail(&mut rows[..valid], &x[..valid], &gain_fade(problem, problem.valid), cleanup.detail_gain);
    }
    Ok(Tensor::from_vec(rows, (1, frames, dim), x.device())?)
}

/// [`lock_feet_and_smooth_legs`] on the first `valid` frames of the normalised window `x`
/// [1, frames, dim].
fn lock_feet_in_window(norm: &Normalizer, x: &Tensor, valid: usize, cleanup: &Cleanup) -> Result<Tensor> {
    let frames = x.dim(1)?;
    let mut rows = raw(norm, x)?;
    lock_feet_and_smooth_legs(&mut rows[..valid * FEATURE_DIM], cleanup);
    to_tensor(&normalized(norm, &rows), 1, frames)
}

/// The foot lock on raw feature rows [frames × FEATURE_DIM] at the model rate:
/// [`contact::lock_feet`], then the legs' rotations low-passed at `leg_hz`. As with
/// [`low_pass_rows`], 6D values are left for the caller to re-orthonormalise.
pub fn lock_feet_and_smooth_legs(rows: &mut [f32], cleanup: &Cleanup) {
    // The lock is translation-invariant, so the rows' own origin serves.
    let mut motion = features::from_features(rows, MODEL_FPS, [0.0, 0.0]);
    contact::lock_feet(&mut motion);
    rows.copy_from_slice(&features::to_features(&motion, Some([0.0, 0.0])).0);
    if let Some(hz) = cleanup.leg_hz {
        let legs: Vec<usize> = leg_joint_indices().into_iter().flat_map(joint_dims).collect();
        filter::low_pass(rows, FEATURE_DIM, &legs, hz, MODEL_FPS);
    }
}

/// Root planar dims are relative to the window origin; used by callers shifting windows.
pub fn shift_root(rows: &mut [f32], dx: f32, dz: f32) {
    for row in rows.chunks_mut(FEATURE_DIM) {
        row[0] += dx;
        row[2] += dz;
    }
}
