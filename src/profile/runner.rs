//! The study: for every camera of a set, every ray type × binning mode is binned, traced
//! with the production kernel under timestamps (median of the repetitions) and once more
//! with the profiling kernel for the counters.

use super::counters::{subgroup_efficiency, EventCounts};
use super::error::{to_gpu, ProfileError, ProfileResult};
use super::rays::{primary_rays, RayType, SecondaryRays};
use super::simulate::{simulate, EventLog, MAX_SIMULATED_WIDTH};
use super::tracer::{ProfiledTracer, UnbinningTracer};
use crate::constants::COUNTER_WORDS;
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, DescriptorSet, GpuContext, MemoryKind, QueryKind};
use crate::render::binning::{is_permutation, Binner, BinningConfig, BinningMode, SortStage};
use crate::render::trace::HIT_BYTES;
use crate::render::{pixel_of_ray, Camera, GpuRay, GpuScene, TraceHit, Tracer};
use glam::Vec3;

const STORAGE: vk::BufferUsageFlags = vk::BufferUsageFlags::STORAGE_BUFFER;

/// Width of one bin of the per-ray iteration histogram, and the number of bins (the last
/// one collects everything above).
pub const ITER_HIST_BIN: u32 = 8;
/// Bins of the per-ray iteration histogram.
pub const ITER_HIST_BINS: usize = 40;

/// What to measure.
#[derive(Debug, Clone)]
pub struct ProfileOptions {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Ray types to measure.
    pub ray_types: Vec<RayType>,
    /// Binning modes to measure (`none` is always measured, first).
    pub modes: Vec<BinningMode>,
    /// Octahedral direction bins per side of the direction-keyed modes.
    pub dir_res: u32,
    /// Name of the camera set, for the report.
    pub camera_set: String,
    /// The cameras.
    pub cameras: Vec<Camera>,
    /// Timed repetitions per measurement (the minimum is reported).
    pub repetitions: u32,
    /// Unit vector toward the sun (shadow rays).
    pub sun_dir: Vec3,
    /// Seed of the AO and diffuse directions.
    pub seed: u32,
    /// LOD footprint of the primary rays in pixels (`FrameSettings::lod_scale`; 0: leaves).
    pub lod_scale: f32,
    /// Warp widths to predict with the CPU twin's events (`--simulate-width`; empty: none).
    pub simulate_widths: Vec<u32>,
}

/// Per-pixel images of one measurement (first camera only).
#[derive(Debug, Clone)]
pub struct Heatmaps {
    /// Loop iterations of each pixel's ray (None: no ray).
    pub iterations: Vec<Option<u32>>,
    /// Loop efficiency of the subgroup that traced each pixel's ray.
    pub subgroup_efficiency: Vec<Option<f64>>,
}

/// One camera × ray type × binning mode.
#[derive(Debug, Clone)]
pub struct Measurement {
    /// Index of the camera in the set.
    pub camera: usize,
    /// Ray type.
    pub ray_type: RayType,
    /// Binning mode.
    pub binning: BinningMode,
    /// Non-empty rays traced.
    pub rays: u64,
    /// Milliseconds (minimum over the repetitions): key, sort (radix passes or tile sort),
    /// gather, the trace, the scatter of the hits back; `sort_ms` = key + sort + gather.
    pub key_ms: f64,
    /// Radix passes or tile sort.
    pub radix_ms: f64,
    /// Gather of the rays into sorted order.
    pub gather_ms: f64,
    /// Key, sort and gather together.
    pub sort_ms: f64,
    /// The trace.
    pub trace_ms: f64,
    /// Scatter of the hits back to ray order.
    pub unpermute_ms: f64,
    /// Divergence counters of the trace.
    pub counts: EventCounts,
    /// Σ per-ray iterations and hits over the non-empty rays.
    pub iterations: u64,
    /// Rays that hit.
    pub hits: u64,
    /// Whether every ray's record equals the one traced without binning (None for `none`).
    pub hits_match_none: Option<bool>,
    /// Whether the GPU permutation held every ray exactly once (true for `none`).
    pub permutation_ok: bool,
    /// Rays per iteration-count bin ([`ITER_HIST_BIN`] wide, [`ITER_HIST_BINS`] bins).
    pub iteration_histogram: Vec<u64>,
    /// Per-pixel images (first camera only; none when the permutation failed).
    pub heatmaps: Option<Heatmaps>,
    /// The counters predicted at each of [`ProfileOptions::simulate_widths`], same ray order.
    pub simulated: Vec<(u32, EventCounts)>,
}

