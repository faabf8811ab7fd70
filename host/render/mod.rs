//! The render step: scene arrays uploaded once ([`GpuScene`]), kernels composed for the
//! scene ([`StageKernels`]), and the wavefront loop ([`Renderer`]).

mod everything;
mod prepare;
mod wavefront;

pub use crate::output::Region;
pub use everything::everything_enabled;
pub use prepare::{camera_params, SceneData};
pub use wavefront::{
    check_host_memory, format_bytes, host_memory_available, RenderOptions, RenderStats, Renderer, MAX_IMAGE_PIXELS,
    MAX_IMAGE_SIDE,
};

use crate::error::Result;
use crate::gpu::{AccelerationStructures, Bind, BindingKind, Buffer, Context, Geometry, Kernel, Placement};
use crate::layout;
use crate::shaders::{self, Binding, CacheOutcome, Composition, Features, Stage};
use std::time::{Duration, Instant};

/// The SIMD lanes a CPU driver (lavapipe) should compile this scene's kernels for
/// (`gpu::lanes`, `ContextOptions::cpu_lanes`): 8 for scenes with implicit surfaces or
/// blobs, whose root finding is arithmetic that 8 lanes do twice as wide (14-34% faster
/// there); 4 for every other scene, which traces as fast or faster on 4 and whose kernels
/// compile in half the time (docs/benchmarks.md, "Four or eight SIMD lanes").
pub fn cpu_lanes(scene: &crate::scene::Scene) -> u32 {
    if scene.implicits.is_empty() && scene.blobs.is_empty() {
        4
    } else {
        8
    }
}

