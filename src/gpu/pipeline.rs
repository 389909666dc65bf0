//! Compute pipelines from SPIR-V words, with their pipeline layout and push constants.

use ash::vk;

use super::context::{GpuContext, Retired};
use super::descriptor::{BindingKind, DescriptorPool, DescriptorSet, DescriptorSetLayout, Resource};
use super::error::{GpuError, GpuResult};
use crate::abi::interface::{DescriptorKind, KernelAbi};
use crate::abi::Kernel;

/// A compute pipeline and its layout. Entry point `main`.
pub struct ComputePipeline {
    ctx: GpuContext,
    layout: vk::PipelineLayout,
    raw: vk::Pipeline,
    push_constant_size: u32,
    name: String,
}

impl GpuContext {
    /// Builds a pipeline from SPIR-V with `set_layouts` as sets 0.. and `push_constant_size`
    /// bytes of push constants (a multiple of 4, 0 for none).
    pub fn create_compute_pipeline(
        &self,
        name: &str,
        spirv: &[u32],
        set_layouts: &[&DescriptorSetLayout],
        push_constant_size: u32,
    ) -> GpuResult<ComputePipeline> {
        if spirv.first() != Some(&0x0723_0203) {
            return Err(GpuError::InvalidArgument(format!("pipeline `{name}`: not SPIR-V (bad magic)")));
        }
        let max = self.info().max_push_constants_size;
        if !push_constant_size.is_multiple_of(4) || push_constant_size > max {
            return Err(GpuError::InvalidArgument(format!(
                "pipeline `{name}`: {push_constant_size} push-constant bytes (multiple of 4, at most {max})"
            )));
        }
        let device = self.device();
        let module_info = vk::ShaderModuleCreateInfo::default().code(spirv);
        // SAFETY: the words start with the SPIR-V magic; the driver validates the rest.
        let module = unsafe { device.create_shader_module(&module_info, None) }
            .map_err(|r| self.vk_err("vkCreateShaderModule", r))?;
        self.name_object(module, &format!("{name} module"));
        let result = self.build_pipeline(name, module, set_layouts, push_constant_size);
        // SAFETY: a module may be destroyed once pipelines using it exist (or failed).
        unsafe { device.destroy_shader_module(module, None) };
        result
    }

    fn build_pipeline(
        &self,
        name: &str,
        module: vk::ShaderModule,
        set_layouts: &[&DescriptorSetLayout],
        push_constant_size: u32,
    ) -> GpuResult<ComputePipeline> {
        let device = self.device();
        let raw_layouts: Vec<vk::DescriptorSetLayout> = set_layouts.iter().map(|l| l.raw()).collect();
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::COMPUTE)
            .offset(0)
            .size(push_constant_size)];
        let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&raw_layouts);
        if push_constant_size > 0 {
            layout_info = layout_info.push_constant_ranges(&ranges);
        }
        // SAFETY: live set layouts of this device; a valid push-constant range.
        let layout = unsafe { device.create_pipeline_layout(&layout_info, None) }
            .map_err(|r| self.vk_err("vkCreatePipelineLayout", r))?;
        self.name_object(layout, &format!("{name} layout"));
        let mut pipeline = ComputePipeline {
            ctx: self.clone(),
            layout,
            raw: vk::Pipeline::null(),
            push_constant_size,
            name: name.into(),
        };
        let mut stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(c"main");
        // A required width (GpuContext::require_subgroup_size, checked against the device's
        // range there); the default width needs no request.
        let required = self.shared.required_subgroup_size.load(std::sync::atomic::Ordering::Relaxed);
        let mut size_info =
            vk::PipelineShaderStageRequiredSubgroupSizeCreateInfo::default().required_subgroup_size(required);
        if required != 0 && self.info().enabled.subgroup_size_control {
            stage = stage.push_next(&mut size_info);
        }
        let info = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout)];
        // SAFETY: module and layout are live; one create info; the context's pipeline cache
        // is live for its lifetime and internally synchronised.
        let created = unsafe { device.create_compute_pipelines(self.shared.pipeline_cache, &info, None) };
        pipeline.raw = match created {
            Ok(p) => p.first().copied().unwrap_or_default(),
            Err((_, r)) => return Err(self.vk_err("vkCreateComputePipelines", r)),
        };
        self.name_object(pipeline.raw, name);
        Ok(pipeline)
    }

    /// A kernel by its typed id: set 0 laid out from its bindings table
    /// ([`crate::abi::KERNELS`]), push constants the size of its push block.
    pub fn kernel(&self, kernel: Kernel) -> GpuResult<ComputeKernel> {
        let abi = kernel.abi();
        let mut bindings = Vec::with_capacity(abi.bindings.len());
        for (i, b) in abi.bindings.iter().enumerate() {
            if (b.set, b.binding) != (0, i as u32) {
                return Err(GpuError::InvalidArgument(format!(
                    "kernel `{}`: binding `{}` is ({}, {}); set 0 is numbered from 0 without gaps",
                    abi.kernel, b.name, b.set, b.binding
                )));
            }
            bindings.push(match b.kind {
                DescriptorKind::UniformBuffer => BindingKind::UniformBuffer,
                DescriptorKind::StorageBuffer => BindingKind::StorageBuffer,
                DescriptorKind::StorageImage => BindingKind::StorageImage,
            });
        }
        let mut k = self.create_kernel(abi.kernel, &bindings, kernel.push_size())?;
        k.abi = Some(abi);
        Ok(k)
    }

    /// A kernel from this context's shader library by name (see [`crate::shaders`]); for
    /// kernels outside [`Kernel`] (a shader folder's own), with their bindings by position.
    pub fn create_kernel(
        &self,
        shader: &str,
        bindings: &[BindingKind],
        push_constant_size: u32,
    ) -> GpuResult<ComputeKernel> {
        let words = self.shaders().get(shader)?;
        let set_layout = self.create_descriptor_set_layout(&format!("{shader} set 0"), bindings)?;
        let pipeline = self.create_compute_pipeline(shader, words, &[&set_layout], push_constant_size)?;
        Ok(ComputeKernel { pipeline, set_layout, abi: None })
    }
}

