//! Two cleanup stages that work against the keys and the condition X, after the sampler's
//! low-passes and before the foot lock:
//! - **key softening**: X is the keys linearly interpolated, so its velocity jumps at every key
//!   frame, and R's output keeps part of that kink. The jitter probe put the jerk at the key
//!   frames at 1.7× real's, and at 1.1× five frames or more away. Near each key the output is
//!   blended towards a low-passed copy of itself, by a Gaussian of the distance to the key. On
//!   the key frame itself the weight is 1, so the key pose becomes its own low-pass.
//! - **detail gain**: the output is too still. The network predicts a residual over its base
//!   (X for R), so an under-confident prediction falls back towards X's straight lines. The
//!   denoiser probe's x̂₀ keeps 0.91 of the real motion's energy at t = 50 and 0.86 at t = 200,
//!   and in locomotion the sampled upper body moves at about half real speed. So the slow part
//!   (below [`DETAIL_BAND_HZ`]) of the residual over X, which is the motion R adds between the
//!   keys, is scaled by the gain. The gain fades out near the keys, so it leaves the keys where
//!   refinement put them. The hips' world rotation is left alone, because its residual turns
//!   and tilts the whole body. The legs are left alone too, with or without the foot lock: the
//!   lock drives them from the feet, and without it scaled legs would slide the feet.
//!
//! Both work on normalised feature rows. Normalisation is affine per feature, so blends and
//! residuals are the same as on raw values.

use crate::model::window::{carry_weight, joint_dims, WindowProblem};
use crate::motion::features::{FEATURE_DIM, MODEL_FPS, ROOT_DIMS};
use crate::motion::filter;
use crate::motion::skeleton::{leg_joint_indices, NUM_JOINTS};

/// Width (σ, model frames) of the neighbourhood of a key that both stages use: the softening's
/// weight is `exp(−d² / 2σ²)` at `d` frames from the nearest key, and the gain's is one minus
/// that. At 2.5 frames (0.125 s) the weight is 0.73 two frames out, 0.49 three out and
/// 0.14 five out. On 30 held-out bench clips, softening alone at 4 Hz with σ = 1.5 took Jitter
/// 133 → 123 and joint speed 0.932 → 0.916; σ = 2.5 took them to 120 and 0.912 (README,
/// Results). On those 30 clips, with the gain still on the hips' rotation, gain 1.5 without the
/// fade at the keys put the posed joints' key error at 8.1 cm; with the fade, 6.6 cm.
pub const KEY_NEIGHBOURHOOD_FRAMES: f64 = 2.5;

/// Default cut-off of the low-passed copy that key softening blends towards. On all 100 bench
/// clips with gain 1.5 (then still on the hips' rotation), rotations at 6 Hz and legs at 4 Hz,
/// 4 Hz gave Jitter 134, joint speed 0.932 × real and PS-FD 0.95; 3 Hz gave 131, 0.923 and 1.00.
/// With the gain off the hips, 4 Hz gives 123, 0.928 and 0.95.
pub const KEY_SOFTEN_HZ: f64 = 4.0;

/// Default detail gain: the factor on the slow part of R's residual over X (1: as R made it).
/// On all 100 bench clips at `detail`'s default tolerances of the time (unposed 0.5; README,
/// Results), rotations 6 Hz
/// and legs 4 Hz, gains 1.3 / 1.5 / 1.7 / 2.0 gave:
/// - joint speed 0.895 / 0.928 / 0.962 / 1.02 × real;
/// - Jitter 121 / 123 / 125 / 130 (target 127);
/// - PS-FD 1.03 / 0.95 / 0.89 / 0.85.
///
/// Without the gain or the softening (rotations 8 Hz, legs 5 Hz) they were 0.888, 144 and 1.05.
/// 1.5 is the smallest gain with a margin on the speed target, and it keeps one on the jitter
/// target. At unposed 0.3, the default since, it gives 0.911 × real on the 100 clips (Jitter
/// 119) and 0.927 on all 388 held-out windows (122). The gain scales the residual, not the motion. Dance clips that R already moves at
/// real speed come out at 1.05 × real, and locomotion at 0.84.
///
/// Chosen again on the validation split (issue 26, `bench/val/`) for the model trained on the
/// performer-and-session split, which moves at 1.36 × real joint speed at 1.5: 1 gave 1.23 and
/// 0.7 (with rotations at 4 Hz) 1.15, with PS-FD 0.985 → 0.824 → 0.811 and FID 28.1–28.4
/// throughout; so 0.7, which damps R's slow residual rather than amplifying it.
///
/// Chosen a third time (`bench/val/sweep3.sh`) for the 20,000-step model, with the root's path at
/// 1 Hz and the end keys pinned on every step: 0.7 and 1 gave joint speed 0.85 / 0.91 × real in
/// dance/martial, 1.04 / 1.10 in locomotion and 1.45 / 1.53 in "other", with PS-FD 0.618 / 0.619
/// and FID 19.3 / 19.1; so 1 (the motion as R made it), which puts two classes in 0.9–1.1.
pub const DETAIL_GAIN: f32 = 1.0;

