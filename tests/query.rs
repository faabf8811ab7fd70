//! Batch ray queries against a host-side f64 reference: >= 10,000 random rays at a
//! sphere and at a triangle mesh; hit or miss the same (away from silhouettes), t within
//! 1e-4 relative. On both backends (compute, and ray-query where the device has it).

mod common;

use glam::{DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::scene::{default_scene::icosphere, Mesh, Sphere};
use raywave::{Ray, Tracer};

/// Rays from a shell of radius 3..6 around the origin towards points in a ball of radius 1.5.
fn random_rays(n: usize, seed: u64) -> Vec<(DVec3, DVec3)> {
    let mut rng = common::Rng(seed);
    (0..n)
        .map(|_| {
            let o = rng.in_ball(1.0).normalize() * (3.0 + 3.0 * rng.next());
            let target = rng.in_ball(1.5);
            (o, target - o)
        })
        .collect()
}

#[test]
fn sphere_hits_match_f64_reference() {
    let ctx = common::context();
    let mut scene = common::empty_scene();
    let (center, radius) = (DVec3::new(0.1, -0.2, 0.3), 1.1);
    scene.spheres.push(Sphere { center: center.as_vec3(), radius: radius as f32, material: 0 });
    common::on_each_backend(&ctx, &mut scene, |ctx, scene| sphere_hits(ctx, scene, center, radius));
}

fn sphere_hits(ctx: &raywave::gpu::Context, scene: &raywave::scene::Scene, center: DVec3, radius: f64) {
    let backend = scene.settings.backend;
    let tracer = Tracer::new(ctx, scene, BvhPreset::default()).unwrap();
    let rays = random_rays(20_000, 1);
    // Use the f32-rounded ray in the reference too: we test the intersector, not the rounding of inputs.
    let gpu_rays: Vec<Ray> = rays.iter().map(|&(o, d)| common::to_ray(o, d)).collect();
    let hits = tracer.trace(&gpu_rays).unwrap();
    let (mut compared, mut hit_count) = (0, 0);
    for (ray, hit) in gpu_rays.iter().zip(&hits) {
        let o = Vec3::from(ray.origin).as_dvec3();
        let d = Vec3::from(ray.dir).as_dvec3();
        let oc = o - center;
        let (a, b, c) = (d.dot(d), oc.dot(d), oc.dot(oc) - radius * radius);
        // Distance of the ray's line from the centre, relative to the radius: skip silhouettes.
        let closest = (oc - (b / a) * d).length();
        if (closest / radius - 1.0).abs() < 1e-4 {
            continue;
        }
        compared += 1;
        let disc = b * b - a * c;
        let t_ref = if disc >= 0.0 { Some((-b - disc.sqrt()) / a).filter(|&t| t > 0.0) } else { None };
        match t_ref {
            Some(t) => {
                assert!(hit.is_hit(), "{backend}: ray {ray:?} should hit at t = {t}");
                assert!(((hit.t as f64) - t).abs() <= 1e-4 * t, "t = {} vs {t}", hit.t);
                let n = Vec3::from(hit.normal).as_dvec3();
                let expected_n = (o + t * d - center) / radius;
                assert!((n - expected_n).length() < 1e-4, "normal {n} vs {expected_n}");
                assert_eq!(hit.object, 0);
                hit_count += 1;
            }
            None => assert!(!hit.is_hit(), "{backend}: ray {ray:?} should miss, got t = {}", hit.t),
        }
    }
    assert!(compared > 19_000 && hit_count > 5_000, "compared {compared}, hits {hit_count}");
}

/// Moller-Trumbore in f64; returns (t, margin) of the closest hit, where margin is the
/// smallest barycentric of the hit; and the smallest |barycentric| over every plane
/// crossing (how close the ray passes to any edge).
fn reference_mesh_hit(o: DVec3, d: DVec3, pos: &[DVec3], tris: &[[u32; 3]]) -> (Option<(f64, usize)>, f64) {
    let mut best: Option<(f64, usize)> = None;
    let mut edge_margin = f64::INFINITY;
    for (i, t) in tris.iter().enumerate() {
        let (v0, v1, v2) = (pos[t[0] as usize], pos[t[1] as usize], pos[t[2] as usize]);
        let (e1, e2) = (v1 - v0, v2 - v0);
        let s1 = d.cross(e2);
        let det = s1.dot(e1);
        if det.abs() < 1e-300 {
            continue;
        }
        let s = o - v0;
        let b1 = s.dot(s1) / det;
        let s2 = s.cross(e1);
        let b2 = d.dot(s2) / det;
        let tt = e2.dot(s2) / det;
        if tt <= 0.0 {
            continue;
        }
        let b0 = 1.0 - b1 - b2;
        // How far the crossing is from the triangle's boundary, in barycentric units.
        let inside = b0.min(b1).min(b2);
        edge_margin = edge_margin.min(inside.abs());
        if inside >= 0.0 && best.is_none_or(|(bt, _)| tt < bt) {
            best = Some((tt, i));
        }
    }
    (best, edge_margin)
}

#[test]
fn mesh_hits_match_f64_reference() {
    let ctx = common::context();
    let mut scene = common::empty_scene();
    let (positions, indices) = icosphere(3, Vec3::new(0.05, 0.1, -0.1), 1.2);
    scene.meshes.push(Mesh::new("icosphere", positions, indices, 0));
    common::on_each_backend(&ctx, &mut scene, mesh_hits);
}

fn mesh_hits(ctx: &raywave::gpu::Context, scene: &raywave::scene::Scene) {
    let backend = scene.settings.backend;
    let tracer = Tracer::new(ctx, scene, BvhPreset::default()).unwrap();
    let mesh = &scene.meshes[0];
    let pos: Vec<DVec3> = mesh.positions.iter().map(|p| p.as_dvec3()).collect();
    let rays = random_rays(12_000, 2);
    let gpu_rays: Vec<Ray> = rays.iter().map(|&(o, d)| common::to_ray(o, d)).collect();
    let hits = tracer.trace(&gpu_rays).unwrap();
    let (mut compared, mut hit_count) = (0, 0);
    for (ray, hit) in gpu_rays.iter().zip(&hits) {
        let o = Vec3::from(ray.origin).as_dvec3();
        let d = Vec3::from(ray.dir).as_dvec3();
        let (best, margin) = reference_mesh_hit(o, d, &pos, &mesh.indices);
        if margin < 1e-4 {
            continue; // passes within 1e-4 (barycentric) of an edge: either answer is right
        }
        compared += 1;
        match best {
            Some((t, prim)) => {
                assert!(hit.is_hit(), "{backend}: ray {ray:?} should hit triangle {prim} at t = {t}");
                assert_eq!(hit.prim as usize, prim, "{backend}: closest triangle");
                assert!(((hit.t as f64) - t).abs() <= 1e-4 * t, "t = {} vs {t}", hit.t);
                let p = Vec3::from(hit.point).as_dvec3();
                assert!((p - (o + t * d)).length() < 1e-4 * (1.0 + t * d.length()), "hit point");
                hit_count += 1;
            }
            None => {
                assert!(!hit.is_hit(), "{backend}: ray {ray:?} should miss, got t = {} on {}", hit.t, hit.prim)
            }
        }
    }
    assert!(compared > 10_000 && hit_count > 3_000, "compared {compared}, hits {hit_count}");
}

#[test]
fn any_hit_agrees_with_closest_hit() {
    let ctx = common::context();
    let mut scene = common::empty_scene();
    let (positions, indices) = icosphere(2, Vec3::ZERO, 1.0);
    scene.meshes.push(Mesh::new("icosphere", positions, indices, 0));
    scene.spheres.push(Sphere { center: Vec3::new(0.5, 0.5, 0.5), radius: 0.6, material: 0 });
    common::on_each_backend(&ctx, &mut scene, any_hits);
}

fn any_hits(ctx: &raywave::gpu::Context, scene: &raywave::scene::Scene) {
    let backend = scene.settings.backend;
    let tracer = Tracer::new(ctx, scene, BvhPreset::default()).unwrap();
    let mut rays: Vec<Ray> = random_rays(10_000, 3).iter().map(|&(o, d)| common::to_ray(o, d)).collect();
    // Half of them stop short at t = 0.5, a quarter are empty intervals.
    for (i, r) in rays.iter_mut().enumerate() {
        r.tmax = match i % 4 {
            0 | 1 => f32::INFINITY,
            2 => 0.5,
            _ => -1.0,
        };
    }
    let hits = tracer.trace(&rays).unwrap();
    let occluded = tracer.occluded(&rays).unwrap();
    for ((r, h), o) in rays.iter().zip(&hits).zip(&occluded) {
        assert_eq!(h.is_hit(), *o, "{backend}: ray {r:?}");
        if h.is_hit() {
            assert!(h.t > r.tmin && h.t < r.tmax);
        }
    }
    assert!(occluded.iter().filter(|&&o| o).count() > 1000);
}

#[test]
fn a_plane_that_beats_a_triangle_reports_its_own_uv() {
    // The triangles are traversed before the planes: the triangle below the ground plane
    // is recorded first, with its barycentrics, and the plane then wins.
    let ctx = common::context();
    let mut scene = common::empty_scene();
    let tri = vec![Vec3::new(-5.0, -1.0, -5.0), Vec3::new(5.0, -1.0, -5.0), Vec3::new(0.0, -1.0, 5.0)];
    scene.meshes.push(Mesh::new("below", tri, vec![[0, 2, 1]], 0));
    scene.planes.push(raywave::scene::Plane { point: Vec3::ZERO, normal: Vec3::Y, material: 0 });
    common::on_each_backend(&ctx, &mut scene, |ctx, scene| {
        let tracer = Tracer::new(ctx, scene, BvhPreset::default()).unwrap();
        let rays: Vec<Ray> =
            (0..64).map(|i| common::to_ray(DVec3::new(i as f64 * 0.05 - 1.6, 2.0, 0.3), DVec3::NEG_Y)).collect();
        for (r, h) in rays.iter().zip(tracer.trace(&rays).unwrap()) {
            assert!(h.is_hit() && h.t == 2.0 && h.normal == [0.0, 1.0, 0.0], "{r:?}: {h:?}");
            assert_eq!((h.u, h.v), (0.0, 0.0), "{r:?}: the plane's (u, v), not the triangle's barycentrics");
        }
    });
}
