//! GPU recording of the binning stages: the kernels of `glsl/bin_*.comp`, their scratch
//! buffers and descriptor sets, and the command recording of key, sort, gather and the
//! scatter of the hits back.

use super::cpu::blocks;
use super::{BinningConfig, BinningMode};
use crate::abi::push::{BinKeyPush, BinPermutePush, BinRadixPush, BinScanPush, BinTilePush};
use crate::abi::Kernel;
use crate::constants::{BIN_BLOCK, BIN_TILE_RAYS, BIN_WORKGROUP, RADIX_BINS, RADIX_BITS};
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, MemoryKind, Recorder, Resource};
use crate::render::error::{RenderError, RenderResult};
use crate::render::trace::{GpuRay, HIT_BYTES, RAY_BYTES};

/// What one radix pass wrote on the GPU.
#[derive(Debug, Clone, Default)]
pub struct PassTrace {
    /// Digit counts of the pass.
    pub histogram: Vec<u32>,
    /// The scanned histogram.
    pub offsets: Vec<u32>,
    /// Keys and indices after the scatter.
    pub keys: Vec<u32>,
    /// Ray indices after the scatter (paired with `keys`).
    pub indices: Vec<u32>,
}

/// Intermediate buffers of one GPU binning run, read back (tests compare them with the
/// CPU twins).
#[derive(Debug, Clone, Default)]
pub struct StageTrace {
    /// Output of `bin_key`.
    pub keys: Vec<u32>,
    /// Per radix pass.
    pub passes: Vec<PassTrace>,
    /// The final permutation.
    pub permutation: Vec<u32>,
}

/// The stages of [`Binner::record_sort_marked`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SortStage {
    /// `bin_key` done.
    Key,
    /// The radix passes (or the tile sort) done: the permutation is ready.
    Sort,
    /// The rays gathered into sorted order.
    Gather,
}

/// The descriptor sets binding one caller's ray and hit buffers to a [`Binner`].
pub struct BinningBinding {
    key: DescriptorSet,
    /// Gather rays → sorted rays, with the permutation in buffer A or B.
    gather: [DescriptorSet; 2],
    /// Sorted hits → caller's hits, with the permutation in buffer A or B.
    unpermute: [DescriptorSet; 2],
}

/// The binning kernels and their scratch buffers for up to `capacity` rays.
pub struct Binner {
    key: ComputeKernel,
    hist: ComputeKernel,
    scan: ComputeKernel,
    scatter: ComputeKernel,
    tile: ComputeKernel,
    gather: ComputeKernel,
    unpermute: ComputeKernel,
    keys: [Buffer; 2],
    indices: [Buffer; 2],
    histogram: Buffer,
    offsets: Buffer,
    sorted_rays: Buffer,
    sorted_hits: Buffer,
    hist_sets: [DescriptorSet; 2],
    scan_set: DescriptorSet,
    scatter_sets: [DescriptorSet; 2],
    tile_set: DescriptorSet,
    capacity: u32,
}

const STORAGE: vk::BufferUsageFlags = vk::BufferUsageFlags::STORAGE_BUFFER;

