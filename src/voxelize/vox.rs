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
//! Malformed files and cyclic or dangling scene graphs are errors; nothing panics. The
//! walk is iterative and bounded by [`Limits`] (nodes, node visits, placed voxels), and
//! coordinates use checked arithmetic: a voxel that does not fit the lattice is an error.

use super::limits::{self, Limits};
use super::resource::{printable, read_regular};
use super::VoxelizeError;
use crate::format::{morton_encode, Attributes, Cube, LeafVoxel, VoxelSet, MAX_DEPTH};
use std::collections::HashMap;
use std::path::Path;

/// Voxels of a `.vox` file at the smallest depth that holds them, with their world
/// cube, under the default [`Limits`].
pub fn load(path: &Path) -> Result<(VoxelSet, Cube), VoxelizeError> {
    load_with(path, &Limits::default())
}

/// [`load`] under `limits`: scene-graph nodes, node visits and placed voxels are bounded,
/// and all coordinate arithmetic is checked (a voxel outside the `i32` lattice or a model
/// wider than `2^MAX_DEPTH` voxels is an error, never a wrap).
pub fn load_with(path: &Path, limits: &Limits) -> Result<(VoxelSet, Cube), VoxelizeError> {
    let err = |msg: String| VoxelizeError::input(path, msg);
    let bytes = read_regular(path, limits.max_file_bytes).map_err(err)?;
    let data = std::panic::catch_unwind(|| dot_vox::load_bytes(&bytes))
        .map_err(|_| VoxelizeError::input(path, "malformed .vox file"))?
        .map_err(|e| VoxelizeError::input(path, format!(".vox: {e}")))?;
    drop(bytes);
    if data.scenes.len() > limits.max_nodes {
        return Err(err(limits::over("scene graph nodes", limits.max_nodes, "--max-nodes")));
    }
    let mut placer = Placer { data: &data, limits, placed: 0, out: HashMap::new() };
    if data.scenes.is_empty() {
        for m in 0..data.models.len() {
            placer.place(m, &IDENTITY_R, [0; 3]).map_err(err)?;
        }
    } else {
        walk(&mut placer).map_err(err)?;
    }
    let placed = placer.out;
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
    if depth > MAX_DEPTH {
        return Err(err(format!(
            "the models span {ext} voxels along an axis, more than an octree of depth {MAX_DEPTH} holds ({})",
            1u64 << MAX_DEPTH
        )));
    }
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

/// Places models' voxels, counting them against the limits.
struct Placer<'a> {
    data: &'a dot_vox::DotVoxData,
    limits: &'a Limits,
    placed: usize,
    out: HashMap<[i32; 3], u8>,
}

/// One step of the explicit-stack walk: enter a node, or leave it (its subtree is done).
enum Step {
    Enter { node: u32, rot: Rot, t: [i64; 3] },
    Leave(usize),
}

