//! BVH reading and writing: real-file round trips, line endings, line-numbered errors, the writer.

use std::path::{Path, PathBuf};
use std::time::Instant;

use unblock::atomic::write as write_atomic;
use unblock::bvh::{Bvh, Channel};

// ---------------------------------------------------------------------------------------------
// helpers

use common::mocap_dir;
mod common;

fn bvh_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")) {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// An independent, minimal reading of a BVH text: the oracle the parser is checked against.
#[derive(Debug, Default)]
struct Raw {
    names: Vec<String>,
    parents: Vec<Option<usize>>,
    offsets: Vec<[f64; 3]>,
    end_sites: Vec<Option<[f64; 3]>>,
    channels: Vec<Vec<String>>,
    frames: usize,
    frame_time: f64,
    motion: Vec<Vec<f64>>,
}

fn raw_read(text: &str) -> Raw {
    let mut raw = Raw::default();
    // Stack of open blocks: Some(joint) or None (End Site).
    let mut stack: Vec<Option<usize>> = Vec::new();
    let mut pending: Option<Option<usize>> = None;
    let mut lines = text.lines();
    for line in lines.by_ref() {
        let t = line.trim();
        let mut tok = t.split_whitespace();
        match tok.next() {
            Some("ROOT") | Some("JOINT") => {
                let parent = stack.iter().rev().find_map(|s| *s);
                raw.names.push(tok.collect::<Vec<_>>().join(" "));
                raw.parents.push(parent);
                raw.offsets.push([0.0; 3]);
                raw.end_sites.push(None);
                raw.channels.push(Vec::new());
                pending = Some(Some(raw.names.len() - 1));
            }
            Some("End") => pending = Some(None),
            Some("{") => stack.push(pending.take().expect("{ without ROOT/JOINT/End Site")),
            Some("}") => {
                stack.pop();
            }
            Some("OFFSET") => {
                let v: Vec<f64> = tok.map(|x| x.parse().unwrap()).collect();
                let v = [v[0], v[1], v[2]];
                match stack.last() {
                    Some(Some(j)) => raw.offsets[*j] = v,
                    Some(None) => {
                        let owner = stack.iter().rev().find_map(|s| *s).unwrap();
                        raw.end_sites[owner] = Some(v);
                    }
                    None => panic!("OFFSET outside a block"),
                }
            }
            Some("CHANNELS") => {
                let j = stack.last().unwrap().unwrap();
                tok.next();
                raw.channels[j] = tok.map(|s| s.to_string()).collect();
            }
            Some("MOTION") => break,
            _ => {}
        }
    }
    for line in lines.by_ref() {
        let t = line.trim();
        if let Some(v) = t.strip_prefix("Frames:") {
            raw.frames = v.trim().parse().unwrap();
        } else if let Some(v) = t.strip_prefix("Frame Time:") {
            raw.frame_time = v.trim().parse().unwrap();
            break;
        }
    }
    for line in lines {
        if line.trim().is_empty() {
            continue;
        }
        raw.motion.push(line.split_whitespace().map(|x| x.parse().unwrap()).collect());
    }
    raw
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}

fn check_vec(what: &str, a: [f64; 3], b: [f64; 3]) {
    for k in 0..3 {
        assert!(close(a[k], b[k], 1e-6), "{what}: {a:?} vs {b:?}");
    }
}

