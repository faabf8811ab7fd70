//! Compute kernels and the recording and submission of their dispatches.

use super::{vk_call, Buffer, Context, Inner, RawBuffer};
use crate::error::{Error, Result};
use ash::vk;
use bytemuck::Pod;
use std::ffi::CString;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// What a kernel binds at one binding of set 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    StorageBuffer,
    /// A read-only array of fixed length (WGSL `var<uniform>`): on lavapipe a load at a
    /// per-lane index is a gather, where a storage buffer's is a loop over the lanes.
    UniformBuffer,
    /// A top-level acceleration structure (WGSL `acceleration_structure`, the ray-query backend).
    AccelerationStructure,
}

impl BindingKind {
    fn descriptor_type(self) -> vk::DescriptorType {
        match self {
            BindingKind::StorageBuffer => vk::DescriptorType::STORAGE_BUFFER,
            BindingKind::UniformBuffer => vk::DescriptorType::UNIFORM_BUFFER,
            BindingKind::AccelerationStructure => vk::DescriptorType::ACCELERATION_STRUCTURE_KHR,
        }
    }
}

/// A compute pipeline whose interface is `bindings` (storage and uniform buffers, and at most an
/// acceleration structure) at set 0, bindings 0.., and `push_bytes` bytes of push
/// constants (WGSL `var<immediate>`).
pub struct Kernel {
    ctx: Arc<Inner>,
    pub name: String,
    set_layout: vk::DescriptorSetLayout,
    layout: vk::PipelineLayout,
    pipeline: vk::Pipeline,
    pub(super) bindings: Vec<BindingKind>,
    pub(super) push_bytes: u32,
    pub workgroup_size: u32,
    /// Time vkCreateComputePipelines took (the driver's compile, on most drivers).
    pub create_time: Duration,
    /// Submission to completion of this kernel's first dispatch, submitted on its own:
    /// on drivers that compile at the first dispatch (lavapipe), nearly all of it is
    /// that compile. Unset until the kernel has run.
    first_dispatch: OnceLock<Duration>,
    /// What the kernel was made of, for a compile of the same pipeline elsewhere
    /// (`warm_up`).
    pub(super) spirv: Arc<[u32]>,
    pub(super) entry: String,
    /// Set when another device is compiling this kernel into the driver's shader cache
    /// (`warm_up`): the first dispatch waits for it, then finds the compiled code there.
    pub(super) warming: OnceLock<Arc<super::warmup::Ready>>,
}

