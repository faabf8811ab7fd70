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
use crate::gpu::{Bind, Buffer, Context, Kernel};
use crate::layout;
use crate::shaders::{self, Binding, CacheOutcome, Composition, Features, Stage};
use std::time::{Duration, Instant};

/// The scene's constant buffers on the device. Absent kinds have no buffer; a scene
/// array larger than one storage binding may hold is split into parts
/// (`shaders::SPLITTABLE`, `Features::splits`).
pub struct GpuScene {
    pub features: Features,
    arrays: Vec<(&'static str, Vec<Box<dyn Bind>>)>, // name, parts
}

/// Uploads scene arrays, splitting those that may be split where they must be.
struct Uploader<'a> {
    ctx: &'a Context,
    arrays: Vec<(&'static str, Vec<Box<dyn Bind>>)>,
    splits: Vec<(&'static str, shaders::Split)>,
}

impl Uploader<'_> {
    fn add<T: bytemuck::Pod>(&mut self, name: &'static str, data: &[T]) -> Result<()> {
        let max = self.ctx.scene_binding_bytes() as u64;
        let split = shaders::SPLITTABLE
            .contains(&name)
            .then(|| shaders::Split::of(data.len() as u64, size_of::<T>() as u64, max))
            .flatten();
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
        let mut up = Uploader { ctx, arrays: Vec::new(), splits: Vec::new() };
        // A BVH whose root is a leaf has no nodes; kernels never read the buffer then (it
        // is bound all the same, as Vulkan's smallest buffer).
        if let Some((bvh, tris)) = &data.triangles {
            up.add("tri_nodes", &bvh.nodes)?;
            up.add("tri_prims", tris)?;
        }
        if let Some((cwbvh, tris)) = &data.tri_cwbvh {
            up.add("tri_cwnodes", &cwbvh.nodes)?;
            up.add("tri_prims", tris)?;
        }
        if let Some((bvh, spheres)) = &data.spheres {
            up.add("sphere_nodes", &bvh.nodes)?;
            up.add("sphere_prims", spheres)?;
        }
        if let Some((bvh, shapes)) = &data.shapes {
            up.add("shape_nodes", &bvh.nodes)?;
            up.add("shape_prims", shapes)?;
        }
        if let Some(i) = &data.instances {
            up.add("inst_nodes", &i.tlas.nodes)?;
            up.add("inst_prims", &i.records)?;
            up.add("blas_nodes", &i.blas_nodes)?;
            up.add("blas_prims", &i.blas_prims)?;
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
        let features = Features { device_f64: ctx.info().shader_float64, splits: up.splits, ..data.features() };
        Ok(GpuScene { features, arrays: up.arrays })
    }

    /// Part `part` of the scene buffer a binding names, if it is one of the scene's.
    pub fn lookup(&self, name: &str, part: u32) -> Option<&dyn Bind> {
        let (_, parts) = self.arrays.iter().find(|(n, _)| *n == name)?;
        parts.get(part as usize).map(|b| b.as_ref())
    }

    /// Bytes of device memory the scene's buffers take.
    pub fn size_bytes(&self) -> u64 {
        self.arrays.iter().flat_map(|(_, parts)| parts).map(|b| b.raw().size_bytes()).sum()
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
        let mut kernels = Vec::new();
        for entry in entries {
            let k = Kernel::new(
                ctx,
                &format!("{stage:?}::{entry}"),
                &spirv,
                entry,
                composition.bindings.len() as u32,
                size_of::<layout::PassParams>() as u32,
                features.threads_per_group(),
            )?;
            stats.pipeline_create += k.create_time;
            kernels.push(k);
        }
        Ok(StageKernels { composition, kernels })
    }
}
