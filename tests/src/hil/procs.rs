//! The processes a HIL test starts (`rmp sim`, `rmp run`): spawned with their output in files,
//! signalled, waited for with a bound, and never left behind (killed on drop).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use super::report::tail;

/// A child process with its stdout and stderr captured to `<dir>/<name>.out|.err`.
pub struct Proc {
    name: String,
    child: Child,
    out: PathBuf,
    err: PathBuf,
    started: Instant,
    status: Option<ExitStatus>,
}

impl Proc {
    /// Starts `program args…` with stdin closed and output to files in `dir`.
    pub fn spawn(dir: &Path, name: &str, program: &Path, args: &[String]) -> Proc {
        let out = dir.join(format!("{name}.out"));
        let err = dir.join(format!("{name}.err"));
        let open = |p: &Path| {
            File::create(p).unwrap_or_else(|e| panic!("cannot create {}: {e}", p.display()))
        };
        let child = Command::new(program)
            .args(args)
            .current_dir(dir)
            .stdin(Stdio::null())
            .stdout(open(&out))
            .stderr(open(&err))
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {} ({name}): {e}", program.display()));
        Proc {
            name: name.to_string(),
            child,
            out,
            err,
            started: Instant::now(),
            status: None,
        }
    }

    /// The process id.
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// When the process was started.
    pub fn started(&self) -> Instant {
        self.started
    }

    /// Sends `signal` (e.g. `libc::SIGINT`).
    pub fn signal(&self, signal: i32) {
        if self.status.is_none() {
            // SAFETY: kill(2) on our own child's pid; no memory is involved.
            unsafe {
                libc::kill(self.pid(), signal);
            }
        }
    }

    /// True while the process runs.
    pub fn running(&mut self) -> bool {
        self.poll().is_none()
    }

    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    /// Waits up to `limit` for the process to exit.
    pub fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let until = Instant::now() + limit;
        loop {
            if let Some(s) = self.poll() {
                return Some(s);
            }
            if Instant::now() >= until {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits up to `limit` for a clean exit (status 0), panicking with the output otherwise.
    pub fn expect_success(&mut self, limit: Duration) {
        match self.wait_for(limit) {
            Some(s) if s.success() => {}
            Some(s) => panic!("{} exited with {s}\n{}", self.name, self.output()),
            None => panic!(
                "{} still running after {:.1} s\n{}",
                self.name,
                limit.as_secs_f64(),
                self.output()
            ),
        }
    }

    /// SIGKILLs the process and reaps it.
    pub fn kill(&mut self) {
        if self.poll().is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }

    /// The captured stdout.
    pub fn stdout(&self) -> String {
        std::fs::read_to_string(&self.out).unwrap_or_default()
    }

    /// The captured stderr.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.err).unwrap_or_default()
    }

    /// The tails of stdout and stderr, labelled, for failure messages.
    pub fn output(&self) -> String {
        format!(
            "--- {name} stdout (tail) ---\n{}\n--- {name} stderr (tail) ---\n{}",
            tail(&self.stdout(), 30),
            tail(&self.stderr(), 30),
            name = self.name
        )
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}