/// Compares the parse of the original file, its round trip and the independent reading.
fn check_round_trip(path: &Path) -> Result<usize, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let raw = raw_read(&text);
    let a = Bvh::parse(text.as_bytes(), path).map_err(|e| format!("parse of the original failed: {e}"))?;
    let written = a.to_text();
    let b = Bvh::parse(written.as_bytes(), Path::new("round-trip.bvh")).map_err(|e| format!("{}: re-parse failed: {e}", path.display()))?;
    let p = path.display();
    let n = raw.names.len();
    if a.joints.len() != n || b.joints.len() != n {
        return Err(format!("{p}: {n} joints in the text, {} parsed, {} after round trip", a.joints.len(), b.joints.len()));
    }
    let mut first = 0;
    for i in 0..n {
        let (ja, jb) = (&a.joints[i], &b.joints[i]);
        let what = format!("{p}: joint {i} '{}'", raw.names[i]);
        assert_eq!(ja.name, raw.names[i], "{what}: name");
        assert_eq!(jb.name, raw.names[i], "{what}: name after round trip");
        assert_eq!(ja.parent, raw.parents[i], "{what}: parent");
        assert_eq!(jb.parent, raw.parents[i], "{what}: parent after round trip");
        check_vec(&format!("{what} offset"), ja.offset, raw.offsets[i]);
        check_vec(&format!("{what} offset after round trip"), jb.offset, ja.offset);
        match (raw.end_sites[i], ja.end_site, jb.end_site) {
            (None, None, None) => {}
            (Some(r), Some(x), Some(y)) => {
                check_vec(&format!("{what} End Site"), x, r);
                check_vec(&format!("{what} End Site after round trip"), y, x);
            }
            other => return Err(format!("{what}: End Site text/parsed/round trip: {other:?}")),
        }
        let names_a: Vec<&str> = ja.channels.iter().map(|c| c.name()).collect();
        let names_b: Vec<&str> = jb.channels.iter().map(|c| c.name()).collect();
        assert_eq!(names_a, raw.channels[i], "{what}: channels");
        assert_eq!(names_b, raw.channels[i], "{what}: channels after round trip");
        assert_eq!(ja.first_channel, first, "{what}: first channel");
        assert_eq!(jb.first_channel, first, "{what}: first channel after round trip");
        first += raw.channels[i].len();
    }
    assert_eq!(a.num_channels, first, "{p}: channels per frame");
    assert_eq!(b.num_channels, first, "{p}: channels per frame after round trip");
    assert!(close(a.frame_time, raw.frame_time, 1e-12), "{p}: frame time {} vs {}", a.frame_time, raw.frame_time);
    assert_eq!(b.frame_time, a.frame_time, "{p}: frame time after round trip");
    assert_eq!(raw.motion.len(), raw.frames, "{p}: the test's own reading of the motion");
    assert_eq!(a.num_frames(), raw.frames, "{p}: frame count");
    assert_eq!(b.num_frames(), raw.frames, "{p}: frame count after round trip");
    for (f, row) in raw.motion.iter().enumerate() {
        let (ra, rb) = (a.frame(f), b.frame(f));
        for c in 0..first {
            // Round trip: within 1e-4. Against the file's text: the parser stores f32 (see
            // `motion_values_keep_f64_precision`), so allow f32 rounding on large values.
            let text_tol = 1e-4f64.max(1e-7 * row[c].abs());
            if (rb[c] - ra[c]).abs() > 1e-4 || (ra[c] - row[c]).abs() > text_tol {
                return Err(format!("{p}: frame {f} channel {c}: text {} parsed {} round trip {}", row[c], ra[c], rb[c]));
            }
        }
    }
    Ok(raw.frames)
}

fn parse_str(text: &str, name: &str) -> Result<Bvh, unblock::bvh::BvhError> {
    Bvh::parse(text.as_bytes(), Path::new(name))
}

/// A small valid file: root with 6 channels, two joints, an End Site, 3 frames (lines 16-18).
const SMALL: &str = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3
0.5 90 0 1 0 0 4 5 6
1 90 0 2 0 0 7 8 9
";
// Line numbers of SMALL (1-based): 2 ROOT, 5 root CHANNELS, 6 JOINT, 9 CHANNELS, 16 MOTION,
// 17 Frames, 18 Frame Time, 19-21 frames 0-2.

fn expect_error(text: &str, name: &str, line: usize, words: &[&str]) {
    let result = std::panic::catch_unwind(|| parse_str(text, name));
    let result = result.unwrap_or_else(|_| panic!("parsing {name} panicked"));
    let err = match result {
        Ok(_) => panic!("{name}: parsed without error"),
        Err(e) => e.to_string(),
    };
    let tag = format!("{name}:{line}:");
    assert!(err.contains(&tag), "{name}: error should contain '{tag}', got: {err}");
    for w in words {
        assert!(err.to_lowercase().contains(&w.to_lowercase()), "{name}: error should mention '{w}', got: {err}");
    }
}

