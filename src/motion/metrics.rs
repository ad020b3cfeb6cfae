//! Evaluation metrics on canonical motion: foot skating, jitter, key-pose error, sanity numbers
//! (foot height, joint speed) and the Fréchet distance (FID) between two sets of feature vectors,
//! with a bootstrap interval.
//!
//! Units: [`CanonicalMotion`] positions are centimetres; every metric here converts to metres
//! first, so distances are metres and speeds m/s, at the motion's own `fps`.
//!
//! Foot points: for each foot (`lFoot`, `rFoot`) the ankle joint and its End Site (the toe).
//! Floor: the 5th percentile, over all frames and both feet, of the foot's lowest point (the
//! lower of ankle and toe) — robust to a few glitched frames, unlike the minimum, and still
//! right for clips where a foot is in the air most of the time (the other foot holds the floor).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::motion::kinematics::{Mat3, Vec3};
use crate::motion::retarget::CanonicalMotion;
use crate::motion::skeleton::{index_of, CANONICAL, NUM_JOINTS};

/// Height (metres above the estimated floor) below which a foot point counts as touching.
pub const CONTACT_HEIGHT_M: f64 = 0.05;
/// Horizontal speed (m/s) above which a touching foot counts as sliding.
pub const SKATE_SPEED_MS: f64 = 0.5;
/// Frames of the centred moving average applied to foot speed before the skate threshold.
pub const SKATE_SMOOTH_FRAMES: usize = 5;
/// Percentile of the lowest foot point over the clip taken as the floor height.
pub const FLOOR_PERCENTILE: f64 = 5.0;

const CM: f64 = 0.01;

fn to_m(p: Vec3) -> Vec3 {
    [p[0] * CM, p[1] * CM, p[2] * CM]
}

/// Index in [`CanonicalMotion::world_points`] of a joint's End Site (the joint must have one).
pub fn end_site_point(joint: usize) -> usize {
    let before = CANONICAL[..joint].iter().filter(|c| c.end_site.is_some()).count();
    NUM_JOINTS + before
}

/// Per foot ([left, right]) and frame: ankle and toe positions in metres.
pub(crate) fn foot_points(m: &CanonicalMotion) -> [Vec<[Vec3; 2]>; 2] {
    let feet = [index_of("lFoot").unwrap(), index_of("rFoot").unwrap()];
    let mut out = [Vec::with_capacity(m.len()), Vec::with_capacity(m.len())];
    for f in 0..m.len() {
        let pts = m.world_points(f);
        for (k, &j) in feet.iter().enumerate() {
            out[k].push([to_m(pts[j]), to_m(pts[end_site_point(j)])]);
        }
    }
    out
}

/// Height of the lower of ankle and toe, and which of the two it is (0 ankle, 1 toe).
pub(crate) fn lowest(p: &[Vec3; 2]) -> (f64, usize) {
    if p[1][1] < p[0][1] {
        (p[1][1], 1)
    } else {
        (p[0][1], 0)
    }
}

/// Linear-interpolated percentile (`q` in 0..=100) of unsorted values; NaN when empty.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    let pos = (q / 100.0).clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let i = pos.floor() as usize;
    let k = (i + 1).min(v.len() - 1);
    v[i] + (pos - i as f64) * (v[k] - v[i])
}

pub(crate) fn floor_of(points: &[Vec<[Vec3; 2]>; 2]) -> f64 {
    let heights: Vec<f64> = points.iter().flat_map(|foot| foot.iter().map(|p| lowest(p).0)).collect();
    percentile(&heights, FLOOR_PERCENTILE)
}

/// Estimated floor height of a clip, metres: the [`FLOOR_PERCENTILE`]th percentile over all
/// frames and both feet of the foot's lowest point (min height of ankle and toe). NaN when empty.
pub fn floor_height(m: &CanonicalMotion) -> f64 {
    floor_of(&foot_points(m))
}

