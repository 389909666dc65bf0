//! Shared helpers of the voxelize tests: finding fetched assets.
#![allow(dead_code)]

use std::path::PathBuf;

/// The fetched asset, or `None` with a clear skip message. Under `CI` a missing asset
/// fails the test: CI must test the real models (run `scripts/fetch-assets`).
pub fn asset(name: &str) -> Option<PathBuf> {
    match esvo::voxelize::assets::path(name) {
        Some(p) => Some(p),
        None if esvo::voxelize::assets::required() => {
            panic!(
                "asset {name} not found under {:?} and CI is set: run scripts/fetch-assets",
                esvo::voxelize::assets::dir()
            )
        }
        None => {
            eprintln!(
                "SKIPPED: asset {name} not found under {:?} (run scripts/fetch-assets; with CI set this fails)",
                esvo::voxelize::assets::dir()
            );
            None
        }
    }
}
