//! A `VkPipelineCache`, optionally persisted on disk so a second run skips shader compilation.
//!
//! Specialised pipelines multiply the number of pipelines a user meets (one per effect set and
//! variant), so compiling each only once per driver matters. The file is the driver's own cache
//! blob behind a small strahl header:
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `STRAHLPC` |
//! | 4 | strahl format version (1), little endian |
//! | 8 | length of the blob that follows |
//! | 8 | FNV-1a 64 checksum of the blob |
//! | n | `vkGetPipelineCacheData`'s blob, which starts with Vulkan's own header (vendor, device, pipelineCacheUUID) |
//!
//! A file that is truncated, corrupt or made by another device or driver is ignored (with a
//! debug log) and replaced on save: drivers are required to reject foreign data themselves, but
//! not all have been robust about it, so strahl never hands them a blob it hasn't checked.
//! Saving writes a temporary file and renames it, so a crash never leaves a half-written cache.

use std::path::{Path, PathBuf};

use ash::vk;

use super::Context;
use crate::error::{Result, VkContext};

const MAGIC: &[u8; 8] = b"STRAHLPC";
const FORMAT_VERSION: u32 = 1;
const HEADER_BYTES: usize = 8 + 4 + 8 + 8;
/// `VkPipelineCacheHeaderVersionOne`: header size, header version, vendor id, device id, UUID.
const VK_HEADER_BYTES: usize = 16 + vk::UUID_SIZE;

/// What the device's cache blobs must start with (from its physical-device properties).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CacheKey {
    pub vendor_id: u32,
    pub device_id: u32,
    pub driver_version: u32,
    pub uuid: [u8; vk::UUID_SIZE],
}

impl CacheKey {
    pub fn of(ctx: &Context) -> CacheKey {
        // SAFETY: the physical device belongs to the context's instance.
        let p = unsafe { ctx.instance.get_physical_device_properties(ctx.physical_device) };
        CacheKey { vendor_id: p.vendor_id, device_id: p.device_id, driver_version: p.driver_version, uuid: p.pipeline_cache_uuid }
    }

    /// One file per device and driver, so switching GPUs or drivers never evicts the other's cache.
    pub fn file_name(&self) -> String {
        let uuid: String = self.uuid.iter().map(|b| format!("{b:02x}")).collect();
        format!("pipelines-{:04x}-{:04x}-{:08x}-{uuid}.bin", self.vendor_id, self.device_id, self.driver_version)
    }
}

/// The directory pipeline caches live in: `$STRAHL_CACHE_DIR` (empty: no disk cache), else
/// `$XDG_CACHE_HOME/strahl`, else `$HOME/.cache/strahl`; `None` when none of them is set.
pub fn default_dir() -> Option<PathBuf> {
    let var = |name: &str| std::env::var_os(name);
    if let Some(dir) = var("STRAHL_CACHE_DIR") {
        return (!dir.is_empty()).then(|| PathBuf::from(dir));
    }
    if let Some(dir) = var("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(dir).join("strahl"));
    }
    var("HOME").filter(|d| !d.is_empty()).map(|h| PathBuf::from(h).join(".cache").join("strahl"))
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The blob inside a cache file, or why the file can't be used.
pub fn parse_file<'a>(bytes: &'a [u8], key: &CacheKey) -> std::result::Result<&'a [u8], String> {
    if bytes.len() < HEADER_BYTES || &bytes[..8] != MAGIC {
        return Err("not a strahl pipeline cache".into());
    }
    let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap());
    let quad = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    if word(8) != FORMAT_VERSION {
        return Err(format!("format version {} (expected {FORMAT_VERSION})", word(8)));
    }
    let blob = &bytes[HEADER_BYTES..];
    if quad(12) != blob.len() as u64 {
        return Err(format!("truncated: {} of {} bytes", blob.len(), quad(12)));
    }
    if quad(20) != fnv1a(blob) {
        return Err("checksum mismatch".into());
    }
    if blob.len() < VK_HEADER_BYTES {
        return Err("no Vulkan cache header".into());
    }
    let vk_word = |at: usize| u32::from_le_bytes(blob[at..at + 4].try_into().unwrap());
    let (size, version, vendor, device) = (vk_word(0), vk_word(4), vk_word(8), vk_word(12));
    if (size as usize) < VK_HEADER_BYTES || version != vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32 {
        return Err(format!("unknown Vulkan cache header (size {size}, version {version})"));
    }
    if vendor != key.vendor_id || device != key.device_id || blob[16..16 + vk::UUID_SIZE] != key.uuid {
        return Err(format!("made by another device or driver (vendor {vendor:#x}, device {device:#x})"));
    }
    Ok(blob)
}

