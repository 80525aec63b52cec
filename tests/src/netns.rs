//! A private network namespace per test, for tests whose traffic must stay on this machine.
//!
//! DDS discovery multicasts. A DDS test on the host's network would send it out of every
//! interface the machine has; the project's network rule forbids that (traffic may only go to
//! addresses on this machine). So each DDS test makes a namespace of its own with [`Netns::new`]
//! and starts every process it needs (`rmp`, the Cyclone DDS peer) through [`Netns::command`]:
//! they, and every child they start, live in a namespace whose only interface is a loopback with
//! multicast on and a route for 224.0.0.0/4 — nothing there can reach the real interfaces.
//!
//! How: a holder process made with `unshare -n` sets up the loopback (`ip link set lo up`,
//! `ip link set lo multicast on`, `ip route add 224.0.0.0/4 dev lo`) and then waits on its stdin.
//! Commands join its namespace with `setns(2)` between fork and exec. The holder ends when the
//! [`Netns`] is dropped, or when the test process dies (its stdin pipe closes); the namespace
//! itself ends with the last process in it.
//!
//! Making a network namespace needs CAP_SYS_ADMIN (root; CI runs as root). Without it
//! [`Netns::new`] returns an error that says so — there is no fallback to the host's network
//! and no skip.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};

/// The holder's script: set up the loopback, say so, then wait for stdin's end.
const HOLDER: &str = "set -e
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
echo ready
exec cat >/dev/null";

/// A private network namespace, alive while this value is (see the module documentation).
pub struct Netns {
    holder: Child,
    /// The holder's stdin: closing it (drop) ends the holder.
    stdin: Option<ChildStdin>,
    /// `/proc/<holder>/ns/net`, opened while the holder runs; commands `setns` into it.
    ns: File,
}

impl Netns {
    /// Makes the namespace and waits until its loopback is set up.
    ///
    /// Errors say what failed and how to fix it: not root (`unshare -n` needs CAP_SYS_ADMIN),
    /// `unshare` or `ip` missing, or a set-up step refused.
    pub fn new() -> Result<Self, String> {
        // SAFETY: geteuid has no preconditions.
        let euid = unsafe { libc::geteuid() };
        if euid != 0 {
            return Err(format!(
                "netns: a private network namespace needs root (CAP_SYS_ADMIN for `unshare -n`), \
                 and this test runs as uid {euid}; the DDS tests must not run on the host's \
                 network, so they do not run without it — run them as root (CI does)"
            ));
        }
        let mut holder = Command::new("unshare")
            .args(["-n", "sh", "-c", HOLDER])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("netns: cannot start `unshare -n` (util-linux): {e}"))?;
        let stdin = holder.stdin.take();
        let mut out = BufReader::new(holder.stdout.take().expect("piped stdout"));
        let mut line = String::new();
        let ready = out.read_line(&mut line).is_ok() && line.trim() == "ready";
        if !ready {
            let mut err = String::new();
            if let Some(mut e) = holder.stderr.take() {
                let _ = e.read_to_string(&mut err);
            }
            let status = holder.wait().map(|s| s.to_string()).unwrap_or_default();
            return Err(format!(
                "netns: setting up the namespace failed ({status}): {}",
                err.trim()
            ));
        }
        let path = PathBuf::from(format!("/proc/{}/ns/net", holder.id()));
        let ns = File::open(&path).map_err(|e| format!("netns: open {}: {e}", path.display()))?;
        let this = Self { holder, stdin, ns };
        // The namespace must be a new one, not the host's.
        let host = std::fs::metadata("/proc/self/ns/net").map_err(|e| format!("netns: {e}"))?;
        let mine = this.ns.metadata().map_err(|e| format!("netns: {e}"))?;
        if std::os::unix::fs::MetadataExt::ino(&host) == std::os::unix::fs::MetadataExt::ino(&mine)
        {
            return Err("netns: `unshare -n` left the holder in the host's namespace".into());
        }
        Ok(this)
    }

    /// A command that runs (with all its children) inside this namespace.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut cmd = Command::new(program);
        let fd = self.ns.as_raw_fd();
        // SAFETY: between fork and exec only setns(2), an async-signal-safe system call, runs;
        // `fd` stays open in the parent (and so in the child) for as long as `self` lives,
        // which covers the spawn that runs this closure.
        unsafe {
            cmd.pre_exec(move || {
                if libc::setns(fd, libc::CLONE_NEWNET) == 0 {
                    Ok(())
                } else {
                    Err(std::io::Error::last_os_error())
                }
            });
        }
        cmd
    }

    /// The inode of the namespace (as `/proc/PID/ns/net` shows it): a process is in this
    /// namespace when its `/proc/PID/ns/net` has the same inode.
    pub fn inode(&self) -> u64 {
        std::os::unix::fs::MetadataExt::ino(&self.ns.metadata().expect("namespace file"))
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        self.stdin.take();
        let _ = self.holder.kill();
        let _ = self.holder.wait();
    }
}
