//! The driver's acceleration structures (VK_KHR_acceleration_structure), for kernels that
//! trace with VK_KHR_ray_query: bottom levels over triangles or boxes, one top level over
//! instances of them. Built on the device, in one submission.

use super::{vk_call, Bind, BufferLocation, Context, Inner, RawBuffer, Recording};
use crate::error::{Error, Result};
use ash::vk;
use bytemuck::{Pod, Zeroable};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The geometry of one bottom-level structure.
pub enum Geometry<'a> {
    /// Triangles, three vertices each, non-indexed; each vertex is the xyz of 16 bytes
    /// (the w word is never read), so that an array of 48-byte triangle records whose
    /// vertices lie at 0, 16 and 32 bytes serves as it is.
    Triangles(&'a [[f32; 4]]),
    /// Axis-aligned boxes (lo, hi) whose candidates the kernel intersects itself.
    Boxes(&'a [([f32; 3], [f32; 3])]),
}

impl Geometry<'_> {
    fn primitives(&self) -> u32 {
        match self {
            Geometry::Triangles(v) => (v.len() / 3) as u32,
            Geometry::Boxes(b) => b.len() as u32,
        }
    }
}

/// One instance of a bottom-level structure in the top level.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    pub blas: usize,             // index into the bottom levels given to `build`
    pub to_world: [[f32; 4]; 3], // rows of the object-to-world affine map
    pub custom_index: u32,       // 24 bits: RayIntersection.instance_custom_data
    pub record_offset: u32,      // 24 bits: RayIntersection.sbt_record_offset
}

/// VkAccelerationStructureInstanceKHR as the device reads it.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct InstanceRecord {
    transform: [[f32; 4]; 3],
    custom_index_and_mask: u32,
    record_offset_and_flags: u32,
    blas_address: u64,
}

struct Structure {
    handle: vk::AccelerationStructureKHR,
    storage: RawBuffer,
}

/// A top level and the bottom levels it instances, as one binding of a kernel.
pub struct AccelerationStructures {
    ctx: Arc<Inner>,
    bottom: Vec<Structure>,
    top: Structure,
    /// Submission to completion of every build (bottom levels, then the top).
    pub build_time: Duration,
    /// Bytes of device memory the structures take (scratch excluded: it is freed).
    pub size_bytes: u64,
}

impl Drop for AccelerationStructures {
    fn drop(&mut self) {
        let accel = self.ctx.accel.as_ref().expect("structures exist only with the extension");
        // SAFETY: submissions wait for completion, so no kernel uses the structures now.
        unsafe {
            accel.destroy_acceleration_structure(self.top.handle, None);
            for s in &self.bottom {
                accel.destroy_acceleration_structure(s.handle, None);
            }
        }
    }
}

impl Bind for AccelerationStructures {
    fn raw(&self) -> &RawBuffer {
        &self.top.storage
    }
    fn acceleration_structure(&self) -> Option<vk::AccelerationStructureKHR> {
        Some(self.top.handle)
    }
    fn size_bytes(&self) -> u64 {
        self.size_bytes
    }
}

const INPUT_USAGE: vk::BufferUsageFlags = vk::BufferUsageFlags::from_raw(
    vk::BufferUsageFlags::ACCELERATION_STRUCTURE_BUILD_INPUT_READ_ONLY_KHR.as_raw()
        | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS.as_raw(),
);

fn upload_input(ctx: &Context, bytes: &[u8], name: &str) -> Result<RawBuffer> {
    let mut buffer = RawBuffer::with_usage(ctx, bytes.len() as u64, BufferLocation::Upload, INPUT_USAGE, name)?;
    buffer.mapped().expect("upload buffers are host-visible")[..bytes.len()].copy_from_slice(bytes);
    Ok(buffer)
}

/// The scratch-offset alignment the device asks of build scratch addresses.
fn scratch_alignment(ctx: &Context) -> u64 {
    let mut props = vk::PhysicalDeviceAccelerationStructurePropertiesKHR::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut props);
    // SAFETY: a property query on the context's own physical device.
    unsafe { ctx.inner.instance.get_physical_device_properties2(ctx.inner.physical, &mut props2) };
    (props.min_acceleration_structure_scratch_offset_alignment as u64).max(1)
}