/// Centred moving average over `width` samples (truncated at the ends).
fn moving_average(x: &[f64], width: usize) -> Vec<f64> {
    let h = width / 2;
    (0..x.len())
        .map(|i| {
            let lo = i.saturating_sub(h);
            let hi = (i + h).min(x.len() - 1);
            x[lo..=hi].iter().sum::<f64>() / (hi - lo + 1) as f64
        })
        .collect()
}

/// Foot skating ratio (dimensionless, 0..1), as GMD / CondMDI define it.
///
/// Per foot and frame pair (f, f+1), with `h(f)` = height of the foot's lowest point (the lower
/// of ankle and toe) above the floor ([`floor_height`]):
/// - contact: `h(f) < 5 cm` and `h(f+1) < 5 cm` ([`CONTACT_HEIGHT_M`]);
/// - speed: horizontal (x, z) distance travelled from f to f+1 by the point that is lowest at f,
///   times fps (m/s), then a centred 5-frame moving average over f ([`SKATE_SMOOTH_FRAMES`]);
/// - skating: contact and smoothed speed > 0.5 m/s ([`SKATE_SPEED_MS`]; 2.5 cm per frame at 20 fps).
///
/// Returns skating foot-frame pairs / all foot-frame pairs (`2 (N - 1)`); 0 for clips under 2 frames.
pub fn foot_skate(m: &CanonicalMotion) -> f64 {
    let n = m.len();
    if n < 2 {
        return 0.0;
    }
    let pts = foot_points(m);
    let floor = floor_of(&pts);
    let mut skating = 0usize;
    for foot in &pts {
        let speed: Vec<f64> = (0..n - 1)
            .map(|f| {
                let (_, k) = lowest(&foot[f]);
                let (a, b) = (foot[f][k], foot[f + 1][k]);
                ((b[0] - a[0]).powi(2) + (b[2] - a[2]).powi(2)).sqrt() * m.fps
            })
            .collect();
        let smooth = moving_average(&speed, SKATE_SMOOTH_FRAMES);
        for f in 0..n - 1 {
            let contact = lowest(&foot[f]).0 - floor < CONTACT_HEIGHT_M && lowest(&foot[f + 1]).0 - floor < CONTACT_HEIGHT_M;
            if contact && smooth[f] > SKATE_SPEED_MS {
                skating += 1;
            }
        }
    }
    skating as f64 / (2 * (n - 1)) as f64
}

/// World positions of the 19 joints, metres, every frame.
fn joint_positions_m(m: &CanonicalMotion) -> Vec<[Vec3; NUM_JOINTS]> {
    (0..m.len()).map(|f| m.world(f).1.map(to_m)).collect()
}

/// Jerk of every joint, m/s³, per axis: `(p(f+3) - 3 p(f+2) + 3 p(f+1) - p(f)) · fps³` (the third
/// finite difference of world joint positions) for frames f = 0..N-4; empty under 4 frames.
pub fn joint_jerk(m: &CanonicalMotion) -> Vec<[Vec3; NUM_JOINTS]> {
    let p = joint_positions_m(m);
    let scale = m.fps.powi(3);
    (0..p.len().saturating_sub(3))
        .map(|f| {
            std::array::from_fn(|j| {
                std::array::from_fn(|a| (p[f + 3][j][a] - 3.0 * p[f + 2][j][a] + 3.0 * p[f + 1][j][a] - p[f][j][a]) * scale)
            })
        })
        .collect()
}

/// Jitter, m/s³: mean over the 19 joints and frames of the length of [`joint_jerk`]. 0 for clips
/// under 4 frames.
pub fn jitter(m: &CanonicalMotion) -> f64 {
    let jerk = joint_jerk(m);
    if jerk.is_empty() {
        return 0.0;
    }
    let sum: f64 = jerk.iter().flat_map(|frame| frame.iter().map(|v| crate::motion::kinematics::norm(*v))).sum();
    sum / (jerk.len() * NUM_JOINTS) as f64
}

