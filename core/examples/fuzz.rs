//! Long fuzz run of the readers on stable Rust: structure-aware and mutated MIDI, beat files,
//! motion JSON, model files and npz (the cases of `pianist_core::hostile`), in a child process
//! whose address space is capped (`ulimit -v`, i.e. setrlimit RLIMIT_AS), so an oversized
//! allocation aborts the child and counts as a crash instead of taking the machine.
//!
//! ```text
//! cargo build --release --workspace --examples
//! target/release/examples/fuzz --seconds 600 --memory-cap-mb 512
//! ```
//!
//! Prints one line per target and a summary: executions, refused, accepted, crashes (panics,
//! aborts), hangs (a case over `--case-timeout-s`), and the children's peak resident memory.
//! A crashing input is kept in `--crash-dir` (default `fuzz-crashes`). Exit status 1 on any
//! crash or hang.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use pianist_core::hostile::{mutate, random_case, run_case, Target};
use rand::SeedableRng;

struct Args {
    seconds: f64,
    memory_cap_mb: u64,
    seed: u64,
    case_timeout_s: f64,
    crash_dir: PathBuf,
    child: bool,
}

fn parse_args() -> Args {
    let mut args = Args {
        seconds: 60.0,
        memory_cap_mb: 512,
        seed: 1,
        case_timeout_s: 20.0,
        crash_dir: PathBuf::from("fuzz-crashes"),
        child: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--seconds" => args.seconds = value().parse().expect("--seconds N"),
            "--memory-cap-mb" => args.memory_cap_mb = value().parse().expect("--memory-cap-mb N"),
            "--seed" => args.seed = value().parse().expect("--seed N"),
            "--case-timeout-s" => args.case_timeout_s = value().parse().expect("seconds"),
            "--crash-dir" => args.crash_dir = value().into(),
            "--child" => args.child = true,
            other => panic!("unknown argument {other}"),
        }
    }
    args
}

/// Peak resident memory of this process in MB (VmHWM), 0 where /proc is missing.
fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// The child: runs cases until the time is up, printing `case T K` before each case and
/// `done T EXEC REFUSED ACCEPTED PANICS` per target at the end, then `peak MB`.
fn child(args: &Args) {
    std::panic::set_hook(Box::new(|_| {}));
    let dir = tempfile::tempdir().expect("a temporary directory");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let deadline = Instant::now() + Duration::from_secs_f64(args.seconds);
    let mut counts = [[0u64; 4]; Target::ALL.len()];
    let mut k = 0u64;
    while Instant::now() < deadline {
        for (t, &target) in Target::ALL.iter().enumerate() {
            let mut bytes = random_case(target, &mut rng);
            if k % 2 == 1 {
                mutate(&mut bytes, &mut rng);
            }
            println!("case {} {k}", target.name());
            let keep = args.crash_dir.join(format!("last-{}.bin", target.name()));
            let _ = std::fs::write(&keep, &bytes);
            let result = std::panic::catch_unwind(|| run_case(target, &bytes, dir.path()));
            counts[t][0] += 1;
            match result {
                Ok(Err(_)) => counts[t][1] += 1,
                Ok(Ok(())) => counts[t][2] += 1,
                Err(_) => {
                    counts[t][3] += 1;
                    let _ = std::fs::copy(
                        &keep,
                        args.crash_dir.join(format!(
                            "panic-{}-{}-{k}.bin",
                            target.name(),
                            args.seed
                        )),
                    );
                }
            }
        }
        k += 1;
    }
    for (t, target) in Target::ALL.iter().enumerate() {
        let [e, r, a, p] = counts[t];
        println!("done {} {e} {r} {a} {p}", target.name());
    }
    println!("peak {:.1}", peak_rss_mb());
}

#[derive(Default, Clone, Copy)]
struct Tally {
    executions: u64,
    refused: u64,
    accepted: u64,
    crashes: u64,
    hangs: u64,
}

