//! The WGSL modules, their composition into one source per kernel from what the scene
//! needs, and naga's translation to SPIR-V, cached by a hash of what went in.
//!
//! Composition is textual: a generated header (constants, bindings, the per-scene
//! `trace_closest`/`trace_any` dispatch), then the library modules the scene's kinds
//! need, then the kernel's entry file. A scene with no triangles gets no triangle code
//! and no triangle buffer. Templates (`lib/bvh.wgsl`) are instantiated per kind.

mod implicit;

pub use implicit::ImplicitSurface;

use crate::error::{Error, Result};
use crate::scene::{BvhLayout, RayOrigin};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, OnceLock};

/// Every WGSL file under `shaders/`, embedded in the binary (a test checks the list
/// against the directory).
static SOURCES: &[(&str, &str)] = &[
    ("generate.wgsl", include_str!("../shaders/generate.wgsl")),
    ("intersect.wgsl", include_str!("../shaders/intersect.wgsl")),
    ("shade.wgsl", include_str!("../shaders/shade.wgsl")),
    ("accumulate.wgsl", include_str!("../shaders/accumulate.wgsl")),
    ("lib/layout.wgsl", include_str!("../shaders/lib/layout.wgsl")),
    ("lib/index.wgsl", include_str!("../shaders/lib/index.wgsl")),
    ("lib/rng.wgsl", include_str!("../shaders/lib/rng.wgsl")),
    ("lib/ray.wgsl", include_str!("../shaders/lib/ray.wgsl")),
    ("lib/bvh.wgsl", include_str!("../shaders/lib/bvh.wgsl")),
    ("lib/bvh_while.wgsl", include_str!("../shaders/lib/bvh_while.wgsl")),
    ("lib/bvh_step.wgsl", include_str!("../shaders/lib/bvh_step.wgsl")),
    ("lib/cwbvh.wgsl", include_str!("../shaders/lib/cwbvh.wgsl")),
    ("lib/triangle.wgsl", include_str!("../shaders/lib/triangle.wgsl")),
    ("lib/triangle_mt.wgsl", include_str!("../shaders/lib/triangle_mt.wgsl")),
    ("lib/triangle_watertight.wgsl", include_str!("../shaders/lib/triangle_watertight.wgsl")),
    ("lib/triangle_plane.wgsl", include_str!("../shaders/lib/triangle_plane.wgsl")),
    ("lib/sphere.wgsl", include_str!("../shaders/lib/sphere.wgsl")),
    ("lib/plane.wgsl", include_str!("../shaders/lib/plane.wgsl")),
    ("compact.wgsl", include_str!("../shaders/compact.wgsl")),
    ("lib/scan.wgsl", include_str!("../shaders/lib/scan.wgsl")),
    ("lib/shape.wgsl", include_str!("../shaders/lib/shape.wgsl")),
    ("lib/unit_sphere.wgsl", include_str!("../shaders/lib/unit_sphere.wgsl")),
    ("lib/disk.wgsl", include_str!("../shaders/lib/disk.wgsl")),
    ("lib/box.wgsl", include_str!("../shaders/lib/box.wgsl")),
    ("lib/cylinder.wgsl", include_str!("../shaders/lib/cylinder.wgsl")),
    ("lib/cone.wgsl", include_str!("../shaders/lib/cone.wgsl")),
    ("lib/torus.wgsl", include_str!("../shaders/lib/torus.wgsl")),
    ("lib/lights.wgsl", include_str!("../shaders/lib/lights.wgsl")),
    ("lib/light_sum.wgsl", include_str!("../shaders/lib/light_sum.wgsl")),
    ("lib/background.wgsl", include_str!("../shaders/lib/background.wgsl")),
    ("lib/phong.wgsl", include_str!("../shaders/lib/phong.wgsl")),
    ("lib/checker.wgsl", include_str!("../shaders/lib/checker.wgsl")),
    ("lib/glass.wgsl", include_str!("../shaders/lib/glass.wgsl")),
    ("lib/fresnel.wgsl", include_str!("../shaders/lib/fresnel.wgsl")),
    ("transmit.wgsl", include_str!("../shaders/transmit.wgsl")),
    ("lib/light_transmit.wgsl", include_str!("../shaders/lib/light_transmit.wgsl")),
    ("lib/texture.wgsl", include_str!("../shaders/lib/texture.wgsl")),
    ("lib/surface_uv.wgsl", include_str!("../shaders/lib/surface_uv.wgsl")),
    ("lib/environment.wgsl", include_str!("../shaders/lib/environment.wgsl")),
    ("lib/csg.wgsl", include_str!("../shaders/lib/csg.wgsl")),
    ("lib/csg_torus.wgsl", include_str!("../shaders/lib/csg_torus.wgsl")),
    ("lib/blob.wgsl", include_str!("../shaders/lib/blob.wgsl")),
    ("lib/instance.wgsl", include_str!("../shaders/lib/instance.wgsl")),
    ("lib/instance_hit.wgsl", include_str!("../shaders/lib/instance_hit.wgsl")),
    ("lib/implicit.wgsl", include_str!("../shaders/lib/implicit.wgsl")),
    ("lib/implicit_interval.wgsl", include_str!("../shaders/lib/implicit_interval.wgsl")),
    ("lib/implicit_lipschitz.wgsl", include_str!("../shaders/lib/implicit_lipschitz.wgsl")),
    ("lib/float_error.wgsl", include_str!("../shaders/lib/float_error.wgsl")),
    ("lib/spawn_error_bounds.wgsl", include_str!("../shaders/lib/spawn_error_bounds.wgsl")),
    ("lib/spawn_epsilon.wgsl", include_str!("../shaders/lib/spawn_epsilon.wgsl")),
    ("spawn.wgsl", include_str!("../shaders/spawn.wgsl")),
    ("adaptive.wgsl", include_str!("../shaders/adaptive.wgsl")),
];

/// The embedded source of a file under `shaders/`.
pub fn source(name: &str) -> Option<&'static str> {
    SOURCES.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

/// A BVH as the traversal template needs it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BvhShape {
    pub root: u32,  // child word of the root (layout::LEAF_BIT for a single leaf)
    pub depth: u32, // greatest depth of a leaf below the root: the stack size needed
}

/// The two-level BVH of instanced meshes: the top level over the instances and the
/// deepest of the meshes' bottom-level BVHs (each traversal keeps its own stack).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct InstanceShape {
    pub tlas: BvhShape,
    pub blas_depth: u32,
}

/// What a scene needs from the shaders: the kinds it has and its constant sizes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Features {
    pub triangles: Option<BvhShape>, // with tri_layout Cwbvh: root 0, depth = the node-group stack size
    pub tri_layout: BvhLayout,       // the triangles' BVH: lib/bvh.wgsl or lib/cwbvh.wgsl
    pub moller_trumbore: bool,       // triangles by Moller-Trumbore instead of the watertight test
    pub spheres: Option<BvhShape>,
    pub planes: u32,                      // count of infinite planes
    pub shapes: Option<BvhShape>,         // the BVH over analytic shapes (layout::Shape)
    pub shape_kinds: u32,                 // bit set of the shape kinds present: 1 << layout::SHAPE_*
    pub csg_stack: u32,                   // span lists a CSG evaluation holds at once (0 without CSG)
    pub instances: Option<InstanceShape>, // instanced meshes (layout::Instance), a two-level BVH
    pub implicits: Vec<ImplicitSurface>,  // implicit surfaces (layout::SHAPE_IMPLICIT), by their records' param
    pub lights: u32,                      // count of lights
    pub ray_origin: RayOrigin,            // how spawned rays leave surfaces (lib/spawn_*.wgsl)
    pub f64: bool,                        // every ray-primitive test but implicit surfaces' in f64 (`real` = f64)
    // The device has shaderFloat64: `wide` is f64 (the steps of the f32 tests that need more
    // digits: exactly-zero watertight edge functions, plane tests, sphere hit points).
    pub device_f64: bool,
    pub splits: Vec<(&'static str, Split)>, // scene arrays split over several bindings (SPLITTABLE)
    // Read-only scene arrays bound as uniform buffers, with their lengths: small ones, on
    // devices where that pays (gpu::Context::scene_uniform_bytes).
    pub uniforms: Vec<(&'static str, u32)>,
    // Kinds ("tri", "sphere", "shape") whose BVH2 has WHILE_WHILE_NODES nodes or more: their
    // traversal is lib/bvh_while.wgsl's loop, the others lib/bvh.wgsl's.
    pub while_while: Vec<&'static str>,
    pub workgroup_size: u32, // threads per workgroup (0: scene::DEFAULT_WORKGROUP_SIZE)
    pub shading: ShadingFeatures,
    // The ray-query backend: the driver's acceleration structure (binding `tlas`) finds the
    // triangles and the candidate boxes of every other kind but planes; no BVH of ours.
    pub ray_query: bool,
    // Batch queries in an order of the host's (crate::reorder): the intersect kernel binds
    // `ray_order`, and thread k takes ray ray_order[k] when PassParams::query has
    // QUERY_ORDERED. Render kernels never have it.
    pub query_order: bool,
}

impl Features {
    /// Whether the intersect stage traces the driver's acceleration structure: the
    /// ray-query backend, with some kind in it (planes are tested apart).
    pub fn traces_tlas(&self) -> bool {
        self.ray_query
            && (self.triangles.is_some() || self.spheres.is_some() || self.shapes.is_some() || self.instances.is_some())
    }

    /// Threads per workgroup of every kernel.
    pub fn threads_per_group(&self) -> u32 {
        if self.workgroup_size == 0 {
            crate::scene::DEFAULT_WORKGROUP_SIZE
        } else {
            self.workgroup_size
        }
    }
}

/// What the scene's materials, lights and background need from the shade stage.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShadingFeatures {
    pub lit: bool,     // some material has diffuse, Phong or checker terms
    pub phong: bool,   // some material has a Phong specular term
    pub checker: bool, // some material has a checkerboard
    pub mirror: bool,  // some material has a mirror term
    pub glass: bool,   // some material is a dielectric
    pub background_top: [f32; 3],
    pub background_bottom: [f32; 3],     // equal to top for a constant background
    pub ambient: [f32; 3],               // ambient radiance
    pub textures: bool,                  // some material or the background uses an image
    pub uvs: bool,                       // some mesh has texture coordinates
    pub environment: Option<(u32, f32)>, // (texture, scale) of an environment image
    pub transmit_shadows: bool,          // shadow rays pass through glass (glass_shadows = "transmit")
}

/// The kernels of the wavefront.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    Generate,
    Intersect,
    Shade,
    Accumulate,
    Compact,
    Spawn, // batch queries only: the rays spawned from hits (host/query.rs)
    // Adaptive renders only: camera rays of the active pixels, error estimate, compaction.
    Adaptive,
}

impl Stage {
    fn entry_file(self) -> &'static str {
        match self {
            Stage::Generate => "generate.wgsl",
            Stage::Intersect => "intersect.wgsl",
            Stage::Shade => "shade.wgsl",
            Stage::Accumulate => "accumulate.wgsl",
            Stage::Compact => "compact.wgsl",
            Stage::Spawn => "spawn.wgsl",
            Stage::Adaptive => "adaptive.wgsl",
        }
    }
}

/// One buffer a kernel binds, in binding order: a storage buffer, or a uniform one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binding {
    pub name: &'static str, // the host's buffer name (and the WGSL variable's, unsplit)
    pub ty: &'static str,   // element type
    pub write: bool,        // read_write, else read
    pub part: u32,          // which part of a split scene array (0 unsplit)
    pub parts: u32,         // how many parts its array has (1 unsplit)
    pub uniform: u32,       // a uniform buffer of this many elements (Features::uniforms), or 0
}

