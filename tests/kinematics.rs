//! Rotations (Euler, quaternion, 6D), slerp, rotation_between and forward kinematics.

use std::path::Path;

use unblock::motion::bvh::Bvh;
use unblock::motion::kinematics::*;
use unblock::motion::pose::*;

const ORDERS: [[usize; 3]; 6] = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];

/// Small deterministic generator (xorshift64*), uniform in [lo, hi).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn unit(&mut self) -> Vec3 {
        loop {
            let v = [self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0)];
            let n = norm(v);
            if n > 0.1 && n <= 1.0 {
                return scale(v, 1.0 / n);
            }
        }
    }
    fn rotation(&mut self) -> Mat3 {
        euler_to_mat([2, 0, 1], [self.range(-180.0, 180.0), self.range(-90.0, 90.0), self.range(-180.0, 180.0)])
    }
}

fn max_diff(a: &Mat3, b: &Mat3) -> f64 {
    let mut m: f64 = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            m = m.max((a[i][j] - b[i][j]).abs());
        }
    }
    m
}

fn assert_mat(a: &Mat3, b: &Mat3, tol: f64, what: &str) {
    let d = max_diff(a, b);
    assert!(d <= tol, "{what}: matrices differ by {d}:\n{a:?}\n{b:?}");
}

fn assert_vec(a: Vec3, b: Vec3, tol: f64, what: &str) {
    let d = norm(sub(a, b));
    assert!(d <= tol, "{what}: {a:?} vs {b:?} (off by {d})");
}

fn det(m: &Mat3) -> f64 {
    dot(m[0], cross(m[1], m[2]))
}

fn assert_rotation(m: &Mat3, tol: f64, what: &str) {
    assert_mat(&mat_mul(m, &transpose(m)), &IDENTITY, tol, &format!("{what}: orthonormal"));
    let d = det(m);
    assert!((d - 1.0).abs() <= tol, "{what}: det {d}");
}

fn quat_close(a: Quat, b: Quat, tol: f64) -> bool {
    let same = (0..4).all(|i| (a[i] - b[i]).abs() <= tol);
    let flipped = (0..4).all(|i| (a[i] + b[i]).abs() <= tol);
    same || flipped
}

// ---------------------------------------------------------------------------------------------
// Euler angles

