//! Motion features: round trips, mirroring, yaw, resampling, interpolation.

use unblock::motion::features::{self, FEATURE_DIM};
use unblock::motion::kinematics::{euler_to_mat, mat_mul, IDENTITY};
use unblock::motion::retarget::CanonicalMotion;
use unblock::motion::skeleton::{self, NUM_JOINTS};

fn wavy_motion(frames: usize, fps: f64) -> CanonicalMotion {
    let mut rot = Vec::new();
    let mut root = Vec::new();
    for f in 0..frames {
        let t = f as f64 / fps;
        let mut r = [IDENTITY; NUM_JOINTS];
        for (j, m) in r.iter_mut().enumerate() {
            let a = 20.0 * (t * 2.0 + j as f64).sin();
            *m = euler_to_mat([2, 0, 1], [a, 0.5 * a, -0.3 * a + j as f64]);
        }
        rot.push(r);
        root.push([30.0 * t, 85.0 + 3.0 * (t * 6.0).sin(), 100.0 * t]);
    }
    CanonicalMotion { fps, rot, root }
}

fn max_point_distance(a: &CanonicalMotion, b: &CanonicalMotion, map: impl Fn(usize) -> usize, flip_x: bool) -> f64 {
    let mut worst: f64 = 0.0;
    for f in 0..a.len() {
        let pa = a.world(f).1;
        let pb = b.world(f).1;
        for j in 0..NUM_JOINTS {
            let mut q = pb[map(j)];
            if flip_x {
                q[0] = -q[0];
            }
            let d = ((pa[j][0] - q[0]).powi(2) + (pa[j][1] - q[1]).powi(2) + (pa[j][2] - q[2]).powi(2)).sqrt();
            worst = worst.max(d);
        }
    }
    worst
}

#[test]
fn features_round_trip_keeps_joint_positions() {
    let m = wavy_motion(40, 30.0);
    let (f, origin) = features::to_features(&m, None);
    assert_eq!(f.len(), 40 * FEATURE_DIM);
    assert_eq!(&f[0..3], &[0.0, (m.root[0][1] / 100.0) as f32, 0.0]);
    let back = features::from_features(&f, 30.0, origin);
    assert!(max_point_distance(&m, &back, |j| j, false) < 0.01, "cm error too large");
}

#[test]
fn mirroring_reflects_the_body_left_to_right() {
    let m = wavy_motion(20, 30.0);
    let (mut f, origin) = features::to_features(&m, Some([0.0, 0.0]));
    features::mirror_features(&mut f);
    let mirrored = features::from_features(&f, 30.0, origin);
    // The canonical body is symmetric up to the head's 2.4 mm sideways offset.
    let d = max_point_distance(&m, &mirrored, skeleton::mirror_partner, true);
    assert!(d < 1.0, "mirrored joints off by {d} cm");
    features::mirror_features(&mut f);
    let (orig, _) = features::to_features(&m, Some([0.0, 0.0]));
    assert!(f.iter().zip(&orig).all(|(a, b)| (a - b).abs() < 1e-6), "mirror twice is identity");
}

#[test]
fn yaw_rotation_turns_the_whole_body() {
    let m = wavy_motion(10, 30.0);
    let (mut f, origin) = features::to_features(&m, Some([0.0, 0.0]));
    let yaw = 1.1f64;
    features::rotate_features_yaw(&mut f, yaw as f32);
    let turned = features::from_features(&f, 30.0, origin);
    let ry = unblock::motion::kinematics::axis_rotation(1, yaw.to_degrees());
    for fr in 0..m.len() {
        let pa = m.world(fr).1;
        let pb = turned.world(fr).1;
        for j in 0..NUM_JOINTS {
            let want = unblock::motion::kinematics::mat_vec(&ry, pa[j]);
            let d = unblock::motion::kinematics::norm(unblock::motion::kinematics::sub(want, pb[j]));
            assert!(d < 0.01, "joint {j} frame {fr} off by {d} cm");
        }
    }
    let _ = mat_mul(&IDENTITY, &IDENTITY);
}

#[test]
fn resampling_keeps_duration_and_end_poses() {
    let m = wavy_motion(121, 120.0);
    let r = features::resample(&m, 20.0);
    assert_eq!(r.len(), 21);
    assert_eq!(r.rot[0], m.rot[0]);
    let back = features::resample_to(&r, 120.0, 121);
    assert_eq!(back.len(), 121);
    // Slerp between 20 fps samples of a smooth motion stays within a centimetre or so.
    assert!(max_point_distance(&m, &back, |j| j, false) < 2.0);
}

#[test]
fn key_interpolation_is_linear_and_held_at_the_ends() {
    let a = vec![0.0f32; FEATURE_DIM];
    let b = vec![1.0f32; FEATURE_DIM];
    let x = features::interpolate_keys(&[(8.0, &b[..]), (4.0, &a[..])], 12);
    let at = |f: usize| x[f * FEATURE_DIM];
    assert_eq!(at(0), 0.0);
    assert_eq!(at(4), 0.0);
    assert!((at(6) - 0.5).abs() < 1e-6);
    assert_eq!(at(8), 1.0);
    assert_eq!(at(11), 1.0);
}

#[test]
fn posed_channels_interpolate_between_keys_and_fade_to_posed_over_carried_frames() {
    use unblock::model::window::posed_channels;
    use unblock::motion::skeleton::NUM_JOINTS;
    let mut half = [true; NUM_JOINTS];
    half[3] = false;
    let frames = 12;
    let p = posed_channels(&[(2.0, [true; NUM_JOINTS]), (6.0, half)], &[], frames);
    assert_eq!(p.len(), frames * NUM_JOINTS);
    let at = |p: &[f32], f: usize, j: usize| p[f * NUM_JOINTS + j];
    // Constant before the first key and after the last; linear between.
    assert_eq!((at(&p, 0, 3), at(&p, 2, 3), at(&p, 4, 3), at(&p, 6, 3), at(&p, 11, 3)), (1.0, 1.0, 0.5, 0.0, 0.0));
    assert!((0..frames).all(|f| at(&p, f, 0) == 1.0 && at(&p, f, 4) == 1.0));
    // Carried frames fade from 1 (the previous window's motion) to the keys' channels.
    let unposed_key = [false; NUM_JOINTS];
    let c = posed_channels(&[(8.0, unposed_key)], &[0, 1, 2, 3], frames);
    assert_eq!(at(&c, 0, 5), 1.0);
    assert!(at(&c, 1, 5) > at(&c, 2, 5) && at(&c, 2, 5) > at(&c, 3, 5) && at(&c, 3, 5) > 0.0);
    assert_eq!(at(&c, 4, 5), 0.0);
}
