//! The bad-input cases of issue 9, each tried the way a user meets it: through the `unblock`
//! binary, in a scratch folder holding a shipped sample and its sidecar. Each case says what
//! must happen and checks that the user's files are byte for byte as they were.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use tempfile::TempDir;
use unblock::motion::bvh::Bvh;

use common::tiny_model;
mod common;

/// A folder with `shot.bvh` and `shot.toml` (the turn sample).
fn scratch() -> TempDir {
    let dir = tempfile::tempdir().unwrap();
    let samples = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples");
    std::fs::copy(samples.join("turn.bvh"), dir.path().join("shot.bvh")).unwrap();
    std::fs::copy(samples.join("turn.toml"), dir.path().join("shot.toml")).unwrap();
    dir
}

fn unblock_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_unblock")).args(args).current_dir(dir).output().expect("the unblock binary runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}

/// Names and bytes of the regular files in `dir` (reading a FIFO would block), names alone of the rest.
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let read = |p: &Path| if p.is_file() { std::fs::read(p).unwrap() } else { Vec::new() };
    listing(dir).into_iter().map(|n| (n.clone(), read(&dir.join(&n)))).collect()
}

/// `shot.bvh` with `edit` applied to its text.
fn edit_shot(dir: &Path, edit: impl Fn(&str) -> String) {
    let path = dir.join("shot.bvh");
    let edited = edit(&std::fs::read_to_string(&path).unwrap());
    std::fs::write(path, edited).unwrap();
}

/// Runs `args` and asserts it fails, says each of `says`, and leaves the folder as it was.
fn refused(dir: &Path, args: &[&str], says: &[&str]) {
    let before = contents(dir);
    let o = unblock_in(dir, args);
    let out = text(&o);
    assert!(!o.status.success(), "{args:?} succeeded:\n{out}");
    for s in says {
        assert!(out.contains(s), "{args:?}: expected {s:?} in:\n{out}");
    }
    assert!(!out.contains("panicked"), "{args:?} panicked:\n{out}");
    assert_eq!(contents(dir), before, "{args:?} changed the folder");
}

/// Runs `args`, asserts success, and returns the written BVH at `out` (finite everywhere).
fn detailed(dir: &Path, args: &[&str], out: &Path) -> Bvh {
    let o = unblock_in(dir, args);
    assert!(o.status.success(), "{args:?} failed:\n{}", text(&o));
    let bvh = Bvh::load(out).unwrap_or_else(|e| panic!("{}: {e}", out.display()));
    assert!(bvh.motion.iter().all(|v| v.is_finite()), "{}: non-finite values", out.display());
    bvh
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn absurd_frame_counts_are_refused_at_once_with_the_line() {
    let dir = scratch();
    for frames in ["99999999999", "18446744073709551615"] {
        edit_shot(dir.path(), |t| {
            let line = t.lines().find(|l| l.starts_with("Frames:")).unwrap();
            t.replace(line, &format!("Frames: {frames}"))
        });
        refused(dir.path(), &["inspect", "shot.bvh"], &["shot.bvh:", &format!("'Frames: {frames}'")]);
        refused(dir.path(), &["detail", "shot.bvh"], &["shot.bvh:", &format!("'Frames: {frames}'")]);
    }
}

#[test]
fn implausible_frame_times_are_refused_with_a_hint() {
    let dir = scratch();
    let line = std::fs::read_to_string(dir.path().join("shot.bvh")).unwrap().lines().position(|l| l.starts_with("Frame Time")).unwrap() + 1;
    for (time, hint) in [("33.333", "did you mean 33.333 ms?"), ("100", "did you mean 100 ms?"), ("1e308", "at most 1 s")] {
        edit_shot(dir.path(), |t| {
            let old = t.lines().find(|l| l.starts_with("Frame Time")).unwrap();
            t.replace(old, &format!("Frame Time: {time}"))
        });
        refused(dir.path(), &["detail", "shot.bvh"], &[&format!("shot.bvh:{line}: frame time"), hint]);
    }
}

#[test]
fn non_finite_flags_are_refused_like_the_sidecar_refuses_them() {
    let dir = scratch();
    for (method, flag, value) in
        [("guidance", "--weight", "inf"), ("guidance", "--weight", "nan"), ("softmask", "--width", "nan"), ("softmask", "--width", "inf")]
    {
        refused(dir.path(), &["detail", "shot.bvh", "--method", method, flag, value], &[flag]);
    }
    refused(dir.path(), &["detail", "shot.bvh", "--tolerance", "nan"], &["--tolerance"]);
}

#[test]
fn an_output_that_is_the_input_or_its_sidecar_is_refused_however_spelled() {
    let dir = scratch();
    let inner = dir.path().join("D");
    std::fs::create_dir(&inner).unwrap();
    for f in ["shot.bvh", "shot.toml"] {
        std::fs::rename(dir.path().join(f), inner.join(f)).unwrap();
    }
    // cd D; unblock detail ../D/shot.bvh --out shot.bvh, and the other spellings.
    for (input, out) in
        [("../D/shot.bvh", "shot.bvh"), ("./shot.bvh", "shot.bvh"), ("shot.bvh", "./shot.bvh"), ("shot.bvh", "../D/shot.bvh")]
    {
        refused(&inner, &["detail", input, "--out", out], &["refusing to write over the input"]);
    }
    refused(&inner, &["detail", "shot.bvh", "--out", "shot.toml"], &["refusing to write over the input's sidecar"]);
    refused(&inner, &["detail", "shot.bvh", "--out", "../D/shot.toml"], &["refusing to write over the input's sidecar"]);
}

#[cfg(unix)]
#[test]
fn an_output_that_is_not_a_regular_file_is_refused() {
    let dir = scratch();
    let fifo = dir.path().join("pipe");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    refused(dir.path(), &["detail", "shot.bvh", "--out", "pipe"], &["not a regular file"]);
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo(), "the FIFO was replaced");
    std::fs::create_dir(dir.path().join("folder.bvh")).unwrap();
    refused(dir.path(), &["detail", "shot.bvh", "--out", "folder.bvh"], &["not a regular file"]);
}

