//! The Vulkan facade: every `unsafe` block of raywave lives in this module, behind safe
//! types ([`Context`], [`Buffer`], [`Kernel`], [`Recording`]). It knows nothing of scenes.
//! Its one part below the host rather than the device is [`HostAllocator`], the binaries'
//! global allocator (huge pages for large host allocations), for the same reason: `unsafe`.

mod accel;
mod buffer;
mod context;
mod host_memory;
mod kernel;
pub mod lanes;
mod pipeline_cache;
mod warmup;

pub use accel::{build as build_acceleration_structures, AccelerationStructures, Geometry, Placement};
pub use buffer::{Buffer, BufferLocation, RawBuffer};
use context::Inner;
pub use context::{
    list_devices, validation_error_count, Context, ContextOptions, DeviceChoice, DeviceInfo, KernelTime,
    MAX_UNIFORM_TABLE_BYTES,
};
pub use host_memory::HostAllocator;
pub use kernel::{Bind, BindingKind, Kernel, Recording, MAX_GROUPS_X};
pub use pipeline_cache::PipelineCacheLoad;
pub use warmup::{mesa_major, warm_up, warm_up_helps, Warmup};

use crate::error::Error;
use ash::vk;

/// Map a failed Vulkan result to an error naming the call.
pub(crate) fn vk_call(call: &'static str) -> impl Fn(vk::Result) -> Error {
    move |result| Error::Vulkan { call, result }
}
