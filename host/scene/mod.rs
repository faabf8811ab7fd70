//! The scene: what the file format describes, validated and in world space.
//!
//! This module knows nothing of Vulkan or of the BVH; it produces plain data that the
//! `bvh` and `render` modules turn into GPU buffers. Parsing and validation of the TOML
//! file live in [`file`]; the built-in default scene in [`default_scene`].

/// `Display` and `FromStr` for a setting's enum, each variant spelled as the scene file and
/// the command line write it; `FromStr`'s error lists the spellings ("expected f32 or f64").
macro_rules! spelled {
    ($ty:ident { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(match self {
                    $($ty::$variant => $name,)+
                })
            }
        }

        impl std::str::FromStr for $ty {
            type Err = String;

            fn from_str(s: &str) -> Result<$ty, String> {
                match s {
                    $($name => Ok($ty::$variant),)+
                    _ => {
                        let names = [$($name),+];
                        let (last, rest) = names.split_last().expect("at least one spelling");
                        Err(format!("expected {} or {last}, got \"{s}\"", rest.join(", ")))
                    }
                }
            }
        }
    };
}

mod csg;
pub mod default_scene;
pub mod file;
mod geometry;
pub mod gltf;
pub mod implicit;
mod ply;
mod shading;
mod syntax;

use glam::{DAffine3, DVec3, Vec3};
use std::path::PathBuf;

pub use default_scene::default_scene;
pub use file::{is_gltf, load_mesh_file, load_scene, load_scene_with_notes, parse_scene};
pub use gltf::{GltfOptions, Notes};
pub use shading::{
    check_max_spp, check_target_error, check_workgroup_size, parse_target_error, parse_workgroup_size,
    DEFAULT_WORKGROUP_SIZE, MAX_RAY_DEPTH, MAX_WORKGROUP_SIZE,
};

/// A pinhole camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub eye: Vec3,
    pub look_at: Vec3,
    pub up: Vec3,
    pub vfov_degrees: f32, // vertical field of view, degrees, in (0, 180)
    pub width: u32,        // image width in pixels
    pub height: u32,       // image height in pixels
    pub jitter: bool,      // jitter samples inside the pixel (false: pixel centres)
}

/// A key of the scene's camera path (`[[camera_key]]`): at frame `frame` the camera
/// stands at `eye`, looks at `look_at` and has the vertical field of view `vfov_degrees`;
/// between keys each is linear in the frame number (`Scene::camera_at_frame`).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraKey {
    pub frame: u32,
    pub eye: Vec3,
    pub look_at: Vec3,
    pub vfov_degrees: f32,
}

/// A light. `intensity` is radiant intensity in W/sr for point and spot lights, and
/// irradiance in W/m^2 (on a surface facing the light) for directional lights.
#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    pub kind: LightKind,
    pub intensity: Vec3, // per RGB channel
}

#[derive(Clone, Debug, PartialEq)]
pub enum LightKind {
    /// Inverse-square falloff from `position`.
    Point { position: Vec3 },
    /// Parallel light travelling along `direction` (unit), from infinitely far away.
    Directional { direction: Vec3 },
    /// A point light restricted to a cone around `direction` (unit): full intensity within
    /// `inner_degrees` of the axis, none beyond `outer_degrees`, smoothstep between.
    Spot { position: Vec3, direction: Vec3, inner_degrees: f32, outer_degrees: f32 },
}

impl Light {
    pub fn point(position: Vec3, intensity: Vec3) -> Light {
        Light { kind: LightKind::Point { position }, intensity }
    }
}

/// A material in Whitted's model: the sum of Lambertian diffuse, classic Phong specular
/// and ambient terms lit by the lights, plus a perfect mirror term, plus (for glass) a
/// smooth dielectric interface. Any mix is allowed; the weights are not normalised (the
/// Phong terms do not conserve energy, as in the classic model).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    pub albedo: Vec3,   // Lambertian reflectance: BRDF albedo / pi
    pub ambient: Vec3,  // Phong ambient coefficient, times the scene's ambient radiance
    pub specular: Vec3, // Phong specular coefficient ks: ks (R.V)^n E
    pub exponent: f32,  // Phong exponent n
    pub mirror: Vec3,   // perfect mirror reflectance
    pub glass: Option<Glass>,
    pub checker: Option<Checker>, // a checkerboard replacing `albedo` in alternate squares
    pub texture: Option<u32>,     // an image (Scene::textures) multiplying the albedo, by (u, v)
}

