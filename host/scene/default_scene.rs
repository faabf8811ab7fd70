//! The built-in scene rendered when no scene file is given, and the icosphere generator
//! it uses. `scenes/default.toml` describes the same scene (with a coarser icosphere
//! read from `scenes/meshes/icosphere.obj`); a test keeps the two in step.

use super::{Camera, Light, Material, Mesh, Plane, RenderSettings, Scene, Sphere};
use glam::Vec3;
use std::collections::HashMap;

/// Centre and radius of the default scene's icosphere; it rests on the ground (its
/// lowest vertex is at y = 0).
pub const ICOSPHERE_CENTER: Vec3 = Vec3::new(0.3, 0.9, -1.2);
pub const ICOSPHERE_RADIUS: f32 = 0.9;

/// A grey ground plane at y = 0 with four coloured diffuse spheres and a purple
/// icosphere (1280 triangles) resting on it, lit by a warm key light from the front left
/// and a dimmer cool fill light from the right; 640x480, camera looking slightly down.
/// Directly lit surfaces land at about 0.3-0.8 linear radiance.
pub fn default_scene() -> Scene {
    let material = |name: &str, albedo: [f32; 3]| Material::diffuse(name, Vec3::from(albedo));
    let sphere =
        |x: f32, z: f32, radius: f32, material: u32| Sphere { center: Vec3::new(x, radius, z), radius, material };
    let (positions, indices) = icosphere(3, ICOSPHERE_CENTER, ICOSPHERE_RADIUS);
    Scene {
        camera: Camera {
            eye: Vec3::new(0.0, 3.0, 9.0),
            look_at: Vec3::new(0.0, 0.7, 0.0),
            up: Vec3::Y,
            vfov_degrees: 40.0,
            width: 640,
            height: 480,
            jitter: true,
        },
        lights: vec![
            Light::point(Vec3::new(-5.0, 8.0, 6.0), Vec3::new(240.0, 205.0, 170.0)),
            Light::point(Vec3::new(7.0, 5.0, 4.0), Vec3::new(60.0, 75.0, 100.0)),
        ],
        materials: vec![
            material("ground", [0.6, 0.6, 0.6]),
            material("red", [0.8, 0.15, 0.1]),
            material("green", [0.15, 0.7, 0.2]),
            material("blue", [0.1, 0.3, 0.8]),
            material("yellow", [0.85, 0.7, 0.15]),
            material("purple", [0.55, 0.35, 0.75]),
        ],
        spheres: vec![
            sphere(-2.0, 0.0, 1.0, 1),
            sphere(-0.4, 1.6, 0.6, 2),
            sphere(2.2, 0.4, 0.8, 3),
            sphere(0.9, 2.0, 0.45, 4),
        ],
        planes: vec![Plane { point: Vec3::ZERO, normal: Vec3::Y, material: 0 }],
        meshes: vec![Mesh::new("icosphere", positions, indices, 5)],
        textures: Vec::new(),
        shapes: vec![],
        csgs: vec![],
        blobs: vec![],
        implicits: vec![],
        instance_meshes: vec![],
        instances: vec![],
        settings: RenderSettings::default(),
        camera_keys: Vec::new(),
    }
}

