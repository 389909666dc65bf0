//! `esvo info` (in progress).

#[derive(clap::Args, Debug)]
pub struct InfoArgs {}

#[allow(unused)]
pub fn run(_args: &InfoArgs) -> anyhow::Result<()> {
    anyhow::bail!("`esvo info` is not available yet")
}
