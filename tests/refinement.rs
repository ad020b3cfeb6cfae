//! Constraint refinement's use of U's proposal: U is unconditioned and trained on windows turned
//! to every heading, so a proposal is put in the key's place (planar root and heading) before it
//! is matched and blended ([`proposal_in_place_of`]).

use unblock::model::refine::proposal_in_place_of;
use unblock::motion::features::{rot_offset, FEATURE_DIM};
use unblock::motion::kinematics::{axis_rotation, mat_mul, mat_to_6d, mat_vec, rotation_angle_deg, sixd_to_mat, transpose, Mat3};

fn row_with_hips(root: [f32; 3], hips: &Mat3, fill: f32) -> Vec<f32> {
    let mut row = vec![fill; FEATURE_DIM];
    row[..3].copy_from_slice(&root);
    let o = rot_offset(0);
    for (d, v) in mat_to_6d(hips).iter().enumerate() {
        row[o + d] = *v as f32;
    }
    row
}

fn hips_of(row: &[f32]) -> Mat3 {
    let o = rot_offset(0);
    sixd_to_mat(&row[o..o + 6].iter().map(|&v| v as f64).collect::<Vec<_>>())
}

#[test]
fn a_proposal_takes_the_keys_place_and_heading_and_keeps_its_own_pose() {
    let key = row_with_hips([1.5, 0.95, -2.0], &axis_rotation(1, 30.0), 0.25);
    // U faces 200° away, leans 12° forward, stands 3 m off and 8 cm lower.
    let lean = axis_rotation(0, 12.0);
    let u_hips = mat_mul(&axis_rotation(1, 200.0), &lean);
    let u = row_with_hips([-1.0, 0.87, 1.0], &u_hips, 0.5);
    let out = proposal_in_place_of(&key, &u);
    // The key's planar root; U's height and every joint below the hips.
    assert_eq!((out[0], out[2]), (1.5, -2.0));
    assert_eq!(out[1], 0.87);
    assert!(out[rot_offset(1)..].iter().all(|&v| v == 0.5));
    // The hips: U's lean, turned to the key's heading.
    let want = mat_mul(&axis_rotation(1, 30.0), &lean);
    let err = rotation_angle_deg(&mat_mul(&transpose(&want), &hips_of(&out)));
    assert!(err < 0.01, "hips off by {err}°");
    // The lean survives: the hips' up axis is still 12° from vertical.
    let up = mat_vec(&hips_of(&out), [0.0, 1.0, 0.0]);
    assert!((up[1].acos().to_degrees() - 12.0).abs() < 0.01);
}

#[test]
fn a_proposal_bent_double_still_takes_the_keys_heading() {
    // Forward axis near vertical: the heading comes from the side axis.
    let key = row_with_hips([0.0, 0.9, 0.0], &axis_rotation(1, -70.0), 0.0);
    let bent = mat_mul(&axis_rotation(1, 100.0), &axis_rotation(0, 85.0));
    let out = proposal_in_place_of(&key, &row_with_hips([2.0, 0.5, 2.0], &bent, 0.0));
    let want = mat_mul(&axis_rotation(1, -70.0), &axis_rotation(0, 85.0));
    let err = rotation_angle_deg(&mat_mul(&transpose(&want), &hips_of(&out)));
    assert!(err < 0.5, "hips off by {err}°");
}