/// The type of the ray-query backend's binding: not a storage buffer.
pub const ACCELERATION_STRUCTURE: &str = "acceleration_structure";

const fn b(name: &'static str, ty: &'static str, write: bool) -> Binding {
    Binding { name, ty, write, part: 0, parts: 1, uniform: 0 }
}

impl Binding {
    /// The WGSL variable: the name, with the part's number when the array is split.
    pub fn var(&self) -> String {
        if self.parts > 1 {
            format!("{}_{}", self.name, self.part)
        } else {
            self.name.to_string()
        }
    }
}

/// Inner nodes from which a BVH2 is traversed as while-while (lib/bvh_while.wgsl). Counted
/// with `bench/jit_profile.py count` on lavapipe, JIT instructions per ray against
/// lib/bvh.wgsl's loop: +1.8% at 2 000 triangles (some 450 nodes), -0.5% at 20 000, -2.7%
/// (coherent) and -6.6% (incoherent) at 100 000 (22 000 nodes); renders of small trees lost
/// 5-12% (docs/benchmarks.md, "Uniform tables and while-while traversal").
pub const WHILE_WHILE_NODES: usize = 8192;

/// The traversal of `kind`'s BVH2: its loop's template with each of lib/bvh_step.wgsl's
/// steps (its lines after `// STEP NAME`, comments left out) at `// NAME`, instantiated
/// for `kind`. Error messages count lines in the module so made, the steps' included.
fn bvh_templates(modules: &mut Vec<(String, String)>, kind: &str, f: &Features) {
    let file = if f.while_while.contains(&kind) { "lib/bvh_while.wgsl" } else { "lib/bvh.wgsl" };
    let mut steps: Vec<(&str, Vec<&str>)> = Vec::new();
    for line in source("lib/bvh_step.wgsl").expect("embedded").lines() {
        if let Some(name) = line.strip_prefix("// STEP ") {
            steps.push((name, Vec::new()));
        } else if let (Some((_, lines)), false) = (steps.last_mut(), line.starts_with("//")) {
            lines.push(line);
        }
    }
    let mut template = String::new();
    for line in source(file).expect("embedded").lines() {
        let trimmed = line.trim_start();
        let indent = &line[..line.len() - trimmed.len()];
        match steps.iter().find(|(name, _)| trimmed.strip_prefix("// ") == Some(name)) {
            Some((_, lines)) => {
                for l in lines {
                    let _ = writeln!(template, "{indent}{l}");
                }
            }
            None => {
                let _ = writeln!(template, "{line}");
            }
        }
    }
    modules.push((format!("{file}[{kind}]"), template.replace("KIND", kind)));
}

/// The scene arrays that grow with the scene: shaders read them only through a generated
/// accessor `NAME_at(i)`, so that one larger than a storage binding may hold (the device's
/// maxStorageBufferRange) can be split over several bindings.
pub const SPLITTABLE: &[&str] = &[
    "tri_nodes",
    "tri_cwnodes",
    "tri_prims",
    "sphere_nodes",
    "sphere_prims",
    "plane_prims",
    "shape_nodes",
    "shape_prims",
    "inst_nodes",
    "inst_prims",
    "blas_nodes",
    "blas_prims",
    "tri_uvs",
    "texels",
];

/// How a scene array is split: `parts` bindings of `1 << shift` elements each (the last
/// one holds the rest).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Split {
    pub parts: u32,
    pub shift: u32,
}

impl Split {
    /// The split of `len` elements of `elem_bytes` bytes under a binding limit of
    /// `max_bytes`, or None when one binding holds them all. Parts hold a power of two of
    /// elements, so the shader finds one by a shift and a mask.
    pub fn of(len: u64, elem_bytes: u64, max_bytes: u64) -> Option<Split> {
        if len * elem_bytes <= max_bytes {
            return None;
        }
        let per_part = (max_bytes / elem_bytes).max(1);
        let shift = 63 - per_part.leading_zeros();
        Some(Split { parts: len.div_ceil(1 << shift) as u32, shift })
    }

    /// Elements in each part but the last.
    pub fn part_len(&self) -> usize {
        1 << self.shift
    }
}

/// A kernel's WGSL, composed for one scene.
#[derive(Clone, Debug)]
pub struct Composition {
    pub stage: Stage,
    pub source: String,
    /// The modules it was composed from, in order ("generated", then file names).
    pub modules: Vec<String>,
    pub bindings: Vec<Binding>,
    /// (first line in `source`, module name) of each module, for error messages.
    line_map: Vec<(usize, String)>,
}

impl Composition {
    /// The module and line within it of a 1-based line of the composed source.
    pub fn locate(&self, line: usize) -> (String, usize) {
        let (start, name) =
            self.line_map.iter().rev().find(|(start, _)| *start <= line).cloned().unwrap_or((1, "generated".into()));
        (name, line - start + 1)
    }
}

/// The bindings of a stage for the given features.
pub fn bindings(stage: Stage, f: &Features) -> Vec<Binding> {
    let mut v = Vec::new();
    match stage {
        Stage::Generate => {
            v.push(b("camera", "CameraParams", false));
            v.push(b("rays", "RayWords", true));
            v.push(b("paths", "PathWords", true));
        }
        Stage::Intersect => {
            v.push(b("rays", "RayWords", false));
            v.push(b("hits", "HitWords", true));
            v.push(b("occluded", "u32", true));
            if f.shading.transmit_shadows {
                v.push(b("materials", "Material", false));
                v.push(b("transmittance", "vec4<f32>", true));
            }
            // Under the ray-query backend the records only: the driver's structure
            // replaces every BVH.
            let nodes = !f.ray_query;
            if f.triangles.is_some() {
                match f.tri_layout {
                    _ if !nodes => {}
                    BvhLayout::Bvh2 => v.push(b("tri_nodes", "BvhNode", false)),
                    BvhLayout::Cwbvh => v.push(b("tri_cwnodes", "CwNode", false)),
                }
                v.push(b("tri_prims", "Triangle", false));
            }
            if f.spheres.is_some() {
                if nodes {
                    v.push(b("sphere_nodes", "BvhNode", false));
                }
                v.push(b("sphere_prims", "Sphere", false));
            }
            if f.planes > 0 {
                v.push(b("plane_prims", "Plane", false));
            }
            if f.shapes.is_some() {
                if nodes {
                    v.push(b("shape_nodes", "BvhNode", false));
                }
                v.push(b("shape_prims", "Shape", false));
            }
            if f.instances.is_some() {
                if nodes {
                    v.push(b("inst_nodes", "BvhNode", false));
                }
                v.push(b("inst_prims", "Instance", false));
                if nodes {
                    v.push(b("blas_nodes", "BvhNode", false));
                }
                v.push(b("blas_prims", "Triangle", false));
            }
            if f.traces_tlas() {
                v.push(b("tlas", ACCELERATION_STRUCTURE, false));
            }
            if f.query_order {
                v.push(b("ray_order", "u32", false));
            }
        }
        Stage::Shade => {
            v.push(b("rays", "RayWords", false));
            v.push(b("paths", "PathWords", false));
            v.push(b("hits", "HitWords", false));
            v.push(b("materials", "Material", false));
            v.push(b("contrib", "vec4<f32>", true));
            v.push(b("child_count", "u32", true));
            v.push(b("child_rays", "RayWords", true));
            v.push(b("child_paths", "PathWords", true));
            if f.lights > 0 {
                v.push(b("lights", "Light", false));
                v.push(b("shadow_rays", "RayWords", true));
                v.push(b("shadow_contrib", "vec4<f32>", true));
            }
            if f.shading.textures {
                v.push(b("texels", "vec4<f32>", false));
                v.push(b("texture_infos", "TextureInfo", false));
            }
            if f.shading.uvs {
                v.push(b("tri_uvs", "TriangleUv", false));
                v.push(b("object_uv_base", "u32", false));
            }
        }
        Stage::Accumulate => {
            v.push(b("camera", "CameraParams", false));
            v.push(b("paths", "PathWords", false));
            v.push(b("contrib", "vec4<f32>", false));
            v.push(b("accum", "vec4<f32>", true));
            if f.lights > 0 {
                v.push(b("shadow_contrib", "vec4<f32>", false));
                if f.shading.transmit_shadows {
                    v.push(b("transmittance", "vec4<f32>", false));
                } else {
                    v.push(b("occluded", "u32", false));
                }
            }
        }
        Stage::Spawn => {
            v.push(b("hits", "HitWords", false));
            v.push(b("spawn_to", "vec4<f32>", false));
            v.push(b("spawned", "RayWords", true));
        }
        Stage::Adaptive => {
            v.push(b("camera", "CameraParams", false));
            v.push(b("rays", "RayWords", true));
            v.push(b("paths", "PathWords", true));
            v.push(b("active_pixels", "u32", true));
            v.push(b("accum", "vec4<f32>", false));
            v.push(b("spp_count", "u32", true));
            v.push(b("active_offset", "u32", true));
            v.push(b("block_sums", "u32", true));
            v.push(b("active_count", "u32", true));
        }
        Stage::Compact => {
            v.push(b("child_count", "u32", false));
            v.push(b("child_rays", "RayWords", false));
            v.push(b("child_paths", "PathWords", false));
            v.push(b("block_sums", "u32", true));
            v.push(b("queue_count", "u32", true));
            v.push(b("next_rays", "RayWords", true));
            v.push(b("next_paths", "PathWords", true));
        }
    }
    // A split array is one binding per part; a small one may be a uniform buffer.
    v.into_iter()
        .flat_map(|bd| {
            let parts = f.splits.iter().find(|(n, _)| *n == bd.name).map_or(1, |(_, s)| s.parts);
            let uniform = f.uniforms.iter().find(|(n, _)| *n == bd.name && !bd.write).map_or(0, |(_, len)| *len);
            (0..parts).map(move |part| Binding { part, parts, uniform, ..bd })
        })
        .collect()
}

/// The accessor `NAME_at(i)` through which shaders read a scene array (`SPLITTABLE`):
/// one index into one binding, or the part's binding chosen by the index's high bits.
fn accessor(bd: &Binding, split: Option<Split>) -> String {
    let (name, ty) = (bd.name, bd.ty);
    let Some(split) = split else {
        return format!("fn {name}_at(i: u32) -> {ty} {{\n    return {name}[i];\n}}\n");
    };
    let mut s = format!(
        "fn {name}_at(i: u32) -> {ty} {{\n    let part = i >> {}u;\n    let j = i & {}u;\n",
        split.shift,
        (1u32 << split.shift) - 1
    );
    for part in 0..split.parts - 1 {
        let _ = writeln!(s, "    if part == {part}u {{\n        return {name}_{part}[j];\n    }}");
    }
    let _ = writeln!(s, "    return {name}_{}[j];\n}}", split.parts - 1);
    s
}

