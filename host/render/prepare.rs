//! From a validated `Scene` to the plain arrays the kernels read: BVHs built, primitives
//! laid out in leaf order, and the feature set that decides which shader code is composed.

use crate::bvh::{self, BvhPreset, FlatBvh};
use crate::layout;
use crate::scene::{ObjectRef, Scene};
use crate::shaders::Features;
use glam::Vec3;
use std::time::Duration;

/// Everything of a scene that goes to the GPU, as host arrays. Absent kinds are `None`.
#[derive(Clone, Debug, Default)]
pub struct SceneData {
    pub triangles: Option<(FlatBvh, Vec<layout::Triangle>)>,
    pub spheres: Option<(FlatBvh, Vec<layout::Sphere>)>,
    pub planes: Vec<layout::Plane>,
    pub materials: Vec<layout::Material>,
    pub lights: Vec<layout::PointLight>,
    pub background: [f32; 3],
}

fn arr(v: Vec3) -> [f32; 3] {
    v.to_array()
}

impl SceneData {
    pub fn new(scene: &Scene, preset: BvhPreset) -> SceneData {
        let mut tris = Vec::with_capacity(scene.triangle_count());
        for (k, mesh) in scene.meshes.iter().enumerate() {
            let object = scene.object_id(ObjectRef::Mesh(k));
            for (prim, idx) in mesh.indices.iter().enumerate() {
                let [a, b, c] = idx.map(|i| arr(mesh.positions[i as usize]));
                tris.push(layout::Triangle { v0: a, prim: prim as u32, v1: b, object, v2: c, material: mesh.material });
            }
        }
        let triangles = (!tris.is_empty()).then(|| {
            let boxes: Vec<_> = tris
                .iter()
                .map(|t| {
                    let (a, b, c) = (Vec3::from(t.v0), Vec3::from(t.v1), Vec3::from(t.v2));
                    (arr(a.min(b).min(c)), arr(a.max(b).max(c)))
                })
                .collect();
            let flat = bvh::build(&boxes, preset);
            let ordered = flat.primitive_order.iter().map(|&i| tris[i as usize]).collect();
            (flat, ordered)
        });
        let spheres: Vec<layout::Sphere> = scene
            .spheres
            .iter()
            .enumerate()
            .map(|(i, s)| layout::Sphere {
                center: arr(s.center),
                radius: s.radius,
                object: scene.object_id(ObjectRef::Sphere(i)),
                material: s.material,
                ..Default::default()
            })
            .collect();
        let spheres = (!spheres.is_empty()).then(|| {
            let boxes: Vec<_> = spheres
                .iter()
                .map(|s| {
                    let c = Vec3::from(s.center);
                    (arr(c - s.radius), arr(c + s.radius))
                })
                .collect();
            let flat = bvh::build(&boxes, preset);
            let ordered = flat.primitive_order.iter().map(|&i| spheres[i as usize]).collect();
            (flat, ordered)
        });
        let planes = scene
            .planes
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let n = p.normal.normalize();
                layout::Plane {
                    normal: arr(n),
                    offset: n.dot(p.point),
                    object: scene.object_id(ObjectRef::Plane(i)),
                    material: p.material,
                    ..Default::default()
                }
            })
            .collect();
        SceneData {
            triangles,
            spheres,
            planes,
            materials: scene.materials.iter().map(|m| layout::Material { albedo: arr(m.albedo), pad0: 0 }).collect(),
            lights: scene
                .lights
                .iter()
                .map(|l| layout::PointLight {
                    position: arr(l.position),
                    intensity: arr(l.intensity),
                    ..Default::default()
                })
                .collect(),
            background: arr(scene.settings.background),
        }
    }

    pub fn features(&self) -> Features {
        Features {
            triangles: self.triangles.as_ref().map(|(b, _)| b.shape()),
            spheres: self.spheres.as_ref().map(|(b, _)| b.shape()),
            planes: self.planes.len() as u32,
            lights: self.lights.len() as u32,
            background: self.background,
        }
    }

    /// Time spent building BVHs.
    pub fn bvh_build_time(&self) -> Duration {
        self.triangles.iter().map(|(b, _)| b.build_time).chain(self.spheres.iter().map(|(b, _)| b.build_time)).sum()
    }
}

/// The camera as the generate kernel reads it, for an image of `width` x `height`.
pub fn camera_params(scene: &Scene, width: u32, height: u32) -> layout::CameraParams {
    let c = &scene.camera;
    let forward = (c.look_at - c.eye).normalize();
    let right_dir = forward.cross(c.up).normalize();
    let up_dir = right_dir.cross(forward);
    let half_h = (c.vfov_degrees.to_radians() * 0.5).tan();
    let half_w = half_h * width as f32 / height as f32;
    layout::CameraParams {
        eye: arr(c.eye),
        width,
        forward: arr(forward),
        height,
        right: arr(right_dir * half_w),
        jitter: c.jitter as u32,
        up: arr(up_dir * half_h),
        pad0: 0,
    }
}
