//! The render step: scene arrays uploaded once ([`GpuScene`]), kernels composed for the
//! scene ([`StageKernels`]), and the wavefront loop ([`Renderer`]).

mod everything;
mod prepare;
mod wavefront;

pub use everything::everything_enabled;
pub use prepare::{camera_params, SceneData};
pub use wavefront::{RenderOptions, RenderStats, Renderer};

use crate::error::Result;
use crate::gpu::{Bind, Buffer, Context, Kernel};
use crate::layout::{self, BvhNode};
use crate::shaders::{self, Binding, CacheOutcome, Composition, Features, Stage};
use std::time::{Duration, Instant};

/// The scene's constant buffers on the device. Absent kinds have no buffer.
pub struct GpuScene {
    pub features: Features,
    pub tri_nodes: Option<Buffer<BvhNode>>,
    pub tri_prims: Option<Buffer<layout::Triangle>>,
    pub tri_cwnodes: Option<Buffer<layout::CwNode>>, // the triangles' CWBVH, when the scene asks for it
    pub sphere_nodes: Option<Buffer<BvhNode>>,
    pub sphere_prims: Option<Buffer<layout::Sphere>>,
    pub plane_prims: Option<Buffer<layout::Plane>>,
    pub shape_nodes: Option<Buffer<BvhNode>>,
    pub shape_prims: Option<Buffer<layout::Shape>>,
    pub inst_nodes: Option<Buffer<BvhNode>>, // the TLAS over the instances
    pub inst_prims: Option<Buffer<layout::Instance>>,
    pub blas_nodes: Option<Buffer<BvhNode>>, // every instanced mesh's BLAS, concatenated
    pub blas_prims: Option<Buffer<layout::Triangle>>, // their object-space triangles
    pub materials: Buffer<layout::Material>,
    pub lights: Option<Buffer<layout::Light>>,
    pub texels: Option<Buffer<[f32; 4]>>,
    pub texture_infos: Option<Buffer<layout::TextureInfo>>,
    pub tri_uvs: Option<Buffer<layout::TriangleUv>>,
    pub object_uv_base: Option<Buffer<u32>>,
}

impl GpuScene {
    pub fn upload(ctx: &Context, data: &SceneData) -> Result<GpuScene> {
        if data.precision == crate::scene::Precision::F64 {
            if !ctx.info().shader_float64 {
                let msg = format!("precision f64 needs shaderFloat64, which device \"{}\" lacks", ctx.info().name);
                return Err(crate::error::Error::Unsupported(msg));
            }
            if data.shapes.is_some() {
                let msg = "precision f64 covers triangles, meshes, instances, spheres and planes; this scene also \
                           has analytic shapes, CSG, blobs or implicit surfaces, whose tests are f32 only";
                return Err(crate::error::Error::Unsupported(msg.to_string()));
            }
        }
        // A BVH whose root is a leaf has no nodes; kernels never read the buffer then.
        let nodes = |b: &crate::bvh::FlatBvh, name| Buffer::from_slice(ctx, &b.nodes, name);
        Ok(GpuScene {
            features: Features { edge_f64: ctx.info().shader_float64, ..data.features() },
            tri_nodes: data.triangles.as_ref().map(|(b, _)| nodes(b, "tri_nodes")).transpose()?,
            tri_prims: (data.triangles.as_ref().map(|(_, t)| t))
                .or(data.tri_cwbvh.as_ref().map(|(_, t)| t))
                .map(|t| Buffer::from_slice(ctx, t, "tri_prims"))
                .transpose()?,
            tri_cwnodes: data
                .tri_cwbvh
                .as_ref()
                .map(|(b, _)| Buffer::from_slice(ctx, &b.nodes, "tri_cwnodes"))
                .transpose()?,
            sphere_nodes: data.spheres.as_ref().map(|(b, _)| nodes(b, "sphere_nodes")).transpose()?,
            sphere_prims: data.spheres.as_ref().map(|(_, s)| Buffer::from_slice(ctx, s, "sphere_prims")).transpose()?,
            shape_nodes: data.shapes.as_ref().map(|(b, _)| nodes(b, "shape_nodes")).transpose()?,
            shape_prims: data.shapes.as_ref().map(|(_, s)| Buffer::from_slice(ctx, s, "shape_prims")).transpose()?,
            inst_nodes: data.instances.as_ref().map(|i| nodes(&i.tlas, "inst_nodes")).transpose()?,
            inst_prims: data
                .instances
                .as_ref()
                .map(|i| Buffer::from_slice(ctx, &i.records, "inst_prims"))
                .transpose()?,
            blas_nodes: data
                .instances
                .as_ref()
                .map(|i| Buffer::from_slice(ctx, &i.blas_nodes, "blas_nodes"))
                .transpose()?,
            blas_prims: data
                .instances
                .as_ref()
                .map(|i| Buffer::from_slice(ctx, &i.blas_prims, "blas_prims"))
                .transpose()?,
            plane_prims: (!data.planes.is_empty())
                .then(|| Buffer::from_slice(ctx, &data.planes, "plane_prims"))
                .transpose()?,
            materials: Buffer::from_slice(ctx, &data.materials, "materials")?,
            lights: (!data.lights.is_empty()).then(|| Buffer::from_slice(ctx, &data.lights, "lights")).transpose()?,
            texels: (!data.texels.is_empty()).then(|| Buffer::from_slice(ctx, &data.texels, "texels")).transpose()?,
            texture_infos: (!data.texture_infos.is_empty())
                .then(|| Buffer::from_slice(ctx, &data.texture_infos, "texture_infos"))
                .transpose()?,
            tri_uvs: (!data.tri_uvs.is_empty())
                .then(|| Buffer::from_slice(ctx, &data.tri_uvs, "tri_uvs"))
                .transpose()?,
            object_uv_base: (!data.tri_uvs.is_empty())
                .then(|| Buffer::from_slice(ctx, &data.object_uv_base, "object_uv_base"))
                .transpose()?,
        })
    }

