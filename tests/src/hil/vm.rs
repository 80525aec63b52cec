//! The VM path: a Debian kernel with its CAN modules, an initramfs, and one qemu boot per suite.
//!
//! Recipe: the kernel package named by `linux-image-amd64`'s dependency (resolved at run time,
//! never pinned) is fetched with `apt-get download` and unpacked with `dpkg-deb -x` into the cache;
//! its `can`, `can-raw`, `can-dev` and `vcan` modules are decompressed on the host (busybox
//! `insmod` may not decompress). The initramfs holds static busybox, the static `rmp` and `hil`
//! test binaries, the modules and an `/init` that inserts them in that order, creates `vcan0`,
//! runs the test binary with `RMP_HIL_INSIDE=1`, prints `@@RMP-HIL EXIT code` to the second
//! serial port and powers off. qemu runs with `-no-reboot`; KVM is tried first where `/dev/kvm`
//! opens and falls back to TCG when the guest does not reach `/init` in time (KVM is present but
//! hangs on some hosts); the verdict is cached per host boot.

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use super::report::{self, GuestReport, tail};
use super::{MARK, build, cache_dir, visible};

/// The modules the guest inserts, in this order (each depends on the ones before).
pub const MODULES: [&str; 4] = ["can", "can-raw", "can-dev", "vcan"];

/// How long a KVM boot may take to reach `/init` before KVM is declared broken.
const KVM_PROBE: Duration = Duration::from_secs(20);

/// Why the VM suite could not give verdicts.
#[derive(Debug, Clone)]
pub enum SuiteError {
    /// The environment lacks something (qemu, the kernel package): a skip, with the reason.
    Skip(String),
    /// Something that should work did not (the build, the boot): a failure, with details.
    Fail(String),
}

/// The kernel the guest boots and its CAN modules (decompressed), from the cache.
#[derive(Debug, Clone)]
pub struct Kernel {
    /// The Debian package it came from, e.g. `linux-image-6.1.0-58-amd64`.
    pub package: String,
    /// The bzImage.
    pub vmlinuz: PathBuf,
    /// The uncompressed kernel with a PVH entry note, when it could be extracted: qemu boots it
    /// directly (`-kernel vmlinux`), skipping the firmware and the emulated decompression, which
    /// halves the boot under TCG.
    pub pvh: Option<PathBuf>,
    /// `MODULES`, in insertion order.
    pub modules: Vec<PathBuf>,
}

/// One finished VM run.
#[derive(Debug, Clone)]
pub struct GuestRun {
    /// The parsed results port.
    pub report: GuestReport,
    /// The kernel console (first serial port), for diagnostics.
    pub console: String,
    /// `kvm` or `tcg`.
    pub accel: String,
    /// Wall seconds from qemu start to `/init` starting.
    pub boot_s: Option<f64>,
    /// Wall seconds from qemu start to qemu exit.
    pub total_s: f64,
    /// Wall seconds spent building the static binaries.
    pub build_s: f64,
}

impl GuestRun {
    /// Turns the guest's result for `name` into this (host) test's outcome.
    pub fn verdict(&self, name: &str) {
        let Some(case) = self.report.cases.get(name) else {
            panic!(
                "HIL case {name} did not run in the VM (inner exit code {:?}).\n\
                 --- guest test runner ---\n{}\n--- kernel console (tail) ---\n{}",
                self.report.exit_code,
                tail(&self.report.outside, 40),
                tail(&self.console, 30)
            );
        };
        for (k, v) in &case.metrics {
            visible(&format!("{MARK} METRIC {name} {k}={v}"));
        }
        match case.ok {
            Some(true) => visible(&format!(
                "{MARK} PASS {name} vm:{} {:.1}s in guest",
                self.accel,
                case.elapsed_s.unwrap_or(f64::NAN)
            )),
            Some(false) => panic!(
                "HIL case {name} failed in the VM ({}):\n{}",
                self.accel, case.output
            ),
            None => panic!(
                "HIL case {name} began in the VM but never finished (the guest died or timed out):\n\
                 {}\n--- kernel console (tail) ---\n{}",
                case.output,
                tail(&self.console, 30)
            ),
        }
    }
}

