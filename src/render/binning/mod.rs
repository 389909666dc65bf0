//! Ray binning before a trace dispatch: reorder the rays so that each subgroup traces rays
//! of similar direction (and origin), then put the hits back in the original ray order.
//!
//! Modes ([`BinningMode`]): `none`; `octant` (3-bit direction sign key); `direction`
//! (octahedral direction bins, `dir_res` per side); `sort` (direction bin above an origin
//! Morton code, a full GPU radix sort); `tile` (inside each screen tile of
//! [`BIN_TILE_RAYS`] rays, a stable sort by direction bin in shared memory); `fused` (the
//! `tile` order written by the ray generator itself: its workgroup sorts its own rays before
//! writing them, so there is no key pass, no gather, and the trace's `unbin` variant writes
//! each hit straight to its original ray; where rays do not come from a binning generator
//! it runs the `tile` stages, which give the same order).
//!
//! GPU stages (`glsl/bin_*.comp`): key → (histogram → prefix sum → scatter) per 8-bit
//! radix digit, or key → tile sort; then the rays are gathered into sorted order
//! (`bin_permute`) and, after the trace, the hits scattered back (`bin_permute.scatter`).
//! Each integer stage has a CPU twin ([`cpu`]: [`ray_key`], [`histogram`],
//! [`exclusive_scan`], [`scatter`], [`tile_permutation`]) that agrees bit for bit with its
//! GPU recording ([`gpu`]: [`Binner`]).

pub mod cpu;
pub mod gpu;

pub use cpu::*;
pub use gpu::*;

use super::error::{RenderError, RenderResult};
use crate::constants::{
    BIN_MAX_DIR_RES, BIN_MODE_DIRECTION, BIN_MODE_NONE, BIN_MODE_OCTANT, BIN_MODE_SORT, BIN_MODE_TILE,
    BIN_MORTON_BITS, RADIX_BITS,
};
use std::fmt;
use std::str::FromStr;

// `fused` sorts inside each generator workgroup; its CPU twin is the tile sort.
const _: () = assert!(crate::constants::BIN_TILE_RAYS == crate::constants::WORKGROUP_SIZE);

/// How rays are reordered before a trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BinningMode {
    /// Rays in the order they were generated.
    None,
    /// By the octant of the direction (3-bit sign key).
    Octant,
    /// By octahedral direction bin (`dir_res` per side).
    Direction,
    /// By direction bin, then origin Morton code (a full GPU radix sort).
    Sort,
    /// Inside each screen tile, stably by direction bin.
    Tile,
    /// The `tile` order, written by the ray generator (no separate binning stages).
    Fused,
}

impl BinningMode {
    /// Every mode, `None` first.
    pub const ALL: [BinningMode; 6] = [
        BinningMode::None,
        BinningMode::Octant,
        BinningMode::Direction,
        BinningMode::Sort,
        BinningMode::Tile,
        BinningMode::Fused,
    ];

    /// The mode's name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            BinningMode::None => "none",
            BinningMode::Octant => "octant",
            BinningMode::Direction => "direction",
            BinningMode::Sort => "sort",
            BinningMode::Tile => "tile",
            BinningMode::Fused => "fused",
        }
    }

    /// The `mode` push constant of `bin_key.comp`.
    fn code(self) -> u32 {
        match self {
            BinningMode::None => BIN_MODE_NONE,
            BinningMode::Octant => BIN_MODE_OCTANT,
            BinningMode::Direction => BIN_MODE_DIRECTION,
            BinningMode::Sort => BIN_MODE_SORT,
            BinningMode::Tile | BinningMode::Fused => BIN_MODE_TILE,
        }
    }
}

impl fmt::Display for BinningMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for BinningMode {
    type Err = RenderError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        BinningMode::ALL.into_iter().find(|m| m.name() == s.trim()).ok_or_else(|| {
            RenderError::InvalidArgument(format!(
                "binning mode `{s}`: expected one of none, octant, direction, sort, tile, fused"
            ))
        })
    }
}

/// A binning mode with its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BinningConfig {
    /// The mode.
    pub mode: BinningMode,
    /// Octahedral direction bins per side (power of two, 1..=[`BIN_MAX_DIR_RES`]).
    pub dir_res: u32,
}

impl BinningConfig {
    /// A configuration; `dir_res` must be a power of two in `1..=BIN_MAX_DIR_RES`.
    pub fn new(mode: BinningMode, dir_res: u32) -> RenderResult<Self> {
        if !dir_res.is_power_of_two() || dir_res > BIN_MAX_DIR_RES {
            return Err(RenderError::InvalidArgument(format!(
                "direction resolution {dir_res}: expected a power of two up to {BIN_MAX_DIR_RES}"
            )));
        }
        Ok(BinningConfig { mode, dir_res })
    }

    /// Bits of the key, the top value (all ones) reserved for empty rays.
    pub fn key_bits(&self) -> u32 {
        let dir_bits = 2 * self.dir_res.trailing_zeros();
        1 + match self.mode {
            BinningMode::None => 0,
            BinningMode::Octant => 3,
            BinningMode::Direction | BinningMode::Tile | BinningMode::Fused => dir_bits,
            BinningMode::Sort => dir_bits + 3 * BIN_MORTON_BITS,
        }
    }

    /// Digit bins of radix pass `pass`: 2^(bits left), at most [`RADIX_BINS`](crate::constants::RADIX_BINS).
    pub fn pass_bins(&self, pass: u32) -> u32 {
        1 << self.key_bits().saturating_sub(pass * RADIX_BITS).min(RADIX_BITS)
    }

    /// Whether the permutation is the stable sort inside each tile of [`BIN_TILE_RAYS`]
    /// rays ([`tile_permutation`]): `tile` and `fused`.
    pub fn is_tiled(&self) -> bool {
        matches!(self.mode, BinningMode::Tile | BinningMode::Fused)
    }

    /// Radix passes of the sort (0 for `none`, `tile` and `fused`).
    pub fn radix_passes(&self) -> u32 {
        match self.mode {
            BinningMode::None | BinningMode::Tile | BinningMode::Fused => 0,
            _ => self.key_bits().div_ceil(RADIX_BITS),
        }
    }
}
