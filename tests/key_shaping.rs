//! Key softening and the detail gain (`model::key_shaping`): where each acts, on which columns
//! and by how much.

use unblock::model::key_shaping::{amplify_detail, detail_columns, gain_fade, key_nearness, soften_keys, DETAIL_BAND_HZ};
use unblock::model::refine::{ModelKey, WindowProblem};
use unblock::motion::features::{rot_offset, FEATURE_DIM, MODEL_FPS};
use unblock::motion::skeleton::{index_of, LEG_JOINTS, NUM_JOINTS};

const FRAMES: usize = 60;

fn problem(key_frames: &[i64]) -> WindowProblem {
    let keys = key_frames
        .iter()
        .map(|&frame| ModelKey { frame, pose: vec![0.0; FEATURE_DIM], tolerance: [1.0; NUM_JOINTS], posed: [true; NUM_JOINTS] })
        .collect();
    WindowProblem { valid: FRAMES, keys, carried: Vec::new() }
}

/// Rows whose every column is `f(frame)`.
fn rows_of(f: impl Fn(usize) -> f32) -> Vec<f32> {
    (0..FRAMES).flat_map(|i| std::iter::repeat_n(f(i), FEATURE_DIM)).collect()
}

fn at(rows: &[f32], frame: usize, column: usize) -> f32 {
    rows[frame * FEATURE_DIM + column]
}

#[test]
fn nearness_is_one_on_a_key_falls_with_distance_and_is_zero_without_keys() {
    let near = key_nearness(&problem(&[10, 40]), FRAMES);
    assert_eq!((near[10], near[40]), (1.0, 1.0));
    assert!(near[11] < 1.0 && near[12] < near[11] && near[15] < 0.2 && near[25] < 1e-6, "{near:?}");
    assert_eq!(near[9], near[11], "symmetric about a key");
    assert!(key_nearness(&problem(&[]), FRAMES).iter().all(|&w| w == 0.0));
}

#[test]
fn softening_takes_the_kink_out_at_a_key_and_leaves_frames_away_from_it() {
    // A tent, whose velocity jumps at the key (frame 30), with a 7 Hz ripple on it: a low-pass
    // would take the ripple everywhere, the softening only near the key.
    let ripple = |i: usize| 0.05 * (std::f32::consts::TAU * 7.0 * i as f32 / MODEL_FPS as f32).sin();
    let tent = |i: usize| 1.0 - (i as f32 - 30.0).abs() / 30.0 + ripple(i);
    let before = rows_of(tent);
    let mut after = before.clone();
    soften_keys(&mut after, &key_nearness(&problem(&[30]), FRAMES), 4.0);
    let kink = |rows: &[f32], c: usize| (at(rows, 29, c) - 2.0 * at(rows, 30, c) + at(rows, 31, c)).abs();
    // Root height, the hips' world rotation and a limb are softened.
    for column in [1, rot_offset(0), rot_offset(index_of("rForeArm").unwrap())] {
        assert!(
            kink(&after, column) < 0.5 * kink(&before, column),
            "column {column}: kink {} -> {}",
            kink(&before, column),
            kink(&after, column)
        );
        for f in (0..18).chain(43..FRAMES) {
            assert!((at(&after, f, column) - tent(f)).abs() < 2e-3, "column {column}: frame {f} moved");
        }
    }
    // The root's path is the root path low-pass's: untouched.
    for f in 0..FRAMES {
        assert_eq!((at(&after, f, 0), at(&after, f, 2)), (tent(f), tent(f)));
    }
}

