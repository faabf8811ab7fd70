//! Instancing (a two-level BVH): instanced meshes against the same meshes baked into
//! world space on >= 100,000 random rays under random transforms (scale 1e-3..1e3,
//! rotation, translation, mirroring); the memory of 1,000 instances of a ~100k-triangle
//! mesh; and a golden image of scenes/instances.toml.

mod common;

use common::Rng;
use glam::{DAffine3, DQuat, DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::scene::{default_scene::icosphere, Instance, Material, Mesh, Scene, TriangleTest};
use raywave::{Hit, Ray, Tracer};

/// The shared empty scene with a second material.
fn empty_scene() -> Scene {
    let mut scene = common::empty_scene();
    scene.materials.push(Material::diffuse("b", Vec3::splat(0.7)));
    scene
}

/// A random triangle soup in [-1, 1]^3 (open, intersecting triangles).
fn soup(rng: &mut Rng, n: usize) -> Mesh {
    let mut positions = Vec::new();
    for _ in 0..n {
        let c = DVec3::new(rng.next(), rng.next(), rng.next()) * 1.6 - 0.8;
        for _ in 0..3 {
            positions.push((c + rng.unit() * 0.2).as_vec3());
        }
    }
    let indices = (0..n as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect();
    Mesh::new("soup", positions, indices, 0)
}

/// A random object-to-world map: scale 10^[-3, 3] (times a mild non-uniform factor,
/// mirrored half the time), a random rotation, and a translation of a few times its size.
fn random_transform(rng: &mut Rng) -> DAffine3 {
    let s = 10f64.powf(rng.range(-3.0, 3.0));
    let mut scale = DVec3::new(rng.range(0.5, 2.0), rng.range(0.5, 2.0), rng.range(0.5, 2.0)) * s;
    if rng.next() < 0.5 {
        scale.x = -scale.x;
    }
    let rotation = DQuat::from_axis_angle(rng.unit(), rng.range(0.0, std::f64::consts::TAU));
    let translation = rng.unit() * s * rng.range(0.0, 4.0);
    DAffine3::from_scale_rotation_translation(scale, rotation, translation)
}

/// The same scene twice: meshes instanced, and the same meshes baked into world space
/// (vertices moved by M in f64, winding reversed under a mirroring M, as the scene file
/// bakes a `[[mesh]]`). Object ids and triangle indices coincide.
fn scene_pair(rng: &mut Rng, instances: usize) -> (Scene, Scene) {
    let (positions, indices) = icosphere(3, Vec3::new(0.3, -0.2, 0.1), 1.0);
    let meshes = vec![Mesh::new("icosphere", positions, indices, 0), soup(rng, 400)];
    let mut instanced = empty_scene();
    instanced.instance_meshes = meshes.clone();
    let mut baked = empty_scene();
    for n in 0..instances {
        let (mesh, transform, material) = ((n % 2) as u32, random_transform(rng), (n % 3 == 0) as u32);
        instanced.instances.push(Instance { mesh, transform, material });
        let m = &meshes[mesh as usize];
        let positions = m.positions.iter().map(|p| transform.transform_point3(p.as_dvec3()).as_vec3()).collect();
        let mut indices = m.indices.clone();
        if transform.matrix3.determinant() < 0.0 {
            indices.iter_mut().for_each(|t| t.swap(1, 2));
        }
        baked.meshes.push(Mesh::new("baked", positions, indices, material));
    }
    (instanced, baked)
}

/// Rays at random instances: a target inside the instance's bounds, an origin 1 to 6
/// instance sizes away (a tenth of them 100 sizes away). Not farther: in f32, a ray from
/// 10^4 sizes away is uncertain by about a thousandth of the instance, in object space
/// and in world space alike, and the two paths then rightly disagree.
fn rays_at(scene: &Scene, rng: &mut Rng, n: usize) -> Vec<Ray> {
    (0..n)
        .map(|_| {
            let inst = &scene.instances[(rng.next() * scene.instances.len() as f64) as usize];
            let size = inst.transform.matrix3.x_axis.length().max(1e-30);
            let target = inst.transform.transform_point3(DVec3::new(rng.next(), rng.next(), rng.next()) * 2.0 - 1.0);
            let distance = size * if rng.next() < 0.1 { 100.0 } else { rng.range(1.0, 6.0) };
            let origin = target + rng.unit() * distance;
            let dir = (target - origin) * rng.range(0.5, 2.0) / distance; // not unit length
            Ray { origin: origin.as_vec3().to_array(), tmin: 0.0, dir: dir.as_vec3().to_array(), tmax: f32::INFINITY }
        })
        .collect()
}

#[derive(Debug, Default)]
struct Comparison {
    hits: usize,
    same: usize,
    near: usize,       // same, but within the coordinates' resolution rather than 1e-4 of t
    other_prim: usize, // both hit, at the same t, another triangle of the same object (an edge)
    differ: usize,     // anything else
}

/// The magnitude of an instance's world coordinates: how far its vertices reach from the
/// world origin (the meshes lie within radius 2 of their own origin).
fn magnitude(inst: &Instance) -> f32 {
    let m = &inst.transform.matrix3;
    let reach = m.x_axis.length().max(m.y_axis.length()).max(m.z_axis.length()) * 2.0;
    (inst.transform.translation.length() + reach) as f32
}

fn compare(a: &[Hit], b: &[Hit], rays: &[Ray], scene: &Scene) -> Comparison {
    let mut c = Comparison::default();
    for ((x, y), ray) in a.iter().zip(b).zip(rays) {
        c.hits += y.is_hit() as usize;
        // t within 1e-4 relative; or, for a hit at a very short range (an origin next to
        // a surface), within what f32 coordinates resolve there: 1e-6 of the magnitude of
        // the triangle's vertices and of the origin, over |dir|. The two paths round
        // differently (the ray is moved into object space, the vertices into world space).
        let dt = (x.t - y.t).abs();
        let reach = scene.instances.get(y.object as usize).map_or(0.0, magnitude);
        let resolution = 1e-6 * reach.max(Vec3::from(ray.origin).length()) / Vec3::from(ray.dir).length();
        let relative = dt <= 1e-4 * y.t.abs();
        let close = relative || dt <= resolution;
        if x.object == y.object && (!x.is_hit() || (x.prim == y.prim && close)) {
            c.same += 1;
            c.near += (x.is_hit() && !relative) as usize;
            if x.is_hit() {
                let (n, m) = (Vec3::from(x.normal), Vec3::from(y.normal));
                assert!(n.dot(m) > 0.999, "normals differ: {x:?} vs {y:?}");
                assert_eq!(x.material, y.material);
            }
        } else if x.object == y.object && close {
            c.other_prim += 1;
        } else {
            c.differ += 1;
            if std::env::var("SHOW").is_ok() {
                eprintln!("{x:?}\n{y:?}");
            }
        }
    }
    c
}

fn check(test: TriangleTest, instances: usize, rays: usize, seed: u64) {
    let ctx = common::context();
    let mut rng = Rng(seed);
    let (mut instanced, mut baked) = scene_pair(&mut rng, instances);
    instanced.settings.triangle_test = test;
    baked.settings.triangle_test = test;
    let rays = rays_at(&instanced, &mut rng, rays);
    let a = Tracer::new(&ctx, &instanced, BvhPreset::default()).unwrap();
    let b = Tracer::new(&ctx, &baked, BvhPreset::default()).unwrap();
    let (ha, hb) = (a.trace(&rays).unwrap(), b.trace(&rays).unwrap());
    let c = compare(&ha, &hb, &rays, &instanced);
    eprintln!("{test:?}: {} rays, {c:?}", rays.len());
    assert!(c.hits > rays.len() / 3, "most rays hit something: {c:?}");
    assert!(c.near <= rays.len() / 200, "short-range hits within the resolution only: {c:?}");
    // Rounding differs between the two paths (the ray moves into object space in f32),
    // so a ray through an edge or a silhouette may pick the neighbour: at most 1 in 10^4.
    assert!(c.other_prim + c.differ <= rays.len() / 10_000, "{c:?}");
    assert!(c.differ <= rays.len() / 20_000, "{c:?}");
    // Any-hit queries agree too, with a finite tmax half-way to the closest hit.
    let short: Vec<Ray> = rays
        .iter()
        .zip(&hb)
        .map(|(r, h)| Ray { tmax: if h.is_hit() { h.t * 0.5 } else { 1e30 }, ..*r })
        .chain(rays.iter().zip(&hb).filter(|(_, h)| h.is_hit()).map(|(r, h)| Ray { tmax: h.t * 1.01, ..*r }))
        .collect();
    let (oa, ob) = (a.occluded(&short).unwrap(), b.occluded(&short).unwrap());
    let disagree = oa.iter().zip(&ob).filter(|(x, y)| x != y).count();
    assert!(disagree <= short.len() / 10_000, "occlusion differs on {disagree} of {} rays", short.len());
    common::assert_no_validation_errors();
}

#[test]
fn instances_match_baked_meshes_watertight() {
    check(TriangleTest::Watertight, 60, 100_000, 1);
}

#[test]
fn instances_match_baked_meshes_moller_trumbore() {
    check(TriangleTest::MollerTrumbore, 30, 30_000, 2);
}

#[test]
fn a_thousand_instances_cost_one_mesh_plus_the_instances() {
    let ctx = common::context();
    let (positions, indices) = icosphere(6, Vec3::ZERO, 1.0); // 81,920 triangles
    let mesh = Mesh::new("icosphere", positions, indices, 0);
    let mut plain = empty_scene();
    plain.meshes.push(mesh.clone());
    let mut instanced = empty_scene();
    instanced.instance_meshes.push(mesh);
    let mut rng = Rng(3);
    for i in 0..1000 {
        let at = DVec3::new((i % 10) as f64, (i / 10 % 10) as f64, (i / 100) as f64) * 3.0;
        let rotation = DQuat::from_axis_angle(rng.unit(), rng.range(0.0, 6.0));
        let transform = DAffine3::from_rotation_translation(rotation, at);
        instanced.instances.push(Instance { mesh: 0, transform, material: 0 });
    }
    let one_mesh = Tracer::new(&ctx, &plain, BvhPreset::default()).unwrap().scene_bytes();
    let tracer = Tracer::new(&ctx, &instanced, BvhPreset::default()).unwrap();
    let bytes = tracer.scene_bytes();
    let per_instance = (bytes as f64 - one_mesh as f64) / 1000.0;
    eprintln!("one mesh: {one_mesh} B; 1,000 instances: {bytes} B ({per_instance:.1} B per instance)");
    // An instance record (64 B) and about one TLAS node (64 B) each, and a little slack.
    assert!(bytes <= one_mesh + 1000 * 128 + 4096, "{bytes} > {one_mesh} + 1,000 x 128");
    assert!(bytes < one_mesh * 11 / 10);
    // And every instance is there: a ray down each column of the grid hits ten spheres' worth.
    let rays: Vec<Ray> = (0..100)
        .map(|k| Ray {
            origin: [(k % 10) as f32 * 3.0, (k / 10) as f32 * 3.0, -10.0],
            tmin: 0.0,
            dir: [0.0, 0.0, 1.0],
            tmax: f32::INFINITY,
        })
        .collect();
    let hits = tracer.trace(&rays).unwrap();
    for (k, h) in hits.iter().enumerate() {
        assert_eq!(h.object, k as u32, "ray {k} meets the first sphere of its column");
        assert!((h.t - 9.0).abs() < 1e-2, "{h:?}");
    }
    common::assert_no_validation_errors();
}

#[test]
fn golden_instances() {
    let scene = common::scene("instances.toml");
    assert_eq!(scene.instances.len(), 1000);
    assert_eq!(scene.instance_meshes.len(), 1);
    common::assert_golden("instances", &common::render_example("instances.toml", 160, 120, 2), 0.02);
}

#[test]
fn instances_of_an_empty_mesh_are_left_out() {
    // Scenes built in code may hold a mesh without triangles; its instances cannot be hit.
    let ctx = common::context();
    let mut scene = empty_scene();
    let (positions, indices) = icosphere(1, Vec3::ZERO, 1.0);
    scene.instance_meshes.push(Mesh::new("empty", Vec::new(), Vec::new(), 0));
    scene.instance_meshes.push(Mesh::new("ball", positions, indices, 0));
    for mesh in [0, 1, 0] {
        let transform = DAffine3::from_translation(DVec3::new(0.0, 0.0, -3.0 * mesh as f64));
        scene.instances.push(Instance { mesh, transform, material: 0 });
    }
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    let ray = Ray { origin: [0.0, 0.0, 5.0], tmin: 0.0, dir: [0.0, 0.0, -1.0], tmax: f32::INFINITY };
    let hit = tracer.trace(&[ray]).unwrap()[0];
    assert!(hit.is_hit() && (hit.t - 7.0).abs() < 1e-3, "{hit:?}");
    assert_eq!(Some(raywave::scene::ObjectRef::Instance(1)), scene.object(hit.object));
    // Only empty meshes: no instancing at all.
    scene.instances.retain(|i| i.mesh == 0);
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    assert!(!tracer.trace(&[ray]).unwrap()[0].is_hit());
    common::assert_no_validation_errors();
}

#[test]
fn axis_aligned_rays_through_vertices_hit_baked_and_instanced_meshes() {
    // Rays along the six axis directions through the poles of an icosphere centred at the
    // origin: exact zeros in the direction and boxes with a face at 0 (0 * inf in a naive
    // slab test) must still give the right hit, baked or instanced.
    let ctx = common::context();
    let (positions, indices) = icosphere(1, Vec3::ZERO, 1.0);
    let mut baked = empty_scene();
    baked.meshes.push(Mesh::new("ball", positions.clone(), indices.clone(), 0));
    let mut instanced = empty_scene();
    instanced.instance_meshes.push(Mesh::new("ball", positions, indices, 0));
    instanced.instances.push(Instance { mesh: 0, transform: DAffine3::IDENTITY, material: 0 });
    let axes = [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z];
    let rays: Vec<Ray> = axes
        .iter()
        .map(|&a| Ray { origin: (a * 5.0).to_array(), tmin: 0.0, dir: (-a).to_array(), tmax: f32::INFINITY })
        .collect();
    for scene in [&baked, &instanced] {
        let tracer = Tracer::new(&ctx, scene, BvhPreset::default()).unwrap();
        for (ray, hit) in rays.iter().zip(tracer.trace(&rays).unwrap()) {
            // The icosphere's vertices lie on the unit sphere and its faces inside it.
            assert!(hit.is_hit() && hit.t >= 4.0 && hit.t <= 4.21, "{ray:?}: {hit:?}");
        }
        assert!(tracer.occluded(&rays).unwrap().iter().all(|&o| o));
    }
    common::assert_no_validation_errors();
}