impl Binner {
    /// Kernels and scratch buffers for up to `capacity` rays per trace.
    pub fn new(ctx: &GpuContext, capacity: u32) -> RenderResult<Self> {
        let max = ctx.info().max_compute_work_group_count[0] as u64 * BIN_BLOCK as u64;
        if capacity == 0 || capacity as u64 > max {
            return Err(RenderError::InvalidArgument(format!(
                "binning capacity {capacity}: expected 1..={max}"
            )));
        }
        let key = ctx.kernel(Kernel::BinKey)?;
        let hist = ctx.kernel(Kernel::BinHistogram)?;
        let scan = ctx.kernel(Kernel::BinScan)?;
        let scatter = ctx.kernel(Kernel::BinScatter)?;
        let tile = ctx.kernel(Kernel::BinTile)?;
        let gather = ctx.kernel(Kernel::BinPermute)?;
        let unpermute = ctx.kernel(Kernel::BinPermuteScatter)?;
        let n = capacity as u64;
        let buf = |name: &str, bytes: u64| ctx.create_buffer(name, bytes, STORAGE, MemoryKind::DeviceLocal);
        let keys = [buf("binning keys A", n * 4)?, buf("binning keys B", n * 4)?];
        let indices = [buf("binning indices A", n * 4)?, buf("binning indices B", n * 4)?];
        let hist_words = blocks(capacity as usize) as u64 * RADIX_BINS as u64;
        let histogram = buf("binning histogram", hist_words * 4)?;
        let offsets = buf("binning offsets", hist_words * 4)?;
        let sorted_rays = buf("binning sorted rays", n * RAY_BYTES)?;
        let sorted_hits = buf("binning sorted hits", n * HIT_BYTES)?;
        let b = Resource::Buffer;
        let hist_sets = [
            hist.descriptor_set_named(&[("Keys", b(&keys[0])), ("Hist", b(&histogram))])?,
            hist.descriptor_set_named(&[("Keys", b(&keys[1])), ("Hist", b(&histogram))])?,
        ];
        let scan_set = scan.descriptor_set_named(&[("Input", b(&histogram)), ("Output", b(&offsets))])?;
        let scatter_set = |from: usize, to: usize| {
            scatter.descriptor_set_named(&[
                ("KeysIn", b(&keys[from])),
                ("IndicesIn", b(&indices[from])),
                ("Offsets", b(&offsets)),
                ("KeysOut", b(&keys[to])),
                ("IndicesOut", b(&indices[to])),
            ])
        };
        let scatter_sets = [scatter_set(0, 1)?, scatter_set(1, 0)?];
        let tile_set = tile.descriptor_set_named(&[("Keys", b(&keys[0])), ("Perm", b(&indices[1]))])?;
        Ok(Binner {
            key,
            hist,
            scan,
            scatter,
            tile,
            gather,
            unpermute,
            keys,
            indices,
            histogram,
            offsets,
            sorted_rays,
            sorted_hits,
            hist_sets,
            scan_set,
            scatter_sets,
            tile_set,
            capacity,
        })
    }

    /// The most rays one binning pass takes.
    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    /// Rays in sorted order (input of the trace after [`Binner::record_sort`]).
    pub fn sorted_rays(&self) -> &Buffer {
        &self.sorted_rays
    }

    /// Where the trace writes its hits in sorted order (input of [`Binner::record_unpermute`]).
    pub fn sorted_hits(&self) -> &Buffer {
        &self.sorted_hits
    }

    /// Which indices buffer (A = 0, B = 1) holds the permutation of `cfg`.
    fn perm_slot(cfg: &BinningConfig) -> usize {
        if cfg.is_tiled() {
            1
        } else {
            (cfg.radix_passes() % 2) as usize
        }
    }

    /// The permutation buffer of `cfg` after [`Binner::record_sort`].
    pub fn permutation_buffer(&self, cfg: &BinningConfig) -> &Buffer {
        &self.indices[Self::perm_slot(cfg)]
    }

    /// Sets for a caller's `rays` (read by the key and gather stages) and `hits` (written
    /// by the unpermute stage).
    pub fn bind(&self, rays: &Buffer, hits: &Buffer) -> RenderResult<BinningBinding> {
        let b = Resource::Buffer;
        Ok(BinningBinding {
            key: self.key.descriptor_set_named(&[
                ("Rays", b(rays)),
                ("Keys", b(&self.keys[0])),
                ("Indices", b(&self.indices[0])),
            ])?,
            gather: [
                self.gather.descriptor_set_named(&[
                    ("Input", b(rays)),
                    ("Perm", b(&self.indices[0])),
                    ("Output", b(&self.sorted_rays)),
                ])?,
                self.gather.descriptor_set_named(&[
                    ("Input", b(rays)),
                    ("Perm", b(&self.indices[1])),
                    ("Output", b(&self.sorted_rays)),
                ])?,
            ],
            unpermute: [
                self.unpermute.descriptor_set_named(&[
                    ("Input", b(&self.sorted_hits)),
                    ("Perm", b(&self.indices[0])),
                    ("Output", b(hits)),
                ])?,
                self.unpermute.descriptor_set_named(&[
                    ("Input", b(&self.sorted_hits)),
                    ("Perm", b(&self.indices[1])),
                    ("Output", b(hits)),
                ])?,
            ],
        })
    }

