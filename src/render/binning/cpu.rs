//! CPU twins of the binning stages: each function computes bit for bit what its kernel in
//! `glsl/bin_*.comp` writes (tests compare them stage by stage).

use super::{BinningConfig, BinningMode};
use crate::constants::{BIN_BLOCK, BIN_MORTON_BITS, BIN_TILE_RAYS, RADIX_BINS, RADIX_BITS};
use crate::render::trace::GpuRay;

/// Largest k in [0, limit) with k = 0 or fl(k·b) ≤ a (twin of `bin_floor_div`).
fn floor_div(a: f32, b: f32, limit: u32) -> u32 {
    let mut k = 0;
    for c in 1..limit {
        if c as f32 * b <= a {
            k = c;
        }
    }
    k
}

/// Octahedral bin of `d`, `res` × `res` bins (twin of `bin_direction`).
pub fn direction_bin(d: [f32; 3], res: u32) -> u32 {
    let s = d[0].abs() + d[1].abs() + d[2].abs();
    let (mut x, mut y) = (d[0], d[1]);
    if d[2] < 0.0 {
        let sx = if d[0] < 0.0 { -1.0 } else { 1.0 };
        let sy = if d[1] < 0.0 { -1.0 } else { 1.0 };
        x = (s - d[1].abs()) * sx;
        y = (s - d[0].abs()) * sy;
    }
    let ax = (x + s) * res as f32;
    let ay = (y + s) * res as f32;
    let b = s * 2.0;
    floor_div(ay, b, res) * res + floor_div(ax, b, res)
}

fn spread3(v: u32) -> u32 {
    (0..BIN_MORTON_BITS).fold(0, |r, b| r | ((v >> b) & 1) << (3 * b))
}

/// Morton code of an origin in the octree cube (twin of `bin_morton`).
pub fn origin_morton(o: [f32; 3]) -> u32 {
    let cells = (1u32 << BIN_MORTON_BITS) as f32;
    let q = o.map(|c| ((c - 1.0) * cells).clamp(0.0, cells - 1.0) as u32);
    spread3(q[0]) | spread3(q[1]) << 1 | spread3(q[2]) << 2
}

/// The sort key of one ray (twin of `bin_ray_key`).
pub fn ray_key(ray: &GpuRay, cfg: &BinningConfig) -> u32 {
    let d = [ray.dir_sz[0], ray.dir_sz[1], ray.dir_sz[2]];
    let o = [ray.origin_sz[0], ray.origin_sz[1], ray.origin_sz[2]];
    let bits = cfg.key_bits();
    if d == [0.0; 3] {
        return (1u32 << bits) - 1;
    }
    match cfg.mode {
        BinningMode::None => 0,
        BinningMode::Octant => (d[0] > 0.0) as u32 | ((d[1] > 0.0) as u32) << 1 | ((d[2] > 0.0) as u32) << 2,
        BinningMode::Direction | BinningMode::Tile | BinningMode::Fused => direction_bin(d, cfg.dir_res),
        BinningMode::Sort => direction_bin(d, cfg.dir_res) << (3 * BIN_MORTON_BITS) | origin_morton(o),
    }
}

/// Every ray's key.
pub fn keys(rays: &[GpuRay], cfg: &BinningConfig) -> Vec<u32> {
    rays.iter().map(|r| ray_key(r, cfg)).collect()
}

/// Histogram blocks of `count` rays.
pub fn blocks(count: usize) -> usize {
    count.div_ceil(BIN_BLOCK as usize).max(1)
}

fn digit(key: u32, shift: u32) -> usize {
    ((key >> shift) & (RADIX_BINS - 1)) as usize
}

/// Per-block digit counts of the `bins` digit values, digit-major: `h[digit * blocks +
/// block]` (twin of `bin_histogram.comp`). Keys must have no digit at or above `bins`.
pub fn histogram(keys: &[u32], shift: u32, bins: u32) -> Vec<u32> {
    let nb = blocks(keys.len());
    let mut h = vec![0u32; bins as usize * nb];
    for (i, &k) in keys.iter().enumerate() {
        h[digit(k, shift) * nb + i / BIN_BLOCK as usize] += 1;
    }
    h
}

/// Exclusive prefix sum (twin of `bin_scan.comp`).
pub fn exclusive_scan(values: &[u32]) -> Vec<u32> {
    let mut run = 0u32;
    values
        .iter()
        .map(|&v| {
            let p = run;
            run = run.wrapping_add(v);
            p
        })
        .collect()
}

