//! glTF 2.0 (`.gltf` + buffers, `.glb`, data URIs) to a world-space [`Mesh`].
//!
//! Every node of the default scene (or of the first scene; with no scene at all, every
//! node that is nobody's child) is visited with its world matrix, and every primitive of
//! every mesh instance is added. Triangle lists, strips and fans, indexed or not, become
//! triangles; points and lines are skipped with a warning.
//!
//! Bad data: accessor types the specification forbids, missing or out-of-bounds buffer
//! data, out-of-range indices, cyclic node hierarchies and out-of-range material indices
//! are errors (one line, naming the file). Non-finite data are skipped with a warning:
//! triangles with a NaN or infinite world position; NaN/infinite normals (the face normal
//! is used), UVs and colours (treated as absent). Undecodable or unusual image formats
//! drop the texture with a warning. A panic inside the glTF crate is turned into an error.

use super::mesh::{Material, Mesh, Tri};
use super::texture::{Texture, Wrap};
use super::VoxelizeError;
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use std::path::Path;
use std::sync::Arc;

/// Load a glTF file as triangles in world space.
pub fn load(path: &Path) -> Result<Mesh, VoxelizeError> {
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| load_inner(path)));
    match r {
        Ok(r) => r,
        Err(_) => Err(VoxelizeError::input(path, "malformed glTF (the reader failed internally)")),
    }
}

fn load_inner(path: &Path) -> Result<Mesh, VoxelizeError> {
    let err = |msg: String| VoxelizeError::input(path, msg);
    let (doc, buffers, images) = gltf::import(path).map_err(|e| {
        let what = match &e {
            gltf::Error::Io(_) => {
                missing_files(path).map(|m| format!("cannot read {m}: ")).unwrap_or_default()
            }
            _ => String::new(),
        };
        let msg = e.to_string().replace('\n', " ");
        err(format!("glTF: {what}{}", msg.trim().trim_end_matches(';')))
    })?;

    let mut materials: Vec<Material> = Vec::new();
    let mut textures: Vec<Option<Arc<Texture>>> = vec![None; doc.textures().len()];
    for m in doc.materials() {
        let pbr = m.pbr_metallic_roughness();
        let mut base = pbr.base_color_factor();
        if base.iter().any(|v| !v.is_finite()) {
            log::warn!(
                "{}: material {:?}: non-finite baseColorFactor, using white",
                path.display(),
                m.index()
            );
            base = [1.0; 4];
        }
        let texture = match pbr.base_color_texture() {
            Some(info) => {
                let t = info.texture();
                let slot =
                    textures.get_mut(t.index()).ok_or_else(|| err("texture index out of range".into()))?;
                if slot.is_none() {
                    *slot = convert_texture(path, &t, &images).map(Arc::new);
                }
                slot.clone()
            }
            None => None,
        };
        materials.push(Material { base_color: base, texture });
    }
    let default_material = materials.len() as u32;
    materials.push(Material::default());

    // Roots: the scene's nodes, or every node without a parent.
    let roots: Vec<gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(s) => s.nodes().collect(),
        None => {
            let mut is_child = vec![false; doc.nodes().len()];
            for n in doc.nodes() {
                for c in n.children() {
                    if let Some(f) = is_child.get_mut(c.index()) {
                        *f = true;
                    }
                }
            }
            doc.nodes().filter(|n| !is_child[n.index()]).collect()
        }
    };

    let mut ctx = Ctx { path, buffers: &buffers, tris: Vec::new(), skipped_nonfinite: 0, default_material };
    let mut on_path = vec![false; doc.nodes().len()];
    for root in roots {
        visit(&mut ctx, &root, &IDENTITY, &mut on_path)?;
    }
    if ctx.skipped_nonfinite > 0 {
        log::warn!(
            "{}: skipped {} triangles with NaN or infinite world positions",
            path.display(),
            ctx.skipped_nonfinite
        );
    }
    let tris = ctx.tris;
    Ok(Mesh { tris, materials })
}