    fn check(&self, cfg: &BinningConfig, count: u32) -> RenderResult<()> {
        if count > self.capacity {
            return Err(RenderError::InvalidArgument(format!(
                "{count} rays exceed the binning capacity {}",
                self.capacity
            )));
        }
        if cfg.mode == BinningMode::None {
            return Err(RenderError::InvalidArgument("binning mode `none` records no passes".into()));
        }
        Ok(())
    }

    fn record_keys(
        &self,
        rec: &mut Recorder<'_>,
        cfg: &BinningConfig,
        set: &DescriptorSet,
        count: u32,
    ) -> RenderResult<()> {
        let push = BinKeyPush {
            ray_count: count,
            mode: cfg.mode.code(),
            dir_res: cfg.dir_res,
            key_bits: cfg.key_bits(),
        };
        rec.dispatch_pass("bin key", &self.key.pipeline, &[set], bytemuck::bytes_of(&push), groups(count))?;
        rec.compute_to_compute_barrier();
        Ok(())
    }

    fn record_pass(
        &self,
        rec: &mut Recorder<'_>,
        cfg: &BinningConfig,
        pass: u32,
        count: u32,
    ) -> RenderResult<()> {
        let nb = blocks(count as usize) as u32;
        let src = (pass % 2) as usize;
        let bins = cfg.pass_bins(pass);
        let push = BinRadixPush { ray_count: count, shift: pass * RADIX_BITS, blocks: nb, bins };
        rec.dispatch_pass(
            "bin histogram",
            &self.hist.pipeline,
            &[&self.hist_sets[src]],
            bytemuck::bytes_of(&push),
            [nb, 1, 1],
        )?;
        rec.compute_to_compute_barrier();
        let scan_push = BinScanPush { count: nb * bins };
        rec.dispatch_pass(
            "bin scan",
            &self.scan.pipeline,
            &[&self.scan_set],
            bytemuck::bytes_of(&scan_push),
            [1, 1, 1],
        )?;
        rec.compute_to_compute_barrier();
        rec.dispatch_pass(
            "bin scatter",
            &self.scatter.pipeline,
            &[&self.scatter_sets[src]],
            bytemuck::bytes_of(&push),
            [nb, 1, 1],
        )?;
        rec.compute_to_compute_barrier();
        Ok(())
    }

    fn record_tile(&self, rec: &mut Recorder<'_>, count: u32) -> RenderResult<()> {
        let push = BinTilePush { ray_count: count };
        let g = count.div_ceil(BIN_TILE_RAYS).max(1);
        rec.dispatch_pass(
            "bin tile",
            &self.tile.pipeline,
            &[&self.tile_set],
            bytemuck::bytes_of(&push),
            [g, 1, 1],
        )?;
        rec.compute_to_compute_barrier();
        Ok(())
    }

    /// Records key → sort → gather: afterwards [`Binner::sorted_rays`] holds the `count`
    /// rays of `binding` in binned order. The caller orders the ray writes before it.
    pub fn record_sort(
        &self,
        rec: &mut Recorder<'_>,
        cfg: &BinningConfig,
        binding: &BinningBinding,
        count: u32,
    ) -> RenderResult<()> {
        self.record_sort_marked(rec, cfg, binding, count, &mut |_, _| Ok(()))
    }