#[test]
fn out_wins_over_the_detailed_name_skip_and_long_names_work() {
    let model = tiny_model();
    let dir = scratch();
    std::fs::rename(dir.path().join("shot.bvh"), dir.path().join("take.detailed.bvh")).unwrap();
    let o = unblock_in(dir.path(), &["detail", "take.detailed.bvh", "--model", s(model.path())]);
    assert!(o.status.success() && text(&o).contains("skipping"), "{}", text(&o));
    detailed(dir.path(), &["detail", "take.detailed.bvh", "--out", "again.bvh", "--model", s(model.path())], &dir.path().join("again.bvh"));
    // A legal 250-byte name: the temp file and the report both fit the 255-byte limit.
    let long = format!("{}.bvh", "a".repeat(246));
    detailed(dir.path(), &["detail", "take.detailed.bvh", "--out", &long, "--model", s(model.path())], &dir.path().join(&long));
    let names = listing(dir.path());
    assert!(names.iter().any(|n| n.starts_with("aaaa") && n.ends_with(".report.json") && n.len() <= 255), "{names:?}");
    assert!(!names.iter().any(|n| n.contains(".tmp")), "a temp file was left: {names:?}");
}

/// Zero-length bones are common in real rigs (a joint at its parent's place); with the shipped
/// model they detail into finite motion that follows the keys.
#[test]
fn zero_length_bones_detail_finite_with_the_shipped_model() {
    for joint in ["abdomen", "lForeArm", "rShin", "head"] {
        let dir = scratch();
        edit_shot(dir.path(), |t| {
            let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
            let at = lines.iter().position(|l| l.trim() == format!("JOINT {joint}")).unwrap();
            lines[at + 2] = "OFFSET 0 0 0".into();
            lines.join("\n") + "\n"
        });
        let out: PathBuf = dir.path().join("out.bvh");
        let bvh = detailed(dir.path(), &["detail", "shot.bvh", "--out", "out.bvh"], &out);
        assert_eq!(bvh.joints.iter().find(|j| j.name == joint).unwrap().offset, [0.0; 3]);
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("out.report.json")).unwrap()).unwrap();
        for key in report["keys"].as_array().unwrap() {
            let error = key["key_error_m"].as_f64().unwrap_or_else(|| panic!("{joint}: key error {key}"));
            assert!(error < 0.5, "{joint}: key error {error} m");
        }
    }
}

#[test]
fn misleading_cases_get_messages_that_name_the_line_and_cause() {
    let dir = scratch();
    let original = std::fs::read_to_string(dir.path().join("shot.bvh")).unwrap();
    let line_of = |needle: &str| original.lines().position(|l| l.contains(needle)).unwrap() + 1;
    let cases: Vec<(String, Vec<String>)> = vec![
        (
            original.replacen("OFFSET 0 20.6881 -0.73152", "OFFSET 0 inf 0", 1),
            vec![format!("shot.bvh:{}:", line_of("OFFSET 0 20.6881")), "abdomen".into(), "not finite".into()],
        ),
        (original.replacen("MOTION", "}\nMOTION", 1), vec![format!("shot.bvh:{}: unmatched '}}'", line_of("MOTION"))]),
        (original.replacen("HIERARCHY", "HIERARCHY\nHIERARCHY", 1), vec!["shot.bvh:2:".into()]),
        (original.replacen("ROOT hip", "ROOT hip\n}\nROOT other", 1), vec!["shot.bvh:".into()]),
        ("\u{feff}".to_string() + &original.replace("End Site", "End site"), vec![]),
    ];
    for (i, (bvh, says)) in cases.iter().enumerate() {
        std::fs::write(dir.path().join("shot.bvh"), bvh).unwrap();
        let o = unblock_in(dir.path(), &["inspect", "shot.bvh"]);
        let out = text(&o);
        assert!(!out.contains("panicked"), "case {i} panicked:\n{out}");
        if says.is_empty() {
            assert!(o.status.success(), "case {i}: a BOM and 'End site' should read:\n{out}");
        } else {
            assert!(!o.status.success(), "case {i} accepted");
            for s in says {
                assert!(out.contains(s.as_str()), "case {i}: expected {s:?} in:\n{out}");
            }
        }
    }
    // `Root hip` and `Joint abdomen` (keywords in other cases) read as the keywords.
    std::fs::write(dir.path().join("shot.bvh"), original.replace("ROOT hip", "Root hip").replace("JOINT abdomen", "Joint abdomen"))
        .unwrap();
    let o = unblock_in(dir.path(), &["inspect", "shot.bvh"]);
    assert!(o.status.success(), "{}", text(&o));
    // Sidecars: a value missing at the end, and Notepad's "Unicode".
    std::fs::write(dir.path().join("shot.bvh"), &original).unwrap();
    std::fs::write(dir.path().join("shot.toml"), "keys = [0, 12]\nbind_frame =").unwrap();
    refused(dir.path(), &["detail", "shot.bvh"], &["shot.toml:2:", "a value missing after '='"]);
    let utf16: Vec<u8> = [0xFF, 0xFE].into_iter().chain("keys = [0, 12]\n".encode_utf16().flat_map(|u| u.to_le_bytes())).collect();
    std::fs::write(dir.path().join("shot.toml"), utf16).unwrap();
    refused(dir.path(), &["detail", "shot.bvh"], &["shot.toml", "UTF-16", "save it as UTF-8"]);
}
