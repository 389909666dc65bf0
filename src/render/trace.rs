//! The trace pass: `glsl/trace.comp` on a buffer of rays, writing one G-buffer record per
//! ray. Every ray type (primary, shadow, AO) goes through it.

use super::error::{RenderError, RenderResult};
use super::gpu_scene::GpuScene;
use crate::abi::push::TracePush;
use crate::abi::{address_words, Kernel};
use crate::constants::{TRACE_GROUPS_X, WORKGROUP_SIZE};
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, MemoryKind, Recorder, Resource};

/// A decoded G-buffer record (`glsl/include/hit.glsl`).
pub use crate::abi::Hit as TraceHit;
/// One ray as the kernels store it (`struct Ray` in `glsl/include/ray.glsl`).
pub use crate::abi::Ray as GpuRay;
pub use crate::abi::{face_normal, HIT_BYTES, RAY_BYTES};

/// The trace kernel for one scene flavour (with or without contours).
pub struct Tracer {
    kernel: ComputeKernel,
    contours: bool,
}

impl Tracer {
    /// The kernel variant for `scene` (`trace.contours` when it has contours).
    pub fn new(ctx: &GpuContext, scene: &GpuScene) -> RenderResult<Self> {
        Self::with_contours(ctx, scene.has_contours())
    }

    /// The trace kernel with (`contours`) or without contour intersection.
    pub fn with_contours(ctx: &GpuContext, contours: bool) -> RenderResult<Self> {
        let kernel = ctx.kernel(if contours { Kernel::TraceContours } else { Kernel::Trace })?;
        Ok(Tracer { kernel, contours })
    }

    /// Whether the kernel intersects contours.
    pub fn contours(&self) -> bool {
        self.contours
    }

    /// The descriptor set binding `rays` (read) and `hits` (written).
    pub fn bind(&self, rays: &Buffer, hits: &Buffer) -> RenderResult<DescriptorSet> {
        Ok(self
            .kernel
            .descriptor_set_named(&[("Rays", Resource::Buffer(rays)), ("Hits", Resource::Buffer(hits))])?)
    }

    /// Records one labelled trace dispatch of `ray_count` rays through `set`. The caller
    /// orders it against the writes of the rays and the reads of the hits.
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        scene: &GpuScene,
        set: &DescriptorSet,
        ray_count: u32,
    ) -> RenderResult<()> {
        if scene.has_contours() != self.contours {
            return Err(RenderError::InvalidArgument(format!(
                "trace kernel (contours {}) used on a scene with contours {}",
                self.contours,
                scene.has_contours()
            )));
        }
        if ray_count == 0 {
            return Ok(());
        }
        let push = trace_push(scene, ray_count);
        rec.dispatch_pass(
            label,
            &self.kernel.pipeline,
            &[set],
            bytemuck::bytes_of(&push),
            trace_groups(ray_count),
        )?;
        Ok(())
    }

    /// Traces `rays` in one submission and returns their G-buffer records (tests, `esvo
    /// cast --device gpu`, tools).
    pub fn trace(&self, ctx: &GpuContext, scene: &GpuScene, rays: &[GpuRay]) -> RenderResult<Vec<[u32; 4]>> {
        let Some(shot) = OneShotTrace::new(ctx, "trace", rays, 1)? else {
            return Ok(Vec::new());
        };
        let set = self.bind(&shot.rays, &shot.outputs[0])?;
        let out = shot.run(ctx, |rec| self.record(rec, "trace", scene, &set, shot.count))?;
        Ok(records(&out[0]))
    }
}

/// The buffers of a trace in one submission ([`Tracer::trace`] and its DAG and overlay
/// siblings): the uploaded rays and `outputs` read-back buffers of [`HIT_BYTES`] a ray.
pub(crate) struct OneShotTrace {
    pub count: u32,
    pub rays: Buffer,
    pub outputs: Vec<Buffer>,
    name: &'static str,
}

impl OneShotTrace {
    /// The buffers for `rays` (`None` when there are none to trace).
    pub fn new(
        ctx: &GpuContext,
        name: &'static str,
        rays: &[GpuRay],
        outputs: usize,
    ) -> RenderResult<Option<Self>> {
        if rays.is_empty() {
            return Ok(None);
        }
        let count = u32::try_from(rays.len())
            .map_err(|_| RenderError::InvalidArgument(format!("{} rays in one trace", rays.len())))?;
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let rays = ctx.upload_buffer(&format!("{name} rays"), rays, usage)?;
        let outputs = (0..outputs)
            .map(|k| {
                let label = format!("{name} output {k}");
                ctx.create_buffer(&label, count as u64 * HIT_BYTES, usage, MemoryKind::Readback)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Some(Self { count, rays, outputs, name }))
    }

    /// Records `record` and a host barrier, submits, waits, and reads every output back.
    pub fn run(
        &self,
        ctx: &GpuContext,
        record: impl FnOnce(&mut Recorder<'_>) -> RenderResult<()>,
    ) -> RenderResult<Vec<Vec<u32>>> {
        let mut failed = None;
        ctx.one_shot(self.name, |rec| {
            if let Err(e) = record(rec) {
                failed = Some(e);
                return Err(crate::gpu::GpuError::InvalidArgument(format!("{} not recorded", self.name)));
            }
            rec.to_host_barrier();
            Ok(())
        })
        .map_err(|e| failed.take().unwrap_or(RenderError::Gpu(e)))?;
        self.outputs.iter().map(|b| Ok(b.read::<u32>()?)).collect()
    }
}

/// The 4-word records of a read-back hit buffer.
pub(crate) fn records(words: &[u32]) -> Vec<[u32; 4]> {
    words.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect()
}

/// The push constants of the trace kernels (production and profiled) for `scene`.
pub(crate) fn trace_push(scene: &GpuScene, ray_count: u32) -> TracePush {
    TracePush {
        words_addr: address_words(scene.words_address()),
        root: scene.root(),
        ray_count,
        word_count: scene.bounds()[0],
        pad0: 0,
    }
}

/// Workgroups of a trace dispatch: a 2-D grid, `TRACE_GROUPS_X` wide at most.
pub fn trace_groups(ray_count: u32) -> [u32; 3] {
    let groups = ray_count.div_ceil(WORKGROUP_SIZE);
    let x = groups.clamp(1, TRACE_GROUPS_X);
    [x, groups.div_ceil(x).max(1), 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_cover_every_ray() {
        for n in [1, 63, 64, 65, 64 * TRACE_GROUPS_X, 64 * TRACE_GROUPS_X + 1, 5_000_000] {
            let [x, y, _] = trace_groups(n);
            assert!(x as u64 * y as u64 * WORKGROUP_SIZE as u64 >= n as u64);
            assert!(x <= TRACE_GROUPS_X && y <= 65535);
        }
        let record = [2.0f32.to_bits(), 7, 5 | (20 << 3) | (3 << 8), 9];
        let h = TraceHit::unpack(record);
        assert_eq!((h.child, h.scale, h.face, h.iterations, h.hit()), (5, 20, 3, 9, false));
        assert_eq!(h.pack(), record);
        assert_eq!(TraceHit::EMPTY.pack(), [2.0f32.to_bits(), 0, (31 << 3) | (6 << 8), 0]);
        assert_eq!(face_normal(3), [0.0, -1.0, 0.0]);
        assert_eq!(face_normal(6), [0.0; 3]);
    }
}
