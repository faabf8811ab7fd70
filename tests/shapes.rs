//! The analytic shapes (disk, box, capped cylinder, capped cone, torus, transformed
//! sphere) against host f64 references written here, each shape alone and under random
//! transforms (scale 1e-3 to 1e3 per axis, any rotation, a translation): >= 100,000 rays
//! per case through `Tracer::trace` and `Tracer::occluded`.
//!
//! A ray counts as near a silhouette (and is not compared) when moving it sideways by
//! delta = 1e-4 of the shape's world size, in any of 8 directions, changes the
//! reference's hit or miss or the part it hits (a face, a cap, the body), moves the hit
//! along the ray by more than 50 delta (a grazing hit, or a jump to another sheet) or
//! turns its normal by more than 0.05 (a tip or a feature narrower than about 20 delta):
//! silhouettes and edges between parts alike. Every other ray must agree on hit or miss, t within 1e-4 relative, the
//! unit normal within 1e-3, the hit point, (u, v) and the object id; no output field of
//! any ray may be NaN.

mod common;

use glam::{DAffine3, DMat3, DQuat, DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::render::SceneData;
use raywave::scene::{transformed_bounds, Shape, ShapeKind, Sphere};
use raywave::shaders::{compose, Stage};
use raywave::{Ray, Tracer};

use common::Rng;

/// Random transforms for the shape tests.
impl Rng {
    /// translate * rotate * scale: an overall size log-uniform in [1e-3, 1e3] times a
    /// per-axis factor log-uniform in [1/10, 10], each axis clamped to [1e-3, 1e3]
    /// (aspect ratios up to 100; see `extreme_aspect_ratios` for more).
    fn transform(&mut self) -> DAffine3 {
        let size = self.range(-3.0, 3.0);
        let scale = DVec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0))
            .map(|e| 10f64.powf((size + e).clamp(-3.0, 3.0)));
        self.place(scale)
    }

    /// translate * rotate * scale for the given scale.
    fn place(&mut self, scale: DVec3) -> DAffine3 {
        let translation = self.unit() * self.range(0.0, 3.0) * scale.max_element();
        DAffine3::from_scale_rotation_translation(scale, self.rotation(), translation)
    }
}

/// A reference hit in object space: t, the outward normal (any length), the part.
#[derive(Clone, Copy, Debug)]
struct RefHit {
    t: f64,
    normal: DVec3,
    part: u32,
}

/// Keeps the smallest candidate t in (0, inf).
fn nearer(best: &mut Option<RefHit>, t: f64, normal: DVec3, part: u32) {
    if t > 0.0 && t.is_finite() && best.is_none_or(|b| t < b.t) {
        *best = Some(RefHit { t, normal, part });
    }
}

/// The real roots of a t^2 + 2 b t + c (Numerical Recipes' stable pair).
fn quadratic(a: f64, b: f64, c: f64) -> Vec<f64> {
    let disc = b * b - a * c;
    if disc < 0.0 || (a == 0.0 && b == 0.0) {
        return vec![];
    }
    let q = -(b + b.signum() * disc.sqrt());
    let mut roots = vec![c / q];
    if a != 0.0 {
        roots.push(q / a);
    }
    roots
}