fn replace_line(text: &str, line: usize, with: &str) -> String {
    text.lines().enumerate().map(|(i, l)| if i + 1 == line { with.to_string() } else { l.to_string() }).collect::<Vec<_>>().join("\n") + "\n"
}

// ---------------------------------------------------------------------------------------------
// real files

#[test]
fn every_mocap_file_round_trips() {
    let Some(dir) = mocap_dir() else {
        return;
    };
    let files = bvh_files(&dir);
    assert!(!files.is_empty(), "no .bvh files under {}", dir.display());
    let t = Instant::now();
    // Two workers, each taking every other file (largest files are spread over both).
    let results: Vec<(PathBuf, Result<usize, String>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|w| {
                let files = &files;
                s.spawn(move || {
                    files.iter().skip(w).step_by(2).map(|f| (f.clone(), check_round_trip(f))).collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("a round-trip worker panicked")).collect()
    });
    let mut failures = Vec::new();
    let mut frames = 0;
    for (f, r) in &results {
        match r {
            Ok(n) => frames += n,
            Err(e) => failures.push(format!("{}: {e}", f.display())),
        }
    }
    eprintln!("round-tripped {} files, {frames} frames in {:.1} s", files.len(), t.elapsed().as_secs_f64());
    assert!(failures.is_empty(), "{} of {} files failed:\n{}", failures.len(), files.len(), failures.join("\n"));
}

// ---------------------------------------------------------------------------------------------
// line endings

#[test]
fn mixed_crlf_and_lf_line_endings_parse() {
    // Alternate CRLF and LF, as in the Daz-friendly files (CRLF header, LF motion) and worse.
    let mixed: String = SMALL.lines().enumerate().map(|(i, l)| if i % 2 == 0 { format!("{l}\r\n") } else { format!("{l}\n") }).collect();
    assert!(mixed.contains("\r\n") && mixed.contains("}\n"), "fixture must mix endings");
    let lf = parse_str(SMALL, "lf.bvh").unwrap();
    let b = parse_str(&mixed, "mixed.bvh").unwrap();
    assert_eq!(b.joint_names(), vec!["Hips".to_string(), "Spine".to_string()], "no \\r left in names");
    assert_eq!(b, lf, "mixed endings read the same as LF");
    assert_eq!(b.num_frames(), 3);
    assert_eq!(b.frame(2), &[1.0, 90.0, 0.0, 2.0, 0.0, 0.0, 7.0, 8.0, 9.0]);
    assert!((b.frame_time - 0.0333333).abs() < 1e-12);

    // All CRLF, and header CRLF with LF motion (the cmu-daz-acrnn layout).
    let crlf = SMALL.replace('\n', "\r\n");
    assert_eq!(parse_str(&crlf, "crlf.bvh").unwrap(), lf);
    let split = SMALL.find("MOTION").unwrap();
    let daz_like = format!("{}{}", SMALL[..split].replace('\n', "\r\n"), &SMALL[split..]);
    assert_eq!(parse_str(&daz_like, "dazlike.bvh").unwrap(), lf);

    // Error lines are right in a CRLF file too.
    let bad = replace_line(SMALL, 20, "0.5 90 0 1 0 0 4 5").replace('\n', "\r\n");
    expect_error(&bad, "crlf_bad.bvh", 20, &["frame 1"]);
}

// ---------------------------------------------------------------------------------------------
// bad input

#[test]
fn the_small_fixture_is_valid() {
    let b = parse_str(SMALL, "small.bvh").unwrap();
    assert_eq!(b.joints.len(), 2);
    assert_eq!(b.num_channels, 9);
    assert_eq!(b.num_frames(), 3);
}

#[test]
fn truncated_mid_motion_names_the_line() {
    // Cut inside the last frame line: that line has too few values.
    let cut = &SMALL[..SMALL.rfind("2 0 0 7").unwrap()];
    expect_error(cut, "cut_in_line.bvh", 21, &["frame 2"]);
    // Cut at the end of a frame line: frames missing, reported at the last line present.
    let cut = &SMALL[..SMALL.rfind("1 90 0 2").unwrap()];
    expect_error(cut, "cut_at_line.bvh", 20, &["Frames: 3", "truncated"]);
    // Cut right after the Frame Time line.
    let cut = &SMALL[..SMALL.find("0 90 0 0").unwrap()];
    expect_error(cut, "cut_after_header.bvh", 18, &["Frames: 3"]);
    // Cut before the Frame Time line.
    let cut = &SMALL[..SMALL.find("Frame Time").unwrap()];
    expect_error(cut, "cut_before_time.bvh", 17, &["Frame Time"]);
}

#[test]
fn truncated_mid_hierarchy_names_the_last_line() {
    // Cut in the middle of line 8 ("\t\tOFFSET 0 1"), no newline at the end.
    let cut = &SMALL[..SMALL.find("0 10 0").unwrap() + 3];
    assert_eq!(cut.lines().count(), 8);
    expect_error(cut, "cut_hierarchy.bvh", 8, &["MOTION"]);
}

#[test]

fn truncated_mid_hierarchy_with_final_newline_names_the_last_line() {
    // The same file cut after the newline of line 9: it has 9 lines, the error is on line 9
    // (there is no line 10 in an editor).
    let cut = &SMALL[..SMALL.find("\t\tEnd Site").unwrap()];
    assert_eq!(cut.lines().count(), 9);
    expect_error(cut, "cut_hierarchy_nl.bvh", 9, &["MOTION"]);
}

#[test]
fn missing_motion_section_is_an_error() {
    let head = &SMALL[..SMALL.find("MOTION").unwrap()];
    let no_motion = format!("{}}}", &head[..head.len() - 2]); // ends "}" on line 15, no newline
    assert_eq!(no_motion.lines().count(), 15);
    expect_error(&no_motion, "no_motion.bvh", 15, &["MOTION"]);
}

#[test]
fn wrong_value_count_on_one_frame_line() {
    expect_error(&replace_line(SMALL, 20, "0.5 90 0 1 0 0 4 5"), "short_row.bvh", 20, &["frame 1", "8 values", "9 channels"]);
    expect_error(&replace_line(SMALL, 21, "1 90 0 2 0 0 7 8 9 10"), "long_row.bvh", 21, &["frame 2", "10 values"]);
}

#[test]
fn non_numeric_nan_and_inf_values() {
    expect_error(&replace_line(SMALL, 20, "0.5 90 0 1 abc 0 4 5 6"), "word.bvh", 20, &["abc", "not a number"]);
    expect_error(&replace_line(SMALL, 19, "0 90 0 0 0 0 1,5 2 3"), "comma.bvh", 19, &["1,5"]);
    expect_error(&replace_line(SMALL, 20, "0.5 90 0 1 0 0 NaN 5 6"), "nan.bvh", 20, &["NaN", "not finite"]);
    expect_error(&replace_line(SMALL, 21, "1 90 0 2 0 0 7 8 nan"), "nan_lower.bvh", 21, &["not finite"]);
    expect_error(&replace_line(SMALL, 19, "inf 90 0 0 0 0 1 2 3"), "inf.bvh", 19, &["inf", "not finite"]);
    expect_error(&replace_line(SMALL, 21, "1 90 0 2 0 0 7 -infinity 9"), "neg_inf.bvh", 21, &["not finite"]);
    expect_error(&replace_line(SMALL, 21, "1 90 0 2 0 0 7 1e999 9"), "overflow.bvh", 21, &["not finite"]);
}

#[test]
fn zero_and_negative_frame_time() {
    expect_error(&replace_line(SMALL, 18, "Frame Time: 0"), "zero_time.bvh", 18, &["frame time"]);
    expect_error(&replace_line(SMALL, 18, "Frame Time: -0.0333333"), "neg_time.bvh", 18, &["frame time"]);
    expect_error(&replace_line(SMALL, 18, "Frame Time: nan"), "nan_time.bvh", 18, &["frame time"]);
    expect_error(&replace_line(SMALL, 18, "Frame Time: fast"), "word_time.bvh", 18, &["Frame Time"]);
}

#[test]
fn empty_motion_is_an_error() {
    let head = &SMALL[..SMALL.find("Frames: 3").unwrap()];
    let empty = format!("{head}Frames: 0\nFrame Time: 0.0333333\n");
    expect_error(&empty, "empty.bvh", 17, &["0 frames"]);
}

#[test]
fn wrong_frames_count_is_an_error() {
    expect_error(&replace_line(SMALL, 17, "Frames: 4"), "too_few.bvh", 21, &["Frames: 4", "3 frame lines"]);
    expect_error(&replace_line(SMALL, 17, "Frames: 2"), "too_many.bvh", 21, &["Frames: 2", "3 frame lines"]);
    expect_error(&replace_line(SMALL, 17, "Frames: many"), "frames_word.bvh", 17, &["Frames"]);
}

#[test]
fn duplicate_joint_names_are_an_error() {
    let dup = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Leg
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -5 0
\t\t}
\t}
\tJOINT Leg
\t{
\t\tOFFSET -1 0 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -5 0
\t\t}
\t}
}
MOTION
Frames: 1
Frame Time: 0.0333333
0 0 0 0 0 0 0 0 0 0 0 0
";
    expect_error(dup, "dup.bvh", 15, &["duplicate", "Leg"]);
}

