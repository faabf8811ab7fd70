//! The f64 precision mode: the ray-primitive tests (spheres, planes, triangles) run in
//! f64, so the t they report is the exact root rounded once to f32. Checked against an
//! f64 host reference on the same f32 inputs, beside the f32 mode's error.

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

#[test]
fn f64_mode_refuses_shapes_it_does_not_cover() {
    let mut scene = empty_scene();
    scene.shapes.push(raywave::scene::Shape {
        kind: ShapeKind::Disk,
        transform: glam::DAffine3::IDENTITY,
        material: 0,
    });
    scene.settings.precision = Precision::F64;
    let ctx = common::context();
    let e = Tracer::new(&ctx, &scene, BvhPreset::default()).err().expect("an error").to_string();
    assert!(e.contains("precision f64 covers triangles") && e.contains("f32 only"), "{e}");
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
