//! [`ChildGuard`]: a child process that is stopped when the guard goes, even on a panic; and
//! [`free_port`] for the endpoint it listens on.
//!
//! Used by the demo, the load-test harness and the multi-process tests: a child is asked to stop
//! with SIGTERM (so it releases its shared memory), and killed if it has not exited within a
//! grace period.

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A loopback TCP port that was free a moment ago: where a server started for a demo, a load
/// test or a test listens.
///
/// # Errors
/// When no socket can be bound on 127.0.0.1.
pub fn free_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// How long a child gets to exit after SIGTERM before it is killed.
pub const GRACE: Duration = Duration::from_secs(5);

/// A running child process with its stdout read line by line on a thread.
pub struct ChildGuard {
    name: String,
    child: Option<Child>,
    lines: mpsc::Receiver<String>,
}

impl ChildGuard {
    /// Starts `command` with stdout piped (stderr inherited).
    ///
    /// # Errors
    /// The I/O error when the program cannot be started.
    pub fn spawn(name: &str, mut command: Command) -> std::io::Result<Self> {
        let mut child = command.stdout(Stdio::piped()).stdin(Stdio::null()).spawn()?;
        let (tx, lines) = mpsc::channel();
        let stdout: Option<ChildStdout> = child.stdout.take();
        if let Some(stdout) = stdout {
            std::thread::spawn(move || {
                for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        Ok(Self { name: name.to_owned(), child: Some(child), lines })
    }

    /// The next line the child printed, waiting up to `timeout`; `None` on timeout or when the
    /// child closed its stdout.
    pub fn next_line(&self, timeout: Duration) -> Option<String> {
        self.lines.recv_timeout(timeout).ok()
    }

    /// Waits up to `timeout` for a line satisfying `pred`, returning it; lines before it are
    /// skipped.
    pub fn wait_for_line(&self, timeout: Duration, pred: impl Fn(&str) -> bool) -> Option<String> {
        let deadline = Instant::now() + timeout;
        while let Some(line) = self.next_line(deadline.saturating_duration_since(Instant::now())) {
            if pred(&line) {
                return Some(line);
            }
        }
        None
    }

    /// Every line printed so far and until the child closes its stdout (or `timeout` passes).
    pub fn collect_lines(&self, timeout: Duration) -> Vec<String> {
        let deadline = Instant::now() + timeout;
        let mut lines = Vec::new();
        while let Some(line) = self.next_line(deadline.saturating_duration_since(Instant::now())) {
            lines.push(line);
        }
        lines
    }

    /// The child's process id.
    pub fn id(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// Waits up to `timeout` for the child to exit by itself.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let child = self.child.as_mut()?;
        let deadline = Instant::now() + timeout;
        loop {
            match child.try_wait() {
                Ok(Some(status)) => {
                    self.child = None;
                    return Some(status);
                }
                Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                _ => return None,
            }
        }
    }

    /// Sends `signal` (`libc::SIGTERM`, `SIGKILL`, `SIGSTOP`, ...) to the child; `false` when it
    /// has already been reaped or the signal could not be sent.
    pub fn signal(&self, signal: libc::c_int) -> bool {
        let Some(pid) = self.id() else { return false };
        // SAFETY: kill(2) has no memory effects; the pid is our own unreaped child, so it cannot
        // have been reused by another process.
        unsafe { libc::kill(pid as libc::pid_t, signal) == 0 }
    }

    /// Sends SIGTERM and waits up to [`GRACE`] for the exit; kills the child after that. Returns
    /// the exit status when the child exited by itself.
    pub fn stop(&mut self) -> Option<ExitStatus> {
        if !self.signal(libc::SIGTERM) {
            return None;
        }
        if let Some(status) = self.wait_timeout(GRACE) {
            return Some(status);
        }
        tracing::warn!(child = %self.name, "did not stop after SIGTERM; killing it");
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
        None
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.stop();
    }
}