impl Material {
    /// A Lambertian material.
    pub fn diffuse(name: &str, albedo: Vec3) -> Material {
        Material {
            name: name.into(),
            albedo,
            ambient: Vec3::ZERO,
            specular: Vec3::ZERO,
            exponent: 32.0,
            mirror: Vec3::ZERO,
            glass: None,
            checker: None,
            texture: None,
        }
    }

    /// Whether shading this material sends shadow rays (Whitted: not for pure mirrors and glass).
    pub fn is_lit(&self) -> bool {
        self.albedo != Vec3::ZERO || self.specular != Vec3::ZERO || self.checker.is_some() || self.texture.is_some()
    }
}

/// A smooth dielectric: exact Fresnel reflection and refraction, with the other side of
/// each interface taken to be vacuum (IOR 1).
#[derive(Clone, Debug, PartialEq)]
pub struct Glass {
    pub ior: f32,         // index of refraction, > 0
    pub absorption: Vec3, // Beer-Lambert coefficient per unit length inside (0: clear)
}

/// Where a checkerboard's squares are measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TextureSpace {
    World, // squares of side 1/scale in world coordinates (a 3-D checker)
    Uv,    // squares of side 1/scale in the surface's (u, v)
}

#[derive(Clone, Debug, PartialEq)]
pub struct Checker {
    pub color: Vec3, // the second colour; the first is the material's albedo
    pub scale: f32,  // squares per unit
    pub space: TextureSpace,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Sphere {
    pub center: Vec3,
    pub radius: f32,
    pub material: u32, // index into Scene::materials
}

/// An infinite plane through `point` with unit normal `normal`.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    pub point: Vec3,
    pub normal: Vec3,
    pub material: u32,
}

/// An indexed triangle mesh in world space (inline triangles and OBJ files both end here).
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    pub name: String,           // file name or "triangles" for inline data, for messages
    pub positions: Vec<Vec3>,   // vertex positions
    pub indices: Vec<[u32; 3]>, // triangles, counter-clockwise seen from the front
    pub material: u32,
    pub source: Option<PathBuf>, // the OBJ file it came from, if any
    pub uvs: Vec<[f32; 2]>,      // texture coordinates per vertex, or empty
}

impl Mesh {
    /// A mesh without texture coordinates.
    pub fn new(name: &str, positions: Vec<Vec3>, indices: Vec<[u32; 3]>, material: u32) -> Mesh {
        Mesh { name: name.into(), positions, indices, material, source: None, uvs: Vec::new() }
    }
}

/// An image texture, decoded to linear RGBA (8-bit PNG files are sRGB-decoded; EXR files
/// are linear already). Rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub path: PathBuf,
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[f32; 4]>,
}

/// A placement of a shared mesh (`Scene::instance_meshes`): the mesh stays in its own
/// object space, stored once however many instances use it, and `transform` (object to
/// world, M) places this copy. The renderer traces it through a two-level BVH: a top
/// level over the instances' world bounds, and one bottom level per distinct mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    pub mesh: u32,           // index into Scene::instance_meshes
    pub transform: DAffine3, // object to world; invertible (the scene file checks)
    pub material: u32,
}

/// Radiance of rays that escape the scene.
#[derive(Clone, Debug, PartialEq)]
pub enum Background {
    Constant(Vec3),
    /// Linear in the direction's y: `bottom` straight down, `top` straight up.
    Gradient {
        top: Vec3,
        bottom: Vec3,
    },
    /// An equirectangular image (`Scene::textures[texture]`) times `scale`: +y is up, the
    /// image's centre looks along -z.
    Environment {
        texture: u32,
        scale: f32,
    },
}