/// An acceleration structure of `size` bytes and a scratch buffer of `scratch` bytes
/// (its address aligned as the device asks).
fn allocate(
    ctx: &Context,
    ty: vk::AccelerationStructureTypeKHR,
    sizes: &vk::AccelerationStructureBuildSizesInfoKHR,
    align: u64,
    name: &str,
) -> Result<(Structure, RawBuffer, u64)> {
    let accel = ctx.inner.accel.as_ref().expect("checked by build");
    let storage = RawBuffer::with_usage(
        ctx,
        sizes.acceleration_structure_size,
        BufferLocation::Device,
        vk::BufferUsageFlags::ACCELERATION_STRUCTURE_STORAGE_KHR | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS,
        name,
    )?;
    let scratch = RawBuffer::with_usage(
        ctx,
        sizes.build_scratch_size + align,
        BufferLocation::Device,
        vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS,
        "acceleration-structure build scratch",
    )?;
    let scratch_address = scratch.device_address().next_multiple_of(align);
    let info = vk::AccelerationStructureCreateInfoKHR::default()
        .buffer(storage.buffer)
        .size(sizes.acceleration_structure_size)
        .ty(ty);
    // SAFETY: the storage buffer outlives the structure (both are held by Structure, the
    // structure destroyed first in AccelerationStructures' Drop).
    let handle = unsafe { accel.create_acceleration_structure(&info, None) }
        .map_err(vk_call("vkCreateAccelerationStructureKHR"))?;
    Ok((Structure { handle, storage }, scratch, scratch_address))
}

fn structure_address(ctx: &Context, s: &Structure) -> u64 {
    let accel = ctx.inner.accel.as_ref().expect("checked by build");
    // SAFETY: a live structure of this device.
    unsafe {
        accel.get_acceleration_structure_device_address(
            &vk::AccelerationStructureDeviceAddressInfoKHR::default().acceleration_structure(s.handle),
        )
    }
}

/// Build a bottom level for each of `geometry` and a top level over `placements`, on the
/// device, and wait. An error names the device where it lacks the extension.
pub fn build(ctx: &Context, geometry: &[Geometry], placements: &[Placement]) -> Result<AccelerationStructures> {
    if ctx.inner.accel.is_none() {
        return Err(Error::Unsupported(format!(
            "the ray-query backend needs VK_KHR_acceleration_structure, VK_KHR_ray_query and \
             VK_KHR_deferred_host_operations, which device \"{}\" lacks (lavapipe has them from Mesa 24.1)",
            ctx.info().name
        )));
    }
    if placements.len() >= 1 << 24 || placements.iter().any(|p| p.custom_index >= 1 << 24 || p.record_offset >= 1 << 24)
    {
        return Err(Error::Unsupported("the ray-query backend holds at most 2^24 instances and primitives".into()));
    }
    let align = scratch_alignment(ctx);
    let start = Instant::now();
    let mut rec = Recording::new(ctx)?;
    let mut keep = Vec::new(); // inputs and scratch, alive until the submission completes
    let mut bottom = Vec::with_capacity(geometry.len());
    for g in geometry {
        let (data, geometry_data) = match g {
            Geometry::Triangles(v) => {
                let input = upload_input(ctx, bytemuck::cast_slice(v), "triangle build input")?;
                let triangles = vk::AccelerationStructureGeometryTrianglesDataKHR::default()
                    .vertex_format(vk::Format::R32G32B32_SFLOAT)
                    .vertex_data(vk::DeviceOrHostAddressConstKHR { device_address: input.device_address() })
                    .vertex_stride(16)
                    .max_vertex(v.len().saturating_sub(1) as u32)
                    .index_type(vk::IndexType::NONE_KHR);
                (
                    input,
                    vk::AccelerationStructureGeometryKHR::default()
                        .geometry_type(vk::GeometryTypeKHR::TRIANGLES)
                        .geometry(vk::AccelerationStructureGeometryDataKHR { triangles }),
                )
            }
            Geometry::Boxes(b) => {
                let positions: Vec<[f32; 6]> =
                    b.iter().map(|(lo, hi)| [lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]]).collect();
                let input = upload_input(ctx, bytemuck::cast_slice(&positions), "box build input")?;
                let aabbs = vk::AccelerationStructureGeometryAabbsDataKHR::default()
                    .data(vk::DeviceOrHostAddressConstKHR { device_address: input.device_address() })
                    .stride(24);
                (
                    input,
                    vk::AccelerationStructureGeometryKHR::default()
                        .geometry_type(vk::GeometryTypeKHR::AABBS)
                        .geometry(vk::AccelerationStructureGeometryDataKHR { aabbs }),
                )
            }
        };
        let geometries = [geometry_data.flags(vk::GeometryFlagsKHR::OPAQUE)];
        let count = g.primitives();
        let (structure, scratch) =
            record_build(ctx, &mut rec, vk::AccelerationStructureTypeKHR::BOTTOM_LEVEL, &geometries, count, align)?;
        keep.push(data);
        keep.push(scratch);
        bottom.push(structure);
    }
    // The bottom levels are built before the top level reads them.
    let build = vk::PipelineStageFlags::ACCELERATION_STRUCTURE_BUILD_KHR;
    let (write, read) =
        (vk::AccessFlags::ACCELERATION_STRUCTURE_WRITE_KHR, vk::AccessFlags::ACCELERATION_STRUCTURE_READ_KHR);
    rec.barrier_from(build, write, build, read);
    let records: Vec<InstanceRecord> = placements
        .iter()
        .map(|p| InstanceRecord {
            transform: p.to_world,
            custom_index_and_mask: p.custom_index | 0xff << 24,
            record_offset_and_flags: p.record_offset
                | (vk::GeometryInstanceFlagsKHR::FORCE_OPAQUE
                    | vk::GeometryInstanceFlagsKHR::TRIANGLE_FACING_CULL_DISABLE)
                    .as_raw()
                    << 24,
            blas_address: structure_address(ctx, &bottom[p.blas]),
        })
        .collect();
    let input = upload_input(ctx, bytemuck::cast_slice(&records), "instance build input")?;
    let instances = vk::AccelerationStructureGeometryInstancesDataKHR::default()
        .array_of_pointers(false)
        .data(vk::DeviceOrHostAddressConstKHR { device_address: input.device_address() });
    let geometries = [vk::AccelerationStructureGeometryKHR::default()
        .geometry_type(vk::GeometryTypeKHR::INSTANCES)
        .geometry(vk::AccelerationStructureGeometryDataKHR { instances })
        .flags(vk::GeometryFlagsKHR::OPAQUE)];
    let (top, scratch) = record_build(
        ctx,
        &mut rec,
        vk::AccelerationStructureTypeKHR::TOP_LEVEL,
        &geometries,
        records.len() as u32,
        align,
    )?;
    keep.push(input);
    keep.push(scratch);
    // Kernels read the top level (and through it the bottom levels) after this.
    rec.barrier_from(build, write, vk::PipelineStageFlags::COMPUTE_SHADER, read | vk::AccessFlags::SHADER_READ);
    rec.submit()?;
    drop(keep);
    let size_bytes = bottom.iter().chain([&top]).map(|s| s.storage.size).sum();
    Ok(AccelerationStructures { ctx: ctx.inner.clone(), bottom, top, build_time: start.elapsed(), size_bytes })
}