#[test]
fn channels_count_mismatch_is_an_error() {
    expect_error(&replace_line(SMALL, 9, "\t\tCHANNELS 3 Zrotation Xrotation"), "chan_short.bvh", 9, &["CHANNELS"]);
    expect_error(
        &replace_line(SMALL, 5, "\tCHANNELS 5 Xposition Yposition Zposition Zrotation Xrotation Yrotation"),
        "chan_long.bvh",
        5,
        &["CHANNELS"],
    );
    expect_error(&replace_line(SMALL, 9, "\t\tCHANNELS three Zrotation Xrotation Yrotation"), "chan_word.bvh", 9, &["CHANNELS"]);
}

#[test]
fn two_rotation_channels_are_an_error() {
    // Declared consistently, but a joint with 2 rotation channels has no Euler order.
    let text = replace_line(SMALL, 9, "\t\tCHANNELS 2 Zrotation Xrotation");
    let text = text.replace("0 0 1 2 3\n", "0 0 1 2\n").replace("0 0 4 5 6\n", "0 0 4 5\n").replace("0 0 7 8 9\n", "0 0 7 8\n");
    expect_error(&text, "two_rot.bvh", 6, &["Spine", "rotation channels"]);
}

#[test]
fn hierarchy_errors_found_by_bvh_anim_have_the_right_line() {
    // A malformed OFFSET is not checked by the pre-scan; the error comes from bvh_anim and its
    // 0-based line must be shifted to 1-based.
    expect_error(&replace_line(SMALL, 8, "\t\tOFFSET 0 ten 0"), "bad_offset.bvh", 8, &[]);
    expect_error(&replace_line(SMALL, 9, "\t\tCHANNELS 3 Zrotation Xrotation Wrotation"), "bad_channel.bvh", 9, &[]);
}