fn float(x: f32) -> String {
    // WGSL needs a decimal point or exponent; `{:?}` of f32 gives one and round-trips.
    let s = format!("{x:?}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

/// Compose the WGSL of `stage` for a scene with features `f`; an error where a part
/// generated from the scene cannot be written (an implicit surface's constant that f32
/// cannot hold, or a tree beyond the expression limits).
pub fn compose(stage: Stage, f: &Features) -> Result<Composition> {
    let bindings = bindings(stage, f);
    let mut header = String::new();
    // Each traversal has its own stack; nested ones (an instance's BLAS inside the TLAS)
    // each get STACK_SIZE entries, so the deepest single tree decides.
    let instance_depths = f.instances.iter().flat_map(|i| [i.tlas.depth, i.blas_depth]);
    // A CWBVH has its own stack of node groups (CW_STACK_SIZE).
    let bvh2_triangles = f.triangles.filter(|_| f.tri_layout == BvhLayout::Bvh2);
    let stack = [bvh2_triangles, f.spheres, f.shapes]
        .iter()
        .flatten()
        .map(|s| s.depth)
        .chain(instance_depths)
        .max()
        .unwrap_or(0)
        .max(1);
    // `wide`: the arithmetic of the steps that need more digits than f32 gives (the
    // watertight test's exactly-zero edge functions, plane tests, sphere hit points):
    // f64 where the device has it (or the f64 mode asks for it), else f32.
    let wide_f64 = f.device_f64 || f.f64;
    let edge_fallback = wide_f64 && !f.f64 && (f.triangles.is_some() || f.instances.is_some()) && !f.moller_trumbore;
    if wide_f64 {
        // A directive: it must come before every declaration.
        let _ = writeln!(header, "enable wgpu_f64;");
    }
    // The ray-query backend with something in the driver's structure (see Features).
    let rq = f.traces_tlas();
    if stage == Stage::Intersect && rq {
        let _ = writeln!(header, "enable wgpu_ray_query;");
    }
    let _ = writeln!(header, "// Generated for this scene by host/shaders.rs.");
    // The arithmetic of the ray-primitive tests (triangle, sphere and plane leaves).
    let _ = writeln!(header, "alias real = {};", if f.f64 { "f64" } else { "f32" });
    let _ = writeln!(header, "alias wide = {};", if wide_f64 { "f64" } else { "f32" });
    // Their unit roundoffs (2^-24 or 2^-53), for gamma(n) bounds in that arithmetic.
    let epsilon = |f64: bool| if f64 { "1.1102230246251565e-16" } else { "5.9604645e-8" };
    let _ = writeln!(header, "const REAL_EPSILON: real = {};", epsilon(f.f64));
    let _ = writeln!(header, "const WIDE_EPSILON: wide = {};", epsilon(wide_f64));
    let _ = writeln!(header, "const EDGE_FALLBACK: bool = {edge_fallback};");
    // Bisection steps a root finder may take in `real` (f64 needs more to reach its
    // resolution; 0 leaves each f32 finder its own count).
    let _ = writeln!(header, "const REAL_BISECTIONS: u32 = {}u;", if f.f64 { 128 } else { 0 });
    // Spheres and cones decide their uncertain rays again in f64 (lib/sphere.wgsl, cone.wgsl).
    let _ = writeln!(header, "const WIDE_CHECK: bool = {};", wide_f64 && !f.f64);
    // The watertight test's edge functions U, V, W from the sheared vertices, each product
    // and difference in f64 when the fallback is on (rounded back: the sign survives).
    let _ = write!(
        header,
        "fn edge_functions_precise(ax: real, ay: real, bx: real, by: real, cx: real, cy: real) -> vec3<real> {{
    let u = wide(cx) * wide(by) - wide(cy) * wide(bx);
    let v = wide(ax) * wide(cy) - wide(ay) * wide(cx);
    let w = wide(bx) * wide(ay) - wide(by) * wide(ax);
    return vec3<real>(real(u), real(v), real(w));
}}
"
    );
    let _ = writeln!(header, "const WORKGROUP_SIZE: u32 = {}u;", f.threads_per_group());
    let _ = writeln!(header, "const PI: f32 = 3.14159265358979;");
    let _ = writeln!(header, "const STACK_SIZE: u32 = {stack}u;");
    let _ = writeln!(header, "const LIGHT_COUNT: u32 = {}u;", f.lights);
    let _ = writeln!(header, "const PLANE_COUNT: u32 = {}u;", f.planes);
    let vec3 = |v: [f32; 3]| format!("vec3<f32>({}, {}, {})", float(v[0]), float(v[1]), float(v[2]));
    let sh = &f.shading;
    let _ = writeln!(header, "const BACKGROUND_TOP: vec3<f32> = {};", vec3(sh.background_top));
    let _ = writeln!(header, "const BACKGROUND_BOTTOM: vec3<f32> = {};", vec3(sh.background_bottom));
    let _ = writeln!(header, "const AMBIENT: vec3<f32> = {};", vec3(sh.ambient));
    let _ = writeln!(header, "const KIND_SPHERE: u32 = 0u;\nconst KIND_TRI: u32 = 1u;\nconst KIND_PLANE: u32 = 2u;");
    let _ = writeln!(header, "const KIND_SHAPE: u32 = 3u;");
    if let Some(i) = f.instances {
        let _ = writeln!(header, "const KIND_INST: u32 = 4u;");
        let _ = writeln!(header, "const inst_ROOT: u32 = {}u;", i.tlas.root);
    }
    if let Some(s) = f.shapes {
        let _ = writeln!(header, "const shape_ROOT: u32 = {}u;", s.root);
    }
    match (f.triangles, f.tri_layout) {
        (Some(t), BvhLayout::Bvh2) => {
            let _ = writeln!(header, "const tri_ROOT: u32 = {}u;", t.root);
        }
        (Some(t), BvhLayout::Cwbvh) => {
            let _ = writeln!(header, "const CW_STACK_SIZE: u32 = {}u;", t.depth.max(1));
        }
        (None, _) => {}
    }
    if let Some(s) = f.spheres {
        let _ = writeln!(header, "const sphere_ROOT: u32 = {}u;", s.root);
    }
    for (i, bd) in bindings.iter().enumerate() {
        if bd.ty == ACCELERATION_STRUCTURE {
            let _ = writeln!(header, "@group(0) @binding({i}) var {}: acceleration_structure;", bd.var());
            continue;
        }
        if bd.uniform > 0 {
            let _ = writeln!(
                header,
                "@group(0) @binding({i}) var<uniform> {}: array<{}, {}>;",
                bd.var(),
                bd.ty,
                bd.uniform
            );
            continue;
        }
        let access = if bd.write { "read_write" } else { "read" };
        let _ = writeln!(header, "@group(0) @binding({i}) var<storage, {access}> {}: array<{}>;", bd.var(), bd.ty);
    }
    for bd in bindings.iter().filter(|bd| bd.part == 0 && SPLITTABLE.contains(&bd.name)) {
        let split = f.splits.iter().find(|(n, _)| *n == bd.name).map(|(_, s)| *s);
        header.push_str(&accessor(bd, split));
    }

    let mut modules: Vec<(String, String)> = vec![];
    let lib = |name: &str| (name.to_string(), source(name).expect("embedded module").to_string());
    modules.push(lib("lib/layout.wgsl"));
    modules.push(lib("lib/index.wgsl"));
    // Hit points carry error bounds from the intersect stage on; rays are spawned from
    // them by the scene's strategy in the shade stage, the glass-shadow stepping and the
    // query API's spawn stage.
    let transmit = stage == Stage::Intersect && f.shading.transmit_shadows;
    if matches!(stage, Stage::Intersect | Stage::Shade | Stage::Spawn) {
        modules.push(lib("lib/float_error.wgsl"));
    }
    if matches!(stage, Stage::Shade | Stage::Spawn) || transmit {
        match f.ray_origin {
            RayOrigin::ErrorBounds => modules.push(lib("lib/spawn_error_bounds.wgsl")),
            RayOrigin::Epsilon(e) => {
                let _ = writeln!(header, "const RAY_EPSILON: f32 = {};", float(e));
                modules.push(lib("lib/spawn_epsilon.wgsl"));
            }
        }
    }
    match stage {
        Stage::Generate => modules.push(lib("lib/rng.wgsl")),
        Stage::Intersect => {
            modules.push(lib("lib/ray.wgsl"));
            // The ray (and result slot) thread i takes: its own, or the host's order's.
            header.push_str(if f.query_order {
                "fn query_slot(i: u32) -> u32 {\n    if (params.query & QUERY_ORDERED) != 0u {\n        return ray_order[i];\n    }\n    return i;\n}\n"
            } else {
                "fn query_slot(i: u32) -> u32 {\n    return i;\n}\n"
            });
            // One traversal of every kind for both queries (any_hit a runtime value, so the
            // kernel holds one copy of it); trace_closest and trace_any for other callers.
            let mut trace = String::from(
                "fn trace(world: Ray, any_hit: bool) -> Hit {\n    let e = ray_scale_exponent(world.dir);\n    let ray = ray_scaled(world, e);\n    var hit = no_hit();\n    hit.t = ray.tmax;\n",
            );
            let mut finalize = String::from("    switch hit.object {\n");
            let kinds = [
                ("tri", "lib/triangle.wgsl", "KIND_TRI", f.triangles.is_some()),
                ("sphere", "lib/sphere.wgsl", "KIND_SPHERE", f.spheres.is_some()),
            ];
            // Under the ray-query backend the driver's structure replaces every BVH and
            // the triangle tests: the kinds bring their leaf tests for candidate boxes
            // and their finalize steps only. Planes are tested after the query, as after
            // the traversals: a surface lying in a plane wins the tie under both backends.
            let traverse_call = |trace: &mut String, traverse: &str| {
                if !rq {
                    let _ = writeln!(
                        trace,
                        "    if {traverse}(ray, any_hit, &hit) {{\n        return any_hit_found();\n    }}"
                    );
                }
            };
            // The triangles' t from their plane (lib/triangle_plane.wgsl): the watertight
            // test's t, and the ray-query backend's for the driver's triangles.
            if (f.triangles.is_some() || f.instances.is_some()) && (rq || !f.moller_trumbore) {
                modules.push(lib("lib/triangle_plane.wgsl"));
            }
            if rq {
                trace.push_str("    if rq_trace(ray, any_hit, &hit) {\n        return any_hit_found();\n    }\n");
                header.push_str(&ray_query_trace(f));
            }
            for (kind, file, tag, present) in kinds {
                if !present {
                    continue;
                }
                modules.push(lib(file));
                if kind == "tri" && !rq {
                    modules.push(lib(if f.moller_trumbore {
                        "lib/triangle_mt.wgsl"
                    } else {
                        "lib/triangle_watertight.wgsl"
                    }));
                }
                // Only triangles have a CWBVH layout (traverse_tri_cw).
                let (file, traverse) = match f.tri_layout {
                    BvhLayout::Cwbvh if kind == "tri" => ("lib/cwbvh.wgsl", format!("traverse_{kind}_cw")),
                    _ => ("lib/bvh.wgsl", format!("traverse_{kind}")),
                };
                if !rq && file == "lib/bvh.wgsl" {
                    bvh_templates(&mut modules, kind, f);
                } else if !rq {
                    let template = source(file).expect("embedded").replace("KIND", kind);
                    modules.push((format!("{file}[{kind}]"), template));
                }
                traverse_call(&mut trace, &traverse);
                let _ =
                    writeln!(finalize, "        case {tag}: {{\n            {kind}_finalize(ray, &hit);\n        }}");
            }
            if f.shapes.is_some() {
                modules.push(lib("lib/shape.wgsl"));
                let present: Vec<_> = SHAPE_KINDS.iter().filter(|k| f.shape_kinds & (1 << k.kind) != 0).collect();
                for k in &present {
                    modules.push(lib(k.file));
                }
                if f.shape_kinds & (1 << crate::layout::SHAPE_IMPLICIT) != 0 {
                    modules.extend(implicit::modules(&f.implicits)?);
                }
                let csg = f.shape_kinds & (1 << crate::layout::SHAPE_CSG) != 0;
                if csg {
                    modules.push(lib("lib/csg.wgsl"));
                    if present.iter().any(|k| k.kind == crate::layout::SHAPE_TORUS) {
                        modules.push(lib("lib/csg_torus.wgsl"));
                    }
                    header.push_str(&csg_dispatch(&present, f.csg_stack.max(1)));
                }
                header.push_str(&shape_dispatch(&present, csg));
                if !rq {
                    bvh_templates(&mut modules, "shape", f);
                }
                traverse_call(&mut trace, "traverse_shape");
                let _ = writeln!(
                    finalize,
                    "        case KIND_SHAPE: {{\n            shape_finalize(ray, &hit);\n        }}"
                );
            }
            if f.instances.is_some() {
                if !rq {
                    // The scene's triangle test, reading the object-space triangles.
                    let test = if f.moller_trumbore { "lib/triangle_mt.wgsl" } else { "lib/triangle_watertight.wgsl" };
                    let blas_test = source(test)
                        .expect("embedded")
                        .replace("tri_leaf", "blas_leaf")
                        .replace("tri_delta_t", "blas_delta_t")
                        .replace("vec3<wide>(ray.origin), vec3<wide>(ray.dir)", "blas_origin_wide, blas_dir_wide")
                        .replace("tri_prims", "blas_prims")
                        .replace("KIND_TRI", "KIND_INST");
                    modules.push((format!("{test}[blas]"), blas_test));
                    for kind in ["blas", "inst"] {
                        bvh_templates(&mut modules, kind, f);
                    }
                    modules.push(lib("lib/instance.wgsl"));
                }
                modules.push(lib("lib/instance_hit.wgsl"));
                traverse_call(&mut trace, "traverse_inst");
                let _ =
                    writeln!(finalize, "        case KIND_INST: {{\n            inst_finalize(ray, &hit);\n        }}");
            }
            if f.planes > 0 {
                modules.push(lib("lib/plane.wgsl"));
                trace.push_str("    if plane_all(ray, any_hit, &hit) {\n        return any_hit_found();\n    }\n");
                let _ = writeln!(
                    finalize,
                    "        case KIND_PLANE: {{\n            plane_finalize(ray, &hit);\n        }}"
                );
            }
            finalize.push_str("        default: {}\n    }\n");
            trace.push_str("    if any_hit {\n        return no_hit();\n    }\n");
            trace.push_str(&finalize);
            trace.push_str("    hit.t = ldexp(hit.t, -e);\n    return hit;\n}\n");
            trace.push_str(concat!(
                "fn any_hit_found() -> Hit {\n    var hit = no_hit();\n    hit.object = 0u;\n    return hit;\n}\n",
                "fn trace_closest(ray: Ray) -> Hit {\n    return trace(ray, false);\n}\n",
                "fn trace_any(ray: Ray) -> bool {\n    return trace(ray, true).object != NO_HIT;\n}\n",
            ));
            header.push_str(&trace);
        }
        Stage::Shade => {
            match sh.environment {
                Some((texture, scale)) => {
                    modules.push(lib("lib/environment.wgsl"));
                    let _ = writeln!(header, "const ENVIRONMENT: u32 = {texture}u;");
                    let _ = writeln!(header, "const ENVIRONMENT_SCALE: f32 = {};", float(scale));
                }
                None => modules.push(lib("lib/background.wgsl")),
            }
            if sh.textures {
                modules.push(lib("lib/texture.wgsl"));
            } else {
                header.push_str(
                    "fn textured(m: Material, hit: Hit, albedo: vec3<f32>) -> vec3<f32> {\n    return albedo;\n}\n",
                );
            }
            if sh.uvs {
                modules.push(lib("lib/surface_uv.wgsl"));
            } else {
                header.push_str("fn surface_uv(hit: Hit) -> vec2<f32> {\n    return vec2<f32>(hit.u, hit.v);\n}\n");
            }
            if f.lights > 0 && sh.lit {
                modules.push(lib("lib/lights.wgsl"));
                if sh.phong {
                    modules.push(lib("lib/phong.wgsl"));
                } else {
                    header.push_str(
                        "fn phong_specular(m: Material, n: vec3<f32>, d: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {\n    return vec3<f32>(0.0);\n}\n",
                    );
                }
                if sh.checker {
                    modules.push(lib("lib/checker.wgsl"));
                } else {
                    header
                        .push_str("fn surface_albedo(m: Material, hit: Hit) -> vec3<f32> {\n    return m.albedo;\n}\n");
                }
            } else {
                // No light, or no surface that a light could light: no shadow rays.
                let slots = if f.lights > 0 {
                    "    for (var l = 0u; l < LIGHT_COUNT; l += 1u) {\n        shadow_rays[i * LIGHT_COUNT + l] = ray_words(Ray(vec3<f32>(0.0), 1.0, vec3<f32>(0.0, 0.0, 1.0), 0.0));\n        shadow_contrib[i * LIGHT_COUNT + l] = vec4<f32>(0.0);\n    }\n"
                } else {
                    ""
                };
                let _ = writeln!(header, "fn emit_no_shadow_rays(i: u32) {{\n{slots}}}");
                let _ = writeln!(
                    header,
                    "fn shade_lights(i: u32, hit: Hit, m: Material, n: vec3<f32>, d: vec3<f32>, weight: vec3<f32>, lit: bool) {{\n    emit_no_shadow_rays(i);\n}}"
                );
            }
            if sh.glass {
                modules.push(lib("lib/fresnel.wgsl"));
                modules.push(lib("lib/glass.wgsl"));
            } else {
                header.push_str(
                    "fn spawn_glass(d: vec3<f32>, n: vec3<f32>, front: bool, ior: f32, weight: vec3<f32>) {}\n",
                );
            }
        }
        Stage::Accumulate => {
            if f.lights > 0 && f.shading.transmit_shadows {
                modules.push(lib("lib/light_transmit.wgsl"));
            } else if f.lights > 0 {
                modules.push(lib("lib/light_sum.wgsl"));
            } else {
                header.push_str("fn light_sum(i: u32) -> vec3<f32> {\n    return vec3<f32>(0.0);\n}\n");
            }
        }
        Stage::Adaptive => {
            // generate.wgsl as it is, but for the pixel of each entry of the active list.
            modules.push(lib("lib/rng.wgsl"));
            modules.push(("generate.wgsl[active]".to_string(), generate_active()));
            modules.push(lib("lib/scan.wgsl"));
        }
        Stage::Compact => modules.push(lib("lib/scan.wgsl")),
        Stage::Spawn => {}
    }
    modules.push(lib(stage.entry_file()));
    if stage == Stage::Intersect && f.shading.transmit_shadows {
        modules.push(lib("lib/fresnel.wgsl"));
        modules.push(lib("transmit.wgsl"));
    }

    let mut source = header;
    let mut line_map = vec![(1, "generated".to_string())];
    let mut names = vec!["generated".to_string()];
    for (name, text) in modules {
        let line = source.lines().count() + 1;
        line_map.push((line, name.clone()));
        names.push(name);
        source.push_str(&text);
        if !source.ends_with('\n') {
            source.push('\n');
        }
    }
    Ok(Composition { stage, source, modules: names, bindings, line_map })
}

