//! The pipeline cache every esvo pipeline is created through: none, a host's
//! `VkPipelineCache` (borrowed, never destroyed), or one esvo loads from and saves to a
//! file.
//!
//! A cache file is untrusted: it is handed to the driver only when esvo's own envelope
//! (magic, length, CRC-32 of the payload) and the Vulkan header inside it (header size and
//! version, vendor, device and pipeline-cache UUID of this device) check out. Anything
//! else is ignored with one warning naming the file and the problem; the cache then starts
//! empty and the next save replaces the file.

use ash::vk;
use std::path::{Path, PathBuf};

/// Where the pipeline cache comes from.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum PipelineCacheSource {
    /// No cache: pipelines are compiled from scratch every time (the default).
    #[default]
    None,
    /// The host's cache. esvo creates its pipelines through it and never destroys it; it
    /// must stay valid until the context and every object made from it have dropped.
    Host(vk::PipelineCache),
    /// A file esvo loads at context creation (when present and valid) and writes back with
    /// [`GpuContext::save_pipeline_cache`](super::GpuContext::save_pipeline_cache) and
    /// when the context drops.
    File(PathBuf),
}

/// First bytes of an esvo pipeline-cache file.
const MAGIC: &[u8; 8] = b"ESVOPCC1";
/// Envelope: magic, payload length (u64 LE), CRC-32 of the payload (u32 LE), reserved u32.
const ENVELOPE: usize = 24;
/// `sizeof(VkPipelineCacheHeaderVersionOne)`.
const VK_HEADER: usize = 32;
/// Larger files are not read (a driver's cache of esvo's few kernels is far smaller).
pub const MAX_CACHE_FILE_BYTES: u64 = 256 << 20;

/// What identifies the device a cache was written for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct CacheIdentity {
    pub(crate) vendor_id: u32,
    pub(crate) device_id: u32,
    pub(crate) uuid: [u8; vk::UUID_SIZE],
}

impl CacheIdentity {
    pub(crate) fn of(props: &vk::PhysicalDeviceProperties) -> Self {
        CacheIdentity {
            vendor_id: props.vendor_id,
            device_id: props.device_id,
            uuid: props.pipeline_cache_uuid,
        }
    }
}

fn le32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// The Vulkan cache data inside `file`, or why it cannot be used on `device`.
pub(crate) fn unwrap_cache_file<'a>(file: &'a [u8], device: &CacheIdentity) -> Result<&'a [u8], String> {
    if file.len() < ENVELOPE || &file[..8] != MAGIC {
        return Err("not an esvo pipeline-cache file (bad magic)".into());
    }
    let len = u64::from_le_bytes(file[8..16].try_into().unwrap_or([0; 8]));
    let payload = &file[ENVELOPE..];
    if len != payload.len() as u64 {
        return Err(format!("payload of {} bytes, the header says {len} (truncated?)", payload.len()));
    }
    if crc32fast::hash(payload) != le32(file, 16) {
        return Err("checksum mismatch (corrupt file)".into());
    }
    if payload.len() < VK_HEADER {
        return Err(format!("{} bytes of cache data, shorter than the Vulkan header", payload.len()));
    }
    let (header_size, version) = (le32(payload, 0) as usize, le32(payload, 4));
    if header_size < VK_HEADER || header_size > payload.len() {
        return Err(format!("Vulkan header size {header_size} (32..={})", payload.len()));
    }
    if version != vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32 {
        return Err(format!("Vulkan header version {version} (expected 1)"));
    }
    let (vendor, dev) = (le32(payload, 8), le32(payload, 12));
    if vendor != device.vendor_id || dev != device.device_id || payload[16..32] != device.uuid {
        return Err(format!(
            "written for device {vendor:#x}:{dev:#x} with another pipeline-cache UUID (this is {:#x}:{:#x})",
            device.vendor_id, device.device_id
        ));
    }
    Ok(payload)
}