fn main() {
    let args = parse_args();
    std::fs::create_dir_all(&args.crash_dir).expect("the crash directory");
    if args.child {
        child(&args);
        return;
    }
    let exe = std::env::current_exe().expect("this executable");
    let started = Instant::now();
    let mut tally = [Tally::default(); Target::ALL.len()];
    let mut peak_mb = 0.0_f64;
    let mut seed = args.seed;
    let mut children = 0;
    while started.elapsed().as_secs_f64() < args.seconds {
        let left = args.seconds - started.elapsed().as_secs_f64();
        children += 1;
        let script = format!(
            "ulimit -v {} && exec \"$0\" --child --seed {seed} --seconds {left} --crash-dir \"$1\"",
            args.memory_cap_mb * 1024
        );
        let mut proc = Command::new("sh")
            .args(["-c", &script])
            .arg(&exe)
            .arg(&args.crash_dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("the fuzz child starts");
        let (tx, rx) = mpsc::channel::<String>();
        let stdout = proc.stdout.take().expect("piped");
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut current: Option<(String, u64)> = None;
        let mut finished = false;
        let timeout = Duration::from_secs_f64(args.case_timeout_s);
        loop {
            match rx.recv_timeout(timeout) {
                Ok(line) => {
                    let f: Vec<&str> = line.split_whitespace().collect();
                    match f.as_slice() {
                        ["case", t, k] => {
                            let i = Target::ALL.iter().position(|x| x.name() == *t).unwrap();
                            tally[i].executions += 1;
                            current = Some((t.to_string(), k.parse().unwrap_or(0)));
                        }
                        ["done", t, _, r, a, p] => {
                            let i = Target::ALL.iter().position(|x| x.name() == *t).unwrap();
                            let n = |s: &str| s.parse::<u64>().unwrap_or(0);
                            tally[i].refused += n(r);
                            tally[i].accepted += n(a);
                            tally[i].crashes += n(p);
                        }
                        ["peak", mb] => {
                            peak_mb = peak_mb.max(mb.parse().unwrap_or(0.0));
                            finished = true;
                        }
                        _ => {}
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    // A case over the timeout: a hang. Kill this child (by its own id).
                    let _ = proc.kill();
                    if let Some((t, _)) = &current {
                        let i = Target::ALL
                            .iter()
                            .position(|x| x.name() == t.as_str())
                            .unwrap();
                        tally[i].hangs += 1;
                        keep_input(&args.crash_dir, t, "hang", seed);
                    }
                    break;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        }
        let status = proc.wait().expect("the fuzz child is waited for");
        if !finished && !status.success() {
            // Killed by an abort (an allocation over the cap) or a signal: a crash.
            if let Some((t, _)) = &current {
                let i = Target::ALL
                    .iter()
                    .position(|x| x.name() == t.as_str())
                    .unwrap();
                tally[i].crashes += 1;
                keep_input(&args.crash_dir, t, "abort", seed);
            }
        }
        seed += 1000;
    }
    let mut total = Tally::default();
    for (t, target) in Target::ALL.iter().enumerate() {
        let x = tally[t];
        println!(
            "{:12} executions {:8} refused {:8} accepted {:8} crashes {} hangs {}",
            target.name(),
            x.executions,
            x.refused,
            x.accepted,
            x.crashes,
            x.hangs
        );
        total.executions += x.executions;
        total.crashes += x.crashes;
        total.hangs += x.hangs;
    }
    println!(
        "total: {} executions in {:.0} s ({} child processes), {} crashes, {} hangs, peak memory {:.1} MB under a cap of {} MB",
        total.executions,
        started.elapsed().as_secs_f64(),
        children,
        total.crashes,
        total.hangs,
        peak_mb,
        args.memory_cap_mb
    );
    if total.crashes + total.hangs > 0 {
        std::process::exit(1);
    }
}

/// Keeps the input a child was running when it died or hung.
fn keep_input(dir: &Path, target: &str, what: &str, seed: u64) {
    let from = dir.join(format!("last-{target}.bin"));
    let _ = std::fs::copy(&from, dir.join(format!("{what}-{target}-{seed}.bin")));
}
