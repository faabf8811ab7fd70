//! The f64 precision mode: the ray-primitive tests (spheres, planes, triangles, analytic
//! shapes, CSG, blobs and implicit surfaces' bisection) run in f64, so the t they report is the exact root rounded once
//! to f32. Checked against an f64 host reference on the same f32 inputs, beside the f32
//! mode's error.

mod common;

use common::{empty_scene, to_ray, Rng};
use glam::{DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::layout::Ray;
use raywave::query::Tracer;
use raywave::scene::{Mesh, Plane, Precision, Scene, ShapeKind, Sphere, TriangleTest};

/// Units in the last place of an f32 at x.
fn ulp(x: f64) -> f64 {
    let f = x.abs() as f32;
    (f32::from_bits(f.to_bits() + 1) - f) as f64
}

/// The largest |t - reference| in ulps over the rays the reference hits, per precision.
fn t_errors(scene: &Scene, rays: &[Ray], reference: impl Fn(DVec3, DVec3) -> Option<f64>) -> [f64; 2] {
    let ctx = common::context();
    let mut worst = [0.0f64; 2];
    for (k, precision) in [Precision::F32, Precision::F64].into_iter().enumerate() {
        let mut s = scene.clone();
        s.settings.precision = precision;
        let hits = Tracer::new(&ctx, &s, BvhPreset::default()).unwrap().trace(rays).unwrap();
        let mut compared = 0;
        for (ray, hit) in rays.iter().zip(&hits) {
            assert!(common::no_nan(hit), "NaN in {hit:?}");
            let (o, d) = (Vec3::from(ray.origin).as_dvec3(), Vec3::from(ray.dir).as_dvec3());
            let Some(t) = reference(o, d) else { continue };
            assert!(hit.is_hit(), "{precision}: {ray:?} should hit at t = {t}");
            worst[k] = worst[k].max((hit.t as f64 - t).abs() / ulp(t));
            compared += 1;
        }
        assert!(compared > rays.len() / 2, "{compared} of {} rays hit", rays.len());
    }
    common::assert_no_validation_errors();
    worst
}

#[test]
fn f64_spheres_far_away_round_t_once() {
    // A unit sphere 10^4 away: the f32 quadratic loses most of its digits.
    let mut scene = empty_scene();
    let center = Vec3::new(1.0e4, -3.0e3, 2.0e3);
    scene.spheres.push(Sphere { center, radius: 1.0, material: 0 });
    let mut rng = Rng(31);
    let c = center.as_dvec3();
    let rays: Vec<Ray> = (0..20_000)
        .map(|_| {
            let o = rng.in_ball(5.0);
            to_ray(o, c + rng.in_ball(0.9) - o)
        })
        .collect();
    let reference = |o: DVec3, d: DVec3| {
        let oc = o - c;
        let (a, b, cc) = (d.dot(d), oc.dot(d), oc.dot(oc) - 1.0);
        let disc = b * b - a * cc;
        (disc >= 0.0).then(|| (-b - disc.sqrt()) / a)
    };
    let [f32_err, f64_err] = t_errors(&scene, &rays, reference);
    eprintln!("sphere 1e4 away: largest t error {f32_err:.1} ulp in f32, {f64_err:.2} ulp in f64");
    assert!(f64_err <= 1.0, "f64 t within one ulp of the exact root ({f64_err})");
    assert!(f32_err > 4.0 * f64_err.max(0.5), "the f32 mode is measurably worse here ({f32_err})");
}

#[test]
fn f64_planes_and_triangles_round_t_once() {
    let mut scene = empty_scene();
    // A plane and a big triangle, both tilted, seen at grazing-ish angles from afar.
    let normal = Vec3::new(0.3, 1.0, -0.2).normalize();
    scene.planes.push(Plane { point: Vec3::new(0.0, -2.0, 0.0), normal, material: 0 });
    let (a, b, c) = (Vec3::new(-50.0, 3.0, -40.0), Vec3::new(60.0, 5.0, -45.0), Vec3::new(0.0, 40.0, -60.0));
    scene.meshes.push(Mesh::new("tri", vec![a, b, c], vec![[0, 1, 2]], 0));
    let (a, b, c) = (a.as_dvec3(), b.as_dvec3(), c.as_dvec3());
    let n = normal.as_dvec3();
    let offset = n.dot(DVec3::new(0.0, -2.0, 0.0));
    let mut rng = Rng(32);
    let rays: Vec<Ray> = (0..20_000)
        .map(|_| {
            let o = DVec3::new(rng.range(-3e3, 3e3), rng.range(0.0, 50.0), rng.range(2e3, 3e3));
            let target = a + (b - a) * rng.range(0.05, 0.45) + (c - a) * rng.range(0.05, 0.45);
            to_ray(o, target - o + rng.in_ball(0.5) * (target - o).length() * 0.01)
        })
        .collect();
    let reference = |o: DVec3, d: DVec3| {
        // Moller-Trumbore in f64, then the plane; the nearer.
        let (e1, e2) = (b - a, c - a);
        let s1 = d.cross(e2);
        let inv = 1.0 / s1.dot(e1);
        let s = o - a;
        let (b1, s2) = (s.dot(s1) * inv, s.cross(e1));
        let b2 = d.dot(s2) * inv;
        let tri = (b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0).then(|| e2.dot(s2) * inv).filter(|&t| t > 0.0);
        let plane = Some((offset - n.dot(o)) / n.dot(d)).filter(|&t| t > 0.0);
        match (tri, plane) {
            (Some(x), Some(y)) => Some(x.min(y)),
            (x, y) => x.or(y),
        }
    };
    for test in [TriangleTest::Watertight, TriangleTest::MollerTrumbore] {
        scene.settings.triangle_test = test;
        let [f32_err, f64_err] = t_errors(&scene, &rays, reference);
        eprintln!("plane and triangle ({test:?}): largest t error {f32_err:.1} ulp in f32, {f64_err:.2} ulp in f64");
        assert!(f64_err <= 1.0, "{test:?}: f64 t within one ulp of the exact root ({f64_err})");
    }
}

/// The first root beyond 0 of the quadratic a t^2 + 2 b t + c, in f64.
fn first_root(a: f64, b: f64, c: f64) -> Option<f64> {
    let disc = b * b - a * c;
    if disc < 0.0 || a == 0.0 {
        return None;
    }
    let q = -(b + b.signum() * disc.sqrt());
    let (t0, t1) = (q / a, c / q);
    [t0.min(t1), t0.max(t1)].into_iter().find(|&t| t > 0.0)
}

/// The exact first hit beyond 0 of the object-space ray (o, d) with a canonical shape.
fn shape_reference(kind: ShapeKind, o: DVec3, d: DVec3) -> Option<f64> {
    let cap = |y: f64, r: f64| {
        let t = (y - o.y) / d.y;
        let p = o + t * d;
        (t > 0.0 && p.x * p.x + p.z * p.z <= r * r).then_some(t)
    };
    let nearest = |ts: &[Option<f64>]| ts.iter().flatten().copied().reduce(f64::min);
    match kind {
        ShapeKind::Sphere => first_root(d.dot(d), o.dot(d), o.dot(o) - 1.0),
        ShapeKind::Disk => cap(0.0, 1.0),
        ShapeKind::Box => {
            let (t0, t1) = ((-DVec3::ONE - o) / d, (DVec3::ONE - o) / d);
            let (near, far) = (t0.min(t1).max_element(), t0.max(t1).min_element());
            (near <= far && far > 0.0).then_some(if near > 0.0 { near } else { far })
        }
        ShapeKind::Cylinder => {
            let (a, b, c) = (d.x * d.x + d.z * d.z, o.x * d.x + o.z * d.z, o.x * o.x + o.z * o.z - 1.0);
            let body = first_root(a, b, c).filter(|&t| (o.y + t * d.y).abs() <= 1.0);
            nearest(&[body, cap(1.0, 1.0), cap(-1.0, 1.0)])
        }
        ShapeKind::Cone => {
            // x^2 + z^2 = ((1 - y) / 2)^2, -1 <= y <= 1.
            let h = 1.0 - o.y;
            let a = d.x * d.x + d.z * d.z - 0.25 * d.y * d.y;
            let b = o.x * d.x + o.z * d.z + 0.25 * h * d.y;
            let c = o.x * o.x + o.z * o.z - 0.25 * h * h;
            let disc = b * b - a * c;
            let body = (disc >= 0.0)
                .then(|| [(-b - disc.sqrt()) / a, (-b + disc.sqrt()) / a])
                .into_iter()
                .flatten()
                .filter(|&t| t > 0.0 && (o.y + t * d.y).abs() <= 1.0)
                .reduce(f64::min);
            nearest(&[body, cap(-1.0, 1.0)])
        }
        ShapeKind::Torus { major_radius, minor_radius } => {
            common::torus_line_roots(o, d, major_radius as f64, minor_radius as f64).into_iter().find(|&t| t > 0.0)
        }
    }
}

#[test]
fn f64_mode_covers_every_shape_kind() {
    // Each analytic kind, CSG and a blob under a transform that f32 holds exactly (a
    // quarter turn, a scale by 2 and a translation 1000 away), so that the object-space
    // ray is exact and the reference is the exact root. f64 must give it rounded once.
    use glam::{DAffine3, DQuat};
    use raywave::scene::{Ball, Blob, CsgNode, CsgOp, Shape};
    let m = DAffine3::from_scale_rotation_translation(
        DVec3::splat(2.0),
        DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2),
        DVec3::new(1000.0, -250.0, 500.0),
    );
    let center = m.translation;
    let kinds = [
        ShapeKind::Sphere,
        ShapeKind::Disk,
        ShapeKind::Box,
        ShapeKind::Cylinder,
        ShapeKind::Cone,
        ShapeKind::Torus { major_radius: 1.0, minor_radius: 0.25 },
    ];
    // Rays from around the shape at points of it (for the torus, of its tube).
    let rays_at = |seed: u64, torus: bool| -> Vec<Ray> {
        let mut rng = Rng(seed);
        (0..2_000)
            .map(|_| {
                let o = center + rng.in_ball(8.0);
                let angle = rng.next() * std::f64::consts::TAU;
                let target = match torus {
                    true => DVec3::new(angle.cos(), 0.0, angle.sin()) + rng.in_ball(0.2),
                    false => rng.in_ball(0.8),
                };
                to_ray(o, m.transform_point3(target) - o)
            })
            .collect()
    };
    let rays = rays_at(57, false);
    let to_object = m.inverse();
    let object_ray = |o: DVec3, d: DVec3| (to_object.transform_point3(o), to_object.transform_vector3(d));
    for kind in kinds {
        let mut scene = empty_scene();
        scene.shapes.push(Shape { kind, transform: m, material: 0 });
        let rays = rays_at(58, matches!(kind, ShapeKind::Torus { .. }));
        let [f32_err, f64_err] = t_errors(&scene, &rays, |o, d| {
            let (o, d) = object_ray(o, d);
            shape_reference(kind, o, d)
        });
        eprintln!("{kind:?}: largest t error {f32_err:.1} ulp in f32, {f64_err:.2} ulp in f64");
        assert!(f64_err <= 1.0, "{kind:?}: f64 t within one ulp of the exact root ({f64_err})");
        assert!(f64_err <= f32_err.max(1.0), "{kind:?}: f64 no worse than f32");
    }
    // CSG: a box minus a sphere reaching past its faces (the first boundary of the
    // difference: the box's entry unless it lies inside the sphere, else the sphere's exit).
    let mut scene = empty_scene();
    let sphere = CsgNode::Shape { kind: ShapeKind::Sphere, transform: m * DAffine3::from_scale(DVec3::splat(1.25)) };
    let boxed = CsgNode::Shape { kind: ShapeKind::Box, transform: m };
    scene.csgs.push(raywave::scene::Csg {
        root: CsgNode::Op { op: CsgOp::Difference, left: Box::new(boxed), right: Box::new(sphere) },
        material: 0,
    });
    let [f32_err, f64_err] = t_errors(&scene, &rays, |o, d| {
        let (o, d) = object_ray(o, d);
        let r = 1.25f64;
        let (t0, t1) = ((-DVec3::ONE - o) / d, (DVec3::ONE - o) / d);
        let (near, far) = (t0.min(t1).max_element(), t0.max(t1).min_element());
        if !(near <= far && near > 0.0) {
            return None;
        }
        let in_sphere = |t: f64| (o + t * d).length() < r;
        if !in_sphere(near) {
            return Some(near);
        }
        // Leaving the sphere inside the box.
        let (a, b, c) = (d.dot(d), o.dot(d), o.dot(o) - r * r);
        let exit = (-b + (b * b - a * c).sqrt()) / a;
        (exit < far).then_some(exit)
    });
    eprintln!("CSG: largest t error {f32_err:.1} ulp in f32, {f64_err:.2} ulp in f64");
    assert!(f64_err <= 1.0, "CSG: f64 t within one ulp ({f64_err})");
    // A blob of one ball: the field w (1 - r^2 / R^2)^3 meets T on the sphere of radius
    // R sqrt(1 - (T / w)^(1/3)).
    let mut scene = empty_scene();
    let (radius, weight, threshold) = (1.5f32, 1.0f32, 0.125f32);
    let ball = Ball { center: Vec3::ZERO, radius, weight };
    scene.blobs.push(Blob { balls: vec![ball], threshold, transform: m, material: 0 });
    let surface = radius as f64 * (1.0 - (threshold as f64 / weight as f64).cbrt()).sqrt();
    let [f32_err, f64_err] = t_errors(&scene, &rays, |o, d| {
        let (o, d) = object_ray(o, d);
        first_root(d.dot(d), o.dot(d), o.dot(o) - surface * surface)
    });
    eprintln!("blob: largest t error {f32_err:.1} ulp in f32, {f64_err:.2} ulp in f64");
    assert!(f64_err <= 1.0, "blob: f64 t within one ulp ({f64_err})");
}