impl Drop for Kernel {
    fn drop(&mut self) {
        // SAFETY: recordings wait for completion, so the pipeline is idle.
        unsafe {
            let d = &self.ctx.device;
            d.destroy_pipeline(self.pipeline, None);
            d.destroy_pipeline_layout(self.layout, None);
            d.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}

impl Kernel {
    /// Create a kernel from SPIR-V words and the name of its entry point.
    pub fn new(
        ctx: &Context,
        name: &str,
        spirv: &[u32],
        entry: &str,
        bindings: &[BindingKind],
        push_bytes: u32,
        workgroup_size: u32,
    ) -> Result<Kernel> {
        let d = &ctx.inner.device;
        let threads = ctx.inner.info.max_workgroup_threads;
        if workgroup_size > threads {
            return Err(Error::Unsupported(format!(
                "kernel {name} has workgroups of {workgroup_size} threads, more than the device's \
                 {threads} (maxComputeWorkGroupInvocations, maxComputeWorkGroupSize x)"
            )));
        }
        let most = ctx.inner.info.max_per_stage_storage_buffers;
        let storage = bindings.iter().filter(|b| **b == BindingKind::StorageBuffer).count() as u32;
        if storage > most {
            return Err(Error::Unsupported(format!(
                "kernel {name} binds {storage} storage buffers, more than the device's \
                 maxPerStageDescriptorStorageBuffers of {most} (scene arrays split into parts count one each)"
            )));
        }
        let most = ctx.inner.info.max_per_stage_uniform_buffers;
        let uniform = bindings.iter().filter(|b| **b == BindingKind::UniformBuffer).count() as u32;
        if uniform > most {
            return Err(Error::Unsupported(format!(
                "kernel {name} binds {uniform} uniform buffers, more than the device's \
                 maxPerStageDescriptorUniformBuffers of {most}"
            )));
        }
        if bindings.contains(&BindingKind::AccelerationStructure) && ctx.inner.accel.is_none() {
            return Err(Error::Unsupported(format!(
                "kernel {name} binds an acceleration structure, which device \"{}\" lacks",
                ctx.inner.info.name
            )));
        }
        let entry_c = CString::new(entry)
            .map_err(|_| Error::Shader { file: name.into(), msg: "entry point name contains NUL".into() })?;
        // On lavapipe the module names the vector width it is compiled for: Mesa's
        // shader cache does not tell the widths apart (`lanes`).
        let tagged = match super::lanes::vector_bits() {
            Some(bits) if ctx.inner.info.is_lavapipe() => {
                Some(super::lanes::tagged(spirv, &format!("raywave {}={bits}", super::lanes::VAR)))
            }
            _ => None,
        };
        let module_words = tagged.as_deref().unwrap_or(spirv);
        // SAFETY: handles are created in order and destroyed on each error path.
        unsafe {
            let module = d
                .create_shader_module(&vk::ShaderModuleCreateInfo::default().code(module_words), None)
                .map_err(vk_call("vkCreateShaderModule"))?;
            let binding_info: Vec<_> = bindings
                .iter()
                .enumerate()
                .map(|(b, kind)| {
                    vk::DescriptorSetLayoutBinding::default()
                        .binding(b as u32)
                        .descriptor_type(kind.descriptor_type())
                        .descriptor_count(1)
                        .stage_flags(vk::ShaderStageFlags::COMPUTE)
                })
                .collect();
            let set_layout = match d.create_descriptor_set_layout(
                &vk::DescriptorSetLayoutCreateInfo::default().bindings(&binding_info),
                None,
            ) {
                Ok(l) => l,
                Err(e) => {
                    d.destroy_shader_module(module, None);
                    return Err(Error::Vulkan { call: "vkCreateDescriptorSetLayout", result: e });
                }
            };
            let ranges = [vk::PushConstantRange::default().stage_flags(vk::ShaderStageFlags::COMPUTE).size(push_bytes)];
            let set_layouts = [set_layout];
            let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
            if push_bytes > 0 {
                layout_info = layout_info.push_constant_ranges(&ranges);
            }
            let layout = match d.create_pipeline_layout(&layout_info, None) {
                Ok(l) => l,
                Err(e) => {
                    d.destroy_descriptor_set_layout(set_layout, None);
                    d.destroy_shader_module(module, None);
                    return Err(Error::Vulkan { call: "vkCreatePipelineLayout", result: e });
                }
            };
            let stage = vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::COMPUTE)
                .module(module)
                .name(&entry_c);
            let info = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout)];
            let start = Instant::now();
            let result = d.create_compute_pipelines(ctx.inner.pipeline_cache_handle(), &info, None);
            let create_time = start.elapsed();
            d.destroy_shader_module(module, None);
            let pipeline = match result {
                Ok(p) => p[0],
                Err((_, e)) => {
                    d.destroy_pipeline_layout(layout, None);
                    d.destroy_descriptor_set_layout(set_layout, None);
                    return Err(Error::Vulkan { call: "vkCreateComputePipelines", result: e });
                }
            };
            Ok(Kernel {
                ctx: ctx.inner.clone(),
                name: name.into(),
                set_layout,
                layout,
                pipeline,
                bindings: bindings.to_vec(),
                push_bytes,
                workgroup_size,
                create_time,
                first_dispatch: OnceLock::new(),
                spirv: spirv.into(),
                entry: entry.into(),
                warming: OnceLock::new(),
            })
        }
    }
}

/// Something a kernel can bind: any typed buffer. Send and Sync, so that a scene on the
/// device (and a `Tracer` holding it) may be used from other threads, as the Python
/// package does with the GIL released (the queue and the allocator are behind mutexes,
/// and every submission records into its own command pool).
impl Kernel {
    /// Submission to completion of the first dispatch of this kernel (see the field), or
    /// None before it has run.
    /// Whether a warm-up on another device compiled it for its first dispatch (`warm_up`).
    pub fn warmed(&self) -> bool {
        self.warming.get().is_some()
    }

    /// Words of the SPIR-V it was made from: a measure of how much there is to compile.
    pub fn spirv_words(&self) -> usize {
        self.spirv.len()
    }

    pub fn first_dispatch(&self) -> Option<Duration> {
        self.first_dispatch.get().copied()
    }
}

pub trait Bind: Send + Sync {
    /// The buffer bound (an acceleration structure's: its storage).
    fn raw(&self) -> &RawBuffer;
    /// The acceleration structure bound, for a binding of that kind.
    fn acceleration_structure(&self) -> Option<vk::AccelerationStructureKHR> {
        None
    }
    /// Bytes of device memory it takes.
    fn size_bytes(&self) -> u64 {
        self.raw().size_bytes()
    }
}