/// The generation of a secondary ray type, for `fused` binning: the plain generator (timed
/// as the baseline) and the binned one, which writes the rays into the binner's sorted rays
/// and its permutation.
struct Generation<'s> {
    plain: &'s DescriptorSet,
    binned: &'s DescriptorSet,
    seed: u32,
}

/// GPU objects of a study.
pub struct Profiler<'a> {
    ctx: &'a GpuContext,
    scene: &'a GpuScene,
    tracer: Tracer,
    unbinning: UnbinningTracer,
    profiled: ProfiledTracer,
    secondary: SecondaryRays,
    binner: Binner,
    counters: Buffer,
    subgroup_size: u32,
    /// The scene's node words on the host, for the simulated widths.
    words: Option<&'a [u32]>,
}

impl<'a> Profiler<'a> {
    /// The kernels and buffers of a study of `scene` with `opts`.
    pub fn new(ctx: &'a GpuContext, scene: &'a GpuScene, opts: &ProfileOptions) -> ProfileResult<Self> {
        if opts.width == 0 || opts.height == 0 {
            return Err(ProfileError::InvalidArgument("image size must be at least 1x1".into()));
        }
        if !ctx.info().has("timestamps") {
            return Err(ProfileError::InvalidArgument(format!(
                "device '{}' has no timestamps",
                ctx.info().name
            )));
        }
        let capacity = crate::render::tiled_ray_count(opts.width, opts.height);
        crate::render::renderer::check_storage_binding(
            ctx,
            &format!("a {}x{} image", opts.width, opts.height),
            capacity as u64 * crate::render::trace::RAY_BYTES,
            "profile a smaller image (--size)",
        )?;
        Ok(Profiler {
            ctx,
            scene,
            tracer: Tracer::new(ctx, scene)?,
            unbinning: UnbinningTracer::new(ctx, scene)?,
            profiled: ProfiledTracer::new(ctx, scene)?,
            secondary: SecondaryRays::new(ctx, scene)?,
            binner: Binner::new(ctx, capacity)?,
            counters: ctx.create_buffer(
                "profile counters",
                COUNTER_WORDS as u64 * 4,
                STORAGE,
                MemoryKind::Readback,
            )?,
            subgroup_size: ctx.subgroup_size(),
            words: None,
        })
    }

    /// Enables the simulated widths of [`ProfileOptions::simulate_widths`]: `words` are the
    /// node words `scene` was uploaded from.
    pub fn with_words(mut self, words: &'a [u32]) -> ProfileResult<Self> {
        if words.len() != self.scene.word_count() {
            return Err(ProfileError::InvalidArgument(format!(
                "{} host words for a scene of {}",
                words.len(),
                self.scene.word_count()
            )));
        }
        self.words = Some(words);
        Ok(self)
    }

    /// Whether the traces report shader clocks.
    pub fn has_clock(&self) -> bool {
        self.profiled.has_clock()
    }

