//! Where the third-party models fetched by `scripts/fetch-assets` live.
//!
//! `${ESVO_ASSETS}` or, when unset, `$HOME/.cache/esvo-assets`: outside the repository,
//! so none of them is ever committed.

use std::path::PathBuf;

/// The asset folder (it may not exist).
pub fn dir() -> Option<PathBuf> {
    match std::env::var_os("ESVO_ASSETS") {
        Some(d) if !d.is_empty() => Some(PathBuf::from(d)),
        _ => std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/esvo-assets")),
    }
}

/// The path of a fetched asset, relative to the asset folder, when it exists.
pub fn path(name: &str) -> Option<PathBuf> {
    dir().map(|d| d.join(name)).filter(|p| p.exists())
}

/// Is this a CI run, where a missing asset is a failure rather than a skip?
pub fn required() -> bool {
    std::env::var("CI").map(|v| !v.is_empty() && v != "0" && v != "false").unwrap_or(false)
}
