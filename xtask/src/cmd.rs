//! Running commands, with the command line echoed and failures named.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// Why a task failed.
#[derive(Debug)]
pub enum Error {
    /// Bad arguments to xtask.
    Usage(String),
    /// A command could not start or exited non-zero.
    Command(String),
    /// A check failed.
    Check(String),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Usage(s) | Error::Command(s) | Error::Check(s) => f.write_str(s),
        }
    }
}

/// The result of a task.
pub type Result<T = ()> = std::result::Result<T, Error>;

/// The repository root (the parent of `xtask/`).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the repository")
        .to_path_buf()
}

/// `cargo`, as the one running us.
pub fn cargo() -> Command {
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(root());
    c
}

/// `cargo run -q --release -p PACKAGE --bin BIN --`: a workspace binary, arguments to follow.
pub fn release_bin(package: &str, bin: &str) -> Command {
    let mut c = cargo();
    c.args(["run", "-q", "--release", "-p", package, "--bin", bin, "--"]);
    c
}

/// Builds a workspace binary with cargo's progress shown, after a line saying what is being
/// built and why (the `cargo run -q` that follows would otherwise sit silent while it compiles).
pub fn build_bin(package: &str, bin: &str, release: bool, why: &str) -> Result {
    eprintln!(
        "building {bin} ({package}, {}): {why}",
        if release { "release" } else { "dev" }
    );
    let mut c = cargo();
    c.args(["build", "-p", package, "--bin", bin]);
    if release {
        c.arg("--release");
    }
    run(&mut c)
}

fn describe(c: &Command) -> String {
    let mut s = c.get_program().to_string_lossy().into_owned();
    for a in c.get_args() {
        s.push(' ');
        s.push_str(&a.to_string_lossy());
    }
    s
}

/// Runs `c` with inherited output; fails if it exits non-zero.
pub fn run(c: &mut Command) -> Result {
    let what = describe(c);
    eprintln!("$ {what}");
    let status = c
        .status()
        .map_err(|e| Error::Command(format!("cannot start `{what}`: {e}")))?;
    if status.success() {
        Ok(())
    } else {
        Err(Error::Command(format!("`{what}` failed with {status}")))
    }
}

/// Runs `c` capturing stdout (stderr inherited); fails if it exits non-zero, showing stdout.
pub fn output(c: &mut Command) -> Result<String> {
    let what = describe(c);
    match output_with_status(c)? {
        (Some(0), stdout) => Ok(stdout),
        (status, stdout) => Err(Error::Command(format!(
            "`{what}` failed with {}; its output:\n{stdout}",
            status.map_or("a signal".to_owned(), |code| format!("exit status {code}"))
        ))),
    }
}

/// Runs `c` and returns its exit status (`None` when a signal ended it) and stdout, whatever
/// the status; an error only when it cannot start.
pub fn output_with_status(c: &mut Command) -> Result<(Option<i32>, String)> {
    let what = describe(c);
    eprintln!("$ {what}");
    let out: Output = c
        .stderr(Stdio::inherit())
        .output()
        .map_err(|e| Error::Command(format!("cannot start `{what}`: {e}")))?;
    Ok((
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    ))
}

/// True when `program` is on PATH.
pub fn have(program: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// Runs `c`, echoing its stdout line by line, and returns the passed and failed counts summed
/// over every `test result:` line (cargo test's per-binary summaries).
pub fn run_counting_tests(c: &mut Command) -> Result<(usize, usize)> {
    use std::io::{BufRead, BufReader};
    let what = describe(c);
    eprintln!("$ {what}");
    let mut child = c
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| Error::Command(format!("cannot start `{what}`: {e}")))?;
    let (mut passed, mut failed) = (0, 0);
    if let Some(out) = child.stdout.take() {
        for line in BufReader::new(out).lines().map_while(std::result::Result::ok) {
            println!("{line}");
            if let Some(rest) = line.strip_prefix("test result: ") {
                // "ok. 3 passed; 0 failed; 0 ignored; …": the number before each word.
                let count = |word: &str| {
                    rest.split(';')
                        .find_map(|part| {
                            let mut tokens = part.split_whitespace().rev();
                            (tokens.next() == Some(word))
                                .then(|| tokens.next()?.parse::<usize>().ok())
                                .flatten()
                        })
                        .unwrap_or(0)
                };
                passed += count("passed");
                failed += count("failed");
            }
        }
    }
    let status = child
        .wait()
        .map_err(|e| Error::Command(format!("`{what}`: {e}")))?;
    if status.success() {
        Ok((passed, failed))
    } else {
        Err(Error::Command(format!(
            "`{what}` failed with {status} ({passed} passed, {failed} failed)"
        )))
    }
}
