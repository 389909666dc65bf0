//! The edited scene the overlay tests share: a depth-7 octree (a ball, a slab along the
//! bottom face and scattered voxels, small blocks so far pointers join them) and random
//! brushes placed on brick boundaries, across the cube's faces or anywhere.

use esvo::edit::{Edit, Shape};
use esvo::format::{
    build, morton_encode, AttributeMode, Attributes, BuildError, BuildOptions, Cube, LeafVoxel, SourceNode,
    ValidOctree, VoxelSource,
};
use rand::{Rng, SeedableRng};

pub const DEPTH: u32 = 7;
pub const CUBE: Cube = Cube { origin: [-0.3, 0.2, 0.1], size: 2.0 };

/// A random colour and a random unit normal facing +z.
pub fn random_attributes(rng: &mut impl Rng) -> Attributes {
    let n = [rng.gen_range(-1.0f32..1.0), rng.gen_range(-1.0f32..1.0), rng.gen_range(0.1f32..1.0)];
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    Attributes { rgba: [rng.gen(), rng.gen(), rng.gen(), 255], normal: n.map(|c| c / l), material: 0 }
}

/// A source with leaves at any level, in pre-order.
struct Nodes(Vec<SourceNode>);

impl VoxelSource for Nodes {
    fn depth(&self) -> u32 {
        DEPTH
    }
    fn visit(&self, _: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError> {
        Err(BuildError::Source("adaptive only".into()))
    }
    fn visit_nodes(
        &self,
        sink: &mut dyn FnMut(SourceNode) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        self.0.iter().try_for_each(|n| sink(*n))
    }
}

/// The base octree (palette attributes, 256-dword blocks). The full-depth leaves take one
/// of `looks` random attributes by 16³ region. With `coarse`, leaves above full depth too
/// (16³ voxels: one inside the ball, one on the slab and a cube face, one in a corner; and
/// 4³ ones), which a carve must open voxel by voxel.
pub fn base(seed: u64, coarse: bool, looks: usize) -> ValidOctree {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let n = 1u32 << DEPTH;
    let c = n as f32 / 2.0;
    let mut big: Vec<(u32, u64)> = Vec::new();
    if coarse {
        big.extend([(3, 0), (3, morton_encode(7, 0, 3)), (3, morton_encode(3, 3, 3))]);
        big.extend(
            (0..12).map(|_| {
                (5, morton_encode(rng.gen_range(0..32), rng.gen_range(0..32), rng.gen_range(0..32)))
            }),
        );
    }
    // The 4³ leaves that lie inside a 16³ one are dropped (a leaf has no leaf inside).
    let top: Vec<(u32, u64)> = big.iter().copied().filter(|&(l, _)| l == 3).collect();
    big.retain(|&(l, code)| l == 3 || !top.iter().any(|&(l2, c2)| code >> (3 * (l - l2)) == c2));
    big.sort_unstable();
    big.dedup();
    let inside_big = |m: u64| big.iter().any(|&(l, code)| m >> (3 * (DEPTH - l)) == code);
    let mut nodes: Vec<SourceNode> = big
        .iter()
        .map(|&(level, code)| SourceNode {
            level,
            code,
            leaf: Some(random_attributes(&mut rng)),
            contour: None,
        })
        .collect();
    let looks: Vec<Attributes> = (0..looks.max(1)).map(|_| random_attributes(&mut rng)).collect();
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let r = ((x as f32 + 0.5 - c).powi(2)
                    + (y as f32 + 0.5 - c).powi(2)
                    + (z as f32 + 0.5 - c).powi(2))
                .sqrt();
                let m = morton_encode(x, y, z);
                if (r < 0.3 * n as f32 || y < 4 || rng.gen_bool(0.002)) && !inside_big(m) {
                    let look = looks[((x / 16 + 3 * (y / 16) + 5 * (z / 16)) as usize) % looks.len()];
                    nodes.push(SourceNode { level: DEPTH, code: m, leaf: Some(look), contour: None });
                }
            }
        }
    }
    nodes.sort_by_key(|s| (s.code << (3 * (DEPTH - s.level)), s.level));
    let options = BuildOptions {
        cube: CUBE,
        attributes: AttributeMode::Palette,
        block_dwords: 256,
        ..Default::default()
    };
    build(&Nodes(nodes), &options).expect("build").into_valid().expect("valid")
}

/// A random fill, carve or paint (spheres up to `max_radius` voxels, boxes up to
/// `max_extent` voxels a side, single voxels) at a brick boundary, a cube face or anywhere;
/// with the brush's anchor point in world units.
pub fn random_edit(rng: &mut impl Rng, max_radius: f32, max_extent: f32) -> (Edit, [f32; 3]) {
    let n = (1u32 << DEPTH) as f32;
    let vs = CUBE.size / n;
    let coord = |rng: &mut dyn rand::RngCore, a: usize| -> f32 {
        let v = match rng.gen_range(0..4) {
            0 => (rng.gen_range(0..=(n as u32) / 8) * 8) as f32 + rng.gen_range(-1.0..1.0),
            1 => [0.0, n][rng.gen_range(0..2)] + rng.gen_range(-3.0..3.0),
            _ => rng.gen_range(-2.0..n + 2.0),
        };
        CUBE.origin[a] + v * vs
    };
    let p: [f32; 3] = std::array::from_fn(|a| coord(rng, a));
    let shape = match rng.gen_range(0..10) {
        0..=4 => Shape::Sphere { center: p, radius: rng.gen_range(0.0..max_radius) * vs },
        5..=7 => {
            let ext: [f32; 3] = std::array::from_fn(|_| rng.gen_range(0.0..max_extent) * vs);
            Shape::Box { min: p, max: std::array::from_fn(|a| p[a] + ext[a]) }
        }
        _ => Shape::Voxel(p),
    };
    let a = random_attributes(rng);
    let e = match rng.gen_range(0..3) {
        0 => Edit::fill(shape, a),
        1 => Edit::carve(shape),
        _ => Edit::paint(shape, a.rgba),
    };
    (e, p)
}