/// External buffer and image files a `.gltf` names that do not exist (for the message).
fn missing_files(path: &Path) -> Option<String> {
    let g = gltf::Gltf::open(path).ok()?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut uris: Vec<String> = Vec::new();
    for b in g.buffers() {
        if let gltf::buffer::Source::Uri(u) = b.source() {
            uris.push(u.to_string());
        }
    }
    for i in g.images() {
        if let gltf::image::Source::Uri { uri, .. } = i.source() {
            uris.push(uri.to_string());
        }
    }
    let missing: Vec<String> =
        uris.into_iter().filter(|u| !u.starts_with("data:") && !dir.join(u).exists()).collect();
    (!missing.is_empty()).then(|| missing.join(", "))
}

type Mat4 = [[f64; 4]; 4];
const IDENTITY: Mat4 =
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];

/// Column-major product `a * b`.
fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    std::array::from_fn(|c| std::array::from_fn(|r| (0..4).map(|k| a[k][r] * b[c][k]).sum()))
}

fn apply(m: &Mat4, p: [f32; 3]) -> [f64; 3] {
    std::array::from_fn(|r| m[0][r] * p[0] as f64 + m[1][r] * p[1] as f64 + m[2][r] * p[2] as f64 + m[3][r])
}

/// Normal matrix applied to a normal: the inverse transpose of the upper 3×3 (by the
/// cofactor matrix, which is the inverse transpose up to a positive or negative scale;
/// the result is normalised and flipped by the determinant's sign).
fn apply_normal(m: &Mat4, n: [f32; 3]) -> [f32; 3] {
    let a = |r: usize, c: usize| m[c][r];
    let cof = [
        [
            a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1),
            a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2),
            a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0),
        ],
        [
            a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2),
            a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0),
            a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1),
        ],
        [
            a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1),
            a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2),
            a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0),
        ],
    ];
    let det = a(0, 0) * cof[0][0] + a(0, 1) * cof[0][1] + a(0, 2) * cof[0][2];
    let s = if det < 0.0 { -1.0 } else { 1.0 };
    let v: [f64; 3] = std::array::from_fn(|r| s * (0..3).map(|c| cof[r][c] * n[c] as f64).sum::<f64>());
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if len > 0.0 && len.is_finite() {
        v.map(|x| (x / len) as f32)
    } else {
        [0.0; 3]
    }
}

struct Ctx<'a> {
    path: &'a Path,
    buffers: &'a [gltf::buffer::Data],
    tris: Vec<Tri>,
    skipped_nonfinite: usize,
    default_material: u32,
}

fn visit(
    ctx: &mut Ctx,
    node: &gltf::Node,
    parent: &Mat4,
    on_path: &mut Vec<bool>,
) -> Result<(), VoxelizeError> {
    let i = node.index();
    if on_path.get(i).copied().unwrap_or(true) {
        return Err(VoxelizeError::input(
            ctx.path,
            format!("node {i} is its own ancestor (cyclic node hierarchy)"),
        ));
    }
    on_path[i] = true;
    let local = node.transform().matrix().map(|c| c.map(|v| v as f64));
    let world = mul(parent, &local);
    if world.iter().flatten().any(|v| !v.is_finite()) {
        return Err(VoxelizeError::input(ctx.path, format!("node {i} has a non-finite transform")));
    }
    if let Some(mesh) = node.mesh() {
        for prim in mesh.primitives() {
            add_primitive(ctx, &world, mesh.index(), &prim)?;
        }
    }
    for child in node.children() {
        visit(ctx, &child, &world, on_path)?;
    }
    on_path[i] = false;
    Ok(())
}

fn check_type(
    ctx: &Ctx,
    what: &str,
    acc: &gltf::Accessor,
    dims: &[Dimensions],
    types: &[DataType],
) -> Result<(), VoxelizeError> {
    if !dims.contains(&acc.dimensions()) || !types.contains(&acc.data_type()) {
        return Err(VoxelizeError::input(
            ctx.path,
            format!(
                "accessor {} ({what}) has type {:?} {:?}, which glTF does not allow there",
                acc.index(),
                acc.dimensions(),
                acc.data_type()
            ),
        ));
    }
    if acc.count() == 0 {
        return Err(VoxelizeError::input(ctx.path, format!("accessor {} ({what}) is empty", acc.index())));
    }
    Ok(())
}

