//! The GPU decode of the 6-byte compact record (`glsl/include/compact6.glsl`) equals its
//! CPU twin `format::attrib::decode_compact6`: colours exactly, normals to float rounding,
//! on every octahedral (u, v) pair and colours spread over the whole YCoCg range.
#![cfg(feature = "vulkan")]

use crate::common::gpu::{assert_clean, context};
use esvo::abi::Kernel;
use esvo::format::attrib::decode_compact6;
use esvo::gpu::ash::vk;
use esvo::gpu::{MemoryKind, Resource};

#[test]
fn gpu_decode_of_the_6_byte_record_equals_the_cpu() {
    // Every (u, v) pair once, with Y, Co, Cg and the material from a fixed scramble.
    let records: Vec<[u8; 6]> = (0..65_536u32)
        .map(|i| {
            let h = i.wrapping_mul(0x9E37_79B9).rotate_left(13);
            [h as u8, (h >> 8) as u8, (h >> 16) as u8, i as u8, (i >> 8) as u8, (h >> 24) as u8]
        })
        .chain([[0, 0, 0, 0, 0, 0], [255; 6], [0, 255, 0, 128, 128, 1], [255, 0, 255, 127, 127, 2]])
        .collect();
    let mut bytes: Vec<u8> = records.iter().flatten().copied().collect();
    bytes.resize(bytes.len().next_multiple_of(4), 0);
    let words: Vec<u32> = bytes.chunks(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();

    let ctx = context();
    let kernel = ctx.kernel(Kernel::Compact6Probe).expect("compact6 kernel");
    let input =
        ctx.upload_buffer("compact6 records", &words, vk::BufferUsageFlags::STORAGE_BUFFER).expect("upload");
    let n = records.len() as u64;
    let output = ctx
        .create_buffer("compact6 decoded", n * 16, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryKind::Readback)
        .expect("output");
    let set = kernel.descriptor_set(&[Resource::Buffer(&input), Resource::Buffer(&output)]).expect("set");
    ctx.one_shot("compact6 decode", |rec| {
        rec.fill_buffer(&output, 0xDEAD_BEEF)?;
        rec.transfer_to_compute_barrier();
        rec.dispatch_pass(
            "compact6 decode",
            &kernel.pipeline,
            &[&set],
            &[],
            [(n as u32).div_ceil(64), 1, 1],
        )?;
        rec.to_host_barrier();
        Ok(())
    })
    .expect("dispatch");
    let out: Vec<u32> = output.read().expect("readback");
    assert_clean(&ctx);

    let mut worst = 0f32;
    for (i, r) in records.iter().enumerate() {
        let cpu = decode_compact6(*r);
        let g = &out[4 * i..4 * i + 4];
        let rgb = [g[0] as u8, (g[0] >> 8) as u8, (g[0] >> 16) as u8];
        assert_eq!(g[0] >> 24, 0, "record {i}: {r:?}");
        assert_eq!(rgb, [cpu.rgba[0], cpu.rgba[1], cpu.rgba[2]], "record {i}: {r:?}");
        for k in 0..3 {
            worst = worst.max((f32::from_bits(g[k + 1]) - cpu.normal[k]).abs());
        }
    }
    assert!(worst < 1e-6, "normals differ by up to {worst}");
}