#[test]
fn errors_from_load_name_the_real_path() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("on_disk.bvh");
    std::fs::write(&path, replace_line(SMALL, 20, "0.5 90 0 1 0 0 4 5 x")).unwrap();
    let err = Bvh::load(&path).unwrap_err().to_string();
    assert!(err.contains(&format!("{}:20:", path.display())), "{err}");
    let missing = dir.path().join("missing.bvh");
    let err = Bvh::load(&missing).unwrap_err().to_string();
    assert!(err.contains("missing.bvh"), "{err}");
    let binary = dir.path().join("binary.bvh");
    std::fs::write(&binary, [0x48u8, 0x49, 0xff, 0xfe, 0x00]).unwrap();
    let err = Bvh::load(&binary).unwrap_err().to_string();
    assert!(err.contains("binary.bvh") && err.contains("UTF-8"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// writer

const UNUSUAL: &str = "HIERARCHY
ROOT root
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
\tJOINT upper
\t{
\t\tOFFSET 0 1.25 0
\t\tCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
\t\tJOINT lower
\t\t{
\t\t\tOFFSET 0.125 2.5 -0.0625
\t\t\tCHANNELS 3 Xrotation Zrotation Yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 3 0
\t\t\t}
\t\t}
\t}
\tJOINT side
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 3 Yrotation Xrotation Zrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 1 0 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.041666667
0.1 0.2 0.3 10 20 30 0.01 1.25 0 1 2 3 45.123456 -12.5 7.25 1 2 3
0.1 0.2 0.3 10 20 30 0.02 1.5 0 4 5 6 46.654321 -13.5 8.25 4 5 6
";

#[test]
fn writer_keeps_unusual_orders_and_six_channel_joints() {
    let a = parse_str(UNUSUAL, "unusual.bvh").unwrap();
    let lower = &a.joints[a.joint_index("lower").unwrap()];
    assert_eq!(lower.channels, vec![Channel::Xrotation, Channel::Zrotation, Channel::Yrotation]);
    assert_eq!(lower.rotation_order(), Some([0, 2, 1]));
    assert_eq!(a.joints[a.joint_index("side").unwrap()].rotation_order(), Some([1, 0, 2]));
    let upper = &a.joints[a.joint_index("upper").unwrap()];
    assert_eq!(upper.channels.len(), 6);
    assert_eq!(upper.first_channel, 6);
    assert_eq!(lower.first_channel, 12);

    let text = a.to_text();
    let chan_lines: Vec<&str> = text.lines().map(|l| l.trim()).filter(|l| l.starts_with("CHANNELS")).collect();
    assert_eq!(
        chan_lines,
        vec![
            "CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation",
            "CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation",
            "CHANNELS 3 Xrotation Zrotation Yrotation",
            "CHANNELS 3 Yrotation Xrotation Zrotation",
        ]
    );
    let b = parse_str(&text, "unusual_out.bvh").unwrap();
    assert_eq!(b.joint_names(), a.joint_names());
    assert_eq!(b.joints.iter().map(|j| j.parent).collect::<Vec<_>>(), vec![None, Some(0), Some(1), Some(0)]);
    for (ja, jb) in a.joints.iter().zip(&b.joints) {
        assert_eq!(ja.channels, jb.channels);
        assert_eq!(ja.offset, jb.offset);
        assert_eq!(ja.end_site, jb.end_site);
    }
    assert_eq!(b.frame_time, a.frame_time);
    for (x, y) in a.motion.iter().zip(&b.motion) {
        assert!((x - y).abs() < 1e-6, "{x} vs {y}");
    }
    assert!((b.frame(1)[12] - 46.654321).abs() < 1e-4);
    // The structure is identical, so the hierarchy text is too.
    assert_eq!(b.to_text(), text, "writing is stable");
}

#[test]
fn writer_prints_at_least_six_decimals() {
    let mut a = parse_str(SMALL, "small.bvh").unwrap();
    let values = [1.2345678, -0.000123, 1234.5, 0.0, -7.0, 1e-7, -1e-7, 0.5, 123.456789];
    a.motion[..values.len()].copy_from_slice(&values);
    let text = a.to_text();
    let motion = &text[text.find("Frame Time:").unwrap()..];
    let rows: Vec<&str> = motion.lines().skip(1).collect();
    assert_eq!(rows.len(), 3);
    for row in &rows {
        for v in row.split_whitespace() {
            let decimals = v.split_once('.').map(|(_, d)| d.len()).unwrap_or(0);
            assert!(decimals >= 6, "'{v}' in '{row}' has {decimals} decimals");
            assert_ne!(v, "-0.000000", "negative zero in '{row}'");
        }
    }
    let b = parse_str(&text, "six.bvh").unwrap();
    for (i, v) in values.iter().enumerate() {
        assert!((b.motion[i] - v).abs() <= 5e-7 + 1e-7 * v.abs(), "value {i}: {v} came back {}", b.motion[i]);
    }
    assert!(rows[0].split_whitespace().any(|v| v == "1.234568"), "{}", rows[0]);
    // Frame time keeps its precision (not rounded to 6 decimals).
    let mut c = a.clone();
    c.frame_time = 1.0 / 120.0;
    let back = parse_str(&c.to_text(), "ft.bvh").unwrap();
    assert!((back.frame_time - 1.0 / 120.0).abs() < 1e-9, "{}", back.frame_time);
}

#[test]
fn writer_keeps_end_sites_offsets_and_hierarchy_text() {
    let a = parse_str(UNUSUAL, "unusual.bvh").unwrap();
    let text = a.to_text();
    let hier = |t: &str| -> Vec<String> {
        t[..t.find("MOTION").unwrap()].lines().map(|l| l.split_whitespace().collect::<Vec<_>>().join(" ")).filter(|l| !l.is_empty()).collect()
    };
    assert_eq!(hier(&text), hier(UNUSUAL), "the hierarchy is written back token for token");
    assert!(text.contains("Frames: 2\n"));
}

#[test]
fn write_atomic_replaces_and_leaves_no_temp_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("shot.bvh");
    std::fs::write(&path, "old contents that are longer than the new ones").unwrap();
    write_atomic(&path, b"new").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"new");
    let names = |d: &Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    };
    assert_eq!(names(dir.path()), vec!["shot.bvh".to_string()]);

    // Bvh::save goes through it as well; a missing folder is created.
    let a = parse_str(SMALL, "small.bvh").unwrap();
    let nested = dir.path().join("out/nested/take.bvh");
    a.save(&nested).unwrap();
    a.save(&path).unwrap();
    assert_eq!(Bvh::load(&path).unwrap(), a);
    assert_eq!(Bvh::load(&nested).unwrap(), a);
    assert_eq!(names(dir.path()), vec!["out".to_string(), "shot.bvh".to_string()]);
    assert_eq!(names(&dir.path().join("out/nested")), vec!["take.bvh".to_string()]);
}

