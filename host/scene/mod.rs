//! The scene: what the file format describes, validated and in world space.
//!
//! This module knows nothing of Vulkan or of the BVH; it produces plain data that the
//! `bvh` and `render` modules turn into GPU buffers. Parsing and validation of the TOML
//! file live in [`file`]; the built-in default scene in [`default_scene`].

pub mod default_scene;
pub mod file;

use glam::Vec3;
use std::path::PathBuf;

pub use default_scene::default_scene;
pub use file::{load_scene, parse_scene};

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

/// A point light: radiant intensity `intensity` (W/sr, per RGB channel) at `position`.
#[derive(Clone, Debug, PartialEq)]
pub struct PointLight {
    pub position: Vec3,
    pub intensity: Vec3,
}

/// A material. For now only Lambertian diffuse.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    pub albedo: Vec3, // Lambertian reflectance per RGB channel, in [0, 1]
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
}

/// Render settings a scene may carry; the command line overrides them.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub spp: u32,         // jittered samples per pixel
    pub seed: u32,        // RNG seed
    pub background: Vec3, // radiance of rays that escape
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings { spp: 1, seed: 0, background: Vec3::ZERO }
    }
}

/// A whole scene. Object ids are assigned in the order spheres, planes, meshes:
/// sphere i has id i, plane j has id spheres.len() + j, mesh k has id spheres.len() +
/// planes.len() + k (see [`Scene::object_id`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub camera: Camera,
    pub lights: Vec<PointLight>,
    pub materials: Vec<Material>,
    pub spheres: Vec<Sphere>,
    pub planes: Vec<Plane>,
    pub meshes: Vec<Mesh>,
    pub settings: RenderSettings,
}

/// Which kind of object an object id names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectRef {
    Sphere(usize),
    Plane(usize),
    Mesh(usize),
}

impl Scene {
    pub fn object_count(&self) -> usize {
        self.spheres.len() + self.planes.len() + self.meshes.len()
    }

    /// The id of an object, as reported in hits.
    pub fn object_id(&self, object: ObjectRef) -> u32 {
        (match object {
            ObjectRef::Sphere(i) => i,
            ObjectRef::Plane(i) => self.spheres.len() + i,
            ObjectRef::Mesh(i) => self.spheres.len() + self.planes.len() + i,
        }) as u32
    }

    /// The object an id names, if any.
    pub fn object(&self, id: u32) -> Option<ObjectRef> {
        let mut i = id as usize;
        if i < self.spheres.len() {
            return Some(ObjectRef::Sphere(i));
        }
        i -= self.spheres.len();
        if i < self.planes.len() {
            return Some(ObjectRef::Plane(i));
        }
        i -= self.planes.len();
        (i < self.meshes.len()).then_some(ObjectRef::Mesh(i))
    }

    pub fn triangle_count(&self) -> usize {
        self.meshes.iter().map(|m| m.indices.len()).sum()
    }
}