    /// Runs the whole study; `progress` is called after each measurement.
    pub fn run(
        &self,
        opts: &ProfileOptions,
        progress: &mut dyn FnMut(&Measurement),
    ) -> ProfileResult<Vec<Measurement>> {
        if let Some(&w) = opts.simulate_widths.iter().find(|&&w| w == 0 || w > MAX_SIMULATED_WIDTH) {
            return Err(ProfileError::InvalidArgument(format!(
                "simulated width {w}: expected 1..={MAX_SIMULATED_WIDTH}"
            )));
        }
        let simulating = if opts.simulate_widths.is_empty() {
            None
        } else {
            Some(self.words.ok_or_else(|| {
                ProfileError::InvalidArgument("simulated widths need the scene's host words".into())
            })?)
        };
        let mut out = Vec::new();
        for (ci, camera) in opts.cameras.iter().enumerate() {
            let mut prim = primary_rays(camera, &self.scene.cube(), opts.width, opts.height);
            for r in &mut prim {
                r.dir_sz[3] *= opts.lod_scale;
            }
            let n = prim.len() as u32;
            let prim_buf = self.ctx.upload_buffer("primary rays", &prim, STORAGE)?;
            let prim_hits = self.hit_buffer("primary hits", n)?;
            let set = self.tracer.bind(&prim_buf, &prim_hits)?;
            self.ctx.one_shot("primary G-buffer", |rec| {
                self.tracer.record(rec, "trace primary", self.scene, &set, n).map_err(to_gpu)?;
                rec.compute_to_compute_barrier();
                Ok(())
            })?;
            let fused = BinningConfig::new(BinningMode::Fused, opts.dir_res)?;
            for &kind in &opts.ray_types {
                let generated;
                let sets;
                let seed = opts.seed.wrapping_add(ci as u32);
                let (rays_buf, generation) = if kind == RayType::Primary {
                    (&prim_buf, None)
                } else {
                    generated = self.ctx.create_buffer(
                        &format!("{kind} rays"),
                        n as u64 * crate::render::trace::RAY_BYTES,
                        STORAGE,
                        MemoryKind::DeviceLocal,
                    )?;
                    sets = (
                        self.secondary.bind(&prim_buf, &prim_hits, &generated)?,
                        self.secondary.bind_binned(
                            &prim_buf,
                            &prim_hits,
                            self.binner.sorted_rays(),
                            self.binner.permutation_buffer(&fused),
                        )?,
                    );
                    self.ctx.one_shot("generate rays", |rec| {
                        self.secondary.record(rec, &sets.0, kind, n, opts.sun_dir, seed).map_err(to_gpu)?;
                        rec.compute_to_compute_barrier();
                        Ok(())
                    })?;
                    (&generated, Some(Generation { plain: &sets.0, binned: &sets.1, seed }))
                };
                let rays: Vec<GpuRay> = self.ctx.read_buffer(rays_buf)?;
                let live: Vec<bool> = rays.iter().map(|r| r.dir_sz[..3] != [0.0; 3]).collect();
                let log = match simulating {
                    Some(words) => Some(
                        EventLog::record(words, self.scene.root(), self.scene.has_contours(), &rays)
                            .map_err(|e| {
                                ProfileError::InvalidArgument(format!("CPU twin of the trace: {e}"))
                            })?,
                    ),
                    None => None,
                };
                let mut reference: Option<Vec<[u32; 4]>> = None;
                for &mode in &opts.modes {
                    let cfg = BinningConfig::new(mode, opts.dir_res)?;
                    let gen = generation.as_ref().filter(|_| mode == BinningMode::Fused);
                    let m = self.measure(
                        opts,
                        ci,
                        kind,
                        &cfg,
                        rays_buf,
                        gen,
                        &live,
                        log.as_ref(),
                        &mut reference,
                    )?;
                    progress(&m);
                    out.push(m);
                }
            }
        }
        Ok(out)
    }

    fn hit_buffer(&self, name: &str, n: u32) -> ProfileResult<Buffer> {
        Ok(self.ctx.create_buffer(name, n.max(1) as u64 * HIT_BYTES, STORAGE, MemoryKind::DeviceLocal)?)
    }

