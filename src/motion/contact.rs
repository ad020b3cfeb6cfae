//! Foot contact cleanup: a foot that touches the floor stays where it touched it.
//!
//! Contacts are the foot-skate metric's own ([`metrics::foot_skate`]): the foot's lowest point
//! (ankle or toe) within [`metrics::CONTACT_HEIGHT_M`] of the clip's floor. A run of at least
//! [`MIN_CONTACT_S`] of such frames, slower than [`LOCK_SPEED_MS`] (a swinging foot skimming the
//! floor is not a contact), is pinned: the ankle's horizontal position is held at the run's mean,
//! by two-bone IK on thigh and shin that keeps the foot's world rotation, eased in and out over
//! [`EASE_S`]. Runs less than [`MERGE_GAP_S`] apart are one plant. Inside a plant the pin is
//! exact; in the eases the pins' horizontal corrections are low-passed at [`PIN_SMOOTH_HZ`]
//! before the IK, so no pin starts or ends with a jolt. Heights are left alone here;
//! [`lift_feet_to_floor`] is the ground fix's leg IK.

use std::ops::Range;

use crate::motion::kinematics::{add, cross, dot, mat_mul, mat_vec, norm, normalize, rotation_between, scale, sub, transpose, Mat3, Vec3};
use crate::motion::retarget::CanonicalMotion;
use crate::motion::skeleton::{index_of, parents};
use crate::motion::{filter, metrics};

/// Shortest contact that is pinned, seconds.
pub const MIN_CONTACT_S: f64 = 0.1;
/// Fastest horizontal speed (m/s) of a touching foot still taken as planted. Chosen on 30
/// held-out bench clips (README, Results): 1 m/s pinned too little (the sampler's feet slide
/// faster than that), 2.5 m/s brought FootSkate from 0.51 to 0.24 (real 0.17) and joint speed
/// from 0.70 to 0.98 × real, 3 m/s began to pin swinging feet (pose-speed FD rose).
pub const LOCK_SPEED_MS: f64 = 2.5;
/// Time over which a pin is eased in before a contact and out after it, seconds. Chosen with
/// the legs' low-pass after the lock ([`crate::model::cleanup::LEG_HZ`]) on 30 held-out bench
/// clips at `detail`'s default tolerances of the time (unposed 0.5) (README, Results): 0.2 / 0.3 / 0.4 / 0.5 s with legs at
/// 5 Hz gave FootSkate 0.144 / 0.115 / 0.096 / 0.085, Jitter 130 / 132 / 133 / 135, joint speed
/// 0.901 / 0.917 / 0.932 / 0.945 × real and pose-speed FD 0.95 / 0.98 / 1.03 / 1.11. Before the
/// pins' corrections were smoothed ([`PIN_SMOOTH_HZ`]) and the legs filtered, a longer ease
/// raised the legs' jerk.
pub const EASE_S: f64 = 0.4;
/// Contacts of one foot less than this apart are one plant, pinned to one anchor. The sampler's
/// planted feet flicker over the contact thresholds (a frame or two a little high, or sliding
/// faster than [`LOCK_SPEED_MS`]); pinned piece by piece, each piece to its own mean, the ankle
/// jumped from anchor to anchor and the legs' IK with it (shins and feet at 3× real's jerk).
/// On 30 held-out bench clips (README, Results) joining gaps up to 0.15 s took FootSkate
/// 0.193 → 0.145 and Jitter 219 → 197; 0.3 s scored better still (0.110, 188) but glued feet
/// through real steps: in samples/walk both legs trailed behind the hips for a few frames.
pub const MERGE_GAP_S: f64 = 0.15;
/// Cut-off (Hz) of the zero-phase low-pass on each foot's pin correction (the horizontal move
/// from where the sampler put the ankle to where the pin holds it) in the eases; inside a plant
/// the correction stays exact. Unfiltered, a pin's linear ease started and stopped its
/// correction with a kink, and two pins whose eases overlap handed over with a step: after the other low-passes, the lock took the shins' and feet's jerk to 2.1–2.4× real's
/// (`examples/jitter_probe.rs`). On 30 held-out bench clips at `detail`'s default tolerances of the time (unposed 0.5)
/// (README, Results), filtering every frame at 8 / 6 / 5 / 4 / 3 Hz took Jitter 162 → 159 / 149
/// / 145 / 142 / 137, PS-FD 1.14 → 1.06 / 1.01 / 1.00 / 0.98 / 0.98, FootSkate 0.142 → 0.143 /
/// 0.141 / 0.146 / 0.160 / 0.185 and joint speed 0.918 → 0.920 / 0.916 / 0.910 / 0.897 / 0.871
/// × real: 6 Hz is the lowest cut-off that costs neither. Kept exact on contact frames, 6 Hz
/// gave Jitter 148, PS-FD 1.02, FootSkate 0.137, speed 0.918; exact on the gaps joined into a
/// plant as well (a foot that flickers up inside a plant swayed 6 cm with them filtered), the
/// same to three figures (with this session's 0.4 s ease and legs' low-pass: FootSkate 0.0963
/// against 0.0960, the rest equal).
pub const PIN_SMOOTH_HZ: f64 = 6.0;

