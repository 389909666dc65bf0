//! Streaming compact-attribute files: each block's compact base slice and record run are
//! indexed (`BREC`), read with the block and paged into the pool with it; a converged
//! paged render equals the resident render bit for bit, and a bad record run is a fault
//! of its block.

use esvo::format::{build, AttributeMode, AttributeStore, BuildOptions, ValidOctree};
use esvo::stream::index::base_slots;
use esvo::stream::{write_indexed, BlockFile, RecordIndex, StreamError};
use std::path::{Path, PathBuf};

/// The default scene at `depth` with small blocks and compact attributes of `mode`.
fn compact_multi_block(depth: u32, mode: AttributeMode) -> ValidOctree {
    let scene = esvo::scene::by_name("default", depth).expect("scene");
    let options = BuildOptions {
        cube: scene.cube(),
        source_name: "default".into(),
        block_dwords: 1024,
        attributes: mode,
    };
    build(scene.as_ref(), &options).expect("build").into_valid().expect("valid")
}

fn indexed(dir: &Path, mode: AttributeMode) -> (ValidOctree, PathBuf) {
    indexed_at(dir, mode, 8)
}

fn indexed_at(dir: &Path, mode: AttributeMode, depth: u32) -> (ValidOctree, PathBuf) {
    let tree = compact_multi_block(depth, mode);
    let path = dir.join("compact.esvo");
    write_indexed(&tree, &path).unwrap();
    (tree, path)
}

fn arrays(tree: &ValidOctree) -> (&[u32], &[u8], usize) {
    match &tree.attributes {
        AttributeStore::Compact(c) => (&c.base, c.records.as_flattened(), 5),
        AttributeStore::Compact6(c) => (&c.base, c.records.as_flattened(), 6),
        AttributeStore::Palette => panic!("palette"),
    }
}

#[test]
fn every_block_reads_back_with_its_base_slice_and_record_run() {
    let dir = tempfile::tempdir().unwrap();
    for mode in [AttributeMode::Compact, AttributeMode::Compact6] {
        let (tree, path) = indexed(dir.path(), mode);
        assert!(tree.blocks.len() > 20, "{} blocks", tree.blocks.len());
        let (base, bytes, rb) = arrays(&tree);
        let file = BlockFile::open(&path).unwrap();
        let info = file.info();
        assert_eq!(info.attributes, mode);
        assert_eq!(info.record_bytes() as usize, rb);
        let runs = info.records.as_ref().expect("record index");
        assert_eq!(runs, &RecordIndex::build(&tree).unwrap());
        // The runs tile the record array in block order (the builder numbers records so).
        let mut next = 0u32;
        for (id, b) in tree.blocks.iter().enumerate() {
            let e = runs.entries[id];
            assert_eq!(e.first, next, "block {id}");
            next += e.count;
            let unit = file.read_unit(id as u32).unwrap();
            assert_eq!(unit.words, tree.words[b.start as usize..(b.start + b.len) as usize]);
            assert_eq!(unit.base, base[base_slots(b)]);
            assert_eq!(unit.records, bytes[e.first as usize * rb..(e.first + e.count) as usize * rb]);
            assert_eq!(unit.bytes(), info.unit_bytes(id as u32));
        }
        assert_eq!(next as usize * rb, bytes.len());
    }
}

#[test]
fn hostile_record_index_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (tree, _) = indexed(dir.path(), AttributeMode::Compact);
    let good = RecordIndex::build(&tree).unwrap();
    let records = arrays(&tree).1.len() as u64 / 5;
    let n = tree.blocks.len();
    assert_eq!(RecordIndex::decode(&good.encode(), n, records).unwrap(), good);
    let short = good.encode()[16..].to_vec();
    assert!(matches!(RecordIndex::decode(&short, n, records), Err(StreamError::Index(_))));
    let mut past = good.clone();
    past.entries[3].count = u32::MAX;
    let err = RecordIndex::decode(&past.encode(), n, records).unwrap_err();
    assert!(err.to_string().contains("block 3"), "{err}");
}

#[cfg(feature = "vulkan")]
mod gpu {
    use super::*;
    use crate::common::gpu::{assert_clean, context};
    use crate::stream_gpu::{assert_converged_frames_equal, bits, converge_shaded as converge};
    use esvo::render::{FrameSettings, GpuScene, RenderOutput, Renderer, ShadingMode};
    use esvo::scene::camera::Camera;
    use esvo::stream::gpu::{paged_settings, StreamSettings, Streamer};

    fn camera(tree: &ValidOctree) -> Camera {
        esvo::scene::by_name("default", tree.depth).expect("scene").camera()
    }

