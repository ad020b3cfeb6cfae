//! Fuzzing `detail` and the sidecar: mutated blocking files and sidecars (seeded from the
//! shipped samples) either detail into finite motion or are refused with an error naming the
//! file; the inputs are never changed and nothing but the outputs is left behind.
//!
//! Deterministic (a fixed proptest seed; `UNBLOCK_FUZZ_SEED=N` picks another). A normal run is
//! 3 000 `detail` cases (over 400 of them detail; the rest are refused) and 50 000 sidecar
//! cases; a long run:
//!
//!     UNBLOCK_DETAIL_FUZZ_CASES=20000 UNBLOCK_SIDECAR_FUZZ_CASES=200000 \
//!         cargo test --release --test detail_fuzz -- --nocapture

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use unblock::detail::sidecar::Sidecar;
use unblock::detail::{self, DetailOptions, DetailRequest, Shot};
use unblock::model::progress::Silent;
use unblock::model::Prior;
use unblock::motion::bvh::Bvh;

use common::fuzz::{self, Vocabulary};
use common::tiny_model;
mod common;

/// Edge values for BVH and TOML alike: numbers, keywords of both, quotes and brackets.
const WORDS: &[&str] = &[
    "1e308",
    "-1e308",
    "-0",
    "0",
    "99999999999",
    "-1",
    "nan",
    "inf",
    "-inf",
    "1e-320",
    "0.5",
    "33.333",
    "1e6",
    "",
    "{",
    "}",
    "[",
    "]",
    "[[",
    "]]",
    "=",
    "\"",
    "'",
    "\"\"\"",
    "#",
    ",",
    "ROOT",
    "JOINT",
    "End Site",
    "OFFSET",
    "CHANNELS",
    "MOTION",
    "Frames:",
    "Frame Time:",
    "[[key]]",
    "[key]",
    "[rig]",
    "[defaults]",
    "frame",
    "keys",
    "tolerance",
    "method",
    "steps",
    "seed",
    "bind_frame",
    "joints",
    "map",
    "position",
    "true",
    "1979-05-27",
    "\u{feff}",
    "x",
];

const INSERTIONS: &[&[u8]] = &[
    b"\xEF\xBB\xBF",
    b"\xFF\xFE",
    b"\r",
    b"\n",
    b"\0",
    b"\xC3",
    b"\n[[key]]\nframe = 3\n",
    b"\n[[key]]\nframe = 99999\n",
    b"\ntolerance = 2\n",
    b"\nsteps = 0\n",
    b"\n[rig]\nposition = \"sideways\"\n",
    b"\n}\n",
    b"\n0 0 0 0 0 0 0 0 0\n",
];

static VOCABULARY: Vocabulary = Vocabulary { words: WORDS, insertions: INSERTIONS, header_end: Some(b"Frame Time") };

fn samples_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples")
}

/// Each sample as (bvh, sidecar) bytes, the BVH cut to its first `frames` frame lines.
fn sample_pairs(frames: usize) -> Vec<(String, Vec<u8>, Vec<u8>)> {
    let mut names: Vec<String> = std::fs::read_dir(samples_dir())
        .unwrap()
        .filter_map(|e| e.unwrap().file_name().into_string().ok())
        .filter_map(|n| n.strip_suffix(".bvh").map(str::to_string))
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|name| {
            let bvh = std::fs::read_to_string(samples_dir().join(format!("{name}.bvh"))).unwrap();
            let sidecar = std::fs::read(samples_dir().join(format!("{name}.toml"))).unwrap_or_default();
            (name, cut(&bvh, frames).into_bytes(), sidecar)
        })
        .collect()
}

/// `text` with at most `frames` frame lines and `Frames:` to match.
fn cut(text: &str, frames: usize) -> String {
    let (header, motion) = text.split_at(text.find("Frame Time").unwrap());
    let mut lines = motion.lines();
    let time = lines.next().unwrap();
    let rows: Vec<&str> = lines.filter(|l| !l.trim().is_empty()).take(frames).collect();
    let header = header.replace(header.lines().find(|l| l.starts_with("Frames:")).unwrap(), &format!("Frames: {}", rows.len()));
    format!("{header}{time}\n{}\n", rows.join("\n"))
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap_or_default())
        })
        .collect();
    files.sort();
    files
}

static DETAILED: AtomicUsize = AtomicUsize::new(0);

