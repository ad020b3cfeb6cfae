//! Detailing blocking files (library and `unblock detail` / `unblock sample`), with a tiny fresh
//! model saved to a temp dir so nothing depends on the shipped weights. Output quality is not
//! tested here, behaviour is: files, frame counts, keys, determinism, imposed keys, errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use unblock::detail::{self, DetailOptions, Shot};
use unblock::model::cleanup::Cleanup;
use unblock::model::progress::Silent;
use unblock::model::refine::{MethodParams, SamplerConfig};
use unblock::model::Prior;
use unblock::motion::bvh::Bvh;
use unblock::motion::kinematics::{mat_mul, rotation_angle_deg, transpose};
use unblock::motion::skeleton::{self, CANONICAL, NUM_JOINTS};

use common::tiny_model;
mod common;

// ---------------------------------------------------------------------------------------------
// helpers

fn prior(dir: &Path) -> Prior {
    Prior::load(dir).unwrap()
}

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The blocking samples (samples/*.bvh, not the detailed outputs beside them).
fn samples() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(manifest_dir().join("samples"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            name.ends_with(".bvh") && !name.contains(".detailed")
        })
        .collect();
    v.sort();
    assert_eq!(v.len(), 4, "expected 4 blocking samples, found {v:?}");
    v
}

fn sample(name: &str) -> PathBuf {
    manifest_dir().join("samples").join(name)
}

fn opts(method: MethodParams, seed: u64) -> DetailOptions {
    DetailOptions { method, sampler: SamplerConfig::fast(), tolerance: None, seed, output_fps: None }
}

const METHODS: [(&str, MethodParams); 7] = [
    ("refine", MethodParams::Refine { running: false }),
    ("refine-running", MethodParams::Refine { running: true }),
    ("no-tolerance", MethodParams::NoTolerance),
    ("blend", MethodParams::Blend),
    ("softmask", MethodParams::SoftMask { width_frames: 10.0 }),
    ("guidance", MethodParams::Guidance { w: 1.0 }),
    ("inbetween", MethodParams::Inbetween),
];

/// Everything before the MOTION line.
fn hierarchy(text: &str) -> &str {
    let i = text.find("\nMOTION").expect("a MOTION section");
    &text[..i]
}

/// The `Frame Time:` line.
fn frame_time_line(text: &str) -> &str {
    text.lines().find(|l| l.starts_with("Frame Time:")).expect("a Frame Time line")
}

fn unblock(args: &[&str]) -> Output {
    unblock_in(args, None)
}

fn unblock_in(args: &[&str], cwd: Option<&Path>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_unblock"));
    c.args(args);
    if let Some(d) = cwd {
        c.current_dir(d);
    }
    c.output().expect("the unblock binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Key frames `unblock inspect` shows for a file.
fn inspect_keys(path: &Path) -> Vec<usize> {
    let o = unblock(&["inspect", s(path)]);
    assert!(o.status.success(), "inspect {} failed: {}", path.display(), stderr(&o));
    stdout(&o)
        .lines()
        .filter_map(|l| {
            let rest = l.trim().strip_prefix("frame ")?;
            let (frame, _) = rest.split_once("posed:")?;
            frame.trim().parse().ok()
        })
        .collect()
}

/// Sets rotation channel `channel` of `joint` to `deg` in `frames`.
fn set_rotation(bvh: &mut Bvh, joint: &str, channel: &str, deg: f64, frames: std::ops::Range<usize>) {
    let j = &bvh.joints[bvh.joint_index(joint).unwrap()];
    let c = j.first_channel + j.channels.iter().position(|c| c.name() == channel).unwrap();
    for f in frames {
        bvh.frame_mut(f)[c] = deg;
    }
}

/// A stepped blocking on the template rig: `frames` frames at 30 fps, keys at `keys` (each key's
/// pose held until the next), a different pose per key.
fn stepped_blocking(frames: usize, keys: &[usize]) -> Bvh {
    stepped_blocking_at(frames, 30.0, keys)
}

fn stepped_blocking_at(frames: usize, fps: f64, keys: &[usize]) -> Bvh {
    let mut bvh = skeleton::template_bvh(frames, fps);
    for (i, &k) in keys.iter().enumerate() {
        let end = keys.get(i + 1).copied().unwrap_or(frames);
        let a = 10.0 + 15.0 * i as f64;
        set_rotation(&mut bvh, "lShldr", "Zrotation", -60.0 + a, k..end);
        set_rotation(&mut bvh, "rShldr", "Zrotation", 60.0 - a, k..end);
        set_rotation(&mut bvh, "lThigh", "Xrotation", -a, k..end);
        set_rotation(&mut bvh, "rShin", "Xrotation", a, k..end);
        let hip_x = bvh.joints[0].first_channel;
        for f in k..end {
            bvh.frame_mut(f)[hip_x] = 5.0 * i as f64;
        }
    }
    bvh
}

/// Names of the files in `dir`, sorted.
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

/// Checks a detailed shot against its input: same hierarchy text, frame count and frame time,
/// every key reported with its detailed frame within ±0.5 s, metrics finite.
fn check_detailed(path: &Path, shot: &Shot, done: &detail::Detailed, expected_keys: &[usize], label: &str) {
    let input = std::fs::read_to_string(path).unwrap();
    let output = done.bvh.to_text();
    assert_eq!(hierarchy(&output), hierarchy(&input), "{label}: {}: hierarchy text differs", path.display());
    assert_eq!(done.bvh.num_frames(), shot.bvh.num_frames(), "{label}: {}: frame count", path.display());
    assert_eq!(frame_time_line(&output), frame_time_line(&input), "{label}: {}: frame time", path.display());
    assert!(done.bvh.motion.iter().all(|v| v.is_finite()), "{label}: {}: non-finite motion values", path.display());
    // The written text parses back with the same shape.
    let back = Bvh::parse(output.as_bytes(), Path::new("out.bvh")).unwrap();
    assert_eq!(back.num_frames(), shot.bvh.num_frames());

    let r = &done.report;
    assert_eq!(r.schema, detail::REPORT_SCHEMA);
    assert_eq!(r.frames, shot.bvh.num_frames(), "{label}");
    assert!(r.windows >= 1, "{label}");
    let authored: Vec<usize> = r.keys.iter().map(|k| k.authored_frame).collect();
    assert_eq!(authored, expected_keys, "{label}: {}: report keys vs inspect", path.display());
    let search = (0.5 * shot.bvh.fps()).round() as i64;
    for k in &r.keys {
        assert!(k.detailed_frame < r.frames, "{label}: {k:?}");
        assert!(
            (k.detailed_frame as i64 - k.authored_frame as i64).abs() <= search,
            "{label}: {}: key {k:?} moved more than 0.5 s",
            path.display()
        );
        assert_eq!(k.shift_frames, k.detailed_frame as i64 - k.authored_frame as i64, "{label}: {k:?}");
        assert!(k.key_error_m.is_finite() && k.key_error_m >= 0.0, "{label}: {k:?}");
        assert!(k.key_error_all_m.is_finite() && k.key_error_all_m >= 0.0, "{label}: {k:?}");
        assert!(k.tolerance.is_finite() && (0.0..=1.0).contains(&k.tolerance), "{label}: {k:?}");
        assert!(k.posed.iter().any(|p| p == "hip"), "{label}: hip is always posed: {k:?}");
    }
    assert!(r.metrics.foot_skate.is_finite() && (0.0..=1.0).contains(&r.metrics.foot_skate), "{label}: {:?}", r.metrics);
    assert!(r.metrics.jitter.is_finite() && r.metrics.jitter >= 0.0, "{label}: {:?}", r.metrics);
    if let Some(x) = r.metrics.seam_jitter_ratio {
        assert!(x.is_finite(), "{label}: {:?}", r.metrics);
    }
    assert!(r.timing.total_s.is_finite() && r.timing.sampling_s.is_finite());
}

fn run_method_on_every_sample(name: &str, method: MethodParams) {
    let model = tiny_model();
    let prior = prior(model.path());
    for path in samples() {
        let shot = Shot::open(&path).unwrap();
        let expected = inspect_keys(&path);
        let shot_keys: Vec<usize> = shot.blocking.keys.iter().map(|k| k.frame).collect();
        assert_eq!(shot_keys, expected, "{}: Shot keys vs inspect", path.display());
        let done =
            detail::detail(&prior, &shot, &opts(method, 0), &mut Silent).unwrap_or_else(|e| panic!("{name} on {}: {e:#}", path.display()));
        assert_eq!(done.report.method, method.name());
        check_detailed(&path, &shot, &done, &expected, name);
    }
}

// ---------------------------------------------------------------------------------------------
// every method on every sample

#[test]
fn method_refine_on_every_sample() {
    run_method_on_every_sample(METHODS[0].0, METHODS[0].1);
}

#[test]
fn method_refine_running_on_every_sample() {
    run_method_on_every_sample(METHODS[1].0, METHODS[1].1);
}

#[test]
fn method_no_tolerance_on_every_sample() {
    run_method_on_every_sample(METHODS[2].0, METHODS[2].1);
}

#[test]
fn method_blend_on_every_sample() {
    run_method_on_every_sample(METHODS[3].0, METHODS[3].1);
}

#[test]
fn method_softmask_on_every_sample() {
    run_method_on_every_sample(METHODS[4].0, METHODS[4].1);
}

#[test]
fn method_guidance_on_every_sample() {
    run_method_on_every_sample(METHODS[5].0, METHODS[5].1);
}

#[test]
fn method_inbetween_on_every_sample() {
    run_method_on_every_sample(METHODS[6].0, METHODS[6].1);
}

// ---------------------------------------------------------------------------------------------
// determinism

#[test]
fn same_seed_same_bytes_different_seed_different() {
    let model = tiny_model();
    let prior = prior(model.path());
    let shot = Shot::open(&sample("kick.bvh")).unwrap();
    for (name, method) in [METHODS[0], METHODS[3], METHODS[5]] {
        let a = detail::detail(&prior, &shot, &opts(method, 7), &mut Silent).unwrap().bvh.to_text();
        let b = detail::detail(&prior, &shot, &opts(method, 7), &mut Silent).unwrap().bvh.to_text();
        let c = detail::detail(&prior, &shot, &opts(method, 8), &mut Silent).unwrap().bvh.to_text();
        assert!(a == b, "{name}: same seed gave different output");
        assert!(a != c, "{name}: seeds 7 and 8 gave the same output");
    }
    // A long shot (two windows) too.
    let walk = Shot::open(&sample("walk.bvh")).unwrap();
    let a = detail::detail(&prior, &walk, &opts(METHODS[0].1, 1), &mut Silent).unwrap().bvh.to_text();
    let b = detail::detail(&prior, &walk, &opts(METHODS[0].1, 1), &mut Silent).unwrap().bvh.to_text();
    let c = detail::detail(&prior, &walk, &opts(METHODS[0].1, 2), &mut Silent).unwrap().bvh.to_text();
    assert!(a == b, "walk: same seed gave different output");
    assert!(a != c, "walk: different seeds gave the same output");
}

#[test]
fn cli_same_seed_same_file() {
    let model = tiny_model();
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("kick.bvh");
    std::fs::copy(sample("kick.bvh"), &input).unwrap();
    let run = |seed: &str, out: &str| {
        let out = dir.path().join(out);
        let o = unblock(&["detail", s(&input), "--model", s(model.path()), "--seed", seed, "--out", s(&out)]);
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read(&out).unwrap()
    };
    let a = run("5", "a.bvh");
    let b = run("5", "b.bvh");
    let c = run("6", "c.bvh");
    assert!(a == b, "same seed, different bytes");
    assert!(a != c, "different seeds, same bytes");
}

// ---------------------------------------------------------------------------------------------
// inbetween imposes the keys

#[test]
fn inbetween_imposes_posed_joints_at_keys() {
    let model = tiny_model();
    let prior = prior(model.path());
    // jump: 75 frames at 30 fps (one window); keys 0, 14, 24, 32, 42, 60 from its sidecar.
    let path = sample("jump.bvh");
    let shot = Shot::open(&path).unwrap();
    assert_eq!(shot.bvh.fps().round(), 30.0);
    let done = detail::detail(&prior, &shot, &opts(MethodParams::Inbetween, 0), &mut Silent).unwrap();
    let out = shot.mapping.to_canonical(&done.bvh);
    let mut checked = 0;
    // A file frame that is a multiple of 3 at 30 fps lands exactly on a model frame (20 fps).
    for key in shot.blocking.keys.iter().filter(|k| k.frame % 3 == 0) {
        let f = key.frame;
        for j in (0..NUM_JOINTS).filter(|&j| key.posed[j]) {
            let want = shot.canonical.rot[f][j];
            let got = out.rot[f][j];
            let err = rotation_angle_deg(&mat_mul(&transpose(&want), &got));
            assert!(err < 0.5, "key {f}, posed joint {}: output is {err:.3} deg from the key", CANONICAL[j].name);
            checked += 1;
        }
        // The hip translation is imposed too (root dims belong to the hip).
        let (a, b) = (shot.canonical.root[f], out.root[f]);
        let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        assert!(d < 0.5, "key {f}: root is {d:.3} cm from the key's");
    }
    assert!(checked >= 4, "too few posed joints checked ({checked})");

    // Control: a fresh model's plain `no-tolerance` output does not hit the keys this closely,
    // so the check above is meaningful.
    let free = detail::detail(&prior, &shot, &opts(MethodParams::NoTolerance, 0), &mut Silent).unwrap();
    let free = shot.mapping.to_canonical(&free.bvh);
    let worst = shot
        .blocking
        .keys
        .iter()
        .filter(|k| k.frame % 3 == 0)
        .flat_map(|k| (0..NUM_JOINTS).filter(|&j| k.posed[j]).map(move |j| (k.frame, j)))
        .map(|(f, j)| rotation_angle_deg(&mat_mul(&transpose(&shot.canonical.rot[f][j]), &free.rot[f][j])))
        .fold(0.0, f64::max);
    assert!(worst > 1.0, "no-tolerance output matches the keys exactly too ({worst} deg): the test proves nothing");
}

// ---------------------------------------------------------------------------------------------
// long and short shots

#[test]
fn long_shot_is_detailed_in_several_windows() {
    let model = tiny_model();
    let prior = prior(model.path());
    let path = sample("walk.bvh");
    let shot = Shot::open(&path).unwrap();
    assert!(shot.bvh.num_frames() as f64 / shot.bvh.fps() > 3.0, "walk.bvh should be longer than a window");
    let done = detail::detail(&prior, &shot, &opts(MethodParams::Refine { running: false }, 0), &mut Silent).unwrap();
    assert!(done.report.windows >= 2, "windows = {}", done.report.windows);
    let r = done.report.metrics.seam_jitter_ratio;
    assert!(r.is_some_and(|x| x.is_finite() && x >= 0.0), "seam_jitter_ratio = {r:?}");
    check_detailed(&path, &shot, &done, &inspect_keys(&path), "walk");
    // Model-rate output covers the whole shot (5 s at 20 fps).
    assert_eq!(done.model_rate.len(), 100);
}

#[test]
fn short_shots_are_single_windows_without_seams() {
    let model = tiny_model();
    let prior = prior(model.path());
    let dir = tempfile::tempdir().unwrap();
    // 1 s at 30 fps, three stepped keys.
    let path = dir.path().join("short.bvh");
    stepped_blocking(30, &[0, 10, 20]).save(&path).unwrap();
    let shot = Shot::open(&path).unwrap();
    assert_eq!(shot.blocking.keys.iter().map(|k| k.frame).collect::<Vec<_>>(), vec![0, 10, 20]);
    for (name, method) in METHODS {
        let done = detail::detail(&prior, &shot, &opts(method, 0), &mut Silent).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        check_detailed(&path, &shot, &done, &[0, 10, 20], name);
        assert_eq!(done.report.windows, 1);
        assert_eq!(done.report.metrics.seam_jitter_ratio, None);
        assert_eq!(done.model_rate.len(), 20, "1 s at 20 fps (frames 0..=19)");
    }
    // Two keys, a bit over half a second.
    let path2 = dir.path().join("two.bvh");
    stepped_blocking(20, &[0, 12]).save(&path2).unwrap();
    let shot2 = Shot::open(&path2).unwrap();
    let done = detail::detail(&prior, &shot2, &opts(MethodParams::Refine { running: false }, 0), &mut Silent).unwrap();
    check_detailed(&path2, &shot2, &done, &[0, 12], "two keys");
}

#[test]
fn other_frame_rates_keep_frames_and_keys() {
    let model = tiny_model();
    let prior = prior(model.path());
    let dir = tempfile::tempdir().unwrap();
    for (fps, frames, keys) in [(24.0, 48, vec![0, 12, 30]), (60.0, 150, vec![0, 40, 90, 130]), (25.0, 100, vec![0, 20, 60, 80])] {
        let path = dir.path().join(format!("shot{fps}.bvh"));
        stepped_blocking_at(frames, fps, &keys).save(&path).unwrap();
        let shot = Shot::open(&path).unwrap();
        assert_eq!(shot.blocking.keys.iter().map(|k| k.frame).collect::<Vec<_>>(), keys);
        let done = detail::detail(&prior, &shot, &opts(MethodParams::Refine { running: false }, 0), &mut Silent).unwrap();
        check_detailed(&path, &shot, &done, &keys, &format!("{fps} fps"));
        let seconds = (frames - 1) as f64 / fps;
        assert_eq!(done.model_rate.len(), (seconds * 20.0 + 1e-6).floor() as usize + 1, "{fps} fps");
        // And inbetween keeps the keys that land on the model grid. Without the ground fix: it
        // bends a posed knee where a fresh model's unposed foot dips below the floor.
        let mut exact = opts(MethodParams::Inbetween, 0);
        exact.sampler.ground_fix = false;
        let done = detail::detail(&prior, &shot, &exact, &mut Silent).unwrap();
        let out = shot.mapping.to_canonical(&done.bvh);
        for key in &shot.blocking.keys {
            let t = key.frame as f64 * 20.0 / fps;
            if (t - t.round()).abs() > 1e-9 {
                continue;
            }
            for j in (0..NUM_JOINTS).filter(|&j| key.posed[j]) {
                let err = rotation_angle_deg(&mat_mul(&transpose(&shot.canonical.rot[key.frame][j]), &out.rot[key.frame][j]));
                assert!(err < 0.5, "{fps} fps, key {}, joint {}: {err:.3} deg off", key.frame, CANONICAL[j].name);
            }
        }
    }
}

/// A key on the file's last frame whose model-rate frame rounds up past the last model frame
/// (32 frames at 30 fps: the last model frame is 20, key 31 -> round(20.67) = 21) is dropped from
/// the window, so `inbetween` does not impose it and refinement skips it.
#[test]
fn inbetween_imposes_a_key_on_the_last_frame() {
    let model = tiny_model();
    let prior = prior(model.path());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("end.bvh");
    stepped_blocking(32, &[0, 15, 31]).save(&path).unwrap();
    let shot = Shot::open(&path).unwrap();
    let done = detail::detail(&prior, &shot, &opts(MethodParams::Inbetween, 0), &mut Silent).unwrap();
    let out = shot.mapping.to_canonical(&done.bvh);
    let key = shot.blocking.keys.last().unwrap();
    assert_eq!(key.frame, 31);
    for j in (0..NUM_JOINTS).filter(|&j| key.posed[j]) {
        let err = rotation_angle_deg(&mat_mul(&transpose(&shot.canonical.rot[31][j]), &out.rot[31][j]));
        assert!(err < 0.5, "last key, joint {}: {err:.3} deg off", CANONICAL[j].name);
    }
}

#[test]
fn window_starts_cover_the_shot() {
    assert_eq!(detail::window_starts(20, 60), vec![0]);
    assert_eq!(detail::window_starts(60, 60), vec![0]);
    for n in [61, 100, 137, 200, 601] {
        let starts = detail::window_starts(n, 60);
        assert_eq!(starts[0], 0);
        assert_eq!(*starts.last().unwrap() + 60, n, "n={n}: {starts:?}");
        for w in starts.windows(2) {
            assert!(w[1] > w[0] && w[1] - w[0] <= 60 - detail::OVERLAP_FRAMES, "n={n}: {starts:?}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// output paths

#[test]
fn output_paths_default_samples_and_refusal() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("shot.bvh");
    std::fs::write(&input, "x").unwrap();
    assert_eq!(detail::output_paths(&input, None, 1).unwrap(), vec![dir.path().join("shot.detailed.bvh")]);
    let out = dir.path().join("out.bvh");
    assert_eq!(
        detail::output_paths(&input, Some(&out), 3).unwrap(),
        vec![dir.path().join("out.1.bvh"), dir.path().join("out.2.bvh"), dir.path().join("out.3.bvh")]
    );
    assert_eq!(
        detail::output_paths(&input, None, 2).unwrap(),
        vec![dir.path().join("shot.detailed.1.bvh"), dir.path().join("shot.detailed.2.bvh")]
    );
    assert_eq!(detail::report_path(&out), dir.path().join("out.report.json"));
    // Never over the input, however it is spelled.
    for same in [input.clone(), dir.path().join(".").join("shot.bvh"), dir.path().join("sub/../shot.bvh")] {
        std::fs::create_dir_all(dir.path().join("sub")).unwrap();
        let e = detail::output_paths(&input, Some(&same), 1).expect_err(&format!("{} accepted", same.display()));
        assert!(e.to_string().contains("refusing to write over the input"), "{e}");
    }
}

#[test]
fn cli_refuses_to_write_over_the_input() {
    let model = tiny_model();
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("kick.bvh");
    std::fs::copy(sample("kick.bvh"), &input).unwrap();
    let before = std::fs::read(&input).unwrap();
    let o = unblock(&["detail", s(&input), "--out", s(&input), "--model", s(model.path())]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("refusing to write over the input"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&input).unwrap(), before, "input was changed");
    // Relative spellings, from the input's folder.
    for out in ["./kick.bvh", "kick.bvh"] {
        let o = unblock_in(&["detail", "kick.bvh", "--out", out, "--model", s(model.path())], Some(dir.path()));
        assert!(!o.status.success(), "--out {out} accepted");
        assert!(stderr(&o).contains("refusing to write over the input"), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read(&input).unwrap(), before, "input was changed");
    assert_eq!(listing(dir.path()), vec!["kick.bvh"]);
}

// ---------------------------------------------------------------------------------------------
// CLI: detail

#[test]
fn cli_detail_writes_bvh_and_report_beside_the_input() {
    let model = tiny_model();
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("jump.bvh");
    std::fs::copy(sample("jump.bvh"), &input).unwrap();
    std::fs::copy(sample("jump.toml"), dir.path().join("jump.toml")).unwrap();
    let o = unblock(&["detail", s(&input), "--model", s(model.path())]);
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    let out = dir.path().join("jump.detailed.bvh");
    let report = dir.path().join("jump.detailed.report.json");
    assert_eq!(listing(dir.path()), vec!["jump.bvh", "jump.detailed.bvh", "jump.detailed.report.json", "jump.toml"]);
    let text = std::fs::read_to_string(&out).unwrap();
    let input_text = std::fs::read_to_string(&input).unwrap();
    assert_eq!(hierarchy(&text), hierarchy(&input_text));
    let bvh = Bvh::load(&out).unwrap();
    assert_eq!(bvh.num_frames(), 75);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["schema"], 1);
    assert_eq!(json["frames"], 75);
    assert_eq!(json["seed"], 3, "jump.toml sets seed = 3");
    assert_eq!(json["method"], "refine");
    assert_eq!(json["output"].as_str().unwrap(), out.display().to_string());
    let keys: Vec<u64> = json["keys"].as_array().unwrap().iter().map(|k| k["authored_frame"].as_u64().unwrap()).collect();
    assert_eq!(keys, vec![0, 14, 24, 32, 42, 60]);
    for k in json["keys"].as_array().unwrap() {
        for field in ["detailed_frame", "shift_frames", "tolerance", "tolerance_by_joint", "posed", "key_error_m", "key_error_all_m"] {
            assert!(k.get(field).is_some(), "key without {field}: {k}");
        }
    }
    // The [[key]] frame = 24 tolerance = 0.9 of jump.toml shows in the report.
    let k24 = json["keys"].as_array().unwrap().iter().find(|k| k["authored_frame"] == 24).unwrap();
    assert!((k24["tolerance"].as_f64().unwrap() - 0.9).abs() < 1e-6, "{k24}");
    assert!(json["metrics"]["jitter"].as_f64().unwrap().is_finite());
    assert!(stdout(&o).contains("wrote"), "{}", stdout(&o));

    // Running again over a folder that holds the output skips the output.
    let o = unblock(&["detail", s(&input), s(&out), "--model", s(model.path()), "--seed", "4"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("skipping"), "{}", stderr(&o));
}

#[test]
fn cli_detail_samples_writes_numbered_files() {
    let model = tiny_model();
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("kick.bvh");
    std::fs::copy(sample("kick.bvh"), &input).unwrap();
    let out = dir.path().join("out.bvh");
    let o = unblock(&[
        "detail",
        s(&input),
        "--out",
        s(&out),
        "--samples",
        "3",
        "--model",
        s(model.path()),
        "--method",
        "blend",
        "--tolerance",
        "0.7",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        listing(dir.path()),
        vec!["kick.bvh", "out.1.bvh", "out.1.report.json", "out.2.bvh", "out.2.report.json", "out.3.bvh", "out.3.report.json"]
    );
    let texts: Vec<String> = (1..=3).map(|i| std::fs::read_to_string(dir.path().join(format!("out.{i}.bvh"))).unwrap()).collect();
    assert!(texts[0] != texts[1] && texts[1] != texts[2], "the samples are identical");
    for i in 1..=3u64 {
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(format!("out.{i}.report.json"))).unwrap()).unwrap();
        assert_eq!(json["seed"], i - 1, "sample {i} uses seed + {}", i - 1);
        assert_eq!(json["method"], "blend");
        assert_eq!(json["method_label"], "blend c=0.7");
        for k in json["keys"].as_array().unwrap() {
            assert!((k["tolerance"].as_f64().unwrap() - 0.7).abs() < 1e-6, "{k}");
        }
    }
}

/// Runs `detail` on `files` (in `dir`) and asserts it fails, with `expect` in its message,
/// leaving the folder as it was.
fn assert_detail_fails(dir: &Path, model: &Path, files: &[&str], extra: &[&str], expect: &[&str]) -> String {
    let before = listing(dir);
    let mut args = vec!["detail".to_string()];
    args.extend(files.iter().map(|f| s(&dir.join(f)).to_string()));
    args.extend(["--model".to_string(), s(model).to_string()]);
    args.extend(extra.iter().map(|x| x.to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = unblock(&refs);
    let err = stderr(&o);
    assert!(!o.status.success(), "{files:?} {extra:?}: succeeded\n{}{err}", stdout(&o));
    for e in expect {
        assert!(err.contains(e), "{files:?} {extra:?}: message lacks {e:?}:\n{err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    eprintln!("{files:?} {extra:?}: {}", err.trim());
    assert_eq!(listing(dir), before, "{files:?} {extra:?}: wrote files");
    err
}

#[test]
fn cli_detail_rejects_bad_input_and_writes_nothing() {
    let model = tiny_model();
    let m = model.path();

    // Fewer than 2 keys: every frame identical, so only frame 0 is a key.
    {
        let dir = tempfile::tempdir().unwrap();
        skeleton::template_bvh(30, 30.0).save(&dir.path().join("still.bvh")).unwrap();
        assert_detail_fails(dir.path(), m, &["still.bvh"], &[], &["still.bvh", "at least 2 keys", "found 1"]);
    }
    // A sidecar key past the end.
    {
        let dir = tempfile::tempdir().unwrap();
        stepped_blocking(30, &[0, 10, 20]).save(&dir.path().join("shot.bvh")).unwrap();
        std::fs::write(dir.path().join("shot.toml"), "keys = [0, 10, 45]\n").unwrap();
        assert_detail_fails(dir.path(), m, &["shot.bvh"], &[], &["shot.toml", "45"]);
    }
    // A sidecar tolerance outside [0, 1].
    {
        let dir = tempfile::tempdir().unwrap();
        stepped_blocking(30, &[0, 10, 20]).save(&dir.path().join("shot.bvh")).unwrap();
        std::fs::write(dir.path().join("shot.toml"), "[tolerance]\nposed = 1.5\n").unwrap();
        assert_detail_fails(dir.path(), m, &["shot.bvh"], &[], &["shot.toml:2", "1.5"]);
    }
    // --tolerance 1.5.
    {
        let dir = tempfile::tempdir().unwrap();
        stepped_blocking(30, &[0, 10, 20]).save(&dir.path().join("shot.bvh")).unwrap();
        assert_detail_fails(dir.path(), m, &["shot.bvh"], &["--tolerance", "1.5"], &["--tolerance", "[0, 1]", "1.5"]);
        assert_detail_fails(dir.path(), m, &["shot.bvh"], &["--tolerance=-0.1"], &["--tolerance"]);
    }
    // A sidecar joint that does not exist.
    {
        let dir = tempfile::tempdir().unwrap();
        stepped_blocking(30, &[0, 10, 20]).save(&dir.path().join("shot.bvh")).unwrap();
        std::fs::write(dir.path().join("shot.toml"), "[tolerance.joints]\nlThigh = 0.9\nnoSuchJoint = 0.5\n").unwrap();
        assert_detail_fails(dir.path(), m, &["shot.bvh"], &[], &["shot.toml:3", "noSuchJoint"]);
    }
    // A skeleton missing canonical joints.
    {
        let dir = tempfile::tempdir().unwrap();
        std::fs::copy(manifest_dir().join("tests/data/unknown_rig.bvh"), dir.path().join("rig.bvh")).unwrap();
        assert_detail_fails(dir.path(), m, &["rig.bvh"], &[], &["rig.bvh", "missing", "lThigh"]);
    }
    // A NaN in the BVH.
    {
        let dir = tempfile::tempdir().unwrap();
        let text = stepped_blocking(30, &[0, 10, 20]).to_text();
        let motion = text.find("Frame Time:").unwrap();
        let line_start = motion + text[motion..].find('\n').unwrap() + 1;
        let mut lines: Vec<String> = text[line_start..].lines().map(str::to_string).collect();
        let mut values: Vec<&str> = lines[5].split(' ').collect();
        values[7] = "nan";
        lines[5] = values.join(" ");
        std::fs::write(dir.path().join("nan.bvh"), format!("{}{}\n", &text[..line_start], lines.join("\n"))).unwrap();
        assert_detail_fails(dir.path(), m, &["nan.bvh"], &[], &["nan.bvh", "not finite"]);
    }
    // A truncated BVH.
    {
        let dir = tempfile::tempdir().unwrap();
        // Cut mid-line with 5 of its 30 frames gone: more than a tenth missing is a cut file.
        // (Only a last line cut short is dropped with a warning, see tests/bvh.rs.)
        let text = stepped_blocking(30, &[0, 10, 20]).to_text();
        let lines: Vec<&str> = text.lines().collect();
        let kept = lines[..lines.len() - 5].join("\n");
        std::fs::write(dir.path().join("cut.bvh"), &kept[..kept.len() - 40]).unwrap();
        assert_detail_fails(dir.path(), m, &["cut.bvh"], &[], &["cut.bvh"]);
        std::fs::copy(manifest_dir().join("tests/data/truncated.bvh"), dir.path().join("truncated.bvh")).unwrap();
        assert_detail_fails(dir.path(), m, &["truncated.bvh"], &[], &["truncated.bvh"]);
    }
    // A dense file needs no sidecar: keys are chosen at its motion extremes and reported...
    {
        let dir = tempfile::tempdir().unwrap();
        let mut bvh = skeleton::template_bvh(30, 30.0);
        for f in 0..30 {
            // Out and back: the extreme is at frame 15.
            let angle = 60.0 - 4.0 * (f as f64 - 15.0).abs();
            set_rotation(&mut bvh, "lShldr", "Zrotation", angle, f..f + 1);
        }
        bvh.save(&dir.path().join("dense.bvh")).unwrap();
        let o = unblock(&["detail", s(&dir.path().join("dense.bvh")), "--model", s(m)]);
        assert!(o.status.success(), "{}", stderr(&o));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("dense.detailed.report.json")).unwrap()).unwrap();
        assert_eq!(report["keys_from"], "auto (motion extremes)");
        let keys: Vec<u64> = report["keys"].as_array().unwrap().iter().map(|k| k["authored_frame"].as_u64().unwrap()).collect();
        assert_eq!((keys[0], *keys.last().unwrap()), (0, 29), "{keys:?}");
        assert!(keys.iter().any(|&k| (13..=17).contains(&k)), "the extreme at 15 is a key: {keys:?}");
        assert!(stdout(&o).contains("auto (motion extremes)"), "says which keys: {}", stdout(&o));
        // ... or by `--keys`, or by the sidecar.
        let o = unblock(&[
            "detail",
            s(&dir.path().join("dense.bvh")),
            "--model",
            s(m),
            "--keys",
            "0,10,29",
            "--out",
            s(&dir.path().join("k.bvh")),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("k.report.json")).unwrap()).unwrap();
        let keys: Vec<u64> = report["keys"].as_array().unwrap().iter().map(|k| k["authored_frame"].as_u64().unwrap()).collect();
        assert_eq!(keys, vec![0, 10, 29]);
        assert_detail_fails(dir.path(), m, &["dense.bvh"], &["--keys", "0,40"], &["dense.bvh", "past the last frame"]);
        assert_detail_fails(dir.path(), m, &["dense.bvh"], &["--keys", "every:zero"], &["--keys"]);
        std::fs::write(dir.path().join("dense.toml"), "keys = [0, 15, 29]\n").unwrap();
        let o = unblock(&["detail", s(&dir.path().join("dense.bvh")), "--model", s(m)]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(dir.path().join("dense.detailed.bvh").is_file());
    }
    // Bad options.
    {
        let dir = tempfile::tempdir().unwrap();
        stepped_blocking(30, &[0, 10, 20]).save(&dir.path().join("shot.bvh")).unwrap();
        assert_detail_fails(dir.path(), m, &["shot.bvh"], &["--method", "nosuch"], &["--method"]);
        assert_detail_fails(dir.path(), m, &["shot.bvh"], &["--steps", "0"], &["--steps"]);
    }
}

#[test]
fn cli_detail_one_bad_file_does_not_stop_the_others() {
    let model = tiny_model();
    let dir = tempfile::tempdir().unwrap();
    stepped_blocking(30, &[0, 10, 20]).save(&dir.path().join("a.bvh")).unwrap();
    skeleton::template_bvh(30, 30.0).save(&dir.path().join("b_still.bvh")).unwrap();
    stepped_blocking(45, &[0, 15, 30]).save(&dir.path().join("c.bvh")).unwrap();
    let o = unblock(&[
        "detail",
        s(&dir.path().join("a.bvh")),
        s(&dir.path().join("b_still.bvh")),
        s(&dir.path().join("c.bvh")),
        "--model",
        s(model.path()),
    ]);
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("b_still.bvh") && err.contains("at least 2 keys"), "{err}");
    assert!(err.contains("1 of 3 files failed"), "{err}");
    assert_eq!(
        listing(dir.path()),
        vec!["a.bvh", "a.detailed.bvh", "a.detailed.report.json", "b_still.bvh", "c.bvh", "c.detailed.bvh", "c.detailed.report.json"]
    );
    assert_eq!(Bvh::load(&dir.path().join("c.detailed.bvh")).unwrap().num_frames(), 45);
}

#[test]
fn cli_detail_missing_model_dir_is_named() {
    let dir = tempfile::tempdir().unwrap();
    stepped_blocking(30, &[0, 10, 20]).save(&dir.path().join("shot.bvh")).unwrap();
    let missing = dir.path().join("no-such-model");
    let o = unblock(&["detail", s(&dir.path().join("shot.bvh")), "--model", s(&missing)]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(err.contains(s(&missing)), "the message should name the missing model dir:\n{err}");
    assert_eq!(listing(dir.path()), vec!["shot.bvh"]);

    // A folder that exists but holds no model.
    let empty = dir.path().join("empty-model");
    std::fs::create_dir(&empty).unwrap();
    let o = unblock(&["sample", "--out", s(&dir.path().join("out")), "--count", "1", "--model", s(&empty)]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains(s(&empty)), "{}", stderr(&o));
}

// ---------------------------------------------------------------------------------------------
// CLI: sample

#[test]
fn cli_sample_writes_template_rig_clips() {
    let model = tiny_model();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("samples");
    let o = unblock(&["sample", "--out", s(&out), "--count", "2", "--model", s(model.path())]);
    assert!(o.status.success(), "{}", stderr(&o));
    let files: Vec<String> = listing(&out).into_iter().filter(|n| n.ends_with(".bvh")).collect();
    assert_eq!(files.len(), 2, "{files:?}");
    let template = skeleton::template_bvh(1, 30.0).to_text();
    let mut texts = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(out.join(f)).unwrap();
        assert_eq!(hierarchy(&text), hierarchy(&template), "{f}: not the template rig");
        let bvh = Bvh::load(&out.join(f)).unwrap();
        // The 60-frame model window at 20 fps is 3 s (60 x 0.05 s); at 30 fps that is 90 frames
        // (90 x 1/30 s), spanning frames 0..=89 = 2.967 s as the window spans 0..=59 = 2.95 s.
        // (A 91st frame would lie past the window's last frame.)
        assert_eq!(bvh.num_frames(), 90, "{f}");
        assert!((bvh.fps() - 30.0).abs() < 1e-6, "{f}: {} fps", bvh.fps());
        assert!(bvh.motion.iter().all(|v| v.is_finite()));
        let names: Vec<String> = CANONICAL.iter().map(|c| c.name.to_string()).collect();
        assert_eq!(bvh.joint_names(), names);
        texts.push(text);
    }
    assert!(texts[0] != texts[1], "two samples are identical");
}

#[test]
fn cli_fps_sets_the_output_rate_and_keys_keep_their_time() {
    let model = tiny_model();
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("turn.bvh");
    std::fs::copy(sample("turn.bvh"), &input).unwrap();
    std::fs::copy(sample("turn.toml"), dir.path().join("turn.toml")).unwrap();
    let source = Bvh::load(&input).unwrap();
    for (fps, frames) in [(60.0, 2 * source.num_frames() - 1), (15.0, ((source.num_frames() - 1) as f64 / 2.0).round() as usize + 1)] {
        let out = dir.path().join(format!("at{fps}.bvh"));
        let o = unblock(&["detail", s(&input), "--out", s(&out), "--fps", &fps.to_string(), "--model", s(model.path())]);
        assert!(o.status.success(), "{}", stderr(&o));
        let written = Bvh::load(&out).unwrap();
        assert!((written.fps() - fps).abs() < 1e-9, "{} fps", written.fps());
        assert_eq!(written.num_frames(), frames);
        let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(detail::report_path(&out)).unwrap()).unwrap();
        assert_eq!(report["output_fps"].as_f64(), Some(fps));
        assert_eq!(report["output_frames"].as_u64(), Some(frames as u64));
        for k in report["keys"].as_array().unwrap() {
            // The shift is in output frames, from where the authored frame falls in the output.
            let at = (k["authored_frame"].as_f64().unwrap() * fps / source.fps()).round() as i64;
            assert_eq!(k["detailed_frame"].as_i64().unwrap() - at, k["shift_frames"].as_i64().unwrap());
        }
    }
    for bad in ["0", "nan", "inf", "0.5", "5000"] {
        let o = unblock(&["detail", s(&input), "--fps", bad, "--model", s(model.path())]);
        assert!(!o.status.success() && stderr(&o).contains("--fps"), "--fps {bad}: {}", stderr(&o));
    }
}

#[test]
fn the_detail_gain_moves_the_upper_body_and_leaves_the_root_hips_and_legs() {
    let model = tiny_model();
    let prior = prior(model.path());
    let shot = Shot::open(&sample("kick.bvh")).unwrap();
    let run = |gain: f32| {
        let fast = SamplerConfig::fast();
        let sampler = SamplerConfig { steps: 4, refine_every: 2, cleanup: Cleanup { detail_gain: gain, ..fast.cleanup }, ..fast };
        let o = DetailOptions { sampler, ..opts(MethodParams::Refine { running: false }, 3) };
        detail::detail(&prior, &shot, &o, &mut Silent).unwrap().model_rate
    };
    let (plain, gained) = (run(1.0), run(2.0));
    let most_turned = |j: usize| {
        (0..plain.len()).map(|f| rotation_angle_deg(&mat_mul(&transpose(&plain.rot[f][j]), &gained.rot[f][j]))).fold(0.0, f64::max)
    };
    let upper = ["abdomen", "chest", "lShldr", "lForeArm", "rShldr", "rForeArm"].map(|n| skeleton::index_of(n).unwrap());
    assert!(upper.iter().any(|&j| most_turned(j) > 0.5), "the gain moved no upper-body joint");
    for j in std::iter::once(0).chain(skeleton::leg_joint_indices()) {
        assert!(most_turned(j) < 1e-3, "{} turned {}° with the gain", CANONICAL[j].name, most_turned(j));
    }
    for f in 0..plain.len() {
        let (a, b) = (plain.root[f], gained.root[f]);
        assert!((0..3).all(|i| (a[i] - b[i]).abs() < 1e-6), "frame {f}: root {a:?} vs {b:?}");
    }
}

#[test]
fn the_detail_gain_comes_from_the_flag_over_the_sidecar_over_the_default() {
    use unblock::detail::{CleanupRequest, DetailRequest};
    use unblock::model::key_shaping::DETAIL_GAIN;
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("kick.bvh");
    std::fs::copy(sample("kick.bvh"), &input).unwrap();
    let gain = |request: DetailRequest| DetailOptions::resolve(&Shot::open(&input).unwrap(), &request).unwrap().sampler.cleanup.detail_gain;
    assert_eq!(gain(DetailRequest::default()), DETAIL_GAIN);
    std::fs::write(dir.path().join("kick.toml"), "[sampler]\ndetail_gain = 1.2\n").unwrap();
    assert_eq!(gain(DetailRequest::default()), 1.2);
    assert_eq!(
        gain(DetailRequest { cleanup: CleanupRequest { detail_gain: Some(1.0), ..Default::default() }, ..DetailRequest::default() }),
        1.0
    );
}

#[test]
fn cleanup_cut_offs_resolve_0_turns_one_off_and_past_nyquist_is_refused() {
    use unblock::detail::{CleanupRequest, DetailError, DetailRequest};
    use unblock::model::cleanup::{LEG_HZ, ROTATION_HZ, TRUNK_HZ};
    use unblock::model::key_shaping::{DETAIL_GAIN, KEY_SOFTEN_HZ};
    let shot = Shot::open(&sample("kick.bvh")).unwrap();
    let resolved = |cleanup: CleanupRequest| {
        DetailOptions::resolve(&shot, &DetailRequest { cleanup, ..DetailRequest::default() }).map(|o| o.sampler.cleanup)
    };
    let defaults = resolved(CleanupRequest::default()).unwrap();
    assert_eq!((defaults.rotation_hz, defaults.trunk_hz, defaults.leg_hz), (Some(ROTATION_HZ), Some(TRUNK_HZ), Some(LEG_HZ)));
    assert_eq!((defaults.key_soften_hz, defaults.detail_gain), (Some(KEY_SOFTEN_HZ), DETAIL_GAIN));
    let set = resolved(CleanupRequest {
        trunk_hz: Some(0.0),
        leg_hz: Some(3.5),
        key_soften_hz: Some(0.0),
        detail_gain: Some(1.0),
        ..CleanupRequest::default()
    })
    .unwrap();
    assert_eq!(
        (set.trunk_hz, set.leg_hz, set.rotation_hz, set.key_soften_hz, set.detail_gain),
        (None, Some(3.5), Some(ROTATION_HZ), None, 1.0)
    );
    for (setting, request, range) in [
        ("leg_hz", CleanupRequest { leg_hz: Some(10.0), ..CleanupRequest::default() }, "[0, 10)"),
        ("trunk_hz", CleanupRequest { trunk_hz: Some(-1.0), ..CleanupRequest::default() }, "[0, 10)"),
        ("root_path_hz", CleanupRequest { root_path_hz: Some(f64::NAN), ..CleanupRequest::default() }, "[0, 10)"),
        ("key_soften_hz", CleanupRequest { key_soften_hz: Some(12.0), ..CleanupRequest::default() }, "[0, 10)"),
        ("detail_gain", CleanupRequest { detail_gain: Some(4.0), ..CleanupRequest::default() }, "[0, 3]"),
        ("detail_gain", CleanupRequest { detail_gain: Some(f32::NAN), ..CleanupRequest::default() }, "[0, 3]"),
    ] {
        match resolved(request) {
            Err(DetailError::Options { setting: s, message }) => {
                assert_eq!(s, setting);
                assert!(message.contains(range), "{message}");
            }
            other => panic!("{setting}: {other:?}"),
        }
    }
}

#[test]
fn the_cleanup_flags_help_gives_the_defaults_the_sampler_uses() {
    use unblock::model::cleanup::Cleanup;
    let d = Cleanup::default();
    let help = stdout(&unblock(&["detail", "--help"]));
    // clap wraps long help; the paragraphs are compared with their line breaks joined.
    let help = help.split_whitespace().collect::<Vec<_>>().join(" ");
    for (flag, default) in [
        ("--root-path-hz", d.root_path_hz),
        ("--rotation-hz", d.rotation_hz),
        ("--trunk-hz", d.trunk_hz),
        ("--leg-hz", d.leg_hz),
        ("--key-soften-hz", d.key_soften_hz),
    ] {
        let text = &help[help.find(&format!("{flag} <")).unwrap_or_else(|| panic!("{flag} missing from the help"))..];
        let paragraph = &text[..text[2..].find(" --").map_or(text.len(), |i| i + 2)];
        assert!(paragraph.contains(&format!("default {})", default.unwrap())), "{paragraph}");
    }
    assert!(help.contains(&format!("(default {};", d.detail_gain)), "{help}");
    assert!(help.contains(&format!("at most {})", unblock::model::key_shaping::MAX_DETAIL_GAIN)), "{help}");
}

#[test]
fn a_model_with_posed_channels_details_with_every_method_and_a_long_shot() {
    use unblock::model::{Denoiser, ModelConfig};
    use unblock::motion::features::FEATURE_DIM;
    let dir = tempfile::tempdir().unwrap();
    let (mut m, _) = Denoiser::fresh(&ModelConfig { posed_dim: NUM_JOINTS, ..ModelConfig::tiny(FEATURE_DIM, 60) }, 0).unwrap();
    m.meta.norm_mean = vec![0.0; FEATURE_DIM];
    m.meta.norm_std = vec![common::TINY_MODEL_STD; FEATURE_DIM];
    m.save(dir.path()).unwrap();
    let prior = prior(dir.path());
    let fast = SamplerConfig { steps: 4, refine_every: 2, ..SamplerConfig::fast() };
    for file in ["kick.bvh", "walk.bvh"] {
        let shot = Shot::open(&sample(file)).unwrap();
        for (name, method) in METHODS {
            let o = DetailOptions { sampler: fast, ..opts(method, 1) };
            let done = detail::detail(&prior, &shot, &o, &mut Silent).unwrap_or_else(|e| panic!("{file}, {name}: {e:#}"));
            assert_eq!(done.bvh.num_frames(), shot.bvh.num_frames(), "{file}, {name}");
        }
    }
}

#[test]
fn a_cleanup_request_turns_the_foot_lock_off_but_never_on() {
    use unblock::detail::CleanupRequest;
    let mut off = Cleanup::OFF;
    CleanupRequest::default().apply(&mut off);
    assert_eq!(off, Cleanup::OFF);
    let mut on = Cleanup::default();
    CleanupRequest { no_foot_lock: true, ..CleanupRequest::default() }.apply(&mut on);
    assert_eq!(on, Cleanup { foot_lock: false, ..Cleanup::default() });
}