impl<T: Pod> Bind for Buffer<T> {
    fn raw(&self) -> &RawBuffer {
        &self.raw
    }
}

/// The greatest number of workgroups in one dimension of one dispatch that kernels
/// are written for; larger dispatches use the y dimension (see `shaders/lib/index.wgsl`).
pub const MAX_GROUPS_X: u32 = 65535;

/// A command buffer being recorded: dispatches separated by full compute barriers,
/// submitted at once by [`Recording::submit`], which waits for completion.
pub struct Recording {
    ctx: Context,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    descriptor_pool: vk::DescriptorPool,
    dispatches: u32,
    descriptors: u32,
    commands: u32,     // recorded since the last flush
    flushed: Duration, // submission to completion of the flushed parts
    // While the context times kernels: a timestamp pool (two per dispatch) and the
    // kernel of each timed dispatch since the last submission.
    timing: Option<(vk::QueryPool, Vec<String>)>,
}

/// Timestamps one recording's pool holds: two per dispatch.
const TIMESTAMPS: u32 = 2 * MAX_SETS;

impl Drop for Recording {
    fn drop(&mut self) {
        // SAFETY: submit waits for the fence; an unsubmitted recording was never run.
        unsafe {
            let d = &self.ctx.inner.device;
            d.destroy_descriptor_pool(self.descriptor_pool, None);
            d.destroy_command_pool(self.pool, None);
            if let Some((pool, _)) = &self.timing {
                d.destroy_query_pool(*pool, None);
            }
        }
    }
}

/// Descriptor sets one recording can hold; a recording that needs more is split by
/// its user (the render loop submits per sample pass).
const MAX_SETS: u32 = 1024;
const MAX_DESCRIPTORS: u32 = 64 * MAX_SETS;