/// Mean joint speed, m/s: mean over the 19 joints and frame pairs of `|| p(f+1) - p(f) || · fps`.
/// 0 for clips under 2 frames.
pub fn mean_joint_speed(m: &CanonicalMotion) -> f64 {
    let p = joint_positions_m(m);
    if p.len() < 2 {
        return 0.0;
    }
    let mut sum = 0.0;
    for f in 0..p.len() - 1 {
        for j in 0..NUM_JOINTS {
            sum += crate::motion::kinematics::norm(crate::motion::kinematics::sub(p[f + 1][j], p[f][j]));
        }
    }
    sum * m.fps / ((p.len() - 1) * NUM_JOINTS) as f64
}

/// Foot height sanity numbers of one clip (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FootHeightStats {
    /// Estimated floor ([`floor_height`]), absolute height in canonical world (mocap floors sit near 0).
    pub floor_m: f64,
    /// Mean over frames of the lower foot's lowest point above the floor (the supporting foot:
    /// near 0 for grounded motion, large for floating motion).
    pub mean_lowest_m: f64,
    /// Mean over foot-frames of each foot's lowest point above the floor.
    pub mean_foot_m: f64,
    /// Fraction of foot-frames whose lowest point is within [`CONTACT_HEIGHT_M`] of the floor.
    pub contact_fraction: f64,
}

/// Foot heights above the estimated floor; all NaN for an empty clip.
pub fn foot_height_stats(m: &CanonicalMotion) -> FootHeightStats {
    if m.is_empty() {
        return FootHeightStats { floor_m: f64::NAN, mean_lowest_m: f64::NAN, mean_foot_m: f64::NAN, contact_fraction: f64::NAN };
    }
    let pts = foot_points(m);
    let floor = floor_of(&pts);
    let n = m.len() as f64;
    let h = |k: usize, f: usize| lowest(&pts[k][f]).0 - floor;
    let mean_lowest_m = (0..m.len()).map(|f| h(0, f).min(h(1, f))).sum::<f64>() / n;
    let mean_foot_m = (0..m.len()).map(|f| h(0, f) + h(1, f)).sum::<f64>() / (2.0 * n);
    let contacts = (0..m.len()).map(|f| (h(0, f) < CONTACT_HEIGHT_M) as usize + (h(1, f) < CONTACT_HEIGHT_M) as usize).sum::<usize>();
    FootHeightStats { floor_m: floor, mean_lowest_m, mean_foot_m, contact_fraction: contacts as f64 / (2.0 * n) }
}

/// One authored key pose: the frame it is placed at and its local rotations (hip: world rotation).
#[derive(Clone, Debug)]
pub struct KeyPose {
    pub frame: usize,
    pub rot: [Mat3; NUM_JOINTS],
    /// Joints the animator actually posed in this key.
    pub posed: [bool; NUM_JOINTS],
}

/// Root-relative joint positions (joint minus hip, world orientation), metres.
fn root_relative(p: &[Vec3; NUM_JOINTS]) -> [Vec3; NUM_JOINTS] {
    let hip = p[0];
    p.map(|q| to_m(crate::motion::kinematics::sub(q, hip)))
}

/// Key-pose error, metres: L2 distance between the key's root-relative joint positions (joint
/// minus hip, world orientation kept, so hip yaw counts; the key is posed by FK with the hip at
/// the origin) and the output's at the key's frame. Returns (mean over the posed joints of all
/// keys, mean over all 19 joints of all keys), each a mean over (key, joint) pairs. Keys past the
/// end of `m` are skipped; NaN when nothing is left to average (e.g. no posed joints).
pub fn key_error(m: &CanonicalMotion, keys: &[KeyPose]) -> (f64, f64) {
    let (mut posed_sum, mut posed_n, mut all_sum, mut all_n) = (0.0, 0usize, 0.0, 0usize);
    for key in keys.iter().filter(|k| k.frame < m.len()) {
        let pose = CanonicalMotion { fps: m.fps, rot: vec![key.rot], root: vec![[0.0; 3]] };
        let want = root_relative(&pose.world(0).1);
        let got = root_relative(&m.world(key.frame).1);
        for j in 0..NUM_JOINTS {
            let d = crate::motion::kinematics::norm(crate::motion::kinematics::sub(want[j], got[j]));
            all_sum += d;
            all_n += 1;
            if key.posed[j] {
                posed_sum += d;
                posed_n += 1;
            }
        }
    }
    (mean_or_nan(posed_sum, posed_n), mean_or_nan(all_sum, all_n))
}

