//! Fuzzing the BVH reader: no mutation of real BVH text makes `Bvh::parse` panic, every refusal
//! names the file, and whatever it accepts is sound and writes back to itself.
//!
//! Seeds: two small fixtures built here and, when the shared mocap is present, the smallest file
//! of four of its folders, cut to their first 20 frames. A case applies 1-4 mutations: byte
//! flips, a line deleted, duplicated or moved, a word replaced by an edge value (1e308, -0, 99999999999,
//! nan, a keyword, a brace), truncation, an inserted byte-order mark, CR or block, all line
//! endings turned to CR or CRLF.
//!
//! Deterministic: proptest's RNG from a fixed seed (`UNBLOCK_FUZZ_SEED=N` picks another).
//! Failures are shrunk and printed, not persisted; each one becomes a named regression test in
//! tests/bvh.rs. A normal run is 10 000 cases; a long run:
//!
//!     UNBLOCK_FUZZ_CASES=200000 cargo test --release --test bvh_fuzz -- --nocapture

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use unblock::motion::bvh::Bvh;

use common::fuzz::{self, Vocabulary};
use common::mocap_dir;
mod common;

/// The name every case is parsed under; every error must start with it.
const ORIGIN: &str = "fuzz/case.bvh";
/// Frames kept of each mocap seed: enough for every motion path, small enough for 10 000 cases.
const SEED_FRAMES: usize = 20;

use common::SMALL_BVH as SMALL;

/// What other tools write: lowercase keywords, names with spaces and colons, a leaf JOINT with no
/// End Site, an End Site beside child joints, E-notation, CRLF, one extra frame line.
const ODD: &str = "hierarchy\r
Root mixamorig:Hips\r
{\r
\toffset 0 9.5e1 0\r
\tchannels 6 XPOSITION Yposition Zposition zrotation xrotation yrotation\r
\tJOINT Left Hand\r
\t{\r
\t\tOFFSET 1E+01 0 0\r
\t\tCHANNELS 3 Xrotation Yrotation Zrotation\r
\t\tend site\r
\t\t{\r
\t\t\tOFFSET 2 0 0\r
\t\t}\r
\t\tJOINT Prop\r
\t\t{\r
\t\t\tOFFSET 0 0 0\r
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation\r
\t\t}\r
\t}\r
}\r
MOTION\r
Frames: 2\r
Frame Time: 0.1\r
0 95 0 0 0 0 1e-3 2 3 4 5 6\r
0 95 1 0 0 0 1 2 3 4 5 6\r
0 95 2 0 0 0 1 2 3 4 5 6\r
";

/// Words a mutation puts in place of another: edge numbers, keywords, braces.
const REPLACEMENTS: &[&str] = &[
    "1e308",
    "-1e308",
    "-0",
    "0",
    "99999999999",
    "18446744073709551615",
    "-1",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e-320",
    "5e-324",
    "1e6",
    "1000001",
    "3",
    "6",
    "2",
    "0.5",
    "33.333",
    "1e-9",
    "",
    "{",
    "}",
    "{ }",
    "ROOT",
    "JOINT",
    "JOINT x",
    "End",
    "Site",
    "End Site",
    "OFFSET",
    "CHANNELS",
    "Xrotation",
    "xposition",
    "MOTION",
    "HIERARCHY",
    "Frames:",
    "Frame",
    "Time:",
    ":",
    "\u{feff}",
    "x",
];

/// Text a mutation inserts: a byte-order mark, line breaks, bytes that are not UTF-8, blocks.
const INSERTIONS: &[&[u8]] = &[
    b"\xEF\xBB\xBF",
    b"\r",
    b"\n",
    b"\r\n",
    b"\t",
    b"\0",
    b"\xFF",
    b"\xC3",
    b"{",
    b"}",
    b"\n}\n",
    b"\nEnd Site\n{\nOFFSET 0 0 0\n}\n",
    b"\nJOINT extra\n{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n}\n",
    b"\n0 0 0 0 0 0 0 0 0\n",
    b"\nkeys 1 2\n",
];

static BVH: Vocabulary = Vocabulary { words: REPLACEMENTS, insertions: INSERTIONS, header_end: Some(b"Frame Time") };

/// A mocap file cut to its first `frames` frame lines, with `Frames:` to match.
fn cut_to_frames(text: &str, frames: usize) -> Option<String> {
    let mut out = String::new();
    let mut lines = text.lines();
    for line in lines.by_ref() {
        if line.trim_start().starts_with("Frames:") {
            out.push_str(&format!("Frames: {frames}\n"));
        } else {
            out.push_str(line);
            out.push('\n');
        }
        if line.trim_start().starts_with("Frame Time:") {
            break;
        }
    }
    let rows: Vec<&str> = lines.filter(|l| !l.trim().is_empty()).take(frames).collect();
    (rows.len() == frames).then(|| out + &rows.join("\n") + "\n")
}

/// The fixtures, then the smallest file of each of up to four mocap folders cut to [`SEED_FRAMES`].
fn seeds() -> Vec<(String, Vec<u8>)> {
    let mut seeds = vec![("SMALL".to_string(), SMALL.as_bytes().to_vec()), ("ODD".to_string(), ODD.as_bytes().to_vec())];
    let Some(dir) = mocap_dir() else {
        return seeds;
    };
    let mut folders: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    folders.sort();
    for folder in folders {
        let mut files = Vec::new();
        let mut stack = vec![folder];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")) {
                    files.push((std::fs::metadata(&p).unwrap().len(), p));
                }
            }
        }
        files.sort();
        let Some((_, smallest)) = files.first() else { continue };
        if let Some(cut) = cut_to_frames(&std::fs::read_to_string(smallest).unwrap(), SEED_FRAMES) {
            seeds.push((smallest.strip_prefix(&dir).unwrap().display().to_string(), cut.into_bytes()));
        }
        if seeds.len() == 6 {
            break;
        }
    }
    seeds
}