    /// The normal AOV of `out` is the records' normals (no contours here), not the fallback
    /// face normals, on a view with slanted surfaces: the lookups found their records.
    fn assert_record_normals(tree: &ValidOctree, out: &RenderOutput) {
        let (base, bytes, rb) = arrays(tree);
        let (mut hits, mut agree, mut slanted) = (0, 0, 0);
        for (h, n) in out.hits.iter().zip(&out.normal) {
            if !h.hit() {
                continue;
            }
            hits += 1;
            let valid = esvo::abi::descriptor::valid_mask(tree.words[h.node as usize]);
            let k = base[h.node as usize / 2] + (valid & ((1u32 << h.child) - 1)).count_ones();
            let r = &bytes[rb * k as usize..rb * (k as usize + 1)];
            let cpu = match rb {
                5 => esvo::format::attrib::decode_compact(r.try_into().unwrap()).normal,
                _ => esvo::format::attrib::decode_compact6(r.try_into().unwrap()).normal,
            };
            if (0..3).all(|a| (cpu[a] - n[a]).abs() < 1e-3) {
                agree += 1;
                slanted += usize::from(cpu.iter().filter(|c| c.abs() > 0.05).count() > 1);
            }
        }
        assert!(
            agree * 10 >= hits * 9 && slanted > hits / 20,
            "{agree} of {hits} normals agree, {slanted} slanted"
        );
    }

    /// Bytes the whole file brings into a pool: words, compact base and records.
    fn file_bytes(path: &Path) -> u64 {
        let file = BlockFile::open(path).unwrap();
        (0..file.info().blocks.len() as u32).map(|id| file.info().unit_bytes(id)).sum()
    }

    #[test]
    fn quarter_budget_compact_frames_equal_the_resident_render() {
        quarter_budget_frames_equal_the_resident_render(AttributeMode::Compact);
    }

    #[test]
    fn quarter_budget_compact6_frames_equal_the_resident_render() {
        quarter_budget_frames_equal_the_resident_render(AttributeMode::Compact6);
    }

