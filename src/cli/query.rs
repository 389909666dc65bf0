//! `esvo query FILE [--input QUERIES.jsonl] [--device cpu|gpu] [--threads N]`: collision and
//! proximity queries as JSON lines (docs/QUERY.md), answered in input order.

use anyhow::Context;
use esvo::query::ops::{self, Answer, Line};
use esvo::query::Query;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
#[command(after_help = "Input: one JSON object per line (blank lines are skipped), e.g.\n  \
{\"op\":\"occupied\",\"p\":[x,y,z],\"level\":L}   {\"op\":\"nearest\",\"p\":[x,y,z],\"radius\":r}\n  \
{\"op\":\"segment\",\"a\":[..],\"b\":[..]}   {\"op\":\"ray\",\"origin\":[..],\"dir\":[..],\"max\":d}\n  \
{\"op\":\"overlap\",\"min\":[..],\"max\":[..]}   {\"op\":\"sweep\",\"a\":[..],\"b\":[..],\"radius\":r}\n\
World coordinates (the octree's cube). Output: one JSON object per input line, in order, with its \
\"line\" number and \"op\" (and \"id\" when the input had one). A line that cannot be answered \
(malformed JSON, a missing field, NaN, infinite or negative values) gives {\"line\":N,\"error\":...} \
and one line on stderr; the others are still answered. Exit status: 0 when every line was \
answered, 1 when any failed. Throughput goes to stderr at the end. Schema: docs/QUERY.md.\n\
Device: no --device, or --device cpu, answers on the CPU; --device gpu (the default Vulkan device) \
or a Vulkan device name or index sends every op to the GPU query kernel (a nearest, overlap or \
sweep search that needs more than the kernel's cap of descriptor reads, and a sweep beyond 64 cube \
edges, is answered again on the CPU: same answers, but for a sweep's contact, which the kernel finds \
in f32: within 2^-10 cube edges of the CPU's, docs/QUERY.md). ESVO_DEVICE alone keeps query on the CPU.")]
pub struct QueryArgs {
    /// The .esvo file.
    pub file: PathBuf,
    /// Queries file (JSON lines); standard input when omitted.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// CPU threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Lines read, answered and written per round.
const CHUNK: usize = 1 << 16;

/// One line's outcome: its JSON output, and whether it failed.
type Outcome = (String, bool);

pub fn run(args: &QueryArgs, global: &super::Global) -> anyhow::Result<()> {
    // As `esvo cast`: only --device on the command line moves the queries to a GPU.
    let gpu = !global.device_from_env
        && global
            .device
            .as_deref()
            .map(str::trim)
            .is_some_and(|d| !d.is_empty() && !d.eq_ignore_ascii_case("cpu"));
    let threads = match args.threads {
        Some(0) => anyhow::bail!("--threads 0: at least 1"),
        Some(n) => n.min(256),
        None => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
    };
    // An SVDAG file is answered through its geometry's ESVO-DAG view (spec §11.5).
    let octree = if esvo::dag::file::is_svdag(&args.file) {
        let dag = esvo::dag::file::load(&args.file)?;
        esvo::query::dag::view(&dag).with_context(|| format!("{}: no query view", args.file.display()))?
    } else {
        esvo::format::file::load(&args.file)?
    };
    let input: Box<dyn BufRead> = match &args.input {
        Some(p) => Box::new(std::io::BufReader::new(
            std::fs::File::open(p).with_context(|| format!("{}: cannot open", p.display()))?,
        )),
        None => Box::new(std::io::stdin().lock()),
    };
    let source = args.input.as_ref().map_or("stdin".to_string(), |p| p.display().to_string());
    let q = Query::new(&octree);
    // The dense table of an upper level: point descents start there (same answers).
    let top = esvo::query::TopLevels::new(&q, esvo::query::top::DEFAULT_LEVEL)
        .with_context(|| format!("{}: the tree cannot be read", args.file.display()))?;
    let q = q.with_top(&top)?;
    let device = if gpu { Some(GpuDevice::new(&octree, global)?) } else { None };

    let t0 = Instant::now();
    let mut answering = Duration::ZERO;
    let (mut answered, mut failed, mut number) = (0u64, 0u64, 0usize);
    let mut lines = input.lines();
    let mut stdout = std::io::BufWriter::new(std::io::stdout().lock());
    loop {
        // A round of numbered, non-blank lines.
        let mut chunk: Vec<(usize, String)> = Vec::with_capacity(CHUNK);
        for line in lines.by_ref() {
            number += 1;
            let line = line.with_context(|| format!("{source}: line {number}: cannot read"))?;
            if !line.trim().is_empty() {
                chunk.push((number, line));
                if chunk.len() == CHUNK {
                    break;
                }
            }
        }
        if chunk.is_empty() {
            break;
        }
        let t = Instant::now();
        let outcomes = match &device {
            Some(d) => d.answer(&q, &chunk, threads)?,
            None => answer_cpu(&q, &chunk, threads)?,
        };
        answering += t.elapsed();
        for ((n, _), (json, bad)) in chunk.iter().zip(&outcomes) {
            writeln!(stdout, "{json}").map_err(super::StdoutError)?;
            if *bad {
                failed += 1;
                errln!("{source}: line {n}: {}", error_text(json));
            } else {
                answered += 1;
            }
        }
    }
    stdout.flush().map_err(super::StdoutError)?;
    let total = t0.elapsed().as_secs_f64();
    let n = answered + failed;
    errln!(
        "{n} queries ({failed} failed) in {total:.3} s: {:.0} queries/s end to end, {:.0} queries/s parsing \
         and answering ({} on {} threads)",
        n as f64 / total.max(1e-9),
        n as f64 / answering.as_secs_f64().max(1e-9),
        if gpu { "gpu" } else { "cpu" },
        threads
    );
    if failed > 0 {
        anyhow::bail!("{source}: {failed} of {n} queries failed");
    }
    Ok(())
}

fn error_text(json: &str) -> String {
    serde_json::from_str::<serde_json::Value>(json)
        .ok()
        .and_then(|v| v.get("error").and_then(|e| e.as_str()).map(String::from))
        .unwrap_or_default()
}

fn parse(n: usize, text: &str) -> Result<Line, Outcome> {
    ops::parse_line(text).map_err(|e| (ops::error_json(n, None, &e).to_string(), true))
}

fn finish(n: usize, line: &Line, answer: Result<Answer, esvo::query::QueryError>) -> Outcome {
    match answer {
        Ok(a) => (ops::to_json(n, &line.op, line.id.as_ref(), &a).to_string(), false),
        Err(e) => (ops::error_json(n, line.id.as_ref(), &e.to_string()).to_string(), true),
    }
}

/// `f` over the lines on `threads` threads, outcomes in order.
fn parallel<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(&T) -> R + Sync,
) -> anyhow::Result<Vec<R>> {
    let per = items.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> =
            items.chunks(per).map(|c| s.spawn(|| c.iter().map(&f).collect::<Vec<R>>())).collect();
        let mut out = Vec::with_capacity(items.len());
        for h in handles {
            out.extend(h.join().map_err(|_| anyhow::anyhow!("a query thread panicked"))?);
        }
        Ok(out)
    })
}

