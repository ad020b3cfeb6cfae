//! The zero-phase low-pass the sampler runs on the root's path, its height, the hips' and every
//! joint's rotation and the legs' after the foot lock, and which feature columns each of the
//! sampler's low-passes touches.

use unblock::model::cleanup::Cleanup;
use unblock::model::refine::{lock_feet_and_smooth_legs, low_pass_rows};
use unblock::motion::features::{rot_offset, FEATURE_DIM};
use unblock::motion::filter::low_pass;
use unblock::motion::skeleton::{index_of, LEG_JOINTS, NUM_JOINTS};

const FPS: f64 = 20.0;

/// Two columns of `frames` rows: `f(t)` in column 0, `g(t)` in column 1.
fn rows(frames: usize, f: impl Fn(f64) -> f64, g: impl Fn(f64) -> f64) -> Vec<f32> {
    (0..frames).flat_map(|i| [f(i as f64 / FPS) as f32, g(i as f64 / FPS) as f32]).collect()
}

fn column(rows: &[f32], c: usize) -> Vec<f64> {
    rows.chunks(2).map(|r| r[c] as f64).collect()
}

fn jerk_rms(x: &[f64]) -> f64 {
    let d: Vec<f64> = x.windows(4).map(|w| w[3] - 3.0 * w[2] + 3.0 * w[1] - w[0]).collect();
    (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt()
}

#[test]
fn constants_and_straight_lines_pass_unchanged() {
    let mut r = rows(60, |_| 1.5, |t| 0.3 + 1.2 * t);
    let before = r.clone();
    low_pass(&mut r, 2, &[0, 1], 4.0, FPS);
    for (a, b) in r.iter().zip(&before) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
}

#[test]
fn slow_motion_keeps_its_amplitude_and_phase() {
    // 1 Hz: a slow sway of the pelvis path.
    let wave = |t: f64| (std::f64::consts::TAU * t).sin();
    let mut r = rows(60, wave, |_| 0.0);
    low_pass(&mut r, 2, &[0], 4.0, FPS);
    for (i, v) in column(&r, 0).iter().enumerate().skip(5).take(50) {
        let expected = wave(i as f64 / FPS);
        assert!((v - expected).abs() < 0.05, "frame {i}: {v} vs {expected}");
    }
}

/// A fixed pseudo-random sequence (xorshift), centred on 0, in [-0.5, 0.5).
fn noise_source() -> impl FnMut() -> f64 {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
}

#[test]
fn white_noise_loses_most_of_its_jerk_and_other_columns_are_untouched() {
    let mut noise = noise_source();
    let values: Vec<f64> = (0..200).map(|_| noise()).collect();
    let mut r: Vec<f32> = values.iter().flat_map(|&v| [v as f32, v as f32]).collect();
    low_pass(&mut r, 2, &[0], 4.0, FPS);
    let (filtered, untouched) = (column(&r, 0), column(&r, 1));
    assert!(jerk_rms(&filtered) * 10.0 < jerk_rms(&untouched), "{} vs {}", jerk_rms(&filtered), jerk_rms(&untouched));
    assert_eq!(untouched.iter().map(|v| *v as f32).collect::<Vec<_>>(), values.iter().map(|v| *v as f32).collect::<Vec<_>>());
}

#[test]
fn short_windows_and_cutoffs_past_nyquist_are_left_alone() {
    let mut r = rows(3, |t| t, |t| -t);
    let before = r.clone();
    low_pass(&mut r, 2, &[0, 1], 4.0, FPS);
    assert_eq!(r, before);
    let mut r = rows(30, |t| (t * 40.0).sin(), |_| 0.0);
    let before = r.clone();
    low_pass(&mut r, 2, &[0], 10.0, FPS);
    assert_eq!(r, before);
}

#[test]
fn each_sampler_low_pass_filters_its_own_columns() {
    let frames = 60;
    let mut noise = noise_source();
    let noisy: Vec<f32> = (0..frames * FEATURE_DIM).map(|_| noise() as f32).collect();
    let off = Cleanup { root_path_hz: None, rotation_hz: None, trunk_hz: None, ..Cleanup::default() };
    let hips = rot_offset(0);
    let cases: [(Cleanup, Vec<usize>); 3] = [
        (Cleanup { root_path_hz: Some(2.0), ..off }, vec![0, 2]),
        (Cleanup { trunk_hz: Some(4.0), ..off }, std::iter::once(1).chain(hips..hips + 6).collect()),
        (Cleanup { rotation_hz: Some(8.0), ..off }, (hips..FEATURE_DIM).collect()),
    ];
    for (cleanup, filtered) in cases {
        let mut rows = noisy.clone();
        low_pass_rows(&mut rows, &cleanup);
        // White noise at 20 fps: an 8 Hz cut-off takes 26–61 % of a 60-frame column's jerk off.
        assert_only_smoothed(&noisy, &rows, &filtered, 0.8, &format!("{cleanup:?}"));
    }
    // Nothing on: nothing changes.
    let mut rows = noisy.clone();
    low_pass_rows(&mut rows, &off);
    assert_eq!(rows, noisy);
}

#[test]
fn the_legs_low_pass_after_the_foot_lock_touches_only_the_legs() {
    // A standing body whose every joint trembles: identity rotations plus white noise.
    let frames = 60;
    let mut noise = noise_source();
    let mut trembling = vec![0f32; frames * FEATURE_DIM];
    for row in trembling.chunks_mut(FEATURE_DIM) {
        row[1] = 0.9;
        for j in 0..NUM_JOINTS {
            let o = rot_offset(j);
            for (d, identity) in [1.0, 0.0, 0.0, 0.0, 1.0, 0.0].iter().enumerate() {
                row[o + d] = identity + 0.05 * noise() as f32;
            }
        }
    }
    let locked_only = Cleanup { leg_hz: None, ..Cleanup::default() };
    let smoothed = Cleanup { leg_hz: Some(5.0), ..Cleanup::default() };
    let (mut a, mut b) = (trembling.clone(), trembling.clone());
    lock_feet_and_smooth_legs(&mut a, &locked_only);
    lock_feet_and_smooth_legs(&mut b, &smoothed);
    let legs: Vec<usize> = LEG_JOINTS.iter().flat_map(|n| rot_offset(index_of(n).unwrap())..rot_offset(index_of(n).unwrap()) + 6).collect();
    assert_only_smoothed(&a, &b, &legs, 0.5, "the legs' low-pass");
}

/// Columns in `smoothed` kept under `ratio` of their jerk from `before` to `after`; every other
/// column is unchanged.
fn assert_only_smoothed(before: &[f32], after: &[f32], smoothed: &[usize], ratio: f64, what: &str) {
    for c in 0..FEATURE_DIM {
        let (b, a) = (feature_column(before, c), feature_column(after, c));
        if smoothed.contains(&c) {
            assert!(jerk_rms(&a) < ratio * jerk_rms(&b), "{what}: column {c} kept its noise");
        } else {
            assert_eq!(b, a, "{what}: column {c} was changed");
        }
    }
}

fn feature_column(rows: &[f32], c: usize) -> Vec<f64> {
    rows.chunks(FEATURE_DIM).map(|r| r[c] as f64).collect()
}