/// `rq_trace`: the scene's kinds through the driver's acceleration structure (the ray-query
/// backend). The top level instances one bottom level per kind (its
/// `instance_custom_data` says which: RQ_TRIANGLES, RQ_SPHERES, RQ_SHAPES) and one per
/// placed mesh (custom data: the slot in inst_prims; record offset: the mesh's first slot
/// in blas_prims). Triangles are opaque and committed by the driver; a candidate box is
/// intersected by the kind's own leaf test against the closest hit so far, and committed
/// with its t. Leaves the hit as the BVH traversal does (kind tag, slot, barycentrics or
/// part) for the finalize step; returns true when any_hit and something was hit.
fn ray_query_trace(f: &Features) -> String {
    let mut candidates = String::new();
    if f.spheres.is_some() {
        candidates.push_str(
            "            case RQ_SPHERES: {
                _ = sphere_leaf(c.primitive_index, 1u, box_ray, false, &cand);
            }
",
        );
    }
    if f.shapes.is_some() {
        candidates.push_str(
            "            case RQ_SHAPES: {
                _ = shape_leaf(c.primitive_index, 1u, box_ray, false, &cand);
            }
",
        );
    }
    // The triangle's t from its plane in `wide`, as the watertight test takes it (the
    // driver's t is its own f32 arithmetic's), where that lies in the ray's interval.
    let mesh = if f.triangles.is_some() {
        "    if c.instance_custom_data == RQ_TRIANGLES {
        tp = tri_plane_t(tri_prims_at(c.primitive_index), vec3<wide>(ray.origin), vec3<wide>(ray.dir));
    }
"
    } else {
        ""
    };
    let instances = if f.instances.is_some() {
        "    if c.instance_custom_data != RQ_TRIANGLES {
        (*hit).object = KIND_INST;
        (*hit).prim = c.sbt_record_offset + c.primitive_index;
        (*hit).material = c.instance_custom_data;
        let inst = inst_prims_at(c.instance_custom_data);
        tp = tri_plane_t(blas_prims_at((*hit).prim), inst_origin_wide(inst, ray.origin), inst_linear_wide(inst, vec3<wide>(ray.dir)));
    }
"
    } else {
        ""
    };
    format!(
        "const RQ_TRIANGLES: u32 = {tri}u;
const RQ_SPHERES: u32 = {sph}u;
const RQ_SHAPES: u32 = {shp}u;

fn rq_trace(ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {{
    let tmax = (*hit).t;
    // A ray query needs 0 <= tmin <= tmax and a finite origin and direction (else its
    // result is undefined): an empty interval or a non-finite ray finds nothing, as under
    // the compute backend, and nothing is reported behind the origin.
    let finite = all(abs(ray.origin) <= vec3<f32>(3.4028235e38)) && all(abs(ray.dir) <= vec3<f32>(3.4028235e38));
    let tmin = max(ray.tmin, 0.0);
    if !(tmin <= tmax) || !finite {{
        return false;
    }}
    var box_ray = ray; // the boxes' own tests, over the same interval
    box_ray.tmin = tmin;
    let flags = select(RAY_FLAG_FORCE_OPAQUE, RAY_FLAG_FORCE_OPAQUE | RAY_FLAG_TERMINATE_ON_FIRST_HIT, any_hit);
    var rq: ray_query;
    rayQueryInitialize(&rq, tlas, RayDesc(flags, 0xFFu, tmin, tmax, ray.origin, ray.dir));
    var generated = *hit;
    // The closest box hit committed so far (the driver's committed triangles are not seen
    // here: a box hit beyond one is refused by the driver, and the triangle stays).
    var closest = tmax;
    while rayQueryProceed(&rq) {{
        // Only boxes reach here: triangles are opaque.
        let c = rayQueryGetCandidateIntersection(&rq);
        var cand = no_hit();
        cand.t = closest;
        let before = cand.t;
        switch c.instance_custom_data {{
{candidates}            default: {{}}
        }}
        if cand.t < before {{
            rayQueryGenerateIntersection(&rq, cand.t);
            generated = cand;
            closest = cand.t;
            if any_hit {{
                rayQueryTerminate(&rq);
            }}
        }}
    }}
    let c = rayQueryGetCommittedIntersection(&rq);
    if c.kind == RAY_QUERY_INTERSECTION_NONE {{
        return false;
    }}
    if any_hit {{
        return true;
    }}
    if c.kind == RAY_QUERY_INTERSECTION_GENERATED {{
        *hit = generated;
        return false;
    }}
    // A triangle, of a mesh or of a placed mesh: the driver's t and barycentrics.
    (*hit).t = c.t;
    (*hit).u = c.barycentrics.x;
    (*hit).v = c.barycentrics.y;
    (*hit).object = KIND_TRI;
    (*hit).prim = c.primitive_index;
    var tp = c.t;
{mesh}{instances}    if tp > tmin && tp < tmax && tp < f32_infinity() {{
        (*hit).t = tp;
    }}
    return false;
}}
",
        tri = RQ_TRIANGLES,
        sph = RQ_SPHERES,
        shp = RQ_SHAPES,
    )
}

