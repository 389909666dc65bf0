//! Wavefront OBJ (+ MTL) to a [`Mesh`]: positions, optional per-vertex colours
//! (`v x y z r g b`), normals, polygons (fanned into triangles), and `usemtl` materials
//! whose MTL `Kd` (and `d`) become the base colour. Texture maps are not read (a warning).
//!
//! Faces with fewer than 3 corners (points, line segments) are skipped with a warning.
//! Bad data: a malformed number or an index of zero or out of range is an error naming
//! the file and line; faces with NaN/infinite corners are skipped with a warning; an
//! unknown material name or a missing MTL file falls back to white with a warning. An MTL
//! file outside the model's folder, or not a regular file, is refused the same way
//! ([`super::resource`]); the triangle count is bounded by [`Limits`]. A UTF-8 byte-order
//! mark at the start is skipped.

use super::limits::{self, Limits};
use super::mesh::{Material, Mesh, Tri};
use super::resource::{read_regular, Resources};
use super::VoxelizeError;
use std::collections::HashMap;
use std::path::Path;

/// Load an OBJ file under the default [`Limits`].
pub fn load(path: &Path) -> Result<Mesh, VoxelizeError> {
    load_with(path, &Limits::default())
}

/// Load an OBJ file under `limits`.
pub fn load_with(path: &Path, limits: &Limits) -> Result<Mesh, VoxelizeError> {
    let bytes = read_regular(path, limits.max_file_bytes).map_err(|e| VoxelizeError::input(path, e))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        VoxelizeError::input(
            path,
            format!("not UTF-8 text (invalid byte at offset {})", e.utf8_error().valid_up_to()),
        )
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let resources = Resources::new(path, limits).map_err(|e| VoxelizeError::input(path, e))?;
    let err = |line: usize, msg: &str| VoxelizeError::input(path, format!("line {line}: {msg}"));
    let mut pos: Vec<[f32; 3]> = Vec::new();
    let mut col: Vec<[f32; 4]> = Vec::new();
    let mut nor: Vec<[f32; 3]> = Vec::new();
    let mut materials: Vec<Material> = vec![Material::default()];
    let mut by_name: HashMap<String, u32> = HashMap::new();
    let mut current = 0u32;
    let mut tris = Vec::new();
    let mut skipped = 0usize;
    let mut lines = 0usize;
    let mut warned_maps = false;
    for (ln, raw) in text.lines().enumerate() {
        let ln = ln + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut it = line.split_whitespace();
        let Some(tag) = it.next() else { continue };
        let nums = |it: std::str::SplitWhitespace| -> Result<Vec<f32>, VoxelizeError> {
            it.map(|s| s.parse::<f32>().map_err(|_| err(ln, &format!("bad number '{s}'")))).collect()
        };
        match tag {
            "v" => {
                let v = nums(it)?;
                if v.len() < 3 {
                    return Err(err(ln, "a vertex needs 3 coordinates"));
                }
                // Position and colour: 28 bytes for as few as 8 bytes of text.
                if (pos.len() as u64 + 1) * 28 > limits.max_memory_bytes {
                    let what = format!("{} vertices", pos.len() + 1);
                    let msg =
                        limits::over_memory(&what, (pos.len() as u64 + 1) * 28, limits.max_memory_bytes);
                    return Err(VoxelizeError::input(path, msg));
                }
                pos.push([v[0], v[1], v[2]]);
                col.push(if v.len() >= 6 { [v[3], v[4], v[5], 1.0] } else { [1.0; 4] });
            }
            "vn" => {
                let v = nums(it)?;
                if v.len() < 3 {
                    return Err(err(ln, "a normal needs 3 coordinates"));
                }
                nor.push([v[0], v[1], v[2]]);
            }
            "f" => {
                let mut corners: Vec<(usize, Option<usize>)> = Vec::new();
                for c in it {
                    let mut parts = c.split('/');
                    let vi = resolve(parts.next().unwrap_or(""), pos.len()).ok_or_else(|| {
                        err(ln, &format!("vertex index '{c}' out of range ({} vertices so far)", pos.len()))
                    })?;
                    let ni = match parts.nth(1) {
                        Some(s) if !s.is_empty() => Some(
                            resolve(s, nor.len())
                                .ok_or_else(|| err(ln, &format!("normal index '{c}' out of range")))?,
                        ),
                        _ => None,
                    };
                    corners.push((vi, ni));
                }
                if corners.len() < 3 {
                    // Points and two-corner "faces" (line segments) have no area to voxelise.
                    lines += 1;
                    continue;
                }
                if tris.len() + corners.len() - 2 > limits.max_triangles {
                    let msg = limits::over("triangles", limits.max_triangles, "--max-triangles");
                    return Err(VoxelizeError::input(path, msg));
                }
                for k in 1..corners.len() - 1 {
                    let ids = [corners[0], corners[k], corners[k + 1]];
                    let p = ids.map(|(v, _)| pos[v]);
                    if p.iter().flatten().any(|x| !x.is_finite()) {
                        skipped += 1;
                        continue;
                    }
                    let n = ids.map(|(_, n)| {
                        n.map(|n| nor[n]).filter(|n| n.iter().all(|x| x.is_finite())).unwrap_or([0.0; 3])
                    });
                    tris.push(Tri {
                        p,
                        n,
                        uv: [[0.0; 2]; 3],
                        color: ids.map(|(v, _)| col[v]),
                        material: current,
                    });
                }
            }
            "mtllib" => {
                let name = line[tag.len()..].trim();
                match resources.read_path(name) {
                    Ok(t) => {
                        let t = String::from_utf8_lossy(&t);
                        parse_mtl(
                            t.strip_prefix('\u{feff}').unwrap_or(&t),
                            &mut materials,
                            &mut by_name,
                            &mut warned_maps,
                            path,
                        )
                    }
                    Err(e) if e.missing => {
                        log::warn!("{}: material library {e}; using white", path.display())
                    }
                    Err(e) => return Err(VoxelizeError::input(path, format!("material library {e}"))),
                }
            }
            "usemtl" => {
                let name = line[tag.len()..].trim();
                current = match by_name.get(name) {
                    Some(&m) => m,
                    None => {
                        log::warn!("{}: line {ln}: unknown material '{name}', using white", path.display());
                        0
                    }
                };
            }
            _ => {}
        }
    }
    if lines > 0 {
        log::warn!("{}: skipped {lines} faces with fewer than 3 corners (points/lines)", path.display());
    }
    if skipped > 0 {
        log::warn!("{}: skipped {skipped} triangles with NaN or infinite corners", path.display());
    }
    Ok(Mesh { tris, materials })
}

