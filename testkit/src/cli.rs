//! Running a binary the way the CLI tests do.

use std::ffi::OsStr;
use std::process::Command;

/// Runs `program` with `args` and the extra environment `env`: its exit code (−1 when killed
/// by a signal), stdout and stderr.
pub fn run(program: &str, args: &[&str], env: &[(&str, &OsStr)]) -> (i32, String, String) {
    let out = Command::new(program)
        .args(args)
        .envs(env.iter().copied())
        .output()
        .unwrap_or_else(|e| panic!("run {program}: {e}"));
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
