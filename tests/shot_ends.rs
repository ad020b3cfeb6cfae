//! Shot ends (issue 26): the first and last keys stay on their frames, only inner keys are
//! retimed, and `retime_ends` (sidecar or flag) lets them move again. The pin itself
//! ([`pin_end_keys`]), the report's retiming ([`retime`]), and whole shots with a tiny model.

use unblock::detail::{self, DetailOptions, DetailRequest, Shot};
use unblock::model::progress::Silent;
use unblock::model::refine::{end_keys, pin_end_keys, retime, ModelKey, WindowProblem, PIN_EASE_FRAMES};
use unblock::model::Prior;
use unblock::motion::features::{rot_offset, FEATURE_DIM};
use unblock::motion::kinematics::{mat_mul, rotation_angle_deg, transpose};
use unblock::motion::skeleton::NUM_JOINTS;

use common::tiny_model;
mod common;

const FRAMES: usize = 60;

fn key(frame: i64, value: f32, posed: &[usize]) -> ModelKey {
    let mut p = [false; NUM_JOINTS];
    posed.iter().for_each(|&j| p[j] = true);
    ModelKey { frame, pose: vec![value; FEATURE_DIM], tolerance: [1.0; NUM_JOINTS], posed: p }
}

#[test]
fn end_keys_are_the_shots_first_and_last_inside_the_window() {
    let keys = vec![key(-5, 0.0, &[0]), key(10, 0.0, &[0]), key(30, 0.0, &[0]), key(59, 0.0, &[0])];
    let problem = WindowProblem { valid: FRAMES, keys, carried: Vec::new() };
    // Key 0 sits before this window (a later window of a long shot): not pinned here.
    assert_eq!(end_keys(&problem), vec![3]);
    let one = WindowProblem { valid: FRAMES, keys: vec![key(0, 0.0, &[0])], carried: Vec::new() };
    assert_eq!(end_keys(&one), vec![0]);
}

#[test]
fn a_pinned_key_is_hit_exactly_and_the_correction_fades_out() {
    let mut rows = vec![0.0f32; FRAMES * FEATURE_DIM];
    let k = key(0, 1.0, &[2]);
    pin_end_keys(&mut rows, FRAMES, &[(&k, k.pose.as_slice())]);
    let at = |f: usize, d: usize| rows[f * FEATURE_DIM + d];
    let posed = rot_offset(2);
    let unposed = rot_offset(5);
    // Root and posed joint take the key at its frame; an unposed joint is left alone.
    assert_eq!((at(0, 0), at(0, 1), at(0, posed)), (1.0, 1.0, 1.0));
    assert_eq!(at(0, unposed), 0.0);
    // The correction falls monotonically to nothing at PIN_EASE_FRAMES.
    let fade: Vec<f32> = (0..=PIN_EASE_FRAMES).map(|f| at(f, posed)).collect();
    assert!(fade.windows(2).all(|w| w[1] < w[0]), "{fade:?}");
    assert!(at(PIN_EASE_FRAMES, posed).abs() < 1e-6 && at(PIN_EASE_FRAMES + 5, posed) == 0.0);
}

#[test]
fn retiming_keeps_the_ends_unless_asked() {
    // Rows whose every value is the frame number; keys whose pose matches frame `value`.
    let rows: Vec<f32> = (0..FRAMES).flat_map(|f| std::iter::repeat_n(f as f32, FEATURE_DIM)).collect();
    let keys = vec![key(0, 4.0, &[0]), key(30, 33.0, &[0]), key(59, 55.0, &[0])];
    assert_eq!(retime(&keys, &rows, FRAMES, 10, false), vec![0, 33, 59]);
    assert_eq!(retime(&keys, &rows, FRAMES, 10, true), vec![4, 33, 55]);
}

/// The reported shift of each key of `samples/NAME` detailed with `request` by a tiny model.
fn shifts(name: &str, sidecar: Option<&str>, request: &DetailRequest) -> (Vec<i64>, Shot, detail::Detailed) {
    let model = tiny_model();
    let prior = Prior::load(model.path()).unwrap();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("samples").join(name);
    let bytes = std::fs::read(&path).unwrap();
    let shot = Shot::parse(&path, &bytes, sidecar.map(str::as_bytes)).unwrap();
    let opts = DetailOptions::resolve(&shot, &DetailRequest { steps: Some(10), ..request.clone() }).unwrap();
    let done = detail::detail(&prior, &shot, &opts, &mut Silent).unwrap();
    (done.report.keys.iter().map(|k| k.shift_frames).collect(), shot, done)
}

#[test]
fn a_detailed_shot_starts_and_ends_on_its_keys() {
    // walk is 126 frames at 30 fps: several model windows, so the last key is pinned in the
    // last window and the first in the first.
    let (shift, shot, done) = shifts("walk.bvh", None, &DetailRequest::default());
    assert_eq!((shift[0], *shift.last().unwrap()), (0, 0), "{shift:?}");
    let out = shot.mapping.to_canonical(&done.bvh);
    let first = &shot.blocking.keys[0];
    let last = shot.blocking.keys.last().unwrap();
    assert_eq!(first.frame, 0);
    assert_eq!(done.report.keys.last().unwrap().detailed_frame, last.frame);
    // The output's first frame holds the first key's posed joints (the tolerance lets them move
    // towards U's proposal by at most 1 - 0.85 of the way; a fresh model's proposals are far).
    for j in (0..NUM_JOINTS).filter(|&j| first.posed[j]) {
        let err = rotation_angle_deg(&mat_mul(&transpose(&shot.canonical.rot[0][j]), &out.rot[0][j]));
        assert!(err.is_finite() && err < 45.0, "joint {j} is {err:.1} deg off the first key");
    }
    assert_eq!(done.report.sampler.retime_ends, false);
}

#[test]
fn retime_ends_in_the_sidecar_or_the_request_frees_the_ends() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/walk.bvh");
    let bvh = std::fs::read(&path).unwrap();
    let sidecar = std::fs::read_to_string(path.with_extension("toml")).unwrap();
    let resolved = |sidecar: &str, request: DetailRequest| {
        let shot = Shot::parse(&path, &bvh, Some(sidecar.as_bytes())).unwrap();
        DetailOptions::resolve(&shot, &request).unwrap().sampler.retime_ends
    };
    assert!(!resolved(&sidecar, DetailRequest::default()));
    assert!(resolved(&format!("retime_ends = true\n{sidecar}"), DetailRequest::default()));
    assert!(resolved(&sidecar, DetailRequest { retime_ends: true, ..DetailRequest::default() }));
    // A value that is not a boolean is refused, naming the sidecar, line and column.
    let err = Shot::parse(&path, &bvh, Some(b"retime_ends = 3\n")).map(|_| ()).unwrap_err().to_string();
    assert!(err.contains("walk.toml:1:15") && err.contains("boolean"), "{err}");
}
