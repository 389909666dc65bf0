//! Tearing a context down, in one place: objects retired while in use, a failed
//! construction, and the last handle's drop (children before parents; only what esvo
//! created).

use super::create::Parts;
use super::*;

/// A Vulkan object (or memory) esvo created and no longer needs.
pub(crate) enum Retired {
    Buffer(vk::Buffer),
    Image(vk::Image),
    ImageView(vk::ImageView),
    Pipeline(vk::Pipeline),
    PipelineLayout(vk::PipelineLayout),
    DescriptorPool(vk::DescriptorPool),
    DescriptorSetLayout(vk::DescriptorSetLayout),
    QueryPool(vk::QueryPool),
    Memory(gpu_allocator::vulkan::Allocation),
}

impl Shared {
    /// Destroys `items` now, or later if a timed-out submission may still use them.
    pub(crate) fn release(&self, items: impl IntoIterator<Item = Retired>) {
        if self.abandoned_work_running() {
            lock(&self.deferred).extend(items);
            return;
        }
        let earlier = std::mem::take(&mut *lock(&self.deferred));
        for item in earlier.into_iter().chain(items) {
            // SAFETY: no submission esvo made is still running (checked above), and by the
            // ownership contract neither is host work using these objects.
            unsafe { self.destroy(item) };
        }
    }

    /// Polls timed-out submissions, cleaning up those that finished since.
    fn abandoned_work_running(&self) -> bool {
        let mut list = lock(&self.abandoned);
        list.retain(|&(fence, pool)| {
            // SAFETY: the fence is live (destroyed only here or at drop).
            match unsafe { self.device.get_fence_status(fence) } {
                Ok(true) => {
                    // SAFETY: the work finished, so its fence and pool are unused.
                    unsafe {
                        self.device.destroy_fence(fence, None);
                        self.device.destroy_command_pool(pool, None);
                    }
                    false
                }
                _ => true,
            }
        });
        !list.is_empty()
    }

    /// # Safety
    /// The GPU must no longer use `item`.
    unsafe fn destroy(&self, item: Retired) {
        let d = &self.device;
        // SAFETY: the caller guarantees the object is unused; esvo created it on `d`.
        unsafe {
            match item {
                Retired::Buffer(b) => d.destroy_buffer(b, None),
                Retired::Image(i) => d.destroy_image(i, None),
                Retired::ImageView(v) => d.destroy_image_view(v, None),
                Retired::Pipeline(p) => d.destroy_pipeline(p, None),
                Retired::PipelineLayout(l) => d.destroy_pipeline_layout(l, None),
                Retired::DescriptorPool(p) => d.destroy_descriptor_pool(p, None),
                Retired::DescriptorSetLayout(l) => d.destroy_descriptor_set_layout(l, None),
                Retired::QueryPool(q) => d.destroy_query_pool(q, None),
                Retired::Memory(a) => {
                    if let Err(e) = lock(&self.allocator).free(a) {
                        log::warn!("freeing GPU memory: {e}");
                    }
                }
            }
        }
    }
}

impl Parts {
    /// Cleans up after a failed `finish`: only what esvo created.
    pub(super) fn destroy_owned(self) {
        // SAFETY: nothing else uses these handles yet; order: device, messenger, instance.
        unsafe {
            if self.owned {
                self.device.destroy_device(None);
            }
            if let Some(m) = &self.messenger {
                m.destroy();
            }
            if self.owned {
                self.instance.destroy_instance(None);
            }
        }
    }
}

/// Owned handles of a context under construction, destroyed if construction fails.
pub(super) struct Partial {
    pub(super) instance: Option<ash::Instance>,
    pub(super) messenger: Option<DebugMessenger>,
    pub(super) device: Option<ash::Device>,
}

impl Drop for Partial {
    fn drop(&mut self) {
        // SAFETY: these were created by `GpuContext::new` and not handed on (handed-on
        // handles are taken out first); children are destroyed before parents.
        unsafe {
            if let Some(d) = self.device.take() {
                d.destroy_device(None);
            }
            if let Some(m) = self.messenger.take() {
                m.destroy();
            }
            if let Some(i) = self.instance.take() {
                i.destroy_instance(None);
            }
        }
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        let abandoned = std::mem::take(&mut *lock(&self.abandoned));
        // SAFETY: this is the last reference: no esvo object or recording is alive. Timed-out
        // work is waited for before its fence/pool go (owned: the whole device idles).
        unsafe {
            if self.owned {
                if let Err(e) = self.device.device_wait_idle() {
                    log::warn!("vkDeviceWaitIdle at shutdown: {e}");
                }
            }
            for (fence, pool) in abandoned {
                if self.owned || self.device.wait_for_fences(&[fence], true, u64::MAX).is_ok() {
                    self.device.destroy_fence(fence, None);
                    self.device.destroy_command_pool(pool, None);
                }
            }
            for item in std::mem::take(&mut *lock(&self.deferred)) {
                self.destroy(item);
            }
            if self.pipeline_cache_file.is_some() {
                if let Err(e) = self.save_pipeline_cache() {
                    log::warn!("{e}");
                }
            }
            if self.pipeline_cache_owned {
                self.device.destroy_pipeline_cache(self.pipeline_cache, None);
            }
            // esvo's own allocator frees its memory blocks on drop and must go before the
            // device; a host's allocator lives on in the host's hands.
            ManuallyDrop::drop(&mut self.allocator);
            if self.owned {
                self.device.destroy_device(None);
            }
            if let Some(m) = &self.messenger {
                m.destroy();
            }
            if self.owned {
                self.instance.destroy_instance(None);
            }
        }
    }
}