/// The closest hit at t > 0 of the ray o + t d with a canonical shape, in f64.
fn reference(kind: ShapeKind, o: DVec3, d: DVec3) -> Option<RefHit> {
    let mut best = None;
    match kind {
        ShapeKind::Sphere => {
            for t in quadratic(d.dot(d), o.dot(d), o.dot(o) - 1.0) {
                nearer(&mut best, t, o + t * d, 0);
            }
        }
        ShapeKind::Disk => {
            let t = -o.y / d.y;
            let p = o + t * d;
            if p.x * p.x + p.z * p.z <= 1.0 {
                nearer(&mut best, t, DVec3::Y, 0);
            }
        }
        ShapeKind::Box => {
            // Slabs, closed: an axis the ray is parallel to holds for all t or none.
            let (mut near, mut far) = ((f64::NEG_INFINITY, 0), (f64::INFINITY, 0));
            for k in 0..3 {
                let (lo, hi) = if d[k] == 0.0 {
                    if o[k].abs() <= 1.0 {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    } else {
                        (f64::INFINITY, f64::NEG_INFINITY)
                    }
                } else {
                    let (a, b) = ((-1.0 - o[k]) / d[k], (1.0 - o[k]) / d[k]);
                    (a.min(b), a.max(b))
                };
                if lo > near.0 {
                    near = (lo, k);
                }
                if hi < far.0 {
                    far = (hi, k);
                }
            }
            if near.0 <= far.0 {
                let face = |k: usize, sign: f64| {
                    let mut n = DVec3::ZERO;
                    n[k] = sign;
                    (n, 2 * k as u32 + (sign < 0.0) as u32)
                };
                let (n, part) = face(near.1, -d[near.1].signum());
                nearer(&mut best, near.0, n, part);
                if best.is_none() {
                    let (n, part) = face(far.1, d[far.1].signum());
                    nearer(&mut best, far.0, n, part);
                }
            }
        }
        ShapeKind::Cylinder => {
            let a = d.x * d.x + d.z * d.z;
            for t in quadratic(a, o.x * d.x + o.z * d.z, o.x * o.x + o.z * o.z - 1.0) {
                let p = o + t * d;
                if p.y.abs() <= 1.0 {
                    nearer(&mut best, t, DVec3::new(p.x, 0.0, p.z), 0);
                }
            }
            for (y, part) in [(1.0, 1), (-1.0, 2)] {
                let t = (y - o.y) / d.y;
                let p = o + t * d;
                if p.x * p.x + p.z * p.z <= 1.0 {
                    nearer(&mut best, t, DVec3::new(0.0, y, 0.0), part);
                }
            }
        }
        ShapeKind::Cone => {
            let h = 1.0 - o.y;
            let a = d.x * d.x + d.z * d.z - 0.25 * d.y * d.y;
            let b = o.x * d.x + o.z * d.z + 0.25 * h * d.y;
            let c = o.x * o.x + o.z * o.z - 0.25 * h * h;
            for t in quadratic(a, b, c) {
                let p = o + t * d;
                if p.y.abs() <= 1.0 {
                    nearer(&mut best, t, DVec3::new(p.x, 0.25 * (1.0 - p.y), p.z), 0);
                }
            }
            let t = (-1.0 - o.y) / d.y;
            let p = o + t * d;
            if p.x * p.x + p.z * p.z <= 1.0 {
                nearer(&mut best, t, -DVec3::Y, 1);
            }
        }
        ShapeKind::Torus { major_radius, minor_radius } => {
            let (big, small) = (major_radius as f64, minor_radius as f64);
            for t in common::torus_line_roots(o, d, big, small) {
                let q = o + t * d;
                let radial = (q.x * q.x + q.z * q.z).sqrt();
                let k = 1.0 - big / radial;
                nearer(&mut best, t, DVec3::new(q.x * k, q.y, q.z * k), 0);
            }
        }
    }
    best
}

/// The world-space size of a shape: half the diagonal of its transformed bounding box.
fn world_size(shape: &Shape) -> (DVec3, f64) {
    let (lo, hi) = shape.kind.bounds();
    let (wlo, whi) = transformed_bounds(&shape.transform, DVec3::from(lo), DVec3::from(hi));
    ((wlo + whi) * 0.5, (whi - wlo).length() * 0.5)
}

/// The world-space reference for a world ray: (t, unit normal, part), or None.
struct WorldRef {
    kind: ShapeKind,
    to_object: DAffine3,
    normal_matrix: DMat3,
}

impl WorldRef {
    fn new(shape: &Shape) -> WorldRef {
        let to_object = shape.transform.inverse();
        WorldRef { kind: shape.kind, to_object, normal_matrix: to_object.matrix3.transpose() }
    }