/// Key rotation error, degrees: the angle between each posed joint's rotation in the key and in
/// the output at the key's frame (each joint's own rotation, the hip's in world orientation),
/// mean over (key, posed joint) pairs. These rotations are what an animator posed; [`key_error`]'s
/// positions also move with every unposed joint above a posed one (the spine above a posed
/// shoulder). Keys past the end of `m` are skipped; NaN when nothing is left to average.
pub fn key_rotation_error(m: &CanonicalMotion, keys: &[KeyPose]) -> f64 {
    use crate::motion::kinematics::{mat_mul, rotation_angle_deg, transpose};
    let (mut sum, mut n) = (0.0, 0usize);
    for key in keys.iter().filter(|k| k.frame < m.len()) {
        for j in (0..NUM_JOINTS).filter(|&j| key.posed[j]) {
            sum += rotation_angle_deg(&mat_mul(&transpose(&key.rot[j]), &m.rot[key.frame][j]));
            n += 1;
        }
    }
    mean_or_nan(sum, n)
}

/// Key error by body side, metres: as [`key_error`] over the posed joints, split into the left
/// side's joints (names starting with `l`: collar, arm, hand, leg, foot) and the right side's
/// (`r`). Returns (left, right), each a mean over (key, joint) pairs; NaN for a side no key poses.
pub fn key_error_sides(m: &CanonicalMotion, keys: &[KeyPose]) -> (f64, f64) {
    let side = |prefix: char| -> [bool; NUM_JOINTS] { std::array::from_fn(|j| CANONICAL[j].name.starts_with(prefix)) };
    let (left, right) = (side('l'), side('r'));
    let (mut sum, mut n) = ([0.0f64; 2], [0usize; 2]);
    for key in keys.iter().filter(|k| k.frame < m.len()) {
        let pose = CanonicalMotion { fps: m.fps, rot: vec![key.rot], root: vec![[0.0; 3]] };
        let want = root_relative(&pose.world(0).1);
        let got = root_relative(&m.world(key.frame).1);
        for j in (0..NUM_JOINTS).filter(|&j| key.posed[j]) {
            let d = crate::motion::kinematics::norm(crate::motion::kinematics::sub(want[j], got[j]));
            for (s, mask) in [left, right].iter().enumerate() {
                if mask[j] {
                    sum[s] += d;
                    n[s] += 1;
                }
            }
        }
    }
    (mean_or_nan(sum[0], n[0]), mean_or_nan(sum[1], n[1]))
}

