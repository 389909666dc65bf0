//! glTF 2.0 (`.gltf` + buffers, `.glb`, data URIs) to a world-space [`Mesh`].
//!
//! Every node of the default scene (or of the first scene; with no scene at all, every
//! node that is nobody's child) is visited with its world matrix, and every primitive of
//! every mesh instance is added. The walk is iterative and the node graph must be a
//! forest (a node with two parents is an error, so instancing cannot explode); node,
//! instance and triangle counts are bounded by [`Limits`]. Buffers and images are read
//! through [`Resources`]: data URIs, the GLB blob, or files confined to the model's
//! folder (see [`super::resource`]); a GLB's lengths are checked against the file first. Triangle lists, strips and fans, indexed or not, become
//! triangles; points and lines are skipped with a warning.
//!
//! Bad data: accessor types the specification forbids, missing or out-of-bounds buffer
//! data, out-of-range indices, cyclic or shared node hierarchies, out-of-range material indices
//! are errors (one line, naming the file). Non-finite data are skipped with a warning:
//! triangles with a NaN or infinite world position; NaN/infinite normals (the face normal
//! is used), UVs and colours (treated as absent). Undecodable or unusual image formats
//! drop the texture with a warning. A panic inside the glTF crate is turned into an error.
//! Only glTF 2.0 is read (a 1.x file says so).

use super::limits::{self, Limits};
use super::mesh::{Material, Mesh, Tri};
use super::resource::{printable, read_regular, Resources};
use super::texture::{Texture, Wrap};
use super::VoxelizeError;
use glam::{DMat4, DVec3, Mat4, Vec3};
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Mode;
use std::path::Path;
use std::sync::Arc;

/// Load a glTF file as triangles in world space, under the default [`Limits`].
pub fn load(path: &Path) -> Result<Mesh, VoxelizeError> {
    load_with(path, &Limits::default())
}

/// Load a glTF file under `limits`: the file and its external buffers and images are
/// read through [`Resources`] (confined, regular files, size-capped); node, instance and
/// triangle counts are bounded.
pub fn load_with(path: &Path, limits: &Limits) -> Result<Mesh, VoxelizeError> {
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| load_inner(path, limits)));
    match r {
        Ok(r) => r,
        Err(_) => Err(VoxelizeError::input(path, "malformed glTF (the reader failed internally)")),
    }
}

