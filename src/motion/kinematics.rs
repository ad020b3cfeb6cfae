//! Rotations and forward kinematics.
//!
//! Conventions: column vectors, `Mat3` is row-major `m[row][col]`; a BVH joint with channels
//! `Zrotation Xrotation Yrotation` has local rotation `Rz * Rx * Ry` (the order the channels are
//! listed); joint world transform = parent world * translate(t) * rotation, with t = offset + position
//! channels or, for files whose position channels are translations, the channels alone.
//! 6D rotation (Zhou et al. 2019) = the first two columns of the matrix.

pub type Vec3 = [f64; 3];
pub type Mat3 = [[f64; 3]; 3];
/// Unit quaternion `[w, x, y, z]`.
pub type Quat = [f64; 4];

pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}
pub fn normalize(a: Vec3) -> Vec3 {
    let n = norm(a);
    if n < 1e-12 {
        a
    } else {
        scale(a, 1.0 / n)
    }
}

pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    m
}
pub fn transpose(a: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[j][i];
        }
    }
    m
}
pub fn mat_vec(a: &Mat3, v: Vec3) -> Vec3 {
    [dot(a[0], v), dot(a[1], v), dot(a[2], v)]
}

/// Rotation by `deg` degrees about axis 0 (x), 1 (y) or 2 (z).
pub fn axis_rotation(axis: usize, deg: f64) -> Mat3 {
    let (s, c) = deg.to_radians().sin_cos();
    match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

/// Euler angles (degrees, in channel order) to a matrix: `R = R_order[0] * R_order[1] * R_order[2]`.
pub fn euler_to_mat(order: [usize; 3], angles_deg: [f64; 3]) -> Mat3 {
    let a = axis_rotation(order[0], angles_deg[0]);
    let b = axis_rotation(order[1], angles_deg[1]);
    let c = axis_rotation(order[2], angles_deg[2]);
    mat_mul(&mat_mul(&a, &b), &c)
}

/// Inverse of [`euler_to_mat`] for any of the six Tait-Bryan orders; middle angle in [-90, 90].
pub fn mat_to_euler(order: [usize; 3], m: &Mat3) -> [f64; 3] {
    let [a, b, c] = order;
    // Even permutations of (x, y, z) flip no signs.
    let even = (a + 1) % 3 == b;
    let sign = if even { 1.0 } else { -1.0 };
    let beta = (sign * m[a][c]).clamp(-1.0, 1.0).asin();
    let cos_beta = m[a][a].hypot(m[a][b]);
    let (alpha, gamma) = if cos_beta > 1e-12 {
        ((-sign * m[b][c]).atan2(m[c][c]), (-sign * m[a][b]).atan2(m[a][a]))
    } else {
        // Gimbal lock: only alpha + gamma (or alpha - gamma) is determined; put it all in alpha.
        ((sign * m[c][b]).atan2(m[b][b]), 0.0)
    };
    [alpha.to_degrees(), beta.to_degrees(), gamma.to_degrees()]
}

pub fn mat_to_quat(m: &Mat3) -> Quat {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s]
    };
    quat_normalize(q)
}

pub fn quat_normalize(q: Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

pub fn quat_to_mat(q: Quat) -> Mat3 {
    let [w, x, y, z] = quat_normalize(q);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// Spherical interpolation along the shorter arc.
pub fn slerp(a: Quat, b: Quat, t: f64) -> Quat {
    let mut d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
    let b = if d < 0.0 {
        d = -d;
        [-b[0], -b[1], -b[2], -b[3]]
    } else {
        b
    };
    if d > 0.9995 {
        return quat_normalize([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]), a[3] + t * (b[3] - a[3])]);
    }
    let theta = d.acos();
    let s = theta.sin();
    let wa = ((1.0 - t) * theta).sin() / s;
    let wb = (t * theta).sin() / s;
    [wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2], wa * a[3] + wb * b[3]]
}

pub fn slerp_mat(a: &Mat3, b: &Mat3, t: f64) -> Mat3 {
    quat_to_mat(slerp(mat_to_quat(a), mat_to_quat(b), t))
}

/// The first two columns of `m`: `[m00, m10, m20, m01, m11, m21]`.
pub fn mat_to_6d(m: &Mat3) -> [f64; 6] {
    [m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1]]
}

/// Gram-Schmidt back to a rotation; also re-orthonormalises a blended or predicted 6D value.
pub fn sixd_to_mat(r: &[f64]) -> Mat3 {
    let a1 = [r[0], r[1], r[2]];
    let a2 = [r[3], r[4], r[5]];
    let b1 = if norm(a1) < 1e-9 { [1.0, 0.0, 0.0] } else { normalize(a1) };
    let mut b2 = sub(a2, scale(b1, dot(b1, a2)));
    if norm(b2) < 1e-9 {
        b2 = if b1[0].abs() < 0.9 { cross(b1, [1.0, 0.0, 0.0]) } else { cross(b1, [0.0, 1.0, 0.0]) };
    }
    let b2 = normalize(b2);
    let b3 = cross(b1, b2);
    [[b1[0], b2[0], b3[0]], [b1[1], b2[1], b3[1]], [b1[2], b2[2], b3[2]]]
}

/// Angle of a rotation in degrees (0 for identity).
pub fn rotation_angle_deg(m: &Mat3) -> f64 {
    (((m[0][0] + m[1][1] + m[2][2]) - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Smallest rotation taking direction `from` to direction `to` (identity when either has no
/// length: a zero-length bone has no direction to align).
pub fn rotation_between(from: Vec3, to: Vec3) -> Mat3 {
    if !(norm(from) > 1e-9 && norm(to) > 1e-9) {
        return IDENTITY;
    }
    let f = normalize(from);
    let t = normalize(to);
    let c = dot(f, t);
    if c > 1.0 - 1e-12 {
        return IDENTITY;
    }
    if c < -1.0 + 1e-12 {
        // 180 degrees about any axis perpendicular to `f`.
        let p = if f[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
        let axis = normalize(cross(f, p));
        return quat_to_mat([0.0, axis[0], axis[1], axis[2]]);
    }
    let axis = cross(f, t);
    let s = norm(axis);
    let axis = scale(axis, 1.0 / s);
    let half = c.clamp(-1.0, 1.0).acos() / 2.0;
    let (sh, ch) = half.sin_cos();
    quat_to_mat([ch, axis[0] * sh, axis[1] * sh, axis[2] * sh])
}

/// World rotations and positions from local ones; parents must come before children.
pub fn forward_kinematics(parents: &[Option<usize>], local_rot: &[Mat3], local_trans: &[Vec3]) -> (Vec<Mat3>, Vec<Vec3>) {
    let n = parents.len();
    let mut rot = Vec::with_capacity(n);
    let mut pos = Vec::with_capacity(n);
    for j in 0..n {
        match parents[j] {
            None => {
                rot.push(local_rot[j]);
                pos.push(local_trans[j]);
            }
            Some(p) => {
                let r: Mat3 = rot[p];
                pos.push(add(pos[p], mat_vec(&r, local_trans[j])));
                rot.push(mat_mul(&r, &local_rot[j]));
            }
        }
    }
    (rot, pos)
}
