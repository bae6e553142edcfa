//! README's shell blocks run as written. Every command of every ```sh block is read (a
//! trailing `\` joins lines, `#` starts a comment):
//! - every file it names exists in the repository, except the reader's own files (a name
//!   starting `my_` or `my-`), outputs (after `--out`, or under `target/` once a block's
//!   `cargo build` has made them) and `~` paths;
//! - a `cargo` command names packages, binaries, tests and features that exist;
//! - a `sotbt` command's options are options of its subcommand (from its own `--help`);
//! - the fast ones run, in a scratch folder that sees the repository's files, with the test's
//!   (debug) sotbt, and must exit 0: the slow ones (`experiment` over many trials, `bench`,
//!   runs that need a second process) are listed in `SLOW` with the reason.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .unwrap()
}

/// The commands of README's ```sh blocks, one string each, with the block's number.
fn commands(readme: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut block = None;
    let mut n = 0;
    let mut pending = String::new();
    for line in readme.lines() {
        let fence = line.trim_start();
        if fence.starts_with("```") {
            if block.is_some() {
                block = None;
            } else if matches!(fence.trim_start_matches('`'), "sh" | "bash" | "shell") {
                n += 1;
                block = Some(n);
            }
            continue;
        }
        let Some(b) = block else { continue };
        let code = match line.find(" #") {
            Some(i) => &line[..i],
            None if line.trim_start().starts_with('#') => "",
            None => line,
        };
        let code = code.trim();
        if let Some(head) = code.strip_suffix('\\') {
            pending.push_str(head.trim_end());
            pending.push(' ');
            continue;
        }
        pending.push_str(code);
        let cmd = std::mem::take(&mut pending).trim().to_owned();
        if !cmd.is_empty() {
            out.push((b, cmd));
        }
    }
    out
}

/// Commands too slow for a test, each with why; their files, packages and options are still
/// checked.
const SLOW: &[(&str, &str)] = &[
    ("cargo test --workspace", "the suite this test is part of"),
    ("experiment all", "100 physics trials"),
    (
        "experiment robustness --sweep",
        "a noise sweep of many trials",
    ),
    ("experiment scenes", "60 trials on six scenes"),
    (
        "experiment global --trial",
        "one traced physics trial: 30 s in a debug build",
    ),
    (
        "run examples/pick-place-push/tree.xml",
        "the paper's task on the physics world: 35 s in a debug build",
    ),
    ("bench", "a benchmark"),
    ("serve", "waits for a controller in another process"),
    ("--robot zenoh", "needs `sotbt serve` in another process"),
    (
        "cargo build",
        "builds a plugin in release (the plugin tests build them)",
    ),
    ("--plugin", "needs the plugin built in release"),
];

fn slow(cmd: &str) -> Option<&'static str> {
    SLOW.iter()
        .find(|(p, _)| cmd.contains(p))
        .map(|(_, why)| *why)
}

/// Whether `word` is a file name the command expects to find.
fn names_a_file(word: &str) -> bool {
    let exts = [
        ".xml", ".json", ".json5", ".dh", ".urdf", ".so", ".svg", ".csv", ".btlog",
    ];
    !word.starts_with('-')
        && !word.contains("://")
        && !word.contains(':')
        && (word.contains('/') || exts.iter().any(|e| word.ends_with(e)))
}

/// The reader's own files and the command's outputs.
fn not_ours(word: &str, after: Option<&str>) -> bool {
    let base = word.rsplit('/').next().unwrap_or(word);
    base.starts_with("my_")
        || base.starts_with("my-")
        || word.starts_with('~')
        || word.starts_with("target/")
        || matches!(after, Some("--out" | "--mcap" | "--html"))
}

