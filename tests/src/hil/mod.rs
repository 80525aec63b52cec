//! Hardware-in-the-loop harness: run a test case against the kernel's real CAN stack.
//!
//! Every HIL test is one [`case`]. Where it runs is decided once per process:
//!
//! - **guest** (`RMP_HIL_INSIDE=1`, set by the VM's `/init`): the case runs here, on `vcan0`, and
//!   its output is framed by marker lines that the host reads back from the serial port;
//! - **host**: the host has an up vcan interface (`RMP_HIL_BUS`, default `vcan0`), and the case
//!   runs directly, one case at a time;
//! - **vm**: the host kernel has no CAN. The first case to ask builds static binaries, packs them
//!   with a Debian kernel's CAN modules into an initramfs, boots qemu once with every HIL case
//!   inside, and every case then reports the guest's verdict for itself, with the guest's output;
//! - **skip**: neither can be had. The case prints a `@@RMP-HIL SKIP` line with the reason, and
//!   fails instead when `RMP_HIL_REQUIRED=1` (as `.ci/run` sets), so a skip is never silent.
//!
//! Environment: `RMP_HIL_MODE=host|vm` forces a place; `RMP_HIL_BUS` names the interface;
//! `RMP_BIN` points at a prebuilt `rmp`; `RMP_HIL_ACCEL=kvm|tcg` forces the VM accelerator;
//! `RMP_HIL_CACHE` moves the download cache (default `<workspace>/.hil-cache`);
//! `RMP_HIL_VM_TIMEOUT_S` bounds the whole VM run (default 900 s).

pub mod build;
pub mod can;
pub mod procs;
pub mod report;
pub mod rig;
pub mod trace;
pub mod vm;

/// The guest kernel's command-line parameter that names the VM's clock ([`ICOUNT_CLOCK`] or
/// `host`).
pub const CLOCK_PARAM: &str = "rmp_hil_clock";
/// The value of [`CLOCK_PARAM`] for qemu's instruction-counted clock (see `vm::qemu`).
pub const ICOUNT_CLOCK: &str = "icount";

/// Whether this process runs in the HIL VM on qemu's instruction-counted clock: its time is
/// its own instructions' (1 ns each), so no load on the host reaches the timing it measures,
/// and a late cycle is the work of the code in the guest.
pub fn instruction_counted_clock() -> bool {
    let want = format!("{CLOCK_PARAM}={ICOUNT_CLOCK}");
    std::fs::read_to_string("/proc/cmdline").is_ok_and(|c| c.split_whitespace().any(|w| w == want))
}

use std::fmt::Display;
use std::io::Write;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// Prefix of every machine-readable line the harness prints (guest results, skips, passes).
pub const MARK: &str = "@@RMP-HIL";

/// Default budget of one case inside the guest before the watchdog declares it hung.
const CASE_BUDGET: Duration = Duration::from_secs(240);

/// Where the cases of this process run.
#[derive(Debug, Clone)]
pub enum Place {
    /// Inside the harness's VM, on `bus`.
    Guest { bus: String },
    /// Directly on the host's vcan interface `bus`.
    Host { bus: String },
    /// In a VM booted by this process.
    Vm,
    /// Nowhere: the reason says why.
    Skip(String),
}

/// What a running case can use: the bus it owns, a scratch directory, the `rmp` binary.
pub struct Ctx {
    name: String,
    bus: String,
    in_guest: bool,
    work_dir: PathBuf,
}

impl Ctx {
    /// The CAN interface this case owns (e.g. `vcan0`).
    pub fn bus(&self) -> &str {
        &self.bus
    }

    /// The case's name, as passed to [`case`].
    pub fn name(&self) -> &str {
        &self.name
    }

    /// True when running inside the harness's VM (timing there is emulated and slower).
    pub fn in_guest(&self) -> bool {
        self.in_guest
    }

    /// A fresh scratch directory for this case's logs and outputs.
    pub fn work_dir(&self) -> &Path {
        &self.work_dir
    }

    /// The `rmp` binary to start: `RMP_BIN` when set, otherwise a static build of `rmp-cli`.
    pub fn rmp_bin(&self) -> PathBuf {
        if let Some(p) = std::env::var_os("RMP_BIN") {
            return PathBuf::from(p);
        }
        match build::rmp_binary() {
            Ok(p) => p,
            Err(e) => panic!("cannot build rmp for the HIL test {}: {e}", self.name),
        }
    }

    /// Reports a measured number: shown in the test output on every path and, from the guest,
    /// carried back to the host test's output.
    pub fn metric(&self, key: &str, value: impl Display) {
        let line = format!("{MARK} METRIC {} {key}={value}", self.name);
        if self.in_guest {
            println!("{line}");
            let _ = std::io::stdout().flush();
        } else {
            visible(&line);
        }
    }
}

/// Writes a line to the real stderr, bypassing libtest's output capture, so that skips, passes
/// and metrics show in `cargo test` output even for passing tests.
pub fn visible(line: &str) {
    let mut err = std::io::stderr().lock();
    let _ = writeln!(err, "{line}");
    let _ = err.flush();
}

/// True when `RMP_HIL_REQUIRED=1`: a skip then fails the test.
pub fn required() -> bool {
    std::env::var("RMP_HIL_REQUIRED").is_ok_and(|v| v == "1" || v == "true")
}