/// `sum / n`, NaN for nothing to average (the key errors' "no key poses that").
fn mean_or_nan(sum: f64, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

// ---------------------------------------------------------------------------------------------
// Joint motion in the hip's frame

/// Positions of the 18 joints other than the hip in the hip's frame, metres, every frame:
/// `q_j = R_hipᵀ (p_j − p_hip)` (world translation and the hip's rotation taken out, so only
/// the body's own motion is left).
pub fn hip_frame_positions(m: &CanonicalMotion) -> Vec<Vec<Vec3>> {
    use crate::motion::kinematics::{mat_vec, sub, transpose};
    (0..m.len())
        .map(|f| {
            let (rot, pos) = m.world(f);
            let inv = transpose(&rot[0]);
            (1..NUM_JOINTS).map(|j| to_m(mat_vec(&inv, sub(pos[j], pos[0])))).collect()
        })
        .collect()
}

/// Mean joint speed in the hip's frame, m/s: mean over the 18 non-hip joints and frame pairs of
/// `|| q(f+1) − q(f) || · fps` with `q` from [`hip_frame_positions`]. 0 for clips under 2 frames.
/// Over-smoothed motion scores below real motion; jittery motion above.
pub fn local_joint_speed(m: &CanonicalMotion) -> f64 {
    local_joint_speeds(m).iter().sum::<f64>() / (NUM_JOINTS - 1) as f64
}

/// Each non-hip joint's mean speed in the hip's frame, m/s (index j − 1 for joint j): the terms
/// [`local_joint_speed`] averages. All 0 for clips under 2 frames.
pub fn local_joint_speeds(m: &CanonicalMotion) -> [f64; NUM_JOINTS - 1] {
    let q = hip_frame_positions(m);
    let mut speeds = [0.0; NUM_JOINTS - 1];
    if q.len() < 2 {
        return speeds;
    }
    for w in q.windows(2) {
        for (s, (a, b)) in speeds.iter_mut().zip(w[0].iter().zip(&w[1])) {
            *s += crate::motion::kinematics::norm(crate::motion::kinematics::sub(*b, *a));
        }
    }
    speeds.map(|s| s * m.fps / (q.len() - 1) as f64)
}

/// Values per frame of [`pose_speed_features`]: 18 hip-frame positions (3 each) and 18 speeds.
pub const POSE_SPEED_DIM: usize = 4 * (NUM_JOINTS - 1);

/// Per-frame pose-speed features for frames f = 1..N: the 18 non-hip joints' hip-frame positions
/// (metres, [`hip_frame_positions`], 54 values) followed by their speeds in that frame
/// (`|| q(f) − q(f−1) || · fps`, m/s, 18 values). Empty for clips under 2 frames.
pub fn pose_speed_features(m: &CanonicalMotion) -> Vec<Vec<f64>> {
    let q = hip_frame_positions(m);
    (1..q.len())
        .map(|f| {
            let mut row = Vec::with_capacity(POSE_SPEED_DIM);
            row.extend(q[f].iter().flatten());
            row.extend(
                q[f].iter().zip(&q[f - 1]).map(|(a, b)| crate::motion::kinematics::norm(crate::motion::kinematics::sub(*a, *b)) * m.fps),
            );
            row
        })
        .collect()
}

/// Pose-speed FD: [`frechet_distance`] between the per-frame [`pose_speed_features`] of every
/// frame of the clips in `a` and of every frame of the clips in `b` (squared metres and m/s;
/// no learned encoder involved). 0 for identical sets; NaN when either set has no frames.
pub fn pose_speed_fd(a: &[CanonicalMotion], b: &[CanonicalMotion]) -> f64 {
    let pool = |x: &[CanonicalMotion]| -> Vec<Vec<f64>> { x.iter().flat_map(pose_speed_features).collect() };
    let (pa, pb) = (pool(a), pool(b));
    if pa.is_empty() || pb.is_empty() {
        return f64::NAN;
    }
    frechet_distance(&pa, &pb)
}

// ---------------------------------------------------------------------------------------------
// Fréchet distance

/// Square matrix, row-major rows.
pub type Matrix = Vec<Vec<f64>>;

/// Mean and unbiased covariance (divisor n - 1, or 1 for a single sample) of row vectors.
pub fn mean_cov(x: &[Vec<f64>]) -> (Vec<f64>, Matrix) {
    let d = x.first().map_or(0, |r| r.len());
    let n = x.len();
    let mut mu = vec![0.0; d];
    for r in x {
        assert_eq!(r.len(), d, "feature vectors of different lengths");
        for (m, v) in mu.iter_mut().zip(r) {
            *m += v;
        }
    }
    for m in &mut mu {
        *m /= n.max(1) as f64;
    }
    let mut cov = vec![vec![0.0; d]; d];
    for r in x {
        let c: Vec<f64> = r.iter().zip(&mu).map(|(v, m)| v - m).collect();
        for i in 0..d {
            for j in i..d {
                cov[i][j] += c[i] * c[j];
            }
        }
    }
    let div = (n.max(2) - 1) as f64;
    for i in 0..d {
        for j in i..d {
            cov[i][j] /= div;
            cov[j][i] = cov[i][j];
        }
    }
    (mu, cov)
}

/// Eigen-decomposition of a symmetric matrix by cyclic Jacobi rotations: returns eigenvalues
/// (unsorted) and the matrix whose columns are the matching unit eigenvectors, so
/// `a = V diag(λ) Vᵀ`. The input is symmetrised first ((a + aᵀ)/2).
pub fn sym_eigen(a: &Matrix) -> (Vec<f64>, Matrix) {
    let n = a.len();
    let mut a: Matrix = (0..n).map(|i| (0..n).map(|j| 0.5 * (a[i][j] + a[j][i])).collect()).collect();
    let mut v: Matrix = (0..n).map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect()).collect();
    let total: f64 = a.iter().flatten().map(|x| x * x).sum();
    for _sweep in 0..100 {
        let off: f64 = (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).map(|(i, j)| a[i][j] * a[i][j]).sum();
        if off <= 1e-30 * total || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p][q];
                if apq == 0.0 || apq.abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
                let t = if theta >= 0.0 { 1.0 } else { -1.0 } / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // A <- Jᵀ A J with J the (p, q) rotation [[c, s], [-s, c]].
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i][i]).collect(), v)
}