/// Checks what the VM path needs on this host, before any work.
pub fn prerequisites() -> Result<(), String> {
    if std::env::consts::ARCH != "x86_64" {
        return Err(format!(
            "the VM path boots an amd64 kernel, this host is {}",
            std::env::consts::ARCH
        ));
    }
    for tool in ["qemu-system-x86_64", "cpio"] {
        find_in_path(tool).ok_or_else(|| format!("{tool} is not installed"))?;
    }
    busybox()?;
    if cached_kernel().is_none() {
        for tool in ["apt-get", "apt-cache", "dpkg-deb"] {
            find_in_path(tool)
                .ok_or_else(|| format!("{tool} is not installed (needed to fetch the kernel)"))?;
        }
    }
    Ok(())
}

/// Builds, packs and boots the VM once per process; every case reads the same run.
pub fn suite() -> Result<&'static GuestRun, SuiteError> {
    static RUN: OnceLock<Result<GuestRun, SuiteError>> = OnceLock::new();
    RUN.get_or_init(run_suite).as_ref().map_err(Clone::clone)
}

fn run_suite() -> Result<GuestRun, SuiteError> {
    let kernel = kernel()?;
    let started = Instant::now();
    let artifacts = build::static_build(true).map_err(SuiteError::Fail)?;
    let build_s = started.elapsed().as_secs_f64();
    let hil = artifacts
        .hil_tests
        .clone()
        .ok_or_else(|| SuiteError::Fail("no hil test binary".into()))?;
    let vm_dir = build::target_dir().join("vm");
    let initramfs = initramfs(
        &vm_dir,
        &kernel,
        &artifacts.rmp,
        &hil,
        &forwarded_test_args(),
    )
    .map_err(SuiteError::Fail)?;
    let run = boot(&vm_dir, &kernel, &initramfs, build_s)?;
    visible(&format!(
        "{MARK} VM kernel={} accel={} build={:.1}s boot_to_init={} total={:.1}s cases={} exit={:?}",
        kernel.package,
        run.accel,
        run.build_s,
        run.boot_s.map_or("?".into(), |b| format!("{b:.1}s")),
        run.total_s,
        run.report.cases.len(),
        run.report.exit_code
    ));
    Ok(run)
}

/// The outer test binary's filters, forwarded so the guest runs the same selection of cases.
fn forwarded_test_args() -> Vec<String> {
    const WITH_VALUE: [&str; 7] = [
        "--test-threads",
        "--color",
        "--format",
        "--logfile",
        "-Z",
        "--shuffle-seed",
        "--report-time",
    ];
    let mut out = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--skip" {
            if let Some(v) = args.next() {
                out.push(a);
                out.push(v);
            }
        } else if a == "--exact" || a.starts_with("--skip=") {
            out.push(a);
        } else if WITH_VALUE.contains(&a.as_str()) && a != "--report-time" {
            args.next();
        } else if !a.starts_with('-') {
            out.push(a);
        }
    }
    out
}

// ---------------------------------------------------------------- kernel

fn kernel_cache() -> PathBuf {
    cache_dir().join("kernel")
}

fn complete(dir: &Path) -> Option<Kernel> {
    let package = std::fs::read_to_string(dir.join("complete")).ok()?;
    let modules: Vec<PathBuf> = MODULES
        .iter()
        .map(|m| dir.join(format!("{m}.ko")))
        .collect();
    let vmlinuz = dir.join("vmlinuz");
    let pvh = dir.join("vmlinux");
    (vmlinuz.is_file() && modules.iter().all(|m| m.is_file())).then(|| Kernel {
        package: package.trim().to_string(),
        vmlinuz,
        pvh: pvh.is_file().then_some(pvh),
        modules,
    })
}

fn cached_kernel() -> Option<Kernel> {
    let mut found: Vec<(std::time::SystemTime, Kernel)> = std::fs::read_dir(kernel_cache())
        .ok()?
        .filter_map(Result::ok)
        .filter_map(|e| {
            let k = complete(&e.path())?;
            let t = e.metadata().ok()?.modified().ok()?;
            Some((t, k))
        })
        .collect();
    found.sort_by_key(|(t, _)| *t);
    found.pop().map(|(_, k)| k)
}

