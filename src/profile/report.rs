//! `report.json` and `report.csv` of a study (schema: `docs/report.schema.json`).

use super::counters::{EventCounts, EVENT_NAMES};
use super::error::{ProfileError, ProfileResult};
use super::rays::RayType;
use super::runner::{Measurement, ProfileOptions, ITER_HIST_BIN};
use crate::constants::{EVENT_COUNT, EVENT_ITERATION, MAX_RAYCAST_ITERATIONS};
use crate::gpu::{version_string, DeviceInfo};
use crate::render::binning::BinningMode;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Version of the report layout (bumped with `docs/report.schema.json`).
pub const REPORT_VERSION: u32 = 1;

#[derive(Debug, Clone, Serialize)]
/// The device a report was measured on.
pub struct DeviceSection {
    /// Device name.
    pub name: String,
    /// Driver name.
    pub driver_name: String,
    /// Driver version text.
    pub driver_info: String,
    /// Vulkan version, `major.minor.patch`.
    pub api_version: String,
    /// The subgroup width every SIMD figure of the report was measured at.
    pub subgroup_size: u32,
    /// Whether the device could be asked for another width.
    pub subgroup_size_control: bool,
    /// The widths a pipeline may require on the device, `[min, max]` (one value without
    /// subgroup size control).
    pub subgroup_size_range: [u32; 2],
    /// The width this run required of its pipelines (`esvo profile --subgroup-size`);
    /// null: the device's default.
    pub subgroup_size_requested: Option<u32>,
    /// Whether the shader clock counters were available.
    pub shader_clock: bool,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
}

#[derive(Debug, Clone, Serialize)]
/// The scene a report measured.
pub struct SceneSection {
    /// Scene name or input file.
    pub name: String,
    /// Levels below the root.
    pub depth: u32,
    /// Whether it was built with contours.
    pub contours: bool,
    /// Words of the node buffer.
    pub words: usize,
}

#[derive(Debug, Clone, Serialize)]
/// The options of a study.
pub struct SettingsSection {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The camera set as given (`orbit:K`, `default`).
    pub camera_set: String,
    /// Cameras in the set.
    pub cameras: usize,
    /// Ray types measured.
    pub ray_types: Vec<RayType>,
    /// Binning modes measured, `none` first.
    pub binning: Vec<BinningMode>,
    /// Octahedral direction bins per side.
    pub direction_resolution: u32,
    /// Timed repetitions per measurement.
    pub timed_repetitions: u32,
    /// Iteration cap of the trace kernel.
    pub iteration_cap: u32,
    /// Width of one bin of the iteration histogram.
    pub iteration_histogram_bin: u32,
}

/// One row: a camera (or the aggregate over all cameras, `camera` = null) × ray type ×
/// binning mode.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The camera (null in the aggregate).
    pub camera: Option<usize>,
    /// Ray type.
    pub ray_type: RayType,
    /// Binning mode.
    pub binning: BinningMode,
    /// Non-empty rays traced.
    pub rays: u64,
    /// Rays that hit.
    pub hits: u64,
    /// Time of the binning passes (key, sort, gather, scatter back).
    pub binning_ms: f64,
    /// Where the binning time goes: key, sort (radix passes / tile sort), gather of the
    /// rays, scatter of the hits back.
    pub binning_breakdown_ms: BTreeMap<String, f64>,
    /// Time of the trace.
    pub trace_ms: f64,
    /// Binning and trace together.
    pub end_to_end_ms: f64,
    /// Millions of rays per second of the trace alone.
    pub mrays_per_s_trace: f64,
    /// Millions of rays per second, binning included.
    pub mrays_per_s_end_to_end: f64,
    /// End-to-end time of `none` over this mode's, same ray type (and camera).
    pub speedup_vs_none: Option<f64>,
    /// Mean loop iterations per ray.
    pub iterations_per_ray: f64,
    /// SIMD efficiency per event, percent (null: the event never ran).
    pub simd_percent: BTreeMap<String, Option<f64>>,
    /// Σ active lanes and Σ subgroup executions per event.
    pub lanes: BTreeMap<String, u64>,
    /// Σ subgroup executions per event.
    pub subgroup_executions: BTreeMap<String, u64>,
    /// Mean shader clocks per loop iteration (null without clocks).
    pub clocks_per_iteration: Option<f64>,
    /// Whether every hit equals the unbinned trace's (null for `none`).
    pub hits_match_none: Option<bool>,
    /// Whether the GPU permutation held every ray once.
    pub permutation_ok: bool,
    /// Rays per iteration-count bin (the last bin collects the rest).
    pub iteration_histogram: Vec<u64>,
    /// Wide-warp predictions, one per simulated width (empty without `--simulate-width`).
    pub simulated: Vec<SimulatedRow>,
}