    fn hit(&self, o: DVec3, d: DVec3) -> Option<(f64, DVec3, u32)> {
        let (oo, od) = (self.to_object.transform_point3(o), self.to_object.transform_vector3(d));
        reference(self.kind, oo, od).map(|h| (h.t, (self.normal_matrix * h.normal).normalize(), h.part))
    }
}

use common::Compared as Counts;

/// Traces `rays` at a scene holding `shape` alone (object id 0) and compares with the
/// reference.
fn check_shape(ctx: &raywave::gpu::Context, shape: &Shape, rays: &[Ray], counts: &mut Counts) {
    let mut scene = common::empty_scene();
    scene.shapes.push(shape.clone());
    let reference = WorldRef::new(shape);
    let delta = 1e-4 * world_size(shape).1;
    let no_skip = |_: DVec3, _: DVec3, _: &common::Exact<u32>| false;
    common::compare_with_reference(
        ctx,
        &scene,
        rays,
        delta,
        counts,
        |o, d| reference.hit(o, d),
        no_skip,
        |ray, hit, _, _, normal, part| {
            let n = Vec3::from(hit.normal).as_dvec3();
            assert!((n - normal).length() < 1e-3, "normal {n} vs {normal} (part {part}) of {shape:?}, {ray:?}");
            assert_eq!(hit.prim, 0);
            assert!((0.0..=1.0).contains(&hit.u) && (0.0..=1.0).contains(&hit.v), "uv {} {}", hit.u, hit.v);
        },
    );
}

/// `n` rays from a shell of 3 to 6 times the shape's world size around its centre,
/// aimed at points of its object-space box (enlarged by 1.3) moved to the world.
fn rays_at(shape: &Shape, n: usize, rng: &mut Rng) -> Vec<Ray> {
    let (center, size) = world_size(shape);
    let (lo, hi) = shape.kind.bounds();
    (0..n)
        .map(|_| {
            let o = center + rng.unit() * size * rng.range(3.0, 6.0);
            let target =
                DVec3::new(1.3 * rng.range(lo[0], hi[0]), 1.3 * rng.range(lo[1], hi[1]), 1.3 * rng.range(lo[2], hi[2]));
            common::to_ray(o, shape.transform.transform_point3(target) - o)
        })
        .collect()
}

const RAYS_PER_CASE: usize = 100_000;

/// A shape alone, untransformed: 100,000 rays.
fn plain_case(kind: ShapeKind, seed: u64) {
    let ctx = common::context();
    let shape = Shape { kind, transform: DAffine3::IDENTITY, material: 0 };
    let mut rng = Rng(seed);
    let mut counts = Counts::default();
    check_shape(&ctx, &shape, &rays_at(&shape, RAYS_PER_CASE, &mut rng), &mut counts);
    eprintln!("{kind:?}: {counts:?}");
    assert!(counts.compared > counts.rays * 9 / 10 && counts.hits > counts.rays / 20, "{counts:?}");
    common::assert_no_validation_errors();
}

/// A shape under 10 random transforms, 10,000 rays each.
fn transformed_case(kind: ShapeKind, seed: u64) {
    let ctx = common::context();
    let mut rng = Rng(seed);
    let mut counts = Counts::default();
    for _ in 0..10 {
        let shape = Shape { kind, transform: rng.transform(), material: 0 };
        let rays = rays_at(&shape, RAYS_PER_CASE / 10, &mut rng);
        check_shape(&ctx, &shape, &rays, &mut counts);
    }
    eprintln!("{kind:?} transformed: {counts:?}");
    assert!(counts.compared > counts.rays / 3 && counts.hits > counts.rays / 10, "{counts:?}");
    common::assert_no_validation_errors();
}

const TORUS: ShapeKind = ShapeKind::Torus { major_radius: 1.0, minor_radius: 0.3 };

#[test]
fn sphere_shape() {
    plain_case(ShapeKind::Sphere, 11);
}