impl Recording {
    pub fn new(ctx: &Context) -> Result<Recording> {
        let d = &ctx.inner.device;
        // SAFETY: plain creation calls; destroyed in Drop or on the error path.
        unsafe {
            let pool = d
                .create_command_pool(
                    &vk::CommandPoolCreateInfo::default()
                        .queue_family_index(ctx.inner.queue_family)
                        .flags(vk::CommandPoolCreateFlags::TRANSIENT),
                    None,
                )
                .map_err(vk_call("vkCreateCommandPool"))?;
            let mut sizes = vec![
                vk::DescriptorPoolSize::default()
                    .ty(vk::DescriptorType::STORAGE_BUFFER)
                    .descriptor_count(MAX_DESCRIPTORS),
                vk::DescriptorPoolSize::default()
                    .ty(vk::DescriptorType::UNIFORM_BUFFER)
                    .descriptor_count(MAX_DESCRIPTORS),
            ];
            if ctx.inner.accel.is_some() {
                sizes.push(
                    vk::DescriptorPoolSize::default()
                        .ty(vk::DescriptorType::ACCELERATION_STRUCTURE_KHR)
                        .descriptor_count(MAX_SETS),
                );
            }
            let descriptor_pool = match d.create_descriptor_pool(
                &vk::DescriptorPoolCreateInfo::default().max_sets(MAX_SETS).pool_sizes(&sizes),
                None,
            ) {
                Ok(p) => p,
                Err(e) => {
                    d.destroy_command_pool(pool, None);
                    return Err(Error::Vulkan { call: "vkCreateDescriptorPool", result: e });
                }
            };
            let mut recording = Recording {
                ctx: ctx.clone(),
                pool,
                cmd: vk::CommandBuffer::null(),
                descriptor_pool,
                dispatches: 0,
                descriptors: 0,
                commands: 0,
                flushed: Duration::ZERO,
                timing: None,
            };
            let timed = ctx.inner.kernel_times.lock().unwrap_or_else(|e| e.into_inner()).is_some();
            if timed {
                let info =
                    vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(TIMESTAMPS);
                // Dropped with the recording (Drop destroys it).
                let pool = d.create_query_pool(&info, None).map_err(vk_call("vkCreateQueryPool"))?;
                recording.timing = Some((pool, Vec::new()));
            }
            let cmd = d
                .allocate_command_buffers(
                    &vk::CommandBufferAllocateInfo::default()
                        .command_pool(pool)
                        .level(vk::CommandBufferLevel::PRIMARY)
                        .command_buffer_count(1),
                )
                .map_err(vk_call("vkAllocateCommandBuffers"))?[0];
            d.begin_command_buffer(
                cmd,
                &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
            .map_err(vk_call("vkBeginCommandBuffer"))?;
            recording.cmd = cmd;
            recording.reset_timestamps();
            Ok(recording)
        }
    }

    /// Record the reset of the timestamp pool, at the start of each command buffer.
    fn reset_timestamps(&self) {
        if let Some((pool, _)) = &self.timing {
            // SAFETY: recording state, outside any render pass.
            unsafe { self.ctx.inner.device.cmd_reset_query_pool(self.cmd, *pool, 0, TIMESTAMPS) };
        }
    }

    /// After a submission completed: add its dispatches' device times to the context's
    /// sums, by kernel.
    fn collect_timestamps(&mut self) -> Result<()> {
        let Some((pool, names)) = &mut self.timing else { return Ok(()) };
        if names.is_empty() {
            return Ok(());
        }
        let mut ticks = vec![0u64; 2 * names.len()];
        // SAFETY: the submission that wrote these queries has completed.
        unsafe {
            self.ctx
                .inner
                .device
                .get_query_pool_results(
                    *pool,
                    0,
                    &mut ticks,
                    vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
                )
                .map_err(vk_call("vkGetQueryPoolResults"))?;
        }
        let period = f64::from(self.ctx.inner.info.timestamp_period_ns);
        let mut sums = self.ctx.inner.kernel_times.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(sums) = sums.as_mut() {
            for (name, pair) in names.iter().zip(ticks.chunks(2)) {
                let took = Duration::from_nanos((pair[1].saturating_sub(pair[0]) as f64 * period) as u64);
                match sums.iter_mut().find(|k| &k.kernel == name) {
                    Some(k) => {
                        k.time += took;
                        k.dispatches += 1;
                    }
                    None => sums.push(super::KernelTime { kernel: name.clone(), time: took, dispatches: 1 }),
                }
            }
        }
        names.clear();
        Ok(())
    }

    /// A memory barrier after compute and transfer writes.
    fn barrier(&self, dst_stage: vk::PipelineStageFlags, dst_access: vk::AccessFlags) {
        self.barrier_from(
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
            dst_stage,
            dst_access,
        );
    }

    /// A memory barrier between the given stages and accesses.
    pub(super) fn barrier_from(
        &self,
        src_stage: vk::PipelineStageFlags,
        src_access: vk::AccessFlags,
        dst_stage: vk::PipelineStageFlags,
        dst_access: vk::AccessFlags,
    ) {
        let barrier = [vk::MemoryBarrier::default().src_access_mask(src_access).dst_access_mask(dst_access)];
        // SAFETY: recording state; the barrier struct outlives the call.
        unsafe {
            self.ctx.inner.device.cmd_pipeline_barrier(
                self.cmd,
                src_stage,
                dst_stage,
                vk::DependencyFlags::empty(),
                &barrier,
                &[],
                &[],
            );
        }
    }

    /// Record `kernel` over `threads` invocations (1-D; split into x and y workgroup counts
    /// as `shaders/lib/index.wgsl` expects), with `buffers` at bindings 0.. and `push`
    /// as its push constants. Later commands see this dispatch's writes.
    pub fn dispatch<P: Pod>(&mut self, kernel: &Kernel, buffers: &[&dyn Bind], push: &P, threads: u32) -> Result<()> {
        self.dispatch_bytes(kernel, buffers, bytemuck::bytes_of(push), threads)
    }

    /// `dispatch` with the push constants as bytes.
    pub(super) fn dispatch_bytes(
        &mut self,
        kernel: &Kernel,
        buffers: &[&dyn Bind],
        push: &[u8],
        threads: u32,
    ) -> Result<()> {
        assert_eq!(buffers.len(), kernel.bindings.len(), "kernel {} binding count", kernel.name);
        assert_eq!(push.len() as u32, kernel.push_bytes, "kernel {} push-constant size", kernel.name);
        if threads == 0 {
            return Ok(());
        }
        if self.dispatches >= MAX_SETS {
            return Err(Error::Unsupported(format!("more than {MAX_SETS} dispatches in one submission")));
        }
        let bindings = kernel.bindings.len() as u32;
        if self.descriptors + bindings > MAX_DESCRIPTORS {
            return Err(Error::Unsupported(format!("more than {MAX_DESCRIPTORS} buffer bindings in one submission")));
        }
        // A kernel's first dispatch goes alone in a submission of its own, so that its
        // time (on lavapipe, the compile) is measured apart from the work around it.
        let first = kernel.first_dispatch.get().is_none();
        if first && self.commands > 0 {
            self.flush()?;
        }
        let waited = Instant::now();
        if let Some(ready) = kernel.warming.get().filter(|_| first) {
            ready.wait();
        }
        let waited = if first { waited.elapsed() } else { Duration::ZERO };
        self.dispatches += 1;
        self.descriptors += bindings;
        self.commands += 1;
        let groups = threads.div_ceil(kernel.workgroup_size);
        let (gx, gy) = if groups <= MAX_GROUPS_X { (groups, 1) } else { (MAX_GROUPS_X, groups.div_ceil(MAX_GROUPS_X)) };
        let d = &self.ctx.inner.device;
        // SAFETY: the set is allocated from this recording's pool and written before use;
        // the buffers outlive the submission because `submit` waits for it.
        unsafe {
            let layouts = [kernel.set_layout];
            let set = d
                .allocate_descriptor_sets(
                    &vk::DescriptorSetAllocateInfo::default()
                        .descriptor_pool(self.descriptor_pool)
                        .set_layouts(&layouts),
                )
                .map_err(vk_call("vkAllocateDescriptorSets"))?[0];
            let infos: Vec<[vk::DescriptorBufferInfo; 1]> = buffers
                .iter()
                .map(|b| [vk::DescriptorBufferInfo::default().buffer(b.raw().buffer).offset(0).range(vk::WHOLE_SIZE)])
                .collect();
            let structures: Vec<[vk::AccelerationStructureKHR; 1]> = buffers
                .iter()
                .map(|b| [b.acceleration_structure().unwrap_or(vk::AccelerationStructureKHR::null())])
                .collect();
            let mut as_writes: Vec<vk::WriteDescriptorSetAccelerationStructureKHR> = structures
                .iter()
                .map(|s| vk::WriteDescriptorSetAccelerationStructureKHR::default().acceleration_structures(s))
                .collect();
            let mut writes = Vec::with_capacity(buffers.len());
            for (i, (info, as_write)) in infos.iter().zip(as_writes.iter_mut()).enumerate() {
                let write = vk::WriteDescriptorSet::default().dst_set(set).dst_binding(i as u32);
                writes.push(match kernel.bindings[i] {
                    BindingKind::StorageBuffer => {
                        write.descriptor_type(vk::DescriptorType::STORAGE_BUFFER).buffer_info(info)
                    }
                    BindingKind::UniformBuffer => {
                        write.descriptor_type(vk::DescriptorType::UNIFORM_BUFFER).buffer_info(info)
                    }
                    BindingKind::AccelerationStructure => {
                        assert!(
                            buffers[i].acceleration_structure().is_some(),
                            "kernel {} binding {i}: an acceleration structure",
                            kernel.name
                        );
                        // push_next does not set the count of an acceleration-structure
                        // write: it is the pNext struct's count, set by hand.
                        let mut w =
                            write.descriptor_type(vk::DescriptorType::ACCELERATION_STRUCTURE_KHR).push_next(as_write);
                        w.descriptor_count = 1;
                        w
                    }
                });
            }
            d.update_descriptor_sets(&writes, &[]);
            d.cmd_bind_pipeline(self.cmd, vk::PipelineBindPoint::COMPUTE, kernel.pipeline);
            d.cmd_bind_descriptor_sets(self.cmd, vk::PipelineBindPoint::COMPUTE, kernel.layout, 0, &[set], &[]);
            if kernel.push_bytes > 0 {
                d.cmd_push_constants(self.cmd, kernel.layout, vk::ShaderStageFlags::COMPUTE, 0, push);
            }
            // A first dispatch is the compile on lavapipe: `first_dispatch` has it, the sums not.
            let timed = self.timing.as_mut().filter(|_| !first).map(|(pool, names)| {
                names.push(kernel.name.clone());
                (*pool, 2 * names.len() as u32 - 2)
            });
            if let Some((pool, q)) = timed {
                d.cmd_write_timestamp(self.cmd, vk::PipelineStageFlags::TOP_OF_PIPE, pool, q);
            }
            d.cmd_dispatch(self.cmd, gx, gy, 1);
            if let Some((pool, q)) = timed {
                d.cmd_write_timestamp(self.cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, pool, q + 1);
            }
        }
        self.barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::SHADER_READ
                | vk::AccessFlags::SHADER_WRITE
                | vk::AccessFlags::TRANSFER_READ
                | vk::AccessFlags::TRANSFER_WRITE,
        );
        if first {
            // With a warm-up elsewhere, the wait for it counts: it stood for the compile.
            let took = self.flush()?;
            let _ = kernel.first_dispatch.set(waited + took);
        }
        Ok(())
    }