#[test]

fn write_atomic_failure_leaves_no_temp_file() {
    let dir = tempfile::tempdir().unwrap();
    let names = |d: &Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    };
    // The destination is a non-empty folder: the rename fails.
    let folder = dir.path().join("afolder");
    std::fs::create_dir(&folder).unwrap();
    std::fs::write(folder.join("keep"), "x").unwrap();
    assert!(write_atomic(&folder, b"data").is_err());
    assert!(folder.is_dir());
    assert_eq!(names(dir.path()), vec!["afolder".to_string()], "no temp file after a failed rename");
}

#[test]

fn motion_values_keep_f64_precision() {
    // Unwrapped rotations reach thousands of degrees in real files (cmu-daz-acrnn/salsa/27.bvh
    // has -2056.86, read back as -2056.860107); a 1e-4 round trip needs f64 values.
    let text = replace_line(SMALL, 19, "12345.678901 90 0 -2056.86 0 0 1 2 0.1234567");
    let b = parse_str(&text, "precise.bvh").unwrap();
    let want = [12345.678901, 90.0, 0.0, -2056.86, 0.0, 0.0, 1.0, 2.0, 0.1234567];
    for (c, w) in want.iter().enumerate() {
        assert!((b.frame(0)[c] - w).abs() < 1e-6, "channel {c}: {w} read as {}", b.frame(0)[c]);
    }
}

#[test]

fn joint_names_with_colons_are_kept() {
    let text = SMALL.replace("ROOT Hips", "ROOT mixamorig:Hips").replace("JOINT Spine", "JOINT mixamorig:Spine");
    let b = parse_str(&text, "mixamo.bvh").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(b.joint_names(), vec!["mixamorig:Hips".to_string(), "mixamorig:Spine".to_string()]);
    assert!(b.to_text().contains("ROOT mixamorig:Hips\n"));
}

#[test]

fn bvh_anim_errors_carry_one_line_number() {
    let err = parse_str(&replace_line(SMALL, 8, "\t\tOFFSET 0 ten 0"), "x.bvh").unwrap_err().to_string();
    assert!(err.starts_with("x.bvh:8: "), "{err}");
    assert!(!err.contains(": 7:"), "a second, different line number: {err}");
}
