//! Foot contact cleanup: planted feet stay put, the rest of the body is left alone.

use unblock::motion::contact::{lock_feet, plants, MERGE_GAP_S};
use unblock::motion::kinematics::{axis_rotation, mat_mul, rotation_angle_deg, transpose, IDENTITY};
use unblock::motion::retarget::CanonicalMotion;
use unblock::motion::skeleton::{index_of, NUM_JOINTS};

const FPS: f64 = 20.0;

/// A crouched stance (knees bent 40°) whose hips glide forward `glide_cm` over one second: both
/// feet slide along the floor with them. With `lift_right`, the right foot is held 20 cm up.
fn gliding_crouch(glide_cm: f64, lift_right: bool) -> CanonicalMotion {
    let frames = 20;
    let mut rot = Vec::new();
    let mut root = Vec::new();
    for f in 0..frames {
        let mut r = [IDENTITY; NUM_JOINTS];
        for side in ["l", "r"] {
            r[index_of(&format!("{side}Thigh")).unwrap()] = axis_rotation(0, -20.0);
            r[index_of(&format!("{side}Shin")).unwrap()] = axis_rotation(0, 40.0);
            r[index_of(&format!("{side}Foot")).unwrap()] = axis_rotation(0, -20.0);
        }
        if lift_right {
            r[index_of("rThigh").unwrap()] = axis_rotation(0, -60.0);
            r[index_of("rShin").unwrap()] = axis_rotation(0, 80.0);
        }
        rot.push(r);
        root.push([0.0, 80.0, glide_cm * f as f64 / (frames - 1) as f64]);
    }
    CanonicalMotion { fps: FPS, rot, root }
}

fn ankle(m: &CanonicalMotion, f: usize, side: &str) -> [f64; 3] {
    m.world(f).1[index_of(&format!("{side}Foot")).unwrap()]
}

#[test]
fn a_sliding_planted_foot_is_pinned_and_keeps_its_height_and_rotation() {
    let before = gliding_crouch(10.0, false);
    let mut after = before.clone();
    assert!(lock_feet(&mut after) > 0);
    for side in ["l", "r"] {
        let slid = (ankle(&before, 19, side)[2] - ankle(&before, 0, side)[2]).abs();
        assert!(slid > 9.0, "the fixture's foot slides {slid} cm");
        let z: Vec<f64> = (0..20).map(|f| ankle(&after, f, side)[2]).collect();
        let spread = z.iter().cloned().fold(f64::MIN, f64::max) - z.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread < 0.5, "{side} ankle still moves {spread:.2} cm: {z:?}");
        let foot = index_of(&format!("{side}Foot")).unwrap();
        for f in 0..20 {
            assert!((ankle(&after, f, side)[1] - ankle(&before, f, side)[1]).abs() < 0.5, "{side} ankle height changed at {f}");
            let (wb, wa) = (before.world(f).0[foot], after.world(f).0[foot]);
            assert!(rotation_angle_deg(&mat_mul(&transpose(&wb), &wa)) < 0.01, "{side} foot turned at {f}");
        }
    }
    // The hips and everything above them are untouched.
    assert_eq!(after.root, before.root);
    for f in 0..20 {
        for j in ["hip", "abdomen", "chest", "neck", "head", "lShldr", "rForeArm"] {
            let j = index_of(j).unwrap();
            assert_eq!(after.rot[f][j], before.rot[f][j]);
        }
    }
}

#[test]
fn a_foot_off_the_floor_and_a_fast_slide_are_left_alone() {
    let before = gliding_crouch(10.0, true);
    let mut after = before.clone();
    lock_feet(&mut after);
    let r_thigh = index_of("rThigh").unwrap();
    for f in 0..20 {
        assert_eq!(after.rot[f][r_thigh], before.rot[f][r_thigh], "the lifted foot moved at {f}");
    }
    // 3 m in one second: a swing, not a planted foot.
    let before = gliding_crouch(300.0, false);
    let mut after = before.clone();
    assert_eq!(lock_feet(&mut after), 0);
    assert_eq!(after.rot, before.rot);
}

#[test]
fn a_straight_leg_through_the_floor_bends_its_knee_forward_and_the_hips_stay() {
    use unblock::motion::contact::lift_feet_to_floor;
    let mut m = gliding_crouch(0.0, false);
    for side in ["l", "r"] {
        for j in ["Thigh", "Shin", "Foot"] {
            m.rot[0][index_of(&format!("{side}{j}")).unwrap()] = IDENTITY;
        }
    }
    let lowest = |m: &CanonicalMotion| m.world_points(0).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let floor = lowest(&m) + 8.0;
    let root = m.root[0];
    let left_over = lift_feet_to_floor(&mut m, 0, floor);
    assert!(left_over < 0.1, "still {left_over} cm below");
    assert!(lowest(&m) > floor - 0.1, "lowest point {} under the floor {floor}", lowest(&m));
    assert_eq!(m.root[0], root, "the hips moved");
    // Knees forward of the hips and ankles behind the knees: a human knee, not a hyperextension.
    let (_, pos) = m.world(0);
    for side in ["l", "r"] {
        let (hip, knee, ankle) = (
            pos[index_of(&format!("{side}Thigh")).unwrap()],
            pos[index_of(&format!("{side}Shin")).unwrap()],
            pos[index_of(&format!("{side}Foot")).unwrap()],
        );
        assert!(knee[2] > hip[2] && ankle[2] < knee[2], "{side}: hip {hip:?} knee {knee:?} ankle {ankle:?}");
    }
}