    /// Record the build of one acceleration structure (accel.rs); its inputs, scratch and
    /// destination must outlive the submission.
    pub(super) fn build_acceleration_structure(
        &mut self,
        info: &vk::AccelerationStructureBuildGeometryInfoKHR,
        ranges: &[vk::AccelerationStructureBuildRangeInfoKHR],
    ) {
        let accel = self.ctx.inner.accel.as_ref().expect("builds only on devices with the extension");
        // SAFETY: recording state; the caller keeps what the build reads and writes alive
        // until the submission completes.
        unsafe { accel.cmd_build_acceleration_structures(self.cmd, std::slice::from_ref(info), &[ranges]) };
        self.commands += 1;
    }

    /// Fill a whole buffer with a repeated 32-bit word.
    pub fn fill(&mut self, buffer: &dyn Bind, word: u32) {
        // SAFETY: recording state; the buffer outlives the submission.
        unsafe {
            self.ctx.inner.device.cmd_fill_buffer(self.cmd, buffer.raw().buffer, 0, vk::WHOLE_SIZE, word);
        }
        self.commands += 1;
        self.barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
        );
    }

    pub(super) fn copy(&mut self, src: &RawBuffer, dst: &RawBuffer, bytes: u64) {
        let region = [vk::BufferCopy::default().size(bytes)];
        // SAFETY: recording state; both buffers are at least `bytes` long.
        unsafe { self.ctx.inner.device.cmd_copy_buffer(self.cmd, src.buffer, dst.buffer, &region) };
        self.commands += 1;
        self.barrier(vk::PipelineStageFlags::COMPUTE_SHADER, vk::AccessFlags::SHADER_READ);
    }

    /// End the command buffer, submit it and wait.
    fn submit_and_wait(&self) -> Result<Duration> {
        let inner = &self.ctx.inner;
        let d = &inner.device;
        // SAFETY: the command buffer is complete; the fence is waited on and destroyed here.
        unsafe {
            d.end_command_buffer(self.cmd).map_err(vk_call("vkEndCommandBuffer"))?;
            let fence = d.create_fence(&vk::FenceCreateInfo::default(), None).map_err(vk_call("vkCreateFence"))?;
            let cmds = [self.cmd];
            let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
            let start = Instant::now();
            let result = {
                let queue = inner.queue.lock().expect("queue lock");
                d.queue_submit(*queue, &submit, fence)
            }
            .map_err(vk_call("vkQueueSubmit"))
            .and_then(|_| d.wait_for_fences(&[fence], true, u64::MAX).map_err(vk_call("vkWaitForFences")));
            let elapsed = start.elapsed();
            d.destroy_fence(fence, None);
            result.map(|_| elapsed)
        }
    }

    /// Submit what is recorded so far, wait, and go on recording into the same command
    /// buffer; returns the time from submission to completion.
    fn flush(&mut self) -> Result<Duration> {
        let took = self.submit_and_wait()?;
        self.collect_timestamps()?;
        self.flushed += took;
        self.commands = 0;
        let d = &self.ctx.inner.device;
        // SAFETY: the submission has completed, so the command buffer may be reset.
        unsafe {
            d.reset_command_pool(self.pool, vk::CommandPoolResetFlags::empty())
                .map_err(vk_call("vkResetCommandPool"))?;
            d.begin_command_buffer(
                self.cmd,
                &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
            .map_err(vk_call("vkBeginCommandBuffer"))?;
        }
        self.reset_timestamps();
        Ok(took)
    }

    /// Submit and wait; returns the time from submission to completion (of every part,
    /// where first dispatches were submitted on their own).
    pub fn submit(mut self) -> Result<Duration> {
        self.barrier(vk::PipelineStageFlags::HOST, vk::AccessFlags::HOST_READ);
        let took = self.submit_and_wait()?;
        self.collect_timestamps()?;
        Ok(self.flushed + took)
    }
}

impl Context {
    /// Copy between two buffers and wait.
    pub(super) fn copy_now(&self, src: &RawBuffer, dst: &RawBuffer, bytes: u64) -> Result<()> {
        let mut rec = Recording::new(self)?;
        rec.copy(src, dst, bytes);
        rec.submit().map(|_| ())
    }
}