/// Details `bvh` (with `sidecar` beside it) in a fresh folder the way `unblock detail` does.
/// Holds: an error names the input or its sidecar; an output is finite BVH on the input's
/// skeleton with a report; the inputs are byte for byte as they were; no other file is left.
fn detail_case(prior: &Prior, bvh: &[u8], sidecar: &[u8]) -> Result<(), String> {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("shot.bvh");
    std::fs::write(&input, bvh).unwrap();
    if !sidecar.is_empty() {
        std::fs::write(dir.path().join("shot.toml"), sidecar).unwrap();
    }
    let before = snapshot(dir.path());
    let out = detail::output_paths(&input, None, 1).map_err(|e| e.to_string())?.remove(0);
    // Few steps keep 3 000 cases quick; the sidecar's own step count is fuzzed by parsing it.
    let request = DetailRequest { steps: Some(4), ..DetailRequest::default() };
    let outcome = Shot::open(&input)
        .and_then(|shot| {
            let opts = DetailOptions::resolve(&shot, &request)?;
            let mut done = detail::detail(prior, &shot, &opts, &mut Silent)?;
            done.write(&out)?;
            Ok(shot)
        })
        .map_err(|e| e.to_string());
    let after = snapshot(dir.path());
    let outputs = ["shot.detailed.bvh", "shot.detailed.report.json"];
    let left: Vec<&(String, Vec<u8>)> = after.iter().filter(|(n, _)| !outputs.contains(&n.as_str())).collect();
    if left.len() != before.len() || left.iter().zip(&before).any(|(a, b)| *a != b) {
        return Err(format!("the folder changed beyond the outputs: {:?}", after.iter().map(|(n, _)| n).collect::<Vec<_>>()));
    }
    match outcome {
        Err(message) => {
            let dir_text = dir.path().display().to_string();
            if !message.contains(&format!("{dir_text}/shot.bvh")) && !message.contains(&format!("{dir_text}/shot.toml")) {
                return Err(format!("error names neither input: {message}"));
            }
            if after.len() != before.len() {
                return Err(format!("refused ({message}) but wrote {:?}", after.iter().map(|(n, _)| n).collect::<Vec<_>>()));
            }
        }
        Ok(shot) => {
            DETAILED.fetch_add(1, Ordering::Relaxed);
            let written = Bvh::load(&out).map_err(|e| format!("the output does not read back: {e}"))?;
            if !written.motion.iter().all(|v| v.is_finite()) {
                return Err("non-finite output".into());
            }
            if written.joints.len() != shot.bvh.joints.len() || written.num_frames() != shot.bvh.num_frames() {
                return Err(format!(
                    "output has {} joints, {} frames; input {} joints, {} frames",
                    written.joints.len(),
                    written.num_frames(),
                    shot.bvh.joints.len(),
                    shot.bvh.num_frames()
                ));
            }
            let report = std::fs::read_to_string(detail::report_path(&out)).map_err(|e| format!("no report: {e}"))?;
            // serde_json writes a non-finite number as null; the one optional number is the seam ratio.
            let nulls =
                report.lines().filter(|l| l.trim_end().trim_end_matches(',').ends_with("null") && !l.contains("seam_jitter_ratio")).count();
            if nulls > 0 {
                return Err(format!("non-finite values in the report: {report}"));
            }
        }
    }
    Ok(())
}

#[test]
fn mutated_blocking_and_sidecars_detail_finite_or_are_refused_by_name() {
    let model = tiny_model();
    let prior = Prior::load(model.path()).unwrap();
    let pairs = sample_pairs(usize::MAX);
    // Seeds 0..n mutate a BVH (its sidecar as shipped), n..2n mutate a sidecar.
    let n = pairs.len();
    let mut seeds: Vec<(String, Vec<u8>)> = pairs.iter().map(|(name, bvh, _)| (format!("{name}.bvh"), bvh.clone())).collect();
    seeds.extend(pairs.iter().map(|(name, _, toml)| (format!("{name}.toml"), toml.clone())));
    let started = Instant::now();
    let cases = fuzz::run("UNBLOCK_DETAIL_FUZZ_CASES", 3_000, &seeds, &VOCABULARY, |seed, bytes| {
        let (_, bvh, toml) = &pairs[seed % n];
        if seed < n {
            detail_case(&prior, bytes, toml)
        } else {
            detail_case(&prior, bvh, bytes)
        }
    });
    let detailed = DETAILED.load(Ordering::Relaxed);
    eprintln!("{cases} detail fuzz cases in {:.1} s, {detailed} detailed", started.elapsed().as_secs_f64());
    // A fuzzer that only sees refusals tests half the path.
    assert!(detailed * 10 >= cases as usize, "only {detailed} of {cases} cases detailed");
}

#[test]
fn mutated_sidecars_never_panic_and_errors_name_the_file() {
    let pairs = sample_pairs(1_000);
    let shots: Vec<Bvh> = pairs.iter().map(|(name, bvh, _)| Bvh::parse(bvh, Path::new(name)).unwrap()).collect();
    let seeds: Vec<(String, Vec<u8>)> = pairs.iter().map(|(name, _, toml)| (format!("{name}.toml"), toml.clone())).collect();
    let origin = Path::new("fuzz/shot.toml");
    let accepted = AtomicUsize::new(0);
    let started = Instant::now();
    let cases = fuzz::run("UNBLOCK_SIDECAR_FUZZ_CASES", 50_000, &seeds, &VOCABULARY, |seed, bytes| {
        let shot = &shots[seed];
        let names: Vec<String> = shot.joints.iter().map(|j| j.name.clone()).collect();
        match Sidecar::parse_bytes(bytes, origin, &names, shot.num_frames()) {
            Ok(_) => {
                accepted.fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
            Err(e) => {
                let message = e.to_string();
                // "file: message" or "file:line:column: message", never an empty cause.
                let cause = message.strip_prefix("fuzz/shot.toml").and_then(|rest| rest.rsplit_once(": ")).map(|(_, c)| c.trim());
                match cause {
                    Some(c) if !c.is_empty() => Ok(()),
                    _ => Err(format!("error without the file or a cause: {message:?}")),
                }
            }
        }
    });
    let accepted = accepted.load(Ordering::Relaxed);
    eprintln!("{cases} sidecar fuzz cases in {:.1} s, {accepted} accepted", started.elapsed().as_secs_f64());
    assert!(accepted * 10 >= cases as usize, "only {accepted} of {cases} sidecars accepted");
}
