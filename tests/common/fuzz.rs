//! Mutation fuzzing shared by the fuzz suites: byte flips, lines deleted, duplicated or moved,
//! words replaced by a suite's edge values, truncation, insertions, line endings; and a runner
//! with a fixed seed that keeps caught panics quiet while proptest shrinks.
#![allow(dead_code)]

use std::panic::{catch_unwind, AssertUnwindSafe};

use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, RngSeed, TestCaseError, TestRunner};

/// What a suite's mutations draw from.
pub struct Vocabulary {
    /// Words put in place of another: edge numbers, keywords, braces.
    pub words: &'static [&'static str],
    /// Text inserted anywhere (half the time at the very start, where a byte-order mark goes).
    pub insertions: &'static [&'static [u8]],
    /// Where the structure ends (BVH: after "Frame Time"); half the word replacements fall before it.
    pub header_end: Option<&'static [u8]>,
}

#[derive(Clone, Debug)]
pub enum Mutation {
    FlipByte {
        at: usize,
        bits: u8,
    },
    DeleteLine {
        line: usize,
    },
    DuplicateLine {
        line: usize,
    },
    /// Moves a line elsewhere: CHANNELS before OFFSET, an End Site after the children, a frame line in the header.
    MoveLine {
        line: usize,
        to: usize,
    },
    /// Replaces the `word`-th word (of the header only, where the structure is, when `in_header`).
    ReplaceWord {
        word: usize,
        in_header: bool,
        with: &'static str,
    },
    Truncate {
        at: usize,
    },
    Insert {
        at: usize,
        what: &'static [u8],
    },
    LineEndings {
        crlf: bool,
    },
}

pub fn mutation(vocabulary: &'static Vocabulary) -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => (any::<usize>(), 1u8..=255).prop_map(|(at, bits)| Mutation::FlipByte { at, bits }),
        1 => any::<usize>().prop_map(|line| Mutation::DeleteLine { line }),
        1 => any::<usize>().prop_map(|line| Mutation::DuplicateLine { line }),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(line, to)| Mutation::MoveLine { line, to }),
        3 => (any::<usize>(), any::<bool>(), prop::sample::select(vocabulary.words)).prop_map(|(word, in_header, with)| Mutation::ReplaceWord { word, in_header, with }),
        1 => any::<usize>().prop_map(|at| Mutation::Truncate { at }),
        2 => (prop_oneof![Just(0usize), any::<usize>()], prop::sample::select(vocabulary.insertions)).prop_map(|(at, what)| Mutation::Insert { at, what }),
        1 => any::<bool>().prop_map(|crlf| Mutation::LineEndings { crlf }),
    ]
}

/// Mostly one or two mutations: more of the mutated files still parse, and the checks on what
/// parses only see those.
pub fn mutations(vocabulary: &'static Vocabulary) -> impl Strategy<Value = Vec<Mutation>> {
    prop_oneof![
        3 => prop::collection::vec(mutation(vocabulary), 1),
        2 => prop::collection::vec(mutation(vocabulary), 2),
        1 => prop::collection::vec(mutation(vocabulary), 3..=4)
    ]
}

/// Byte ranges of the lines of `text`, line break included.
pub fn line_ranges(text: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in text.iter().enumerate() {
        if b == b'\n' {
            out.push(start..i + 1);
            start = i + 1;
        }
    }
    if start < text.len() {
        out.push(start..text.len());
    }
    out
}