/// A cache file's bytes for `blob`.
pub fn file_bytes(blob: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_BYTES + blob.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(blob.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a(blob).to_le_bytes());
    out.extend_from_slice(blob);
    out
}

/// A pipeline cache, in memory or backed by a file. Destroy it before the context.
pub struct PipelineCache {
    pub handle: vk::PipelineCache,
    /// Where it is saved; `None`: in memory only.
    pub file: Option<PathBuf>,
    /// Bytes of valid cache data found in the file when it was opened (0: none, or ignored).
    pub loaded_bytes: usize,
}

impl PipelineCache {
    /// An empty cache that lives as long as the renderer.
    pub fn in_memory(ctx: &Context) -> Result<PipelineCache> {
        Self::create(ctx, &[], None)
    }

    /// A cache seeded from this device's file in `dir`, if there is a usable one, and saved
    /// back there by [`PipelineCache::save`].
    pub fn open(ctx: &Context, dir: &Path) -> Result<PipelineCache> {
        let key = CacheKey::of(ctx);
        let file = dir.join(key.file_name());
        let bytes = match std::fs::read(&file) {
            Ok(b) => b,
            Err(e) => {
                log::debug!("pipeline cache {}: not read ({e}); starting empty", file.display());
                Vec::new()
            }
        };
        let blob = if bytes.is_empty() {
            &[][..]
        } else {
            match parse_file(&bytes, &key) {
                Ok(blob) => blob,
                Err(why) => {
                    log::debug!("pipeline cache {}: ignored ({why})", file.display());
                    &[][..]
                }
            }
        };
        Self::create(ctx, blob, Some(file))
    }

    fn create(ctx: &Context, blob: &[u8], file: Option<PathBuf>) -> Result<PipelineCache> {
        let info = vk::PipelineCacheCreateInfo::default().initial_data(blob);
        // SAFETY: `blob` is empty or was checked to carry this device's header.
        let handle = unsafe { ctx.device.create_pipeline_cache(&info, None) }.vk("vkCreatePipelineCache")?;
        ctx.name(handle, "strahl pipeline cache");
        if !blob.is_empty() {
            log::info!("pipeline cache: {} bytes loaded", blob.len());
        }
        Ok(PipelineCache { handle, file, loaded_bytes: blob.len() })
    }

    /// The driver's current cache blob.
    pub fn data(&self, ctx: &Context) -> Result<Vec<u8>> {
        // SAFETY: the cache belongs to this device.
        unsafe { ctx.device.get_pipeline_cache_data(self.handle) }.vk("vkGetPipelineCacheData")
    }

    /// Writes the cache to its file, atomically (no-op for an in-memory cache).
    pub fn save(&self, ctx: &Context) -> Result<()> {
        let Some(file) = &self.file else { return Ok(()) };
        let blob = self.data(ctx)?;
        let io = |e: std::io::Error| crate::Error::Invalid(format!("pipeline cache {}: {e}", file.display()));
        if let Some(dir) = file.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let tmp = file.with_extension(format!("tmp.{}", std::process::id()));
        std::fs::write(&tmp, file_bytes(&blob)).map_err(io)?;
        if let Err(e) = std::fs::rename(&tmp, file) {
            let _ = std::fs::remove_file(&tmp);
            return Err(io(e));
        }
        log::debug!("pipeline cache {}: {} bytes saved", file.display(), blob.len());
        Ok(())
    }

    pub fn destroy(self, ctx: &Context) {
        // SAFETY: no pipeline creation using the cache is in flight (creation is synchronous).
        unsafe { ctx.device.destroy_pipeline_cache(self.handle, None) };
    }
}
