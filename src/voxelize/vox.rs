//! MagicaVoxel `.vox` models (through `dot_vox`) to a voxel set.
//!
//! The scene graph is followed from node 0: `nTRN` translations (`_t`) and rotations
//! (`_r`, a signed permutation) of the first frame compose down to `nSHP` shapes, and
//! `nGRP` groups visit all children. A file without a scene graph places every model
//! at the origin. A model's voxel `v` has its centre at `R·(v + ½ − size/2) + t` (the
//! MagicaVoxel pivot is the model's centre); voxels land on the integer lattice of that
//! space, which is kept as the world space (Z up, one voxel = one unit). Colours come from
//! the palette (sRGB), the material index is the palette index, and the normal points
//! away from the empty 6-neighbours (zero for a voxel enclosed on all sides).
//! Malformed files and cyclic or dangling scene graphs are errors; nothing panics.

use super::VoxelizeError;
use crate::format::{morton_encode, Attributes, Cube, LeafVoxel, VoxelSet};
use std::collections::HashMap;
use std::path::Path;

/// Voxels of a `.vox` file at the smallest depth that holds them, with their world cube.
pub fn load(path: &Path) -> Result<(VoxelSet, Cube), VoxelizeError> {
    let bytes = std::fs::read(path).map_err(|e| VoxelizeError::input(path, e.to_string()))?;
    let data = std::panic::catch_unwind(|| dot_vox::load_bytes(&bytes))
        .map_err(|_| VoxelizeError::input(path, "malformed .vox file"))?
        .map_err(|e| VoxelizeError::input(path, format!(".vox: {e}")))?;
    let mut placed: HashMap<[i32; 3], u8> = HashMap::new();
    if data.scenes.is_empty() {
        for m in 0..data.models.len() {
            place(&data, m, &IDENTITY_R, [0; 3], &mut placed);
        }
    } else {
        let mut on_path = vec![false; data.scenes.len()];
        walk(path, &data, 0, &IDENTITY_R, [0; 3], &mut on_path, &mut placed)?;
    }
    if placed.is_empty() {
        return Err(VoxelizeError::Empty { path: path.to_path_buf() });
    }
    let mut lo = [i32::MAX; 3];
    let mut hi = [i32::MIN; 3];
    for p in placed.keys() {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let ext = (0..3).map(|a| (hi[a] as i64 - lo[a] as i64 + 1) as u64).max().unwrap_or(1);
    let depth = (64 - (ext.max(2) - 1).leading_zeros()).max(1);
    let palette = |i: u8| data.palette.get(i as usize).map(|c| [c.r, c.g, c.b, c.a]).unwrap_or([255; 4]);
    let voxels = placed
        .iter()
        .map(|(p, &i)| {
            let mut n = [0.0f32; 3];
            for a in 0..3 {
                for s in [-1, 1] {
                    let mut q = *p;
                    q[a] += s;
                    if !placed.contains_key(&q) {
                        n[a] += s as f32;
                    }
                }
            }
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let normal = if len > 0.0 { n.map(|x| x / len) } else { [0.0; 3] };
            let c = [(p[0] - lo[0]) as u32, (p[1] - lo[1]) as u32, (p[2] - lo[2]) as u32];
            LeafVoxel {
                morton: morton_encode(c[0], c[1], c[2]),
                attr: Attributes { rgba: palette(i), normal, material: i },
            }
        })
        .collect();
    let cube = Cube { origin: lo.map(|v| v as f32), size: (1u64 << depth) as f32 };
    Ok((VoxelSet::new(depth, voxels), cube))
}

type Rot = [[i32; 3]; 3];
const IDENTITY_R: Rot = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];

/// The `_r` byte: row r has its ±1 in column `idx_r`, sign from bit `4 + r`.
fn rotation(byte: u8) -> Option<Rot> {
    let i0 = (byte & 3) as usize;
    let i1 = ((byte >> 2) & 3) as usize;
    if i0 == i1 || i0 > 2 || i1 > 2 {
        return None;
    }
    let i2 = 3 - i0 - i1;
    let mut r = [[0; 3]; 3];
    for (row, col) in [i0, i1, i2].into_iter().enumerate() {
        r[row][col] = if byte & (1 << (4 + row)) == 0 { 1 } else { -1 };
    }
    Some(r)
}