/// The loop of one row as warps of `width` would run it (docs/PROFILING.md).
#[derive(Debug, Clone, Serialize)]
pub struct SimulatedRow {
    /// Warp width of this prediction.
    pub width: u32,
    /// Loop SIMD efficiency at `width`, percent.
    pub simd_percent: Option<f64>,
    /// Warp executions of the loop.
    pub warp_iterations: u64,
    /// Warp iterations of `none` over this mode's (same ray type, camera and width).
    pub predicted_trace_speedup_vs_none: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
/// A whole study, as written to `report.json` (`docs/report.schema.json`).
pub struct Report {
    /// [`REPORT_VERSION`].
    pub report_version: u32,
    /// Program and version that wrote it.
    pub tool: String,
    /// The device.
    pub device: DeviceSection,
    /// The scene.
    pub scene: SceneSection,
    /// The options.
    pub settings: SettingsSection,
    /// One row per ray type × mode over all cameras.
    pub aggregate: Vec<Row>,
    /// One row per camera × ray type × mode.
    pub per_camera: Vec<Row>,
    /// Remarks for the reader (e.g. what the device could not measure).
    pub notes: Vec<String>,
}

struct Acc {
    rays: u64,
    hits: u64,
    key_ms: f64,
    radix_ms: f64,
    gather_ms: f64,
    trace_ms: f64,
    unpermute_ms: f64,
    iterations: u64,
    counts: EventCounts,
    hits_match_none: Option<bool>,
    permutation_ok: bool,
    histogram: Vec<u64>,
    simulated: Vec<(u32, EventCounts)>,
}

impl Acc {
    fn of(m: &Measurement) -> Self {
        Acc {
            rays: m.rays,
            hits: m.hits,
            key_ms: m.key_ms,
            radix_ms: m.radix_ms,
            gather_ms: m.gather_ms,
            trace_ms: m.trace_ms,
            unpermute_ms: m.unpermute_ms,
            iterations: m.iterations,
            counts: m.counts,
            hits_match_none: m.hits_match_none,
            permutation_ok: m.permutation_ok,
            histogram: m.iteration_histogram.clone(),
            simulated: m.simulated.clone(),
        }
    }
    fn add(&mut self, m: &Measurement) {
        self.rays += m.rays;
        self.hits += m.hits;
        self.key_ms += m.key_ms;
        self.radix_ms += m.radix_ms;
        self.gather_ms += m.gather_ms;
        self.trace_ms += m.trace_ms;
        self.unpermute_ms += m.unpermute_ms;
        self.iterations += m.iterations;
        self.counts.add(&m.counts);
        self.hits_match_none = match (self.hits_match_none, m.hits_match_none) {
            (Some(a), Some(b)) => Some(a && b),
            (a, b) => a.or(b),
        };
        self.permutation_ok &= m.permutation_ok;
        for (a, b) in self.histogram.iter_mut().zip(&m.iteration_histogram) {
            *a += b;
        }
        for ((wa, a), (wb, b)) in self.simulated.iter_mut().zip(&m.simulated) {
            debug_assert_eq!(wa, wb);
            a.add(b);
        }
    }
    fn row(&self, camera: Option<usize>, ray_type: RayType, binning: BinningMode, width: u32) -> Row {
        let binning_ms = self.key_ms + self.radix_ms + self.gather_ms + self.unpermute_ms;
        let e2e = binning_ms + self.trace_ms;
        let mrays = |ms: f64| if ms > 0.0 { self.rays as f64 / ms / 1e3 } else { 0.0 };
        let key = |e: u32| EVENT_NAMES[e as usize].to_string();
        Row {
            camera,
            ray_type,
            binning,
            rays: self.rays,
            hits: self.hits,
            binning_ms,
            binning_breakdown_ms: [
                ("key", self.key_ms),
                ("sort", self.radix_ms),
                ("gather", self.gather_ms),
                ("scatter_back", self.unpermute_ms),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
            trace_ms: self.trace_ms,
            end_to_end_ms: e2e,
            mrays_per_s_trace: mrays(self.trace_ms),
            mrays_per_s_end_to_end: mrays(e2e),
            speedup_vs_none: None,
            iterations_per_ray: if self.rays > 0 { self.iterations as f64 / self.rays as f64 } else { 0.0 },
            simd_percent: (0..EVENT_COUNT)
                .map(|e| (key(e), self.counts.simd_efficiency(e, width).map(|v| v * 100.0)))
                .collect(),
            lanes: (0..EVENT_COUNT).map(|e| (key(e), self.counts.lanes[e as usize])).collect(),
            subgroup_executions: (0..EVENT_COUNT)
                .map(|e| (key(e), self.counts.subgroups[e as usize]))
                .collect(),
            clocks_per_iteration: self.counts.clocks_per_iteration(),
            hits_match_none: self.hits_match_none,
            permutation_ok: self.permutation_ok,
            iteration_histogram: self.histogram.clone(),
            simulated: self
                .simulated
                .iter()
                .map(|(w, c)| SimulatedRow {
                    width: *w,
                    simd_percent: c.simd_efficiency(EVENT_ITERATION, *w).map(|v| v * 100.0),
                    warp_iterations: c.subgroups[EVENT_ITERATION as usize],
                    predicted_trace_speedup_vs_none: None,
                })
                .collect(),
        }
    }
}

fn fill_speedups(rows: &mut [Row]) {
    let base: Vec<(Option<usize>, RayType, f64)> = rows
        .iter()
        .filter(|r| r.binning == BinningMode::None)
        .map(|r| (r.camera, r.ray_type, r.end_to_end_ms))
        .collect();
    // (camera, ray type, [(width, warp iterations)]) of the `none` rows.
    type Base = (Option<usize>, RayType, Vec<(u32, u64)>);
    let simulated_base: Vec<Base> = rows
        .iter()
        .filter(|r| r.binning == BinningMode::None)
        .map(|r| (r.camera, r.ray_type, r.simulated.iter().map(|s| (s.width, s.warp_iterations)).collect()))
        .collect();
    for r in rows.iter_mut() {
        if let Some((_, _, b)) = base.iter().find(|(c, t, _)| *c == r.camera && *t == r.ray_type) {
            r.speedup_vs_none = (r.end_to_end_ms > 0.0).then(|| b / r.end_to_end_ms);
        }
        if let Some((_, _, b)) = simulated_base.iter().find(|(c, t, _)| *c == r.camera && *t == r.ray_type) {
            for s in r.simulated.iter_mut() {
                if let Some(&(_, none)) = b.iter().find(|(w, _)| *w == s.width) {
                    s.predicted_trace_speedup_vs_none =
                        (s.warp_iterations > 0).then(|| none as f64 / s.warp_iterations as f64);
                }
            }
        }
    }
}

impl Report {
    /// The report of `measurements` made on `info` with the options of a study.
    pub fn new(
        info: &DeviceInfo,
        scene: SceneSection,
        opts: &ProfileOptions,
        measurements: &[Measurement],
        has_clock: bool,
    ) -> Self {
        let w = info.subgroup_size;
        let mut per_camera: Vec<Row> =
            measurements.iter().map(|m| Acc::of(m).row(Some(m.camera), m.ray_type, m.binning, w)).collect();
        let mut aggregate = Vec::new();
        for &t in &opts.ray_types {
            for &b in &opts.modes {
                let mut acc: Option<Acc> = None;
                for m in measurements.iter().filter(|m| m.ray_type == t && m.binning == b) {
                    match &mut acc {
                        None => acc = Some(Acc::of(m)),
                        Some(a) => a.add(m),
                    }
                }
                if let Some(a) = acc {
                    aggregate.push(a.row(None, t, b, w));
                }
            }
        }
        fill_speedups(&mut per_camera);
        fill_speedups(&mut aggregate);
        let mut notes = vec![
            format!(
                "SIMD efficiency measured at subgroup size {w}; it does not carry over to other widths (docs/PROFILING.md)."
            ),
            format!("Every ray cast keeps the iteration cap of {MAX_RAYCAST_ITERATIONS} (SPEC.md §7.4)."),
            "Times are GPU timestamps (minimum over the repetitions); end-to-end = binning (key, sort, gather, scatter back) + trace.".into(),
            "Binning moves empty rays (pixels without a primary hit) to the end of the dispatch.".into(),
        ];
        if let Some(r) = aggregate.first().filter(|r| !r.simulated.is_empty()) {
            let widths: Vec<String> = r.simulated.iter().map(|s| s.width.to_string()).collect();
            notes.push(format!(
                "`simulated`: the CPU twin's events grouped into warps of {} lanes in dispatch order, reconverging every iteration (docs/PROFILING.md).",
                widths.join(", ")
            ));
        }
        if !has_clock {
            notes.push("No VK_KHR_shader_clock: clocks_per_iteration is null.".into());
        }
        if info.enabled.subgroup_size_control {
            notes.push(format!(
                "The device offers subgroup size control ({}..={} lanes); `device.subgroup_size_requested` is the width this run required (null: the default).",
                info.min_subgroup_size, info.max_subgroup_size
            ));
        }
        Report {
            report_version: REPORT_VERSION,
            tool: format!("esvo profile {}", env!("CARGO_PKG_VERSION")),
            device: DeviceSection {
                name: info.name.clone(),
                driver_name: info.driver_name.clone(),
                driver_info: info.driver_info.clone(),
                api_version: version_string(info.api_version),
                subgroup_size: w,
                subgroup_size_control: info.enabled.subgroup_size_control,
                subgroup_size_range: [info.min_subgroup_size, info.max_subgroup_size],
                subgroup_size_requested: None,
                shader_clock: has_clock,
                timestamp_period_ns: info.timestamp_period,
            },
            scene,
            settings: SettingsSection {
                width: opts.width,
                height: opts.height,
                camera_set: opts.camera_set.clone(),
                cameras: opts.cameras.len(),
                ray_types: opts.ray_types.clone(),
                binning: opts.modes.clone(),
                direction_resolution: opts.dir_res,
                timed_repetitions: opts.repetitions,
                iteration_cap: MAX_RAYCAST_ITERATIONS,
                iteration_histogram_bin: ITER_HIST_BIN,
            },
            aggregate,
            per_camera,
            notes,
        }
    }