    /// [`Binner::record_sort`] with `mark(rec, stage)` called after each of its three
    /// stages ([`SortStage`]), e.g. to write timestamps.
    pub fn record_sort_marked(
        &self,
        rec: &mut Recorder<'_>,
        cfg: &BinningConfig,
        binding: &BinningBinding,
        count: u32,
        mark: &mut dyn FnMut(&mut Recorder<'_>, SortStage) -> RenderResult<()>,
    ) -> RenderResult<()> {
        self.check(cfg, count)?;
        if count > 0 {
            self.record_keys(rec, cfg, &binding.key, count)?;
        }
        mark(rec, SortStage::Key)?;
        if count > 0 {
            if cfg.is_tiled() {
                self.record_tile(rec, count)?;
            } else {
                for pass in 0..cfg.radix_passes() {
                    self.record_pass(rec, cfg, pass, count)?;
                }
            }
        }
        mark(rec, SortStage::Sort)?;
        if count > 0 {
            let push = BinPermutePush { count, vec4s_per_item: (RAY_BYTES / 16) as u32 };
            rec.dispatch_pass(
                "bin gather rays",
                &self.gather.pipeline,
                &[&binding.gather[Self::perm_slot(cfg)]],
                bytemuck::bytes_of(&push),
                groups(count),
            )?;
            rec.compute_to_compute_barrier();
        }
        mark(rec, SortStage::Gather)?;
        Ok(())
    }

    /// Records the scatter of [`Binner::sorted_hits`] back to the caller's hit buffer, in
    /// the original ray order. The caller orders the trace before it.
    pub fn record_unpermute(
        &self,
        rec: &mut Recorder<'_>,
        cfg: &BinningConfig,
        binding: &BinningBinding,
        count: u32,
    ) -> RenderResult<()> {
        self.check(cfg, count)?;
        if count == 0 {
            return Ok(());
        }
        let push = BinPermutePush { count, vec4s_per_item: (HIT_BYTES / 16) as u32 };
        rec.dispatch_pass(
            "bin unpermute hits",
            &self.unpermute.pipeline,
            &[&binding.unpermute[Self::perm_slot(cfg)]],
            bytemuck::bytes_of(&push),
            groups(count),
        )?;
        Ok(())
    }

    /// Runs every stage of `cfg` on `rays` in its own submission and reads back what each
    /// stage wrote (tests).
    pub fn run_stages(
        &self,
        ctx: &GpuContext,
        rays: &[GpuRay],
        cfg: &BinningConfig,
    ) -> RenderResult<StageTrace> {
        let count = u32::try_from(rays.len())
            .map_err(|_| RenderError::InvalidArgument(format!("{} rays", rays.len())))?;
        self.check(cfg, count)?;
        let mut trace = StageTrace::default();
        if count == 0 {
            return Ok(trace);
        }
        let ray_buf = ctx.upload_buffer("binning test rays", rays, STORAGE)?;
        let dummy_hits = ctx.create_buffer(
            "binning test hits",
            count as u64 * HIT_BYTES,
            STORAGE,
            MemoryKind::DeviceLocal,
        )?;
        let binding = self.bind(&ray_buf, &dummy_hits)?;
        let gpu = |e: RenderError| match e {
            RenderError::Gpu(g) => g,
            other => crate::gpu::GpuError::InvalidArgument(other.to_string()),
        };
        let n = count as usize;
        ctx.one_shot("bin key", |rec| self.record_keys(rec, cfg, &binding.key, count).map_err(gpu))?;
        trace.keys = ctx.read_buffer::<u32>(&self.keys[0])?[..n].to_vec();
        if cfg.is_tiled() {
            ctx.one_shot("bin tile", |rec| self.record_tile(rec, count).map_err(gpu))?;
        } else {
            for pass in 0..cfg.radix_passes() {
                let hist_words = blocks(n) * cfg.pass_bins(pass) as usize;
                ctx.one_shot("bin pass", |rec| self.record_pass(rec, cfg, pass, count).map_err(gpu))?;
                let dst = ((pass + 1) % 2) as usize;
                trace.passes.push(PassTrace {
                    histogram: ctx.read_buffer::<u32>(&self.histogram)?[..hist_words].to_vec(),
                    offsets: ctx.read_buffer::<u32>(&self.offsets)?[..hist_words].to_vec(),
                    keys: ctx.read_buffer::<u32>(&self.keys[dst])?[..n].to_vec(),
                    indices: ctx.read_buffer::<u32>(&self.indices[dst])?[..n].to_vec(),
                });
            }
        }
        trace.permutation = ctx.read_buffer::<u32>(self.permutation_buffer(cfg))?[..n].to_vec();
        Ok(trace)
    }
}

/// Workgroups of a one-ray-per-invocation binning dispatch.
fn groups(count: u32) -> [u32; 3] {
    [count.div_ceil(BIN_WORKGROUP).max(1), 1, 1]
}