fn rmul(a: &Rot, b: &Rot) -> Rot {
    std::array::from_fn(|r| std::array::from_fn(|c| (0..3).map(|k| a[r][k] * b[k][c]).sum()))
}

fn rapply(a: &Rot, v: [i64; 3]) -> [i64; 3] {
    std::array::from_fn(|r| (0..3).map(|k| a[r][k] as i64 * v[k]).sum())
}

fn walk(
    path: &Path,
    data: &dot_vox::DotVoxData,
    node: u32,
    rot: &Rot,
    t: [i64; 3],
    on_path: &mut Vec<bool>,
    out: &mut HashMap<[i32; 3], u8>,
) -> Result<(), VoxelizeError> {
    let i = node as usize;
    let Some(n) = data.scenes.get(i) else {
        return Err(VoxelizeError::input(path, format!("scene graph names missing node {node}")));
    };
    if on_path[i] {
        return Err(VoxelizeError::input(path, format!("scene node {node} is its own ancestor")));
    }
    on_path[i] = true;
    match n {
        dot_vox::SceneNode::Transform { frames, child, .. } => {
            let f = frames.first();
            let attr = |k: &str| f.and_then(|f| f.attributes.get(k));
            let mut local_t = [0i64; 3];
            if let Some(s) = attr("_t") {
                let v: Vec<i64> = s.split_whitespace().filter_map(|x| x.parse().ok()).collect();
                if v.len() != 3 {
                    return Err(VoxelizeError::input(path, format!("node {node}: bad translation '{s}'")));
                }
                local_t = [v[0], v[1], v[2]];
            }
            let mut local_r = IDENTITY_R;
            if let Some(s) = attr("_r") {
                local_r =
                    s.trim().parse::<u8>().ok().and_then(rotation).ok_or_else(|| {
                        VoxelizeError::input(path, format!("node {node}: bad rotation '{s}'"))
                    })?;
            }
            let rt = rapply(rot, local_t);
            let t2 = [t[0] + rt[0], t[1] + rt[1], t[2] + rt[2]];
            walk(path, data, *child, &rmul(rot, &local_r), t2, on_path, out)?;
        }
        dot_vox::SceneNode::Group { children, .. } => {
            for c in children {
                walk(path, data, *c, rot, t, on_path, out)?;
            }
        }
        dot_vox::SceneNode::Shape { models, .. } => {
            for m in models {
                let id = m.model_id as usize;
                if id >= data.models.len() {
                    return Err(VoxelizeError::input(path, format!("shape names missing model {id}")));
                }
                place_with(data, id, rot, t, out);
            }
        }
    }
    on_path[i] = false;
    Ok(())
}

fn place(data: &dot_vox::DotVoxData, m: usize, rot: &Rot, t: [i64; 3], out: &mut HashMap<[i32; 3], u8>) {
    place_with(data, m, rot, t, out)
}

/// Doubled coordinates keep the half-voxel pivot exact: centre·2 = R·(2v + 1 − size) + 2t.
fn place_with(data: &dot_vox::DotVoxData, m: usize, rot: &Rot, t: [i64; 3], out: &mut HashMap<[i32; 3], u8>) {
    let model = &data.models[m];
    let size = [model.size.x as i64, model.size.y as i64, model.size.z as i64];
    for v in &model.voxels {
        let local =
            [2 * v.x as i64 + 1 - size[0], 2 * v.y as i64 + 1 - size[1], 2 * v.z as i64 + 1 - size[2]];
        let c = rapply(rot, local);
        // floor(centre) with centre = c/2 + t.
        let p = std::array::from_fn(|a| (c[a] + 2 * t[a]).div_euclid(2) as i32);
        out.insert(p, v.i);
    }
}
