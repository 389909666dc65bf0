//! `esvo build` (in progress).

#[derive(clap::Args, Debug)]
pub struct BuildArgs {}

#[allow(unused)]
pub fn run(_args: &BuildArgs) -> anyhow::Result<()> {
    anyhow::bail!("`esvo build` is not available yet")
}