/// The ray-query backend's `instance_custom_data` of the bottom levels of the scene's
/// kinds (placed meshes have their slot in inst_prims, below these).
pub const RQ_TRIANGLES: u32 = 0xff_ffff;
pub const RQ_SPHERES: u32 = 0xff_fffe;
pub const RQ_SHAPES: u32 = 0xff_fffd;

/// generate.wgsl with its entry renamed `generate_active` (Stage::Adaptive), for
/// `params.depth` samples from `params.sample` of each pixel of the active list from entry
/// `params.offset`, a pixel's samples adjacent: the same camera ray, jitter included, for
/// a pixel and sample whatever the round that adds the sample.
fn generate_active() -> String {
    const ENTRY: &str = "fn generate(";
    const PIXEL: &str = "let local_pixel = params.tile_first + i;";
    const JITTER: &str = "rng_uniform(params.seed, pixel, params.sample, ";
    let src = source("generate.wgsl").expect("embedded");
    assert!(
        src.contains(ENTRY) && src.contains(PIXEL) && src.matches(JITTER).count() == 2,
        "generate.wgsl changed: update generate_active"
    );
    src.replace(ENTRY, "fn generate_active(")
        .replace(
            PIXEL,
            "let local_pixel = active_pixels[params.offset + i / params.depth];\n    let sample = params.sample + i % params.depth;",
        )
        .replace(JITTER, "rng_uniform(params.seed, pixel, sample, ")
}

/// An analytic shape kind's WGSL module: `{prefix}_intersect(o, d, tmin, tmax, param)
/// -> ShapeHit` and `{prefix}_surface(p, part, param) -> ShapeSurface` (lib/shape.wgsl).
struct ShapeModule {
    kind: u32,              // layout::SHAPE_*
    constant: &'static str, // its WGSL name
    prefix: &'static str,
    file: &'static str,
}

const SHAPE_KINDS: [ShapeModule; 8] = {
    use crate::layout::*;
    [
        ShapeModule {
            kind: SHAPE_SPHERE,
            constant: "SHAPE_SPHERE",
            prefix: "unit_sphere",
            file: "lib/unit_sphere.wgsl",
        },
        ShapeModule { kind: SHAPE_DISK, constant: "SHAPE_DISK", prefix: "disk", file: "lib/disk.wgsl" },
        ShapeModule { kind: SHAPE_BOX, constant: "SHAPE_BOX", prefix: "box", file: "lib/box.wgsl" },
        ShapeModule { kind: SHAPE_CYLINDER, constant: "SHAPE_CYLINDER", prefix: "cylinder", file: "lib/cylinder.wgsl" },
        ShapeModule { kind: SHAPE_CONE, constant: "SHAPE_CONE", prefix: "cone", file: "lib/cone.wgsl" },
        ShapeModule { kind: SHAPE_TORUS, constant: "SHAPE_TORUS", prefix: "torus", file: "lib/torus.wgsl" },
        ShapeModule { kind: SHAPE_BLOB, constant: "SHAPE_BLOB", prefix: "blob", file: "lib/blob.wgsl" },
        ShapeModule { kind: SHAPE_IMPLICIT, constant: "SHAPE_IMPLICIT", prefix: "implicit", file: "lib/implicit.wgsl" },
    ]
};

/// `shape_leaf` (the BVH template's leaf test) and `shape_finalize`, switching over the
/// shape kinds present only. During traversal Hit.u holds the candidate's part (which
/// face or cap it hit, see each module) as a float.
fn shape_dispatch(present: &[&ShapeModule], csg: bool) -> String {
    let mut intersect = String::new();
    let mut surface = String::new();
    let mut csg_finalize = "";
    if csg {
        intersect.push_str(
            "            case SHAPE_CSG: {\n                c = csg_intersect(o, d, real(ray.tmin), real((*hit).t), bitcast<u32>(s.param));\n            }\n",
        );
        csg_finalize = "    if s.kind == SHAPE_CSG {\n        csg_finalize(s, ray, hit);\n        return;\n    }\n";
    }
    for k in present {
        // Every kind takes the ray in `real`; blobs' and implicit surfaces' param is a
        // record index.
        let ray = "o, d, max(real(ray.tmin), shape_t_floor(o, d)), real((*hit).t)";
        let param = if [crate::layout::SHAPE_BLOB, crate::layout::SHAPE_IMPLICIT].contains(&k.kind) {
            "s.param"
        } else {
            "real(s.param)"
        };
        let _ = writeln!(
            intersect,
            "            case {}: {{\n                c = {}_intersect({ray}, {param});\n            }}",
            k.constant, k.prefix
        );
        let _ = writeln!(
            surface,
            "        case {}: {{\n            surface = {}_surface(p, part, s.param);\n        }}",
            k.constant, k.prefix
        );
    }
    format!(
        "fn shape_leaf(first: u32, count: u32, ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {{
    for (var i = first; i < first + count; i += 1u) {{
        let s = shape_prims_at(i);
        let o = shape_point_to_object_real(s, vec3<real>(ray.origin));
        let d = shape_dir_to_object_real(s, vec3<real>(ray.dir));
        var c = shape_miss();
        switch s.kind {{
{intersect}            default: {{}}
        }}
        if c.part != SHAPE_NO_PART && record_hit(hit, f32(c.t), ray.tmin, i, KIND_SHAPE) {{
            (*hit).u = f32(c.part);
            if any_hit {{
                return true;
            }}
        }}
    }}
    return false;
}}

fn shape_finalize(ray: Ray, hit: ptr<function, Hit>) {{
    let s = shape_prims_at((*hit).prim);
{csg_finalize}    let part = u32((*hit).u);
    let p = vec3<f32>(shape_point_to_object_real(s, vec3<real>(ray.origin)) + real((*hit).t) * shape_dir_to_object_real(s, vec3<real>(ray.dir)));
    var surface: ShapeSurface;
    switch s.kind {{
{surface}        default: {{}}
    }}
    shape_finish(s, ray, surface, hit);
}}
"
    )
}

/// The CSG module's constants and its per-kind dispatch (lib/csg.wgsl) over the closed
/// kinds present (a disk is not closed, and blobs and implicit surfaces are not CSG
/// primitives: the scene file allows none of them in a tree).
fn csg_dispatch(present: &[&ShapeModule], stack: u32) -> String {
    use crate::layout::*;
    let mut spans = String::new();
    let mut surface = String::new();
    for k in present.iter().filter(|k| ![SHAPE_DISK, SHAPE_BLOB, SHAPE_IMPLICIT].contains(&k.kind)) {
        let call = match k.kind {
            SHAPE_TORUS => "csg_torus_spans(o, d, real(node.param), level, code)".to_string(),
            SHAPE_SPHERE => "csg_sphere_spans(o, d, level, code)".to_string(),
            _ => format!("csg_{}_spans(o, d, level, code)", k.prefix),
        };
        let _ = writeln!(spans, "        case {}: {{\n            {call};\n        }}", k.constant);
        let _ = writeln!(
            surface,
            "        case {}: {{\n            surface = {}_surface(p, part, node.param);\n        }}",
            k.constant, k.prefix
        );
    }
    format!(
        "const CSG_MAX_SPANS: u32 = {max}u;
const CSG_STACK: u32 = {stack}u;
const CSG_LISTS: u32 = {lists}u;
const CSG_ENTRIES: u32 = {entries}u;

fn csg_prim_spans(node: Shape, o: vec3<real>, d: vec3<real>, level: u32, code: u32) {{
    switch node.kind {{
{spans}        default: {{}}
    }}
}}

fn csg_prim_surface(node: Shape, p: vec3<f32>, part: u32) -> ShapeSurface {{
    var surface = ShapeSurface(vec3<f32>(0.0, 1.0, 0.0), vec2<f32>(0.0), p, vec3<f32>(0.0));
    switch node.kind {{
{surface}        default: {{}}
    }}
    return surface;
}}
",
        max = crate::scene::CSG_MAX_SPANS,
        lists = stack + 1,
        entries = (stack + 1) * 2 * crate::scene::CSG_MAX_SPANS,
    )
}

/// naga's capabilities that our WGSL uses: push constants, and f64 for the f64 mode.
fn capabilities() -> naga::valid::Capabilities {
    naga::valid::Capabilities::IMMEDIATES | naga::valid::Capabilities::FLOAT64 | naga::valid::Capabilities::RAY_QUERY
}

fn shader_error(c: &Composition, what: &str, report: String, line: Option<u32>) -> Error {
    let file = c.stage.entry_file().to_string();
    let located = match line {
        Some(l) => {
            let (module, module_line) = c.locate(l as usize);
            format!("{what} at shaders/{module}:{module_line} (composed line {l})")
        }
        None => what.to_string(),
    };
    Error::Shader { file, msg: format!("{located}\n{report}") }
}

/// Translate composed WGSL to SPIR-V (all entry points of the module).
pub fn compile(c: &Composition) -> Result<Vec<u32>> {
    let path = format!("{} (composed)", c.stage.entry_file());
    let module = naga::front::wgsl::parse_str(&c.source).map_err(|e| {
        let line = e.location(&c.source).map(|l| l.line_number);
        shader_error(c, "parse error", e.emit_to_string_with_path(&c.source, &path), line)
    })?;
    let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), capabilities())
        .validate(&module)
        .map_err(|e| {
            let line = e.location(&c.source).map(|l| l.line_number);
            shader_error(c, "validation error", e.emit_to_string_with_path(&c.source, &path), line)
        })?;
    let options = naga::back::spv::Options {
        lang_version: (1, 3),
        flags: naga::back::spv::WriterFlags::empty(),
        bounds_check_policies: naga::proc::BoundsCheckPolicies {
            index: naga::proc::BoundsCheckPolicy::Unchecked,
            buffer: naga::proc::BoundsCheckPolicy::Unchecked,
            image_load: naga::proc::BoundsCheckPolicy::Unchecked,
            binding_array: naga::proc::BoundsCheckPolicy::Unchecked,
        },
        // Kernels are written so that every loop terminates (bounded counts, BVH stacks).
        force_loop_bounding: false,
        ..Default::default()
    };
    let words = naga::back::spv::write_vec(&module, &info, &options, None)
        .map_err(|e| shader_error(c, "SPIR-V generation error", e.to_string(), None))?;
    Ok(drop_array_null_initializers(words))
}

/// naga gives every function-local variable an OpConstantNull initializer (WGSL zero
/// initialises). Our kernels write every array element before reading it (the BVH
/// stack), so drop the initializers of local arrays: a shorter first-dispatch JIT and
/// a faster loop on lavapipe (see PLATFORM.md).
fn drop_array_null_initializers(words: Vec<u32>) -> Vec<u32> {
    const OP_TYPE_ARRAY: u32 = 28;
    const OP_TYPE_POINTER: u32 = 32;
    const OP_VARIABLE: u32 = 59;
    const OP_CONSTANT_NULL: u32 = 46;
    const FUNCTION: u32 = 7;
    let mut arrays = std::collections::HashSet::new();
    let mut array_ptrs = std::collections::HashSet::new();
    let mut nulls = std::collections::HashSet::new();
    let mut i = 5;
    while i < words.len() {
        let count = (words[i] >> 16) as usize;
        let op = words[i] & 0xffff;
        if count == 0 {
            return words; // malformed: leave untouched
        }
        match op {
            OP_TYPE_ARRAY => {
                arrays.insert(words[i + 1]);
            }
            OP_TYPE_POINTER if words[i + 2] == FUNCTION && arrays.contains(&words[i + 3]) => {
                array_ptrs.insert(words[i + 1]);
            }
            OP_CONSTANT_NULL => {
                nulls.insert(words[i + 2]);
            }
            _ => {}
        }
        i += count;
    }
    let mut out = Vec::with_capacity(words.len());
    out.extend_from_slice(&words[..5]);
    let mut i = 5;
    while i < words.len() {
        let count = (words[i] >> 16) as usize;
        let op = words[i] & 0xffff;
        if op == OP_VARIABLE
            && count == 5
            && words[i + 3] == FUNCTION
            && array_ptrs.contains(&words[i + 1])
            && nulls.contains(&words[i + 4])
        {
            out.push((4 << 16) | OP_VARIABLE);
            out.extend_from_slice(&words[i + 1..i + 4]);
        } else {
            out.extend_from_slice(&words[i..i + count]);
        }
        i += count;
    }
    out
}