fn add_primitive(
    ctx: &mut Ctx,
    world: &Mat4,
    mesh: usize,
    prim: &gltf::Primitive,
) -> Result<(), VoxelizeError> {
    let path = ctx.path;
    let err =
        |msg: String| VoxelizeError::input(path, format!("mesh {mesh} primitive {}: {msg}", prim.index()));
    let mode = prim.mode();
    if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
        log::warn!(
            "{}: mesh {mesh} primitive {}: {mode:?} skipped (only triangles are voxelised)",
            path.display(),
            prim.index()
        );
        return Ok(());
    }
    use DataType::*;
    use Dimensions::*;
    let Some(pos_acc) = prim.get(&gltf::Semantic::Positions) else {
        log::warn!("{}: mesh {mesh} primitive {}: no POSITION, skipped", path.display(), prim.index());
        return Ok(());
    };
    check_type(ctx, "POSITION", &pos_acc, &[Vec3], &[F32])?;
    let material = match prim.material().index() {
        Some(m) if (m as u32) < ctx.default_material => m as u32,
        Some(m) => return Err(err(format!("material {m} does not exist"))),
        None => ctx.default_material,
    };
    let buffers = ctx.buffers;
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let missing = |what: &str| err(format!("{what} data missing or outside its buffer"));
    let positions: Vec<[f32; 3]> = reader.read_positions().ok_or_else(|| missing("POSITION"))?.collect();
    if positions.len() != pos_acc.count() {
        return Err(missing("POSITION"));
    }
    let nv = positions.len();
    let normals: Option<Vec<[f32; 3]>> = match prim.get(&gltf::Semantic::Normals) {
        Some(a) => {
            check_type(ctx, "NORMAL", &a, &[Vec3], &[F32])?;
            let n: Vec<_> = reader.read_normals().ok_or_else(|| missing("NORMAL"))?.collect();
            if n.len() != nv {
                return Err(err(format!("NORMAL has {} entries for {nv} vertices", n.len())));
            }
            Some(n)
        }
        None => None,
    };
    let tex_set = ctx_tex_set(prim);
    let uvs: Option<Vec<[f32; 2]>> = match prim.get(&gltf::Semantic::TexCoords(tex_set)) {
        Some(a) => {
            check_type(ctx, "TEXCOORD", &a, &[Vec2], &[F32, U8, U16])?;
            let t: Vec<_> =
                reader.read_tex_coords(tex_set).ok_or_else(|| missing("TEXCOORD"))?.into_f32().collect();
            if t.len() != nv {
                return Err(err(format!("TEXCOORD has {} entries for {nv} vertices", t.len())));
            }
            Some(t)
        }
        None => None,
    };
    let colors: Option<Vec<[f32; 4]>> = match prim.get(&gltf::Semantic::Colors(0)) {
        Some(a) => {
            check_type(ctx, "COLOR_0", &a, &[Vec3, Vec4], &[F32, U8, U16])?;
            let c: Vec<_> =
                reader.read_colors(0).ok_or_else(|| missing("COLOR_0"))?.into_rgba_f32().collect();
            if c.len() != nv {
                return Err(err(format!("COLOR_0 has {} entries for {nv} vertices", c.len())));
            }
            Some(c)
        }
        None => None,
    };
    let indices: Vec<u32> = match prim.indices() {
        Some(a) => {
            check_type(ctx, "indices", &a, &[Scalar], &[U8, U16, U32])?;
            let idx: Vec<u32> = reader.read_indices().ok_or_else(|| missing("index"))?.into_u32().collect();
            if idx.len() != a.count() {
                return Err(missing("index"));
            }
            if let Some(bad) = idx.iter().find(|&&i| i as usize >= nv) {
                return Err(err(format!("index {bad} out of range ({nv} vertices)")));
            }
            idx
        }
        None => (0..nv as u32).collect(),
    };

    let corners = assemble(mode, &indices);
    let finite3 = |v: [f32; 3]| v.iter().all(|x| x.is_finite());
    let world_pos: Vec<Option<[f32; 3]>> = positions
        .iter()
        .map(|&p| {
            let w = apply(world, p).map(|x| x as f32);
            finite3(w).then_some(w)
        })
        .collect();
    let mut bad_attr = false;
    for [a, b, c] in corners {
        let ids = [a as usize, b as usize, c as usize];
        let (Some(p0), Some(p1), Some(p2)) = (world_pos[ids[0]], world_pos[ids[1]], world_pos[ids[2]]) else {
            ctx.skipped_nonfinite += 1;
            continue;
        };
        let n = ids.map(|i| match &normals {
            Some(n) if finite3(n[i]) => apply_normal(world, n[i]),
            Some(_) => {
                bad_attr = true;
                [0.0; 3]
            }
            None => [0.0; 3],
        });
        let uv = ids.map(|i| match &uvs {
            Some(t) if t[i].iter().all(|x| x.is_finite()) => t[i],
            Some(_) => {
                bad_attr = true;
                [0.0; 2]
            }
            None => [0.0; 2],
        });
        let color = ids.map(|i| match &colors {
            Some(c) if c[i].iter().all(|x| x.is_finite()) => c[i],
            Some(_) => {
                bad_attr = true;
                [1.0; 4]
            }
            None => [1.0; 4],
        });
        ctx.tris.push(Tri { p: [p0, p1, p2], n, uv, color, material });
    }
    if bad_attr {
        log::warn!(
            "{}: mesh {mesh} primitive {}: NaN or infinite normals/UVs/colours ignored",
            path.display(),
            prim.index()
        );
    }
    Ok(())
}