/// Stable scatter of (key, index) pairs by one digit through the scanned histogram
/// (twin of `bin_scatter.comp`).
pub fn scatter(keys: &[u32], indices: &[u32], offsets: &[u32], shift: u32) -> (Vec<u32>, Vec<u32>) {
    let nb = blocks(keys.len());
    let mut next = offsets.to_vec();
    let mut out_k = vec![0u32; keys.len()];
    let mut out_i = vec![0u32; keys.len()];
    for (i, (&k, &ix)) in keys.iter().zip(indices).enumerate() {
        let slot = &mut next[digit(k, shift) * nb + i / BIN_BLOCK as usize];
        out_k[*slot as usize] = k;
        out_i[*slot as usize] = ix;
        *slot += 1;
    }
    (out_k, out_i)
}

/// Stable sort by key inside each tile of [`BIN_TILE_RAYS`] rays: `perm[sorted] = original`
/// (twin of `bin_tile.comp`).
pub fn tile_permutation(keys: &[u32]) -> Vec<u32> {
    let mut perm: Vec<u32> = (0..keys.len() as u32).collect();
    for chunk in perm.chunks_mut(BIN_TILE_RAYS as usize) {
        chunk.sort_by_key(|&i| keys[i as usize]);
    }
    perm
}

/// The whole binning on the CPU: `perm[sorted position] = original ray index`.
pub fn permutation(rays: &[GpuRay], cfg: &BinningConfig) -> Vec<u32> {
    let k = keys(rays, cfg);
    match cfg.mode {
        BinningMode::None => (0..rays.len() as u32).collect(),
        BinningMode::Tile | BinningMode::Fused => tile_permutation(&k),
        _ => {
            let mut state = (k, (0..rays.len() as u32).collect::<Vec<u32>>());
            for pass in 0..cfg.radix_passes() {
                let shift = pass * RADIX_BITS;
                let offsets = exclusive_scan(&histogram(&state.0, shift, cfg.pass_bins(pass)));
                state = scatter(&state.0, &state.1, &offsets, shift);
            }
            state.1
        }
    }
}

/// Whether `perm` holds each index below its length exactly once.
pub fn is_permutation(perm: &[u32]) -> bool {
    let mut seen = vec![false; perm.len()];
    perm.iter().all(|&p| match seen.get_mut(p as usize) {
        Some(s) if !*s => {
            *s = true;
            true
        }
        _ => false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::binning::{BinningConfig, BinningMode};

    fn ray(d: [f32; 3], o: [f32; 3]) -> GpuRay {
        GpuRay::new(o, d, 0.0, 0.0)
    }

    #[test]
    fn keys_and_sort_twins() {
        let cfg = BinningConfig::new(BinningMode::Octant, 8).unwrap();
        assert_eq!(ray_key(&ray([1.0, -1.0, 1.0], [1.5; 3]), &cfg), 5);
        assert_eq!(ray_key(&ray([0.0; 3], [1.5; 3]), &cfg), 15);
        // Octahedral bins: +z hemisphere centre and the -z corners.
        assert_eq!(direction_bin([0.0, 0.0, 1.0], 8), 4 * 8 + 4);
        assert_eq!(direction_bin([0.0, 0.0, -1.0], 8), 7 * 8 + 7);
        assert_eq!(direction_bin([-1.0, -1.0, 0.0], 8), 2 * 8 + 2);
        assert_eq!(origin_morton([1.0; 3]), 0);
        assert_eq!(origin_morton([1.99; 3]), (1 << (3 * BIN_MORTON_BITS)) - 1);
        assert_eq!(exclusive_scan(&[3, 0, 2, 5]), vec![0, 3, 3, 5]);
        let rays: Vec<GpuRay> = (0..1000)
            .map(|i| {
                let a = i as f32 * 0.37;
                ray([a.cos(), (a * 1.7).sin(), (a * 0.3).cos() - 0.5], [1.2, 1.5, 1.7])
            })
            .collect();
        for mode in BinningMode::ALL {
            let cfg = BinningConfig::new(mode, 8).unwrap();
            let perm = permutation(&rays, &cfg);
            assert!(is_permutation(&perm), "{mode}");
            if matches!(mode, BinningMode::Octant | BinningMode::Direction | BinningMode::Sort) {
                let k = keys(&rays, &cfg);
                assert!(perm.windows(2).all(|w| k[w[0] as usize] <= k[w[1] as usize]), "{mode} sorted");
            }
        }
        assert!(!is_permutation(&[0, 0]));
        assert!("diagonal".parse::<BinningMode>().is_err());
        assert!(BinningConfig::new(BinningMode::Sort, 3).is_err());
    }
}
