//! Typed storage buffers, with upload and read-back.

use super::{vk_call, Context, Inner};
use crate::error::{Error, Result};
use ash::vk;
use bytemuck::Pod;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use std::marker::PhantomData;
use std::sync::Arc;

/// Where a buffer lives: on the device (kernels' working data), or in host memory the
/// device reads (staging for uploads) or writes (staging for read-back).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BufferLocation {
    Device,
    Upload,
    Readback,
}

/// A raw Vulkan buffer and its memory; `Buffer<T>` is the typed face of it.
pub struct RawBuffer {
    ctx: Arc<Inner>,
    pub(super) buffer: vk::Buffer,
    allocation: Option<Allocation>,
    pub(super) size: u64, // bytes, at least 16 (Vulkan has no empty buffers)
}

impl Drop for RawBuffer {
    fn drop(&mut self) {
        // SAFETY: submissions wait for completion before returning, so no GPU work uses
        // this buffer now; the allocation came from this context's allocator.
        unsafe {
            if let Some(a) = self.allocation.take() {
                let _ = self.ctx.allocator.lock().expect("allocator lock").free(a);
            }
            self.ctx.device.destroy_buffer(self.buffer, None);
        }
    }
}

impl RawBuffer {
    pub(super) fn new(ctx: &Context, size: u64, location: BufferLocation, name: &str) -> Result<Self> {
        Self::with_usage(ctx, size, location, vk::BufferUsageFlags::empty(), name)
    }

    /// A buffer with `extra` usages beside storage and transfer (acceleration-structure
    /// storage and build inputs, device addresses).
    pub(super) fn with_usage(
        ctx: &Context,
        size: u64,
        location: BufferLocation,
        extra: vk::BufferUsageFlags,
        name: &str,
    ) -> Result<Self> {
        let inner = &ctx.inner;
        let size = size.max(16);
        let bound = extra.is_empty(); // bound as a storage buffer: maxStorageBufferRange holds
        if bound && size > inner.info.max_storage_buffer_range as u64 && location == BufferLocation::Device {
            return Err(Error::Unsupported(format!(
                "buffer '{name}' needs {size} bytes, more than the device's maxStorageBufferRange of {}",
                inner.info.max_storage_buffer_range
            )));
        }
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER
            | vk::BufferUsageFlags::UNIFORM_BUFFER
            | vk::BufferUsageFlags::TRANSFER_SRC
            | vk::BufferUsageFlags::TRANSFER_DST
            | extra;
        let info = vk::BufferCreateInfo::default().size(size).usage(usage).sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid create info; the buffer is destroyed on every error path below.
        unsafe {
            let buffer = inner.device.create_buffer(&info, None).map_err(vk_call("vkCreateBuffer"))?;
            let requirements = inner.device.get_buffer_memory_requirements(buffer);
            let allocation = inner.allocator.lock().expect("allocator lock").allocate(&AllocationCreateDesc {
                name,
                requirements,
                location: match location {
                    BufferLocation::Device => MemoryLocation::GpuOnly,
                    BufferLocation::Upload => MemoryLocation::CpuToGpu,
                    BufferLocation::Readback => MemoryLocation::GpuToCpu,
                },
                linear: true,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            });
            let allocation = match allocation {
                Ok(a) => a,
                Err(e) => {
                    inner.device.destroy_buffer(buffer, None);
                    return Err(Error::Allocation(format!("buffer '{name}' of {size} bytes: {e}")));
                }
            };
            if let Err(e) = inner.device.bind_buffer_memory(buffer, allocation.memory(), allocation.offset()) {
                let _ = inner.allocator.lock().expect("allocator lock").free(allocation);
                inner.device.destroy_buffer(buffer, None);
                return Err(Error::Vulkan { call: "vkBindBufferMemory", result: e });
            }
            Ok(RawBuffer { ctx: inner.clone(), buffer, allocation: Some(allocation), size })
        }
    }

    /// The buffer's device address (made with SHADER_DEVICE_ADDRESS usage).
    pub(super) fn device_address(&self) -> u64 {
        // SAFETY: a live buffer of this device, created with device-address usage.
        unsafe {
            self.ctx.device.get_buffer_device_address(&vk::BufferDeviceAddressInfo::default().buffer(self.buffer))
        }
    }

    pub(super) fn mapped(&mut self) -> Option<&mut [u8]> {
        self.allocation.as_mut().and_then(|a| a.mapped_slice_mut())
    }

    pub fn size_bytes(&self) -> u64 {
        self.size
    }
}