#[test]
fn contacts_a_short_gap_apart_are_one_plant() {
    let c = |s: &str| s.chars().map(|ch| ch == '#').collect::<Vec<bool>>();
    assert_eq!(plants(&c("..###..##....#"), 2), vec![2..9, 13..14]);
    assert_eq!(plants(&c("..###..##....#"), 1), vec![2..5, 7..9, 13..14]);
    assert_eq!(plants(&c("#...#"), 3), vec![0..5]);
    assert!(plants(&c("...."), 3).is_empty());
}

/// The gliding crouch with the right foot lifted over `lifted` frames.
fn flicker(lifted: std::ops::Range<usize>) -> CanonicalMotion {
    let mut m = gliding_crouch(10.0, false);
    let lift = gliding_crouch(10.0, true);
    for f in lifted {
        m.rot[f] = lift.rot[f];
    }
    m
}

#[test]
fn a_foot_that_flickers_off_the_floor_stays_on_one_spot_and_a_step_does_not() {
    // Two frames up in the middle of a plant (0.1 s): one plant, one anchor, held through the
    // gap too, so the foot stays on one spot (two anchors would be 5 cm apart).
    let mut after = flicker(9..11);
    lock_feet(&mut after);
    let z: Vec<f64> = (0..20).map(|f| ankle(&after, f, "r")[2]).collect();
    let spread = z.iter().cloned().fold(f64::MIN, f64::max) - z.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread < 0.5, "right ankle moves {spread:.2} cm across a {} s flicker: {z:?}", 2.0 / FPS);
    // Up for longer than MERGE_GAP_S: two plants, each where its own part of the glide was.
    let gap = (MERGE_GAP_S * FPS) as usize + 2;
    let mut after = flicker(5..5 + gap);
    lock_feet(&mut after);
    let moved = ankle(&after, 19, "r")[2] - ankle(&after, 0, "r")[2];
    assert!(moved > 3.0, "the two plants share an anchor: the ankle moved {moved:.2} cm");
}

/// Two seconds of the gliding crouch (hips forward 20 cm/s) in which the right leg, planted for
/// the first second, lifts over the next half second along a smooth (cosine) ramp.
fn step_off() -> CanonicalMotion {
    let frames = 40;
    let mut rot = Vec::new();
    let mut root = Vec::new();
    for f in 0..frames {
        let mut r = [IDENTITY; NUM_JOINTS];
        let lift = ((f as f64 - 20.0) / 10.0).clamp(0.0, 1.0);
        let s = 0.5 - 0.5 * (std::f64::consts::PI * lift).cos();
        for side in ["l", "r"] {
            let s = if side == "r" { s } else { 0.0 };
            r[index_of(&format!("{side}Thigh")).unwrap()] = axis_rotation(0, -20.0 - 40.0 * s);
            r[index_of(&format!("{side}Shin")).unwrap()] = axis_rotation(0, 40.0 + 40.0 * s);
            r[index_of(&format!("{side}Foot")).unwrap()] = axis_rotation(0, -20.0);
        }
        rot.push(r);
        root.push([0.0, 80.0, 20.0 * f as f64 / FPS]);
    }
    CanonicalMotion { fps: FPS, rot, root }
}

/// Largest third difference of the `side` ankle's world position over the clip, cm per frame³.
fn peak_ankle_jerk(m: &CanonicalMotion, side: &str) -> f64 {
    let p: Vec<[f64; 3]> = (0..m.len()).map(|f| ankle(m, f, side)).collect();
    p.windows(4)
        .map(|w| (0..3).map(|a| (w[3][a] - 3.0 * w[2][a] + 3.0 * w[1][a] - w[0][a]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max)
}

#[test]
fn a_foot_leaving_its_plant_eases_out_without_a_jerk() {
    let before = step_off();
    let mut after = before.clone();
    lock_feet(&mut after);
    // Pinned through the plant...
    let z: Vec<f64> = (0..16).map(|f| ankle(&after, f, "r")[2]).collect();
    let spread = z.iter().cloned().fold(f64::MIN, f64::max) - z.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread < 0.5, "right ankle moves {spread:.2} cm while planted: {z:?}");
    // ...and let go without a jolt: going from still to the glide's speed takes some jerk, but
    // not the kink of a linear ease (12× the sampled foot's peak; smoothed, 7×).
    let (sampled, locked) = (peak_ankle_jerk(&before, "r"), peak_ankle_jerk(&after, "r"));
    assert!(locked < 9.0 * sampled, "peak ankle jerk {locked:.2} against the sampled foot's {sampled:.2} cm/frame³");
}
