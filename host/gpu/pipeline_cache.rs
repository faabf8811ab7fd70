//! A Vulkan pipeline cache kept on disk, so that a second run of the same kernels can skip
//! the driver's compile where the driver caches it. One file per device, named after its
//! vendor, device and pipelineCacheUUID; written atomically when the context ends.
//!
//! File layout: the envelope of `crate::files` (the 8-byte magic `RWPCACH1`, the data's
//! length (u64 LE), its FNV-1a hash (u64 LE), no key: the file's name is the device's), then
//! the data `vkGetPipelineCacheData` returned. A file is used only when the length and
//! hash agree and the data's own header (VkPipelineCacheHeaderVersionOne:
//! header size >= 32, version 1, this device's vendor and device ids and cache UUID) fits
//! this device; anything else is ignored and the run starts with an empty cache, so a
//! corrupt or foreign file never reaches the driver.

use super::{vk_call, Context, Inner};
use crate::error::Result;
use crate::files::{seal, unseal};
use ash::vk;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"RWPCACH1";
const HEADER_ONE: usize = 32; // sizeof(VkPipelineCacheHeaderVersionOne)

/// What `Context::use_pipeline_cache` found on disk.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PipelineCacheLoad {
    /// The file's data was handed to the driver (its size in bytes).
    Loaded(usize),
    /// No file yet: the cache starts empty and is written at the end.
    Missing,
    /// The file was unusable (why), and is replaced at the end.
    Rejected(&'static str),
    /// This context already has a cache (from an earlier call), which it keeps.
    AlreadyOpen,
}

/// The live cache: its handle and the file it is saved to.
pub(super) struct PipelineCacheFile {
    pub cache: vk::PipelineCache,
    pub path: PathBuf,
}

/// The driver data inside a cache file, if the file is whole and made for this device.
pub(super) fn validate<'a>(
    file: &'a [u8],
    vendor: u32,
    device: u32,
    uuid: &[u8; 16],
) -> std::result::Result<&'a [u8], &'static str> {
    let data = unseal(file, MAGIC, &[])?;
    if data.len() < HEADER_ONE {
        return Err("data shorter than the Vulkan pipeline cache header");
    }
    let word = |at: usize| u32::from_le_bytes(data[at..at + 4].try_into().expect("4 bytes"));
    let header_size = word(0) as usize;
    if header_size < HEADER_ONE || header_size > data.len() {
        return Err("bad header size");
    }
    if word(4) != vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32 {
        return Err("unknown header version");
    }
    if word(8) != vendor || word(12) != device || &data[16..32] != uuid {
        return Err("made by another device or driver version");
    }
    Ok(data)
}

fn envelope(data: &[u8]) -> Vec<u8> {
    seal(MAGIC, &[], data)
}

impl Inner {
    /// Save the cache to its file and destroy it (from Drop, before the device goes).
    pub(super) fn close_pipeline_cache(&mut self) {
        let Some(file) = self.pipeline_cache.get_mut().ok().and_then(|c| c.take()) else { return };
        // SAFETY: every pipeline is gone (they hold the Inner); the cache is ours alone.
        let data = unsafe { self.device.get_pipeline_cache_data(file.cache) };
        unsafe { self.device.destroy_pipeline_cache(file.cache, None) };
        if let Ok(data) = data {
            // Best effort: a read-only cache folder only costs the next run its compile.
            let _ = std::fs::create_dir_all(file.path.parent().unwrap_or(Path::new(".")))
                .and_then(|_| crate::output::write_atomic(&file.path, &envelope(&data)));
        }
    }

    /// The handle kernels create their pipelines through (null: no cache).
    pub(super) fn pipeline_cache_handle(&self) -> vk::PipelineCache {
        self.pipeline_cache.lock().expect("pipeline cache lock").as_ref().map_or(vk::PipelineCache::null(), |f| f.cache)
    }
}

impl Context {
    /// The cache file of this device in `dir`.
    pub fn pipeline_cache_path(&self, dir: &Path) -> PathBuf {
        let i = &self.inner.info;
        let uuid: String = i.pipeline_cache_uuid.iter().map(|b| format!("{b:02x}")).collect();
        dir.join(format!("{:04x}-{:04x}-{uuid}.bin", i.vendor_id, i.device_id))
    }

    /// Create pipelines through a Vulkan pipeline cache loaded from (and, when this
    /// context ends, saved to) this device's file in `dir`. Kernels created before the
    /// call do not use it; a second call keeps the first cache.
    pub fn use_pipeline_cache(&self, dir: &Path) -> Result<PipelineCacheLoad> {
        let mut slot = self.inner.pipeline_cache.lock().expect("pipeline cache lock");
        if slot.is_some() {
            return Ok(PipelineCacheLoad::AlreadyOpen);
        }
        let path = self.pipeline_cache_path(dir);
        let i = &self.inner.info;
        let bytes = std::fs::read(&path).ok();
        let (initial, load): (&[u8], _) = match &bytes {
            None => (&[], PipelineCacheLoad::Missing),
            Some(b) => match validate(b, i.vendor_id, i.device_id, &i.pipeline_cache_uuid) {
                Ok(data) => (data, PipelineCacheLoad::Loaded(data.len())),
                Err(why) => (&[], PipelineCacheLoad::Rejected(why)),
            },
        };
        let info = vk::PipelineCacheCreateInfo::default().initial_data(initial);
        // SAFETY: the create info points at `initial`, alive for the call; the data was
        // checked against this device's header above.
        let cache = unsafe { self.inner.device.create_pipeline_cache(&info, None) }
            .map_err(vk_call("vkCreatePipelineCache"))?;
        *slot = Some(PipelineCacheFile { cache, path });
        Ok(load)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(vendor: u32, device: u32, uuid: [u8; 16], body: &[u8]) -> Vec<u8> {
        let mut d = Vec::new();
        for w in [32u32, 1, vendor, device] {
            d.extend_from_slice(&w.to_le_bytes());
        }
        d.extend_from_slice(&uuid);
        d.extend_from_slice(body);
        d
    }

    #[test]
    fn a_whole_file_for_this_device_is_accepted() {
        let d = data(0x10005, 7, [3; 16], b"driver bytes");
        let file = envelope(&d);
        assert_eq!(validate(&file, 0x10005, 7, &[3; 16]), Ok(&d[..]));
    }

    #[test]
    fn damaged_or_foreign_files_are_rejected() {
        let d = data(1, 2, [9; 16], b"0123456789");
        let good = envelope(&d);
        let check = |f: &[u8]| validate(f, 1, 2, &[9; 16]).is_ok();
        assert!(check(&good));
        assert!(!check(&good[..good.len() - 1]), "truncated");
        let mut flipped = good.clone();
        flipped[crate::files::ENVELOPE + 35] ^= 1;
        assert!(!check(&flipped), "a flipped bit");
        assert!(!check(b"") && !check(b"RWPCACH1") && !check(&[0xff; 64]));
        assert!(validate(&good, 1, 3, &[9; 16]).is_err(), "another device");
        assert!(validate(&good, 1, 2, &[8; 16]).is_err(), "another driver build");
        let mut version = d.clone();
        version[4] = 2;
        assert!(!check(&envelope(&version)), "header version 2");
        let mut size = d.clone();
        size[0] = 200;
        assert!(!check(&envelope(&size)), "header larger than the data");
        assert!(!check(&envelope(&d[..20])), "no whole header");
    }
}