/// The scene's constant buffers on the device. Absent kinds have no buffer; a scene
/// array larger than one storage binding may hold is split into parts
/// (`shaders::SPLITTABLE`, `Features::splits`).
pub struct GpuScene {
    pub features: Features,
    arrays: Vec<(&'static str, Vec<Box<dyn Bind>>)>, // name, parts
    accel_build: Option<Duration>,                   // see acceleration_structure_build_time
}

/// The ray-query backend's acceleration structures for a scene: a bottom level of the
/// meshes' triangles, one of the spheres' boxes, one of the shapes' boxes, one per
/// instanced mesh, and the top level placing them (lib: shaders::ray_query_trace).
fn acceleration_structures(ctx: &Context, data: &SceneData) -> Result<AccelerationStructures> {
    let identity = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
    let mut kinds: Vec<(Geometry, u32)> = Vec::new();
    if let Some((_, tris)) = &data.triangles {
        kinds.push((Geometry::Triangles(bytemuck::cast_slice(tris)), shaders::RQ_TRIANGLES));
    }
    if data.spheres.is_some() {
        kinds.push((Geometry::Boxes(&data.sphere_bounds), shaders::RQ_SPHERES));
    }
    if data.shapes.is_some() {
        kinds.push((Geometry::Boxes(&data.shape_bounds), shaders::RQ_SHAPES));
    }
    let mut placements: Vec<Placement> = (0..kinds.len())
        .map(|blas| Placement { blas, to_world: identity, custom_index: kinds[blas].1, record_offset: 0 })
        .collect();
    let mut geometry: Vec<Geometry> = kinds.into_iter().map(|(g, _)| g).collect();
    if let Some(inst) = &data.instances {
        // One bottom level per mesh that some record places.
        let mut mesh_blas = vec![None; inst.blas_ranges.len()];
        for (slot, (record, &mesh)) in inst.records.iter().zip(&inst.record_mesh).enumerate() {
            let (first, count) = inst.blas_ranges[mesh as usize];
            let blas = *mesh_blas[mesh as usize].get_or_insert_with(|| {
                let tris = &inst.blas_prims[first as usize..(first + count) as usize];
                geometry.push(Geometry::Triangles(bytemuck::cast_slice(tris)));
                geometry.len() - 1
            });
            placements.push(Placement {
                blas,
                to_world: [record.to_world0, record.to_world1, record.to_world2],
                custom_index: slot as u32,
                record_offset: first,
            });
        }
    }
    crate::gpu::build_acceleration_structures(ctx, &geometry, &placements)
}

/// Uploads scene arrays, splitting those that may be split where they must be.
struct Uploader<'a> {
    ctx: &'a Context,
    arrays: Vec<(&'static str, Vec<Box<dyn Bind>>)>,
    splits: Vec<(&'static str, shaders::Split)>,
    uniforms: Vec<(&'static str, u32)>,
}

impl Uploader<'_> {
    fn add<T: bytemuck::Pod>(&mut self, name: &'static str, data: &[T]) -> Result<()> {
        // Small arrays as uniform buffers where the device gains by it: WGSL's uniform
        // arrays need a stride of a multiple of 16 bytes, and at most
        // maxPerStageDescriptorUniformBuffers of them (a kernel binds a subset).
        let max = self.ctx.scene_binding_bytes() as u64;
        let split = shaders::SPLITTABLE
            .contains(&name)
            .then(|| shaders::Split::of(data.len() as u64, size_of::<T>() as u64, max))
            .flatten();
        let bytes = std::mem::size_of_val(data) as u64;
        if split.is_none()
            && size_of::<T>().is_multiple_of(16)
            && !data.is_empty()
            && bytes <= self.ctx.scene_uniform_bytes() as u64
            && (self.uniforms.len() as u32) < self.ctx.info().max_per_stage_uniform_buffers
        {
            self.uniforms.push((name, data.len() as u32));
        }
        let parts: Vec<Box<dyn Bind>> = match split {
            None => vec![Box::new(Buffer::from_slice(self.ctx, data, name)?)],
            Some(split) => {
                self.splits.push((name, split));
                data.chunks(split.part_len())
                    .map(|part| Buffer::from_slice(self.ctx, part, name).map(|b| Box::new(b) as Box<dyn Bind>))
                    .collect::<Result<_>>()?
            }
        };
        self.arrays.push((name, parts));
        Ok(())
    }

    /// Upload `data` unless it is empty (an absent kind).
    fn add_nonempty<T: bytemuck::Pod>(&mut self, name: &'static str, data: &[T]) -> Result<()> {
        if data.is_empty() {
            return Ok(());
        }
        self.add(name, data)
    }
}

impl GpuScene {
    pub fn upload(ctx: &Context, data: &SceneData) -> Result<GpuScene> {
        if data.precision == crate::scene::Precision::F64 && !ctx.info().shader_float64 {
            let msg = format!("precision f64 needs shaderFloat64, which device \"{}\" lacks", ctx.info().name);
            return Err(crate::error::Error::Unsupported(msg));
        }
        let features = data.features();
        if features.ray_query && !ctx.info().ray_query {
            return Err(crate::error::Error::Unsupported(format!(
                "backend ray-query needs VK_KHR_acceleration_structure and VK_KHR_ray_query, which device \"{}\" \
                 lacks (lavapipe has them from Mesa 24.1; `raywave devices` lists what each device has); \
                 the compute backend runs everywhere",
                ctx.info().name
            )));
        }
        let mut up = Uploader { ctx, arrays: Vec::new(), splits: Vec::new(), uniforms: Vec::new() };
        // A BVH whose root is a leaf has no nodes; kernels never read the buffer then (it
        // is bound all the same, as Vulkan's smallest buffer). The ray-query backend has
        // the driver's structure instead of our BVHs: no nodes at all.
        let nodes = !features.ray_query;
        if let Some((bvh, tris)) = &data.triangles {
            if nodes {
                up.add("tri_nodes", &bvh.nodes)?;
            }
            up.add("tri_prims", tris)?;
        }
        if let Some((cwbvh, tris)) = &data.tri_cwbvh {
            up.add("tri_cwnodes", &cwbvh.nodes)?;
            up.add("tri_prims", tris)?;
        }
        if let Some((bvh, spheres)) = &data.spheres {
            if nodes {
                up.add("sphere_nodes", &bvh.nodes)?;
            }
            up.add("sphere_prims", spheres)?;
        }
        if let Some((bvh, shapes)) = &data.shapes {
            if nodes {
                up.add("shape_nodes", &bvh.nodes)?;
            }
            up.add("shape_prims", shapes)?;
        }
        if let Some(i) = &data.instances {
            if nodes {
                up.add("inst_nodes", &i.tlas.nodes)?;
            }
            up.add("inst_prims", &i.records)?;
            if nodes {
                up.add("blas_nodes", &i.blas_nodes)?;
            }
            up.add("blas_prims", &i.blas_prims)?;
        }
        let mut accel_build = None;
        if features.traces_tlas() {
            let structures = acceleration_structures(ctx, data)?;
            accel_build = Some(structures.build_time);
            up.arrays.push(("tlas", vec![Box::new(structures)]));
        }
        up.add_nonempty("plane_prims", &data.planes)?;
        up.add("materials", &data.materials)?;
        up.add_nonempty("lights", &data.lights)?;
        up.add_nonempty("texels", &data.texels)?;
        up.add_nonempty("texture_infos", &data.texture_infos)?;
        if !data.tri_uvs.is_empty() {
            up.add("tri_uvs", &data.tri_uvs)?;
            up.add("object_uv_base", &data.object_uv_base)?;
        }
        let features =
            Features { device_f64: ctx.info().shader_float64, splits: up.splits, uniforms: up.uniforms, ..features };
        Ok(GpuScene { features, arrays: up.arrays, accel_build })
    }

    /// Submission to completion of the driver's acceleration-structure builds (the
    /// ray-query backend), or None under the compute backend.
    pub fn acceleration_structure_build_time(&self) -> Option<Duration> {
        self.accel_build
    }

    /// Part `part` of the scene buffer a binding names, if it is one of the scene's.
    pub fn lookup(&self, name: &str, part: u32) -> Option<&dyn Bind> {
        let (_, parts) = self.arrays.iter().find(|(n, _)| *n == name)?;
        parts.get(part as usize).map(|b| b.as_ref())
    }

    /// Bytes of device memory the scene's buffers take.
    pub fn size_bytes(&self) -> u64 {
        self.arrays.iter().flat_map(|(_, parts)| parts).map(|b| b.size_bytes()).sum()
    }
}

/// The buffers a binding list names, in order: from the scene, else from `extra`.
pub fn bind_list<'a>(bindings: &[Binding], scene: &'a GpuScene, extra: &[(&str, &'a dyn Bind)]) -> Vec<&'a dyn Bind> {
    bindings
        .iter()
        .map(|b| {
            scene
                .lookup(b.name, b.part)
                .or_else(|| extra.iter().find(|(n, _)| *n == b.name).map(|(_, buf)| *buf))
                .unwrap_or_else(|| panic!("no buffer for binding {}", b.var()))
        })
        .collect()
}

/// Timings of turning WGSL into pipelines.
#[derive(Clone, Copy, Debug, Default)]
pub struct CompileStats {
    pub compose_and_translate: Duration, // composition and naga (zero-ish on a cache hit)
    pub pipeline_create: Duration,       // vkCreateComputePipelines, all kernels
    pub spirv_bytes: usize,
    pub cache_hits: u32,
    pub compositions: u32, // stages composed (each a cache hit or a translation)
}

impl CompileStats {
    pub fn total(&self) -> Duration {
        self.compose_and_translate + self.pipeline_create
    }
}

/// The kernels of one stage (one per entry point), composed for a scene.
pub struct StageKernels {
    pub composition: Composition,
    pub kernels: Vec<Kernel>,
}

impl StageKernels {
    pub fn new(
        ctx: &Context,
        stage: Stage,
        features: &Features,
        entries: &[&str],
        stats: &mut CompileStats,
    ) -> Result<StageKernels> {
        let start = Instant::now();
        let composition = shaders::compose(stage, features)?;
        let (spirv, outcome) = shaders::compile_cached(&composition)?;
        stats.compose_and_translate += start.elapsed();
        stats.spirv_bytes += spirv.len() * 4;
        stats.cache_hits += (outcome != CacheOutcome::Compiled) as u32;
        stats.compositions += 1;
        let kinds: Vec<BindingKind> = composition
            .bindings
            .iter()
            .map(|b| {
                if b.ty == shaders::ACCELERATION_STRUCTURE {
                    BindingKind::AccelerationStructure
                } else if b.uniform > 0 {
                    BindingKind::UniformBuffer
                } else {
                    BindingKind::StorageBuffer
                }
            })
            .collect();
        let mut kernels = Vec::new();
        for entry in entries {
            let k = Kernel::new(
                ctx,
                &format!("{stage:?}::{entry}"),
                &spirv,
                entry,
                &kinds,
                size_of::<layout::PassParams>() as u32,
                features.threads_per_group(),
            )?;
            stats.pipeline_create += k.create_time;
            kernels.push(k);
        }
        Ok(StageKernels { composition, kernels })
    }
}
