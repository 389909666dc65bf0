//! `esvo cast` (in progress).

#[derive(clap::Args, Debug)]
pub struct CastArgs {}

#[allow(unused)]
pub fn run(_args: &CastArgs, _global: &super::Global) -> anyhow::Result<()> {
    anyhow::bail!("`esvo cast` is not available yet")
}