    /// The scene buffer a binding names, if it is one of the scene's.
    pub fn lookup(&self, name: &str) -> Option<&dyn Bind> {
        fn opt<T: bytemuck::Pod>(b: &Option<Buffer<T>>) -> Option<&dyn Bind> {
            b.as_ref().map(|b| b as &dyn Bind)
        }
        match name {
            "tri_nodes" => opt(&self.tri_nodes),
            "tri_prims" => opt(&self.tri_prims),
            "tri_cwnodes" => opt(&self.tri_cwnodes),
            "sphere_nodes" => opt(&self.sphere_nodes),
            "sphere_prims" => opt(&self.sphere_prims),
            "plane_prims" => opt(&self.plane_prims),
            "shape_nodes" => opt(&self.shape_nodes),
            "shape_prims" => opt(&self.shape_prims),
            "inst_nodes" => opt(&self.inst_nodes),
            "inst_prims" => opt(&self.inst_prims),
            "blas_nodes" => opt(&self.blas_nodes),
            "blas_prims" => opt(&self.blas_prims),
            "materials" => Some(&self.materials),
            "lights" => opt(&self.lights),
            "texels" => opt(&self.texels),
            "texture_infos" => opt(&self.texture_infos),
            "tri_uvs" => opt(&self.tri_uvs),
            "object_uv_base" => opt(&self.object_uv_base),
            _ => None,
        }
    }

    /// Bytes of device memory the scene's buffers take.
    pub fn size_bytes(&self) -> u64 {
        [
            "tri_nodes",
            "tri_prims",
            "tri_cwnodes",
            "sphere_nodes",
            "sphere_prims",
            "plane_prims",
            "shape_nodes",
            "shape_prims",
            "inst_nodes",
            "inst_prims",
            "blas_nodes",
            "blas_prims",
            "materials",
            "lights",
            "texels",
            "texture_infos",
            "tri_uvs",
            "object_uv_base",
        ]
        .iter()
        .filter_map(|n| self.lookup(n))
        .map(|b| b.raw().size_bytes())
        .sum()
    }
}

/// The buffers a binding list names, in order: from the scene, else from `extra`.
pub fn bind_list<'a>(bindings: &[Binding], scene: &'a GpuScene, extra: &[(&str, &'a dyn Bind)]) -> Vec<&'a dyn Bind> {
    bindings
        .iter()
        .map(|b| {
            scene
                .lookup(b.name)
                .or_else(|| extra.iter().find(|(n, _)| *n == b.name).map(|(_, buf)| *buf))
                .unwrap_or_else(|| panic!("no buffer for binding {}", b.name))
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
        let composition = shaders::compose(stage, features);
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
                shaders::WORKGROUP_SIZE,
            )?;
            stats.pipeline_create += k.create_time;
            kernels.push(k);
        }
        Ok(StageKernels { composition, kernels })
    }
}