fn ctx_tex_set(prim: &gltf::Primitive) -> u32 {
    prim.material().pbr_metallic_roughness().base_color_texture().map(|t| t.tex_coord()).unwrap_or(0)
}

/// Triangle corner indices of a triangle list, strip or fan (glTF §3.7.2.1 orders).
pub fn assemble(mode: Mode, idx: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::Triangles => idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        Mode::TriangleStrip => {
            (0..idx.len().saturating_sub(2))
                .map(|i| {
                    if i % 2 == 0 {
                        [idx[i], idx[i + 1], idx[i + 2]]
                    } else {
                        [idx[i + 1], idx[i], idx[i + 2]]
                    }
                })
                .collect()
        }
        Mode::TriangleFan => (1..idx.len().saturating_sub(1)).map(|i| [idx[i], idx[i + 1], idx[0]]).collect(),
        _ => Vec::new(),
    }
}

fn convert_texture(path: &Path, t: &gltf::Texture, images: &[gltf::image::Data]) -> Option<Texture> {
    use gltf::image::Format;
    let src = t.source().index();
    let Some(img) = images.get(src) else {
        log::warn!("{}: image {src} missing, texture ignored", path.display());
        return None;
    };
    let (ch, bytes) = match img.format {
        Format::R8 => (1, 1),
        Format::R8G8 => (2, 1),
        Format::R8G8B8 => (3, 1),
        Format::R8G8B8A8 => (4, 1),
        Format::R16 => (1, 2),
        Format::R16G16 => (2, 2),
        Format::R16G16B16 => (3, 2),
        Format::R16G16B16A16 => (4, 2),
        f => {
            log::warn!("{}: image {src} has format {f:?}, texture ignored", path.display());
            return None;
        }
    };
    let (w, h) = (img.width as usize, img.height as usize);
    if w == 0 || h == 0 || img.pixels.len() != w * h * ch * bytes {
        log::warn!("{}: image {src} has inconsistent size, texture ignored", path.display());
        return None;
    }
    // 16-bit channels keep their high byte (little-endian storage in gltf's decoder).
    let get = |px: &[u8], c: usize| px[c * bytes + bytes - 1];
    let texels = img
        .pixels
        .chunks_exact(ch * bytes)
        .map(|px| match ch {
            1 => [get(px, 0), get(px, 0), get(px, 0), 255],
            2 => [get(px, 0), get(px, 0), get(px, 0), get(px, 1)],
            3 => [get(px, 0), get(px, 1), get(px, 2), 255],
            _ => [get(px, 0), get(px, 1), get(px, 2), get(px, 3)],
        })
        .collect();
    let s = t.sampler();
    let wrap = |m: gltf::texture::WrappingMode| match m {
        gltf::texture::WrappingMode::ClampToEdge => Wrap::Clamp,
        gltf::texture::WrappingMode::MirroredRepeat => Wrap::Mirror,
        gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
    };
    Some(Texture {
        width: w as u32,
        height: h as u32,
        texels,
        wrap_s: wrap(s.wrap_s()),
        wrap_t: wrap(s.wrap_t()),
        nearest: s.mag_filter() == Some(gltf::texture::MagFilter::Nearest),
    })
}