#[test]
fn sphere_shape_transformed() {
    transformed_case(ShapeKind::Sphere, 12);
}

#[test]
fn disk() {
    plain_case(ShapeKind::Disk, 21);
}

#[test]
fn disk_transformed() {
    transformed_case(ShapeKind::Disk, 22);
}

#[test]
fn box_shape() {
    plain_case(ShapeKind::Box, 31);
}

#[test]
fn box_transformed() {
    transformed_case(ShapeKind::Box, 32);
}

#[test]
fn cylinder() {
    plain_case(ShapeKind::Cylinder, 41);
}

#[test]
fn cylinder_transformed() {
    transformed_case(ShapeKind::Cylinder, 42);
}

#[test]
fn cone() {
    plain_case(ShapeKind::Cone, 51);
}

#[test]
fn cone_transformed() {
    transformed_case(ShapeKind::Cone, 52);
}

#[test]
fn torus() {
    plain_case(TORUS, 61);
    plain_case(ShapeKind::Torus { major_radius: 3.0, minor_radius: 0.05 }, 62);
}

#[test]
fn torus_transformed() {
    transformed_case(TORUS, 63);
}

/// Rays exactly parallel to the box's faces, starting on a face plane (inside the face,
/// outside it, on its edges) or between them: the closed-slab answer, never NaN. The
/// transforms are exact in binary (powers of two and integer translations).
#[test]
fn box_rays_parallel_to_faces_and_starting_on_them() {
    let ctx = common::context();
    let placements = [
        DAffine3::IDENTITY,
        DAffine3::from_scale_rotation_translation(
            DVec3::new(4.0, 0.25, 2.0),
            DQuat::IDENTITY,
            DVec3::new(3.0, -1.0, 2.0),
        ),
    ];
    for m in placements {
        let shape = Shape { kind: ShapeKind::Box, transform: m, material: 0 };
        let mut rays = vec![];
        let coords = [-2.0, -1.0, -0.5, 0.0, 0.75, 1.0, 3.0];
        let dirs = [DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z, DVec3::new(1.0, 1.0, 0.0)];
        for &x in &coords {
            for &y in &coords {
                for &z in &coords {
                    for d in dirs {
                        let o = m.transform_point3(DVec3::new(x, y, z));
                        rays.push(common::to_ray(o, m.transform_vector3(d)));
                    }
                }
            }
        }
        let mut scene = common::empty_scene();
        scene.shapes.push(shape.clone());
        let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
        let hits = tracer.trace(&rays).unwrap();
        let occluded = tracer.occluded(&rays).unwrap();
        let reference = WorldRef::new(&shape);
        let mut hit_count = 0;
        for ((ray, hit), &blocked) in rays.iter().zip(&hits).zip(&occluded) {
            assert!(common::no_nan(hit), "NaN in {hit:?} for {ray:?}");
            let (o, d) = (Vec3::from(ray.origin).as_dvec3(), Vec3::from(ray.dir).as_dvec3());
            let expected = reference.hit(o, d);
            assert_eq!(hit.is_hit(), expected.is_some(), "{ray:?}: {hit:?} vs {expected:?}");
            assert_eq!(hit.is_hit(), blocked, "{ray:?}");
            if let Some((t, normal, _)) = expected {
                assert_eq!(hit.t as f64, t, "{ray:?}");
                assert!((Vec3::from(hit.normal).as_dvec3() - normal).length() < 1e-6, "{ray:?}: {hit:?} vs {normal}");
                hit_count += 1;
            }
        }
        assert!(hit_count > rays.len() / 5, "{hit_count} of {}", rays.len());
    }
    common::assert_no_validation_errors();
}