fn mat_mul_n(a: &Matrix, b: &Matrix) -> Matrix {
    let n = a.len();
    let m = b.first().map_or(0, |r| r.len());
    let mut out = vec![vec![0.0; m]; n];
    for i in 0..n {
        for (k, aik) in a[i].iter().enumerate() {
            if *aik == 0.0 {
                continue;
            }
            for j in 0..m {
                out[i][j] += aik * b[k][j];
            }
        }
    }
    out
}

/// Square root of a symmetric positive semi-definite matrix via [`sym_eigen`]:
/// `V diag(sqrt(max(λ, 0))) Vᵀ` (negative round-off eigenvalues clamp to 0).
pub fn sqrt_psd(a: &Matrix) -> Matrix {
    let (l, v) = sym_eigen(a);
    let n = a.len();
    let mut out = vec![vec![0.0; n]; n];
    for k in 0..n {
        let s = l[k].max(0.0).sqrt();
        if s == 0.0 {
            continue;
        }
        for i in 0..n {
            let vik = v[i][k] * s;
            for j in 0..n {
                out[i][j] += vik * v[j][k];
            }
        }
    }
    out
}

/// `Tr((Ca Cb)^{1/2})` for PSD `Ca`, `Cb`, computed as `Σ sqrt(eig(√Ca Cb √Ca))`: the matrix
/// `√Ca Cb √Ca` is symmetric PSD and similar to `Ca Cb`, so this avoids non-symmetric square roots.
pub fn trace_sqrt_product(ca: &Matrix, cb: &Matrix) -> f64 {
    let s = sqrt_psd(ca);
    let m = mat_mul_n(&mat_mul_n(&s, cb), &s);
    sym_eigen(&m).0.iter().map(|l| l.max(0.0).sqrt()).sum()
}

/// Fréchet distance between Gaussians fitted to two sets of feature vectors (FID when the
/// features come from the FID encoder in `eval::encoder`): `||μa - μb||² + Tr(Ca + Cb - 2 (Ca Cb)^{1/2})`, in
/// squared feature units, with unbiased covariances. Clamped at 0 against round-off.
pub fn frechet_distance(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let (ma, ca) = mean_cov(a);
    let (mb, cb) = mean_cov(b);
    frechet_of_gaussians((&ma, &ca), (&mb, &cb))
}