    /// The aggregate row of a ray type and mode.
    pub fn row(&self, ray_type: RayType, binning: BinningMode) -> Option<&Row> {
        self.aggregate.iter().find(|r| r.ray_type == ray_type && r.binning == binning)
    }

    /// The report as pretty-printed JSON.
    pub fn to_json(&self) -> ProfileResult<String> {
        serde_json::to_string_pretty(self)
            .map_err(|e| ProfileError::Output { path: "report.json".into(), reason: e.to_string() })
    }

    /// CSV: one line per row, aggregate rows first (camera column `all`).
    pub fn to_csv(&self) -> String {
        let mut s = String::from(
            "camera,ray_type,binning,rays,hits,binning_ms,trace_ms,end_to_end_ms,mrays_per_s_trace,\
             mrays_per_s_end_to_end,speedup_vs_none,iterations_per_ray",
        );
        for e in EVENT_NAMES {
            s.push_str(&format!(",simd_percent_{e}"));
        }
        s.push_str(",clocks_per_iteration,subgroup_size,device,driver");
        let widths: Vec<u32> =
            self.aggregate.first().map(|r| r.simulated.iter().map(|x| x.width).collect()).unwrap_or_default();
        for w in &widths {
            s.push_str(&format!(",simd_percent_w{w},warp_iterations_w{w},predicted_speedup_w{w}"));
        }
        s.push('\n');
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.4}"));
        let quote = |t: &str| format!("\"{}\"", t.replace('"', "'"));
        for r in self.aggregate.iter().chain(&self.per_camera) {
            s.push_str(&format!(
                "{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{},{:.4}",
                r.camera.map_or("all".to_string(), |c| c.to_string()),
                r.ray_type,
                r.binning,
                r.rays,
                r.hits,
                r.binning_ms,
                r.trace_ms,
                r.end_to_end_ms,
                r.mrays_per_s_trace,
                r.mrays_per_s_end_to_end,
                opt(r.speedup_vs_none),
                r.iterations_per_ray
            ));
            for e in EVENT_NAMES {
                s.push_str(&format!(",{}", opt(r.simd_percent.get(e).copied().flatten())));
            }
            s.push_str(&format!(
                ",{},{},{},{}",
                opt(r.clocks_per_iteration),
                self.device.subgroup_size,
                quote(&self.device.name),
                quote(&self.device.driver_info)
            ));
            for w in &widths {
                match r.simulated.iter().find(|x| x.width == *w) {
                    Some(x) => s.push_str(&format!(
                        ",{},{},{}",
                        opt(x.simd_percent),
                        x.warp_iterations,
                        opt(x.predicted_trace_speedup_vs_none)
                    )),
                    None => s.push_str(",,,"),
                }
            }
            s.push('\n');
        }
        s
    }

    /// Writes `report.json` and `report.csv` into `dir`.
    pub fn write(&self, dir: &Path) -> ProfileResult<()> {
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            crate::output::write_bytes(&p, text.as_bytes()).map_err(|e| ProfileError::Output {
                path: p.display().to_string(),
                reason: e.kind.to_string(),
            })
        };
        write("report.json", &self.to_json()?)?;
        write("report.csv", &self.to_csv())
    }

    /// SIMD efficiency of the loop (iteration event), percent, of an aggregate row.
    pub fn loop_simd(&self, ray_type: RayType, binning: BinningMode) -> Option<f64> {
        self.row(ray_type, binning)?
            .simd_percent
            .get(EVENT_NAMES[EVENT_ITERATION as usize])
            .copied()
            .flatten()
    }
}
