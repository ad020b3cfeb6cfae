//! The `unblock` binary: inspect and template.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use unblock::motion::bvh::Bvh;
use unblock::motion::kinematics::{normalize, sub};
use unblock::motion::pose::bvh_world_positions;
use unblock::motion::skeleton;

fn unblock(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_unblock")).args(args).output().expect("the unblock binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Writes the template rig with `frames` rest frames and returns it parsed.
fn template(dir: &Path, name: &str, frames: usize) -> (PathBuf, Bvh) {
    let out = dir.join(name);
    let n = frames.to_string();
    let o = unblock(&["template", "--out", s(&out), "--frames", &n]);
    assert!(o.status.success(), "template failed: {}", stderr(&o));
    let bvh = Bvh::load(&out).unwrap();
    (out, bvh)
}

/// Sets rotation channel `channel` ("Zrotation" ...) of joint `joint` in frames `frames`.
fn set_rotation(bvh: &mut Bvh, joint: &str, channel: &str, deg: f64, frames: std::ops::Range<usize>) {
    let j = &bvh.joints[bvh.joint_index(joint).unwrap()];
    let c = j.first_channel + j.channels.iter().position(|c| c.name() == channel).unwrap();
    for f in frames {
        bvh.frame_mut(f)[c] = deg;
    }
}

/// The "frame N  posed: ..." lines of inspect: (frame, posed joint names).
fn key_lines(out: &str) -> Vec<(usize, Vec<String>)> {
    out.lines()
        .filter_map(|l| {
            let rest = l.trim().strip_prefix("frame ")?;
            let (frame, posed) = rest.split_once("posed:")?;
            Some((frame.trim().parse().ok()?, posed.split_whitespace().map(|s| s.to_string()).collect()))
        })
        .collect()
}

#[test]
fn inspect_a_good_file() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = template(dir.path(), "rest.bvh", 5);
    let o = unblock(&["inspect", s(&path)]);
    let out = stdout(&o);
    assert!(o.status.success(), "exit {:?}: {}{}", o.status, out, stderr(&o));
    assert!(out.contains("rest.bvh"), "{out}");
    assert!(out.contains("frames:     5 at 30.000 fps"), "{out}");
    assert!(out.contains("19 joints, 60 channels"), "{out}");
    assert!(out.contains("'daz'"), "{out}");
    assert!(out.contains("keys:       1"), "{out}");
    assert_eq!(key_lines(&out), vec![(0, vec!["hip".to_string()])], "{out}");
}