#[test]
fn single_axis_rotations_match_hand_computed_matrices() {
    let rx: Mat3 = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
    let ry: Mat3 = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]];
    let rz: Mat3 = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    assert_mat(&axis_rotation(0, 90.0), &rx, 1e-12, "Rx(90)");
    assert_mat(&axis_rotation(1, 90.0), &ry, 1e-12, "Ry(90)");
    assert_mat(&axis_rotation(2, 90.0), &rz, 1e-12, "Rz(90)");
    // Through euler_to_mat: the one non-zero angle sits at any position of the order.
    for order in ORDERS {
        for pos in 0..3 {
            let mut angles = [0.0; 3];
            angles[pos] = 90.0;
            let want = [rx, ry, rz][order[pos]];
            assert_mat(&euler_to_mat(order, angles), &want, 1e-12, &format!("order {order:?} angle at {pos}"));
        }
    }
    // Right-handed: +90 about z takes +x to +y, about x takes +y to +z, about y takes +z to +x.
    assert_vec(mat_vec(&rz, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], 1e-12, "z");
    assert_vec(mat_vec(&euler_to_mat([0, 1, 2], [90.0, 0.0, 0.0]), [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0], 1e-12, "x");
    assert_vec(mat_vec(&euler_to_mat([0, 1, 2], [0.0, 90.0, 0.0]), [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0], 1e-12, "y");
    // 30 degrees about z.
    let (c, s) = (3f64.sqrt() / 2.0, 0.5);
    assert_mat(&euler_to_mat([2, 0, 1], [30.0, 0.0, 0.0]), &[[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], 1e-12, "Rz(30)");
}

#[test]
fn composed_euler_rotation_matches_hand_computation() {
    // Channels "Zrotation Xrotation Yrotation" = Rz * Rx * Ry (the order they are listed).
    // Rz(90) * Rx(90), worked out by hand.
    let zx: Mat3 = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    assert_mat(&euler_to_mat([2, 0, 1], [90.0, 90.0, 0.0]), &zx, 1e-12, "Rz(90) Rx(90)");
    // Rx(90) * Ry(90) * Rz(90), by hand.
    let xyz: Mat3 = [[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]];
    assert_mat(&euler_to_mat([0, 1, 2], [90.0, 90.0, 90.0]), &xyz, 1e-12, "Rx Ry Rz (90 each)");
    // Order matters: Rz(90) Ry(90) Rx(90) is different.
    assert!(max_diff(&euler_to_mat([2, 1, 0], [90.0, 90.0, 90.0]), &xyz) > 0.5);
    // Rz(30) * Rx(60) with general angles: entries from the product formula.
    let (sz, cz) = 30f64.to_radians().sin_cos();
    let (sx, cx) = 60f64.to_radians().sin_cos();
    let want: Mat3 = [[cz, -sz * cx, sz * sx], [sz, cz * cx, -cz * sx], [0.0, sx, cx]];
    assert_mat(&euler_to_mat([2, 0, 1], [30.0, 60.0, 0.0]), &want, 1e-12, "Rz(30) Rx(60)");
}

#[test]
fn mat_to_euler_inverts_euler_to_mat_in_all_orders() {
    let mut rng = Rng(0x1234_5678_9abc_def1);
    for order in ORDERS {
        let mut cases: Vec<[f64; 3]> =
            (0..2000).map(|_| [rng.range(-180.0, 180.0), rng.range(-90.0, 90.0), rng.range(-180.0, 180.0)]).collect();
        // Out-of-range input (middle angle past 90, angles past 180) still gives the same matrix.
        cases.extend((0..500).map(|_| [rng.range(-400.0, 400.0), rng.range(-400.0, 400.0), rng.range(-400.0, 400.0)]));
        // Gimbal lock and its neighbourhood.
        for b in [90.0, -90.0, 89.9999999, -89.9999999, 89.99, -89.99, 90.0000001, 270.0] {
            for _ in 0..50 {
                cases.push([rng.range(-180.0, 180.0), b, rng.range(-180.0, 180.0)]);
            }
            cases.push([0.0, b, 0.0]);
            cases.push([45.0, b, 45.0]);
            cases.push([-170.0, b, 100.0]);
        }
        cases.push([0.0, 0.0, 0.0]);
        cases.push([180.0, 0.0, 180.0]);
        for a in cases {
            let m = euler_to_mat(order, a);
            let e = mat_to_euler(order, &m);
            assert!(e.iter().all(|v| v.is_finite()), "order {order:?} angles {a:?}: {e:?}");
            assert!(e[1] >= -90.0 - 1e-9 && e[1] <= 90.0 + 1e-9, "order {order:?}: middle angle {} out of range", e[1]);
            assert!(e[0].abs() <= 180.0 + 1e-9 && e[2].abs() <= 180.0 + 1e-9, "order {order:?}: {e:?} out of range");
            let back = euler_to_mat(order, e);
            // Within ~1e-3 degrees of gimbal lock mat_to_euler takes the locked branch (|sin| >
            // 1 - 1e-10), which is exact only at 90 and off by up to cos(middle) ~ 1.4e-5.
            let tol = if 90.0 - e[1].abs() < 1e-3 { 2e-5 } else { 1e-9 };
            assert_mat(&back, &m, tol, &format!("order {order:?} angles {a:?} -> {e:?}"));
        }
    }
}

#[test]
fn mat_to_euler_recovers_the_angles_away_from_gimbal_lock() {
    let mut rng = Rng(42);
    for order in ORDERS {
        for _ in 0..500 {
            let a = [rng.range(-179.0, 179.0), rng.range(-85.0, 85.0), rng.range(-179.0, 179.0)];
            let e = mat_to_euler(order, &euler_to_mat(order, a));
            for k in 0..3 {
                assert!((e[k] - a[k]).abs() < 1e-7, "order {order:?}: {a:?} came back {e:?}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// quaternions, 6D, slerp

#[test]
fn quaternion_round_trips() {
    let mut rng = Rng(7);
    let mut mats: Vec<Mat3> = (0..2000).map(|_| rng.rotation()).collect();
    // Half turns and near-half turns exercise every branch of mat_to_quat (trace <= 0).
    for axis in 0..3 {
        for deg in [180.0, 179.9, -179.9, 170.0, 90.0, 0.0] {
            mats.push(axis_rotation(axis, deg));
        }
    }
    mats.push(euler_to_mat([0, 1, 2], [180.0, 0.0, 90.0]));
    mats.push(quat_to_mat(quat_normalize([0.0, 1.0, 1.0, 0.0])));
    mats.push(quat_to_mat(quat_normalize([0.0, 1.0, -1.0, 1.0])));
    for m in &mats {
        let q = mat_to_quat(m);
        let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
        assert!((n - 1.0).abs() < 1e-12, "unit quaternion, got norm {n}");
        assert_mat(&quat_to_mat(q), m, 1e-9, "matrix -> quaternion -> matrix");
    }
    // Quaternion -> matrix -> quaternion (up to sign).
    for _ in 0..1000 {
        let q = quat_normalize([rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)]);
        let back = mat_to_quat(&quat_to_mat(q));
        assert!(quat_close(q, back, 1e-9), "{q:?} came back {back:?}");
    }
    // A known value: 90 degrees about z is [cos 45, 0, 0, sin 45].
    let h = 0.5f64.sqrt();
    assert!(quat_close(mat_to_quat(&axis_rotation(2, 90.0)), [h, 0.0, 0.0, h], 1e-12));
    // quat_to_mat normalises its input.
    assert_mat(&quat_to_mat([2.0 * h, 0.0, 0.0, 2.0 * h]), &axis_rotation(2, 90.0), 1e-12, "unnormalised quaternion");
}

#[test]
fn sixd_round_trips() {
    let mut rng = Rng(99);
    for _ in 0..2000 {
        let m = rng.rotation();
        let r = mat_to_6d(&m);
        assert_eq!(r, [m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1]], "6D = first two columns");
        assert_mat(&sixd_to_mat(&r), &m, 1e-12, "6D round trip");
    }
    assert_mat(&sixd_to_mat(&mat_to_6d(&IDENTITY)), &IDENTITY, 0.0, "identity");
}

#[test]
fn sixd_to_mat_reorthonormalises_a_perturbed_value() {
    let mut rng = Rng(1234);
    for i in 0..2000 {
        let m = rng.rotation();
        let mut r = mat_to_6d(&m);
        let amount = if i % 2 == 0 { 0.05 } else { 0.5 };
        for v in r.iter_mut() {
            *v += rng.range(-amount, amount);
        }
        // A blended value also has the wrong length.
        let s = rng.range(0.3, 3.0);
        for v in r.iter_mut().take(3) {
            *v *= s;
        }
        let q = sixd_to_mat(&r);
        assert_rotation(&q, 1e-12, "re-orthonormalised");
        // Gram-Schmidt: the first column keeps the direction of the first 6D vector, the second
        // column stays in the plane of the two 6D vectors, on the same side.
        let a1 = normalize([r[0], r[1], r[2]]);
        assert_vec([q[0][0], q[1][0], q[2][0]], a1, 1e-12, "first column");
        let a2 = [r[3], r[4], r[5]];
        let b2 = [q[0][1], q[1][1], q[2][1]];
        assert!(dot(b2, a2) > 0.0, "second column on the side of the second 6D vector");
        assert!(dot(cross(a1, a2), b2).abs() < 1e-9, "second column in the plane");
        if amount < 0.1 {
            assert!(rotation_angle_deg(&mat_mul(&transpose(&m), &q)) < 10.0, "a small perturbation stays close");
        }
    }
    // Degenerate input still gives a rotation.
    for r in [[0.0; 6], [1.0, 0.0, 0.0, 2.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]] {
        let q = sixd_to_mat(&r);
        assert_rotation(&q, 1e-12, &format!("degenerate {r:?}"));
    }
}

#[test]
fn slerp_endpoints_and_midpoint() {
    let a = mat_to_quat(&IDENTITY);
    let b = mat_to_quat(&axis_rotation(1, 90.0));
    assert!(quat_close(slerp(a, b, 0.0), a, 1e-12), "t = 0");
    assert!(quat_close(slerp(a, b, 1.0), b, 1e-12), "t = 1");
    let mid = quat_to_mat(slerp(a, b, 0.5));
    assert!((rotation_angle_deg(&mid) - 45.0).abs() < 1e-9, "midpoint angle {}", rotation_angle_deg(&mid));
    assert_mat(&mid, &axis_rotation(1, 45.0), 1e-12, "midpoint is 45 degrees about y");
    let quarter = quat_to_mat(slerp(a, b, 0.25));
    assert_mat(&quarter, &axis_rotation(1, 22.5), 1e-12, "quarter");
    // The sign of a quaternion does not matter: the shorter arc is taken.
    let neg_b = [-b[0], -b[1], -b[2], -b[3]];
    assert_mat(&quat_to_mat(slerp(a, neg_b, 0.5)), &axis_rotation(1, 45.0), 1e-12, "negated end");

    // Between two general rotations: the midpoint is half way along the relative rotation.
    let mut rng = Rng(5);
    for _ in 0..200 {
        let ma = rng.rotation();
        let mb = rng.rotation();
        let total = rotation_angle_deg(&mat_mul(&transpose(&ma), &mb));
        let m = slerp_mat(&ma, &mb, 0.5);
        assert_rotation(&m, 1e-9, "slerp result");
        let da = rotation_angle_deg(&mat_mul(&transpose(&ma), &m));
        let db = rotation_angle_deg(&mat_mul(&transpose(&m), &mb));
        assert!((da - total / 2.0).abs() < 1e-6 && (db - total / 2.0).abs() < 1e-6, "{total}: {da} + {db}");
        assert_mat(&slerp_mat(&ma, &mb, 0.0), &ma, 1e-9, "slerp_mat t=0");
        assert_mat(&slerp_mat(&ma, &mb, 1.0), &mb, 1e-9, "slerp_mat t=1");
    }
    // Nearly equal rotations (the linear path) still give unit quaternions near both.
    let c = mat_to_quat(&axis_rotation(0, 0.01));
    let q = slerp(a, c, 0.5);
    assert!(quat_close(q, mat_to_quat(&axis_rotation(0, 0.005)), 1e-9));
}

#[test]
fn rotation_angle_of_known_rotations() {
    assert_eq!(rotation_angle_deg(&IDENTITY), 0.0);
    for (axis, deg) in [(0, 30.0), (1, 90.0), (2, 179.0), (0, -45.0)] {
        let a = rotation_angle_deg(&axis_rotation(axis, deg));
        assert!((a - f64::abs(deg)).abs() < 1e-6, "{deg} about {axis}: {a}");
    }
}

// ---------------------------------------------------------------------------------------------
// rotation_between

#[test]
fn rotation_between_maps_from_onto_to() {
    let mut rng = Rng(77);
    let mut pairs: Vec<(Vec3, Vec3)> = (0..2000).map(|_| (rng.unit(), rng.unit())).collect();
    // Opposite vectors, along each axis and in general.
    for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]] {
        pairs.push((v, scale(v, -1.0)));
    }
    for _ in 0..200 {
        let v = rng.unit();
        pairs.push((v, scale(v, -1.0)));
        // Almost opposite and almost equal.
        pairs.push((v, normalize(add(scale(v, -1.0), scale(rng.unit(), 1e-7)))));
        pairs.push((v, normalize(add(v, scale(rng.unit(), 1e-7)))));
        pairs.push((v, v));
    }
    for (f, t) in pairs {
        let r = rotation_between(f, t);
        assert_rotation(&r, 1e-9, &format!("{f:?} -> {t:?}"));
        assert_vec(mat_vec(&r, f), t, 1e-6, "maps from to to");
        // The smallest rotation: its angle is the angle between the vectors.
        let want = dot(f, t).clamp(-1.0, 1.0).acos().to_degrees();
        assert!((rotation_angle_deg(&r) - want).abs() < 1e-4, "angle {} vs {want}", rotation_angle_deg(&r));
        // and its axis is perpendicular to both (when defined).
        if want > 1e-3 && want < 179.999 {
            let q = mat_to_quat(&r);
            let axis = normalize([q[1], q[2], q[3]]);
            assert!(dot(axis, f).abs() < 1e-6 && dot(axis, t).abs() < 1e-6, "axis {axis:?}");
        }
    }
    // Inputs need not be unit length.
    let r = rotation_between([0.0, -36.8, 0.7], [3.0, 0.0, 0.0]);
    assert_vec(mat_vec(&r, normalize([0.0, -36.8, 0.7])), [1.0, 0.0, 0.0], 1e-9, "non-unit inputs");
}

// ---------------------------------------------------------------------------------------------
// forward kinematics

#[test]
fn forward_kinematics_on_a_hand_made_chain() {
    // root at (1, 2, 3) turned 90 degrees about z; joint 1 ten up, bent 90 about x; joint 2 five along z.
    let parents = [None, Some(0), Some(1)];
    let rots = [axis_rotation(2, 90.0), axis_rotation(0, 90.0), axis_rotation(1, 30.0)];
    let trans = [[1.0, 2.0, 3.0], [0.0, 10.0, 0.0], [0.0, 0.0, 5.0]];
    let (r, p) = forward_kinematics(&parents, &rots, &trans);
    assert_eq!(p.len(), 3);
    // (0, 10, 0) turned about z by 90 is (-10, 0, 0).
    assert_vec(p[0], [1.0, 2.0, 3.0], 1e-12, "root");
    assert_vec(p[1], [-9.0, 2.0, 3.0], 1e-12, "joint 1");
    // World rotation of joint 1 is Rz(90) Rx(90) = [[0,0,1],[1,0,0],[0,1,0]]: (0,0,5) -> (5,0,0).
    assert_mat(&r[1], &[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], 1e-12, "joint 1 world rotation");
    assert_vec(p[2], [-4.0, 2.0, 3.0], 1e-12, "joint 2");
    assert_mat(&r[2], &mat_mul(&r[1], &axis_rotation(1, 30.0)), 1e-12, "joint 2 world rotation");

    // Two roots and a branch: children only see their own parent.
    let parents = [None, Some(0), Some(0), None];
    let rots = [axis_rotation(0, 180.0), IDENTITY, IDENTITY, IDENTITY];
    let trans = [[0.0; 3], [1.0, 1.0, 0.0], [-1.0, 0.0, 2.0], [5.0, 5.0, 5.0]];
    let (_, p) = forward_kinematics(&parents, &rots, &trans);
    assert_vec(p[1], [1.0, -1.0, 0.0], 1e-12, "branch a");
    assert_vec(p[2], [-1.0, 0.0, -2.0], 1e-12, "branch b");
    assert_vec(p[3], [5.0, 5.0, 5.0], 1e-12, "second root");
}

const TINY: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0.5 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0 0 5
      CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 1 0
      }
    }
  }
  JOINT Leg
  {
    OFFSET 2 0 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    End Site
    {
      OFFSET 0 -4 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 90 0 0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 90 0 3 0 0 0 0 0 90 0 0
";

#[test]
fn bvh_world_positions_of_a_tiny_file() {
    let bvh = Bvh::parse(TINY.as_bytes(), Path::new("tiny.bvh")).unwrap();
    let names = bvh.joint_names();
    assert_eq!(names, ["Hips", "Spine", "Head", "Leg"]);
    // Frame 0: rest pose, offsets add up (root offset included).
    let p = bvh_world_positions(&bvh, 0);
    assert_eq!(p.len(), 4);
    assert_vec(p[0], [0.5, 0.0, 0.0], 1e-12, "f0 hips");
    assert_vec(p[1], [0.5, 10.0, 0.0], 1e-12, "f0 spine");
    assert_vec(p[2], [0.5, 10.0, 5.0], 1e-12, "f0 head");
    assert_vec(p[3], [2.5, 0.0, 0.0], 1e-12, "f0 leg");
    // Frame 1: hips moved by (1, 2, 3) and turned 90 about z; spine bent 90 about x.
    let p = bvh_world_positions(&bvh, 1);
    assert_vec(p[0], [1.5, 2.0, 3.0], 1e-12, "f1 hips");
    assert_vec(p[1], [-8.5, 2.0, 3.0], 1e-12, "f1 spine");
    // Spine world = Rz(90) Rx(90) = [[0,0,1],[1,0,0],[0,1,0]]: head offset (0,0,5) -> (5,0,0).
    assert_vec(p[2], [-3.5, 2.0, 3.0], 1e-12, "f1 head");
    // Leg offset (2,0,0) under Rz(90) -> (0,2,0).
    assert_vec(p[3], [1.5, 4.0, 3.0], 1e-12, "f1 leg");
    // Frame 2: the head's own position channels move it by (3,0,0) in the spine's frame -> (0,3,0)
    // world; the leg's Yrotation does not move the leg joint itself.
    let p = bvh_world_positions(&bvh, 2);
    assert_vec(p[2], [-3.5, 5.0, 3.0], 1e-12, "f2 head");
    assert_vec(p[3], [1.5, 4.0, 3.0], 1e-12, "f2 leg");

    // The local pose of frame 2 and its inverse (set_bvh_local_pose) agree.
    let (rots, trans) = bvh_local_pose(&bvh, 2);
    assert_mat(&rots[0], &axis_rotation(2, 90.0), 1e-12, "hips local");
    assert_mat(&rots[3], &axis_rotation(1, 90.0), 1e-12, "leg local");
    assert_vec(trans[2], [3.0, 0.0, 5.0], 1e-12, "head translation = offset + channels");
    let mut copy = bvh.clone();
    copy.frame_mut(2).iter_mut().for_each(|v| *v = 0.0);
    set_bvh_local_pose(&mut copy, 2, &rots, &trans);
    for (a, b) in copy.frame(2).iter().zip(bvh.frame(2)) {
        assert!((a - b).abs() < 1e-9, "{:?} vs {:?}", copy.frame(2), bvh.frame(2));
    }
}
