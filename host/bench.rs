//! Benchmarks behind `raywave bench` (see docs/benchmarks.md).

/// Arguments of `raywave bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {}

pub fn run(_args: &BenchArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet written")
}