#[test]
fn inspect_a_truncated_file_names_file_and_line() {
    // tests/data/truncated.bvh: 21 lines, cut in the middle of its third frame line.
    let path = data("truncated.bvh");
    let o = unblock(&["inspect", s(&path)]);
    let err = stderr(&o);
    assert!(!o.status.success(), "a truncated file must fail: {}", stdout(&o));
    assert!(err.contains(&format!("{}:21:", path.display())), "{err}");
    assert!(err.contains("frame 2"), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    // A template file cut inside its HIERARCHY (no MOTION at all).
    let dir = tempfile::tempdir().unwrap();
    let (full, _) = template(dir.path(), "full.bvh", 3);
    let text = std::fs::read_to_string(&full).unwrap();
    let cut_at = text.find("JOINT lCollar").unwrap() + 7;
    let cut = dir.path().join("cut.bvh");
    std::fs::write(&cut, &text[..cut_at]).unwrap();
    let line = text[..cut_at].lines().count();
    let o = unblock(&["inspect", s(&cut)]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(err.contains(&format!("{}:{line}:", cut.display())) && err.contains("MOTION"), "line {line}: {err}");

    // A template file cut in its MOTION section, right after a frame line.
    let motion_line = text.lines().position(|l| l.starts_with("Frame Time")).unwrap() + 1;
    let two_frames: String = text.lines().take(motion_line + 2).map(|l| format!("{l}\n")).collect();
    let cut = dir.path().join("cut_motion.bvh");
    std::fs::write(&cut, two_frames).unwrap();
    let o = unblock(&["inspect", s(&cut)]);
    let err = stderr(&o);
    assert!(!o.status.success());
    assert!(err.contains(&format!("{}:{}:", cut.display(), motion_line + 2)) && err.contains("Frames: 3"), "{err}");
}

#[test]
fn inspect_an_unknown_rig_names_the_missing_joints() {
    let path = data("unknown_rig.bvh");
    let o = unblock(&["inspect", s(&path)]);
    let err = stderr(&o);
    assert!(!o.status.success(), "{}", stdout(&o));
    assert!(err.contains("unknown_rig.bvh"), "{err}");
    assert!(err.contains("missing"), "{err}");
    for j in ["hip", "lForeArm", "rShin"] {
        assert!(err.contains(j), "{j} should be named: {err}");
    }
    // Collars and the head are optional and not listed as missing.
    let missing = err.split("missing").nth(1).unwrap_or("");
    assert!(!missing.contains("lCollar") && !missing.contains("head"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn template_writes_the_canonical_rig() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.bvh");
    let o = unblock(&["template", "--out", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("x.bvh"));
    let names: Vec<String> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names, vec!["x.bvh".to_string()], "no temp file left");
    let bvh = Bvh::load(&out).unwrap();
    assert_eq!(bvh.joints.len(), 19);
    let daz = [
        "hip", "abdomen", "chest", "neck", "head", "rCollar", "rShldr", "rForeArm", "rHand", "lCollar", "lShldr", "lForeArm", "lHand",
        "rThigh", "rShin", "rFoot", "lThigh", "lShin", "lFoot",
    ];
    assert_eq!(bvh.joint_names(), daz);
    assert_eq!(bvh.joint_names(), skeleton::names());
    assert_eq!(bvh.num_frames(), 1);
    assert!((bvh.fps() - 30.0).abs() < 1e-3, "fps {}", bvh.fps());
    for j in &bvh.joints {
        for (k, c) in j.channels.iter().enumerate() {
            if c.is_rotation() {
                assert_eq!(bvh.frame(0)[j.first_channel + k], 0.0, "{} {} is not zero", j.name, c.name());
            }
        }
    }
    let p = bvh_world_positions(&bvh, 0);
    let at = |n: &str| p[bvh.joint_index(n).unwrap()];
    assert!((at("hip")[1] - 85.0).abs() < 1.0, "hip height {}", at("hip")[1]);
    // T-pose: arms out along +-X, legs down, feet near the floor.
    let larm = normalize(sub(at("lHand"), at("lShldr")));
    let rarm = normalize(sub(at("rHand"), at("rShldr")));
    assert!(larm[0] > 0.95 && rarm[0] < -0.95, "arms {larm:?} {rarm:?}");
    let lleg = normalize(sub(at("lFoot"), at("lThigh")));
    assert!(lleg[1] < -0.99, "leg {lleg:?}");
    assert!(at("lFoot")[1] > 0.0 && at("lFoot")[1] < 15.0, "ankle height {}", at("lFoot")[1]);

    // --frames and --fps.
    let out = dir.path().join("y.bvh");
    let o = unblock(&["template", "--out", s(&out), "--frames", "4", "--fps", "24"]);
    assert!(o.status.success());
    let bvh = Bvh::load(&out).unwrap();
    assert_eq!(bvh.num_frames(), 4);
    assert!((bvh.fps() - 24.0).abs() < 1e-3);
    let o = unblock(&["template", "--out", s(&dir.path().join("z.bvh")), "--frames", "0"]);
    assert!(!o.status.success(), "0 frames is refused");
}

#[test]
fn inspect_a_stepped_blocking_file() {
    let dir = tempfile::tempdir().unwrap();
    let (_, mut bvh) = template(dir.path(), "base.bvh", 15);
    // Key 0 (frames 0-4): rest. Key 1 (frames 5-9): left arm down, right knee bent, hip moved.
    // Key 2 (frames 10-14): left elbow bent, head turned, right knee still bent.
    set_rotation(&mut bvh, "lShldr", "Zrotation", -40.0, 5..10);
    set_rotation(&mut bvh, "rShin", "Xrotation", 30.0, 5..15);
    set_rotation(&mut bvh, "lForeArm", "Yrotation", 60.0, 10..15);
    set_rotation(&mut bvh, "head", "Yrotation", 25.0, 10..15);
    for f in 5..15 {
        bvh.frame_mut(f)[2] = 20.0; // hip Zposition
    }
    let path = dir.path().join("stepped.bvh");
    bvh.save(&path).unwrap();
    let o = unblock(&["inspect", s(&path)]);
    let out = stdout(&o);
    assert!(o.status.success(), "{out}{}", stderr(&o));
    assert!(out.contains("frames:     15 at 30.000 fps"), "{out}");
    assert!(out.contains("keys:       3"), "{out}");
    let keys = key_lines(&out);
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    assert_eq!(
        keys,
        vec![(0, names(&["hip"])), (5, names(&["hip", "lShldr", "rShin"])), (10, names(&["hip", "head", "lForeArm", "rShin"]))],
        "{out}"
    );
}

#[test]
fn inspect_a_dense_file_asks_for_keys() {
    let dir = tempfile::tempdir().unwrap();
    let (_, mut bvh) = template(dir.path(), "base.bvh", 20);
    for f in 0..20 {
        bvh.frame_mut(f)[0] = f as f64 * 0.5; // hip drifts every frame
        let j = &bvh.joints[bvh.joint_index("lShldr").unwrap()];
        let c = j.first_channel;
        bvh.frame_mut(f)[c] = (f as f64 * 0.3).sin() * 20.0;
    }
    let path = dir.path().join("dense.bvh");
    bvh.save(&path).unwrap();
    let o = unblock(&["inspect", s(&path)]);
    let out = stdout(&o);
    assert!(o.status.success(), "exit 0 for a dense file: {out}{}", stderr(&o));
    assert!(out.contains("frames:     20"), "{out}");
    assert!(out.contains("none detected"), "{out}");
    assert!(out.contains("keys = ["), "{out}");
    assert!(out.contains(&dir.path().join("dense.toml").display().to_string()), "names the sidecar: {out}");
    assert!(key_lines(&out).is_empty(), "no key lines: {out}");
}