/// GLB header and chunk lengths checked against the bytes actually read.
fn check_glb(bytes: &[u8]) -> Result<(), String> {
    let word = |at: usize| bytes.get(at..at + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
    let (Some(version), Some(length)) = (word(4), word(8)) else {
        return Err("GLB header truncated".into());
    };
    if version != 2 {
        return Err(format!("GLB version {version} is not supported, only glTF 2.0"));
    }
    if length as usize != bytes.len() {
        return Err(format!("GLB header says {length} bytes, the file has {}", bytes.len()));
    }
    let mut at = 12usize;
    while at < bytes.len() {
        let Some(chunk) = word(at) else { return Err(format!("GLB chunk header at byte {at} truncated")) };
        let room = bytes.len() - at - 8.min(bytes.len() - at);
        if chunk as usize > room || word(at + 4).is_none() {
            return Err(format!("GLB chunk at byte {at} claims {chunk} bytes, only {room} follow"));
        }
        at += 8 + chunk as usize;
    }
    Ok(())
}

/// The `asset.version` of a glTF JSON or GLB file, when it can be read at all.
fn declared_version(bytes: &[u8]) -> Option<String> {
    let json = if bytes.starts_with(b"glTF") {
        let len = u32::from_le_bytes(bytes.get(12..16)?.try_into().ok()?) as usize;
        bytes.get(20..20 + len)?
    } else {
        bytes
    };
    let v: serde_json::Value = serde_json::from_slice(json).ok()?;
    let version = v.get("asset")?.get("version")?;
    Some(version.as_str().map(str::to_string).unwrap_or_else(|| version.to_string()))
}

fn unsupported_version(v: &str) -> Option<String> {
    (!v.starts_with("2.")).then(|| format!("glTF {} is not supported, only 2.0", printable(v)))
}

fn load_inner(path: &Path, limits: &Limits) -> Result<Mesh, VoxelizeError> {
    let err = |msg: String| VoxelizeError::input(path, msg);
    let bytes = read_regular(path, limits.max_file_bytes).map_err(err)?;
    if bytes.starts_with(b"glTF") {
        check_glb(&bytes).map_err(err)?;
    }
    let gltf::Gltf { document: doc, blob } = gltf::Gltf::from_slice(&bytes).map_err(|e| {
        if let Some(msg) = declared_version(&bytes).as_deref().and_then(unsupported_version) {
            return err(msg);
        }
        let msg = e.to_string().replace('\n', " ");
        err(format!("glTF: {}", msg.trim().trim_end_matches(';')))
    })?;
    if let Some(msg) = unsupported_version(&doc.as_json().asset.version) {
        return Err(err(msg));
    }
    drop(bytes);
    if doc.nodes().len() > limits.max_nodes {
        return Err(err(limits::over("nodes", limits.max_nodes, "--max-nodes")));
    }
    let resources = Resources::new(path, limits).map_err(err)?;
    let buffers = load_buffers(&doc, blob, &resources).map_err(err)?;

    let mut materials: Vec<Material> = Vec::new();
    let mut textures: Vec<Option<Arc<Texture>>> = vec![None; doc.textures().len()];
    let mut images: Vec<Option<Option<image::DynamicImage>>> = vec![None; doc.images().len()];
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
                    let src = t.source().index();
                    let img =
                        images.get_mut(src).ok_or_else(|| err(format!("image {src} does not exist")))?;
                    if img.is_none() {
                        *img = Some(decode_image(path, &t.source(), &buffers, &resources).map_err(err)?);
                    }
                    let img = img.as_ref().and_then(Option::as_ref);
                    *slot = img.map(|img| Arc::new(convert_texture(img, &t)));
                }
                slot.clone()
            }
            None => None,
        };
        materials.push(Material { base_color: base, texture });
    }
    let default_material = materials.len() as u32;
    materials.push(Material::default());

    let roots = scene_roots(&doc).map_err(err)?;
    let mut ctx =
        Ctx { path, buffers: &buffers, tris: Vec::new(), skipped_nonfinite: 0, default_material, limits };
    walk(&mut ctx, &doc, &roots)?;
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

/// Every buffer's bytes: the GLB blob, a data URI, or an external file read through
/// `resources`; each at least as long as the buffer's declared `byteLength`.
fn load_buffers(
    doc: &gltf::Document,
    mut blob: Option<Vec<u8>>,
    resources: &Resources,
) -> Result<Vec<gltf::buffer::Data>, String> {
    let mut out = Vec::with_capacity(doc.buffers().len());
    for b in doc.buffers() {
        let i = b.index();
        let mut data = match b.source() {
            gltf::buffer::Source::Uri(uri) if !uri.starts_with("data:") => {
                resources.read_uri(uri).map_err(|e| format!("buffer {i}: {e}"))?
            }
            source => {
                gltf::buffer::Data::from_source_and_blob(source, None, &mut blob)
                    .map_err(|e| format!("buffer {i}: {e}"))?
                    .0
            }
        };
        if data.len() < b.length() {
            return Err(format!("buffer {i} has {} bytes, {} declared", data.len(), b.length()));
        }
        // Accessor reads expect 4-byte aligned buffer ends, as the glTF importer pads them.
        data.resize(data.len().next_multiple_of(4), 0);
        out.push(gltf::buffer::Data(data));
    }
    Ok(out)
}

