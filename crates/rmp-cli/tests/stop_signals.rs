//! The stop signals against a running `rmp run --sim --realtime`, as README's "Signals" says:
//! the first starts the controlled stop, the second ends the run at once (exit 130), the third
//! kills the process — the last resort for a loop that no longer wakes.
//!
//! A hung loop is made by a slow one: `executor.period_s = 0.5`, so after the second signal the
//! loop leaves only at its next wake-up, up to 0.5 s later; the third comes 20 ms after the
//! second. (Signals sent at once, all pending together, may be taken by different threads at
//! the same time; spaced, each handler sees the one before it.) Three distinct signals
//! (SIGINT, SIGTERM, SIGHUP), as two of one kind pending at once would merge into one.

use std::os::unix::process::ExitStatusExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The slow loop's period.
const PERIOD: Duration = Duration::from_millis(500);
/// Between two signals: long enough for one handler to finish before the next signal (µs),
/// short against the time the process needs to leave once its loop wakes (the second signal's
/// EINTR can wake it at once; finishing the log takes longer than this).
const SPACING: Duration = Duration::from_millis(5);

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rmp-signals-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// Starts a 60 s real-time simulated run whose loop wakes every [`PERIOD`] and waits until its
/// log has been flushed once (the handlers are installed and the loop runs).
fn start(dir: &Path) -> Child {
    let log = dir.join("run.mcap");
    let config = dir.join("slow.toml");
    std::fs::write(
        &config,
        format!("[executor]\nperiod_s = {}\n", PERIOD.as_secs_f64()),
    )
    .expect("write config");
    let child = Command::new(env!("CARGO_BIN_EXE_rmp"))
        .args(["run", "--sim", "--realtime", "--duration", "60", "--quiet"])
        .arg("--config")
        .arg(&config)
        .arg("--log")
        .arg(&log)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start rmp");
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::metadata(&log).map_or(0, |m| m.len()) == 0 {
        assert!(Instant::now() < deadline, "rmp never wrote its log");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1000));
    child
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid; it has not been reaped (we have not waited).
    let r = unsafe { libc::kill(child.id() as i32, sig) };
    assert_eq!(r, 0, "kill({sig})");
}

/// Sends `signals` [`SPACING`] apart and waits for the process's end: its status, and whether
/// the signals all went out within one period (else the loop may have woken in between, and
/// the attempt says nothing).
fn signalled(child: &mut Child, signals: &[i32]) -> (ExitStatus, bool) {
    let first = Instant::now();
    for (i, &s) in signals.iter().enumerate() {
        if i > 0 {
            std::thread::sleep(SPACING);
        }
        signal(child, s);
    }
    let within = first.elapsed() < PERIOD / 2;
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return (status, within);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("rmp still running 30 s after {signals:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Up to three attempts, until one sent its signals within half a period.
fn attempt(name: &str, signals: &[i32]) -> ExitStatus {
    for n in 1..=3 {
        let dir = scratch(&format!("{name}-{n}"));
        let mut child = start(&dir);
        let (status, within) = signalled(&mut child, signals);
        let _ = std::fs::remove_dir_all(&dir);
        if within {
            return status;
        }
        println!(
            "{name}: attempt {n}: this process was too slow to send the signals within half a period"
        );
    }
    panic!("{name}: never sent the signals within half a period");
}

#[test]
fn the_third_stop_signal_kills_a_loop_that_did_not_stop_on_two() {
    // Two: the run ends by itself at its next wake-up, exit 130 (the slow loop alone kills
    // nothing).
    let two = attempt("two", &[libc::SIGINT, libc::SIGTERM]);
    println!("two stop signals to a slow loop: {two:?}");
    assert_eq!(two.code(), Some(130), "two signals: {two:?}");

    // Three: the third finds the first two not acted on and kills the process (terminated by
    // it: no exit code; a shell shows 128 + its number). The loop may still have woken and left
    // between the second signal and the third (exit 130, the second's own effect): such an
    // attempt says nothing about the third and is made again, three times at most. Without
    // the third signal's rule every attempt ends with 130.
    let mut three = attempt("three", &[libc::SIGINT, libc::SIGTERM, libc::SIGHUP]);
    for n in 2..=3 {
        if three.signal().is_some() {
            break;
        }
        println!(
            "three stop signals: attempt {}: {three:?} (the loop left first)",
            n - 1
        );
        three = attempt("three", &[libc::SIGINT, libc::SIGTERM, libc::SIGHUP]);
    }
    println!(
        "three stop signals to a slow loop: {three:?} (terminated by signal {:?})",
        three.signal()
    );
    assert_eq!(
        three.signal(),
        Some(libc::SIGHUP),
        "the third stop signal did not kill the process: {three:?}"
    );
}