/// An analytic shape, defined in its own object space and placed in the world by
/// `transform` (object to world, M). The renderer intersects it in object space with
/// M^-1 applied to the ray (the direction not normalised, so t is the same in both spaces).
#[derive(Clone, Debug, PartialEq)]
pub struct Shape {
    pub kind: ShapeKind,
    pub transform: DAffine3, // object to world; invertible (the scene file checks)
    pub material: u32,
}

/// The canonical shapes, in object space (see docs/scene-format.md).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShapeKind {
    /// The unit sphere |p| = 1 (a `[[sphere]]` that has a transform).
    Sphere,
    /// The unit disk: y = 0, x^2 + z^2 <= 1, normal +y.
    Disk,
    /// The box [-1, 1]^3.
    Box,
    /// The lecture's cylinder: x^2 + z^2 = 1 for -1 <= y <= 1, closed by caps at y = +-1.
    Cylinder,
    /// A cone with its apex at (0, 1, 0) and base radius 1 at y = -1, x^2 + z^2 =
    /// ((1 - y) / 2)^2 for -1 <= y <= 1, closed by a cap at y = -1.
    Cone,
    /// A ring torus around the y axis: the circle of radius `major_radius` in the y = 0
    /// plane, swept by a circle of radius `minor_radius` (0 < minor < major).
    Torus { major_radius: f32, minor_radius: f32 },
}

impl ShapeKind {
    /// The object-space bounding box (lo, hi).
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        match *self {
            ShapeKind::Disk => ([-1.0, 0.0, -1.0], [1.0, 0.0, 1.0]),
            ShapeKind::Torus { major_radius, minor_radius } => {
                let (big, small) = ((major_radius + minor_radius) as f64, minor_radius as f64);
                ([-big, -small, -big], [big, small, big])
            }
            _ => ([-1.0; 3], [1.0; 3]),
        }
    }
}

/// The box (lo, hi) moved by `m`: the bounds of its eight corners' images.
pub fn transformed_bounds(m: &DAffine3, lo: DVec3, hi: DVec3) -> (DVec3, DVec3) {
    (0..8).fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(wlo, whi), corner| {
        let c = DVec3::select(glam::BVec3::new(corner & 1 != 0, corner & 2 != 0, corner & 4 != 0), hi, lo);
        let w = m.transform_point3(c);
        (wlo.min(w), whi.max(w))
    })
}

/// The most ray-interval spans the GPU keeps per CSG node (per ray). A tree whose
/// worst case needs more (see [`CsgNode::max_spans`]) is an error at scene load.
pub const CSG_MAX_SPANS: u32 = 8;

/// A set operation of a CSG node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CsgOp {
    Union,
    Intersection,
    /// left minus right
    Difference,
}

/// A CSG tree: closed analytic shapes (sphere, box, cylinder, cone, torus; each with its
/// object-to-world transform, the tree's own transforms already folded in) combined by
/// set operations.
#[derive(Clone, Debug, PartialEq)]
pub enum CsgNode {
    Shape { kind: ShapeKind, transform: DAffine3 },
    Op { op: CsgOp, left: Box<CsgNode>, right: Box<CsgNode> },
}

impl CsgNode {
    /// The most disjoint spans a line can meet in this node: 1 for a convex primitive,
    /// 2 for a torus; a union of a and b spans has at most a + b, an intersection
    /// a + b - 1, a difference a + b (the b + 1 gaps of the right cut the left's a).
    pub fn max_spans(&self) -> u32 {
        match self {
            CsgNode::Shape { kind: ShapeKind::Torus { .. }, .. } => 2,
            CsgNode::Shape { .. } => 1,
            CsgNode::Op { op, left, right } => {
                let (a, b) = (left.max_spans(), right.max_spans());
                match op {
                    CsgOp::Union | CsgOp::Difference => a + b,
                    CsgOp::Intersection => a + b - 1,
                }
            }
        }
    }

