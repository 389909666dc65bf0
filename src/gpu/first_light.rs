//! First light: a dispatch that writes a position-derived pattern into an RGBA8 storage
//! image, read back and checked pixel by pixel against its CPU twin.

use ash::vk;

use super::buffer::{Buffer, MemoryKind};
use super::context::GpuContext;
use super::descriptor::{DescriptorSet, Resource};
use super::error::{GpuError, GpuResult};
use super::image::{ImageFormat, StorageImage};
use super::pipeline::ComputeKernel;
use super::submit::Recorder;
use crate::abi::push::FirstLightPush;
use crate::abi::Kernel;

/// Kernel name in the shader library.
pub const FIRST_LIGHT_SHADER: &str = Kernel::FirstLight.name();

/// Workgroup edge of `glsl/first_light.comp`.
const GROUP: u32 = 8;

/// CPU twin of `first_light_pixel` in `glsl/first_light.comp`: RGBA8 of pixel (x, y).
pub fn first_light_pixel(x: u32, y: u32) -> [u8; 4] {
    [
        (x.wrapping_mul(7).wrapping_add(y.wrapping_mul(3)) & 255) as u8,
        ((x ^ y) & 255) as u8,
        ((x.wrapping_mul(y) >> 2) & 255) as u8,
        255,
    ]
}

/// The read-back image and how many pixels differ from the CPU twin.
#[derive(Debug, Clone)]
pub struct FirstLight {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// RGBA8, rows top to bottom, tightly packed.
    pub pixels: Vec<u8>,
    /// Pixels that differ from the CPU twin (0 on a working device).
    pub mismatches: u64,
}

impl FirstLight {
    /// Compares `pixels` with the CPU twin.
    pub fn check(width: u32, height: u32, pixels: Vec<u8>) -> Self {
        let mut mismatches = 0u64;
        for y in 0..height {
            for x in 0..width {
                let i = ((y as usize * width as usize) + x as usize) * 4;
                if pixels.get(i..i + 4) != Some(&first_light_pixel(x, y)[..]) {
                    mismatches += 1;
                }
            }
        }
        FirstLight { width, height, pixels, mismatches }
    }
}

/// The first-light resources, recordable into any command buffer (a host's included).
pub struct FirstLightPass {
    kernel: ComputeKernel,
    set: DescriptorSet,
    image: StorageImage,
    readback: Buffer,
}

impl FirstLightPass {
    /// The kernel, image and readback buffer of a `width`×`height` pass on `ctx`.
    pub fn new(ctx: &GpuContext, width: u32, height: u32) -> GpuResult<Self> {
        let kernel = ctx.kernel(Kernel::FirstLight)?;
        let image = ctx.create_storage_image("first light", width, height, ImageFormat::Rgba8)?;
        let readback = ctx.create_buffer(
            "first light readback",
            image.byte_size(),
            vk::BufferUsageFlags::empty(),
            MemoryKind::Readback,
        )?;
        let set = kernel.descriptor_set_named(&[("target", Resource::Image(&image))])?;
        Ok(FirstLightPass { kernel, set, image, readback })
    }

    /// Records: layout transition, the labelled dispatch, the copy into the readback buffer
    /// and the barrier that makes it host-visible.
    pub fn record(&self, rec: &mut Recorder<'_>) -> GpuResult<()> {
        let (w, h) = (self.image.width(), self.image.height());
        rec.image_to_general(&self.image)?;
        let push = FirstLightPush { width: w, height: h };
        rec.dispatch_pass(
            "first_light",
            &self.kernel.pipeline,
            &[&self.set],
            bytemuck::bytes_of(&push),
            [w.div_ceil(GROUP), h.div_ceil(GROUP), 1],
        )?;
        rec.compute_to_transfer_barrier();
        rec.copy_image_to_buffer(&self.image, &self.readback)?;
        rec.to_host_barrier();
        Ok(())
    }

    /// Reads the result once the recorded commands have completed.
    pub fn finish(&self) -> GpuResult<FirstLight> {
        let pixels: Vec<u8> = self.readback.read()?;
        if pixels.len() as u64 != self.image.byte_size() {
            return Err(GpuError::InvalidArgument("first-light readback has the wrong size".into()));
        }
        Ok(FirstLight::check(self.image.width(), self.image.height(), pixels))
    }

    /// The image the pass writes.
    pub fn image(&self) -> &StorageImage {
        &self.image
    }
}

/// Runs first light on `ctx` in one submission and checks every pixel.
pub fn first_light(ctx: &GpuContext, width: u32, height: u32) -> GpuResult<FirstLight> {
    let pass = FirstLightPass::new(ctx, width, height)?;
    ctx.one_shot("first light", |rec| pass.record(rec))?;
    pass.finish()
}