/// An image decoded (format guessed from the content). An image that is missing or
/// cannot be decoded is `None` with a warning (the texture is dropped, the geometry
/// still loads); one the file policy refuses is an error.
fn decode_image(
    path: &Path,
    img: &gltf::Image,
    buffers: &[gltf::buffer::Data],
    resources: &Resources,
) -> Result<Option<image::DynamicImage>, String> {
    let i = img.index();
    let encoded: Result<std::borrow::Cow<[u8]>, String> = match img.source() {
        gltf::image::Source::Uri { uri, .. } if uri.starts_with("data:") => {
            gltf::buffer::Data::from_source(gltf::buffer::Source::Uri(uri), None)
                .map(|d| d.0.into())
                .map_err(|e| e.to_string())
        }
        gltf::image::Source::Uri { uri, .. } => match resources.read_uri(uri) {
            Ok(b) => Ok(b.into()),
            Err(e) if e.missing => Err(e.msg),
            Err(e) => return Err(format!("image {i}: {e}")),
        },
        gltf::image::Source::View { view, .. } => buffers
            .get(view.buffer().index())
            .and_then(|b| b.0.get(view.offset()..view.offset().checked_add(view.length())?))
            .map(Into::into)
            .ok_or_else(|| "buffer view outside its buffer".to_string()),
    };
    let decoded = encoded.and_then(|bytes| image::load_from_memory(&bytes).map_err(|e| e.to_string()));
    Ok(match decoded {
        Ok(d) => Some(d),
        Err(e) => {
            log::warn!("{}: image {i}: {}; texture ignored", path.display(), e.replace('\n', " "));
            None
        }
    })
}

/// The nodes to walk: the default scene's (or the first scene's), or with no scene every
/// node that is nobody's child. The hierarchy must be a forest (glTF §3.5.3): a node
/// with two parents, listed twice, or a root that is somebody's child is an error, so
/// the walk visits each node at most once and no instancing can multiply.
fn scene_roots(doc: &gltf::Document) -> Result<Vec<usize>, String> {
    let n = doc.nodes().len();
    let mut parent: Vec<Option<usize>> = vec![None; n];
    for node in doc.nodes() {
        for c in node.children() {
            let ci = c.index();
            let slot = parent
                .get_mut(ci)
                .ok_or_else(|| format!("node {} names missing child {ci}", node.index()))?;
            match *slot {
                Some(p) if p == node.index() => {
                    return Err(format!("node {ci} is listed twice as a child of node {p}"));
                }
                Some(p) => {
                    return Err(format!(
                        "node {ci} has two parents (nodes {p} and {}): glTF node hierarchies must be trees",
                        node.index()
                    ));
                }
                None => *slot = Some(node.index()),
            }
        }
    }
    let roots: Vec<usize> = match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(s) => s.nodes().map(|n| n.index()).collect(),
        None => (0..n).filter(|&i| parent[i].is_none()).collect(),
    };
    let mut seen = vec![false; n];
    for &r in &roots {
        match (parent.get(r), seen.get(r)) {
            (Some(Some(p)), _) if *p == r => {
                return Err(format!("node {r} is its own child (cyclic node hierarchy)"))
            }
            (Some(Some(p)), _) => {
                return Err(format!(
                    "scene root node {r} is a child of node {p} (cyclic or shared node hierarchy)"
                ))
            }
            (_, Some(true)) => return Err(format!("node {r} is listed twice in the scene")),
            (None, _) => return Err(format!("scene names missing node {r}")),
            _ => seen[r] = true,
        }
    }
    Ok(roots)
}

/// A point through a node's world transform, in f64.
fn apply(m: &DMat4, p: [f32; 3]) -> DVec3 {
    m.transform_point3(Vec3::from(p).as_dvec3())
}

