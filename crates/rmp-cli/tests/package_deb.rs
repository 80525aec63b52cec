//! The Debian package (scripts/package-deb.sh) installed into a scratch root with
//! `dpkg --root`, run from there, checked with `systemd-analyze verify`, and removed cleanly.
//!
//! The package is built around the test's own (debug) `rmp` binary (`--binary`), so the test
//! costs no release build; the script's default builds the release binary. Maintainer scripts run
//! without a chroot (`--force-script-chrootless`: the scratch root has no shell) and see
//! `DPKG_ROOT`, so they only install files; `--force-depends`: the root has no libc6 package.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn ok(what: &str, out: Output) -> String {
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn dpkg(root: &Path, args: &[&str]) -> Output {
    Command::new("dpkg")
        .arg(format!("--root={}", root.display()))
        .args([
            "--force-script-chrootless",
            "--force-depends",
            "--log=/dev/null",
        ])
        .args(args)
        .output()
        .expect("run dpkg")
}

/// Every file and symlink under `root` but dpkg's own database, relative.
fn files(root: &Path) -> Vec<String> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            if rel.starts_with("var/lib/dpkg") {
                continue;
            }
            if e.file_type().unwrap().is_dir() {
                walk(&p, root, out);
            } else {
                out.push(rel);
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out.sort();
    out
}

/// A root with the empty dpkg database dpkg needs.
fn scratch_root(base: &Path) -> PathBuf {
    let root = base.join("root");
    for d in [
        "var/lib/dpkg/info",
        "var/lib/dpkg/updates",
        "var/lib/dpkg/triggers",
    ] {
        std::fs::create_dir_all(root.join(d)).unwrap();
    }
    std::fs::write(root.join("var/lib/dpkg/status"), "").unwrap();
    std::fs::write(root.join("var/lib/dpkg/available"), "").unwrap();
    root
}

#[test]
fn the_deb_installs_runs_verifies_and_removes_cleanly() {
    let base = std::env::temp_dir().join(format!("rmp-deb-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(&base).unwrap();
    let t0 = std::time::Instant::now();
    let built = ok(
        "scripts/package-deb.sh",
        Command::new("bash")
            .arg(workspace().join("scripts/package-deb.sh"))
            .args(["--binary", env!("CARGO_BIN_EXE_rmp"), "--out"])
            .arg(base.join("out"))
            .env("RMP_DEB_COMPRESSION", "gzip")
            .output()
            .unwrap(),
    );
    let deb = PathBuf::from(built.lines().last().unwrap().trim());
    let version = env!("CARGO_PKG_VERSION");
    assert_eq!(
        deb.file_name().unwrap().to_string_lossy(),
        format!("rmp_{version}_amd64.deb")
    );
    let packaged_s = t0.elapsed().as_secs_f64();

    let root = scratch_root(&base);
    ok("dpkg -i", dpkg(&root, &["-i", deb.to_str().unwrap()]));
    let installed = files(&root);
    for f in [
        "usr/bin/rmp",
        "lib/systemd/system/rmp.service",
        "lib/systemd/system/rmp@.service",
        "lib/udev/rules.d/99-segway-rmp.rules",
        "usr/lib/sysusers.d/rmp.conf",
        "etc/rmp/rmp.toml",
        "etc/rmp/rmp.env",
        "usr/share/man/man1/rmp.1.gz",
        "usr/share/man/man1/rmp-run.1.gz",
        "usr/share/man/man1/rmp-doctor.1.gz",
        "usr/share/bash-completion/completions/rmp",
        "usr/share/zsh/vendor-completions/_rmp",
        "usr/share/fish/vendor_completions.d/rmp.fish",
        "usr/share/rmp/foxglove-layout.json",
        "usr/share/rmp/doctor.schema.json",
    ] {
        assert!(
            installed.iter().any(|i| i == f),
            "{f} not installed: {installed:?}"
        );
    }
    let rules = std::fs::read_to_string(root.join("lib/udev/rules.d/99-segway-rmp.rules")).unwrap();
    assert!(rules.contains(r#"ATTR{latency_timer}="1""#) && rules.contains("SYMLINK+=\"rmp\""));
    let conffiles = std::fs::read_to_string(root.join("var/lib/dpkg/info/rmp.conffiles")).unwrap();
    assert_eq!(conffiles, "/etc/rmp/rmp.toml\n/etc/rmp/rmp.env\n");
    assert!(
        std::fs::read_to_string(root.join("usr/share/bash-completion/completions/rmp"))
            .unwrap()
            .contains("doctor")
    );

    // The installed binary runs, on the installed default config.
    let rmp = root.join("usr/bin/rmp");
    let v = ok(
        "rmp --version",
        Command::new(&rmp).arg("--version").output().unwrap(),
    );
    assert_eq!(v.trim(), format!("rmp {version}"));
    let run = ok(
        "rmp run --duration 1 --no-log",
        Command::new(&rmp)
            .args(["run", "--duration", "1", "--no-log", "--config"])
            .arg(root.join("etc/rmp/rmp.toml"))
            .current_dir(&base)
            .output()
            .unwrap(),
    );
    assert!(run.contains("stopped at 1.00 s: duration end"), "{run}");

    // systemd's own checker on the packaged units, in a root of their own: the package's files
    // (ExecStart= and the man pages resolve there) beside a copy of this host's units
    // (multi-user.target, sysinit.target, … that the units' dependencies name). It reports a bad
    // line on stderr and still exits 0, so stderr must be empty.
    let vroot = base.join("verify-root");
    ok(
        "dpkg-deb -x",
        Command::new("dpkg-deb")
            .arg("-x")
            .arg(&deb)
            .arg(&vroot)
            .output()
            .unwrap(),
    );
    let units = vroot.join("lib/systemd/system");
    for e in std::fs::read_dir("/lib/systemd/system")
        .expect("this host's systemd units")
        .flatten()
    {
        let to = units.join(e.file_name());
        if !to.exists() && e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to).unwrap();
        }
    }
    for unit in ["rmp.service", "rmp@left.service"] {
        let out = Command::new("systemd-analyze")
            .arg("verify")
            .arg(format!("--root={}", vroot.display()))
            .arg(unit)
            .env("MANPATH", vroot.join("usr/share/man"))
            .output()
            .expect("run systemd-analyze (scripts/setup.sh installs systemd)");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && err.trim().is_empty(),
            "systemd-analyze verify {unit}: {} {err}",
            out.status
        );
    }

    // Removal leaves only the conffiles (policy); purge leaves nothing.
    ok("dpkg -r", dpkg(&root, &["-r", "rmp"]));
    assert_eq!(files(&root), vec!["etc/rmp/rmp.env", "etc/rmp/rmp.toml"]);
    ok("dpkg --purge", dpkg(&root, &["--purge", "rmp"]));
    assert_eq!(files(&root), Vec::<String>::new());
    eprintln!(
        "package built in {packaged_s:.1} s ({} KiB), installed, run, verified and purged in {:.1} s in all",
        std::fs::metadata(&deb).unwrap().len() / 1024,
        t0.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&base);
}