/// The workspace's packages: name → (manifest text, its folder).
fn packages() -> Vec<(String, String, PathBuf)> {
    let root = root();
    let ws = std::fs::read_to_string(root.join("Cargo.toml")).unwrap();
    let members = ws
        .split("members = [")
        .nth(1)
        .unwrap()
        .split(']')
        .next()
        .unwrap();
    members
        .split(',')
        .map(|m| m.trim().trim_matches('"'))
        .filter(|m| !m.is_empty())
        .map(|m| {
            let dir = root.join(m);
            let text = std::fs::read_to_string(dir.join("Cargo.toml")).unwrap();
            let name = text
                .lines()
                .find_map(|l| l.strip_prefix("name = "))
                .unwrap()
                .trim_matches('"')
                .to_owned();
            (name, text, dir)
        })
        .collect()
}

/// The value after `flag` in `words`.
fn value<'a>(words: &[&'a str], flag: &str) -> Option<&'a str> {
    words
        .iter()
        .position(|w| *w == flag)
        .and_then(|i| words.get(i + 1).copied())
}

fn check_cargo(words: &[&str], pkgs: &[(String, String, PathBuf)]) -> Result<(), String> {
    let Some(p) = value(words, "-p") else {
        return Ok(());
    };
    let (_, manifest, dir) = pkgs
        .iter()
        .find(|(n, _, _)| n == p)
        .ok_or(format!("no package {p} in the workspace"))?;
    if let Some(bin) = value(words, "--bin") {
        let named = manifest.contains(&format!("name = \"{bin}\""));
        if !named && !dir.join(format!("src/bin/{bin}.rs")).exists() {
            return Err(format!("package {p} has no binary {bin}"));
        }
    }
    if let Some(test) = value(words, "--test")
        && !dir.join(format!("tests/{test}.rs")).exists()
    {
        return Err(format!("package {p} has no test {test}"));
    }
    if let Some(features) = value(words, "--features") {
        let table = manifest.split("[features]").nth(1).unwrap_or("");
        for f in features.split(',') {
            if !table.lines().any(|l| l.starts_with(&format!("{f} ="))) {
                return Err(format!("package {p} has no feature {f}"));
            }
        }
    }
    Ok(())
}

