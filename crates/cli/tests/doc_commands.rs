//! Every command line that the README, docs/ and `--help`'s examples show
//! runs as written: each is taken from the text, run from a scratch copy
//! of the repository's layout (its `scenarios/`, `docs/img/` and
//! `../shared` beside it), and must exit 0. Only what keeps the run short
//! or headless is added: `--duration 0.5` for `run` and `demo` (a UDP run
//! waits for Ctrl-C otherwise), `--quick` for `bench`, and for `view` a
//! screenshot of a few frames (on Xvfb). Synopses (lines with `[`
//! options) are not examples and are left out.

use std::path::{Path, PathBuf};
use std::process::Command;

use hapticell_testkit::display::{display, drawing};

const PREFIXES: [&str; 4] = [
    "cargo run --release -p hapticell -- ",
    "$B ",
    "target/release/hapticell ",
    "hapticell ",
];

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The hapticell arguments of a documented line, or `None` for a line
/// that is no hapticell example.
fn command_of(line: &str) -> Option<Vec<String>> {
    let line = line.trim();
    let rest = PREFIXES.iter().find_map(|p| line.strip_prefix(p))?;
    // A comment after the command.
    let rest = rest.split(" #").next().unwrap_or(rest).trim();
    if rest.contains('[') || rest.is_empty() {
        return None;
    }
    Some(rest.split_whitespace().map(String::from).collect())
}

/// `(where, arguments)` of every example in a Markdown file: lines in
/// fenced shell blocks and in indented code blocks.
fn from_markdown(path: &Path) -> Vec<(String, Vec<String>)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut fence: Option<String> = None;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if let Some(lang) = t.strip_prefix("```") {
            fence = match fence {
                Some(_) => None,
                None => Some(lang.trim().to_string()),
            };
            continue;
        }
        let code = match &fence {
            Some(lang) => matches!(lang.as_str(), "" | "sh" | "bash" | "console" | "shell"),
            None => line.starts_with("    "),
        };
        if let Some(args) = code.then(|| command_of(line)).flatten() {
            out.push((format!("{}:{}", path.display(), i + 1), args));
        }
    }
    out
}

/// The examples in each subcommand's `--help`.
fn from_help() -> Vec<(String, Vec<String>)> {
    let bin = env!("CARGO_BIN_EXE_hapticell");
    let mut out = Vec::new();
    for sub in ["demo", "mesh", "simulate", "run", "view", "bench"] {
        let o = Command::new(bin).args([sub, "--help"]).output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        let mut examples = false;
        for line in text.lines() {
            if line.trim_end().ends_with("Examples:") {
                examples = true;
                continue;
            }
            if examples && !line.starts_with("  ") {
                examples = false;
            }
            // `  hapticell bench --json    what it does`: the command ends
            // where the description's column starts.
            let command = line.trim_start().split("  ").next().unwrap_or("");
            if examples && let Some(args) = command_of(command) {
                out.push((format!("hapticell {sub} --help"), args));
            }
        }
    }
    out
}