/// Rays that graze the torus: tangent to its outer and inner equators and to its top
/// circle, moved by 1e-3 of the tube radius towards the tube (two roots close together:
/// both must be found, the first reported) or away from it (a miss).
#[test]
fn torus_grazing_rays() {
    let ctx = common::context();
    let (big, small) = (1.0f64, 0.25f64);
    let kind = ShapeKind::Torus { major_radius: big as f32, minor_radius: small as f32 };
    let mut rng = Rng(64);
    let mut rays = vec![];
    let mut expect_hit = vec![];
    for i in 0..20_000 {
        let inward = i % 2 == 0;
        let eps = small * 1e-3 * if inward { 1.0 } else { -1.0 }; // 1e-3 of the tube radius
        let phi = rng.range(0.0, std::f64::consts::TAU);
        let (radial, tangent) = (DVec3::new(phi.cos(), 0.0, phi.sin()), DVec3::new(-phi.sin(), 0.0, phi.cos()));
        // A point of tangency and the surface normal there; the ray runs along `tangent`.
        let (point, normal) = match i % 6 / 2 {
            0 => (radial * (big + small), radial),
            1 => (radial * (big - small), -radial),
            _ => (radial * big + DVec3::Y * small, DVec3::Y),
        };
        // Outer equator and top: from far along the tangent, a hit iff moved inwards. Inner
        // equator: from the hole, moved 1e-3 (or 4e-3) of the tube radius off the wall,
        // along the tangent: the ray meets the wall at a grazing angle either way.
        let (o, hits) = if i % 6 / 2 == 1 {
            (radial * (big - small - small * 1e-3 * if inward { 1.0 } else { 4.0 }), true)
        } else {
            (point - normal * eps - tangent * 4.0, inward)
        };
        rays.push(common::to_ray(o, tangent * rng.range(0.5, 2.0)));
        expect_hit.push(hits);
    }
    let shape = Shape { kind, transform: DAffine3::IDENTITY, material: 0 };
    let mut scene = common::empty_scene();
    scene.shapes.push(shape.clone());
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    let hits = tracer.trace(&rays).unwrap();
    let occluded = tracer.occluded(&rays).unwrap();
    let reference = WorldRef::new(&shape);
    for (((ray, hit), &blocked), &expect) in rays.iter().zip(&hits).zip(&occluded).zip(&expect_hit) {
        let (o, d) = (Vec3::from(ray.origin).as_dvec3(), Vec3::from(ray.dir).as_dvec3());
        let expected = reference.hit(o, d);
        assert_eq!(expected.is_some(), expect, "reference for {ray:?}");
        assert_eq!(hit.is_hit(), expect, "{ray:?}: {hit:?}");
        assert_eq!(blocked, expect, "{ray:?}");
        // t to 1e-4 relative plus 1e-5 of the torus's size (the inner rays start 1e-3 of
        // the tube radius from the wall, so t itself is small there).
        if let Some((t, _, _)) = expected {
            let error = ((hit.t as f64) - t).abs() * Vec3::from(ray.dir).as_dvec3().length();
            let allowed = 1e-5 * (big + small) + 1e-4 * t * Vec3::from(ray.dir).as_dvec3().length();
            assert!(error <= allowed, "t = {} vs {t} for {ray:?}", hit.t);
        }
    }
    common::assert_no_validation_errors();
}