    #[allow(clippy::too_many_arguments)]
    fn measure(
        &self,
        opts: &ProfileOptions,
        camera: usize,
        kind: RayType,
        cfg: &BinningConfig,
        rays_buf: &Buffer,
        generation: Option<&Generation<'_>>,
        live: &[bool],
        log: Option<&EventLog>,
        reference: &mut Option<Vec<[u32; 4]>>,
    ) -> ProfileResult<Measurement> {
        let ctx = self.ctx;
        let n = live.len() as u32;
        let hits_buf = self.hit_buffer(&format!("{kind} hits"), n)?;
        let binned = cfg.mode != BinningMode::None;
        // `fused` with a binning generator: no binning stages; the trace's unbin variant
        // writes the hits to their original rays.
        let fused = generation.is_some();
        let binding = if binned && !fused { Some(self.binner.bind(rays_buf, &hits_buf)?) } else { None };
        let (trace_in, trace_out) = if binned {
            (self.binner.sorted_rays(), self.binner.sorted_hits())
        } else {
            (rays_buf, &hits_buf)
        };
        let trace_set = if fused {
            self.unbinning.bind(trace_in, &hits_buf, self.binner.permutation_buffer(cfg))?
        } else {
            self.tracer.bind(trace_in, trace_out)?
        };
        let profiled_set = self.profiled.bind(trace_in, trace_out, &self.counters)?;

        // Timed runs.
        let reps = opts.repetitions.max(1);
        const SLOTS: u32 = 6;
        let pool = ctx.create_query_pool("profile timestamps", QueryKind::Timestamp, SLOTS * reps)?;
        ctx.one_shot("profile timed", |rec| {
            rec.reset_queries(&pool)?;
            for r in 0..reps {
                let base = SLOTS * r;
                rec.write_timestamp(&pool, base)?;
                match &binding {
                    Some(b) => self
                        .binner
                        .record_sort_marked(rec, cfg, b, n, &mut |rec, stage| {
                            let slot = match stage {
                                SortStage::Key => 1,
                                SortStage::Sort => 2,
                                SortStage::Gather => 3,
                            };
                            Ok(rec.write_timestamp(&pool, base + slot)?)
                        })
                        .map_err(to_gpu)?,
                    None => match generation {
                        // Slots 0-1: the plain generator (the baseline), 1-2: the binned one.
                        Some(g) => {
                            let (sun, seed) = (opts.sun_dir, g.seed);
                            self.secondary.record(rec, g.plain, kind, n, sun, seed).map_err(to_gpu)?;
                            rec.compute_to_compute_barrier();
                            rec.write_timestamp(&pool, base + 1)?;
                            self.secondary
                                .record_binned(rec, g.binned, kind, n, sun, seed, cfg.dir_res)
                                .map_err(to_gpu)?;
                            rec.compute_to_compute_barrier();
                            rec.write_timestamp(&pool, base + 2)?;
                            rec.write_timestamp(&pool, base + 3)?;
                        }
                        None => {
                            for slot in 1..4 {
                                rec.write_timestamp(&pool, base + slot)?;
                            }
                        }
                    },
                }
                if fused {
                    self.unbinning.record(rec, self.scene, &trace_set, n).map_err(to_gpu)?;
                } else {
                    self.tracer.record(rec, "trace", self.scene, &trace_set, n).map_err(to_gpu)?;
                }
                rec.compute_to_compute_barrier();
                rec.write_timestamp(&pool, base + 4)?;
                if let Some(b) = &binding {
                    self.binner.record_unpermute(rec, cfg, b, n).map_err(to_gpu)?;
                    rec.compute_to_compute_barrier();
                }
                rec.write_timestamp(&pool, base + 5)?;
            }
            Ok(())
        })?;
        let ts = pool.read_timestamps_ns()?;
        // The minimum over the repetitions: the least disturbed run on a shared machine.
        let span = |a: usize| -> f64 {
            (0..reps as usize)
                .map(|r| (ts[SLOTS as usize * r + a + 1] - ts[SLOTS as usize * r + a]).max(0.0) / 1e6)
                .fold(f64::INFINITY, f64::min)
        };
        let (key_ms, radix_ms, gather_ms, trace_ms, unpermute_ms) = if fused {
            // The key and the workgroup sort cost what the binned generator takes beyond the
            // plain one (reported as the sort); gather and scatter back do not exist.
            (0.0, (span(1) - span(0)).max(0.0), 0.0, span(3), 0.0)
        } else {
            (span(0), span(1), span(2), span(3), span(4))
        };
        let sort_ms = key_ms + radix_ms + gather_ms;

        // Counted run.
        ctx.one_shot("profile counters", |rec| {
            rec.fill_buffer(&self.counters, 0)?;
            rec.transfer_to_compute_barrier();
            if let Some(b) = &binding {
                self.binner.record_sort(rec, cfg, b, n).map_err(to_gpu)?;
            }
            self.profiled.record(rec, self.scene, &profiled_set, n).map_err(to_gpu)?;
            rec.compute_to_compute_barrier();
            if let Some(b) = &binding {
                self.binner.record_unpermute(rec, cfg, b, n).map_err(to_gpu)?;
                rec.compute_to_compute_barrier();
            }
            rec.to_host_barrier();
            Ok(())
        })?;
        // The records of `fused` are the unbinning trace's (the counted run writes its hits
        // in binned order to the binner's buffer).
        let words: Vec<u32> = self.counters.read()?;
        let counts = EventCounts::from_words(&words, self.profiled.has_clock());
        let records: Vec<[u32; 4]> =
            ctx.read_buffer::<[u32; 4]>(&hits_buf)?.into_iter().take(n as usize).collect();
        let perm: Vec<u32> = if binned {
            ctx.read_buffer::<u32>(self.binner.permutation_buffer(cfg))?
                .into_iter()
                .take(n as usize)
                .collect()
        } else {
            (0..n).collect()
        };
        let permutation_ok = is_permutation(&perm);
        let simulated = match log {
            Some(log) if permutation_ok => {
                opts.simulate_widths.iter().map(|&w| (w, simulate(log, &perm, w))).collect()
            }
            _ => Vec::new(),
        };
        let hits_match_none = match reference {
            None => {
                *reference = Some(records.clone());
                None
            }
            Some(r) if binned => Some(*r == records),
            Some(_) => None,
        };

        let hits: Vec<TraceHit> = records.iter().map(|r| TraceHit::from_record(*r)).collect();
        let mut iterations = 0u64;
        let mut hit_count = 0u64;
        let mut histogram = vec![0u64; ITER_HIST_BINS];
        for (h, &l) in hits.iter().zip(live) {
            if l {
                iterations += h.iterations as u64;
                hit_count += h.hit() as u64;
                histogram[((h.iterations / ITER_HIST_BIN) as usize).min(ITER_HIST_BINS - 1)] += 1;
            }
        }
        let heatmaps = (camera == 0 && permutation_ok).then(|| {
            let (w, h) = (opts.width, opts.height);
            let mut iters = vec![None; (w * h) as usize];
            let mut eff = vec![None; (w * h) as usize];
            let sorted: Vec<Option<u32>> =
                perm.iter().map(|&p| live[p as usize].then(|| hits[p as usize].iterations)).collect();
            let per_subgroup = subgroup_efficiency(&sorted, self.subgroup_size);
            for (pos, &orig) in perm.iter().enumerate() {
                if let Some((x, y)) = pixel_of_ray(orig, w, h) {
                    let px = (y * w + x) as usize;
                    if live[orig as usize] {
                        iters[px] = Some(hits[orig as usize].iterations);
                        eff[px] =
                            per_subgroup.get(pos / self.subgroup_size.max(1) as usize).copied().flatten();
                    }
                }
            }
            Heatmaps { iterations: iters, subgroup_efficiency: eff }
        });
        Ok(Measurement {
            camera,
            ray_type: kind,
            binning: cfg.mode,
            rays: live.iter().filter(|&&l| l).count() as u64,
            key_ms,
            radix_ms,
            gather_ms,
            sort_ms,
            trace_ms,
            unpermute_ms,
            counts,
            iterations,
            hits: hit_count,
            hits_match_none,
            permutation_ok,
            iteration_histogram: histogram,
            heatmaps,
            simulated,
        })
    }
}