    /// A file with `mode` attributes streamed under a quarter of its size (words, base
    /// and records) converges, and then its frames equal the resident render bit for bit.
    fn quarter_budget_frames_equal_the_resident_render(mode: AttributeMode) {
        let ctx = context();
        let dir = tempfile::tempdir().unwrap();
        let (tree, path) = indexed_at(dir.path(), mode, 9);
        assert_eq!(arrays(&tree).2, if mode == AttributeMode::Compact { 5 } else { 6 });
        let total = file_bytes(&path);
        let (w, h) = (64, 48);
        let scene = GpuScene::upload(&ctx, &tree).unwrap();
        let mut resident = Renderer::new(&ctx, &scene, w, h, 2).unwrap();
        let settings_at = |fov: f32| {
            let mut s = FrameSettings::new(Camera { fov_deg: fov, ..camera(&tree) });
            s.lighting.ao_rays = 2;
            paged_settings(&s)
        };
        // Narrow the view until what a shaded frame needs (blocks with their base slices
        // and records) fits a quarter of the file, measured on a cold pool with room for all.
        let (mut chosen, mut tried) = (None, Vec::new());
        for fov in [30.0, 15.0, 8.0, 4.0, 2.0, 1.0, 0.5, 0.25] {
            let settings = settings_at(fov);
            let mut full =
                Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(3 * total))
                    .unwrap();
            let mut r = Renderer::new(&ctx, full.scene(), w, h, 2).unwrap();
            let (out, stats, _) = converge(&mut full, &mut r, &settings, 200);
            assert_eq!(stats.iter().map(|s| s.evicted).sum::<u32>(), 0);
            if tried.is_empty() {
                // The wide view, every block it needs placed in load order: the resident
                // render bit for bit, with the records' normals.
                let want = resident.render(&scene, &settings).unwrap();
                assert_eq!(bits(&out.depth), bits(&want.depth));
                assert!(out.rgba == want.rgba && out.normal == want.normal);
                assert_record_normals(&tree, &want);
            }
            let pages: u32 = (0..tree.blocks.len() as u32)
                .filter(|&b| full.residency().is_resident(b))
                .map(|b| full.info().unit_pages(b))
                .sum();
            let quarter =
                Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(total / 4))
                    .unwrap();
            tried.push((fov, full.residency().resident(), pages, quarter.residency().pool_pages()));
            if pages < quarter.residency().pool_pages() && full.residency().resident() > 2 {
                chosen = Some(settings);
                break;
            }
        }
        let blocks = tree.blocks.len();
        let settings = chosen.unwrap_or_else(|| {
            panic!("no view fits a quarter of {blocks} blocks: (fov, blocks, pages, pool pages) {tried:?}")
        });
        let mut paged =
            Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(total / 4))
                .unwrap();
        let mut renderer = Renderer::new(&ctx, paged.scene(), w, h, 2).unwrap();
        let (_, stats, faults) = converge(&mut paged, &mut renderer, &settings, 400);
        assert!(faults.is_empty(), "{faults:?}");
        assert!(stats.len() > 1 && stats[0].misses > 0, "the first frame had missing blocks");
        assert!(paged.residency().resident() < tree.blocks.len(), "a quarter budget holds part of the file");
        assert!(stats.iter().all(|s| s.resident_bytes <= total / 4));
        let modes = [ShadingMode::Full, ShadingMode::Albedo, ShadingMode::Normal];
        assert_converged_frames_equal(&mut paged, &mut renderer, &mut resident, &scene, &settings, &modes);
        assert_clean(&ctx);
    }

    #[test]
    fn a_corrupted_record_run_is_reported_once_and_the_render_goes_on() {
        let ctx = context();
        let dir = tempfile::tempdir().unwrap();
        let (tree, path) = indexed(dir.path(), AttributeMode::Compact);
        let total = file_bytes(&path);
        let mut settings = FrameSettings::new(camera(&tree));
        settings.lighting.ao_rays = 2;
        let settings = paged_settings(&settings);
        let runs = RecordIndex::build(&tree).unwrap();
        // The blocks this view needs, with records: from a clean run.
        let mut clean =
            Streamer::new(&ctx, BlockFile::open(&path).unwrap(), StreamSettings::with_budget(3 * total))
                .unwrap();
        let mut r = Renderer::new(&ctx, clean.scene(), 64, 48, 2).unwrap();
        converge(&mut clean, &mut r, &settings, 300);
        let victim = (1..tree.blocks.len() as u32)
            .find(|&b| clean.residency().is_resident(b) && runs.entries[b as usize].count > 0)
            .expect("a needed block with records");
        let (_, layout) = esvo::format::file::read_with_layout(&path).unwrap();
        let crec = layout.sections.iter().find(|s| &s.tag == b"CREC").unwrap().offset as usize;
        let original = std::fs::read(&path).unwrap();
        let file = BlockFile::open(&path).unwrap();
        let mut bytes = original.clone();
        bytes[crec + 5 * runs.entries[victim as usize].first as usize + 2] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let mut s = Streamer::new(&ctx, file, StreamSettings::with_budget(3 * total)).unwrap();
        let mut renderer = Renderer::new(&ctx, s.scene(), 64, 48, 2).unwrap();
        let (_, _, faults) = converge(&mut s, &mut renderer, &settings, 300);
        assert_clean(&ctx);
        assert_eq!(faults.len(), 1, "{faults:?}");
        assert!(
            faults[0].contains("compact.esvo")
                && faults[0].contains(&format!("block {victim}:"))
                && faults[0].contains("records checksum")
                && faults[0].contains("treated as absent"),
            "{faults:?}"
        );
        assert!(!s.residency().is_resident(victim));
    }

    #[test]
    fn cli_indexes_and_streams_a_compact_file_to_the_resident_render() {
        use crate::common::cli::{run, text};
        let dir = tempfile::tempdir().unwrap();
        let p = |name: &str| dir.path().join(name).display().to_string();
        let (plain, file) = (p("c.esvo"), p("ci.esvo"));
        let build = ["build", "default", "--depth", "8", "--block-dwords", "1024", "--attributes", "compact"];
        let out = run(&[&build[..], &["-o", &plain]].concat());
        assert!(out.status.success(), "{}", text(&out.stderr));
        let out = run(&["stream-index", &plain, "-o", &file]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let common =
            ["--size", "48x32", "--camera", "eye=1,7,15,target=-1.5,0.5,-2,fov=12", "--ao-rays", "2"];
        let (png, rpng) = (p("s.png"), p("r.png"));
        let streamed =
            [&["render", &file, "--gpu-budget", "4", "--until-converged", "-o", &png][..], &common].concat();
        let out = run(&streamed);
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(text(&out.stdout).contains("converged"), "{}", text(&out.stdout));
        let out = run(&[&["render", &file, "--no-beam", "-o", &rpng][..], &common].concat());
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert_eq!(std::fs::read(&png).unwrap(), std::fs::read(&rpng).unwrap(), "image");
    }
}