/// Normal matrix applied to a normal: the inverse transpose of the upper 3×3, as the
/// cofactor matrix (columns `c1×c2, c2×c0, c0×c1` of the columns `c`), which is the inverse
/// transpose up to a positive or negative scale; the result is normalised and flipped by
/// the determinant's sign.
fn apply_normal(m: &DMat4, n: [f32; 3]) -> [f32; 3] {
    let (c0, c1, c2) = (m.x_axis.truncate(), m.y_axis.truncate(), m.z_axis.truncate());
    let cof = [c1.cross(c2), c2.cross(c0), c0.cross(c1)];
    // Expanded along the first row, as the cofactors' first components give it.
    let det = c0.x * cof[0].x + c1.x * cof[1].x + c2.x * cof[2].x;
    let s = if det < 0.0 { -1.0 } else { 1.0 };
    let n = Vec3::from(n).as_dvec3();
    let v = s * (cof[0] * n.x + cof[1] * n.y + cof[2] * n.z);
    let len = v.length();
    if len > 0.0 && len.is_finite() {
        (v / len).as_vec3().to_array()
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
    limits: &'a Limits,
}

/// Depth-first over the forest below `roots` with an explicit stack (a node chain as deep
/// as the file is long cannot overflow the thread's stack), in the order a recursive
/// pre-order walk would visit, so triangles keep their file order.
fn walk(ctx: &mut Ctx, doc: &gltf::Document, roots: &[usize]) -> Result<(), VoxelizeError> {
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    let mut visited = vec![false; nodes.len()];
    let mut instances = 0usize;
    let mut stack: Vec<(usize, DMat4)> = roots.iter().rev().map(|&r| (r, DMat4::IDENTITY)).collect();
    while let Some((i, parent)) = stack.pop() {
        let node = &nodes[i];
        // Unreachable for a forest; a guard should the checks above ever miss a case.
        if std::mem::replace(&mut visited[i], true) {
            return Err(VoxelizeError::input(
                ctx.path,
                format!("node {i} is reached twice (cyclic node hierarchy)"),
            ));
        }
        let local = Mat4::from_cols_array_2d(&node.transform().matrix()).as_dmat4();
        let world = parent * local;
        if !world.is_finite() {
            return Err(VoxelizeError::input(ctx.path, format!("node {i} has a non-finite transform")));
        }
        if let Some(mesh) = node.mesh() {
            instances += 1;
            if instances > ctx.limits.max_instances {
                let msg = limits::over("mesh instances", ctx.limits.max_instances, "--max-instances");
                return Err(VoxelizeError::input(ctx.path, msg));
            }
            for prim in mesh.primitives() {
                add_primitive(ctx, &world, mesh.index(), &prim)?;
            }
        }
        let children: Vec<usize> = node.children().map(|c| c.index()).collect();
        stack.extend(children.into_iter().rev().map(|c| (c, world)));
    }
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
    world: &DMat4,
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
    if ctx.tris.len().saturating_add(corners.len()) > ctx.limits.max_triangles {
        return Err(VoxelizeError::input(
            path,
            limits::over("triangles", ctx.limits.max_triangles, "--max-triangles"),
        ));
    }
    let needed = (ctx.tris.len() + corners.len()) as u64 * std::mem::size_of::<Tri>() as u64;
    if needed > ctx.limits.max_memory_bytes {
        let what = format!("{} triangles", ctx.tris.len() + corners.len());
        return Err(VoxelizeError::input(
            path,
            limits::over_memory(&what, needed, ctx.limits.max_memory_bytes),
        ));
    }
    let finite3 = |v: [f32; 3]| v.iter().all(|x| x.is_finite());
    let world_pos: Vec<Option<[f32; 3]>> = positions
        .iter()
        .map(|&p| {
            let w = apply(world, p).as_vec3().to_array();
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

/// An image as a texture with the sampler of `t`: RGBA8 (grey replicated, missing alpha
/// opaque, 16-bit channels rounded to 8 bits), RGB left sRGB-encoded.
fn convert_texture(img: &image::DynamicImage, t: &gltf::Texture) -> Texture {
    let rgba = img.to_rgba8();
    let (w, h) = rgba.dimensions();
    let texels = rgba.pixels().map(|p| p.0).collect();
    let s = t.sampler();
    let wrap = |m: gltf::texture::WrappingMode| match m {
        gltf::texture::WrappingMode::ClampToEdge => Wrap::Clamp,
        gltf::texture::WrappingMode::MirroredRepeat => Wrap::Mirror,
        gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
    };
    Texture {
        width: w,
        height: h,
        texels,
        wrap_s: wrap(s.wrap_s()),
        wrap_t: wrap(s.wrap_t()),
        nearest: s.mag_filter() == Some(gltf::texture::MagFilter::Nearest),
    }
}
