//! The query batch on the GPU (`glsl/query.comp`): point occupancy and segment casts, in
//! octree space, one thread per query. [`cpu_answer`] is its CPU twin, record for record;
//! [`GpuQueries::answer`] turns records back into the [`Answer`]s of the CPU queries.

use super::ops::{Answer, Op};
use super::{occupancy_level, Query, QueryError, VoxelRef};
use crate::abi::push::QueryPush;
use crate::abi::query::{
    QueryAnswer, QueryItem, QUERY_ANSWER_BYTES, QUERY_FAULT, QUERY_OCCUPIED, QUERY_SEGMENT,
};
use crate::abi::{address_words, Hit, Kernel};
use crate::constants::{FACE_NONE, S_MAX};
use crate::format::query::{locate, Lookup};
use crate::format::raycast::{cast_ray, CastOptions, Ray};
use crate::gpu::ash::vk;
use crate::gpu::{ComputeKernel, GpuContext, MemoryKind, Resource};
use crate::render::cpu::entered_face;
use crate::render::trace::trace_groups;
use crate::render::{GpuScene, RenderError, RenderResult};

/// Queries per dispatch: keeps each buffer far below `maxStorageBufferRange`.
pub const BATCH: usize = 1 << 20;

/// The kernel answers this op (the others stay on the CPU).
pub fn on_gpu(op: &Op) -> bool {
    matches!(op, Op::Occupied { .. } | Op::Segment { .. } | Op::Ray { .. })
}

/// The kernel's record of `op`, validated as the CPU query validates it; `None` for an op
/// the kernel does not answer (or a segment without length, which is a point query).
pub fn item(q: &Query, op: &Op) -> Result<Option<QueryItem>, QueryError> {
    Ok(match *op {
        Op::Occupied { p, level } => {
            super::finite(&p, "point")?;
            Some(QueryItem {
                a: q.cube().to_octree(p),
                op: QUERY_OCCUPIED,
                b: [0.0; 3],
                level: occupancy_level(level)?,
            })
        }
        Op::Segment { a, b } => segment_item(q, a, b)?,
        Op::Ray { origin, dir, max } => {
            let (a, b) = q.ray_segment(origin, dir, max)?;
            segment_item(q, a, b)?
        }
        _ => None,
    })
}

fn segment_item(q: &Query, a: [f32; 3], b: [f32; 3]) -> Result<Option<QueryItem>, QueryError> {
    super::finite(&a, "segment start")?;
    super::finite(&b, "segment end")?;
    Ok(q.segment_ray(a, b).map(|r| QueryItem { a: r.o, op: QUERY_SEGMENT, b: r.d, level: 0 }))
}

/// What `glsl/query.comp` writes for `item` (the CPU twin of the kernel).
pub fn cpu_answer(words: &[u32], root: u32, item: &QueryItem) -> QueryAnswer {
    let fault = QueryAnswer { a: [QUERY_FAULT, 0, 0, 0], b: [0, 0, 0, QUERY_FAULT] };
    match item.op {
        QUERY_OCCUPIED => match locate(words, root, item.a, item.level) {
            Ok(Lookup::Voxel(v)) => {
                QueryAnswer { a: [1, v.node, v.child | v.level << 3 | u32::from(v.leaf) << 8, 0], b: [0; 4] }
            }
            Ok(_) => QueryAnswer::default(),
            Err(_) => QueryAnswer { a: [QUERY_FAULT, 0, 0, 0], b: [0; 4] },
        },
        QUERY_SEGMENT => {
            let ray = Ray::new(item.a, item.b);
            let options = CastOptions { contours: false, ..CastOptions::default() };
            match cast_ray(words, root, &ray, &options) {
                Ok(r) => {
                    let face = if r.hit { entered_face(&ray, &r) } else { FACE_NONE };
                    let t = if r.hit { r.t } else { 2.0 };
                    let hit = Hit {
                        t,
                        node: r.node,
                        child: r.child,
                        scale: r.scale.min(31),
                        face,
                        iterations: r.iterations,
                    };
                    QueryAnswer {
                        a: hit.pack(),
                        b: [r.pos[0].to_bits(), r.pos[1].to_bits(), r.pos[2].to_bits(), 1],
                    }
                }
                Err(_) => fault,
            }
        }
        _ => fault,
    }
}

