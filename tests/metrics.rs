//! Metrics on hand-made motions with known answers.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unblock::motion::kinematics::{axis_rotation, Mat3, IDENTITY};
use unblock::motion::metrics::*;
use unblock::motion::retarget::CanonicalMotion;
use unblock::motion::skeleton::{index_of, CANONICAL, NUM_JOINTS};

const FPS: f64 = 20.0;

/// Rest pose (identity rotations), hip at `root(f)` (centimetres).
fn motion(frames: usize, root: impl Fn(usize) -> [f64; 3]) -> CanonicalMotion {
    CanonicalMotion { fps: FPS, rot: vec![[IDENTITY; NUM_JOINTS]; frames], root: (0..frames).map(root).collect() }
}

/// Rest-pose toe height above the hip, centimetres (the lowest foot point standing).
fn toe_below_hip() -> f64 {
    let f = index_of("lFoot").unwrap();
    let mut y = CANONICAL[f].end_site.unwrap()[1];
    let mut j = Some(f);
    while let Some(i) = j {
        y += CANONICAL[i].offset[1];
        j = CANONICAL[i].parent;
    }
    y
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn foot_skate_standing_is_zero_and_sliding_is_one() {
    let still = motion(41, |_| [0.0, 85.0, 0.0]);
    assert_eq!(foot_skate(&still), 0.0);
    // 1 m/s = 5 cm per frame at 20 fps, feet on the floor: every foot-frame skates.
    let slide = motion(41, |f| [5.0 * f as f64, 85.0, 0.0]);
    assert_eq!(foot_skate(&slide), 1.0);
    // 0.3 m/s is below the 0.5 m/s threshold.
    let slow = motion(41, |f| [1.5 * f as f64, 85.0, 0.0]);
    assert_eq!(foot_skate(&slow), 0.0);
}

#[test]
fn foot_skate_counts_smoothed_speed_per_foot_frame() {
    // Slides at 1 m/s for frames 0..20, then stands. Smoothed speed of pair f (5-frame centred
    // average over pairs): f = 19 -> 3/5 = 0.6 m/s (skates), f = 20 -> 2/5 = 0.4 (does not).
    // Skating pairs 0..=19 of 40 per foot -> 0.5.
    let m = motion(41, |f| [5.0 * f.min(20) as f64, 85.0, 0.0]);
    assert!(close(foot_skate(&m), 0.5, 1e-12), "{}", foot_skate(&m));
}

#[test]
fn foot_skate_ignores_a_raised_foot() {
    // Left leg lifted forward 90 degrees at the hip: only the right foot touches the floor.
    let mut m = motion(41, |f| [5.0 * f as f64, 85.0, 0.0]);
    let thigh = index_of("lThigh").unwrap();
    for r in &mut m.rot {
        r[thigh] = axis_rotation(0, -90.0);
    }
    assert!(close(foot_skate(&m), 0.5, 1e-12), "{}", foot_skate(&m));
    let stats = foot_height_stats(&m);
    assert!(close(stats.floor_m, (85.0 + toe_below_hip()) / 100.0, 1e-9), "{stats:?}");
    assert!(close(stats.mean_lowest_m, 0.0, 1e-9));
    assert!(close(stats.contact_fraction, 0.5, 1e-12));
    assert!(stats.mean_foot_m > 0.2, "{stats:?}");
}

#[test]
fn foot_height_floor_uses_the_fifth_percentile() {
    // Standing, but one glitch frame (of 100) drops the body 50 cm: the minimum would put the
    // floor there, the 5th percentile does not.
    let m = motion(100, |f| [0.0, if f == 7 { 35.0 } else { 85.0 }, 0.0]);
    let s = foot_height_stats(&m);
    let toe = (85.0 + toe_below_hip()) / 100.0;
    assert!(close(s.floor_m, toe, 1e-9), "{s:?}");
    assert!(close(floor_height(&m), toe, 1e-9));
    assert!(close(s.mean_lowest_m, -0.5 / 100.0, 1e-9), "{s:?}");
    // Below the floor counts as touching it.
    assert!(close(s.contact_fraction, 1.0, 1e-12));
}

#[test]
fn jitter_of_a_cubic_is_its_third_derivative() {
    // x(t) = a t^3 / 6 metres: third finite difference / dt^3 = a exactly.
    let a = 2.0;
    let m = motion(30, |f| {
        let t = f as f64 / FPS;
        [100.0 * a * t * t * t / 6.0, 85.0, 0.0]
    });
    assert!(close(jitter(&m), a, 1e-6), "{}", jitter(&m));
    // Constant velocity: no jerk.
    let v = motion(30, |f| [3.0 * f as f64, 85.0, 0.0]);
    assert!(jitter(&v) < 1e-6);
}

#[test]
fn jitter_of_alternating_noise() {
    // +-1 mm alternating: third difference magnitude 8 mm per frame^3 -> 8e-3 * 20^3 = 64 m/s^3.
    let m = motion(30, |f| [if f % 2 == 0 { 0.1 } else { -0.1 }, 85.0, 0.0]);
    assert!(close(jitter(&m), 64.0, 1e-6), "{}", jitter(&m));
}

#[test]
fn mean_joint_speed_of_a_translating_body() {
    let m = motion(30, |f| [0.0, 85.0, 5.0 * f as f64]);
    assert!(close(mean_joint_speed(&m), 1.0, 1e-9));
}

fn key(frame: usize, rot: [Mat3; NUM_JOINTS], posed: &[&str]) -> KeyPose {
    let mut p = [false; NUM_JOINTS];
    for n in posed {
        p[index_of(n).unwrap()] = true;
    }
    KeyPose { frame, rot, posed: p }
}

#[test]
fn key_error_is_root_relative_and_counts_posed_and_all_joints() {
    // Output: rest pose, hip anywhere (root-relative positions ignore where the hip is).
    let m = motion(20, |f| [30.0 + f as f64, 85.0, -20.0]);
    let (p, a) = key_error(&m, &[key(5, [IDENTITY; NUM_JOINTS], &["lForeArm", "lHand"])]);
    assert!(p < 1e-12 && a < 1e-12);

    // Key: left forearm turned 90 degrees about Y. Only the hand (the forearm's only joint child)
    // moves: by the chord |R o - o| = sqrt(2) * |o_xz| of its offset o.
    let fore = index_of("lForeArm").unwrap();
    let hand = index_of("lHand").unwrap();
    let mut rot = [IDENTITY; NUM_JOINTS];
    rot[fore] = axis_rotation(1, 90.0);
    let o = CANONICAL[hand].offset;
    let moved = 2f64.sqrt() * (o[0] * o[0] + o[2] * o[2]).sqrt() / 100.0;
    let keys = [key(5, rot, &["lForeArm", "lHand"]), key(99, rot, &["lHand"])]; // frame 99 is past the end: skipped
    let (p, a) = key_error(&m, &keys);
    assert!(close(p, moved / 2.0, 1e-9), "{p} vs {}", moved / 2.0);
    assert!(close(a, moved / NUM_JOINTS as f64, 1e-9));

    // Hip orientation is kept (world orientation): a yawed output differs from an unyawed key.
    let mut yawed = m.clone();
    for r in &mut yawed.rot {
        r[0] = axis_rotation(1, 90.0);
    }
    let (_, a) = key_error(&yawed, &[key(5, [IDENTITY; NUM_JOINTS], &[])]);
    assert!(a > 0.05);
    assert!(key_error(&m, &[]).0.is_nan());
}

#[test]
fn key_rotation_error_counts_the_posed_joints_own_rotations_only() {
    use unblock::motion::metrics::key_rotation_error;
    let m = motion(20, |_| [0.0, 85.0, 0.0]);
    // The key bends the (unposed) chest by 40° and turns the posed left forearm by 30°: the
    // forearm's position moves with the chest, its own rotation error is 30°.
    let (chest, fore) = (index_of("chest").unwrap(), index_of("lForeArm").unwrap());
    let mut rot = [IDENTITY; NUM_JOINTS];
    rot[chest] = axis_rotation(0, 40.0);
    rot[fore] = axis_rotation(1, 30.0);
    let keys = [key(5, rot, &["lForeArm", "hip"]), key(99, rot, &["lForeArm"])]; // frame 99: skipped
    assert!(close(key_rotation_error(&m, &keys), 15.0, 1e-9), "{}", key_rotation_error(&m, &keys));
    let mut bent = m.clone();
    bent.rot[5][chest] = axis_rotation(0, 40.0);
    assert!(close(key_rotation_error(&bent, &keys), 15.0, 1e-9));
    assert!(key_error(&bent, &keys).0 < key_error(&m, &keys).0, "the chest moves the forearm's position");
    assert!(key_rotation_error(&m, &[key(5, rot, &[])]).is_nan());
}

fn randn(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller.
    let u: f64 = rng.gen_range(1e-12..1.0);
    let v: f64 = rng.gen();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

fn random_spd(rng: &mut ChaCha8Rng, n: usize) -> Matrix {
    let b: Matrix = (0..n).map(|_| (0..n).map(|_| randn(rng)).collect()).collect();
    (0..n).map(|i| (0..n).map(|j| (0..n).map(|k| b[i][k] * b[j][k]).sum::<f64>() + if i == j { 0.1 } else { 0.0 }).collect()).collect()
}

fn mul(a: &Matrix, b: &Matrix) -> Matrix {
    let n = a.len();
    (0..n).map(|i| (0..n).map(|j| (0..n).map(|k| a[i][k] * b[k][j]).sum()).collect()).collect()
}

fn max_abs_diff(a: &Matrix, b: &Matrix) -> f64 {
    a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn jacobi_eigen_and_sqrt_of_a_random_spd_matrix() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for n in [1, 2, 7, 40] {
        let a = random_spd(&mut rng, n);
        let (l, v) = sym_eigen(&a);
        // A V = V diag(l), V orthonormal.
        let av = mul(&a, &v);
        let vl: Matrix = (0..n).map(|i| (0..n).map(|j| v[i][j] * l[j]).collect()).collect();
        let scale = a.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(max_abs_diff(&av, &vl) < 1e-9 * scale, "n={n}");
        let vtv: Matrix = (0..n).map(|i| (0..n).map(|j| (0..n).map(|k| v[k][i] * v[k][j]).sum()).collect()).collect();
        let eye: Matrix = (0..n).map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect()).collect();
        assert!(max_abs_diff(&vtv, &eye) < 1e-10, "n={n}");
        let s = sqrt_psd(&a);
        assert!(max_abs_diff(&mul(&s, &s), &a) < 1e-9 * scale, "n={n}");
        assert!(max_abs_diff(&s, &(0..n).map(|i| (0..n).map(|j| s[j][i]).collect()).collect()) < 1e-12);
    }
    // Trace of sqrt(Ca Cb) for commuting (diagonal) matrices: sum sqrt(a_i b_i).
    let ca = vec![vec![4.0, 0.0], vec![0.0, 9.0]];
    let cb = vec![vec![1.0, 0.0], vec![0.0, 16.0]];
    assert!(close(trace_sqrt_product(&ca, &cb), 2.0 + 12.0, 1e-12));
}

#[test]
fn frechet_of_identical_sets_is_zero() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let a: Vec<Vec<f64>> = (0..200).map(|_| (0..16).map(|_| randn(&mut rng) * 3.0 + 1.0).collect()).collect();
    let d = frechet_distance(&a, &a);
    assert!(d.abs() < 1e-8, "{d}");
}

