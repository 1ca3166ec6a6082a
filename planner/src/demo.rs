use std::path::Path;
use std::process::ExitCode;

use anyhow::Result;

pub fn run(_out: &Path, _json: bool) -> Result<ExitCode> {
    anyhow::bail!("demo is not built yet")
}