    /// The span lists the GPU's postfix evaluation holds at once (its stack depth).
    pub fn stack_depth(&self) -> u32 {
        match self {
            CsgNode::Shape { .. } => 1,
            CsgNode::Op { left, right, .. } => left.stack_depth().max(right.stack_depth() + 1),
        }
    }
}

/// A CSG object: one tree, one material.
#[derive(Clone, Debug, PartialEq)]
pub struct Csg {
    pub root: CsgNode,
    pub material: u32,
}

/// One ball of a blobby object: the field w (1 - r^2 / R^2)^3 within its radius of
/// influence R of `center`, 0 beyond.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    pub center: Vec3,
    pub radius: f32, // R, the radius of influence, > 0
    pub weight: f32, // w, non-zero (negative weights carve)
}

/// A blobby object (metaballs): the surface where the summed field of its balls equals
/// `threshold` (> 0; inside: above it), in object space, placed by `transform`.
#[derive(Clone, Debug, PartialEq)]
pub struct Blob {
    pub balls: Vec<Ball>,
    pub threshold: f32,
    pub transform: DAffine3, // object to world
    pub material: u32,
}

/// A bound on the field's rate of change: |grad F| <= L everywhere, L = sum of
/// |w| * 96 / (25 sqrt 5) / R over the balls. For one ball f(r) = w (1 - x^2)^3 with
/// x = r / R, |df/dr| = 6 |w| x (1 - x^2)^2 / R, largest at x = 1 / sqrt 5 where it is
/// |w| 96 / (25 sqrt 5) / R (about 1.717 |w| / R); the gradient of a sum is at most
/// the sum of the bounds.
pub fn blob_lipschitz(balls: &[Ball]) -> f64 {
    let k = 96.0 / (25.0 * 5f64.sqrt());
    balls.iter().map(|b| (b.weight as f64).abs() * k / b.radius as f64).sum()
}

/// An implicit surface: f(p) = 0 for object-space points p in the box `bounds` (its
/// faces are not part of the surface), inside where f < 0, placed by `transform`. The
/// renderer finds the first root along a ray by interval subdivision (or, given
/// `lipschitz`, by steps of |f| / L); normals are grad f, pointing to f > 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Implicit {
    pub expr: implicit::Expr,
    pub text: String,           // the expression as written in the scene file
    pub bounds: (Vec3, Vec3),   // object-space box (lo, hi), lo < hi in every component
    pub lipschitz: Option<f32>, // a bound L >= |grad f| inside the box, if the user gives one
    pub transform: DAffine3,    // object to world
    pub material: u32,
}

/// Render settings a scene may carry; the command line overrides them.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub spp: u32,               // jittered samples per pixel
    pub seed: u32,              // RNG seed
    pub background: Background, // radiance of rays that escape
    pub ambient: Vec3,          // ambient radiance for the Phong ambient term
    pub max_depth: u32,         // mirror and glass bounces followed (0: camera rays only)
    pub min_weight: f32,        // secondary rays whose weight falls below this are dropped
    pub glass_shadows: GlassShadows,
    pub triangle_test: TriangleTest,
    pub ray_origin: RayOrigin, // how spawned rays avoid the surface they leave
    pub precision: Precision,  // arithmetic of the ray-primitive tests
    pub bvh_layout: BvhLayout, // node layout of the triangles' BVH
    pub backend: Backend,      // who traverses: raywave's kernels or the driver's ray queries
    pub workgroup_size: u32,   // threads per workgroup of every kernel (a power of two)
    pub sampling: Sampling,    // the same spp everywhere, or more where the image needs them
    pub target_error: f32,     // adaptive: a pixel stops when its estimated error is at most this
    pub max_spp: u32,          // adaptive: samples a pixel gets at most (spp is the first pass)
}

/// How samples are spread over the pixels: `spp` everywhere (`uniform`), or a first pass
/// of `spp` and rounds adding samples to the pixels whose estimated error is above
/// `target_error`, up to `max_spp` (`adaptive`, host/render/wavefront.rs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Sampling {
    #[default]
    Uniform,
    Adaptive,
}

spelled!(Sampling { Uniform => "uniform", Adaptive => "adaptive" });