/// 1-based (or negative, relative) OBJ index to 0-based.
fn resolve(s: &str, n: usize) -> Option<usize> {
    let i: i64 = s.parse().ok()?;
    let r = if i > 0 { i - 1 } else { n as i64 + i };
    (0..n as i64).contains(&r).then_some(r as usize)
}

fn parse_mtl(
    text: &str,
    mats: &mut Vec<Material>,
    by_name: &mut HashMap<String, u32>,
    warned: &mut bool,
    path: &Path,
) {
    let mut cur: Option<usize> = None;
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let mut it = line.split_whitespace();
        let Some(tag) = it.next() else { continue };
        let v: Vec<f32> = it.filter_map(|s| s.parse().ok()).filter(|x: &f32| x.is_finite()).collect();
        match tag {
            "newmtl" => {
                let name = line[tag.len()..].trim().to_string();
                mats.push(Material::default());
                by_name.insert(name, (mats.len() - 1) as u32);
                cur = Some(mats.len() - 1);
            }
            "Kd" if v.len() >= 3 => {
                if let Some(c) = cur {
                    mats[c].base_color[..3].copy_from_slice(&v[..3]);
                }
            }
            "d" if !v.is_empty() => {
                if let Some(c) = cur {
                    mats[c].base_color[3] = v[0].clamp(0.0, 1.0);
                }
            }
            "map_Kd" if !*warned => {
                log::warn!("{}: MTL texture maps are not read (Kd colours only)", path.display());
                *warned = true;
            }
            _ => {}
        }
    }
}