/// The current kernel package: the `linux-image-*` that `linux-image-amd64` depends on.
fn resolve_kernel_package() -> Result<String, String> {
    let out = Command::new("apt-cache")
        .args(["depends", "linux-image-amd64"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run apt-cache: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .filter_map(|l| l.trim().strip_prefix("Depends:"))
        .map(str::trim)
        .find(|p| p.starts_with("linux-image-"))
        .map(str::to_string)
        .ok_or_else(|| {
            "apt-cache knows no dependency of linux-image-amd64 (apt-get update needed)".to_string()
        })
}

fn kernel() -> Result<Kernel, SuiteError> {
    let package = match resolve_kernel_package() {
        Ok(p) => p,
        Err(why) => {
            return cached_kernel()
                .ok_or_else(|| SuiteError::Skip(format!("cannot name the kernel package: {why}")));
        }
    };
    let dir = kernel_cache().join(&package);
    if let Some(k) = complete(&dir) {
        return Ok(k);
    }
    let _ = std::fs::remove_dir_all(&dir);
    visible(&format!("{MARK} FETCH {package} into {}", dir.display()));
    fetch_kernel(&package, &dir).map_err(|e| match e {
        Fetch::Unavailable(why) => SuiteError::Skip(why),
        Fetch::Broken(why) => SuiteError::Fail(why),
    })?;
    complete(&dir).ok_or_else(|| SuiteError::Fail(format!("{} is incomplete", dir.display())))
}

enum Fetch {
    Unavailable(String),
    Broken(String),
}

fn fetch_kernel(package: &str, dir: &Path) -> Result<(), Fetch> {
    let tmp = kernel_cache().join(format!(".{package}.{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let broken = |what: &str, e: &dyn std::fmt::Display| Fetch::Broken(format!("{what}: {e}"));
    std::fs::create_dir_all(tmp.join("x")).map_err(|e| broken("mkdir", &e))?;
    let result = (|| {
        let out = Command::new("apt-get")
            .args(["download", package])
            .current_dir(&tmp)
            .stdin(Stdio::null())
            .output()
            .map_err(|e| Fetch::Unavailable(format!("cannot run apt-get: {e}")))?;
        if !out.status.success() {
            return Err(Fetch::Unavailable(format!(
                "apt-get download {package} failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            )));
        }
        let deb = std::fs::read_dir(&tmp)
            .map_err(|e| broken("read_dir", &e))?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .find(|p| p.extension().is_some_and(|x| x == "deb"))
            .ok_or_else(|| Fetch::Broken(format!("apt-get download {package} left no .deb")))?;
        run(Command::new("dpkg-deb")
            .arg("-x")
            .arg(&deb)
            .arg(tmp.join("x")))
        .map_err(Fetch::Broken)?;
        let out_dir = tmp.join("out");
        std::fs::create_dir_all(&out_dir).map_err(|e| broken("mkdir", &e))?;
        let boot = tmp.join("x/boot");
        let vmlinuz = std::fs::read_dir(&boot)
            .map_err(|e| broken(&format!("{}", boot.display()), &e))?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .find(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("vmlinuz-"))
            })
            .ok_or_else(|| Fetch::Broken(format!("{package} has no boot/vmlinuz-*")))?;
        std::fs::copy(&vmlinuz, out_dir.join("vmlinuz")).map_err(|e| broken("copy", &e))?;
        if let Err(why) = extract_pvh(&vmlinuz, &out_dir.join("vmlinux")) {
            visible(&format!(
                "{MARK} FETCH no PVH kernel ({why}): booting the bzImage"
            ));
        }
        let mut files = Vec::new();
        for root in ["x/lib/modules", "x/usr/lib/modules"] {
            walk(&tmp.join(root), &mut files);
        }
        for m in MODULES {
            let src = files
                .iter()
                .find(|p| {
                    let n = p.file_name().map(|n| n.to_string_lossy().to_string());
                    n.is_some_and(|n| n == format!("{m}.ko") || n.starts_with(&format!("{m}.ko.")))
                })
                .ok_or_else(|| Fetch::Broken(format!("{package} has no module {m}.ko")))?;
            decompress(src, &out_dir.join(format!("{m}.ko"))).map_err(Fetch::Broken)?;
        }
        std::fs::write(out_dir.join("complete"), package).map_err(|e| broken("write", &e))?;
        let _ = std::fs::remove_dir_all(dir);
        std::fs::rename(&out_dir, dir).map_err(|e| broken("rename", &e))?;
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.filter_map(Result::ok) {
        let p = e.path();
        match e.file_type() {
            Ok(t) if t.is_dir() => walk(&p, out),
            Ok(_) => out.push(p),
            Err(_) => {}
        }
    }
}

/// Copies a module, decompressing `.xz`, `.zst` and `.gz` with the host's tools.
fn decompress(src: &Path, dst: &Path) -> Result<(), String> {
    let ext = src.extension().map(|e| e.to_string_lossy().to_string());
    let tool = match ext.as_deref() {
        Some("ko") => {
            return std::fs::copy(src, dst)
                .map(drop)
                .map_err(|e| format!("copy {}: {e}", src.display()));
        }
        Some("xz") => "xz",
        Some("zst") => "zstd",
        Some("gz") => "gzip",
        other => {
            return Err(format!(
                "{}: unknown module compression {other:?}",
                src.display()
            ));
        }
    };
    let out = Command::new(tool)
        .arg("-dc")
        .arg(src)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run {tool} for {}: {e}", src.display()))?;
    if !out.status.success() {
        return Err(format!(
            "{tool} -dc {}: {}",
            src.display(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    std::fs::write(dst, out.stdout).map_err(|e| format!("write {}: {e}", dst.display()))
}

/// Extracts the uncompressed kernel from a bzImage (the payload after the first xz, zstd or gzip
/// magic, decompressed with the host's tool) and keeps it only if it is an ELF file with the Xen
/// PVH entry note (`XEN_ELFNOTE_PHYS32_ENTRY`) that qemu needs to boot it directly.
fn extract_pvh(bzimage: &Path, out: &Path) -> Result<(), String> {
    let bytes = std::fs::read(bzimage).map_err(|e| e.to_string())?;
    let formats: [(&[u8], &str, &[&str]); 3] = [
        (b"\xfd7zXZ\x00", "xz", &["-dc", "--single-stream"]),
        (b"\x28\xb5\x2f\xfd", "zstd", &["-dcq"]),
        (b"\x1f\x8b\x08", "gzip", &["-dcq"]),
    ];
    for (magic, tool, args) in formats {
        let Some(at) = bytes.windows(magic.len()).position(|w| w == magic) else {
            continue;
        };
        let payload = out.with_extension("payload");
        std::fs::write(&payload, &bytes[at..]).map_err(|e| e.to_string())?;
        let decoded = Command::new(tool)
            .args(args)
            .arg(&payload)
            .stdin(Stdio::null())
            .stderr(Stdio::null())
            .output();
        let _ = std::fs::remove_file(&payload);
        // Trailing bytes after the stream make some tools exit non-zero: judge the output.
        let Ok(decoded) = decoded else { continue };
        if has_pvh_note(&decoded.stdout) {
            return std::fs::write(out, &decoded.stdout).map_err(|e| e.to_string());
        }
    }
    Err("no compressed ELF kernel with a PVH note in the bzImage".into())
}

/// True when a 64-bit little-endian ELF image has a `PT_NOTE` holding the note "Xen", type 18.
fn has_pvh_note(elf: &[u8]) -> bool {
    const PT_NOTE: u32 = 4;
    const XEN_ELFNOTE_PHYS32_ENTRY: u32 = 18;
    if elf.len() < 64 || &elf[..4] != b"\x7fELF" || elf[4] != 2 || elf[5] != 1 {
        return false;
    }
    let u16_at = |o: usize| {
        elf.get(o..o + 2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]) as usize)
    };
    let u32_at = |o: usize| {
        elf.get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let u64_at = |o: usize| {
        elf.get(o..o + 8)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_le_bytes)
            .and_then(|v| usize::try_from(v).ok())
    };
    let (Some(phoff), Some(phentsize), Some(phnum)) = (u64_at(0x20), u16_at(0x36), u16_at(0x38))
    else {
        return false;
    };
    for i in 0..phnum {
        let ph = phoff + i * phentsize;
        if u32_at(ph) != Some(PT_NOTE) {
            continue;
        }
        let (Some(mut at), Some(size)) = (u64_at(ph + 8), u64_at(ph + 32)) else {
            continue;
        };
        let end = at.saturating_add(size).min(elf.len());
        while at + 12 <= end {
            let (Some(namesz), Some(descsz), Some(kind)) =
                (u32_at(at), u32_at(at + 4), u32_at(at + 8))
            else {
                break;
            };
            let name = elf
                .get(at + 12..at + 12 + namesz as usize)
                .unwrap_or_default();
            if kind == XEN_ELFNOTE_PHYS32_ENTRY && name.starts_with(b"Xen") {
                return true;
            }
            let pad = |n: u32| (n as usize).div_ceil(4) * 4;
            at += 12 + pad(namesz) + pad(descsz);
        }
    }
    false
}

// ---------------------------------------------------------------- initramfs

/// The static busybox of `busybox-static` (a dynamic busybox cannot run in the initramfs).
fn busybox() -> Result<PathBuf, String> {
    for p in [
        "/bin/busybox",
        "/usr/bin/busybox",
        "/usr/lib/busybox-static/busybox",
    ] {
        let p = Path::new(p);
        if p.is_file() {
            return match is_static_elf(p) {
                Ok(true) => Ok(p.to_path_buf()),
                Ok(false) => Err(format!(
                    "{} is dynamically linked (install busybox-static)",
                    p.display()
                )),
                Err(e) => Err(format!("{}: {e}", p.display())),
            };
        }
    }
    Err("busybox is not installed (install busybox-static)".into())
}

/// True when the ELF file has no `PT_INTERP` program header (no dynamic loader).
pub fn is_static_elf(path: &Path) -> Result<bool, String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    if bytes.len() < 64 || &bytes[..4] != b"\x7fELF" || bytes[4] != 2 {
        return Err("not a 64-bit ELF file".into());
    }
    let u16_at = |o: usize| u16::from_le_bytes([bytes[o], bytes[o + 1]]) as usize;
    let phoff = u64::from_le_bytes(bytes[0x20..0x28].try_into().map_err(|_| "bad header")?);
    let (phentsize, phnum) = (u16_at(0x36), u16_at(0x38));
    for i in 0..phnum {
        let at = phoff as usize + i * phentsize;
        let Some(word) = bytes.get(at..at + 4) else {
            return Err("truncated program headers".into());
        };
        if u32::from_le_bytes([word[0], word[1], word[2], word[3]]) == 3 {
            return Ok(false);
        }
    }
    Ok(true)
}

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Host variables that change what a case asserts, passed on to the guest's test binary when
/// set on the host (the guest's `/init` otherwise starts the cases with only its own variables).
pub const FORWARDED_ENV: [&str; 1] = ["RMP_HIL_STRICT_TIMING"];

/// `NAME='value' ` for each of [`FORWARDED_ENV`] that `host_env` has, for the guest's command
/// line.
fn forwarded_env(host_env: &dyn Fn(&str) -> Option<String>) -> String {
    FORWARDED_ENV
        .iter()
        .filter_map(|k| host_env(k).map(|v| format!("{k}={} ", shell_quote(&v))))
        .collect()
}

/// The guest's `/init` for `test_args`, with the host's [`FORWARDED_ENV`] variables (looked up
/// with `host_env`: `std::env::var` in [`initramfs`], a table in the tests) on the test
/// binary's command line.
fn guest_init(test_args: &[String], host_env: &dyn Fn(&str) -> Option<String>) -> String {
    init_script(test_args, &forwarded_env(host_env))
}

/// The guest's `/init`: modules, vcan0, the test binary, the exit marker, power-off.
/// `env` is put before the test binary's command (see [`forwarded_env`]).
fn init_script(test_args: &[String], env: &str) -> String {
    let inserts: String = MODULES
        .iter()
        .map(|m| format!("insmod /lib/modules/{m}.ko || fail \"insmod {m}.ko\"\n"))
        .collect();
    let args: Vec<String> = test_args.iter().map(|a| shell_quote(a)).collect();
    format!(
        r#"#!/bin/busybox sh
/bin/busybox mkdir -p /proc /sys /dev /tmp /run
/bin/busybox mount -t devtmpfs dev /dev
exec </dev/null >/dev/console 2>&1
/bin/busybox --install -s /bin
export PATH=/bin HOME=/tmp TMPDIR=/tmp
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t tmpfs tmp /tmp
R=/dev/ttyS1
fail() {{ echo "{MARK} INIT-FAILED $1" > $R; echo "{MARK} EXIT 125" > $R; poweroff -f; }}
echo "{MARK} BOOTED $(cat /proc/uptime)" > $R
{inserts}ip link add dev vcan0 type vcan || fail "ip link add vcan0"
ip link set vcan0 up || fail "ip link set vcan0 up"
ulimit -c 0
echo "{MARK} NPROC $(nproc) $(uname -r)" > $R
{env}RMP_HIL_INSIDE=1 RMP_HIL_BUS=vcan0 RMP_BIN=/bin/rmp RUST_BACKTRACE=1 \
  /bin/hil --nocapture --test-threads=1 {args} > $R 2>&1
echo "{MARK} EXIT $?" > $R
sync
poweroff -f
"#,
        args = args.join(" "),
    )
}

fn initramfs(
    vm_dir: &Path,
    kernel: &Kernel,
    rmp: &Path,
    hil: &Path,
    test_args: &[String],
) -> Result<PathBuf, String> {
    let root = vm_dir.join("root");
    let _ = std::fs::remove_dir_all(&root);
    let io = |what: &Path, e: std::io::Error| format!("{}: {e}", what.display());
    for d in ["bin", "lib/modules", "dev", "proc", "sys", "tmp", "run"] {
        std::fs::create_dir_all(root.join(d)).map_err(|e| io(&root.join(d), e))?;
    }
    let busybox = busybox()?;
    let copies = [
        (busybox.as_path(), root.join("bin/busybox")),
        (rmp, root.join("bin/rmp")),
        (hil, root.join("bin/hil")),
    ];
    for (src, dst) in &copies {
        std::fs::copy(src, dst).map_err(|e| io(src, e))?;
    }
    for (m, src) in MODULES.iter().zip(&kernel.modules) {
        let dst = root.join(format!("lib/modules/{m}.ko"));
        std::fs::copy(src, &dst).map_err(|e| io(src, e))?;
    }
    let init = root.join("init");
    let host_env = |k: &str| std::env::var(k).ok();
    std::fs::write(&init, guest_init(test_args, &host_env)).map_err(|e| io(&init, e))?;
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&init, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| io(&init, e))?;
    let mut files = Vec::new();
    walk(&root, &mut files);
    let mut list: Vec<String> = vec![".".into()];
    for d in [
        "bin",
        "lib",
        "lib/modules",
        "dev",
        "proc",
        "sys",
        "tmp",
        "run",
    ] {
        list.push(d.into());
    }
    for f in files {
        if let Ok(rel) = f.strip_prefix(&root) {
            list.push(rel.to_string_lossy().to_string());
        }
    }
    let cpio = vm_dir.join("initramfs.cpio");
    let out = std::fs::File::create(&cpio).map_err(|e| io(&cpio, e))?;
    let mut child = Command::new("cpio")
        .args(["-o", "-H", "newc", "--quiet"])
        .current_dir(&root)
        .stdin(Stdio::piped())
        .stdout(out)
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot run cpio: {e}"))?;
    if let Some(mut stdin) = child.stdin.take() {
        use std::io::Write;
        stdin
            .write_all((list.join("\n") + "\n").as_bytes())
            .map_err(|e| format!("cpio stdin: {e}"))?;
    }
    let out = child.wait_with_output().map_err(|e| format!("cpio: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "cpio failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(cpio)
}

// ---------------------------------------------------------------- boot

fn boot_id() -> String {
    std::fs::read_to_string("/proc/sys/kernel/random/boot_id")
        .unwrap_or_default()
        .trim()
        .to_string()
}

fn kvm_verdict_file() -> PathBuf {
    cache_dir().join("kvm-verdict")
}

/// The accelerators to try, in order.
fn accelerators() -> Vec<&'static str> {
    match std::env::var("RMP_HIL_ACCEL").as_deref() {
        Ok("kvm") => return vec!["kvm"],
        Ok("tcg") => return vec!["tcg"],
        Ok("tcg-host") => return vec!["tcg-host"],
        _ => {}
    }
    let kvm_opens = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open("/dev/kvm")
        .is_ok();
    let known_broken = std::fs::read_to_string(kvm_verdict_file())
        .is_ok_and(|v| v.trim() == format!("{} broken", boot_id()));
    if kvm_opens && !known_broken {
        vec!["kvm", "tcg"]
    } else {
        vec!["tcg"]
    }
}

fn timeout() -> Duration {
    let s = std::env::var("RMP_HIL_VM_TIMEOUT_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(900);
    Duration::from_secs(s)
}

/// The qemu command for `accel`. Under KVM: up to 2 CPUs on the host's clock. Under TCG
/// ("tcg", the default without KVM): one CPU on an instruction-counted clock (`-icount
/// shift=0,sleep=off`: each guest instruction takes 1 ns of guest time and idle time is skipped),
/// so the guest's timing is its own work and no load on the host reaches it. Session 12
/// measured why: under multi-threaded TCG on the host's clock, 60 s runs of `timing_60s` on an
/// idle host had 0–30 late commands and 1–15 overruns with cycles computing for 5–34 ms while
/// no probe above the runtime stalled (emulation slows the runtime's own code, where a sleeping
/// probe cannot see it), so no check of the runtime's timing could be fair there. icount needs
/// one CPU here (qemu 7.2 hangs bringing up a second). "tcg-host" (`RMP_HIL_ACCEL=tcg-host`)
/// is the old multi-threaded mode on the host's clock.
fn qemu(accel: &str, kernel: &Kernel, initramfs: &Path, console: &Path, results: &Path) -> Command {
    let cpus = std::thread::available_parallelism()
        .map(|n| n.get().min(2))
        .unwrap_or(1);
    let mut cmd = Command::new("qemu-system-x86_64");
    let (cpus, clock) = match accel {
        "kvm" => {
            cmd.args(["-accel", "kvm", "-cpu", "host"]);
            (cpus, "host")
        }
        "tcg-host" => {
            cmd.args(["-accel", "tcg,thread=multi"]);
            (cpus, "host")
        }
        _ => {
            cmd.args([
                "-accel",
                "tcg,thread=single",
                "-icount",
                "shift=0,sleep=off",
            ]);
            (1, super::ICOUNT_CLOCK)
        }
    };
    cmd.args([
        "-nodefaults",
        "-display",
        "none",
        "-no-reboot",
        "-monitor",
        "none",
    ])
    .args(["-m", "1024", "-smp", &cpus.to_string()])
    .arg("-kernel")
    .arg(kernel.pvh.as_ref().unwrap_or(&kernel.vmlinuz))
    .arg("-initrd")
    .arg(initramfs)
    .args([
        "-append",
        &format!(
            "console=ttyS0 quiet panic=-1 oops=panic mitigations=off {}={clock}",
            super::CLOCK_PARAM
        ),
    ])
    .arg("-serial")
    .arg(format!("file:{}", console.display()))
    .arg("-serial")
    .arg(format!("file:{}", results.display()))
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    cmd
}

/// Follows the results file while the guest runs, echoing each case's verdict as it lands.
struct Follower {
    path: PathBuf,
    pos: u64,
    partial: String,
    booted: Option<Instant>,
}

impl Follower {
    fn poll(&mut self) {
        let Ok(mut f) = std::fs::File::open(&self.path) else {
            return;
        };
        if f.seek(SeekFrom::Start(self.pos)).is_err() {
            return;
        }
        let mut buf = String::new();
        let Ok(n) = f.read_to_string(&mut buf) else {
            return;
        };
        self.pos += n as u64;
        self.partial.push_str(&buf);
        while let Some(nl) = self.partial.find('\n') {
            let line: String = self.partial.drain(..=nl).collect();
            if let Some(at) = line.find(MARK) {
                let marker = line[at..].trim_end();
                if marker.contains(" BOOTED ") && self.booted.is_none() {
                    self.booted = Some(Instant::now());
                }
                if marker.contains(" END ") || marker.contains(" INIT-FAILED ") {
                    visible(&format!("{MARK} GUEST {}", &marker[MARK.len() + 1..]));
                }
            }
        }
    }
}

fn kill(child: &mut Child) {
    let _ = child.kill();
    let _ = child.wait();
}

fn boot(
    vm_dir: &Path,
    kernel: &Kernel,
    initramfs: &Path,
    build_s: f64,
) -> Result<GuestRun, SuiteError> {
    let console = vm_dir.join("console.log");
    let results = vm_dir.join("results.log");
    let plan = accelerators();
    for (i, accel) in plan.iter().enumerate() {
        let last = i + 1 == plan.len();
        let _ = std::fs::remove_file(&console);
        let _ = std::fs::write(&results, "");
        let started = Instant::now();
        let mut child = qemu(accel, kernel, initramfs, &console, &results)
            .spawn()
            .map_err(|e| SuiteError::Skip(format!("cannot start qemu-system-x86_64: {e}")))?;
        visible(&format!(
            "{MARK} VM boot accel={accel} initramfs={:.1}MB",
            std::fs::metadata(initramfs).map_or(0.0, |m| m.len() as f64 / 1e6)
        ));
        let mut follower = Follower {
            path: results.clone(),
            pos: 0,
            partial: String::new(),
            booted: None,
        };
        let limit = timeout();
        let status = loop {
            follower.poll();
            match child.try_wait() {
                Ok(Some(status)) => break Some(status),
                Ok(None) => {}
                Err(e) => return Err(SuiteError::Fail(format!("waiting for qemu: {e}"))),
            }
            if !last && follower.booted.is_none() && started.elapsed() > KVM_PROBE {
                kill(&mut child);
                let _ = std::fs::create_dir_all(cache_dir());
                let _ = std::fs::write(kvm_verdict_file(), format!("{} broken\n", boot_id()));
                visible(&format!(
                    "{MARK} VM {accel} did not reach /init in {} s: falling back",
                    KVM_PROBE.as_secs()
                ));
                break None;
            }
            if started.elapsed() > limit {
                kill(&mut child);
                follower.poll();
                let text = std::fs::read_to_string(&results).unwrap_or_default();
                return Err(SuiteError::Fail(format!(
                    "the VM ({accel}) ran over RMP_HIL_VM_TIMEOUT_S={} s\n--- results (tail) ---\n{}\n--- console (tail) ---\n{}",
                    limit.as_secs(),
                    tail(&text, 40),
                    tail(&std::fs::read_to_string(&console).unwrap_or_default(), 20)
                )));
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        let Some(status) = status else { continue };
        follower.poll();
        let total_s = started.elapsed().as_secs_f64();
        let text = std::fs::read_to_string(&results).unwrap_or_default();
        let console_text = std::fs::read_to_string(&console).unwrap_or_default();
        let report = report::parse(&text);
        if report.booted_at_s.is_none() && !last {
            let _ = std::fs::create_dir_all(cache_dir());
            let _ = std::fs::write(kvm_verdict_file(), format!("{} broken\n", boot_id()));
            let out = child
                .wait_with_output()
                .map(|o| String::from_utf8_lossy(&o.stderr).to_string())
                .unwrap_or_default();
            visible(&format!(
                "{MARK} VM {accel} exited ({status}) before /init: falling back ({})",
                out.lines()
                    .find(|l| l.contains("error"))
                    .unwrap_or("")
                    .trim()
            ));
            continue;
        }
        if report.booted_at_s.is_none() {
            let out = child
                .wait_with_output()
                .map(|o| String::from_utf8_lossy(&o.stderr).to_string())
                .unwrap_or_default();
            return Err(SuiteError::Fail(format!(
                "the VM ({accel}) exited ({status}) before /init ran\n--- qemu ---\n{}\n--- console (tail) ---\n{}",
                tail(&out, 20),
                tail(&console_text, 30)
            )));
        }
        return Ok(GuestRun {
            report,
            console: console_text,
            accel: accel.to_string(),
            boot_s: follower.booted.map(|b| (b - started).as_secs_f64()),
            total_s,
            build_s,
        });
    }
    Err(SuiteError::Fail("no accelerator left to try".into()))
}

fn find_in_path(tool: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let mut dirs: Vec<PathBuf> = std::env::split_paths(&path).collect();
    dirs.extend(["/usr/sbin", "/sbin", "/usr/bin", "/bin"].map(PathBuf::from));
    dirs.into_iter().map(|d| d.join(tool)).find(|p| p.is_file())
}

fn run(cmd: &mut Command) -> Result<(), String> {
    let out = cmd
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run {cmd:?}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{cmd:?} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn init_passes_forwarded_variables_to_the_test_binary() {
        let env = format!("{}={} ", FORWARDED_ENV[0], shell_quote("1"));
        let script = init_script(&["timing_60s".into()], &env);
        let line = script
            .lines()
            .find(|l| l.contains("RMP_HIL_INSIDE=1"))
            .expect("the test binary's command line");
        assert!(
            line.starts_with("RMP_HIL_STRICT_TIMING='1' RMP_HIL_INSIDE=1"),
            "{line}"
        );
        assert!(script.contains("/bin/hil --nocapture --test-threads=1 'timing_60s'"));
    }

    /// The command line of the guest's test binary in an `/init`.
    fn test_command(script: &str) -> &str {
        script
            .lines()
            .find(|l| l.contains("RMP_HIL_INSIDE=1"))
            .expect("the test binary's command line")
    }

    /// What the host has set reaches the guest's test binary through `guest_init` (the path
    /// `initramfs` takes): each forwarded variable, quoted, and nothing the host has not set.
    #[test]
    fn guest_init_forwards_the_hosts_variables() {
        let strict = |k: &str| (k == "RMP_HIL_STRICT_TIMING").then(|| "1 x".to_string());
        let script = guest_init(&["timing_60s".into()], &strict);
        let line = test_command(&script);
        assert!(
            line.starts_with("RMP_HIL_STRICT_TIMING='1 x' RMP_HIL_INSIDE=1"),
            "the host's RMP_HIL_STRICT_TIMING did not reach the guest: {line}"
        );
        let unset = |_: &str| None;
        let script = guest_init(&["timing_60s".into()], &unset);
        assert!(
            test_command(&script).starts_with("RMP_HIL_INSIDE=1"),
            "{script}"
        );
        assert!(!script.contains("RMP_HIL_STRICT_TIMING"), "{script}");
        // Every variable the list names is forwarded, not only the first.
        let all = |k: &str| FORWARDED_ENV.contains(&k).then(|| "on".to_string());
        let script = guest_init(&[], &all);
        for k in FORWARDED_ENV {
            assert!(
                test_command(&script).contains(&format!("{k}='on' ")),
                "{k}: {script}"
            );
        }
    }
}