/// The default target error of adaptive sampling (tone-mapped contrast over sqrt(n)).
pub const DEFAULT_TARGET_ERROR: f32 = 0.05;
/// The default most samples a pixel gets under adaptive sampling.
pub const DEFAULT_MAX_SPP: u32 = 64;

/// The floating-point precision of the ray-primitive tests (triangles, spheres, planes):
/// `f32`, or `f64` on devices with shaderFloat64 (a device without it is an error, never
/// a silent fallback). Hits, rays and the BVH stay f32 in both. Written `f32` / `f64`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Precision {
    #[default]
    F32,
    F64,
}

spelled!(Precision { F32 => "f32", F64 => "f64" });

/// The layout of the triangles' BVH: obvhs's binary BVH flattened two children per node
/// (lib/bvh.wgsl), or its compressed 8-wide BVH (host/bvh/cwbvh.rs, lib/cwbvh.wgsl).
/// Spheres, shapes and instances keep the binary BVH. Written `bvh2` / `cwbvh`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum BvhLayout {
    #[default]
    Bvh2,
    Cwbvh,
}

spelled!(BvhLayout { Bvh2 => "bvh2", Cwbvh => "cwbvh" });

/// Who finds the hits: raywave's own BVH traversal in the intersect kernel (`compute`, any
/// Vulkan 1.3 device), or the driver's acceleration structures through VK_KHR_ray_query
/// (`ray-query`: triangles as the driver's triangles, every other kind as boxes whose
/// candidates raywave's own tests intersect; see docs/ray_query.md). Written
/// `compute` / `ray-query`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Backend {
    #[default]
    Compute,
    RayQuery,
}

spelled!(Backend { Compute => "compute", RayQuery => "ray-query" });

/// How rays spawned at a hit point (shadow, mirror and glass rays) avoid re-hitting the
/// surface they leave. Written as `error-bounds`, `epsilon` or `epsilon=VALUE`
/// (`Display` and `FromStr` round-trip), in the scene file as `ray_origin = "error-bounds"`,
/// `"epsilon"` or `{ epsilon = VALUE }`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum RayOrigin {
    /// Every intersection bounds its hit point's floating-point error (pbrt 4th ed. 6.8);
    /// rays start outside that bound along the normal, rounded one float further away,
    /// with tmin 0. Robust at every scale.
    #[default]
    ErrorBounds,
    /// The classic remedy, for comparison: the origin is the hit point itself and hits
    /// nearer than this distance (world units) are ignored (tmin = epsilon / |dir|);
    /// shadow rays stop the same distance short of the light.
    Epsilon(f32),
}

/// The distance `RayOrigin::Epsilon` ignores when no value is given.
pub const DEFAULT_RAY_EPSILON: f32 = 1e-4;

impl std::fmt::Display for RayOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            RayOrigin::ErrorBounds => f.write_str("error-bounds"),
            RayOrigin::Epsilon(e) => write!(f, "epsilon={e:e}"),
        }
    }
}

impl std::str::FromStr for RayOrigin {
    type Err = String;

    fn from_str(s: &str) -> Result<RayOrigin, String> {
        let bad = || format!("expected error-bounds, epsilon or epsilon=VALUE (a number > 0), got \"{s}\"");
        match s.split_once('=') {
            None if s == "error-bounds" => Ok(RayOrigin::ErrorBounds),
            None if s == "epsilon" => Ok(RayOrigin::Epsilon(DEFAULT_RAY_EPSILON)),
            Some(("epsilon", v)) => match v.trim().parse::<f32>() {
                Ok(e) if e > 0.0 && e.is_finite() => Ok(RayOrigin::Epsilon(e)),
                _ => Err(bad()),
            },
            _ => Err(bad()),
        }
    }
}

/// The ray-triangle intersection test.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TriangleTest {
    /// Woop, Benthin and Wald (2013): no ray slips between the triangles of a closed mesh.
    #[default]
    Watertight,
    /// Moller and Trumbore (1997): a little faster, but rays through shared edges can miss.
    MollerTrumbore,
}