/// Points whose sample mean is exactly `mu` and unbiased sample covariance exactly diag(var):
/// mu +- sqrt(var_i * (2d - 1) / 2) e_i (2d points).
fn exact_set(mu: &[f64], var: &[f64]) -> Vec<Vec<f64>> {
    let d = mu.len();
    let mut out = Vec::new();
    for i in 0..d {
        for sign in [-1.0, 1.0] {
            let mut p = mu.to_vec();
            p[i] += sign * (var[i] * (2 * d - 1) as f64 / 2.0).sqrt();
            out.push(p);
        }
    }
    out
}

fn closed_form(ma: &[f64], va: &[f64], mb: &[f64], vb: &[f64]) -> f64 {
    let dmu: f64 = ma.iter().zip(mb).map(|(a, b)| (a - b).powi(2)).sum();
    dmu + va.iter().zip(vb).map(|(a, b)| a + b - 2.0 * (a * b).sqrt()).sum::<f64>()
}

#[test]
fn frechet_of_two_gaussians_matches_the_closed_form() {
    let (ma, va) = (vec![0.0, 1.0, -2.0], vec![1.0, 4.0, 0.25]);
    let (mb, vb) = (vec![1.0, 1.0, 0.0], vec![2.0, 1.0, 0.25]);
    let want = closed_form(&ma, &va, &mb, &vb);
    let got = frechet_distance(&exact_set(&ma, &va), &exact_set(&mb, &vb));
    assert!(close(got, want, 1e-9), "{got} vs {want}");

    // Large Gaussian samples approach the same value; a shared rotation changes nothing.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 20000;
    let sample = |rng: &mut ChaCha8Rng, m: &[f64], v: &[f64]| -> Vec<Vec<f64>> {
        (0..n).map(|_| m.iter().zip(v).map(|(m, v)| m + v.sqrt() * randn(rng)).collect()).collect()
    };
    let a = sample(&mut rng, &ma, &va);
    let b = sample(&mut rng, &mb, &vb);
    let got = frechet_distance(&a, &b);
    assert!(close(got, want, 0.05 * want), "{got} vs {want}");
    let r = [[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]]; // orthonormal
    let rot =
        |x: &Vec<Vec<f64>>| -> Vec<Vec<f64>> { x.iter().map(|p| (0..3).map(|i| (0..3).map(|k| r[i][k] * p[k]).sum()).collect()).collect() };
    let rotated = frechet_distance(&rot(&a), &rot(&b));
    assert!(close(rotated, got, 1e-8 * got.max(1.0)), "{rotated} vs {got}");
}

#[test]
fn bootstrap_interval_is_seeded_and_brackets_a_clear_difference() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let a: Vec<Vec<f64>> = (0..300).map(|_| (0..4).map(|_| randn(&mut rng)).collect()).collect();
    let b: Vec<Vec<f64>> = (0..300).map(|_| (0..4).map(|_| randn(&mut rng) + 1.0).collect()).collect();
    let e = bootstrap_fid(&a, &b, 100, 7);
    assert_eq!(e, bootstrap_fid(&a, &b, 100, 7));
    assert!(e.lo <= e.hi);
    // True value 4 (unit mean shift in 4 dims, equal covariances).
    assert!(e.lo < 4.0 && 4.0 < e.hi, "{e:?}");
    assert!(e.lo > 2.0 && e.hi < 6.5, "{e:?}");
    let none = bootstrap_fid(&a, &b, 0, 7);
    assert_eq!((none.lo, none.hi), (none.fid, none.fid));
}