/// What keeps a documented command short and headless.
fn adjusted(mut args: Vec<String>, scratch: &Path, n: usize) -> Vec<String> {
    // `> FILE`: standard output to a file; the test keeps it instead.
    if let Some(i) = args.iter().position(|a| a == ">") {
        args.truncate(i);
    }
    let has = |args: &[String], flag: &str| args.iter().any(|a| a == flag);
    match args.first().map(String::as_str) {
        Some("run" | "demo") if !has(&args, "--duration") => {
            args.extend(["--duration".into(), "0.5".into()]);
        }
        Some("bench") if !has(&args, "--quick") => args.push("--quick".into()),
        Some("view") if !has(&args, "--screenshot") => {
            let shot = scratch.join(format!("view-{n}.png"));
            args.extend([
                "--screenshot".into(),
                shot.display().to_string(),
                "--frames".into(),
                "5".into(),
            ]);
        }
        _ => {}
    }
    args
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

#[test]
fn every_documented_command_line_runs_as_written() {
    let root = repo();
    let mut docs = vec![root.join("README.md")];
    let mut pages: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    pages.sort();
    docs.extend(pages);
    let mut commands: Vec<(String, Vec<String>)> =
        docs.iter().flat_map(|d| from_markdown(d)).collect();
    commands.extend(from_help());
    assert!(
        commands.len() >= 15,
        "only {} documented commands found: {commands:?}",
        commands.len()
    );

    // The repository's layout, in a scratch folder: what the commands read
    // (scenarios, the shared meshes beside the checkout) and where they
    // write (hapticell-out/, docs/img/), without touching the checkout.
    // Each page (and each `--help`) gets its own fresh copy: a user follows
    // one page's commands in order.
    let scratch =
        std::env::temp_dir().join(format!("hapticell-doc-commands-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    let shared = hapticell_testkit::shared_data_dir();
    let mut layouts: std::collections::HashMap<String, PathBuf> = Default::default();
    let mut layout_for = |at: &str| -> PathBuf {
        let page = at.split(':').next().unwrap_or(at).to_string();
        let next = layouts.len();
        layouts
            .entry(page)
            .or_insert_with(|| {
                let top = scratch.join(format!("page-{next}"));
                let work = top.join("main");
                copy_dir(&root.join("scenarios"), &work.join("scenarios"));
                std::fs::create_dir_all(work.join("docs/img")).unwrap();
                if shared.is_dir() {
                    std::os::unix::fs::symlink(shared.parent().unwrap(), top.join("shared"))
                        .unwrap();
                }
                work
            })
            .clone()
    };
    let needs_data = |args: &[String]| args.iter().any(|a| a.contains("../shared/"));
    // A real Falcon or Inverse3 on the desk: shown in the docs, not run
    // here (their emulated paths are, by the same pages and the tests).
    let needs_hardware = |args: &[String]| {
        args.windows(2).any(|w| {
            w[0] == "--device"
                && (w[1] == "falcon" || w[1].starts_with("falcon:") || w[1].starts_with("haply"))
        })
    };

    let _lock = drawing();
    let screen = if commands.iter().any(|c| c.1[0] == "view") {
        display()
    } else {
        None
    };
    let mut failures = Vec::new();
    for (n, (at, args)) in commands.iter().enumerate() {
        if needs_hardware(args) {
            eprintln!(
                "not run (needs the device): {at}: hapticell {}",
                args.join(" ")
            );
            continue;
        }
        if needs_data(args) && !shared.is_dir() {
            assert!(
                !hapticell_testkit::data_required(),
                "{at}: needs {} (HAPTICELL_REQUIRE_DATA=1)",
                shared.display()
            );
            eprintln!(
                "skipped (no shared data): {at}: hapticell {}",
                args.join(" ")
            );
            continue;
        }
        let run = adjusted(args.clone(), &scratch, n);
        let work = layout_for(at);
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_hapticell"));
        cmd.args(&run).current_dir(&work).env_remove("DISPLAY");
        if run[0] == "view" && !cfg!(feature = "viewer") {
            eprintln!("skipped (built without the viewer): {at}");
            continue;
        }
        if run[0] == "view" {
            match &screen {
                Some((d, _)) => {
                    cmd.env("DISPLAY", d);
                }
                None => {
                    eprintln!(
                        "skipped (no display, no Xvfb): {at}: hapticell {}",
                        args.join(" ")
                    );
                    continue;
                }
            }
        }
        let o = cmd.output().unwrap();
        eprintln!("{}: {at}: hapticell {}", o.status, run.join(" "));
        if !o.status.success() {
            failures.push(format!(
                "{at}: hapticell {}: {}",
                run.join(" "),
                String::from_utf8_lossy(&o.stderr).trim()
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    assert!(
        failures.is_empty(),
        "documented commands that fail:\n{}",
        failures.join("\n")
    );
}

#[test]
fn the_extractor_takes_examples_and_leaves_synopses() {
    assert_eq!(
        command_of("$B simulate scenarios/example.toml   # a comment"),
        Some(vec![
            "simulate".to_string(),
            "scenarios/example.toml".into()
        ])
    );
    assert_eq!(
        command_of("cargo run --release -p hapticell -- demo"),
        Some(vec!["demo".to_string()])
    );
    assert_eq!(
        command_of("hapticell simulate SCENARIO.toml [--out DIR]"),
        None
    );
    assert_eq!(command_of("cargo test --workspace --release"), None);
    let a = adjusted(vec!["run".into(), "x.toml".into()], Path::new("/tmp"), 0);
    assert_eq!(a, ["run", "x.toml", "--duration", "0.5"]);
    let b = adjusted(
        ["bench", "--json", ">", "bench.json"]
            .map(String::from)
            .to_vec(),
        Path::new("/tmp"),
        0,
    );
    assert_eq!(b, ["bench", "--json", "--quick"]);
}