/// Set by `disable_disk_caches` (the command line's `--no-cache`).
static DISK_CACHES_OFF: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Turn off the on-disk SPIR-V and pipeline caches for the rest of the process, as
/// `RAYWAVE_NO_CACHE=1` does.
pub fn disable_disk_caches() {
    DISK_CACHES_OFF.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// Where compiled SPIR-V is kept between runs: `$XDG_CACHE_HOME/raywave/spirv` or
/// `~/.cache/raywave/spirv`; `None` when `RAYWAVE_NO_CACHE=1`, after
/// `disable_disk_caches`, or when no home is known.
pub fn cache_dir() -> Option<PathBuf> {
    if std::env::var("RAYWAVE_NO_CACHE").is_ok_and(|v| v == "1")
        || DISK_CACHES_OFF.load(std::sync::atomic::Ordering::Relaxed)
    {
        return None;
    }
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("raywave").join("spirv"))
}

/// Where the Vulkan pipeline cache is kept (`gpu::Context::use_pipeline_cache`): beside
/// the SPIR-V cache, `.../raywave/pipelines`; `None` when the SPIR-V cache is off.
pub fn pipeline_cache_dir() -> Option<PathBuf> {
    cache_dir().and_then(|d| d.parent().map(|p| p.join("pipelines")))
}

/// Whether the last `compile_cached` found its SPIR-V in a cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CacheOutcome {
    Memory,
    Disk,
    Compiled,
}

/// The envelope magic of a SPIR-V cache file (see `crate::files`); the key is the
/// composition's hash, as in the file's name.
const SPIRV_MAGIC: &[u8; 8] = b"RWSPIRV1";

/// The first word of every SPIR-V module.
const SPIRV_WORD0: u32 = 0x0723_0203;

/// `compile`, memoised in memory and on disk by a hash of the composed source and the
/// compiler's version. A cache file that is not whole, not SPIR-V or made for another key
/// is ignored and rewritten.
pub fn compile_cached(c: &Composition) -> Result<(Arc<Vec<u32>>, CacheOutcome)> {
    static MEMORY: OnceLock<Mutex<HashMap<u64, Arc<Vec<u32>>>>> = OnceLock::new();
    let key = crate::files::fnv1a_parts(&[b"naga-31 spv-1.3 v1", c.source.as_bytes()]);
    let memory = MEMORY.get_or_init(Default::default);
    if let Some(words) = memory.lock().expect("cache lock").get(&key) {
        return Ok((words.clone(), CacheOutcome::Memory));
    }
    // Not `.spv`: builds before the envelope read `*.spv` as bare SPIR-V, and must never
    // be handed an envelope (going back to such a build then costs it a compile, no crash).
    let file = cache_dir().map(|d| d.join(format!("{key:016x}.rwspv")));
    let cached = file.as_ref().and_then(|f| load_spirv(f, key).ok());
    let (words, outcome) = match cached {
        Some(words) => (words, CacheOutcome::Disk),
        None => {
            let words = compile(c)?;
            if let Some(f) = &file {
                // Best effort: a read-only cache directory only costs the next run a compile.
                let _ = store_spirv(f, key, &words);
            }
            (words, CacheOutcome::Compiled)
        }
    };
    let words = Arc::new(words);
    memory.lock().expect("cache lock").insert(key, words.clone());
    Ok((words, outcome))
}

/// The SPIR-V of cache file `path` made for `key`, or why it cannot be used.
fn load_spirv(path: &std::path::Path, key: u64) -> std::result::Result<Vec<u32>, String> {
    let bytes = crate::files::read_input(path, "SPIR-V cache file").map_err(|e| e.to_string())?;
    let data = crate::files::unseal(&bytes, SPIRV_MAGIC, &key.to_le_bytes())?;
    if data.len() % 4 != 0 || data.len() < 20 {
        return Err(format!("{} bytes is no SPIR-V module", data.len()));
    }
    let words: Vec<u32> = data.chunks_exact(4).map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]])).collect();
    if words[0] != SPIRV_WORD0 {
        return Err("no SPIR-V magic number".into());
    }
    Ok(words)
}

/// Write `words` as the cache file `path` of `key` (atomically: a reader sees the old
/// file or the new one).
fn store_spirv(path: &std::path::Path, key: u64, words: &[u32]) -> std::io::Result<()> {
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    std::fs::create_dir_all(path.parent().unwrap_or(std::path::Path::new(".")))?;
    crate::output::write_atomic(path, &crate::files::seal(SPIRV_MAGIC, &key.to_le_bytes(), &bytes))
}

#[cfg(test)]
mod cache_tests {
    use super::*;

    /// A SPIR-V header and some words: enough for the cache's checks.
    fn module(id: u32) -> Vec<u32> {
        [SPIRV_WORD0, 0x0001_0300, 0, id, 0].into_iter().chain(0..64).collect()
    }

    #[test]
    fn corrupt_spirv_cache_files_are_rejected() {
        let dir = std::env::temp_dir().join(format!("raywave-spirv-cache-{}", std::process::id()));
        let (a, b) = (dir.join("a.spv"), dir.join("b.spv"));
        store_spirv(&a, 1, &module(1)).unwrap();
        store_spirv(&b, 2, &module(2)).unwrap();
        assert_eq!(load_spirv(&a, 1), Ok(module(1)));
        let good = std::fs::read(&a).unwrap();
        let load_as = |bytes: &[u8]| {
            std::fs::write(&a, bytes).unwrap();
            load_spirv(&a, 1).unwrap_err()
        };
        // Same-size garbage; half the file; the other key's (valid) file; a length that
        // does not match (a byte more, or the length field changed).
        assert!(load_as(&vec![0x5a; good.len()]).contains("not a raywave cache file"));
        assert!(load_as(&good[..good.len() / 2]).contains("length"));
        assert!(load_as(&std::fs::read(&b).unwrap()).contains("another key"));
        assert!(load_as(&[&good[..], &[0]].concat()).contains("length"));
        let mut length = good.clone();
        length[8] = length[8].wrapping_add(4);
        assert!(load_as(&length).contains("length"));
        // Whole envelopes around what is not SPIR-V.
        let not_spirv = crate::files::seal(SPIRV_MAGIC, &1u64.to_le_bytes(), &[7; 24]);
        assert!(load_as(&not_spirv).contains("magic"));
        assert!(load_as(&crate::files::seal(SPIRV_MAGIC, &1u64.to_le_bytes(), &[7; 6])).contains("no SPIR-V"));
        // Rewriting makes it whole again.
        store_spirv(&a, 1, &module(1)).unwrap();
        assert_eq!(load_spirv(&a, 1), Ok(module(1)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_features() -> Features {
        Features {
            triangles: Some(BvhShape { root: 0, depth: 12 }),
            tri_layout: BvhLayout::Bvh2,
            moller_trumbore: false,
            spheres: Some(BvhShape { root: crate::layout::LEAF_BIT, depth: 0 }),
            planes: 2,
            shapes: Some(BvhShape { root: 0, depth: 4 }),
            shape_kinds: SHAPE_KINDS.iter().fold(1 << crate::layout::SHAPE_CSG, |k, m| k | (1 << m.kind)),
            csg_stack: 3,
            instances: Some(InstanceShape { tlas: BvhShape { root: 0, depth: 10 }, blas_depth: 14 }),
            implicits: sample_implicits(),
            lights: 3,
            ray_origin: RayOrigin::Epsilon(1e-3),
            f64: true,
            device_f64: true,
            splits: vec![("tri_prims", Split { parts: 3, shift: 4 }), ("texels", Split { parts: 2, shift: 20 })],
            // Every scene array of a 16-byte multiple stride but the split ones, as uniform
            // tables (tri_uvs' stride is 24).
            uniforms: SPLITTABLE
                .iter()
                .chain(&["materials", "lights", "texture_infos"])
                .filter(|n| !["tri_prims", "texels", "tri_uvs"].contains(n))
                .map(|n| (*n, 7))
                .collect(),
            while_while: vec!["tri", "shape"],
            workgroup_size: 128,
            shading: ShadingFeatures {
                lit: true,
                phong: true,
                checker: true,
                mirror: true,
                glass: true,
                background_top: [0.1, 0.2, 0.3],
                background_bottom: [0.3, 0.2, 0.1],
                ambient: [0.01, 0.01, 0.01],
                textures: true,
                uvs: true,
                environment: Some((0, 2.0)),
                transmit_shadows: true,
            },
            ray_query: false,
            query_order: true,
        }
    }

    #[test]
    fn only_batch_queries_compose_the_ray_order() {
        let query = compose(Stage::Intersect, &all_features()).unwrap();
        assert!(query.bindings.iter().any(|b| b.name == "ray_order") && query.source.contains("return ray_order[i];"));
        compile(&query).unwrap();
        let render = Features { query_order: false, ..all_features() };
        for stage in [Stage::Intersect, Stage::Shade] {
            let c = compose(stage, &render).unwrap();
            let declared = c.source.contains("> ray_order:") || c.source.contains("return ray_order[i]");
            assert!(c.bindings.iter().all(|b| b.name != "ray_order") && !declared, "{stage:?}");
        }
    }

    #[test]
    fn ray_query_backend_composes_the_query_and_no_bvh() {
        // Every kind under the ray-query backend: one query, the kinds' leaf tests for
        // candidate boxes and their finalize steps, no traversal and no node buffer.
        let f = Features { ray_query: true, ..all_features() };
        let c = compose(Stage::Intersect, &f).unwrap();
        assert!(c.source.starts_with("enable wgpu_f64;\nenable wgpu_ray_query;"), "{}", &c.source[..80]);
        assert!(c.source.contains("var tlas: acceleration_structure;") && c.source.contains("fn rq_trace("));
        assert!(!c.modules.iter().any(|m| m.starts_with("lib/bvh.wgsl") || m.starts_with("lib/cwbvh.wgsl")));
        assert!(!c.modules.iter().any(|m| m.contains("triangle_watertight") || m.contains("triangle_mt")));
        assert!(!c.modules.iter().any(|m| m == "lib/instance.wgsl"), "{:?}", c.modules);
        assert!(c.modules.iter().any(|m| m == "lib/instance_hit.wgsl"));
        assert!(c.source.contains("case RQ_SPHERES") && c.source.contains("case RQ_SHAPES"));
        assert!(c.bindings.iter().all(|b| !b.name.ends_with("_nodes") && !b.name.ends_with("cwnodes")));
        assert_eq!(c.bindings.iter().filter(|b| b.ty == ACCELERATION_STRUCTURE).count(), 1);
        // Planes stay our own test, after the query (ties go to the other surface).
        let (query, planes) = (c.source.find("if rq_trace(ray").unwrap(), c.source.find("if plane_all(ray").unwrap());
        assert!(query < planes && c.source.contains("fn plane_finalize"));
        compile(&c).unwrap();
        // Triangles alone: no sphere or shape candidates, no instance code.
        let tri = Features { triangles: Some(BvhShape { root: 0, depth: 5 }), ray_query: true, ..Default::default() };
        let c = compose(Stage::Intersect, &tri).unwrap();
        assert!(
            !c.source.contains("case RQ_SPHERES")
                && !c.source.contains("case RQ_SHAPES")
                && !c.source.contains("KIND_INST")
        );
        assert_eq!(
            c.bindings.iter().map(|b| b.name).collect::<Vec<_>>(),
            ["rays", "hits", "occluded", "tri_prims", "tlas"]
        );
        compile(&c).unwrap();
        // Planes alone need no structure at all; the compute backend has no query code.
        let planes = Features { planes: 1, ray_query: true, ..Default::default() };
        let c = compose(Stage::Intersect, &planes).unwrap();
        assert!(!c.source.contains("ray_query") && !c.bindings.iter().any(|b| b.name == "tlas"));
        let compute = compose(Stage::Intersect, &all_features()).unwrap();
        assert!(!compute.source.contains("ray_query") && !compute.source.contains("rq_trace"));
        // Other stages are the same under both backends.
        for stage in [Stage::Generate, Stage::Shade, Stage::Accumulate, Stage::Compact, Stage::Spawn] {
            assert_eq!(compose(stage, &f).unwrap().source, compose(stage, &all_features()).unwrap().source);
        }
    }

    /// Two implicit surfaces using every operation: one searched by intervals, one by
    /// Lipschitz-bounded steps.
    fn sample_implicits() -> Vec<ImplicitSurface> {
        let every = "max(sqrt(x^2 + z^2) - 1, abs(y) - 0.5) / (1 + z^2) - min(x, y^3, -z) + sin(x) * cos(y) \
                     + x^-3 + abs(x)^2.5 + pi";
        let expr = |t: &str| crate::scene::implicit::parse(t).unwrap();
        vec![
            ImplicitSurface { expr: expr(every), lo: [-1.0; 3], hi: [1.0; 3], lipschitz: None },
            ImplicitSurface {
                expr: expr("sqrt(x^2 + y^2 + z^2) - 1"),
                lo: [-2.0; 3],
                hi: [2.0; 3],
                lipschitz: Some(1.0),
            },
        ]
    }

    #[test]
    fn splits_are_powers_of_two_within_the_limit() {
        assert_eq!(Split::of(100, 48, 4800), None, "exactly the limit fits one binding");
        // 128 MiB of 48-byte triangles: 2^21 per part (96 MiB), 10^7 triangles in 5 parts.
        let s = Split::of(10_000_000, 48, 128 << 20).unwrap();
        assert_eq!((s.parts, s.shift), (5, 21));
        assert!((s.part_len() * 48) as u64 <= 128 << 20 && s.part_len() * 2 * 48 > 128 << 20);
        // An element larger than the limit still gets a part of its own.
        assert_eq!(Split::of(3, 100, 64), Some(Split { parts: 3, shift: 0 }));
    }

    #[test]
    fn split_arrays_bind_each_part_and_read_through_one_accessor() {
        let f = Features { splits: vec![("tri_prims", Split { parts: 3, shift: 4 })], ..all_features() };
        let c = compose(Stage::Intersect, &f).unwrap();
        let vars: Vec<String> = c.bindings.iter().filter(|b| b.name == "tri_prims").map(|b| b.var()).collect();
        assert_eq!(vars, ["tri_prims_0", "tri_prims_1", "tri_prims_2"]);
        assert!(c.source.contains("let part = i >> 4u;") && c.source.contains("let j = i & 15u;"));
        assert!(c.source.contains("fn tri_nodes_at(i: u32) -> BvhNode {\n    return tri_nodes[i];"), "unsplit");
        // Outside the accessors no kernel indexes a splittable array directly.
        for stage in [Stage::Intersect, Stage::Shade] {
            let plain = compose(stage, &all_features()).unwrap();
            for name in SPLITTABLE {
                let direct = format!("{name}[");
                for line in plain.source.lines().filter(|l| l.contains(&direct) && !l.trim_start().starts_with("//")) {
                    assert!(line.trim_start().starts_with("return "), "{name} indexed outside its accessor: {line}");
                }
            }
        }
    }

    #[test]
    fn every_shader_file_is_embedded() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
        let mut found = vec![];
        for sub in ["", "lib"] {
            for e in std::fs::read_dir(dir.join(sub)).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "wgsl") {
                    let name = p.strip_prefix(&dir).unwrap().to_string_lossy().into_owned();
                    found.push(name);
                }
            }
        }
        for name in &found {
            let on_disk = std::fs::read_to_string(dir.join(name)).unwrap();
            assert_eq!(source(name), Some(on_disk.as_str()), "{name} is not embedded or differs");
        }
        assert_eq!(found.len(), SOURCES.len());
    }

