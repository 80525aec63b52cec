//! Every file rmp reads has a size limit and a clear error (issue 22, "Devices and files"):
//! `/dev/zero`, a FIFO fed past the limit and an oversized regular file, for each kind of input
//! (bring-up scripts, configuration files, trajectories, platform files, captures for `rmp
//! decode`, logs for `rmp log`). Each `rmp` runs with its address space capped at 1 GiB, so an
//! unbounded read fails fast (an allocation failure) instead of filling the machine's memory:
//! before the fix `rmp bringup --bus sim --script /dev/zero` took all 24 GB of the host.

use std::io::Write as _;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rmp-limits-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// `rmp ARGS…` with `RLIMIT_AS` at 1 GiB and stdin closed.
fn rmp(args: &[&str]) -> Output {
    // RMP_BIN: a copy of this worktree's build (the shared target directory's `rmp` may be
    // another worktree's by the time the test runs).
    let bin = std::env::var_os("RMP_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_rmp").into());
    let mut c = Command::new(bin);
    c.args(args).stdin(std::process::Stdio::null());
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(|| {
            let lim = libc::rlimit {
                rlim_cur: 1 << 30,
                rlim_max: 1 << 30,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c.output().expect("run rmp")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Refused with exit code 2 or 1 (not killed, not a success) and a message naming `path` and
/// `needle`.
fn assert_refused(o: &Output, path: &Path, needle: &str) {
    let t = text(o);
    assert!(
        o.status.code().is_some_and(|c| c != 0),
        "not a clean refusal ({:?}):\n{t}",
        o.status
    );
    assert!(
        t.contains(&path.display().to_string()),
        "path not named:\n{t}"
    );
    assert!(t.contains(needle), "no {needle:?} in:\n{t}");
}

/// A FIFO at `path` fed `bytes` bytes of `fill` by a thread (which stops quietly when the reader
/// goes away).
fn fifo(path: &Path, bytes: usize, fill: u8) -> std::thread::JoinHandle<()> {
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes()).expect("path");
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo");
    let p = path.to_path_buf();
    std::thread::spawn(move || {
        let Ok(mut f) = std::fs::OpenOptions::new().write(true).open(&p) else {
            return;
        };
        let chunk = vec![fill; 64 * 1024];
        let mut left = bytes;
        while left > 0 {
            let n = left.min(chunk.len());
            if f.write_all(&chunk[..n]).is_err() {
                return;
            }
            left -= n;
        }
    })
}

#[test]
fn a_bringup_script_from_dev_zero_a_fifo_or_a_huge_file_is_refused() {
    let d = dir("script");
    let out = d.join("platform.toml");
    let out = out.to_str().unwrap();
    let zero = Path::new("/dev/zero");
    let o = rmp(&[
        "bringup",
        "--bus",
        "sim",
        "-o",
        out,
        "--script",
        "/dev/zero",
    ]);
    assert_refused(&o, zero, "4 MiB limit for a bring-up script");
    let f = d.join("script.fifo");
    let writer = fifo(&f, 5 << 20, b'#');
    let o = rmp(&[
        "bringup",
        "--bus",
        "sim",
        "-o",
        out,
        "--script",
        f.to_str().unwrap(),
    ]);
    assert_refused(&o, &f, "4 MiB limit for a bring-up script");
    writer.join().expect("writer");
    let big = d.join("big.txt");
    std::fs::write(&big, vec![b'#'; (4 << 20) + 1]).expect("write");
    let o = rmp(&[
        "bringup",
        "--bus",
        "sim",
        "-o",
        out,
        "--script",
        big.to_str().unwrap(),
    ]);
    assert_refused(&o, &big, "4194305 bytes, over the 4 MiB limit");
}

#[test]
fn configuration_trajectory_and_platform_files_are_bounded() {
    let d = dir("config");
    let zero = Path::new("/dev/zero");
    for args in [
        &["run", "--duration", "0.1", "--config", "/dev/zero"][..],
        &["sim", "--bus", "rmpnosuch0", "--config", "/dev/zero"],
        &["config", "check", "/dev/zero"],
        &["model", "eigen", "--config", "/dev/zero"],
        &["decode", "--platform", "/dev/zero", "/dev/null"],
    ] {
        let o = rmp(args);
        assert_refused(&o, zero, "4 MiB limit");
    }
    // A trajectory file: a FIFO (read once, bounded) and an oversized file.
    let f = d.join("traj.toml");
    let writer = fifo(&f, 5 << 20, b'#');
    let o = rmp(&[
        "run",
        "--duration",
        "0.1",
        "--trajectory",
        f.to_str().unwrap(),
    ]);
    assert_refused(&o, &f, "4 MiB limit for a trajectory file");
    writer.join().expect("writer");
    let big = d.join("big.toml");
    std::fs::write(&big, vec![b'#'; 5 << 20]).expect("write");
    let o = rmp(&[
        "run",
        "--duration",
        "0.1",
        "--config",
        big.to_str().unwrap(),
    ]);
    assert_refused(&o, &big, "over the 4 MiB limit for a configuration file");
    // A small configuration through a FIFO still works (read once, not twice).
    let small = d.join("small.fifo");
    let c = std::ffi::CString::new(small.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let p = small.clone();
    let writer = std::thread::spawn(move || {
        let mut w = std::fs::OpenOptions::new().write(true).open(&p).unwrap();
        w.write_all(b"[run]\nmode = \"balance\"\n").unwrap();
    });
    let o = rmp(&[
        "run",
        "--duration",
        "0.2",
        "--config",
        small.to_str().unwrap(),
    ]);
    writer.join().unwrap();
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn logs_must_be_regular_files_within_the_limit() {
    let zero = Path::new("/dev/zero");
    for args in [
        &["log", "summary", "/dev/zero"][..],
        &["log", "export", "--csv", "/dev/zero"],
        &["replay", "/dev/zero"],
    ] {
        let o = rmp(args);
        assert_refused(&o, zero, "not a regular file (a character device)");
    }
    let o = rmp(&["identify", "/dev/zero"]);
    assert_refused(&o, zero, "not a regular file");
    let d = dir("log");
    let f = d.join("log.fifo");
    let writer = fifo(&f, 1 << 20, 0);
    let o = rmp(&["log", "summary", f.to_str().unwrap()]);
    assert_refused(&o, &f, "not a regular file (a FIFO)");
    writer.join().expect("writer");
}

#[test]
fn a_capture_streams_in_bounded_memory() {
    // `rmp decode FILE` streams in constant memory with a per-line limit (it did before this
    // issue too); its whole-file bound (8 GiB) ends an endless input and is exercised by the
    // unit tests of `files` (8 GiB of zeros is too slow for a test).
    let d = dir("decode");
    let f = d.join("log.fifo");
    let writer = fifo(&f, 1 << 20, b'x');
    let o = rmp(&["decode", f.to_str().unwrap()]);
    writer.join().expect("writer");
    // One line of 1 MiB without a newline: too long, reported with its line number.
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("longer than 4096"), "{}", text(&o));
}