/// `data` (from `vkGetPipelineCacheData`) wrapped in esvo's envelope.
pub(crate) fn wrap_cache_data(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(ENVELOPE + data.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(data.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(data).to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(data);
    out
}

/// The usable cache data of the file at `path` for `device`: empty when the file is
/// missing; empty with one warning when it is unreadable, too large or invalid.
pub(crate) fn load_cache_file(path: &Path, device: &CacheIdentity) -> Vec<u8> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Vec::new(),
        Err(e) => {
            log::warn!("{}: pipeline cache ignored: {e}", path.display());
            return Vec::new();
        }
    };
    if !meta.is_file() || meta.len() > MAX_CACHE_FILE_BYTES {
        log::warn!(
            "{}: pipeline cache ignored: not a regular file of at most {MAX_CACHE_FILE_BYTES} bytes",
            path.display()
        );
        return Vec::new();
    }
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) => {
            log::warn!("{}: pipeline cache ignored: {e}", path.display());
            return Vec::new();
        }
    };
    match unwrap_cache_file(&bytes, device) {
        Ok(data) => data.to_vec(),
        Err(why) => {
            log::warn!("{}: pipeline cache ignored: {why}", path.display());
            Vec::new()
        }
    }
}

/// Writes `data` wrapped in the envelope to `path` through a temporary file and a rename,
/// so a reader never sees half a file.
pub(crate) fn save_cache_file(path: &Path, data: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, wrap_cache_data(data))?;
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn identity() -> CacheIdentity {
        CacheIdentity { vendor_id: 0x10005, device_id: 7, uuid: [3; 16] }
    }

    fn vk_data(id: &CacheIdentity) -> Vec<u8> {
        let mut d = Vec::new();
        d.extend_from_slice(&32u32.to_le_bytes());
        d.extend_from_slice(&1u32.to_le_bytes());
        d.extend_from_slice(&id.vendor_id.to_le_bytes());
        d.extend_from_slice(&id.device_id.to_le_bytes());
        d.extend_from_slice(&id.uuid);
        d.extend_from_slice(b"driver blob");
        d
    }

    #[test]
    fn a_wrapped_cache_reads_back_and_hostile_files_are_refused() {
        let id = identity();
        let data = vk_data(&id);
        let file = wrap_cache_data(&data);
        assert_eq!(unwrap_cache_file(&file, &id), Ok(&data[..]));

        let refused = |f: &[u8], dev: &CacheIdentity| unwrap_cache_file(f, dev).is_err();
        assert!(refused(b"", &id));
        assert!(refused(&file[..file.len() - 1], &id), "truncated");
        let mut flipped = file.clone();
        *flipped.last_mut().expect("bytes") ^= 1;
        assert!(refused(&flipped, &id), "corrupt payload");
        let other = CacheIdentity { device_id: 8, ..id };
        assert!(refused(&file, &other), "another device");
        let other_uuid = CacheIdentity { uuid: [4; 16], ..id };
        assert!(refused(&file, &other_uuid), "another driver build");
        // Well-wrapped but lying Vulkan headers.
        for (at, value) in [(0usize, 8u32), (0, 4096), (4, 2)] {
            let mut d = data.clone();
            d[at..at + 4].copy_from_slice(&value.to_le_bytes());
            assert!(refused(&wrap_cache_data(&d), &id), "header word {at} = {value}");
        }
        assert!(refused(&wrap_cache_data(&data[..20]), &id), "short Vulkan header");
    }

    #[test]
    fn files_on_disk_load_save_and_hostile_ones_are_ignored() {
        let dir = std::env::temp_dir().join(format!("esvo-pcc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let id = identity();
        let path = dir.join("cache.bin");
        assert!(load_cache_file(&path, &id).is_empty(), "missing file");
        save_cache_file(&path, &vk_data(&id)).expect("save");
        assert_eq!(load_cache_file(&path, &id), vk_data(&id));
        std::fs::write(&path, b"garbage garbage garbage garbage garbage").expect("write");
        assert!(load_cache_file(&path, &id).is_empty(), "garbage");
        assert!(load_cache_file(&dir, &id).is_empty(), "a directory");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