fn answer_cpu(q: &Query, chunk: &[(usize, String)], threads: usize) -> anyhow::Result<Vec<Outcome>> {
    parallel(chunk, threads, |(n, text)| match parse(*n, text) {
        Ok(line) => finish(*n, &line, ops::answer(q, &line.op)),
        Err(o) => o,
    })
}

/// The GPU side of `--device gpu`: the uploaded scene and the query kernel.
struct GpuDevice {
    ctx: esvo::gpu::GpuContext,
    scene: esvo::render::GpuScene,
    kernel: esvo::query::gpu::GpuQueries,
}

impl GpuDevice {
    fn new(octree: &esvo::format::ValidOctree, global: &super::Global) -> anyhow::Result<Self> {
        // `--device gpu` means "the default GPU"; any other value names a Vulkan device.
        let mut global = global.clone();
        if global.device.as_deref().is_some_and(|d| d.trim().eq_ignore_ascii_case("gpu")) {
            global.device = None;
        }
        let ctx = super::render::gpu_context(&global)?;
        let scene = esvo::render::GpuScene::upload(&ctx, octree)?;
        let kernel = esvo::query::gpu::GpuQueries::new(&ctx)?;
        Ok(GpuDevice { ctx, scene, kernel })
    }

    fn answer(&self, q: &Query, chunk: &[(usize, String)], threads: usize) -> anyhow::Result<Vec<Outcome>> {
        use esvo::query::gpu;
        let parsed = parallel(chunk, threads, |(n, text)| parse(*n, text))?;
        // The kernel's records for the ops it answers; the rest run on the CPU below.
        let items: Vec<Option<Result<_, _>>> =
            parsed.iter().map(|p| p.as_ref().ok().and_then(|l| gpu::item(q, &l.op).transpose())).collect();
        let batch: Vec<_> =
            items.iter().filter_map(|i| i.as_ref().and_then(|r| r.as_ref().ok()).copied()).collect();
        let records = self.kernel.run(&self.ctx, &self.scene, &batch)?;
        super::validation_clean(&self.ctx)?;
        let mut records = records.into_iter();
        let jobs: Vec<_> = chunk
            .iter()
            .zip(&parsed)
            .zip(items)
            .map(|(((n, _), p), i)| (*n, p, i.map(|r| r.map(|item| (item, records.next())))))
            .collect();
        parallel(&jobs, threads, |(n, p, job)| {
            let line = match p {
                Ok(l) => l,
                Err(o) => return o.clone(),
            };
            let answer = match job {
                // A search over the kernel's cap is answered again on the CPU (no cap).
                Some(Ok((item, Some(rec)))) => match gpu::decode(q, &line.op, item, rec) {
                    Err(esvo::query::QueryError::Capped(_)) => ops::answer(q, &line.op),
                    a => a,
                },
                Some(Ok((_, None))) => Err(esvo::query::QueryError::Fault),
                Some(Err(e)) => Err(e.clone()),
                None => ops::answer(q, &line.op),
            };
            finish(*n, line, answer)
        })
    }
}
