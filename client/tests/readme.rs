//! The README's commands are a contract: every `motionctl`, `motiond` and
//! `motion-robot` command line in its code blocks must still parse with
//! the binaries of this tree (verbs, flags and the form of their values).
//!
//! Each command runs with `--help` appended: clap parses the arguments in
//! order and fails on an unknown verb or flag, or on a value it cannot
//! parse, before it reaches `--help`; then it prints the help and exits 0
//! without connecting anywhere. What this does not check is what the
//! commands do: the quickstart's behaviour is covered by the CLI and
//! daemon tests.

#[allow(unused_imports)]
mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use support::motiond;

/// The repository root (the README's `$REPO`).
fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// One command of the README: the program and its arguments.
#[derive(Debug)]
struct Invocation {
    line: usize,
    program: String,
    args: Vec<String>,
}

/// The commands of our binaries in the README's fenced code blocks. A
/// line is cut at `#` (a comment), then split into commands at `&&`,
/// `|`, `;` and `&`, and a command ends at a redirection; `cargo run ... --bin NAME -- ARGS` counts
/// as NAME ARGS; `$(...)` and `$VAR` stand for one word.
fn readme_commands(readme: &str) -> Vec<Invocation> {
    let mut out = Vec::new();
    let mut in_block = false;
    for (i, raw) in readme.lines().enumerate() {
        if raw.trim_start().starts_with("```") {
            in_block = !in_block;
            continue;
        }
        if !in_block {
            continue;
        }
        let code = match raw.find(" #") {
            Some(at) => &raw[..at],
            None if raw.trim_start().starts_with('#') => "",
            None => raw,
        };
        let parts = code
            .split("&&")
            .flat_map(|p| p.split(['|', ';']))
            .flat_map(|p| p.split(" & "));
        for part in parts {
            let words = words_of(part);
            let Some((program, args)) = program_of(&words) else {
                continue;
            };
            out.push(Invocation {
                line: i + 1,
                program,
                args,
            });
        }
    }
    out
}

/// The words of one command: `$REPO` is the repository, `$(...)` (a
/// command substitution, possibly of several words) and other `$VAR`s
/// are the one word `x`; a lone `&` is dropped.
fn words_of(part: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut substitution = false;
    for w in part.split_whitespace() {
        if substitution {
            substitution = !w.contains(')');
            continue;
        }
        if w == "&" {
            continue;
        }
        if w.starts_with(['>', '<']) || w.starts_with("2>") {
            break;
        }
        if let Some(at) = w.find("$(") {
            // `$(...)`, also inside a word (`fleet-$(date +%F).db`).
            substitution = !w[at..].contains(')');
            words.push("x".to_owned());
        } else if w.starts_with("$REPO") {
            words.push(w.replace("$REPO", &repo().display().to_string()));
        } else if w.starts_with('$') {
            words.push("x".to_owned());
        } else {
            words.push(w.to_owned());
        }
    }
    words
}

/// `motionctl ARGS`, `motiond ARGS`, `motion-robot ARGS`, or a `cargo run`
/// of one of them.
fn program_of(words: &[String]) -> Option<(String, Vec<String>)> {
    let first = words.first()?;
    let ours = ["motionctl", "motiond", "motion-robot"];
    if ours.contains(&first.as_str()) {
        return Some((first.clone(), words[1..].to_vec()));
    }
    if first == "cargo" && words.get(1).is_some_and(|w| w == "run") {
        let bin = words
            .windows(2)
            .find(|w| w[0] == "--bin")
            .map(|w| w[1].clone())?;
        let args = match words.iter().position(|w| w == "--") {
            Some(at) => words[at + 1..].to_vec(),
            None => Vec::new(),
        };
        return ours.contains(&bin.as_str()).then_some((bin, args));
    }
    None
}

fn binary(program: &str) -> PathBuf {
    match program {
        "motionctl" => PathBuf::from(env!("CARGO_BIN_EXE_motionctl")),
        "motion-robot" => PathBuf::from(env!("CARGO_BIN_EXE_motion-robot")),
        "motiond" => motiond().to_path_buf(),
        other => panic!("not one of ours: {other}"),
    }
}

#[test]
fn every_command_in_the_readme_parses() {
    let readme = std::fs::read_to_string(repo().join("README.md")).expect("README.md");
    let commands = readme_commands(&readme);
    // The quickstart alone has a few dozen; finding few means the
    // extraction broke, not that the README is fine.
    assert!(
        commands.len() > 40,
        "found only {} commands",
        commands.len()
    );
    for p in ["motionctl", "motiond", "motion-robot"] {
        assert!(
            commands.iter().any(|c| c.program == p),
            "no `{p}` command found in the README"
        );
    }
    let mut failures = Vec::new();
    for c in &commands {
        let out = Command::new(binary(&c.program))
            .args(&c.args)
            .arg("--help")
            .env_remove("MOTION_SERVER")
            .env_remove("MOTION_TOKEN")
            .output()
            .expect("runs");
        if !out.status.success() {
            failures.push(format!(
                "README.md:{}: {} {}\n{}",
                c.line,
                c.program,
                c.args.join(" "),
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn the_extraction_finds_commands_and_a_broken_one_fails() {
    let text = "intro\n```sh\nmotionctl demo list   # a comment\nmotionctl fleet --token $(cat a.token) --json\nmotionctl admin backup fleet-$(date +%F).db\nmotiond token create --role admin | tail -1 > a.token\ncargo run -q --release -p motion-cli --bin motion-robot -- --robot arm & ROBOT=$!\nmotiond --listen 127.0.0.1:1 > d.log\necho motionctl not this\n```\nmotionctl outside a block\n";
    let found = readme_commands(text);
    let got: Vec<(String, Vec<String>)> = found
        .iter()
        .map(|c| (c.program.clone(), c.args.clone()))
        .collect();
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    assert_eq!(
        got,
        vec![
            ("motionctl".to_owned(), s(&["demo", "list"])),
            (
                "motionctl".to_owned(),
                s(&["fleet", "--token", "x", "--json"])
            ),
            ("motionctl".to_owned(), s(&["admin", "backup", "x"])),
            (
                "motiond".to_owned(),
                s(&["token", "create", "--role", "admin"])
            ),
            ("motion-robot".to_owned(), s(&["--robot", "arm"])),
            ("motiond".to_owned(), s(&["--listen", "127.0.0.1:1"])),
        ]
    );
    // The positive control of the check itself: a flag that does not
    // exist fails even with `--help` after it.
    let out = Command::new(binary("motionctl"))
        .args(["session", "start", "knees", "--no-such-flag", "--help"])
        .output()
        .expect("runs");
    assert!(!out.status.success());
}