/// A sphere approximated by an icosahedron whose faces are each split into four
/// `subdivisions` times (20 * 4^subdivisions triangles), with vertices on the sphere of
/// `radius` around `center`. The icosahedron has vertices at both poles (center ±
/// radius along y), so `center.y = radius` puts it exactly on the plane y = 0.
/// Triangles are counter-clockwise seen from outside; the mesh is closed.
pub fn icosphere(subdivisions: u32, center: Vec3, radius: f32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    // Unit icosahedron: poles, an upper ring of five at y = 1/sqrt(5) and a lower ring
    // rotated by 36 degrees at y = -1/sqrt(5).
    let ring_y = 1.0 / 5f32.sqrt();
    let ring_radius = 2.0 * ring_y;
    let ring = |k: u32, y: f32, offset: f32| {
        let angle = (72.0 * k as f32 + offset).to_radians();
        Vec3::new(ring_radius * angle.cos(), y, ring_radius * angle.sin())
    };
    let mut unit = vec![Vec3::Y, Vec3::NEG_Y];
    unit.extend((0..5).map(|k| ring(k, ring_y, 0.0)));
    unit.extend((0..5).map(|k| ring(k, -ring_y, 36.0)));
    let (top, bottom) = (0, 1);
    let upper = |k: u32| 2 + k % 5;
    let lower = |k: u32| 7 + k % 5;
    let mut triangles = Vec::with_capacity(20 * 4usize.pow(subdivisions));
    for k in 0..5 {
        triangles.push([top, upper(k + 1), upper(k)]);
        triangles.push([upper(k), upper(k + 1), lower(k)]);
        triangles.push([lower(k), upper(k + 1), lower(k + 1)]);
        triangles.push([bottom, lower(k), lower(k + 1)]);
    }

    for _ in 0..subdivisions {
        // Midpoint vertex of each edge, keyed by its endpoints in ascending order.
        let mut midpoints: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                unit.push((unit[a as usize] + unit[b as usize]).normalize());
                unit.len() as u32 - 1
            })
        };
        triangles = triangles
            .iter()
            .flat_map(|&[a, b, c]| {
                let (ab, bc, ca) = (midpoint(a, b), midpoint(b, c), midpoint(c, a));
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    let positions = unit.iter().map(|&p| center + radius * p).collect();
    (positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::LightKind;
    use std::f32::consts::PI;

    /// Six times the signed volume enclosed by a triangle mesh.
    fn signed_volume_6(positions: &[Vec3], triangles: &[[u32; 3]]) -> f32 {
        triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| positions[i as usize]);
                a.dot(b.cross(c))
            })
            .sum()
    }

    #[test]
    fn icosphere_is_closed_consistently_oriented_and_outward() {
        for subdivisions in 0..=3 {
            let center = Vec3::new(1.0, 2.0, -3.0);
            let (positions, triangles) = icosphere(subdivisions, center, 2.0);
            assert_eq!(triangles.len(), 20 * 4usize.pow(subdivisions));
            // Euler: V - E + F = 2 with E = 3F/2.
            assert_eq!(positions.len(), 2 + triangles.len() / 2);
            for p in &positions {
                assert!(((*p - center).length() - 2.0).abs() < 1e-5);
            }
            // Every directed edge appears exactly once and its reverse exactly once:
            // each edge is shared by two triangles that traverse it in opposite ways.
            let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
            for &[a, b, c] in &triangles {
                for edge in [(a, b), (b, c), (c, a)] {
                    *directed.entry(edge).or_default() += 1;
                }
            }
            for (&(a, b), &count) in &directed {
                assert_eq!(count, 1, "directed edge {a}->{b} appears {count} times");
                assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}-{b} is open");
            }
            // Outward: positive volume, close to the sphere's, and each face normal
            // points away from the centre.
            let shifted: Vec<Vec3> = positions.iter().map(|&p| p - center).collect();
            let volume = signed_volume_6(&shifted, &triangles) / 6.0;
            let sphere_volume = 4.0 / 3.0 * PI * 8.0;
            assert!(volume > 0.6 * sphere_volume && volume < sphere_volume, "{volume}");
            for &[a, b, c] in &triangles {
                let [a, b, c] = [a, b, c].map(|i| shifted[i as usize]);
                assert!((b - a).cross(c - a).dot(a + b + c) > 0.0);
            }
        }
    }

    #[test]
    fn icosphere_has_poles_on_the_y_axis() {
        let (positions, _) = icosphere(2, Vec3::new(0.0, 0.5, 0.0), 0.5);
        let lowest = positions.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
        let highest = positions.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max);
        assert_eq!(lowest, 0.0);
        assert!((highest - 1.0).abs() < 1e-6);
    }

    #[test]
    fn default_scene_objects_rest_on_the_ground_without_overlapping() {
        let scene = default_scene();
        assert_eq!((scene.camera.width, scene.camera.height), (640, 480));
        assert_eq!(scene.planes.len(), 1);
        assert_eq!(scene.lights.len(), 2);
        assert!((1000..=2000).contains(&scene.triangle_count()));
        let mut balls: Vec<(Vec3, f32)> = scene.spheres.iter().map(|s| (s.center, s.radius)).collect();
        balls.push((ICOSPHERE_CENTER, ICOSPHERE_RADIUS));
        for (i, &(center, radius)) in balls.iter().enumerate() {
            assert!((center.y - radius).abs() < 1e-6, "object {i} does not rest on y=0");
            for &(other, other_radius) in &balls[i + 1..] {
                assert!(center.distance(other) > radius + other_radius + 0.1);
            }
        }
        let mesh = &scene.meshes[0];
        let lowest = mesh.positions.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
        assert!(lowest.abs() < 1e-6);
        assert!(signed_volume_6(&mesh.positions, &mesh.indices) > 0.0);
        for material in &scene.materials {
            assert!(material.albedo.cmpge(Vec3::ZERO).all());
            assert!(material.albedo.cmple(Vec3::ONE).all());
        }
    }

    /// Unshadowed direct radiance albedo/pi * sum I cos / r^2 leaving `point` (normal
    /// `normal`) in the default scene.
    fn direct_radiance(scene: &Scene, point: Vec3, normal: Vec3, albedo: Vec3) -> Vec3 {
        scene
            .lights
            .iter()
            .map(|light| {
                let LightKind::Point { position } = light.kind else { unreachable!("point lights only") };
                let to_light = position - point;
                let cos = normal.dot(to_light.normalize()).max(0.0);
                light.intensity * cos / to_light.length_squared()
            })
            .sum::<Vec3>()
            * albedo
            / PI
    }

    #[test]
    fn default_scene_lighting_is_well_exposed() {
        let scene = default_scene();
        let ground = scene.materials[0].albedo;
        for point in [Vec3::ZERO, Vec3::new(-2.0, 0.0, 2.0), Vec3::new(2.0, 0.0, 2.0)] {
            let radiance = direct_radiance(&scene, point, Vec3::Y, ground);
            assert!(radiance.min_element() > 0.2 && radiance.max_element() < 0.8, "{radiance}");
        }
        // The brightest point of every sphere stays below saturation but is well lit.
        let (directions, _) = icosphere(3, Vec3::ZERO, 1.0);
        for sphere in &scene.spheres {
            let albedo = scene.materials[sphere.material as usize].albedo;
            let brightest = directions
                .iter()
                .map(|&n| direct_radiance(&scene, sphere.center + sphere.radius * n, n, albedo))
                .map(|l| l.max_element())
                .fold(0.0, f32::max);
            assert!(brightest > 0.4 && brightest < 0.95, "sphere {sphere:?}: {brightest}");
        }
    }
}
