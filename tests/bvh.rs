//! BVH reading and writing: real-file round trips (and the same hierarchy as `bvh_anim` reads),
//! line endings and encodings, what other tools write that we must read, line-numbered refusals,
//! warnings, the writer. Fuzzing lives in tests/bvh_fuzz.rs; each bug it finds has a test here.

use std::path::{Path, PathBuf};
use std::time::Instant;

use unblock::atomic::write as write_atomic;
use unblock::motion::bvh::{Bvh, BvhError, Channel};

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
            // Round trip: within 1e-4 (6 decimals written). Against the file's text: f64 values,
            // so only the last-digit rounding of very large values.
            let text_tol = 1e-4f64.max(1e-7 * row[c].abs());
            if (rb[c] - ra[c]).abs() > 1e-4 || (ra[c] - row[c]).abs() > text_tol {
                return Err(format!("{p}: frame {f} channel {c}: text {} parsed {} round trip {}", row[c], ra[c], rb[c]));
            }
        }
    }
    Ok(raw.frames)
}

fn parse_str(text: &str, name: &str) -> Result<Bvh, BvhError> {
    Bvh::parse(text.as_bytes(), Path::new(name))
}

/// Parses, failing the test with the error, and returns the warnings too.
fn parse_warn(text: &str, name: &str) -> (Bvh, Vec<String>) {
    Bvh::parse_with_warnings(text.as_bytes(), Path::new(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

use common::SMALL_BVH as SMALL;
// Line numbers of SMALL (1-based): 2 ROOT, 5 root CHANNELS, 6 JOINT, 9 CHANNELS, 16 MOTION,
// 17 Frames, 18 Frame Time, 19-21 frames 0-2.

fn expect_error(text: &str, name: &str, line: usize, words: &[&str]) {
    expect_error_bytes(text.as_bytes(), name, line, words);
}

/// The error must be `name:line: ...`, mention each of `words` (any case) and not be a panic.
fn expect_error_bytes(bytes: &[u8], name: &str, line: usize, words: &[&str]) {
    let result = std::panic::catch_unwind(|| Bvh::parse(bytes, Path::new(name)));
    let result = result.unwrap_or_else(|_| panic!("parsing {name} panicked"));
    let err = match result {
        Ok(_) => panic!("{name}: parsed without error"),
        Err(e) => e.to_string(),
    };
    let tag = format!("{name}:{line}: ");
    assert!(err.starts_with(&tag), "{name}: error should start with '{tag}', got: {err}");
    for w in words {
        assert!(err.to_lowercase().contains(&w.to_lowercase()), "{name}: error should mention '{w}', got: {err}");
    }
}

fn replace_line(text: &str, line: usize, with: &str) -> String {
    text.lines().enumerate().map(|(i, l)| if i + 1 == line { with.to_string() } else { l.to_string() }).collect::<Vec<_>>().join("\n")
        + "\n"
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
                s.spawn(move || files.iter().skip(w).step_by(2).map(|f| (f.clone(), check_round_trip(f))).collect::<Vec<_>>())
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
    // Cut inside a frame line with most frames missing: the cut line is named.
    let text = frames_text(20, 10);
    let cut = &text[..text.trim_end().rfind(' ').unwrap()];
    expect_error(cut, "cut_in_line.bvh", 28, &["frame 9", "values"]);
    // Cut at the end of a frame line, most frames missing: reported at the last line present.
    expect_error(&frames_text(20, 17), "cut_at_line.bvh", 35, &["Frames: 20", "17 frame lines", "truncated"]);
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
fn cut_after_a_joint_name_says_truncated_once() {
    // The file ends on "\tJOINT Sp" with no newline: the reader was waiting for '{'.
    let cut = &SMALL[..SMALL.find("Spine").unwrap() + 2];
    let err = parse_str(cut, "cut_name.bvh").unwrap_err().to_string();
    assert_eq!(err, "cut_name.bvh:6: no MOTION section: the file ends inside joint 'Sp' (file truncated?)");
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
fn a_frames_count_that_is_not_a_number_is_an_error() {
    expect_error(&replace_line(SMALL, 17, "Frames: many"), "frames_word.bvh", 17, &["Frames"]);
}

/// SMALL's hierarchy with `Frames: declared` and `lines` copies of its first frame line.
fn frames_text(declared: usize, lines: usize) -> String {
    let all: Vec<&str> = SMALL.lines().collect();
    let mut out: Vec<String> = all[..18].iter().map(|l| l.to_string()).collect();
    out[16] = format!("Frames: {declared}");
    out.extend(std::iter::repeat(all[18].to_string()).take(lines));
    out.join("\n") + "\n"
}

#[test]
fn a_frames_count_the_lines_disagree_with_is_read_as_the_lines() {
    // As Blender's and three.js's readers do: more lines than declared, or up to a tenth fewer.
    for (declared, lines) in [(2, 3), (1, 3), (290, 314), (20, 18), (10, 9)] {
        let (b, warnings) = parse_warn(&frames_text(declared, lines), "miscount.bvh");
        assert_eq!(b.num_frames(), lines, "Frames: {declared}, {lines} lines");
        assert_eq!(warnings, vec![format!("line {}: 'Frames: {declared}' but {lines} frame lines follow; reading {lines}", 18 + lines)]);
    }
    // More fewer (a file cut off): refused, at the last line.
    expect_error(&frames_text(20, 17), "cut.bvh", 35, &["'Frames: 20' but 17 frame lines follow", "truncated"]);
    expect_error(&replace_line(SMALL, 17, "Frames: 4"), "too_few.bvh", 21, &["Frames: 4", "3 frame lines", "truncated"]);
    expect_error(&frames_text(9, 8), "short_pose.bvh", 26, &["Frames: 9", "8 frame lines", "truncated"]);
}

#[test]
fn a_last_frame_line_cut_short_is_dropped_with_a_warning() {
    let text = frames_text(20, 20);
    let cut = &text[..text.trim_end().rfind(' ').unwrap()];
    let (b, warnings) = parse_warn(cut, "cut_last.bvh");
    assert_eq!(b.num_frames(), 19);
    assert_eq!(b, parse_str(&frames_text(19, 19), "whole.bvh").unwrap(), "the 19 whole frames as written");
    let channels = b.num_channels;
    assert_eq!(
        warnings,
        vec![
            format!("line 38: the last frame line is cut short ({} of {channels} values; file truncated?); dropped it", channels - 1),
            "line 37: 'Frames: 20' but 19 frame lines follow; reading 19".to_string(),
        ]
    );
    // A short line with whole lines after it is an error on its line.
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let short = lines[25].rsplit_once(' ').unwrap().0.to_string();
    lines[25] = short;
    expect_error(&(lines.join("\n") + "\n"), "short_inside.bvh", 26, &["frame 7", "values"]);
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
fn malformed_offset_and_unknown_channel_name_the_line() {
    expect_error(&replace_line(SMALL, 8, "\t\tOFFSET 0 ten 0"), "bad_offset.bvh", 8, &["OFFSET", "'ten'", "not a number"]);
    expect_error(&replace_line(SMALL, 8, "\t\tOFFSET 0 10"), "short_offset.bvh", 8, &["OFFSET", "2 values"]);
    expect_error(
        &replace_line(SMALL, 9, "\t\tCHANNELS 3 Zrotation Xrotation Wrotation"),
        "bad_channel.bvh",
        9,
        &["unknown channel", "'Wrotation'"],
    );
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
        t[..t.find("MOTION").unwrap()]
            .lines()
            .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
            .filter(|l| !l.is_empty())
            .collect()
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
fn hierarchy_errors_carry_one_line_number() {
    let err = parse_str(&replace_line(SMALL, 8, "\t\tOFFSET 0 ten 0"), "x.bvh").unwrap_err().to_string();
    assert!(err.starts_with("x.bvh:8: "), "{err}");
    assert!(!err.contains(": 7:"), "a second, different line number: {err}");
}

// ---------------------------------------------------------------------------------------------
// the same hierarchy as bvh_anim, and parse speed

/// The hierarchy of a file as `bvh_anim` 0.4 reads it, or None where it refuses or panics.
/// It reads a name up to the first ':' or space; the motion is left out (Frames: 0), as it is
/// not what is compared.
fn bvh_anim_hierarchy(header: &str) -> Option<bvh_anim::Bvh> {
    let hierarchy_only = format!("{header}MOTION\nFrames: 0\nFrame Time: 0.0333333\n");
    let read = std::panic::catch_unwind(|| bvh_anim::from_bytes(hierarchy_only.as_bytes()));
    read.ok()?.ok()
}

/// The text up to the MOTION line: all `bvh_anim` needs to read the hierarchy.
fn header_of(path: &Path) -> String {
    use std::io::BufRead;
    let mut reader = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut header = String::new();
    let mut line = String::new();
    while reader.read_line(&mut line).unwrap() > 0 {
        if line.trim().eq_ignore_ascii_case("MOTION") {
            break;
        }
        header.push_str(&line);
        line.clear();
    }
    header
}

/// Ours and bvh_anim's reading of one hierarchy agree: names (up to bvh_anim's cut), parents,
/// offsets, End Sites and channels.
fn same_hierarchy(ours: &Bvh, theirs: &bvh_anim::Bvh) -> Result<(), String> {
    use bvh_anim::ChannelType as C;
    let theirs: Vec<_> = theirs.joints().collect();
    if theirs.len() != ours.joints.len() {
        return Err(format!("{} joints, bvh_anim reads {}", ours.joints.len(), theirs.len()));
    }
    for (o, t) in ours.joints.iter().zip(&theirs) {
        let t = t.data();
        let cut = o.name.split(|c: char| c == ':' || c.is_ascii_whitespace()).next().unwrap_or("");
        let channels: Vec<&str> = t
            .channels()
            .iter()
            .map(|c| match c.channel_type() {
                C::PositionX => "Xposition",
                C::PositionY => "Yposition",
                C::PositionZ => "Zposition",
                C::RotationX => "Xrotation",
                C::RotationY => "Yrotation",
                C::RotationZ => "Zrotation",
            })
            .collect();
        let near = |a: [f64; 3], b: [f64; 3]| (0..3).all(|k| close(a[k], b[k], 1e-6));
        let agree = t.name() == cut
            && t.parent_index() == o.parent
            && near([t.offset().x as f64, t.offset().y as f64, t.offset().z as f64], o.offset)
            && match (t.end_site(), o.end_site) {
                (None, None) => true,
                (Some(a), Some(b)) => near([a.x as f64, a.y as f64, a.z as f64], b),
                _ => false,
            }
            && channels == o.channels.iter().map(|c| c.name()).collect::<Vec<_>>();
        if !agree {
            return Err(format!("joint '{}' reads differently: bvh_anim has {t:?}, we have {o:?}", o.name));
        }
    }
    Ok(())
}

#[test]
fn every_mocap_hierarchy_reads_the_same_as_bvh_anim() {
    let Some(dir) = mocap_dir() else {
        return;
    };
    let mut compared = 0;
    let mut bvh_anim_refused = Vec::new();
    let mut differ = Vec::new();
    for path in bvh_files(&dir) {
        let header = header_of(&path);
        let Some(theirs) = bvh_anim_hierarchy(&header) else {
            bvh_anim_refused.push(path.display().to_string());
            continue;
        };
        // Ours reads the same header with one frame of zeros.
        let channels: usize = theirs.joints().map(|j| j.data().channels().len()).sum();
        let one_frame = format!("{header}MOTION\nFrames: 1\nFrame Time: 0.0333333\n{}\n", vec!["0"; channels].join(" "));
        match parse_str(&one_frame, &path.display().to_string()) {
            Ok(ours) => match same_hierarchy(&ours, &theirs) {
                Ok(()) => compared += 1,
                Err(e) => differ.push(format!("{}: {e}", path.display())),
            },
            Err(e) => differ.push(format!("we refuse what bvh_anim reads: {e}")),
        }
    }
    eprintln!("{compared} hierarchies read the same as bvh_anim; bvh_anim refuses {}: {:?}", bvh_anim_refused.len(), bvh_anim_refused);
    assert!(differ.is_empty(), "{} files differ:\n{}", differ.len(), differ.join("\n"));
    assert!(compared > 0);
}

#[test]
fn the_fixtures_read_the_same_as_bvh_anim() {
    for (name, text) in [("small.bvh", SMALL), ("unusual.bvh", UNUSUAL)] {
        let theirs = bvh_anim::from_bytes(text.as_bytes()).unwrap();
        same_hierarchy(&parse_str(text, name).unwrap(), &theirs).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

/// Parse throughput on the shared mocap, to compare reader versions:
/// `cargo test --release --test bvh -- --ignored --nocapture parse_speed`.
#[test]
#[ignore]
fn parse_speed_on_the_shared_mocap() {
    let Some(dir) = mocap_dir() else {
        return;
    };
    let texts: Vec<(PathBuf, Vec<u8>)> = bvh_files(&dir).into_iter().map(|p| (p.clone(), std::fs::read(&p).unwrap())).collect();
    let bytes: usize = texts.iter().map(|(_, t)| t.len()).sum();
    for _ in 0..3 {
        let t = Instant::now();
        for (path, text) in &texts {
            Bvh::parse(text, path).unwrap();
        }
        let s = t.elapsed().as_secs_f64();
        eprintln!("parsed {} files, {:.0} MB in {s:.2} s: {:.0} MB/s", texts.len(), bytes as f64 / 1e6, bytes as f64 / 1e6 / s);
    }
}

// ---------------------------------------------------------------------------------------------
// what other tools write: encodings, line endings, spelling

#[test]
fn utf8_byte_order_mark_before_hierarchy_is_skipped() {
    let with_bom = format!("\u{feff}{SMALL}");
    assert_eq!(parse_str(&with_bom, "bom.bvh").unwrap(), parse_str(SMALL, "small.bvh").unwrap());
    // Lines still count from the first line of text.
    expect_error(&format!("\u{feff}{}", replace_line(SMALL, 20, "0.5 90 0 1 0 0 4 5")), "bom_bad.bvh", 20, &["frame 1"]);
}

#[test]
fn cr_only_and_mixed_line_endings_parse_and_count_lines() {
    let lf = parse_str(SMALL, "lf.bvh").unwrap();
    let cr = SMALL.replace('\n', "\r");
    assert_eq!(parse_str(&cr, "cr.bvh").unwrap(), lf, "CR-only (old Mac) endings");
    // CR, LF and CRLF in turn: still one line each.
    let endings = ["\r", "\n", "\r\n"];
    let mixed: String = SMALL.lines().enumerate().map(|(i, l)| format!("{l}{}", endings[i % 3])).collect();
    assert_eq!(parse_str(&mixed, "mixed3.bvh").unwrap(), lf);
    let bad: String =
        replace_line(SMALL, 20, "0.5 90 0 1 0 0 4 5").lines().enumerate().map(|(i, l)| format!("{l}{}", endings[i % 3])).collect();
    expect_error(&bad, "mixed3_bad.bvh", 20, &["frame 1"]);
    expect_error(&replace_line(SMALL, 8, "\t\tOFFSET 0 x 0").replace('\n', "\r"), "cr_bad.bvh", 8, &["'x'"]);
}

#[test]
fn tabs_and_e_notation_numbers_parse() {
    let text = SMALL
        .replace("OFFSET 0 10 0", "OFFSET\t0\t1E+01\t0")
        .replace("OFFSET 0 5 0", "OFFSET 5e-1 5E0 -1e-3")
        .replace("Frame Time: 0.0333333", "Frame Time:\t3.33333e-2")
        .replace("0 90 0 0 0 0 1 2 3", "0\t9e1\t0 0 0 0 1E+00 2e0\t3.0e+0");
    let b = parse_str(&text, "enotation.bvh").unwrap();
    assert_eq!(b.joints[1].offset, [0.0, 10.0, 0.0]);
    assert_eq!(b.joints[1].end_site, Some([0.5, 5.0, -0.001]));
    assert!((b.frame_time - 0.0333333).abs() < 1e-12);
    assert_eq!(b.frame(0), &[0.0, 90.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0]);
}

#[test]
fn lowercase_keywords_and_channel_names_parse() {
    let lower = "hierarchy
root Hips
{
\toffset 0 0 0
\tchannels 6 XPOSITION yposition Zposition zrotation xrotation YROTATION
\tjoint Spine
\t{
\t\tOffset 0 10 0
\t\tChannels 3 Zrotation Xrotation Yrotation
\t\tend site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
}
motion
frames: 3
frame time: 0.0333333
0 90 0 0 0 0 1 2 3
0.5 90 0 1 0 0 4 5 6
1 90 0 2 0 0 7 8 9
";
    assert_eq!(parse_str(lower, "lower.bvh").unwrap(), parse_str(SMALL, "small.bvh").unwrap());
    let mixed = SMALL.replace("End Site", "End site").replace("ROOT Hips", "Root Hips").replace("Frames: 3", "FRAMES:3");
    assert_eq!(parse_str(&mixed, "mixed_case.bvh").unwrap(), parse_str(SMALL, "small.bvh").unwrap());
    // The writer spells them the standard way.
    let text = parse_str(lower, "lower.bvh").unwrap().to_text();
    assert!(text.contains("ROOT Hips\n") && text.contains("End Site\n") && text.contains("Xposition Yposition Zposition"), "{text}");
}

#[test]
fn mixed_case_root_is_read_without_a_duplicate_name_error() {
    // Once a misleading "duplicate joint name" on line 1: the pre-scan only knew "ROOT".
    let text = SMALL.replace("ROOT Hips", "Root hip").replace("JOINT Spine", "Joint spine");
    let b = parse_str(&text, "root_case.bvh").unwrap();
    assert_eq!(b.joint_names(), vec!["hip".to_string(), "spine".to_string()]);
    // A real duplicate still names its own line, whatever the keyword's case.
    let dup = SMALL.replace("ROOT Hips", "Root hip").replace("JOINT Spine", "joint hip");
    expect_error(&dup, "root_case_dup.bvh", 6, &["duplicate joint name 'hip'", "line 2"]);
}

#[test]
fn joint_names_with_spaces_and_colons_are_kept_as_written() {
    let text = SMALL
        .replace("ROOT Hips", "ROOT Character1: Hips")
        .replace("JOINT Spine", "JOINT mixamorig:Spine  Upper\tPart {")
        .replace("\t{\n\t\tOFFSET 0 10 0", "\t\tOFFSET 0 10 0");
    let b = parse_str(&text, "names.bvh").unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!(b.joint_names(), vec!["Character1: Hips".to_string(), "mixamorig:Spine  Upper\tPart".to_string()]);
    let back = parse_str(&b.to_text(), "names_out.bvh").unwrap();
    assert_eq!(back, b, "names survive the writer");
}

#[test]
fn names_do_not_keep_invisible_whitespace_at_their_ends() {
    // Found by the fuzzer: a vertical tab (not ASCII whitespace to `split_ascii_whitespace`) ended a name.
    let text = SMALL.replace("ROOT Hips", "ROOT Hips\u{b}").replace("JOINT Spine", "JOINT \u{a0}Spine\u{3000}");
    let b = parse_str(&text, "invisible.bvh").unwrap();
    assert_eq!(b.joint_names(), vec!["Hips".to_string(), "Spine".to_string()]);
}

// ---------------------------------------------------------------------------------------------
// hierarchies other tools write

#[test]
fn leaf_joint_without_end_site_is_read() {
    // SFU and Azure Kinect exports end chains in a JOINT with channels and no End Site; once
    // "HIERARCHY declares 12 channels but 9 were read".
    let text = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 5 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t}
\t}
}
MOTION
Frames: 1
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3 4 5 6
";
    let b = parse_str(text, "leaf.bvh").unwrap();
    assert_eq!(b.joint_names(), vec!["Hips", "Spine", "Head"]);
    assert_eq!(b.joints[2].parent, Some(1));
    assert_eq!(b.joints[2].end_site, None);
    assert_eq!(b.joints[2].first_channel, 9);
    assert_eq!(b.num_channels, 12);
    assert_eq!(parse_str(&b.to_text(), "leaf_out.bvh").unwrap(), b);
}

#[test]
fn end_site_beside_child_joints_is_read() {
    // Xsens exports with props: a joint with an End Site and then child joints; once "duplicate joint name".
    let text = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Hand
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 2 0
\t\t}
\t\tJOINT Prop1
\t\t{
\t\t\tOFFSET 1 0 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 1 0 0
\t\t\t}
\t\t}
\t\tJOINT Prop2
\t\t{
\t\t\tOFFSET -1 0 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t}
\t}
}
MOTION
Frames: 1
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3 4 5 6 7 8 9
";
    let (b, warnings) = parse_warn(text, "props.bvh");
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(b.joint_names(), vec!["Hips", "Hand", "Prop1", "Prop2"]);
    assert_eq!(b.joints.iter().map(|j| j.parent).collect::<Vec<_>>(), vec![None, Some(0), Some(1), Some(1)]);
    assert_eq!(b.joints[1].end_site, Some([0.0, 2.0, 0.0]));
    assert_eq!(b.joints[2].end_site, Some([1.0, 0.0, 0.0]));
    assert_eq!(parse_str(&b.to_text(), "props_out.bvh").unwrap(), b);
}

#[test]
fn several_end_sites_keep_the_first_with_a_warning() {
    let text = SMALL.replace("\t\t\tOFFSET 0 5 0\n\t\t}\n", "\t\t\tOFFSET 0 5 0\n\t\t}\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 7 0\n\t\t}\n");
    let (b, warnings) = parse_warn(&text, "two_ends.bvh");
    assert_eq!(b.joints[1].end_site, Some([0.0, 5.0, 0.0]));
    assert_eq!(warnings, vec!["line 14: joint 'Spine' has a second End Site; keeping the first".to_string()]);
}

#[test]
fn zero_length_bones_are_valid() {
    let text = SMALL.replace("OFFSET 0 10 0", "OFFSET 0 0 0").replace("OFFSET 0 5 0", "OFFSET 0 0 -0");
    let b = parse_str(&text, "zero_bones.bvh").unwrap();
    assert_eq!(b.joints[1].offset, [0.0; 3]);
    assert_eq!(b.joints[1].end_site, Some([0.0; 3]));
    let back = parse_str(&b.to_text(), "zero_bones_out.bvh").unwrap();
    assert_eq!(back, b);
    assert!(!b.to_text().contains("-0"), "no negative zero written");
}

#[test]
fn braces_on_the_keyword_line_parse() {
    let text = SMALL
        .replace("ROOT Hips\n{", "ROOT Hips {")
        .replace("\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 5 0\n\t\t}", "\t\tEnd Site { OFFSET 0 5 0 }")
        .replace("\t}\n}\n", "\t}}\n");
    assert_eq!(parse_str(&text, "braces.bvh").unwrap_or_else(|e| panic!("{e}\n{text}")), parse_str(SMALL, "small.bvh").unwrap());
}

// ---------------------------------------------------------------------------------------------
// motion other tools write: frame counts, trailing text, frame times

#[test]
fn one_extra_frame_line_is_a_warning() {
    let (b, warnings) = parse_warn(&replace_line(SMALL, 17, "Frames: 2"), "one_extra.bvh");
    assert_eq!(b.num_frames(), 3, "the lines win");
    assert_eq!(warnings, vec!["line 21: 'Frames: 2' but 3 frame lines follow; reading 3".to_string()]);
    // parse drops the warning and reads the same.
    assert_eq!(parse_str(&replace_line(SMALL, 17, "Frames: 2"), "one_extra.bvh").unwrap(), b);
}

#[test]
fn trailing_text_after_the_last_frame_is_ignored() {
    // Second Life exports can end in blank lines and key lists after the declared frames.
    let text = format!("{SMALL}\n\n   \nKEYS 0 2\nease in\n0 1 2\n");
    let (b, warnings) = parse_warn(&text, "second_life.bvh");
    assert_eq!(b, parse_str(SMALL, "small.bvh").unwrap());
    assert_eq!(warnings, vec!["line 25: ignoring the text after the last frame, from 'KEYS 0 2'".to_string()]);
    // Blank lines alone say nothing.
    let (_, warnings) = parse_warn(&format!("{SMALL}\n\n \t\n"), "blank_tail.bvh");
    assert!(warnings.is_empty(), "{warnings:?}");
    // Before the declared frames are read, text is an error on its line.
    let early = replace_line(SMALL, 20, "KEYS 0 2");
    expect_error(&early, "early_junk.bvh", 20, &["frame 1", "'KEYS'", "not a number"]);
}

#[test]
fn absurd_frame_counts_are_refused_without_allocating() {
    // The count is checked against what the file holds before the motion buffer is sized.
    for count in ["99999999999", "18446744073709551615", "4611686018427387904"] {
        expect_error(
            &replace_line(SMALL, 17, &format!("Frames: {count}")),
            "huge.bvh",
            21,
            &[&format!("Frames: {count}"), "3 frame lines", "truncated"],
        );
    }
    expect_error(&replace_line(SMALL, 17, "Frames: 18446744073709551616"), "overflow.bvh", 17, &["Frames: N"]);
    expect_error(&replace_line(SMALL, 17, "Frames: -1"), "negative.bvh", 17, &["Frames: N", "'Frames: -1'"]);
    expect_error(&replace_line(SMALL, 17, "Frames: 2.5"), "fraction.bvh", 17, &["Frames: N"]);
    expect_error(&replace_line(SMALL, 17, "Frames:"), "no_count.bvh", 17, &["Frames: N"]);
}

#[test]
fn bad_frame_times_are_refused() {
    for (time, words) in [
        ("0", &["positive"][..]),
        ("-0", &["positive"]),
        ("-0.0333333", &["positive"]),
        ("NaN", &["positive"]),
        ("inf", &["positive"]),
        ("1e308", &["'1e308' s", "at most 1 s"]),
        ("1e999", &["positive"]),
        ("33.333", &["frame time 33.333 s (did you mean 33.333 ms?)"]),
        ("1.5", &["frame time 1.5 s (did you mean 1.5 ms?)"]),
        ("1e-7", &["frames per second"]),
        ("5e-324", &["frames per second"]),
    ] {
        expect_error(&replace_line(SMALL, 18, &format!("Frame Time: {time}")), &format!("time_{time}.bvh"), 18, words);
    }
}

#[test]
fn key_export_frame_times_up_to_1_s_are_fine() {
    // Blocking exported at 1-10 fps (one frame per key) is legal, tests/data/wild/keys_1fps.bvh too.
    for time in ["0.1", "0.5", "0.999", "1", "1.0", "0.0001"] {
        let b = parse_str(&replace_line(SMALL, 18, &format!("Frame Time: {time}")), "keys.bvh").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(b.frame_time, time.parse::<f64>().unwrap());
    }
}

// ---------------------------------------------------------------------------------------------
// refusals, each on its line

#[test]
fn not_a_bvh_file_says_what_it_found() {
    expect_error("{\"joints\": []}\n", "json.bvh", 1, &["not a BVH file: expected HIERARCHY on line 1, found '{\"joints\": []}'"]);
    expect_error("\n\n  Some notes\nHIERARCHY\n", "notes.bvh", 3, &["not a BVH file", "'Some notes'"]);
    expect_error("", "empty.bvh", 1, &["empty file"]);
    expect_error(" \n\t\n", "blank.bvh", 1, &["empty file"]);
    // A BVH keyword first is named as such.
    expect_error(&SMALL.replace("HIERARCHY\n", ""), "no_hierarchy.bvh", 1, &["'ROOT' before HIERARCHY"]);
    expect_error(&format!("JOINT Spine\n{SMALL}"), "joint_first.bvh", 1, &["'JOINT' before HIERARCHY"]);
}

#[test]
fn non_utf8_and_utf16_text_are_refused() {
    // A Latin-1 name on line 6: the byte offset and line are named.
    let mut latin1 = SMALL.replace("JOINT Spine", "JOINT Schulter_X").into_bytes();
    let x = SMALL.find("JOINT Spine").unwrap() + "JOINT Schulter_".len();
    assert_eq!(latin1[x], b'X');
    latin1[x] = 0xE4; // 'ä' in Latin-1
    expect_error_bytes(&latin1, "latin1.bvh", 6, &["not UTF-8", &format!("byte {x}"), "0xE4"]);
    // UTF-16 with either byte-order mark, and without one.
    let utf16: Vec<u16> = SMALL.encode_utf16().collect();
    let le: Vec<u8> = [0xFF, 0xFE].into_iter().chain(utf16.iter().flat_map(|u| u.to_le_bytes())).collect();
    let be: Vec<u8> = [0xFE, 0xFF].into_iter().chain(utf16.iter().flat_map(|u| u.to_be_bytes())).collect();
    let no_bom: Vec<u8> = utf16.iter().flat_map(|u| u.to_le_bytes()).collect();
    expect_error_bytes(&le, "utf16le.bvh", 1, &["UTF-16 text: save it as UTF-8"]);
    expect_error_bytes(&be, "utf16be.bvh", 1, &["UTF-16 text: save it as UTF-8"]);
    expect_error_bytes(&no_bom, "utf16.bvh", 1, &["UTF-16", "save it as UTF-8"]);
    // The byte offset counts the UTF-8 byte-order mark.
    let mut bom_latin1 = b"\xEF\xBB\xBF".to_vec();
    bom_latin1.extend_from_slice(&latin1);
    expect_error_bytes(&bom_latin1, "bom_latin1.bvh", 6, &[&format!("byte {}", x + 3)]);
}

#[test]
fn second_root_is_refused() {
    let root = &SMALL[SMALL.find("ROOT").unwrap()..SMALL.find("MOTION").unwrap()];
    let two = SMALL.replace("MOTION\n", &format!("{}MOTION\n", root.replace("Hips", "Hips2").replace("Spine", "Spine2")));
    expect_error(&two, "two_roots.bvh", 16, &["second ROOT 'Hips2' (line 16): only one skeleton per file is supported"]);
    // A ROOT inside a joint is named as such.
    let nested = SMALL.replace("JOINT Spine", "ROOT Spine");
    expect_error(&nested, "nested_root.bvh", 6, &["ROOT 'Spine' inside joint 'Hips'"]);
}

#[test]
fn second_hierarchy_is_refused() {
    expect_error(&SMALL.replace("ROOT Hips", "HIERARCHY\nROOT Hips"), "two_hierarchies.bvh", 2, &["second HIERARCHY", "line 1"]);
}

#[test]
fn root_or_joint_without_a_name_is_refused() {
    expect_error(&SMALL.replace("ROOT Hips", "ROOT :"), "root_colon.bvh", 2, &["ROOT without a name", "':'"]);
    expect_error(&SMALL.replace("ROOT Hips", "ROOT"), "root_bare.bvh", 2, &["ROOT without a name"]);
    expect_error(&SMALL.replace("JOINT Spine", "JOINT   "), "joint_bare.bvh", 6, &["JOINT without a name"]);
    expect_error(&SMALL.replace("JOINT Spine\n\t{", "JOINT {"), "joint_brace.bvh", 6, &["JOINT without a name"]);
}

#[test]
fn unbalanced_braces_name_their_line() {
    // An extra '}' after the ROOT closes: "unmatched", not "no MOTION".
    expect_error(&SMALL.replace("}\nMOTION", "}\n}\nMOTION"), "extra_close.bvh", 16, &["unmatched '}'"]);
    // An extra '}' inside: the JOINT after it is outside the ROOT.
    let inner = UNUSUAL.replace("\t\t}\n\t}\n\tJOINT side", "\t\t}\n\t}\n}\n\tJOINT side");
    expect_error(&inner, "extra_close_inner.bvh", 21, &["JOINT 'side' outside the ROOT"]);
    // A missing '}' before MOTION names MOTION's line and the open joint.
    expect_error(
        &SMALL.replace("\t}\n}\nMOTION", "\t}\nMOTION"),
        "missing_close.bvh",
        15,
        &["MOTION inside joint 'Hips' (line 2)", "'}' is missing"],
    );
    // '{' without a keyword, and a keyword without '{'.
    expect_error(&SMALL.replace("\t\tEnd Site\n", ""), "stray_open.bvh", 10, &["unexpected '{'"]);
    expect_error(&SMALL.replace("JOINT Spine\n\t{", "JOINT Spine"), "no_open.bvh", 7, &["expected '{' after JOINT 'Spine'", "'OFFSET'"]);
}

#[test]
fn channel_lists_are_checked() {
    expect_error(&replace_line(SMALL, 9, "\t\tCHANNELS 3 Zrotation Xrotation Zrotation"), "twice.bvh", 9, &["Zrotation twice"]);
    expect_error(&replace_line(SMALL, 9, "\t\tCHANNELS 99999999999999999999 Zrotation"), "huge_count.bvh", 9, &["CHANNELS needs a count"]);
    expect_error(&replace_line(SMALL, 9, "\t\tCHANNELS"), "no_count.bvh", 9, &["CHANNELS needs a count"]);
    expect_error(&replace_line(SMALL, 9, "\t\tCHANNELS 3 Zrotation Xrotation Yrot"), "abbrev.bvh", 9, &["unknown channel 'Yrot'"]);
    expect_error(
        &SMALL.replace("\t\t\tOFFSET 0 5 0", "\t\t\tOFFSET 0 5 0\n\t\t\tCHANNELS 0"),
        "end_site_channels.bvh",
        13,
        &["CHANNELS in the End Site"],
    );
    expect_error(
        &SMALL.replace("\t\tCHANNELS 3 Zrotation Xrotation Yrotation", "\t\tCHANNELS 0\n\t\tCHANNELS 0"),
        "two_lists.bvh",
        10,
        &["second CHANNELS"],
    );
}

#[test]
fn one_rotation_channel_is_an_error_on_the_joint_line() {
    let text = replace_line(SMALL, 9, "\t\tCHANNELS 1 Yrotation");
    let text = text.replace("0 0 1 2 3\n", "0 0 1\n").replace("0 0 4 5 6\n", "0 0 4\n").replace("0 0 7 8 9\n", "0 0 7\n");
    expect_error(&text, "one_rot.bvh", 6, &["joint 'Spine' has 1 rotation channels; expected 0 or 3"]);
}

#[test]
fn non_finite_or_absurd_offsets_are_refused() {
    for (value, words) in [
        ("inf", &["'inf'", "not finite"][..]),
        ("nan", &["'nan'", "not finite"]),
        ("1e309", &["not finite"]),
        ("1e7", &["'1e7'", "bone length"]),
        ("-1000001", &["bone length"]),
    ] {
        expect_error(&replace_line(SMALL, 8, &format!("\t\tOFFSET 0 {value} 0")), &format!("offset_{value}.bvh"), 8, words);
        expect_error(&replace_line(SMALL, 12, &format!("\t\t\tOFFSET {value} 0 0")), &format!("end_{value}.bvh"), 12, words);
    }
    // 1e6 itself is a (huge) bone.
    parse_str(&replace_line(SMALL, 8, "\t\tOFFSET 0 1e6 0"), "big_bone.bvh").unwrap();
}

#[test]
fn missing_or_repeated_offsets_are_refused() {
    expect_error(&SMALL.replace("\t\tOFFSET 0 10 0\n", ""), "no_offset.bvh", 6, &["joint 'Spine' has no OFFSET"]);
    expect_error(&SMALL.replace("\t\t\tOFFSET 0 5 0\n", ""), "no_end_offset.bvh", 10, &["End Site of joint 'Spine' has no OFFSET"]);
    expect_error(
        &SMALL.replace("\t\tOFFSET 0 10 0\n", "\t\tOFFSET 0 10 0\n\t\tOFFSET 0 10 0\n"),
        "two_offsets.bvh",
        9,
        &["second OFFSET in joint 'Spine'"],
    );
}

#[test]
fn deep_nesting_is_refused_not_a_stack_overflow() {
    let chain = |depth: usize| -> String {
        let mut text = String::from("HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n");
        for d in 1..depth {
            text.push_str(&format!("JOINT j{d}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"));
        }
        text.push_str(&"}\n".repeat(depth));
        text.push_str(&format!("MOTION\nFrames: 1\nFrame Time: 0.0333333\n{}\n", vec!["0"; 3 * depth].join(" ")));
        text
    };
    let deep = parse_str(&chain(500), "deep.bvh").unwrap();
    assert_eq!(parse_str(&deep.to_text(), "deep_out.bvh").unwrap(), deep);
    expect_error(&chain(100_000), "too_deep.bvh", 1 + 4 * 1000 + 1, &["nested more than 1000 deep"]);
}

#[test]
fn parse_is_parse_with_warnings_less_the_warnings() {
    let text = format!("{}junk\n", replace_line(SMALL, 17, "Frames: 2"));
    let (b, warnings) = parse_warn(&text, "w.bvh");
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    assert!(warnings.iter().all(|w| w.starts_with("line ")), "{warnings:?}");
    assert_eq!(parse_str(&text, "w.bvh").unwrap(), b);
    assert!(parse_warn(SMALL, "small.bvh").1.is_empty());
}