/// Many transformed shapes of every kind in one BVH with a world-space sphere and a
/// plane: the closest object of each ray, its id, and any-hit with a finite tmax.
#[test]
fn mixed_scene_closest_object_and_occlusion() {
    let ctx = common::context();
    let mut rng = Rng(71);
    let kinds = [ShapeKind::Sphere, ShapeKind::Disk, ShapeKind::Box, ShapeKind::Cylinder, ShapeKind::Cone, TORUS];
    let mut scene = common::empty_scene();
    scene.spheres.push(Sphere { center: Vec3::new(0.0, 0.0, 0.0), radius: 0.7, material: 0 });
    for i in 0..60 {
        let scale = DVec3::new(rng.range(0.2, 0.8), rng.range(0.2, 0.8), rng.range(0.2, 0.8));
        let transform =
            DAffine3::from_scale_rotation_translation(scale, rng.rotation(), rng.unit() * rng.range(1.0, 6.0));
        scene.shapes.push(Shape { kind: kinds[i % kinds.len()], transform, material: 0 });
    }
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    let refs: Vec<WorldRef> = scene.shapes.iter().map(WorldRef::new).collect();
    let mut rays = vec![];
    for _ in 0..20_000 {
        let o = rng.unit() * rng.range(9.0, 12.0);
        rays.push(common::to_ray(o, rng.unit() * rng.range(0.0, 5.0) - o));
    }
    let hits = tracer.trace(&rays).unwrap();
    // Any-hit up to just before and just after the closest hit.
    let mut short: Vec<Ray> = vec![];
    let mut compared = 0;
    for (ray, hit) in rays.iter().zip(&hits) {
        assert!(common::no_nan(hit));
        let (o, d) = (Vec3::from(ray.origin).as_dvec3(), Vec3::from(ray.dir).as_dvec3());
        let mut all: Vec<(f64, u32)> =
            refs.iter().enumerate().filter_map(|(k, r)| r.hit(o, d).map(|h| (h.0, k as u32 + 1))).collect();
        let oc = o; // the world-space sphere of radius 0.7 at the origin
        if let Some(t) =
            quadratic(d.dot(d), oc.dot(d), oc.dot(oc) - 0.49).into_iter().filter(|&t| t > 0.0).reduce(f64::min)
        {
            all.push((t, 0));
        }
        all.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Skip rays whose two nearest surfaces are within 1e-3 of each other, and (coarsely)
        // rays passing close to any shape's silhouette: compare the id where it is clear.
        let clear = all.len() < 2 || all[1].0 - all[0].0 > 1e-3 * all[0].0;
        if !clear {
            continue;
        }
        match all.first() {
            Some(&(t, id)) => {
                if hit.is_hit() && hit.object == id {
                    assert!(((hit.t as f64) - t).abs() <= 1e-4 * t, "t {} vs {t}", hit.t);
                    compared += 1;
                    short.push(Ray { tmax: (t * (1.0 - 1e-3)) as f32, ..*ray });
                    short.push(Ray { tmax: (t * (1.0 + 1e-3)) as f32, ..*ray });
                }
            }
            None => {
                if !hit.is_hit() {
                    compared += 1;
                }
            }
        }
    }
    // Silhouettes are not excluded above: nearly every ray must still agree.
    assert!(compared > rays.len() * 98 / 100, "{compared} of {} agree", rays.len());
    let blocked = tracer.occluded(&short).unwrap();
    for (pair, b) in short.chunks(2).zip(blocked.chunks(2)) {
        assert!(!b[0] && b[1], "any-hit before/after the closest hit: {pair:?} -> {b:?}");
    }
    common::assert_no_validation_errors();
}