#[test]
fn the_gain_scales_the_slow_residual_between_keys_not_at_them_nor_the_root_hips_or_legs() {
    // X: a ramp; R's residual over it: a slow 0.5 Hz sway, well inside the detail band.
    assert!(DETAIL_BAND_HZ > 1.0);
    let x = rows_of(|i| i as f32 / FRAMES as f32);
    let sway = |i: usize| 0.1 * (std::f32::consts::TAU * 0.5 * i as f32 / MODEL_FPS as f32).sin();
    let sampled: Vec<f32> = x.iter().zip(rows_of(sway)).map(|(x, r)| x + r).collect();
    let (keys, far) = ([10, 50], 30);
    let near = key_nearness(&problem(&keys), FRAMES);
    let mut amplified = sampled.clone();
    amplify_detail(&mut amplified, &x, &near, 1.5);

    let columns = detail_columns();
    let legs: Vec<usize> = LEG_JOINTS.iter().flat_map(|n| rot_offset(index_of(n).unwrap())..rot_offset(index_of(n).unwrap()) + 6).collect();
    assert!(columns.iter().all(|c| *c >= rot_offset(1) && !legs.contains(c)), "the root, the hips' rotation and the legs are not scaled");
    assert!(columns.contains(&rot_offset(index_of("abdomen").unwrap())) && columns.contains(&rot_offset(index_of("lHand").unwrap())));
    let residual = |rows: &[f32], f: usize, c: usize| at(rows, f, c) - at(&x, f, c);
    for c in 0..FEATURE_DIM {
        if columns.contains(&c) {
            let ratio = residual(&amplified, far, c) / residual(&sampled, far, c);
            assert!((ratio - 1.5).abs() < 0.05, "column {c}: residual × {ratio} between the keys");
            for k in keys.map(|k| k as usize) {
                assert!((at(&amplified, k, c) - at(&sampled, k, c)).abs() < 1e-6, "column {c} moved at key {k}");
            }
        } else {
            assert!((0..FRAMES).all(|f| at(&amplified, f, c) == at(&sampled, f, c)), "column {c} was changed");
        }
    }
    // Between the key and the far frames the gain fades in with the nearness.
    let c = rot_offset(index_of("lForeArm").unwrap());
    for f in [11, 12, 13] {
        let ratio = residual(&amplified, f, c) / residual(&sampled, f, c);
        let expected = 1.0 + 0.5 * (1.0 - near[f]);
        assert!((ratio - expected).abs() < 0.05, "frame {f}: × {ratio}, expected × {expected}");
    }
    // Gain 1: as sampled.
    let mut same = sampled.clone();
    amplify_detail(&mut same, &x, &near, 1.0);
    assert_eq!(same, sampled);
}

#[test]
fn the_gain_leaves_fast_residual_alone() {
    // A 7 Hz tremble over X is noise the low-passes take, not motion to amplify.
    let x = rows_of(|_| 0.0);
    let tremble: Vec<f32> = rows_of(|i| 0.1 * (std::f32::consts::TAU * 7.0 * i as f32 / MODEL_FPS as f32).sin());
    let mut amplified = tremble.clone();
    amplify_detail(&mut amplified, &x, &key_nearness(&problem(&[]), FRAMES), 2.0);
    let c = detail_columns()[0];
    let energy = |rows: &[f32]| (10..50).map(|f| at(rows, f, c).powi(2)).sum::<f32>();
    assert!(energy(&amplified) < 1.2 * energy(&tremble), "{} vs {}", energy(&amplified), energy(&tremble));
}

#[test]
fn the_gain_fades_out_over_a_long_shots_carried_frames() {
    let mut p = problem(&[40]);
    p.carried = (0..10).map(|f| (f, vec![0.0; FEATURE_DIM])).collect();
    let fade = gain_fade(&p, FRAMES);
    let near = key_nearness(&p, FRAMES);
    assert_eq!(fade[0], 1.0, "the first carried frame is the previous window's");
    assert!((1..10).all(|f| fade[f] >= near[f] && fade[f] > 0.0 && fade[f] <= fade[f - 1]), "{fade:?}");
    assert!((10..FRAMES).all(|f| fade[f] == near[f]), "past the overlap only the keys fade the gain");
}