/// Size, allocate and record the build of one structure over `geometries` (one geometry
/// of `count` primitives).
fn record_build(
    ctx: &Context,
    rec: &mut Recording,
    ty: vk::AccelerationStructureTypeKHR,
    geometries: &[vk::AccelerationStructureGeometryKHR],
    count: u32,
    align: u64,
) -> Result<(Structure, RawBuffer)> {
    let accel = ctx.inner.accel.as_ref().expect("checked by build");
    let mut info = vk::AccelerationStructureBuildGeometryInfoKHR::default()
        .ty(ty)
        .flags(vk::BuildAccelerationStructureFlagsKHR::PREFER_FAST_TRACE)
        .mode(vk::BuildAccelerationStructureModeKHR::BUILD)
        .geometries(geometries);
    let mut sizes = vk::AccelerationStructureBuildSizesInfoKHR::default();
    // SAFETY: the build info and its geometry array outlive the call.
    unsafe {
        accel.get_acceleration_structure_build_sizes(
            vk::AccelerationStructureBuildTypeKHR::DEVICE,
            &info,
            &[count],
            &mut sizes,
        )
    };
    let name = if ty == vk::AccelerationStructureTypeKHR::TOP_LEVEL {
        "top-level acceleration structure"
    } else {
        "bottom-level acceleration structure"
    };
    let (structure, scratch, scratch_address) = allocate(ctx, ty, &sizes, align, name)?;
    info = info
        .dst_acceleration_structure(structure.handle)
        .scratch_data(vk::DeviceOrHostAddressKHR { device_address: scratch_address });
    // The inputs, scratch and destination stay alive until the submission completes (the
    // caller keeps them).
    rec.build_acceleration_structure(
        &info,
        &[vk::AccelerationStructureBuildRangeInfoKHR::default().primitive_count(count)],
    );
    Ok((structure, scratch))
}