spelled!(TriangleTest { Watertight => "watertight", MollerTrumbore => "moller-trumbore" });

/// How glass shadows light.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GlassShadows {
    /// Whitted's model: glass blocks shadow rays like any surface.
    #[default]
    Opaque,
    /// Non-physical: shadow rays pass straight through glass, weighted by 1 - F at each
    /// surface and by its absorption (light is not refracted on its way).
    Transmit,
}

spelled!(GlassShadows { Opaque => "opaque", Transmit => "transmit" });

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            spp: 1,
            seed: 0,
            background: Background::Constant(Vec3::ZERO),
            ambient: Vec3::ZERO,
            max_depth: 5,
            min_weight: 1e-4,
            glass_shadows: GlassShadows::Opaque,
            triangle_test: TriangleTest::Watertight,
            ray_origin: RayOrigin::ErrorBounds,
            precision: Precision::F32,
            bvh_layout: BvhLayout::Bvh2,
            backend: Backend::Compute,
            workgroup_size: DEFAULT_WORKGROUP_SIZE,
            sampling: Sampling::Uniform,
            target_error: DEFAULT_TARGET_ERROR,
            max_spp: DEFAULT_MAX_SPP,
        }
    }
}

/// A whole scene. Object ids are assigned in the order spheres, planes, meshes, shapes, CSG objects, blobs,
/// instances (after the blobs), implicit surfaces (after the instances):
/// sphere i has id i, plane j has id spheres.len() + j, mesh k has id spheres.len() +
/// planes.len() + k, shape l has id spheres.len() + planes.len() + meshes.len() + l (see
/// [`Scene::object_id`]). The scene file fills `shapes` with transformed spheres, then
/// disks, boxes, cylinders, cones and tori, each kind in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub camera: Camera,
    pub lights: Vec<Light>,
    pub materials: Vec<Material>,
    pub spheres: Vec<Sphere>,
    pub planes: Vec<Plane>,
    pub meshes: Vec<Mesh>,
    pub textures: Vec<Texture>, // images that materials and the background refer to
    pub shapes: Vec<Shape>,
    pub csgs: Vec<Csg>,   // CSG objects, ids after the shapes
    pub blobs: Vec<Blob>, // blobby objects, ids after the CSG objects
    /// Meshes in object space that instances refer to (their `material` is unused: each
    /// instance has its own). Empty in a scene without instances.
    pub instance_meshes: Vec<Mesh>,
    pub instances: Vec<Instance>,
    pub implicits: Vec<Implicit>, // implicit surfaces, ids after the instances
    pub settings: RenderSettings,
    /// The camera path of `render --frames`, keys in increasing frame order (empty: none).
    pub camera_keys: Vec<CameraKey>,
}

/// Which kind of object an object id names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectRef {
    Sphere(usize),
    Plane(usize),
    Mesh(usize),
    Shape(usize),
    Csg(usize),
    Blob(usize),
    Instance(usize),
    Implicit(usize),
}

/// A kind's objects in the id order: how many, and the reference to the i-th.
type IdBlock = (usize, fn(usize) -> ObjectRef);

