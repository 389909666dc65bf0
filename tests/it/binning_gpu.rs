//! Every GPU binning stage against its CPU twin (bit-exact), on lavapipe with validation and
//! synchronization validation: keys, per-pass histogram, prefix sum, scatter, the tile sort
//! and the final permutation, which must hold every ray exactly once.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;

use esvo::render::binning::{
    exclusive_scan, histogram, is_permutation, keys, permutation, scatter, Binner, BinningConfig, BinningMode,
};
use esvo::render::GpuRay;
use rand::{Rng, SeedableRng};

/// Rays of every kind the keys must handle: random directions (some axis-aligned, some
/// with signed zeros, tiny components), origins inside and outside the cube, empty slots.
fn test_rays(n: usize, seed: u64) -> Vec<GpuRay> {
    let mut rng = rand_pcg::Pcg32::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            if i % 17 == 3 {
                return GpuRay::default();
            }
            let mut d: [f32; 3] = std::array::from_fn(|_| rng.gen_range(-1.0f32..1.0));
            match i % 11 {
                0 => d = [1.0, 0.0, -0.0],
                1 => d[1] = -0.0,
                2 => d[2] = 1e-9,
                3 => d = [-0.5, 0.5, 0.0],
                _ => {}
            }
            let o: [f32; 3] = std::array::from_fn(|_| rng.gen_range(0.8f32..2.2));
            GpuRay::new(o, d, 0.0, 0.0)
        })
        .collect()
}

#[test]
fn gpu_stages_equal_cpu_twins() {
    let ctx = gpu_common::context();
    // Not a multiple of the block or tile size: partial last blocks.
    let rays = test_rays(5_000, 7);
    let binner = Binner::new(&ctx, rays.len() as u32).expect("binner");
    for (mode, res) in [
        (BinningMode::Octant, 8),
        (BinningMode::Direction, 8),
        (BinningMode::Direction, 16),
        (BinningMode::Sort, 8),
        (BinningMode::Sort, 16),
        (BinningMode::Tile, 4),
        (BinningMode::Fused, 8),
    ] {
        let cfg = BinningConfig::new(mode, res).expect("config");
        let gpu = binner.run_stages(&ctx, &rays, &cfg).expect("stages");
        let cpu_keys = keys(&rays, &cfg);
        assert_eq!(gpu.keys, cpu_keys, "{mode}/{res}: keys");
        assert_eq!(gpu.passes.len() as u32, cfg.radix_passes(), "{mode}/{res}: passes");
        let mut state = (cpu_keys, (0..rays.len() as u32).collect::<Vec<u32>>());
        for (p, pass) in gpu.passes.iter().enumerate() {
            let shift = p as u32 * 8;
            let h = histogram(&state.0, shift, cfg.pass_bins(p as u32));
            assert_eq!(pass.histogram, h, "{mode}/{res} pass {p}: histogram");
            let o = exclusive_scan(&h);
            assert_eq!(pass.offsets, o, "{mode}/{res} pass {p}: prefix sum");
            state = scatter(&state.0, &state.1, &o, shift);
            assert_eq!(pass.keys, state.0, "{mode}/{res} pass {p}: scattered keys");
            assert_eq!(pass.indices, state.1, "{mode}/{res} pass {p}: scattered indices");
        }
        assert!(is_permutation(&gpu.permutation), "{mode}/{res}: not a permutation");
        assert_eq!(gpu.permutation, permutation(&rays, &cfg), "{mode}/{res}: permutation");
        if !cfg.is_tiled() {
            let k = keys(&rays, &cfg);
            assert!(
                gpu.permutation.windows(2).all(|w| k[w[0] as usize] <= k[w[1] as usize]),
                "{mode}: sorted"
            );
        }
        // Empty rays sort last in the global sorts.
        if matches!(mode, BinningMode::Sort) {
            let last = *gpu.permutation.last().expect("rays");
            assert_eq!(rays[last as usize], GpuRay::default());
        }
    }
    // The prefix-sum kernel on a long run (several values per invocation, carries).
    gpu_common::assert_clean(&ctx);
}