/// Byte ranges of the whitespace-separated words of `text`.
pub fn word_ranges(text: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &b) in text.iter().enumerate() {
        match (b.is_ascii_whitespace(), start) {
            (false, None) => start = Some(i),
            (true, Some(s)) => {
                out.push(s..i);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push(s..text.len());
    }
    out
}

pub fn apply(text: &mut Vec<u8>, m: &Mutation, vocabulary: &Vocabulary) {
    match *m {
        Mutation::FlipByte { at, bits } if !text.is_empty() => {
            let i = at % text.len();
            text[i] ^= bits;
        }
        Mutation::DeleteLine { line } | Mutation::DuplicateLine { line } => {
            let lines = line_ranges(text);
            if lines.is_empty() {
                return;
            }
            let r = lines[line % lines.len()].clone();
            if matches!(m, Mutation::DeleteLine { .. }) {
                text.drain(r);
            } else {
                let copy = text[r.clone()].to_vec();
                text.splice(r.start..r.start, copy);
            }
        }
        Mutation::MoveLine { line, to } => {
            let lines = line_ranges(text);
            if lines.is_empty() {
                return;
            }
            let moved: Vec<u8> = text.drain(lines[line % lines.len()].clone()).collect();
            let rest = line_ranges(text);
            let at = rest.get(to % (rest.len() + 1)).map_or(text.len(), |r| r.start);
            text.splice(at..at, moved);
        }
        Mutation::ReplaceWord { word, in_header, with } => {
            let header_end = match (in_header, vocabulary.header_end) {
                (true, Some(marker)) => find(text, marker).map_or(text.len(), |i| i + marker.len()),
                _ => text.len(),
            };
            let words: Vec<_> = word_ranges(text).into_iter().filter(|w| w.end <= header_end).collect();
            if !words.is_empty() {
                text.splice(words[word % words.len()].clone(), with.bytes());
            }
        }
        Mutation::Truncate { at } => text.truncate(at % (text.len() + 1)),
        Mutation::Insert { at, what } => {
            let i = at % (text.len() + 1);
            text.splice(i..i, what.iter().copied());
        }
        Mutation::LineEndings { crlf } => {
            let ending: &[u8] = if crlf { b"\r\n" } else { b"\r" };
            let mut out = Vec::with_capacity(text.len() + text.len() / 8);
            for &b in text.iter() {
                match b {
                    b'\n' => out.extend_from_slice(ending),
                    b'\r' => {}
                    _ => out.push(b),
                }
            }
            *text = out;
        }
        _ => {}
    }
}

pub fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// Runs `cases` cases (`cases_env` overrides) of 1-4 mutations of a seed, from a fixed rng seed
/// (`UNBLOCK_FUZZ_SEED` picks another); `check` says what must hold of each mutated input.
/// Panics with the shrunk failing case.
pub fn run(
    cases_env: &str,
    default_cases: u64,
    seeds: &[(String, Vec<u8>)],
    vocabulary: &'static Vocabulary,
    check: impl Fn(usize, &[u8]) -> Result<(), String>,
) -> u32 {
    let cases = env_number(cases_env, default_cases) as u32;
    let config = ProptestConfig {
        cases,
        rng_seed: RngSeed::Fixed(env_number("UNBLOCK_FUZZ_SEED", 20250)),
        failure_persistence: None,
        ..ProptestConfig::default()
    };
    let mut runner = TestRunner::new(config);
    // The panic hook would print every panic caught here while shrinking (the failure message
    // says it once); other threads' panics still print.
    let fuzz_thread = std::thread::current().id();
    let default_hook = std::sync::Arc::new(std::panic::take_hook());
    let other_threads = default_hook.clone();
    std::panic::set_hook(Box::new(move |info| {
        if std::thread::current().id() != fuzz_thread {
            other_threads(info)
        }
    }));
    let result = runner.run(&(0..seeds.len(), mutations(vocabulary)), |(seed, mutations)| {
        let mut bytes = seeds[seed].1.clone();
        for m in &mutations {
            apply(&mut bytes, m, vocabulary);
        }
        let outcome =
            catch_unwind(AssertUnwindSafe(|| check(seed, &bytes))).unwrap_or_else(|p| Err(format!("panicked: {}", panic_message(&p))));
        outcome.map_err(|e| TestCaseError::fail(format!("seed {}: {e}\ninput: {:?}", seeds[seed].0, String::from_utf8_lossy(&bytes))))
    });
    let _ = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| default_hook(info)));
    if let Err(e) = result {
        panic!("{e}");
    }
    cases
}

pub fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned()).unwrap_or_default()
}

pub fn env_number(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().map(|v| v.parse().unwrap_or_else(|_| panic!("{name}={v}: not a whole number"))).unwrap_or(default)
}