    /// Kinds in Features::while_while get lib/bvh_while.wgsl's loop, the others lib/bvh.wgsl's,
    /// each with the node step in place.
    #[test]
    fn while_while_is_composed_per_kind() {
        let f = all_features();
        let c = compose(Stage::Intersect, &f).unwrap();
        for (kind, file) in [("tri", "lib/bvh_while.wgsl"), ("shape", "lib/bvh_while.wgsl"), ("sphere", "lib/bvh.wgsl")]
        {
            assert!(c.modules.contains(&format!("{file}[{kind}]")), "{kind}: {:?}", c.modules);
            assert!(c.source.contains(&format!("let node = {kind}_nodes_at(word);")), "{kind}");
        }
        assert!(!c.source.contains("// NODE_STEP\n") && !c.source.contains("// LEAF_STEP\n"));
        assert!(!c.source.contains("KIND_nodes_at"));
        let plain = Features { while_while: vec![], ..all_features() };
        let c = compose(Stage::Intersect, &plain).unwrap();
        assert!(!c.modules.iter().any(|m| m.starts_with("lib/bvh_while.wgsl")));
        compile(&c).unwrap();
    }

    #[test]
    fn every_stage_validates_for_every_feature_mix() {
        let tri = Some(BvhShape { root: 0, depth: 5 });
        let mixes = [
            Features::default(),
            all_features(),
            Features { triangles: tri, ..Default::default() },
            Features { triangles: tri, moller_trumbore: true, ..Default::default() },
            Features { triangles: tri, tri_layout: BvhLayout::Cwbvh, device_f64: true, ..Default::default() },
            Features { triangles: tri, tri_layout: BvhLayout::Cwbvh, moller_trumbore: true, ..Default::default() },
            Features { tri_layout: BvhLayout::Cwbvh, f64: true, ..all_features() },
            Features {
                triangles: tri,
                moller_trumbore: true,
                spheres: tri,
                planes: 1,
                f64: true,
                ..Default::default()
            },
            Features {
                triangles: tri,
                instances: Some(InstanceShape { tlas: BvhShape { root: 0, depth: 5 }, blas_depth: 7 }),
                device_f64: true,
                ..Default::default()
            },
            Features {
                instances: Some(InstanceShape { tlas: BvhShape { root: 0, depth: 5 }, blas_depth: 7 }),
                ..Default::default()
            },
            Features {
                instances: Some(InstanceShape {
                    tlas: BvhShape { root: crate::layout::LEAF_BIT, depth: 0 },
                    blas_depth: 0,
                }),
                moller_trumbore: true,
                lights: 1,
                ..Default::default()
            },
            Features { spheres: tri, lights: 1, ..Default::default() },
            Features { planes: 1, lights: 2, ..Default::default() },
            Features {
                planes: 1,
                lights: 2,
                shading: ShadingFeatures { lit: true, ..Default::default() },
                ..Default::default()
            },
            Features {
                planes: 1,
                shading: ShadingFeatures { glass: true, ..Default::default() },
                ..Default::default()
            },
        ];
        // Each shape kind alone, in a single-leaf BVH.
        let shape_mixes = SHAPE_KINDS.iter().map(|k| Features {
            shapes: Some(BvhShape { root: crate::layout::LEAF_BIT, depth: 0 }),
            shape_kinds: 1 << k.kind,
            implicits: if k.kind == crate::layout::SHAPE_IMPLICIT { sample_implicits() } else { vec![] },
            ..Default::default()
        });
        // CSG over spheres alone (no torus module).
        let csg = Features {
            shapes: Some(BvhShape { root: crate::layout::LEAF_BIT, depth: 0 }),
            shape_kinds: (1 << crate::layout::SHAPE_SPHERE) | (1 << crate::layout::SHAPE_CSG),
            csg_stack: 2,
            ..Default::default()
        };
        let mixes: Vec<Features> = mixes.into_iter().chain(shape_mixes).chain([csg]).collect();
        for f in &mixes {
            for stage in ALL_STAGES {
                let c = compose(stage, f).unwrap();
                compile(&c).unwrap_or_else(|e| panic!("{stage:?} with {f:?}: {e}"));
            }
        }
    }

    const ALL_STAGES: [Stage; 7] = [
        Stage::Generate,
        Stage::Intersect,
        Stage::Shade,
        Stage::Accumulate,
        Stage::Compact,
        Stage::Spawn,
        Stage::Adaptive,
    ];

    #[test]
    fn adaptive_generation_is_generate_wgsl_for_the_active_pixels() {
        let c = compose(Stage::Adaptive, &Features::default()).unwrap();
        let start = c.source.find("fn generate_active(").expect("the entry");
        let body = &c.source[start..start + c.source[start..].find("\n}\n").expect("its end")];
        assert!(body.contains("let local_pixel = active_pixels[params.offset + i / params.depth];"), "{body}");
        assert!(!body.contains("tile_first") && !body.contains("params.sample, 0u"), "{body}");
        assert!(!c.source.contains("fn generate("));
        // The uniform path composes none of it.
        for stage in ALL_STAGES.iter().filter(|s| **s != Stage::Adaptive) {
            let c = compose(*stage, &Features::default()).unwrap();
            assert!(!c.modules.iter().any(|m| m.contains("adaptive") || m.contains("[active]")), "{stage:?}");
        }
    }

    #[test]
    fn no_glass_no_refraction_code() {
        let mut f = all_features();
        let with = compose(Stage::Shade, &f).unwrap();
        assert!(with.modules.iter().any(|m| m == "lib/glass.wgsl"));
        assert!(with.source.contains("fn fresnel_dielectric"));
        f.shading.glass = false;
        f.shading.phong = false;
        let without = compose(Stage::Shade, &f).unwrap();
        assert!(
            !without.modules.iter().any(|m| m == "lib/glass.wgsl" || m == "lib/phong.wgsl"),
            "{:?}",
            without.modules
        );
        assert!(!without.source.contains("fn fresnel_dielectric") && !without.source.contains("fn phong_specular(m: Material, n: vec3<f32>, d: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {\n    let r"));
    }

    #[test]
    fn absent_kinds_bring_no_code_and_no_buffers() {
        let f = Features { spheres: Some(BvhShape { root: 0, depth: 3 }), lights: 1, ..Default::default() };
        let c = compose(Stage::Intersect, &f).unwrap();
        assert!(c.modules.iter().any(|m| m == "lib/sphere.wgsl"));
        assert!(!c.modules.iter().any(|m| m.contains("triangle") || m.contains("plane")), "{:?}", c.modules);
        assert!(!c.source.contains("tri_prims") && !c.source.contains("fn tri_leaf"));
        assert!(c.bindings.iter().all(|b| !b.name.starts_with("tri_") && !b.name.starts_with("plane_")));
        let all = compose(Stage::Intersect, &all_features()).unwrap();
        assert!(all.modules.iter().any(|m| m == "lib/triangle.wgsl"));
        assert!(all.modules.iter().any(|m| m == "lib/plane.wgsl"));
    }

