//! Live capture, the demo and device listing (being written).

use crate::cli::RunArgs;
use std::path::PathBuf;

pub fn run(_args: &RunArgs) -> anyhow::Result<()> {
    anyhow::bail!("run: not implemented yet")
}

pub fn devices() -> anyhow::Result<()> {
    anyhow::bail!("devices: not implemented yet")
}

pub fn demo(_seconds: Option<f32>, _record: Option<PathBuf>, _take: Option<PathBuf>) -> anyhow::Result<()> {
    anyhow::bail!("demo: not implemented yet")
}