/// Extreme aspect ratios (each axis scaled independently in [1e-3, 1e3], up to 1e6 : 1):
/// f32 world rays cannot resolve the thin dimension to 1e-4 of the shape's size, so the
/// check is backward: no NaN anywhere, and every hit point lies within about 1e-6 of the
/// scene's length scale (|o| + |t d| + the shape's offset: some 16 f32 roundings of the
/// ray) of the surface: a short reference ray through the point (or shifted sideways by
/// that much), along the reported normal or a world axis, crosses the surface. Normals
/// are only checked to be unit vectors here: at such ratios the object-space hit point
/// is uncertain by up to ~0.1 of the thin axis, and the inverse transpose amplifies it.
#[test]
fn extreme_aspect_ratios() {
    let ctx = common::context();
    let mut rng = Rng(81);
    let kinds = [ShapeKind::Sphere, ShapeKind::Disk, ShapeKind::Box, ShapeKind::Cylinder, ShapeKind::Cone, TORUS];
    let mut hit_count = 0;
    for i in 0..24 {
        let scale = DVec3::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)).map(|e| 10f64.powf(e));
        let shape = Shape { kind: kinds[i % kinds.len()], transform: rng.place(scale), material: 0 };
        let rays = rays_at(&shape, 2_000, &mut rng);
        let mut scene = common::empty_scene();
        scene.shapes.push(shape.clone());
        let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
        let hits = tracer.trace(&rays).unwrap();
        let occluded = tracer.occluded(&rays).unwrap();
        let reference = WorldRef::new(&shape);
        for ((ray, hit), &blocked) in rays.iter().zip(&hits).zip(&occluded) {
            assert!(common::no_nan(hit), "NaN in {hit:?} for {ray:?} at {shape:?}");
            assert_eq!(hit.is_hit(), blocked);
            if !hit.is_hit() {
                continue;
            }
            hit_count += 1;
            let (o, d) = (Vec3::from(ray.origin).as_dvec3(), Vec3::from(ray.dir).as_dvec3());
            let p = Vec3::from(hit.point).as_dvec3();
            let n = Vec3::from(hit.normal).as_dvec3();
            // The surface must cross the segment p -+ tolerance n (world units): a short
            // reference ray from p + tolerance n along -n.
            let scale = o.length() + (hit.t as f64 * d).length() + shape.transform.translation.length();
            let tolerance = 1e-6 * scale;
            assert!((n.length() - 1.0).abs() < 1e-5, "normal {n} of {ray:?}");
            let found = [n, DVec3::X, DVec3::Y, DVec3::Z].iter().any(|&axis| {
                let side = axis.any_orthonormal_pair();
                (0..9).any(|k| {
                    let angle = k as f64 * std::f64::consts::FRAC_PI_4;
                    let lateral =
                        if k == 8 { DVec3::ZERO } else { (side.0 * angle.cos() + side.1 * angle.sin()) * tolerance };
                    let through = |u: DVec3| reference.hit(p + tolerance * u + lateral, -u);
                    through(axis).or(through(-axis)).is_some_and(|h| h.0 < 2.0 * tolerance)
                })
            });
            assert!(found, "hit {hit:?} of {ray:?} is not on {shape:?}");
        }
    }
    assert!(hit_count > 5_000, "{hit_count} hits");
    common::assert_no_validation_errors();
}

/// Scenes without a kind carry none of its code, and no shape buffer without shapes.
#[test]
fn absent_shape_kinds_bring_no_code_and_no_buffer() {
    let mut scene = common::empty_scene();
    scene.spheres.push(Sphere { center: Vec3::ZERO, radius: 1.0, material: 0 });
    let data = SceneData::new(&scene, BvhPreset::default());
    assert!(data.shapes.is_none());
    let c = compose(Stage::Intersect, &data.features()).unwrap();
    assert!(c.bindings.iter().all(|b| !b.name.starts_with("shape_")), "{:?}", c.bindings);
    assert!(!c.modules.iter().any(|m| m.contains("shape") || m.contains("cylinder")), "{:?}", c.modules);

    scene.shapes.push(Shape { kind: ShapeKind::Box, transform: DAffine3::IDENTITY, material: 0 });
    scene.shapes.push(Shape { kind: TORUS, transform: DAffine3::IDENTITY, material: 0 });
    let data = SceneData::new(&scene, BvhPreset::default());
    let c = compose(Stage::Intersect, &data.features()).unwrap();
    for present in ["lib/shape.wgsl", "lib/box.wgsl", "lib/torus.wgsl"] {
        assert!(c.modules.iter().any(|m| m == present), "{present} in {:?}", c.modules);
    }
    for absent in ["cylinder", "cone", "disk", "unit_sphere"] {
        assert!(!c.modules.iter().any(|m| m.contains(absent)), "{absent} in {:?}", c.modules);
        assert!(!c.source.contains(&format!("fn {absent}_intersect")), "{absent} code in the source");
    }
    assert!(!c.source.contains("case SHAPE_CYLINDER") && c.source.contains("case SHAPE_TORUS"));
    assert!(c.bindings.iter().any(|b| b.name == "shape_prims"));
}