#[test]
fn implicit_surfaces_bisect_their_roots_in_f64() {
    // The unit sphere as a distance function, by interval subdivision and by Lipschitz
    // steps, under the same exact transform. The cells and steps are searched in f32; the
    // last bisection runs in the tests' arithmetic, f evaluated in it: in f32 its sign's
    // rounding limits t, in f64 t is the root rounded once.
    use glam::{DAffine3, DQuat};
    let m = DAffine3::from_scale_rotation_translation(
        DVec3::splat(2.0),
        DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2),
        DVec3::new(1000.0, -250.0, 500.0),
    );
    let text = "sqrt(x^2 + y^2 + z^2) - 1";
    let mut rng = Rng(59);
    let rays: Vec<Ray> = (0..2_000)
        .map(|_| {
            let o = m.translation + rng.in_ball(8.0);
            to_ray(o, m.transform_point3(rng.in_ball(0.8)) - o)
        })
        .collect();
    let to_object = m.inverse();
    for lipschitz in [None, Some(1.0)] {
        let mut scene = empty_scene();
        scene.implicits.push(raywave::scene::Implicit {
            expr: raywave::scene::implicit::parse(text).unwrap(),
            text: text.to_string(),
            bounds: (Vec3::splat(-1.5), Vec3::splat(1.5)),
            lipschitz,
            transform: m,
            material: 0,
        });
        let [f32_err, f64_err] = t_errors(&scene, &rays, |o, d| {
            let (o, d) = (to_object.transform_point3(o), to_object.transform_vector3(d));
            first_root(d.dot(d), o.dot(d), o.dot(o) - 1.0)
        });
        eprintln!("implicit ({lipschitz:?}): largest t error {f32_err:.1} ulp in f32, {f64_err:.1} ulp in f64");
        // The bracket is 2^-21 of t (8 ulp), but the sign of f's f32 value decides it: near
        // the silhouette, where |df/dt| is small, its rounding moves the root by
        // eps |f| / |df/dt| (measured: 482 and 539 ulp at most, 3e-5 of t).
        assert!(f32_err <= 2048.0, "f32 within its evaluation of f ({f32_err})");
        assert!(f64_err <= 1.0, "f64 t within one ulp of the exact root ({f64_err})");
    }
}

#[test]
fn precision_is_read_from_the_scene_file_with_its_position() {
    let dir = std::env::temp_dir().join(format!("raywave-precision-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("p.toml");
    let src = "[camera]\neye = [0, 0, 3]\nlook_at = [0, 0, 0]\nfov = 40\n[render]\nprecision = \"f16\"\n";
    std::fs::write(&file, src).unwrap();
    let e = raywave::scene::load_scene(&file).unwrap_err().to_string();
    assert!(e.contains("p.toml:6:13: precision: expected f32 or f64, got \"f16\""), "{e}");
    std::fs::write(&file, src.replace("f16", "f64")).unwrap();
    assert_eq!(raywave::scene::load_scene(&file).unwrap().settings.precision, Precision::F64);
    std::fs::remove_dir_all(dir).unwrap();
}