/// [`frechet_distance`] between two Gaussians given by mean and covariance.
pub fn frechet_of_gaussians((ma, ca): (&[f64], &Matrix), (mb, cb): (&[f64], &Matrix)) -> f64 {
    assert_eq!(ma.len(), mb.len(), "feature sets of different dimension");
    let dmu: f64 = ma.iter().zip(mb).map(|(x, y)| (x - y).powi(2)).sum();
    let tr: f64 = (0..ca.len()).map(|i| ca[i][i] + cb[i][i]).sum();
    (dmu + tr - 2.0 * trace_sqrt_product(ca, cb)).max(0.0)
}

/// A FID value with its bootstrap interval.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FidEstimate {
    /// FID of the full sets.
    pub fid: f64,
    /// 2.5th and 97.5th percentiles of the bootstrap FIDs (a 95% percentile interval).
    pub lo: f64,
    pub hi: f64,
}

/// FID of `gen` against `real` with a 95% percentile bootstrap interval over `reps` resamples;
/// every resample draws both sets with replacement at their own sizes, from a ChaCha8 rng seeded
/// with `seed`. `reps == 0` gives lo = hi = fid. Bootstrap FIDs tend to sit above `fid` (a
/// resample holds only ~63% distinct samples, which inflates FID's finite-sample bias), so the
/// interval need not contain `fid`.
pub fn bootstrap_fid(gen: &[Vec<f64>], real: &[Vec<f64>], reps: usize, seed: u64) -> FidEstimate {
    let fid = frechet_distance(gen, real);
    if reps == 0 || gen.is_empty() || real.is_empty() {
        return FidEstimate { fid, lo: fid, hi: fid };
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let draw =
        |x: &[Vec<f64>], rng: &mut ChaCha8Rng| -> Vec<Vec<f64>> { (0..x.len()).map(|_| x[rng.gen_range(0..x.len())].clone()).collect() };
    let fids: Vec<f64> = (0..reps)
        .map(|_| {
            let g = draw(gen, &mut rng);
            let r = draw(real, &mut rng);
            frechet_distance(&g, &r)
        })
        .collect();
    FidEstimate { fid, lo: percentile(&fids, 2.5), hi: percentile(&fids, 97.5) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::kinematics::{axis_rotation, IDENTITY};

    const FPS: f64 = 20.0;

    /// The hip walks forward and turns while the left arm swings up and down (about z) by `amp` degrees.
    fn swinging(frames: usize, amp: f64, phase: f64) -> CanonicalMotion {
        let arm = index_of("lShldr").unwrap();
        let mut rot = Vec::new();
        let mut root = Vec::new();
        for f in 0..frames {
            let t = f as f64 / FPS;
            let mut r = [IDENTITY; NUM_JOINTS];
            r[0] = axis_rotation(1, 40.0 * t);
            r[arm] = axis_rotation(2, amp * (6.0 * t + phase).sin());
            rot.push(r);
            root.push([100.0 * t, 85.0, 30.0 * t]);
        }
        CanonicalMotion { fps: FPS, rot, root }
    }

    #[test]
    fn hip_frame_takes_out_the_root_and_its_turn() {
        // Rest pose, hip moving and turning: nothing moves in the hip's frame.
        let mut m = swinging(30, 0.0, 0.0);
        assert!(local_joint_speed(&m) < 1e-9, "{}", local_joint_speed(&m));
        let q = hip_frame_positions(&m);
        assert_eq!((q.len(), q[0].len()), (30, NUM_JOINTS - 1));
        // The rest pose in the hip's frame is the rest offsets (metres).
        let abdomen = index_of("abdomen").unwrap();
        for k in 0..3 {
            assert!((q[7][abdomen - 1][k] - CANONICAL[abdomen].offset[k] * 0.01).abs() < 1e-9);
        }
        // A swinging arm moves; the same swing on a still hip moves at the same speed.
        m = swinging(30, 40.0, 0.3);
        let moving = local_joint_speed(&m);
        assert!(moving > 0.05, "{moving}");
        for r in &mut m.root {
            *r = [0.0, 85.0, 0.0];
        }
        for (f, r) in m.rot.iter_mut().enumerate() {
            r[0] = axis_rotation(1, 3.0 * f as f64);
        }
        assert!((local_joint_speed(&m) - moving).abs() < 1e-9);
        assert_eq!(local_joint_speed(&swinging(1, 40.0, 0.0)), 0.0);
    }

    #[test]
    fn pose_speed_fd_is_zero_for_identical_sets_and_positive_otherwise() {
        let a: Vec<CanonicalMotion> = (0..4).map(|i| swinging(40, 30.0 + 5.0 * i as f64, i as f64)).collect();
        let feats = pose_speed_features(&a[0]);
        assert_eq!((feats.len(), feats[0].len()), (39, POSE_SPEED_DIM));
        let same = pose_speed_fd(&a, &a.clone());
        assert!(same.abs() < 1e-6, "identical sets: {same}");
        let slower: Vec<CanonicalMotion> = (0..4).map(|i| swinging(40, 10.0 + 5.0 * i as f64, i as f64)).collect();
        let d = pose_speed_fd(&a, &slower);
        assert!(d > 1e-3, "different sets: {d}");
        // Symmetric, and larger for a larger difference.
        assert!((pose_speed_fd(&slower, &a) - d).abs() < 1e-6 * d.max(1.0));
        let still: Vec<CanonicalMotion> = (0..4).map(|i| swinging(40, 0.5, i as f64)).collect();
        assert!(pose_speed_fd(&a, &still) > d);
        assert!(pose_speed_fd(&a, &[]).is_nan());
    }

    #[test]
    fn key_error_sides_split_the_posed_joints() {
        let m = CanonicalMotion { fps: FPS, rot: vec![[IDENTITY; NUM_JOINTS]; 5], root: vec![[0.0, 85.0, 0.0]; 5] };
        let j = |n: &str| index_of(n).unwrap();
        // The key swings the left shoulder 90° and the right one 30°; the output stays at rest.
        let mut rot = [IDENTITY; NUM_JOINTS];
        rot[j("lShldr")] = axis_rotation(2, 90.0);
        rot[j("rShldr")] = axis_rotation(2, 30.0);
        let mut posed = [false; NUM_JOINTS];
        for n in ["hip", "lShldr", "lForeArm", "rShldr", "rForeArm"] {
            posed[j(n)] = true;
        }
        let key = KeyPose { frame: 2, rot, posed };
        let (left, right) = key_error_sides(&m, std::slice::from_ref(&key));
        // A shoulder's own position does not move with its rotation; the forearm's does, by the
        // chord 2 r sin(angle / 2), r the offset's distance from the z axis it turns about.
        let o = CANONICAL[j("lForeArm")].offset;
        let arm = o[0].hypot(o[1]) * 0.01;
        let chord = |deg: f64| 2.0 * arm * (deg.to_radians() / 2.0).sin();
        assert!((left - chord(90.0) / 2.0).abs() < 1e-9, "{left}");
        assert!((right - chord(30.0) / 2.0).abs() < 1e-9, "{right}");
        // Both sides pose two joints, the hip has no error: the sides average to the posed KE.
        let (ke, _) = key_error(&m, std::slice::from_ref(&key));
        assert!(((left + right) * 2.0 / 5.0 - ke).abs() < 1e-9, "{left} {right} {ke}");
        // A key posing only the left thigh has no right side.
        let mut only_left = KeyPose { frame: 1, rot: [IDENTITY; NUM_JOINTS], posed: [false; NUM_JOINTS] };
        only_left.posed[j("lThigh")] = true;
        let (l, r) = key_error_sides(&m, &[only_left]);
        assert!(l.abs() < 1e-12, "{l}");
        assert!(r.is_nan());
    }
}