/// Inputs the reader accepted, for the summary line (a fuzzer that only sees refusals tests little).
static ACCEPTED: AtomicUsize = AtomicUsize::new(0);

/// What must hold of any input (the runner catches panics): an error names the file; an accepted file is sound and
/// its text reads back to itself.
fn check(bytes: &[u8]) -> Result<(), String> {
    let (bvh, warnings) = match Bvh::parse_with_warnings(bytes, Path::new(ORIGIN)) {
        Err(e) => {
            let message = e.to_string();
            return if message.starts_with(&format!("{ORIGIN}:")) {
                Ok(())
            } else {
                Err(format!("error without the file name: {message}"))
            };
        }
        Ok(ok) => ok,
    };
    ACCEPTED.fetch_add(1, Ordering::Relaxed);
    if let Some(w) = warnings.iter().find(|w| !w.starts_with("line ")) {
        return Err(format!("warning without a line: {w}"));
    }
    sound(&bvh)?;
    if Bvh::parse(bytes, Path::new(ORIGIN)).ok().as_ref() != Some(&bvh) {
        return Err("parse and parse_with_warnings disagree".into());
    }
    let text = bvh.to_text();
    let back =
        Bvh::parse(text.as_bytes(), Path::new("written.bvh")).map_err(|e| format!("the written text does not parse: {e}\n{text}"))?;
    // Equal but for motion rounded to 6 decimals.
    let rounded = back.motion.iter().zip(&bvh.motion).all(|(b, a)| (b - a).abs() <= 5e-7 + 1e-15 * a.abs());
    if back.joints != bvh.joints
        || back.frame_time != bvh.frame_time
        || back.num_channels != bvh.num_channels
        || back.motion.len() != bvh.motion.len()
        || !rounded
        || back.position_reading != bvh.position_reading
    {
        return Err(format!("the written text reads back differently:\n{text}"));
    }
    // Once rounded, writing is a fixed point.
    if Bvh::parse(back.to_text().as_bytes(), Path::new("rewritten.bvh")).ok().as_ref() != Some(&back) {
        return Err("writing the read-back text changes it".into());
    }
    Ok(())
}

/// Finite values, channel bookkeeping consistent with the joints, a tree in file order.
fn sound(bvh: &Bvh) -> Result<(), String> {
    let mut first = 0;
    for (i, j) in bvh.joints.iter().enumerate() {
        if j.name.is_empty() || j.name != j.name.trim() {
            return Err(format!("joint {i} name {:?}", j.name));
        }
        if bvh.joints[..i].iter().any(|o| o.name == j.name) {
            return Err(format!("duplicate name {:?}", j.name));
        }
        if j.parent.is_some_and(|p| p >= i) || (i > 0) != j.parent.is_some() {
            return Err(format!("joint {i} parent {:?}", j.parent));
        }
        if !j.offset.iter().chain(j.end_site.iter().flatten()).all(|v| v.is_finite()) {
            return Err(format!("joint {i} offset {:?} end site {:?}", j.offset, j.end_site));
        }
        if j.first_channel != first {
            return Err(format!("joint {i} first channel {} not {first}", j.first_channel));
        }
        let rotations = j.channels.iter().filter(|c| c.is_rotation()).count();
        if rotations != 0 && j.rotation_order().is_none() {
            return Err(format!("joint {i} has {rotations} rotations and no order"));
        }
        first += j.channels.len();
    }
    if bvh.num_channels != first || bvh.num_channels == 0 {
        return Err(format!("num_channels {} but the joints have {first}", bvh.num_channels));
    }
    if !bvh.motion.len().is_multiple_of(bvh.num_channels) || bvh.num_frames() == 0 {
        return Err(format!("{} values for {} channels", bvh.motion.len(), bvh.num_channels));
    }
    if !bvh.motion.iter().all(|v| v.is_finite()) {
        return Err("non-finite motion".into());
    }
    if !(bvh.frame_time > 0.0 && bvh.frame_time <= 1.0 && bvh.fps().is_finite()) {
        return Err(format!("frame time {}", bvh.frame_time));
    }
    Ok(())
}

#[test]
fn the_seeds_parse() {
    for (name, text) in seeds() {
        check(&text).unwrap_or_else(|e| panic!("seed {name}: {e}"));
        Bvh::parse(&text, Path::new(&name)).unwrap_or_else(|e| panic!("seed {name}: {e}"));
    }
}

#[test]
fn mutated_bvh_never_panics_and_what_parses_is_sound() {
    let seeds = seeds();
    let started = Instant::now();
    let cases = fuzz::run("UNBLOCK_FUZZ_CASES", 10_000, &seeds, &BVH, |_, bytes| check(bytes));
    let accepted = ACCEPTED.load(Ordering::Relaxed);
    eprintln!("{cases} fuzz cases on {} seeds in {:.1} s, {accepted} accepted", seeds.len(), started.elapsed().as_secs_f64());
}