/// Pins both feet through their contacts; returns how many foot-frames were moved.
pub fn lock_feet(m: &mut CanonicalMotion) -> usize {
    if m.len() < 3 {
        return 0;
    }
    let points = metrics::foot_points(m);
    let floor = metrics::floor_of(&points);
    if !floor.is_finite() {
        return 0;
    }
    let min_run = (MIN_CONTACT_S * m.fps).ceil().max(2.0) as usize;
    let ease = (EASE_S * m.fps).round() as usize;
    let merge_gap = (MERGE_GAP_S * m.fps).round() as usize;
    let mut moved = 0;
    for (side, foot) in ["l", "r"].iter().enumerate() {
        let joints = [format!("{foot}Thigh"), format!("{foot}Shin"), format!("{foot}Foot")].map(|n| index_of(&n).unwrap());
        let pts = &points[side];
        let n = pts.len();
        let speed = |f: usize| {
            let (a, b) = if f + 1 < n { (f, f + 1) } else { (f - 1, f) };
            let (_, k) = metrics::lowest(&pts[a]);
            ((pts[b][k][0] - pts[a][k][0]).powi(2) + (pts[b][k][2] - pts[a][k][2]).powi(2)).sqrt() * m.fps
        };
        let contact: Vec<bool> =
            (0..n).map(|f| metrics::lowest(&pts[f]).0 - floor < metrics::CONTACT_HEIGHT_M && speed(f) < LOCK_SPEED_MS).collect();
        // Each frame's pin: (weight, anchor) of the strongest plant reaching it.
        // The metric's points are metres; the ankle is their first (no second pass of FK).
        let ankles: Vec<Vec3> = pts.iter().map(|p| scale(p[0], 100.0)).collect();
        let mut pin: Vec<(f64, Vec3)> = vec![(0.0, [0.0; 3]); n];
        for Range { start, end } in plants(&contact, merge_gap).into_iter().filter(|r| r.len() >= min_run) {
            let anchor = scale(ankles[start..end].iter().fold([0.0; 3], |s, a| add(s, *a)), 1.0 / (end - start) as f64);
            let lo = start.saturating_sub(ease);
            let hi = (end + ease).min(n);
            for (g, p) in pin.iter_mut().enumerate().take(hi).skip(lo) {
                let outside = if g < start { start - g } else { (g + 1).saturating_sub(end) };
                let w = 1.0 - outside as f64 / (ease + 1) as f64;
                if w > p.0 {
                    *p = (w, anchor);
                }
            }
        }
        // Each frame's horizontal correction (x, z), smoothed over the clip.
        let mut correction: Vec<f32> = pin
            .iter()
            .zip(&ankles)
            .flat_map(|(&(w, anchor), a)| [(w * (anchor[0] - a[0])) as f32, (w * (anchor[2] - a[2])) as f32])
            .collect();
        let exact = correction.clone();
        filter::low_pass(&mut correction, 2, &[0, 1], PIN_SMOOTH_HZ, m.fps);
        // Inside a plant (its contacts and the gaps joined into it) the pin is exact.
        for g in (0..n).filter(|&g| pin[g].0 >= 1.0) {
            correction[2 * g..2 * g + 2].copy_from_slice(&exact[2 * g..2 * g + 2]);
        }
        for (g, c) in correction.chunks(2).enumerate() {
            // The smoothed correction spills a little past the eases; where it is under 0.01 cm
            // and no pin reaches, the frame stays as sampled.
            if pin[g].0 <= 0.0 && c[0].abs().max(c[1].abs()) < 0.01 {
                continue;
            }
            let a = ankles[g];
            two_bone_ik(m, g, joints, [a[0] + c[0] as f64, a[1], a[2] + c[1] as f64]);
            moved += 1;
        }
    }
    moved
}

