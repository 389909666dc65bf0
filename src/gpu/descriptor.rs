//! Descriptor set layouts from a list of bindings, pools and sets.

use ash::vk;
use std::sync::Arc;

use super::buffer::Buffer;
use super::context::{GpuContext, Retired};
use super::error::{GpuError, GpuResult};
use super::image::StorageImage;

/// What a binding holds; binding numbers are positions in the list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// A storage buffer (`buffer` block).
    StorageBuffer,
    /// A uniform buffer (`uniform` block).
    UniformBuffer,
    /// A storage image.
    StorageImage,
}

impl BindingKind {
    fn vk(self) -> vk::DescriptorType {
        match self {
            BindingKind::StorageBuffer => vk::DescriptorType::STORAGE_BUFFER,
            BindingKind::UniformBuffer => vk::DescriptorType::UNIFORM_BUFFER,
            BindingKind::StorageImage => vk::DescriptorType::STORAGE_IMAGE,
        }
    }
}

/// A resource written into one binding.
#[derive(Clone, Copy)]
pub enum Resource<'a> {
    /// The whole buffer.
    Buffer(&'a Buffer),
    /// `size` bytes from `offset`.
    BufferRange {
        /// The buffer.
        buffer: &'a Buffer,
        /// First byte of the range.
        offset: u64,
        /// Bytes in the range.
        size: u64,
    },
    /// An esvo storage image, in `GENERAL` layout.
    Image(&'a StorageImage),
    /// A host's storage-image view (2D, format matching the shader, `STORAGE` usage), used
    /// in `GENERAL` layout. The host keeps the view alive while the set is used.
    HostImageView(vk::ImageView),
}

/// A set layout for compute shaders: binding `i` is `bindings[i]`, one descriptor each.
pub struct DescriptorSetLayout {
    ctx: GpuContext,
    raw: vk::DescriptorSetLayout,
    bindings: Vec<BindingKind>,
}

impl GpuContext {
    /// A set layout with one descriptor per binding, binding `i` of kind `bindings[i]`.
    pub fn create_descriptor_set_layout(
        &self,
        name: &str,
        bindings: &[BindingKind],
    ) -> GpuResult<DescriptorSetLayout> {
        let vk_bindings: Vec<vk::DescriptorSetLayoutBinding> = bindings
            .iter()
            .enumerate()
            .map(|(i, kind)| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(i as u32)
                    .descriptor_type(kind.vk())
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let info = vk::DescriptorSetLayoutCreateInfo::default().bindings(&vk_bindings);
        // SAFETY: valid create info (distinct binding numbers) on a live device.
        let raw = unsafe { self.device().create_descriptor_set_layout(&info, None) }
            .map_err(|r| self.vk_err("vkCreateDescriptorSetLayout", r))?;
        self.name_object(raw, name);
        Ok(DescriptorSetLayout { ctx: self.clone(), raw, bindings: bindings.to_vec() })
    }

    /// A pool for `max_sets` sets of `layout`.
    pub fn create_descriptor_pool(
        &self,
        name: &str,
        layout: &DescriptorSetLayout,
        max_sets: u32,
    ) -> GpuResult<DescriptorPool> {
        self.same_device(&layout.ctx)?;
        if max_sets == 0 {
            return Err(GpuError::InvalidArgument(format!("descriptor pool `{name}` for 0 sets")));
        }
        let mut sizes: Vec<vk::DescriptorPoolSize> = Vec::new();
        for kind in &layout.bindings {
            match sizes.iter_mut().find(|s| s.ty == kind.vk()) {
                Some(s) => s.descriptor_count += max_sets,
                None => sizes.push(vk::DescriptorPoolSize { ty: kind.vk(), descriptor_count: max_sets }),
            }
        }
        let info = vk::DescriptorPoolCreateInfo::default().max_sets(max_sets).pool_sizes(&sizes);
        // SAFETY: valid create info on a live device (an empty layout gives no pool sizes,
        // which is allowed).
        let raw = unsafe { self.device().create_descriptor_pool(&info, None) }
            .map_err(|r| self.vk_err("vkCreateDescriptorPool", r))?;
        self.name_object(raw, name);
        Ok(DescriptorPool { inner: Arc::new(PoolInner { ctx: self.clone(), raw, owned: true }) })
    }

    /// The host's pool of [`DescriptorPoolPolicy::Host`](super::DescriptorPoolPolicy), as a
    /// [`DescriptorPool`] esvo allocates from but never destroys.
    pub(crate) fn host_descriptor_pool(&self, raw: vk::DescriptorPool) -> DescriptorPool {
        DescriptorPool { inner: Arc::new(PoolInner { ctx: self.clone(), raw, owned: false }) }
    }
}

impl DescriptorSetLayout {
    /// The Vulkan handle.
    pub fn raw(&self) -> vk::DescriptorSetLayout {
        self.raw
    }
    /// The kinds of its bindings, in binding order.
    pub fn bindings(&self) -> &[BindingKind] {
        &self.bindings
    }
}

impl Drop for DescriptorSetLayout {
    fn drop(&mut self) {
        // Pipeline layouts and sets made from it stay valid after it is destroyed; sets are
        // only written at allocation, which borrows the layout.
        self.ctx.shared.release([Retired::DescriptorSetLayout(self.raw)]);
    }
}

struct PoolInner {
    ctx: GpuContext,
    raw: vk::DescriptorPool,
    /// esvo created it; a host's pool is never destroyed here.
    owned: bool,
}

impl Drop for PoolInner {
    fn drop(&mut self) {
        // Its sets die with it; every DescriptorSet holds this Arc, so none is alive.
        if self.owned {
            self.ctx.shared.release([Retired::DescriptorPool(self.raw)]);
        }
    }
}

/// A descriptor pool; the sets allocated from it keep it alive.
pub struct DescriptorPool {
    inner: Arc<PoolInner>,
}

/// A descriptor set with its resources written. The resources must outlive the GPU work
/// that uses the set.
pub struct DescriptorSet {
    _pool: Arc<PoolInner>,
    raw: vk::DescriptorSet,
}

impl DescriptorSet {
    /// The Vulkan handle.
    pub fn raw(&self) -> vk::DescriptorSet {
        self.raw
    }
}

fn buffer_usage_ok(kind: BindingKind, buffer: &Buffer) -> bool {
    match kind {
        BindingKind::StorageBuffer => buffer.usage().contains(vk::BufferUsageFlags::STORAGE_BUFFER),
        BindingKind::UniformBuffer => buffer.usage().contains(vk::BufferUsageFlags::UNIFORM_BUFFER),
        BindingKind::StorageImage => false,
    }
}

impl DescriptorPool {
    /// Allocates a set of `layout` and writes `resources[i]` into binding `i`.
    pub fn allocate(
        &self,
        name: &str,
        layout: &DescriptorSetLayout,
        resources: &[Resource<'_>],
    ) -> GpuResult<DescriptorSet> {
        let ctx = &self.inner.ctx;
        ctx.same_device(&layout.ctx)?;
        if resources.len() != layout.bindings.len() {
            return Err(GpuError::InvalidArgument(format!(
                "set `{name}`: {} resources for {} bindings",
                resources.len(),
                layout.bindings.len()
            )));
        }
        // Check every resource before allocating anything.
        let mut buffer_infos = Vec::new();
        let mut image_infos = Vec::new();
        for (i, (kind, res)) in layout.bindings.iter().zip(resources).enumerate() {
            let bad = |what: &str| GpuError::InvalidArgument(format!("set `{name}` binding {i}: {what}"));
            match *res {
                Resource::Buffer(b) | Resource::BufferRange { buffer: b, .. } => {
                    ctx.same_device(b.context())?;
                    if !buffer_usage_ok(*kind, b) {
                        return Err(bad(&format!("buffer `{}` lacks the usage for a {kind:?}", b.name())));
                    }
                    let (offset, size) = match *res {
                        Resource::BufferRange { offset, size, .. } => (offset, size),
                        _ => (0, vk::WHOLE_SIZE),
                    };
                    if size != vk::WHOLE_SIZE
                        && (size == 0 || !matches!(offset.checked_add(size), Some(e) if e <= b.size()))
                    {
                        return Err(bad("range outside the buffer"));
                    }
                    buffer_infos.push((i, vk::DescriptorBufferInfo { buffer: b.raw(), offset, range: size }));
                }
                Resource::Image(_) | Resource::HostImageView(_) => {
                    let view = match *res {
                        Resource::Image(img) => {
                            ctx.same_device(img.context())?;
                            img.view()
                        }
                        Resource::HostImageView(v) => v,
                        _ => vk::ImageView::null(),
                    };
                    if *kind != BindingKind::StorageImage {
                        return Err(bad("an image for a buffer binding"));
                    }
                    if view == vk::ImageView::null() {
                        return Err(bad("a null image view"));
                    }
                    image_infos.push((
                        i,
                        vk::DescriptorImageInfo {
                            sampler: vk::Sampler::null(),
                            image_view: view,
                            image_layout: vk::ImageLayout::GENERAL,
                        },
                    ));
                }
            }
        }
        let layouts = [layout.raw];
        let alloc =
            vk::DescriptorSetAllocateInfo::default().descriptor_pool(self.inner.raw).set_layouts(&layouts);
        // SAFETY: pool and layout are live objects of this device; an esvo pool is only used
        // through `&self` of its single owner here, a host pool is not used by the host while
        // esvo creates objects (EMBEDDING.md, threading), and sets are never freed individually.
        let raw = unsafe { ctx.device().allocate_descriptor_sets(&alloc) }
            .map_err(|r| match r {
                vk::Result::ERROR_OUT_OF_POOL_MEMORY | vk::Result::ERROR_FRAGMENTED_POOL
                    if !self.inner.owned =>
                {
                    GpuError::InvalidArgument(format!(
                        "set `{name}`: the host's descriptor pool is full ({r})"
                    ))
                }
                r => ctx.vk_err("vkAllocateDescriptorSets", r),
            })?
            .first()
            .copied()
            .ok_or_else(|| GpuError::InvalidArgument("no descriptor set allocated".into()))?;
        ctx.name_object(raw, name);
        let mut writes = Vec::new();
        for (i, info) in &buffer_infos {
            writes.push(
                vk::WriteDescriptorSet::default()
                    .dst_set(raw)
                    .dst_binding(*i as u32)
                    .descriptor_type(layout.bindings[*i].vk())
                    .buffer_info(std::slice::from_ref(info)),
            );
        }
        for (i, info) in &image_infos {
            writes.push(
                vk::WriteDescriptorSet::default()
                    .dst_set(raw)
                    .dst_binding(*i as u32)
                    .descriptor_type(vk::DescriptorType::STORAGE_IMAGE)
                    .image_info(std::slice::from_ref(info)),
            );
        }
        // SAFETY: the set was just allocated (no GPU use yet) and every write matches its
        // layout binding type with live resources checked above.
        unsafe { ctx.device().update_descriptor_sets(&writes, &[]) };
        Ok(DescriptorSet { _pool: self.inner.clone(), raw })
    }
}