impl Scene {
    /// The camera at frame `frame` of the camera path: `[camera]` with its eye, look-at
    /// point and field of view interpolated linearly between the keys around the frame
    /// (held before the first key and after the last). An error without keys, or where the
    /// interpolated camera is degenerate (eye on the look-at point, up along the view).
    pub fn camera_at_frame(&self, frame: u32) -> crate::error::Result<Camera> {
        let invalid = |msg: String| Err(crate::error::Error::Invalid(msg));
        let keys = &self.camera_keys;
        let (Some(first), Some(last)) = (keys.first(), keys.last()) else {
            return invalid("--frames follows the scene's camera path, but it has no [[camera_key]]".into());
        };
        let (eye, look_at, fov) = if frame <= first.frame {
            (first.eye, first.look_at, first.vfov_degrees)
        } else if frame >= last.frame {
            (last.eye, last.look_at, last.vfov_degrees)
        } else {
            let i = keys.iter().rposition(|k| k.frame <= frame).expect("a key at or before the frame");
            let (a, b) = (&keys[i], &keys[i + 1]);
            // In f64 from the two keys alone: the same frame gives the same camera everywhere.
            let t = (frame - a.frame) as f64 / (b.frame - a.frame) as f64;
            let lerp = |p: Vec3, q: Vec3| (p.as_dvec3() + (q.as_dvec3() - p.as_dvec3()) * t).as_vec3();
            let fov = a.vfov_degrees as f64 + (b.vfov_degrees as f64 - a.vfov_degrees as f64) * t;
            (lerp(a.eye, b.eye), lerp(a.look_at, b.look_at), fov as f32)
        };
        let view = (look_at - eye).as_dvec3().try_normalize();
        match view {
            None => return invalid(format!("frame {frame}: the camera path puts eye on look_at ({eye})")),
            Some(v) if v.cross(self.camera.up.as_dvec3().normalize()).length() < 1e-5 => {
                return invalid(format!("frame {frame}: the camera path looks along up ({})", self.camera.up));
            }
            _ => {}
        }
        Ok(Camera { eye, look_at, vfov_degrees: fov, ..self.camera.clone() })
    }

    /// A scene with one grey material (`m`), a 4x4 camera at (0, 0, 1) and nothing else:
    /// for scenes built in code (tests, the extremes suite), which add their objects.
    pub fn empty() -> Scene {
        Scene {
            camera: Camera {
                eye: Vec3::Z,
                look_at: Vec3::ZERO,
                up: Vec3::Y,
                vfov_degrees: 45.0,
                width: 4,
                height: 4,
                jitter: false,
            },
            lights: vec![],
            materials: vec![Material::diffuse("m", Vec3::splat(0.5))],
            spheres: vec![],
            planes: vec![],
            meshes: vec![],
            shapes: vec![],
            csgs: vec![],
            blobs: vec![],
            implicits: vec![],
            textures: Vec::new(),
            instance_meshes: vec![],
            instances: vec![],
            settings: RenderSettings::default(),
            camera_keys: Vec::new(),
        }
    }

    /// Object ids run through the kinds in this order, each kind's objects in file order:
    /// (how many there are, the reference to the i-th).
    fn id_blocks(&self) -> [IdBlock; 8] {
        [
            (self.spheres.len(), ObjectRef::Sphere),
            (self.planes.len(), ObjectRef::Plane),
            (self.meshes.len(), ObjectRef::Mesh),
            (self.shapes.len(), ObjectRef::Shape),
            (self.csgs.len(), ObjectRef::Csg),
            (self.blobs.len(), ObjectRef::Blob),
            (self.instances.len(), ObjectRef::Instance),
            (self.implicits.len(), ObjectRef::Implicit),
        ]
    }

    pub fn object_count(&self) -> usize {
        self.id_blocks().iter().map(|b| b.0).sum()
    }

    /// The id of an object, as reported in hits.
    pub fn object_id(&self, object: ObjectRef) -> u32 {
        let (block, i) = match object {
            ObjectRef::Sphere(i) => (0, i),
            ObjectRef::Plane(i) => (1, i),
            ObjectRef::Mesh(i) => (2, i),
            ObjectRef::Shape(i) => (3, i),
            ObjectRef::Csg(i) => (4, i),
            ObjectRef::Blob(i) => (5, i),
            ObjectRef::Instance(i) => (6, i),
            ObjectRef::Implicit(i) => (7, i),
        };
        (self.id_blocks()[..block].iter().map(|b| b.0).sum::<usize>() + i) as u32
    }

    /// The object an id names, if any.
    pub fn object(&self, id: u32) -> Option<ObjectRef> {
        let mut i = id as usize;
        for (count, make) in self.id_blocks() {
            if i < count {
                return Some(make(i));
            }
            i -= count;
        }
        None
    }

    /// Triangles stored: the plain meshes' and each instanced mesh's once.
    pub fn triangle_count(&self) -> usize {
        self.meshes.iter().chain(&self.instance_meshes).map(|m| m.indices.len()).sum()
    }
}