/// A storage buffer of `len` elements of `T` (a `#[repr(C)]` Pod type from `layout`).
pub struct Buffer<T: Pod> {
    pub(super) raw: RawBuffer,
    len: usize,
    // A handle to device memory holding Ts, never a T itself: Send and Sync whatever T is.
    _t: PhantomData<fn() -> T>,
}

impl<T: Pod> Buffer<T> {
    /// A device buffer of `len` elements, contents undefined until written.
    pub fn new(ctx: &Context, len: usize, name: &str) -> Result<Self> {
        let bytes = (len * size_of::<T>()) as u64;
        Ok(Buffer { raw: RawBuffer::new(ctx, bytes, BufferLocation::Device, name)?, len, _t: PhantomData })
    }

    /// A device buffer holding a copy of `data`.
    pub fn from_slice(ctx: &Context, data: &[T], name: &str) -> Result<Self> {
        let mut buffer = Self::new(ctx, data.len(), name)?;
        buffer.write(ctx, data)?;
        Ok(buffer)
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn size_bytes(&self) -> u64 {
        self.raw.size
    }

    /// Overwrite the buffer's first `data.len()` elements. Directly when the device memory
    /// is host-visible (lavapipe, integrated GPUs), else through a staging buffer.
    pub fn write(&mut self, ctx: &Context, data: &[T]) -> Result<()> {
        assert!(data.len() <= self.len, "write of {} elements into a buffer of {}", data.len(), self.len);
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.is_empty() {
            return Ok(());
        }
        if let Some(mapped) = self.raw.mapped() {
            mapped[..bytes.len()].copy_from_slice(bytes);
            return Ok(());
        }
        let mut staging = RawBuffer::new(ctx, bytes.len() as u64, BufferLocation::Upload, "staging upload")?;
        staging.mapped().expect("upload buffers are host-visible")[..bytes.len()].copy_from_slice(bytes);
        ctx.copy_now(&staging, &self.raw, bytes.len() as u64)
    }

    /// Overwrite the buffer's first `len` elements with what `fill` writes into them, in
    /// place: directly into the device memory when it is host-visible, else into a
    /// staging buffer (so a caller's data in another layout, e.g. numpy arrays, is
    /// written once, with no copy in between). The slice's contents are undefined before.
    pub fn write_with(&mut self, ctx: &Context, len: usize, fill: impl FnOnce(&mut [T])) -> Result<()> {
        assert!(len <= self.len, "write of {len} elements into a buffer of {}", self.len);
        let bytes = len * size_of::<T>();
        if bytes == 0 {
            return Ok(());
        }
        if let Some(mapped) = self.raw.mapped() {
            fill(bytemuck::cast_slice_mut(&mut mapped[..bytes]));
            return Ok(());
        }
        let mut staging = RawBuffer::new(ctx, bytes as u64, BufferLocation::Upload, "staging upload")?;
        fill(bytemuck::cast_slice_mut(&mut staging.mapped().expect("upload buffers are host-visible")[..bytes]));
        ctx.copy_now(&staging, &self.raw, bytes as u64)
    }

    /// Hand the whole buffer's contents to `take` where they lie (mapped device memory, or
    /// a staging buffer), without collecting them into a Vec. Call after the submission
    /// that wrote it.
    pub fn read_with<R>(&mut self, ctx: &Context, take: impl FnOnce(&[T]) -> R) -> Result<R> {
        let bytes = self.len * size_of::<T>();
        if bytes == 0 {
            return Ok(take(&[]));
        }
        if let Some(mapped) = self.raw.mapped() {
            return Ok(take(bytemuck::cast_slice(&mapped[..bytes])));
        }
        let mut staging = RawBuffer::new(ctx, bytes as u64, BufferLocation::Readback, "staging readback")?;
        ctx.copy_now(&self.raw, &staging, bytes as u64)?;
        Ok(take(bytemuck::cast_slice(&staging.mapped().expect("readback buffers are host-visible")[..bytes])))
    }

    /// Read the whole buffer back to the host. Call after the submission that wrote it.
    pub fn read(&mut self, ctx: &Context) -> Result<Vec<T>> {
        let bytes = self.len * size_of::<T>();
        if bytes == 0 {
            return Ok(Vec::new());
        }
        if let Some(mapped) = self.raw.mapped() {
            return Ok(bytemuck::pod_collect_to_vec(&mapped[..bytes]));
        }
        let mut staging = RawBuffer::new(ctx, bytes as u64, BufferLocation::Readback, "staging readback")?;
        ctx.copy_now(&self.raw, &staging, bytes as u64)?;
        Ok(bytemuck::pod_collect_to_vec(&staging.mapped().expect("readback buffers are host-visible")[..bytes]))
    }
}