/// The scene graph from node 0, depth-first with an explicit stack (a transform chain as
/// long as the file cannot overflow the thread's stack). A node on the current path
/// reached again is a cycle; every node visit counts against `max_instances`, so a group
/// DAG that reaches one model along 2^40 paths stops at the limit.
fn walk(p: &mut Placer) -> Result<(), String> {
    let data = p.data;
    let mut on_path = vec![false; data.scenes.len()];
    let mut visits = 0usize;
    let mut stack = vec![Step::Enter { node: 0, rot: IDENTITY_R, t: [0; 3] }];
    while let Some(step) = stack.pop() {
        let (node, rot, t) = match step {
            Step::Leave(i) => {
                on_path[i] = false;
                continue;
            }
            Step::Enter { node, rot, t } => (node, rot, t),
        };
        let i = node as usize;
        let Some(n) = data.scenes.get(i) else {
            return Err(format!("scene graph names missing node {node}"));
        };
        if on_path[i] {
            return Err(format!("scene node {node} is its own ancestor"));
        }
        visits += 1;
        if visits > p.limits.max_instances {
            return Err(limits::over("scene node instances", p.limits.max_instances, "--max-instances"));
        }
        on_path[i] = true;
        stack.push(Step::Leave(i));
        match n {
            dot_vox::SceneNode::Transform { frames, child, .. } => {
                let f = frames.first();
                let attr = |k: &str| f.and_then(|f| f.attributes.get(k));
                let mut local_t = [0i64; 3];
                if let Some(s) = attr("_t") {
                    let v: Vec<i64> = s.split_whitespace().filter_map(|x| x.parse().ok()).collect();
                    if v.len() != 3 || v.iter().any(|x| x.unsigned_abs() > MAX_TRANSLATION) {
                        return Err(format!(
                            "node {node}: bad translation '{}' (three integers within ±{MAX_TRANSLATION})",
                            printable(s)
                        ));
                    }
                    local_t = [v[0], v[1], v[2]];
                }
                let mut local_r = IDENTITY_R;
                if let Some(s) = attr("_r") {
                    local_r = s
                        .trim()
                        .parse::<u8>()
                        .ok()
                        .and_then(rotation)
                        .ok_or_else(|| format!("node {node}: bad rotation '{}'", printable(s)))?;
                }
                let rt = rapply(&rot, local_t);
                // Each term is within ±2^40 and a path at most max_instances long: no overflow
                // for any sane limit, and checked anyway.
                let t2 = [0, 1, 2].map(|a| t[a].checked_add(rt[a]));
                let [Some(x), Some(y), Some(z)] = t2 else {
                    return Err(format!("node {node}: translation overflows"));
                };
                stack.push(Step::Enter { node: *child, rot: rmul(&rot, &local_r), t: [x, y, z] });
            }
            dot_vox::SceneNode::Group { children, .. } => {
                stack.extend(children.iter().rev().map(|&c| Step::Enter { node: c, rot, t }));
            }
            dot_vox::SceneNode::Shape { models, .. } => {
                for m in models {
                    let id = m.model_id as usize;
                    if id >= data.models.len() {
                        return Err(format!("shape names missing model {id}"));
                    }
                    p.place(id, &rot, t)?;
                }
            }
        }
    }
    Ok(())
}

/// Largest accepted `_t` component: far beyond MagicaVoxel's own range, small enough that
/// sums along a path stay exact in `i64`.
const MAX_TRANSLATION: u64 = 1 << 40;

impl Placer<'_> {
    /// Doubled coordinates keep the half-voxel pivot exact: centre·2 = R·(2v + 1 − size) + 2t.
    fn place(&mut self, m: usize, rot: &Rot, t: [i64; 3]) -> Result<(), String> {
        let model = &self.data.models[m];
        self.placed = self.placed.saturating_add(model.voxels.len());
        if self.placed > self.limits.max_voxels {
            return Err(limits::over("placed voxels", self.limits.max_voxels, "--max-voxels"));
        }
        // Hash map entry plus the voxel set built from it.
        let needed = self.placed as u64 * 48;
        if needed > self.limits.max_memory_bytes {
            let what = format!("{} placed voxels", self.placed);
            return Err(limits::over_memory(&what, needed, self.limits.max_memory_bytes));
        }
        let size = [model.size.x as i64, model.size.y as i64, model.size.z as i64];
        let t2 = t.map(|x| x.checked_mul(2));
        let [Some(tx), Some(ty), Some(tz)] = t2 else {
            return Err(format!("model {m}: translation overflows"));
        };
        for v in &model.voxels {
            let local =
                [2 * v.x as i64 + 1 - size[0], 2 * v.y as i64 + 1 - size[1], 2 * v.z as i64 + 1 - size[2]];
            let c = rapply(rot, local);
            // floor(centre) with centre = c/2 + t.
            let p = [c[0].checked_add(tx), c[1].checked_add(ty), c[2].checked_add(tz)]
                .map(|x| x.and_then(|x| i32::try_from(x.div_euclid(2)).ok()));
            let [Some(x), Some(y), Some(z)] = p else {
                return Err(format!(
                    "model {m}: a voxel lands outside the representable range (coordinates must fit in 32 bits)"
                ));
            };
            self.out.insert([x, y, z], v.i);
        }
        Ok(())
    }
}
