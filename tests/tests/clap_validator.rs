//! CLAP conformance: clap-validator (free-audio's suite, source in `../shared/tools`) built into
//! `target/clap-validator` and run on the plugin the host tests load (the workspace's debug
//! test build, or `PIANIST_HOST_TEST_CLAP`). Every test it runs must pass.
//!
//! The validator's source is read-only (CI mounts `../shared` so): only the target folder is
//! written. Cargo's own fingerprints make a second build a no-op. Outside CI the test is
//! skipped when the source is missing or cannot be built (no network for its crates); with
//! `CI=true` that is a failure.

mod host_support;

use std::path::{Path, PathBuf};
use std::process::Command;

/// The validator's version in `../shared/tools` (its README).
const VALIDATOR_DIR: &str = "../../shared/tools/clap-validator";

/// Counts of the validator's summary line `N tests run, N passed, N failed, N warnings, N
/// skipped`.
#[derive(Debug, Default, PartialEq)]
struct Summary {
    run: u32,
    passed: u32,
    failed: u32,
    warnings: u32,
    skipped: u32,
}

/// `text` without ANSI escape sequences (the validator colours its counts).
fn strip_ansi(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\x1b' {
            // CSI: ESC [ parameters, then one final byte in @..~.
            if chars.next() == Some('[') {
                for c in chars.by_ref() {
                    if ('@'..='~').contains(&c) {
                        break;
                    }
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The summary line (last one) and its counts, from the validator's whole output.
fn parse_summary(output: &str) -> Option<(String, Summary)> {
    let output = strip_ansi(output);
    let line = output
        .lines()
        .rev()
        .find(|l| l.contains(" tests run, ") && l.contains(" failed"))?;
    let mut summary = Summary::default();
    for part in line.split(',') {
        let mut words = part.split_whitespace();
        let (Some(count), Some(what)) = (words.next(), words.next()) else {
            continue;
        };
        let Ok(count) = count.parse() else { continue };
        match what {
            "tests" => summary.run = count,
            "passed" => summary.passed = count,
            "failed" => summary.failed = count,
            "warnings" | "warning" => summary.warnings = count,
            "skipped" => summary.skipped = count,
            _ => {}
        }
    }
    Some((line.trim().to_owned(), summary))
}

/// Skips the test (returns `None`) outside CI, fails it with `CI=true`.
fn unavailable<T>(why: String) -> Option<T> {
    pianist_tests::skip_unless_ci(format!("clap-validator: {why}"));
    None
}

/// Builds the validator (release, `--locked`) into the workspace's `target/clap-validator`.
fn build_validator() -> Option<PathBuf> {
    let manifest_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let source = manifest_dir.join(VALIDATOR_DIR);
    if !source.join("Cargo.toml").exists() {
        return unavailable(format!("no source at {}", source.display()));
    }
    let workspace = manifest_dir.parent().expect("tests/ is in the workspace");
    let target_dir = workspace.join("target").join("clap-validator");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let output = Command::new(cargo)
        .current_dir(workspace)
        .args(["build", "--release", "--locked", "--manifest-path"])
        .arg(source.join("Cargo.toml"))
        .arg("--target-dir")
        .arg(&target_dir)
        .output();
    match output {
        Ok(out) if out.status.success() => {}
        Ok(out) => {
            return unavailable(format!(
                "building it failed:\n{}",
                String::from_utf8_lossy(&out.stderr)
            ))
        }
        Err(e) => return unavailable(format!("cannot run cargo: {e}")),
    }
    let exe = target_dir.join("release").join("clap-validator");
    if exe.exists() {
        Some(exe)
    } else {
        unavailable(format!("the build made no {}", exe.display()))
    }
}

#[test]
fn clap_validator_passes_every_test_it_runs() {
    let Some(validator) = build_validator() else {
        return;
    };
    let plugin = host_support::plugin_path();
    let output = Command::new(&validator)
        .arg("validate")
        .arg(plugin)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", validator.display()));
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let Some((line, summary)) = parse_summary(&stdout) else {
        panic!(
            "clap-validator printed no summary (exit {:?}):\n{stdout}\n{stderr}",
            output.status.code()
        );
    };
    println!("clap-validator on {}: {line}", plugin.display());
    assert!(
        summary.failed == 0 && summary.run > 0 && summary.passed > 0,
        "{line}\n{stdout}\n{stderr}"
    );
    assert_eq!(
        summary.run,
        summary.passed + summary.warnings + summary.skipped,
        "the counts add up: {line}"
    );
}

#[test]
fn the_summary_line_is_parsed() {
    // As printed, with the counts coloured.
    let out = "tests\n44 tests run, \x1b[32;1m34\x1b[0m passed, \x1b[31;1m3\x1b[0m failed, \
               \x1b[33;1m0\x1b[0m warnings, \x1b[1m7\x1b[0m skipped\n";
    let (line, summary) = parse_summary(out).expect("a summary");
    assert_eq!(
        line,
        "44 tests run, 34 passed, 3 failed, 0 warnings, 7 skipped"
    );
    assert_eq!(
        summary,
        Summary {
            run: 44,
            passed: 34,
            failed: 3,
            warnings: 0,
            skipped: 7
        }
    );
    assert_eq!(parse_summary("no tests\n"), None);
}