/// The long options a subcommand's `--help` lists.
fn options_of(sub: &str) -> Result<Vec<String>, String> {
    let out = Command::new(env!("CARGO_BIN_EXE_sotbt"))
        .args([sub, "--help"])
        .output()
        .unwrap();
    if !out.status.success() {
        return Err(format!(
            "`sotbt {sub} --help` failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .filter(|w| w.starts_with("--"))
        .map(|w| {
            w.trim_end_matches([',', '.', ')', ':'])
                .split(['=', '['])
                .next()
                .unwrap()
                .to_owned()
        })
        .collect())
}

/// A folder whose entries are links to the repository's, so that a command finds
/// `examples/…` and writes its outputs (`out/`, `scene.svg`) here, not in the checkout.
fn scratch() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sotbt-readme-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(root()).unwrap() {
        let e = e.unwrap();
        let name = e.file_name();
        if name == "target" || name == "out" || name.to_string_lossy().starts_with('.') {
            continue;
        }
        std::os::unix::fs::symlink(e.path(), dir.join(&name)).unwrap();
    }
    dir
}

#[test]
fn every_readme_command_names_what_exists_and_the_fast_ones_run() {
    let root = root();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let cmds = commands(&readme);
    assert!(cmds.len() >= 15, "{cmds:?}");
    let pkgs = packages();
    let dir = scratch();
    let mut problems = Vec::new();
    let mut ran = Vec::new();
    let mut skipped = Vec::new();
    // What earlier commands write (`--mcap FILE`): later ones may read it.
    let mut made: Vec<String> = Vec::new();
    for (block, cmd) in &cmds {
        let words: Vec<&str> = cmd.split_whitespace().collect();
        for pair in words.windows(2) {
            if pair[0] == "--mcap" {
                made.push(pair[1].to_owned());
            }
        }
        let mut prev = None;
        for w in &words {
            // `--robot TYPE:FILE[;…]` names a file after its type.
            let w = &w
                .split_once(':')
                .filter(|_| !w.contains("://"))
                .map_or(*w, |(_, arg)| arg.split(';').next().unwrap_or(arg));
            if names_a_file(w)
                && !not_ours(w, prev)
                && !made.iter().any(|m| m == w)
                && !root.join(w).exists()
            {
                problems.push(format!(
                    "block {block}: `{cmd}` names {w}, which does not exist"
                ));
            }
            prev = Some(*w);
        }
        if words.first() == Some(&"cargo")
            && let Err(e) = check_cargo(&words, &pkgs)
        {
            problems.push(format!("block {block}: `{cmd}`: {e}"));
        }
        // The sotbt part: after `--` of `cargo run … --bin sotbt --`.
        let Some(dd) = words.iter().position(|w| *w == "--") else {
            if let Some(why) = slow(cmd) {
                skipped.push(format!("{cmd}  ({why})"));
            }
            continue;
        };
        let args = &words[dd + 1..];
        let Some(sub) = args.first() else { continue };
        let needs_zenoh = value(&words, "--features").is_some_and(|f| f.contains("zenoh"));
        if needs_zenoh && !cfg!(feature = "zenoh") {
            skipped.push(format!("{cmd}  (this build has no zenoh feature)"));
            continue;
        }
        match options_of(sub) {
            Ok(known) => {
                for a in args.iter().filter(|a| a.starts_with("--")) {
                    if !known.iter().any(|k| k == a) {
                        problems.push(format!(
                            "block {block}: `{cmd}`: `sotbt {sub}` has no option {a}"
                        ));
                    }
                }
            }
            Err(e) => problems.push(format!("block {block}: {e}")),
        }
        if let Some(why) = slow(cmd) {
            skipped.push(format!("{cmd}  ({why})"));
            continue;
        }
        if args.iter().any(|a| {
            not_ours(a, None)
                && names_a_file(a)
                && !a.starts_with("target/")
                && !made.iter().any(|m| m == a)
        }) {
            skipped.push(format!("{cmd}  (names the reader's own files)"));
            continue;
        }
        let out = Command::new(env!("CARGO_BIN_EXE_sotbt"))
            .current_dir(&dir)
            .args(args)
            .output()
            .unwrap();
        if !out.status.success() {
            problems.push(format!(
                "block {block}: `{cmd}` exited with {:?}: {}",
                out.status.code(),
                String::from_utf8_lossy(&out.stderr)
            ));
        }
        ran.push(cmd.clone());
    }
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("ran {} README commands:", ran.len());
    for c in &ran {
        eprintln!("  {c}");
    }
    eprintln!("checked without running {}:", skipped.len());
    for c in &skipped {
        eprintln!("  {c}");
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    // The main job, the physics world's version of it and the scene picture.
    for must in ["-- run", "-- run --sim physics", "-- scene --out scene.svg"] {
        assert!(
            ran.iter().any(|c| c.ends_with(must)),
            "`{must}` did not run: {ran:?}"
        );
    }
}

/// The reader of the test above: joined lines, comments dropped, blocks numbered.
#[test]
fn shell_blocks_are_read_as_a_shell_reads_them() {
    let md = "text\n```sh\n# a comment\ncargo run -- a \\\n    b   # why\n\necho x\n```\n```text\nnot this\n```\n```bash\nls\n```\n";
    assert_eq!(
        commands(md),
        vec![
            (1, "cargo run -- a b".to_owned()),
            (1, "echo x".to_owned()),
            (2, "ls".to_owned())
        ]
    );
    assert!(names_a_file("examples/a/tree.xml"));
    assert!(names_a_file("scene.svg"));
    assert!(!names_a_file("--sim"));
    assert!(not_ours("my_tree.xml", None));
    assert!(not_ours("scene.svg", Some("--out")));
    assert!(!not_ours("examples/a/tree.xml", Some("--tree")));
}