    #[test]
    fn instances_bring_their_code_and_buffers_only_when_present() {
        // A scene with plain meshes and no instances: no two-level BVH at all.
        let mut f = all_features();
        f.instances = None;
        for stage in ALL_STAGES {
            let c = compose(stage, &f).unwrap();
            assert!(!c.modules.iter().any(|m| m.contains("instance") || m.contains("[blas]") || m.contains("[inst]")));
            assert!(!c.source.contains("KIND_INST") && !c.source.contains("blas_") && !c.source.contains("inst_"));
            assert!(c.bindings.iter().all(|b| !b.name.starts_with("inst_") && !b.name.starts_with("blas_")));
        }
        // With instances: the TLAS and BLAS traversals, the BLAS triangle test, four buffers.
        let with = compose(Stage::Intersect, &all_features()).unwrap();
        for m in ["lib/instance.wgsl", "lib/bvh.wgsl[inst]", "lib/bvh.wgsl[blas]", "lib/triangle_watertight.wgsl[blas]"]
        {
            assert!(with.modules.iter().any(|n| n == m), "{m} missing from {:?}", with.modules);
        }
        let names: Vec<_> =
            with.bindings.iter().map(|b| b.name).filter(|n| n.starts_with("inst_") || n.starts_with("blas_")).collect();
        assert_eq!(names, ["inst_nodes", "inst_prims", "blas_nodes", "blas_prims"]);
        assert!(with.source.contains("const STACK_SIZE: u32 = 14u;"), "the deeper BLAS sets the stack");
        // Instances alone, Moller-Trumbore: no world-space triangle code or buffers.
        let alone = Features {
            instances: Some(InstanceShape { tlas: BvhShape { root: 0, depth: 3 }, blas_depth: 5 }),
            moller_trumbore: true,
            ..Default::default()
        };
        let c = compose(Stage::Intersect, &alone).unwrap();
        assert!(c.modules.iter().any(|m| m == "lib/triangle_mt.wgsl[blas]"), "{:?}", c.modules);
        assert!(!c.modules.iter().any(|m| m == "lib/triangle.wgsl" || m == "lib/bvh.wgsl[tri]"));
        assert!(c.bindings.iter().all(|b| !b.name.starts_with("tri_")));
        // Other stages are untouched by instancing.
        for stage in [Stage::Generate, Stage::Shade, Stage::Accumulate, Stage::Compact] {
            assert_eq!(
                compose(stage, &alone).unwrap().bindings,
                compose(stage, &Features::default()).unwrap().bindings
            );
        }
    }

    #[test]
    fn bvh_layout_brings_only_its_traversal_and_buffer() {
        let tri = Some(BvhShape { root: 0, depth: 5 });
        let bvh2 = compose(Stage::Intersect, &Features { triangles: tri, ..Default::default() }).unwrap();
        assert!(bvh2.modules.iter().any(|m| m == "lib/bvh.wgsl[tri]"));
        assert!(
            !bvh2.source.contains("_cw_") && !bvh2.source.contains("traverse_tri_cw"),
            "no CWBVH code in a BVH2 scene"
        );
        assert!(!bvh2.source.contains("tri_cwnodes") && !bvh2.source.contains("CW_STACK_SIZE"));
        let f = Features { triangles: tri, tri_layout: BvhLayout::Cwbvh, ..Default::default() };
        let cw = compose(Stage::Intersect, &f).unwrap();
        assert!(cw.modules.iter().any(|m| m == "lib/cwbvh.wgsl[tri]"), "{:?}", cw.modules);
        assert!(!cw.modules.iter().any(|m| m == "lib/bvh.wgsl[tri]"));
        assert!(cw.source.contains("const CW_STACK_SIZE: u32 = 5u;") && cw.source.contains("traverse_tri_cw(ray"));
        assert!(!cw.source.contains("tri_ROOT") && !cw.source.contains("tri_nodes"));
        let names: Vec<_> = cw.bindings.iter().map(|b| b.name).filter(|n| n.starts_with("tri_")).collect();
        assert_eq!(names, ["tri_cwnodes", "tri_prims"]);
        // Spheres keep their BVH2 beside a CWBVH of triangles.
        let both = compose(Stage::Intersect, &Features { spheres: tri, ..f }).unwrap();
        assert!(both.modules.iter().any(|m| m == "lib/bvh.wgsl[sphere]"));
        assert!(both.source.contains("const STACK_SIZE: u32 = 5u;"));
        compile(&both).unwrap();
    }

    #[test]
    fn precision_and_the_wide_arithmetic_compose_f64_only_where_asked() {
        let tri = Some(BvhShape { root: 0, depth: 5 });
        let plain = Features { triangles: tri, ..Default::default() };
        let source = |f: &Features| compose(Stage::Intersect, f).unwrap().source;
        // A device without shaderFloat64: no f64 anywhere, the fallback off, `wide` is f32.
        let s = source(&plain);
        assert!(
            !s.contains("enable wgpu_f64") && !s.contains("f64(") && !s.contains("= f64;"),
            "no f64 without the device feature"
        );
        assert!(s.contains("const EDGE_FALLBACK: bool = false;") && s.contains("alias real = f32;"));
        assert!(s.contains("alias wide = f32;"));
        // With it: the f32 test redoes exactly-zero edge functions in f64 (`wide`).
        let s = source(&Features { device_f64: true, ..plain.clone() });
        assert!(s.starts_with("enable wgpu_f64;") && s.contains("const EDGE_FALLBACK: bool = true;"));
        assert!(s.contains("let u = wide(cx) * wide(by) - wide(cy) * wide(bx);") && s.contains("alias real = f32;"));
        assert!(s.contains("alias wide = f64;"));
        // Moller-Trumbore has no edge functions; the f64 mode needs no fallback.
        let s = source(&Features { device_f64: true, moller_trumbore: true, ..plain.clone() });
        assert!(s.contains("const EDGE_FALLBACK: bool = false;") && s.contains("alias wide = f64;"));
        let s = source(&Features { device_f64: true, f64: true, ..plain.clone() });
        assert!(s.contains("alias real = f64;") && s.contains("const EDGE_FALLBACK: bool = false;"));
        // Planes and spheres use `wide` where the device has f64.
        let spheres = Features { spheres: tri, planes: 1, device_f64: true, ..Default::default() };
        let s = source(&spheres);
        assert!(s.contains("alias wide = f64;") && s.contains("vec3<wide>(p.point) - vec3<wide>(ray.origin)"));
        compile(&compose(Stage::Intersect, &spheres).unwrap()).unwrap();
    }

    #[test]
    fn ray_origin_strategy_picks_its_spawn_module() {
        let mut f = all_features();
        for stage in [Stage::Shade, Stage::Spawn, Stage::Intersect] {
            f.ray_origin = RayOrigin::Epsilon(0.5);
            let eps = compose(stage, &f).unwrap();
            assert!(eps.modules.iter().any(|m| m == "lib/spawn_epsilon.wgsl"), "{stage:?}: {:?}", eps.modules);
            assert!(eps.source.contains("const RAY_EPSILON: f32 = 0.5;"));
            f.ray_origin = RayOrigin::ErrorBounds;
            let eb = compose(stage, &f).unwrap();
            assert!(eb.modules.iter().any(|m| m == "lib/spawn_error_bounds.wgsl"), "{stage:?}");
            assert!(!eb.modules.iter().any(|m| m == "lib/spawn_epsilon.wgsl") && !eb.source.contains("RAY_EPSILON"));
        }
        // Without glass shadows the intersect stage spawns nothing.
        f.shading.transmit_shadows = false;
        assert!(!compose(Stage::Intersect, &f).unwrap().modules.iter().any(|m| m.starts_with("lib/spawn_")));
    }

    #[test]
    fn no_csg_no_csg_code() {
        let mut f = all_features();
        let with = compose(Stage::Intersect, &f).unwrap();
        assert!(with.modules.iter().any(|m| m == "lib/csg.wgsl") && with.source.contains("fn csg_combine"));
        assert!(with.modules.iter().any(|m| m == "lib/csg_torus.wgsl"));
        f.shape_kinds &= !(1 << crate::layout::SHAPE_CSG);
        f.csg_stack = 0;
        let without = compose(Stage::Intersect, &f).unwrap();
        assert!(!without.modules.iter().any(|m| m.contains("csg")), "{:?}", without.modules);
        let at = without.source.find("csg_").map(|i| &without.source[i.saturating_sub(80)..i + 40]);
        assert!(at.is_none() && !without.source.contains("case SHAPE_CSG"), "{at:?}");
    }

    #[test]
    fn implicit_surfaces_bring_their_code_only_when_present() {
        let mut f = all_features();
        let with = compose(Stage::Intersect, &f).unwrap();
        for m in
            ["lib/implicit.wgsl", "lib/implicit_interval.wgsl[implicit_0]", "lib/implicit_lipschitz.wgsl[implicit_1]"]
        {
            assert!(with.modules.iter().any(|n| n == m), "{m} missing from {:?}", with.modules);
        }
        assert!(with.source.contains("fn implicit_1_value(") && with.source.contains("case SHAPE_IMPLICIT"));
        f.shape_kinds &= !(1 << crate::layout::SHAPE_IMPLICIT);
        f.implicits.clear();
        let without = compose(Stage::Intersect, &f).unwrap();
        assert!(!without.modules.iter().any(|m| m.contains("implicit")), "{:?}", without.modules);
        assert!(!without.source.contains("implicit_") && !without.source.contains("fn iv_"));
        // Only the scene's own functions: one surface, one root finder.
        let one = Features {
            shapes: Some(BvhShape { root: crate::layout::LEAF_BIT, depth: 0 }),
            shape_kinds: 1 << crate::layout::SHAPE_IMPLICIT,
            implicits: sample_implicits()[1..].to_vec(),
            ..Default::default()
        };
        let c = compose(Stage::Intersect, &one).unwrap();
        assert!(c.source.contains("fn implicit_0_value(") && !c.source.contains("implicit_1"));
        assert!(!c.modules.iter().any(|m| m.starts_with("lib/implicit_interval.wgsl")), "{:?}", c.modules);
        compile(&c).unwrap();
    }

    #[test]
    fn errors_name_the_module_and_line() {
        let mut c = compose(Stage::Generate, &Features::default()).unwrap();
        let (start, _) = c.line_map.iter().find(|(_, n)| n == "generate.wgsl").unwrap().clone();
        // Break the entry file's fourth line.
        let mut lines: Vec<String> = c.source.lines().map(String::from).collect();
        lines[start - 1 + 3] = "this is not wgsl;".into();
        c.source = lines.join("\n");
        let e = compile(&c).unwrap_err().to_string();
        assert!(e.contains("shaders/generate.wgsl:4"), "{e}");
    }

    #[test]
    fn array_initializers_are_dropped() {
        let c = compose(Stage::Intersect, &all_features()).unwrap();
        let words = compile(&c).unwrap();
        // Every local array variable (the BVH stacks) is left without an initializer.
        let mut i = 5;
        let (mut plain, mut initialised) = (0, 0);
        while i < words.len() {
            let (count, op) = ((words[i] >> 16) as usize, words[i] & 0xffff);
            if op == 59 && words[i + 3] == 7 {
                if count == 4 {
                    plain += 1
                } else {
                    initialised += 1
                }
            }
            i += count;
        }
        assert!(plain >= 2, "two traversal stacks without initializer, found {plain}");
        assert!(initialised > 0, "other locals keep theirs");
        assert_eq!(i, words.len(), "instruction stream stays well formed");
    }
}
