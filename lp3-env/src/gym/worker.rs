//! One Python worker process and its pipe: spawn, the hello, framed replies read with a
//! deadline (`poll` on the pipe, so that a step can time out without a reader thread's wake-up
//! per message), and kill.

use super::{Fault, FaultKind, GymError, GymOptions, WorkerSpec};
use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

/// The worker's source, run with `python -u -c`.
const SOURCE: &str = include_str!("../../python/lp3_gym_worker.py");

/// How long building the environments and the probe may take.
const HELLO_TIMEOUT: Duration = Duration::from_secs(300);

/// A running worker.
pub(super) struct Worker {
    child: Child,
    stdin: ChildStdin,
    stdout: ChildStdout,
    timeout: Duration,
}

/// Why a read ended early.
enum ReadEnd {
    Closed,
    Timeout,
}

/// A worker's error frame.
#[derive(serde::Deserialize)]
struct ErrorFrame {
    env: Option<usize>,
    kind: String,
    message: String,
    traceback: String,
}

/// Fills `buf` from `out` before `deadline`.
fn read_by(out: &mut ChildStdout, buf: &mut [u8], deadline: Instant) -> Result<(), ReadEnd> {
    let mut filled = 0;
    while filled < buf.len() {
        let left = deadline.saturating_duration_since(Instant::now());
        let mut fd = libc::pollfd {
            fd: out.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = left.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd for the duration of the call.
        let ready = unsafe { libc::poll(&mut fd, 1, ms) };
        if ready == 0 {
            return Err(ReadEnd::Timeout);
        }
        if ready < 0 {
            if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(ReadEnd::Closed);
        }
        match out.read(&mut buf[filled..]) {
            Ok(0) => return Err(ReadEnd::Closed),
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => return Err(ReadEnd::Closed),
        }
    }
    Ok(())
}

impl Worker {
    /// Starts a worker for `envs` environments of `id` and reads its spec.
    pub(super) fn spawn(
        id: &str,
        options: &GymOptions,
        envs: usize,
        objectives: Option<&[String]>,
    ) -> Result<(Worker, WorkerSpec), GymError> {
        let python = options.python();
        let settings = serde_json::json!({
            "id": id,
            "kwargs": options.kwargs_json(),
            "envs": envs,
            "objectives": objectives,
            "seed": options.probe_seed,
            "probe_steps": options.probe_steps,
            "reward_bounds": options.reward_bounds.iter().map(|(k, v)| (k.clone(), [v.0, v.1])).collect::<std::collections::BTreeMap<_, _>>(),
        });
        let mut child = Command::new(&python)
            .args(["-u", "-c", SOURCE])
            .arg(settings.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            // Its own process group: a terminal's Ctrl-C (SIGINT to the foreground group) or a
            // `timeout` reaches lp3, which checkpoints and then ends its workers, instead of
            // killing the workers under a run that is stopping. A worker whose lp3 is gone ends
            // at its pipe's end of file.
            .process_group(0)
            .spawn()
            .map_err(|source| GymError::Spawn {
                python: python.clone(),
                source,
            })?;
        let stdin = child.stdin.take().expect("piped above");
        let stdout = child.stdout.take().expect("piped above");
        let mut worker = Worker {
            child,
            stdin,
            stdout,
            timeout: Duration::from_secs_f64(options.step_timeout_s),
        };
        let spec = match worker.receive(HELLO_TIMEOUT) {
            Ok((b'H', body)) => {
                serde_json::from_slice::<WorkerSpec>(&body).map_err(|e| GymError::Protocol {
                    detail: format!("the worker's spec does not parse: {e}"),
                })?
            }
            Ok((tag, _)) => {
                return Err(GymError::Protocol {
                    detail: format!("expected the spec, got frame {:?}", tag as char),
                })
            }
            Err(fault) => {
                return Err(match fault.kind {
                    FaultKind::Refused => GymError::Refused {
                        reason: fault.message,
                    },
                    _ => GymError::Make { fault },
                })
            }
        };
        Ok((worker, spec))
    }

    /// Reads the next frame; an error frame, a closed pipe or a timeout is a [`Fault`].
    fn receive(&mut self, timeout: Duration) -> Result<(u8, Vec<u8>), Fault> {
        let deadline = Instant::now() + timeout;
        let mut head = [0u8; 5];
        let mut body = Vec::new();
        let read = read_by(&mut self.stdout, &mut head, deadline).and_then(|()| {
            body.resize(
                u32::from_le_bytes([head[1], head[2], head[3], head[4]]) as usize,
                0,
            );
            read_by(&mut self.stdout, &mut body, deadline)
        });
        match read {
            Ok(()) if head[0] == b'E' => {
                let e: ErrorFrame = serde_json::from_slice(&body).map_err(|e| Fault {
                    env: None,
                    kind: FaultKind::Protocol,
                    message: format!("an error frame that does not parse: {e}"),
                    traceback: String::new(),
                })?;
                let _ = self.child.wait();
                Err(Fault {
                    env: e.env,
                    kind: FaultKind::from_worker(&e.kind),
                    message: e.message,
                    traceback: e.traceback,
                })
            }
            Ok(()) => Ok((head[0], body)),
            Err(ReadEnd::Closed) => {
                let status = self
                    .child
                    .wait()
                    .map(|s| s.to_string())
                    .unwrap_or_else(|e| e.to_string());
                Err(Fault {
                    env: None,
                    kind: FaultKind::Died,
                    message: format!("the worker process ended ({status})"),
                    traceback: String::new(),
                })
            }
            Err(ReadEnd::Timeout) => {
                self.kill();
                Err(Fault {
                    env: None,
                    kind: FaultKind::Hung,
                    message: format!("no reply within {:.1} s", timeout.as_secs_f64()),
                    traceback: String::new(),
                })
            }
        }
    }

    fn send(&mut self, message: &[u8]) -> Result<(), Fault> {
        if let Err(e) = self.stdin.write_all(message) {
            // A closed pipe means the process ended: say how, as a read would.
            let status = self
                .child
                .wait()
                .map(|s| s.to_string())
                .unwrap_or_else(|e| e.to_string());
            return Err(Fault {
                env: None,
                kind: FaultKind::Died,
                message: format!("the worker process ended ({status}); cannot write to it ({e})"),
                traceback: String::new(),
            });
        }
        Ok(())
    }

    /// The reply to `message`, checked to be `tag` with `len` bytes.
    pub(super) fn request(&mut self, message: &[u8], tag: u8, len: usize) -> Result<Vec<u8>, Fault> {
        self.send(message)?;
        let (got, body) = self.receive(self.timeout)?;
        if got != tag || body.len() != len {
            self.kill();
            return Err(Fault {
                env: None,
                kind: FaultKind::Protocol,
                message: format!(
                    "expected frame {:?} of {len} bytes, got {:?} of {}",
                    tag as char,
                    got as char,
                    body.len()
                ),
                traceback: String::new(),
            });
        }
        Ok(body)
    }

    /// Ends the process at once.
    pub(super) fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// The worker's process id (for tests that kill it).
    pub(super) fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.stdin.write_all(b"Q");
        let _ = self.stdin.flush();
        // A worker that does not quit promptly is killed.
        for _ in 0..50 {
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.kill();
    }
}