/// Runs one HIL case wherever this process can (see the module docs).
pub fn case(name: &str, body: impl FnOnce(&Ctx)) {
    match place() {
        Place::Guest { bus } => run_in_guest(name, bus, body),
        Place::Host { bus } => {
            static HOST: Mutex<()> = Mutex::new(());
            let _one_at_a_time = HOST.lock().unwrap_or_else(|p| p.into_inner());
            let ctx = make_ctx(name, bus.clone(), false);
            let started = Instant::now();
            body(&ctx);
            visible(&format!(
                "{MARK} PASS {name} host:{bus} {:.1}s",
                started.elapsed().as_secs_f64()
            ));
        }
        Place::Vm => match vm::suite() {
            Ok(run) => run.verdict(name),
            Err(vm::SuiteError::Skip(reason)) => skip(name, &reason),
            Err(vm::SuiteError::Fail(msg)) => {
                panic!("HIL VM run failed, case {name} not run:\n{msg}")
            }
        },
        Place::Skip(reason) => skip(name, &reason),
    }
}

fn skip(name: &str, reason: &str) {
    visible(&format!("{MARK} SKIP {name}: {reason}"));
    if required() {
        panic!("HIL test {name} was skipped but RMP_HIL_REQUIRED=1: {reason}");
    }
}

fn make_ctx(name: &str, bus: String, in_guest: bool) -> Ctx {
    let base = if in_guest {
        PathBuf::from("/tmp/hil")
    } else {
        std::env::temp_dir().join(format!("rmp-hil-{}", std::process::id()))
    };
    let work_dir = base.join(name);
    let _ = std::fs::remove_dir_all(&work_dir);
    if let Err(e) = std::fs::create_dir_all(&work_dir) {
        panic!("cannot create {}: {e}", work_dir.display());
    }
    Ctx {
        name: name.to_string(),
        bus,
        in_guest,
        work_dir,
    }
}

fn run_in_guest(name: &str, bus: String, body: impl FnOnce(&Ctx)) {
    println!("\n{MARK} BEGIN {name}");
    let _ = std::io::stdout().flush();
    let started = Instant::now();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let watchdog = {
        let done = done.clone();
        let name = name.to_string();
        std::thread::spawn(move || {
            while started.elapsed() < CASE_BUDGET {
                if done.load(std::sync::atomic::Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            println!(
                "\n{MARK} END {name} FAILED {:.1} (watchdog: still running after {} s)",
                started.elapsed().as_secs_f64(),
                CASE_BUDGET.as_secs()
            );
            let _ = std::io::stdout().flush();
            std::process::exit(101);
        })
    };
    let ctx = make_ctx(name, bus, true);
    let outcome = catch_unwind(AssertUnwindSafe(|| body(&ctx)));
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = watchdog.join();
    let verdict = if outcome.is_ok() { "ok" } else { "FAILED" };
    println!(
        "\n{MARK} END {name} {verdict} {:.1}",
        started.elapsed().as_secs_f64()
    );
    let _ = std::io::stdout().flush();
    if let Err(panic) = outcome {
        resume_unwind(panic);
    }
}

/// Decides (once per process) where HIL cases run.
pub fn place() -> Place {
    static PLACE: OnceLock<Place> = OnceLock::new();
    PLACE.get_or_init(decide_place).clone()
}

fn decide_place() -> Place {
    let bus = std::env::var("RMP_HIL_BUS").unwrap_or_else(|_| "vcan0".to_string());
    if std::env::var("RMP_HIL_INSIDE").is_ok_and(|v| v == "1") {
        return Place::Guest { bus };
    }
    let mode = std::env::var("RMP_HIL_MODE").unwrap_or_default();
    let host = can::interface_ready(&bus);
    match (mode.as_str(), &host) {
        ("host", Ok(())) | ("", Ok(())) => return Place::Host { bus },
        ("host", Err(why)) => return Place::Skip(format!("RMP_HIL_MODE=host but {why}")),
        ("vm", _) | ("", Err(_)) => {}
        (other, _) => {
            return Place::Skip(format!(
                "RMP_HIL_MODE={other} is not one of host, vm (unset: automatic)"
            ));
        }
    }
    let host_why = match host {
        Ok(()) => "RMP_HIL_MODE=vm".to_string(),
        Err(why) => why,
    };
    match vm::prerequisites() {
        Ok(()) => Place::Vm,
        Err(why) => Place::Skip(format!(
            "no CAN on this host ({host_why}) and no VM: {why}; run scripts/hil/setup.sh"
        )),
    }
}

/// The workspace root (where the root Cargo.toml is), from this crate's manifest directory.
pub fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

/// The cargo target directory the running test binary was built in, found from the executable's
/// path (the directory with cargo's `CACHEDIR.TAG`), so the harness works with any target dir.
pub fn target_root() -> PathBuf {
    if let Some(dir) = std::env::var_os("RMP_HIL_TARGET_DIR") {
        return PathBuf::from(dir);
    }
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1) {
            if dir.join("CACHEDIR.TAG").is_file() {
                return dir.to_path_buf();
            }
        }
    }
    if let Some(dir) = std::env::var_os("CARGO_TARGET_DIR") {
        return PathBuf::from(dir);
    }
    workspace_root().join("target")
}

/// The download cache: `RMP_HIL_CACHE`, or `<workspace>/.hil-cache` (ignored by git).
pub fn cache_dir() -> PathBuf {
    match std::env::var_os("RMP_HIL_CACHE") {
        Some(dir) => PathBuf::from(dir),
        None => workspace_root().join(".hil-cache"),
    }
}