/// The answer of `op` from its record (`item` is what was sent).
pub fn decode(q: &Query, op: &Op, item: &QueryItem, ans: &QueryAnswer) -> Result<Answer, QueryError> {
    if ans.a[0] == QUERY_FAULT && item.op == QUERY_OCCUPIED || ans.b[3] == QUERY_FAULT {
        return Err(QueryError::Fault);
    }
    Ok(match item.op {
        QUERY_OCCUPIED => Answer::Occupied((ans.a[0] == 1).then(|| {
            let level = (ans.a[2] >> 3) & 31;
            let coords = item.a.map(|v| (v.to_bits() - 0x3F80_0000) >> (S_MAX - level.min(S_MAX)));
            VoxelRef { level, coords, node: ans.a[1], child: ans.a[2] & 7, leaf: (ans.a[2] >> 8) & 1 != 0 }
        })),
        _ => {
            let (a, b) = match *op {
                Op::Segment { a, b } => (a, b),
                Op::Ray { origin, dir, max } => q.ray_segment(origin, dir, max)?,
                _ => return Err(QueryError::BadInput(format!("{} is not a GPU query", op.name()))),
            };
            let h = Hit::unpack(ans.a);
            let pos = [f32::from_bits(ans.b[0]), f32::from_bits(ans.b[1]), f32::from_bits(ans.b[2])];
            let ray = Ray::new(item.a, item.b);
            Answer::Segment(q.segment_hit(a, b, &ray, h.hit(), h.t, pos, h.scale, h.node, h.child))
        }
    })
}

/// The query kernel, ready to dispatch batches on one scene.
pub struct GpuQueries {
    kernel: ComputeKernel,
}

impl GpuQueries {
    /// The kernel on `ctx`.
    pub fn new(ctx: &GpuContext) -> RenderResult<Self> {
        Ok(GpuQueries { kernel: ctx.kernel(Kernel::Query)? })
    }

    /// The records of `items`, in order (one submission per [`BATCH`]).
    pub fn run(
        &self,
        ctx: &GpuContext,
        scene: &GpuScene,
        items: &[QueryItem],
    ) -> RenderResult<Vec<QueryAnswer>> {
        let mut out = Vec::with_capacity(items.len());
        for chunk in items.chunks(BATCH) {
            let count = chunk.len() as u32;
            let input = ctx.upload_buffer("query items", chunk, vk::BufferUsageFlags::STORAGE_BUFFER)?;
            let answers = ctx.create_buffer(
                "query answers",
                count as u64 * QUERY_ANSWER_BYTES,
                vk::BufferUsageFlags::STORAGE_BUFFER,
                MemoryKind::Readback,
            )?;
            let set = self.kernel.descriptor_set_named(&[
                ("Queries", Resource::Buffer(&input)),
                ("Answers", Resource::Buffer(&answers)),
            ])?;
            let push = QueryPush {
                words_addr: address_words(scene.words_address()),
                root: scene.root(),
                count,
                word_count: scene.bounds()[0],
                pad0: 0,
            };
            ctx.one_shot("query", |rec| {
                rec.dispatch_pass(
                    "query",
                    &self.kernel.pipeline,
                    &[&set],
                    bytemuck::bytes_of(&push),
                    trace_groups(count),
                )?;
                rec.to_host_barrier();
                Ok(())
            })
            .map_err(RenderError::from)?;
            out.extend(answers.read::<QueryAnswer>()?);
        }
        Ok(out)
    }
}