/// The largest detail gain a request or a sidecar may ask for. This is a bound, not a measured
/// optimum: the bench measured gains up to 2 (README, Results). 3 leaves room to experiment and
/// still refuses a typo such as 15.
pub const MAX_DETAIL_GAIN: f32 = 3.0;

/// Whether `gain` is a detail gain a request or a sidecar may ask for: finite, in [0,
/// [`MAX_DETAIL_GAIN`]].
pub fn is_allowed_detail_gain(gain: f64) -> bool {
    gain.is_finite() && (0.0..=MAX_DETAIL_GAIN as f64).contains(&gain)
}

/// Cut-off of the residual's low-pass before the gain. Only the slow residual is amplified,
/// because the fast part is mostly the noise the low-passes take out. On 30 clips at gain 1.3,
/// before key softening was added, the whole residual gave Jitter 149 and its 3 Hz part 140,
/// both at 1.0 × real joint speed.
pub const DETAIL_BAND_HZ: f64 = 3.0;

/// Per frame of `frames`, how near it is to an authored key of `problem`: 1 on a key frame,
/// `exp(−d² / 2σ²)` at `d` frames from the nearest key ([`KEY_NEIGHBOURHOOD_FRAMES`]; keys
/// outside the window count too), 0 when `problem.keys` is empty.
pub fn key_nearness(problem: &WindowProblem, frames: usize) -> Vec<f32> {
    let sigma = KEY_NEIGHBOURHOOD_FRAMES;
    (0..frames as i64)
        .map(|f| {
            let d = problem.keys.iter().map(|k| (f - k.frame).abs()).min();
            d.map_or(0.0, |d| (-((d * d) as f64) / (2.0 * sigma * sigma)).exp() as f32)
        })
        .collect()
}

/// Per frame of `frames`, how far the detail gain is faded out: [`key_nearness`], and on a long
/// shot's carried frames at least the previous window's weight there ([`carry_weight`]). There X
/// is mostly the previous window's output, so the residual is the two windows' disagreement,
/// not detail.
pub fn gain_fade(problem: &WindowProblem, frames: usize) -> Vec<f32> {
    let mut fade = key_nearness(problem, frames);
    for (i, (f, _)) in problem.carried.iter().enumerate() {
        if let Some(w) = fade.get_mut(*f) {
            *w = w.max(carry_weight(i, problem.carried.len()));
        }
    }
    fade
}

/// Key softening on feature rows [frames × FEATURE_DIM]. The root's height and every rotation
/// are blended towards their own `cutoff_hz` low-pass by `nearness` (one weight per frame). The
/// root's x, z path is left to its own low-pass.
pub fn soften_keys(rows: &mut [f32], nearness: &[f32], cutoff_hz: f64) {
    let columns: Vec<usize> = std::iter::once(1).chain(ROOT_DIMS..FEATURE_DIM).collect();
    let mut smooth = rows.to_vec();
    filter::low_pass(&mut smooth, FEATURE_DIM, &columns, cutoff_hz, MODEL_FPS);
    for ((row, smooth), &w) in rows.chunks_mut(FEATURE_DIM).zip(smooth.chunks(FEATURE_DIM)).zip(nearness) {
        for &c in &columns {
            row[c] += w * (smooth[c] - row[c]);
        }
    }
}

/// The columns the detail gain scales: every joint rotation but the hips' (world) and the legs'.
/// With the hips scaled as well, the turn sample's Jitter was 477, against 258 without them and
/// 271 before this session's stages. On the 100 bench clips it was 134 against 123.
pub fn detail_columns() -> Vec<usize> {
    let legs = leg_joint_indices();
    (1..NUM_JOINTS).filter(|j| !legs.contains(j)).flat_map(joint_dims).collect()
}

/// The detail gain on feature rows [frames × FEATURE_DIM] over the condition `x` (rows of the
/// same shape). On [`detail_columns`], the part of `rows − x` below [`DETAIL_BAND_HZ`] is scaled
/// by `1 + (gain − 1)(1 − fade)`, with one `fade` per frame ([`gain_fade`]). 6D values are left
/// for the caller to re-orthonormalise.
pub fn amplify_detail(rows: &mut [f32], x: &[f32], fade: &[f32], gain: f32) {
    if gain == 1.0 {
        return;
    }
    let columns = detail_columns();
    let mut residual: Vec<f32> = rows.iter().zip(x).map(|(y, x)| y - x).collect();
    filter::low_pass(&mut residual, FEATURE_DIM, &columns, DETAIL_BAND_HZ, MODEL_FPS);
    for ((row, residual), &fade) in rows.chunks_mut(FEATURE_DIM).zip(residual.chunks(FEATURE_DIM)).zip(fade) {
        let extra = (gain - 1.0) * (1.0 - fade);
        for &c in &columns {
            row[c] += extra * residual[c];
        }
    }
}
