//! `esvo doctor` (in progress).

#[derive(clap::Args, Debug)]
pub struct DoctorArgs {}

#[allow(unused)]
pub fn run(_args: &DoctorArgs, _global: &super::Global) -> anyhow::Result<()> {
    anyhow::bail!("`esvo doctor` is not available yet")
}