impl ComputePipeline {
    /// The Vulkan pipeline.
    pub fn raw(&self) -> vk::Pipeline {
        self.raw
    }
    /// Its layout.
    pub fn layout(&self) -> vk::PipelineLayout {
        self.layout
    }
    /// Push-constant bytes of the layout.
    pub fn push_constant_size(&self) -> u32 {
        self.push_constant_size
    }
    /// Its debug name (the kernel name).
    pub fn name(&self) -> &str {
        &self.name
    }
    pub(crate) fn context(&self) -> &GpuContext {
        &self.ctx
    }
}

impl Drop for ComputePipeline {
    fn drop(&mut self) {
        let pipeline = (self.raw != vk::Pipeline::null()).then_some(Retired::Pipeline(self.raw));
        self.ctx.shared.release(pipeline.into_iter().chain([Retired::PipelineLayout(self.layout)]));
    }
}

/// The common case: one pipeline with one descriptor set (set 0) of `bindings`.
pub struct ComputeKernel {
    /// The pipeline.
    pub pipeline: ComputePipeline,
    /// Layout of its set 0.
    pub set_layout: DescriptorSetLayout,
    /// The kernel table's entry, for kernels made by [`GpuContext::kernel`].
    abi: Option<&'static KernelAbi>,
}

impl ComputeKernel {
    /// A set for this kernel with `resources[i]` in binding `i` (from its own small pool).
    pub fn descriptor_set(&self, resources: &[Resource<'_>]) -> GpuResult<DescriptorSet> {
        let ctx = self.pipeline.context();
        let name = format!("{} set", self.pipeline.name());
        let pool: DescriptorPool = match ctx.descriptor_pool_policy() {
            super::DescriptorPoolPolicy::Owned => {
                ctx.create_descriptor_pool(&format!("{name} pool"), &self.set_layout, 1)?
            }
            super::DescriptorPoolPolicy::Host(raw) => ctx.host_descriptor_pool(raw),
        };
        pool.allocate(&name, &self.set_layout, resources)
    }

    /// A set with each resource in the binding its kernel-table name addresses
    /// ([`crate::abi::KERNELS`]: the GLSL block or image name, e.g. `"Frame"`). Every binding
    /// must be named exactly once; an unknown, repeated or missing name is an error.
    pub fn descriptor_set_named(&self, resources: &[(&str, Resource<'_>)]) -> GpuResult<DescriptorSet> {
        let abi = self.abi.ok_or_else(|| {
            GpuError::InvalidArgument(format!(
                "kernel `{}` has no kernel-table entry: bind its resources by position",
                self.pipeline.name()
            ))
        })?;
        let ordered = order_by_name(abi, resources)?;
        self.descriptor_set(&ordered)
    }
}

/// `resources` in binding order of `abi`, each named binding exactly once.
fn order_by_name<'a>(abi: &KernelAbi, resources: &[(&str, Resource<'a>)]) -> GpuResult<Vec<Resource<'a>>> {
    let err = |m: String| Err(GpuError::InvalidArgument(format!("kernel `{}`: {m}", abi.kernel)));
    let mut slots: Vec<Option<Resource<'a>>> = vec![None; abi.bindings.len()];
    for (name, r) in resources {
        let Some(i) = abi.bindings.iter().position(|b| b.name == *name) else {
            let names: Vec<&str> = abi.bindings.iter().map(|b| b.name).collect();
            return err(format!("no binding named `{name}` (it has {})", names.join(", ")));
        };
        if slots[i].replace(*r).is_some() {
            return err(format!("binding `{name}` is given twice"));
        }
    }
    let mut ordered = Vec::with_capacity(slots.len());
    for (b, slot) in abi.bindings.iter().zip(slots) {
        match slot {
            Some(r) => ordered.push(r),
            None => return err(format!("binding `{}` is not given", b.name)),
        }
    }
    Ok(ordered)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ash::vk::Handle;

    #[test]
    fn bindings_by_name_are_ordered_and_checked() {
        let abi = Kernel::Secondary.abi();
        let view = |raw| Resource::HostImageView(vk::ImageView::from_raw(raw));
        let raw_of = |r: &Resource<'_>| match r {
            Resource::HostImageView(v) => v.as_raw(),
            _ => 0,
        };
        // Given in any order, returned in binding order.
        let given: Vec<(&str, Resource<'_>)> =
            abi.bindings.iter().enumerate().rev().map(|(i, b)| (b.name, view(i as u64 + 1))).collect();
        let ordered = order_by_name(abi, &given).expect("all bindings named");
        let raws: Vec<u64> = ordered.iter().map(raw_of).collect();
        assert_eq!(raws, (1..=abi.bindings.len() as u64).collect::<Vec<_>>());

        let msg = |r: GpuResult<Vec<Resource<'_>>>| r.err().map(|e| e.to_string()).unwrap_or_default();
        let missing = msg(order_by_name(abi, &given[1..]));
        assert!(missing.contains("is not given"), "{missing}");
        let mut extra = given.clone();
        extra.push(("Nonesuch", view(99)));
        let extra = msg(order_by_name(abi, &extra));
        assert!(extra.contains("no binding named `Nonesuch`"), "{extra}");
        let mut twice = given.clone();
        twice.push(given[0]);
        let twice = msg(order_by_name(abi, &twice));
        assert!(twice.contains("given twice"), "{twice}");
    }
}
