//! Every `unblock ...` command shown in a code block of README.md (and of docs/SIDECAR.md, which
//! lists the `detail` flags) is run against the built binary with `--help` appended: clap checks
//! each subcommand, flag and value before it reaches `--help`, so a renamed flag or subcommand in
//! the code, or a typo in the docs, fails here. `cargo run --release -- ARGS` counts as
//! `unblock ARGS`; other lines (`cargo test`, comments) are skipped, and so are blocks marked
//! as another language (```toml, ```json, ```text: the dashboard capture, the event lines).

use std::path::Path;
use std::process::Command;

/// The documents whose code blocks are checked, relative to the crate root.
const DOCS: &[&str] = &["README.md", "docs/SIDECAR.md"];

/// One command found in a document: where, as written, and the arguments after `unblock`.
#[derive(Debug, PartialEq)]
struct Shown {
    line: usize,
    text: String,
    args: Vec<String>,
}

/// Info strings of the fenced blocks that hold shell commands (none: an unmarked block).
const SHELL_BLOCKS: &[&str] = &["", "sh", "bash", "shell", "console", "zsh"];

/// The lines inside fenced shell code blocks, with their 1-based line numbers; a line ending in
/// a backslash is joined with the next, and the pair keeps the first line's number.
fn code_lines(markdown: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    // None outside a block, else whether the block holds shell commands.
    let mut block: Option<bool> = None;
    let mut pending: Option<(usize, String)> = None;
    for (i, line) in markdown.lines().enumerate() {
        if let Some(info) = line.trim_start().strip_prefix("```") {
            block = match block {
                None => Some(SHELL_BLOCKS.contains(&info.trim())),
                Some(_) => None,
            };
            if let Some(p) = pending.take() {
                out.push(p);
            }
            continue;
        }
        if block != Some(true) {
            continue;
        }
        let (n, mut text) = pending.take().unwrap_or((i + 1, String::new()));
        let body = line.trim_end();
        match body.strip_suffix('\\') {
            Some(head) => {
                text.push_str(head);
                text.push(' ');
                pending = Some((n, text));
            }
            None => {
                text.push_str(body);
                out.push((n, text));
            }
        }
    }
    out.extend(pending);
    out
}

/// Splits a shell line into words: single and double quotes group, a backslash escapes the next
/// character, and the words end at an unquoted comment (`#` starting a word) or at the first
/// operator (`|`, `&`, `;`, `<`, `>`, also as in `2>`), after which the line is not unblock's.
fn shell_words(line: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut word = String::new();
    let mut in_word = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\'' | '"' => {
                in_word = true;
                for q in chars.by_ref() {
                    if q == c {
                        break;
                    }
                    word.push(q);
                }
            }
            '\\' => {
                in_word = true;
                if let Some(n) = chars.next() {
                    word.push(n);
                }
            }
            '#' if !in_word => break,
            '|' | '&' | ';' | '<' | '>' => {
                // `2>` is a redirection, not an argument "2".
                if in_word && word.chars().all(|d| d.is_ascii_digit()) {
                    in_word = false;
                    word.clear();
                }
                break;
            }
            c if c.is_whitespace() => {
                if in_word {
                    words.push(std::mem::take(&mut word));
                    in_word = false;
                }
            }
            c => {
                in_word = true;
                word.push(c);
            }
        }
    }
    if in_word {
        words.push(word);
    }
    words
}

/// The arguments after `unblock` (or after `cargo run ... --`) of a shell line; None for any
/// other command.
fn unblock_args(line: &str) -> Option<Vec<String>> {
    let line = line.trim_start();
    let line = line.strip_prefix("$ ").unwrap_or(line);
    let words = shell_words(line);
    match words.first().map(String::as_str) {
        Some("unblock") => Some(words[1..].to_vec()),
        Some("cargo") if words.get(1).map(String::as_str) == Some("run") => {
            let sep = words.iter().position(|w| w == "--")?;
            Some(words[sep + 1..].to_vec())
        }
        _ => None,
    }
}

/// Every unblock command in the code blocks of one markdown text.
fn shown_commands(markdown: &str) -> Vec<Shown> {
    code_lines(markdown)
        .into_iter()
        .filter_map(|(line, text)| unblock_args(&text).map(|args| Shown { line, text: text.trim().to_string(), args }))
        .collect()
}

#[test]
fn every_command_the_docs_show_parses() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut checked = 0;
    let mut failures = Vec::new();
    for doc in DOCS {
        let text = std::fs::read_to_string(root.join(doc)).unwrap_or_else(|e| panic!("reading {doc}: {e}"));
        let shown = shown_commands(&text);
        assert!(!shown.is_empty(), "{doc}: no unblock command found in its code blocks (is the extractor broken?)");
        for s in shown {
            let mut args = s.args.clone();
            if !args.iter().any(|a| a == "--help" || a == "-h") {
                args.push("--help".into());
            }
            let out = Command::new(env!("CARGO_BIN_EXE_unblock")).args(&args).output().expect("the unblock binary runs");
            let stdout = String::from_utf8_lossy(&out.stdout);
            if !out.status.success() || !stdout.contains("Usage: unblock") {
                failures.push(format!(
                    "{doc}:{}: `{}` was refused (exit {:?}):\n{}",
                    s.line,
                    s.text,
                    out.status.code(),
                    String::from_utf8_lossy(&out.stderr).trim()
                ));
            }
            checked += 1;
        }
    }
    assert!(failures.is_empty(), "{} of {checked} documented commands do not parse:\n\n{}", failures.len(), failures.join("\n\n"));
    // The README shows the two commands, install, the loop, farm use and one `detail`: at least 8.
    assert!(checked >= 8, "only {checked} unblock commands found in {DOCS:?}");
}

#[test]
fn the_extractor_reads_shell_lines_as_a_shell_would() {
    let md = "text `unblock not-in-a-block`\n\
              ```sh\n\
              # a comment line\n\
              unblock watch shots/ --once   # exits non-zero if any file failed\n\
              $ unblock detail 'my shot.bvh' --out a.bvh \\\n\
              \x20   --seed 3\n\
              cargo run --release -- watch samples --once\n\
              cargo test --release\n\
              unblock watch shots/ --headless > events.jsonl 2> log.txt\n\
              unblock bench --methods \"refine c=0.5\" | tee out.md\n\
              blender -b --python x.py -- target/release/unblock OUT\n\
              ```\n\
              ```toml\n\
              method = \"refine\"   # unblock is not here\n\
              ```\n\
              ```text\n\
              \x20unblock watch  /tmp/ub_shots -> /tmp/ub_shots/detailed   4 jobs\n\
              ```\n\
              ```\n\
              unblock inspect a.bvh\n\
              ```\n";
    let got: Vec<(usize, Vec<String>)> = shown_commands(md).into_iter().map(|s| (s.line, s.args)).collect();
    let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    assert_eq!(
        got,
        vec![
            (4, v(&["watch", "shots/", "--once"])),
            (5, v(&["detail", "my shot.bvh", "--out", "a.bvh", "--seed", "3"])),
            (7, v(&["watch", "samples", "--once"])),
            (9, v(&["watch", "shots/", "--headless"])),
            (10, v(&["bench", "--methods", "refine c=0.5"])),
            (20, v(&["inspect", "a.bvh"])),
        ]
    );
}