/// The runs of contact frames, as frame ranges, with runs at most `max_gap` frames apart joined
/// into one (the frames between them included).
pub fn plants(contact: &[bool], max_gap: usize) -> Vec<Range<usize>> {
    let mut runs: Vec<Range<usize>> = Vec::new();
    let mut f = 0;
    while f < contact.len() {
        if !contact[f] {
            f += 1;
            continue;
        }
        let start = f;
        while f < contact.len() && contact[f] {
            f += 1;
        }
        match runs.last_mut() {
            Some(last) if start - last.end <= max_gap => last.end = f,
            _ => runs.push(start..f),
        }
    }
    runs
}

/// Brings feet that go below `floor_cm` at frame `f` back onto it by bending their legs (IK,
/// the hips stay where they are: their height is what the animator keyed); returns how far the
/// body's lowest point is still below the floor (a hand, or a leg too short to reach).
pub fn lift_feet_to_floor(m: &mut CanonicalMotion, f: usize, floor_cm: f64) -> f64 {
    for foot in ["l", "r"] {
        let joints = [format!("{foot}Thigh"), format!("{foot}Shin"), format!("{foot}Foot")].map(|n| index_of(&n).unwrap());
        let (world, pos) = m.world(f);
        let toe =
            add(pos[joints[2]], mat_vec(&world[joints[2]], crate::motion::skeleton::CANONICAL[joints[2]].end_site.unwrap_or([0.0; 3])));
        let below = floor_cm - pos[joints[2]][1].min(toe[1]);
        if below > 0.0 {
            let ankle = pos[joints[2]];
            two_bone_ik(m, f, joints, [ankle[0], ankle[1] + below, ankle[2]]);
        }
    }
    floor_cm - m.world_points(f).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min)
}

/// Turns thigh and shin of frame `f` so the ankle (`joints[2]`) reaches `target` (as close as
/// the leg's length allows), keeping the foot's world rotation.
fn two_bone_ik(m: &mut CanonicalMotion, f: usize, [thigh, shin, foot]: [usize; 3], target: Vec3) {
    let (world, pos) = m.world(f);
    let (a, b, c) = (pos[thigh], pos[shin], pos[foot]);
    let (upper, lower) = (norm(sub(b, a)), norm(sub(c, b)));
    if upper < 1e-6 || lower < 1e-6 {
        return;
    }
    let reach = norm(sub(target, a)).clamp((upper - lower).abs() + 1e-3, upper + lower - 1e-3);
    // The knee: open or close it about its hinge until thigh-to-ankle is `reach` long.
    let (to_hip, to_ankle) = (sub(a, b), sub(c, b));
    let mut hinge = cross(to_hip, to_ankle);
    if norm(hinge) < 1e-6 {
        // A straight leg: bend it as a knee bends (the canonical shin flexes about the thigh's
        // +x, so the hinge of the interior angle is −x).
        hinge = mat_vec(&world[thigh], [-1.0, 0.0, 0.0]);
    }
    let hinge = normalize(hinge);
    let angle_now = (dot(to_hip, to_ankle) / (upper * lower)).clamp(-1.0, 1.0).acos();
    let angle_wanted = ((upper * upper + lower * lower - reach * reach) / (2.0 * upper * lower)).clamp(-1.0, 1.0).acos();
    let knee = axis_angle(hinge, angle_wanted - angle_now);
    let ankle = add(b, mat_vec(&knee, to_ankle));
    // The hip: swing the whole leg so the ankle points at the target.
    let swing = rotation_between(sub(ankle, a), sub(target, a));
    let thigh_world = mat_mul(&swing, &world[thigh]);
    let shin_world = mat_mul(&swing, &mat_mul(&knee, &world[shin]));
    let parent_world = parents()[thigh].map(|p| world[p]).unwrap_or(crate::motion::kinematics::IDENTITY);
    m.rot[f][thigh] = mat_mul(&transpose(&parent_world), &thigh_world);
    m.rot[f][shin] = mat_mul(&transpose(&thigh_world), &shin_world);
    m.rot[f][foot] = mat_mul(&transpose(&shin_world), &world[foot]);
}

/// Rotation by `angle` radians about the unit vector `axis` (Rodrigues).
fn axis_angle(axis: Vec3, angle: f64) -> Mat3 {
    let (s, c) = angle.sin_cos();
    let [x, y, z] = axis;
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}
