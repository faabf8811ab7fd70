//! Implicit surfaces against host f64 references: the tanglecube (a quartic: its
//! polynomial along each ray, roots isolated exactly as for the torus), a gyroid clipped
//! to a box, a surface using sqrt, abs, min, max, division and real powers, and a torus
//! distance function searched by Lipschitz steps (these by interval subdivision in f64:
//! the same expression tree evaluated in f64, cells split to 1e-12 of t). Each plain and
//! under random transforms (scale 1e-3 to 1e3 per axis, any rotation), 100,000 rays per
//! case through `Tracer::trace` and `Tracer::occluded`. A ray counts as near a silhouette
//! (and is not compared) when moving it sideways by 1e-4 of the object's world size, in
//! any of 8 directions, changes the reference's hit or miss, moves its hit by more than
//! 50 times that or turns its normal by more than 0.05 (silhouettes, and the rims where
//! the surface meets its bounds box); every other ray must agree on hit or miss, t within
//! 1e-4 relative, the unit normal within 1e-3 and any-hit with closest-hit. Also: a shell
//! thinner than a fixed-step marcher's step, poles that are not surfaces, malformed
//! expressions located in the scene file, and the golden image of scenes/implicit.toml.

mod common;

use glam::{DAffine3, DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::scene::implicit::{parse, Binary, Expr, Unary};
use raywave::scene::Implicit;
use raywave::{Ray, Tracer};

use common::{empty_scene, Rng};

fn implicit(text: &str, lo: f32, hi: f32, lipschitz: Option<f32>) -> Implicit {
    Implicit {
        expr: parse(text).unwrap_or_else(|e| panic!("{text}: {e:?}")),
        text: text.into(),
        bounds: (Vec3::splat(lo), Vec3::splat(hi)),
        lipschitz,
        transform: DAffine3::IDENTITY,
        material: 0,
    }
}

/// The ray's stretch inside the box, in f64 (empty: None).
fn clip(o: DVec3, d: DVec3, lo: DVec3, hi: DVec3) -> Option<(f64, f64)> {
    let (mut near, mut far) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
        near = near.max(a.min(b));
        far = far.min(a.max(b));
    }
    (near < far).then_some((near, far))
}

/// f along p(s) = o + s dn as a polynomial in s (coefficient i of s^i), when f is one
/// (constants, x, y, z, +, -, *, division by a constant, non-negative integer powers).
fn poly_along(e: &Expr, o: DVec3, dn: DVec3) -> Option<Vec<f64>> {
    fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; a.len() + b.len() - 1];
        for (i, x) in a.iter().enumerate() {
            for (j, y) in b.iter().enumerate() {
                out[i + j] += x * y;
            }
        }
        out
    }
    fn add(a: &[f64], b: &[f64], sign: f64) -> Vec<f64> {
        (0..a.len().max(b.len())).map(|i| a.get(i).unwrap_or(&0.0) + sign * b.get(i).unwrap_or(&0.0)).collect()
    }
    Some(match e {
        Expr::Const(c) => vec![*c],
        Expr::Var(i) => vec![o[*i], dn[*i]],
        Expr::Unary(Unary::Neg, a) => poly_along(a, o, dn)?.iter().map(|c| -c).collect(),
        Expr::Binary(op, a, b) => {
            let (pa, pb) = (poly_along(a, o, dn)?, poly_along(b, o, dn)?);
            match op {
                Binary::Add => add(&pa, &pb, 1.0),
                Binary::Sub => add(&pa, &pb, -1.0),
                Binary::Mul => mul(&pa, &pb),
                Binary::Div if pb.len() == 1 => pa.iter().map(|c| c / pb[0]).collect(),
                _ => return None,
            }
        }
        Expr::PowInt(a, n) if *n >= 0 => {
            let pa = poly_along(a, o, dn)?;
            (0..*n).fold(vec![1.0], |acc, _| mul(&acc, &pa))
        }
        _ => return None,
    })
}

/// The first root of f in [a, b] along o + t d by interval subdivision in f64: cells
/// whose interval excludes 0 are skipped; the first leaf (1e-8 of t wide) whose interval
/// holds 0 and is bounded holds the root, refined there by bisection to 1e-15 of t when
/// f changes sign across the leaf (else its middle: a touching root).
fn interval_root(e: &Expr, o: DVec3, d: DVec3, a: f64, b: f64) -> Option<f64> {
    let (pa, pb) = (o + a * d, o + b * d);
    let (lo, hi) = (pa.min(pb), pa.max(pb));
    let (fl, fh) = e.interval(lo, hi);
    if fl > 0.0 || fh < 0.0 {
        return None;
    }
    if b - a <= 1e-8 * a.abs().max(b.abs()) {
        if fl.is_infinite() || fh.is_infinite() {
            return None; // a pole, not a surface
        }
        let (mut l, mut r) = (a, b);
        let inside = e.eval(pa) < 0.0;
        if inside == (e.eval(pb) < 0.0) {
            return Some(0.5 * (a + b));
        }
        while r - l > 1e-15 * r.abs() {
            let m = 0.5 * (l + r);
            if (e.eval(o + m * d) < 0.0) == inside {
                l = m;
            } else {
                r = m;
            }
        }
        return Some(0.5 * (l + r));
    }
    let m = 0.5 * (a + b);
    interval_root(e, o, d, a, m).or_else(|| interval_root(e, o, d, m, b))
}

struct Reference {
    surface: Implicit,
    to_object: DAffine3,
}

impl Reference {
    fn new(surface: &Implicit) -> Reference {
        Reference { surface: surface.clone(), to_object: surface.transform.inverse() }
    }

    /// The first hit at t > 0 (object-space t = world t): t, the unit world normal, and
    /// the cosine between the object-space ray and normal.
    fn hit(&self, o: DVec3, d: DVec3) -> Option<(f64, DVec3, f64)> {
        let (oo, od) = (self.to_object.transform_point3(o), self.to_object.transform_vector3(d));
        let (lo, hi) = (self.surface.bounds.0.as_dvec3(), self.surface.bounds.1.as_dvec3());
        let (t0, t1) = clip(oo, od, lo, hi)?;
        let e = &self.surface.expr;
        let t = match poly_along(e, oo + t0 * od, od.normalize()) {
            Some(poly) => {
                let dl = od.length();
                common::poly_roots(&poly, 0.0, (t1 - t0) * dl).into_iter().map(|s| t0 + s / dl).find(|&t| t > t0)?
            }
            None => interval_root(e, oo, od, t0, t1)?,
        };
        let (_, g) = e.gradient(oo + t * od);
        let normal = (self.to_object.matrix3.transpose() * g).normalize();
        Some((t, normal, g.normalize().dot(od.normalize())))
    }
}

/// (world centre, world half diagonal) of the surface's bounds box.
fn world_size(s: &Implicit) -> (DVec3, f64) {
    let (lo, hi) = (s.bounds.0.as_dvec3(), s.bounds.1.as_dvec3());
    let (mut wlo, mut whi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    for c in 0..8 {
        let corner = DVec3::select(glam::BVec3::new(c & 1 != 0, c & 2 != 0, c & 4 != 0), hi, lo);
        let w = s.transform.transform_point3(corner);
        wlo = wlo.min(w);
        whi = whi.max(w);
    }
    ((wlo + whi) * 0.5, (whi - wlo).length() * 0.5)
}

/// `n` rays from a shell of 2 to 5 times the object's world size around its centre, aimed
/// at points within 0.6 of its size from the centre.
fn rays_at(s: &Implicit, n: usize, rng: &mut Rng) -> Vec<Ray> {
    let (center, size) = world_size(s);
    (0..n)
        .map(|_| {
            let o = center + rng.unit() * size * rng.range(2.0, 5.0);
            let target = center + rng.unit() * size * rng.range(0.0, 0.6);
            common::to_ray(o, target - o)
        })
        .collect()
}

use common::Compared as Counts;

fn check(ctx: &raywave::gpu::Context, surface: &Implicit, rays: &[Ray], counts: &mut Counts) {
    let mut scene = empty_scene();
    scene.implicits.push(surface.clone());
    let reference = Reference::new(surface);
    let delta = 1e-4 * world_size(surface).1;
    // A grazing hit in object space (the third value: the cosine there) is a silhouette
    // too, however the transform tilts it in the world.
    let exact = |o, d| reference.hit(o, d).map(|(t, n, _)| (t, n, ()));
    let grazing = |o, d, e: &common::Exact<()>| e.is_some() && reference.hit(o, d).is_some_and(|h| h.2.abs() < 0.02);
    common::compare_with_reference(ctx, &scene, rays, delta, counts, exact, grazing, |ray, hit, _, t, normal, _| {
        let n = Vec3::from(hit.normal).as_dvec3();
        assert!(
            (n - normal).length() < 1e-3,
            "normal {n} vs {normal}, t {} vs {t}, {ray:?} of {}",
            hit.t,
            surface.text
        );
    });
}

const RAYS_PER_CASE: usize = 100_000;

/// translate * rotate * scale, as tests/csg.rs draws them: an overall size log-uniform in
/// [1e-3, 1e3] times a per-axis factor log-uniform in [1/10, 10], each axis clamped to
/// [1e-3, 1e3].
fn random_transform(rng: &mut Rng) -> DAffine3 {
    let size = rng.range(-3.0, 3.0);
    let scale = DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0))
        .map(|e| 10f64.powf((size + e).clamp(-3.0, 3.0)));
    let translation = rng.unit() * rng.range(0.0, 3.0) * scale.max_element();
    DAffine3::from_scale_rotation_translation(scale, rng.rotation(), translation)
}

fn plain_case(surface: Implicit, seed: u64) {
    let ctx = common::context();
    let mut rng = Rng(seed);
    let mut counts = Counts::default();
    check(&ctx, &surface, &rays_at(&surface, RAYS_PER_CASE, &mut rng), &mut counts);
    eprintln!("{}: {counts:?}", surface.text);
    assert!(counts.compared > counts.rays * 7 / 10 && counts.hits > counts.rays / 10, "{counts:?}");
    common::assert_no_validation_errors();
}

fn transformed_case(surface: Implicit, seed: u64) {
    let ctx = common::context();
    let mut rng = Rng(seed);
    let mut counts = Counts::default();
    for _ in 0..10 {
        let moved = Implicit { transform: random_transform(&mut rng), ..surface.clone() };
        let rays = rays_at(&moved, RAYS_PER_CASE / 10, &mut rng);
        check(&ctx, &moved, &rays, &mut counts);
    }
    eprintln!("{} transformed: {counts:?}", surface.text);
    assert!(counts.compared > counts.rays / 3 && counts.hits > counts.rays / 20, "{counts:?}");
    common::assert_no_validation_errors();
}

const TANGLECUBE: &str = "x^4 + y^4 + z^4 - 5*(x^2+y^2+z^2) + 11.8";
const GYROID: &str = "sin(x)*cos(y) + sin(y)*cos(z) + sin(z)*cos(x)";
/// A capped cylinder (max of two distances) and a superellipsoid (real powers) joined by
/// min, over a positive denominator (the same zero set; tests division).
const MIXED: &str =
    "min(max(sqrt(x^2 + z^2) - 1, abs(y + 0.4) - 0.6), (abs(x)^2.5 + abs(y - 0.9)^2.5 + abs(z)^2.5)^0.4 - 0.7) / (1 + 0.1*x^2)";
/// A torus's distance function: its gradient has length 1, so L = 1 bounds it.
const TORUS_SDF: &str = "sqrt((sqrt(x^2 + z^2) - 1)^2 + y^2) - 0.35";

#[test]
fn tanglecube() {
    plain_case(implicit(TANGLECUBE, -3.0, 3.0, None), 1);
}

#[test]
fn tanglecube_transformed() {
    transformed_case(implicit(TANGLECUBE, -3.0, 3.0, None), 2);
}

#[test]
fn gyroid_in_a_box() {
    plain_case(implicit(GYROID, -3.0, 3.0, None), 3);
}

#[test]
fn gyroid_in_a_box_transformed() {
    transformed_case(implicit(GYROID, -3.0, 3.0, None), 4);
}

#[test]
fn every_operation() {
    plain_case(implicit(MIXED, -1.7, 1.7, None), 5);
}

#[test]
fn every_operation_transformed() {
    transformed_case(implicit(MIXED, -1.7, 1.7, None), 6);
}

#[test]
fn lipschitz_steps() {
    plain_case(implicit(TORUS_SDF, -1.5, 1.5, Some(1.0)), 7);
}

#[test]
fn lipschitz_steps_transformed() {
    transformed_case(implicit(TORUS_SDF, -1.5, 1.5, Some(1.0)), 8);
}

/// A spherical shell 0.002 thick, |r^2 - 1| < 0.002, which a marcher sampling f at 64
/// fixed steps along the ray's stretch in the box (steps of about 0.05) misses on every
/// ray used here. Both root finders must hit its outer sphere, r^2 = 1.002, on all of
/// them; the Lipschitz search with L = 6.3 >= 2 max r = 2 sqrt(3) 1.8 (|grad f| = 2r).
#[test]
fn thin_shell_that_fixed_steps_miss() {
    let ctx = common::context();
    let text = "abs(x^2 + y^2 + z^2 - 1) - 0.002";
    let mut rng = Rng(9);
    let shell = implicit(text, -1.8, 1.8, None);
    let f = |p: DVec3| shell.expr.eval(p);
    let (mut rays, mut widths) = (vec![], vec![]);
    while rays.len() < 20_000 {
        let o = rng.unit() * rng.range(3.0, 6.0);
        let d = rng.unit() * 0.9 - o.normalize(); // towards the shell, most rays hit it
        let Some((t0, t1)) = clip(o, d, DVec3::splat(-1.8), DVec3::splat(1.8)) else { continue };
        let marched = (0..=64).any(|k| f(o + (t0 + (t1 - t0) * k as f64 / 64.0) * d) < 0.0);
        // The outer sphere r^2 = 1.002: a t^2 + 2 b t + c = 0.
        let (a, b, c) = (d.dot(d), o.dot(d), o.dot(o) - 1.002);
        let disc = b * b - a * c;
        if marched || disc <= 0.0 {
            continue;
        }
        let t = (-b - disc.sqrt()) / a;
        // The chord through the shell's wall along the ray (to the inner sphere, or out).
        let c_in = o.dot(o) - 0.998;
        let disc_in = b * b - a * c_in;
        let exit = if disc_in > 0.0 { (-b - disc_in.sqrt()) / a } else { (-b + disc.sqrt()) / a };
        let cos = ((o + t * d).normalize().dot(d.normalize())).abs();
        if cos < 0.2 {
            continue; // grazing the outer sphere: a silhouette
        }
        // The wall's chord as a fraction of the marcher's step.
        widths.push((exit - t) / ((t1 - t0) / 64.0));
        rays.push((common::to_ray(o, d), t));
    }
    let widest = widths.iter().cloned().fold(0.0, f64::max);
    assert!(widest < 0.5, "the shell's wall is thinner than a step: chords up to {widest} steps");
    let only: Vec<Ray> = rays.iter().map(|r| r.0).collect();
    for lipschitz in [None, Some(6.3)] {
        let mut scene = empty_scene();
        scene.implicits.push(Implicit { lipschitz, ..shell.clone() });
        let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
        let hits = tracer.trace(&only).unwrap();
        let occluded = tracer.occluded(&only).unwrap();
        for (((ray, t), hit), blocked) in rays.iter().zip(&hits).zip(occluded) {
            assert!(hit.is_hit() && blocked, "the shell was stepped over ({lipschitz:?}): {ray:?}");
            assert!(((hit.t as f64) - t).abs() <= 1e-4 * t, "t = {} vs {t} ({lipschitz:?})", hit.t);
            let n = Vec3::from(hit.normal).as_dvec3();
            let p = Vec3::from(ray.origin).as_dvec3() + t * Vec3::from(ray.dir).as_dvec3();
            assert!((n - p.normalize()).length() < 1e-3, "normal {n} at {p}");
        }
        // Any-hit within a tmax short of the hit sees nothing; just past it, the shell.
        let short: Vec<Ray> =
            rays.iter().flat_map(|(r, t)| [0.999, 1.001].map(|k| Ray { tmax: (*t * k) as f32, ..*r })).collect();
        let blocked = tracer.occluded(&short).unwrap();
        for (k, b) in blocked.iter().enumerate() {
            assert_eq!(*b, k % 2 == 1, "{lipschitz:?}: {:?}", short[k]);
        }
    }
    common::assert_no_validation_errors();
}

/// f = 1/x - 2 changes sign at its pole x = 0, where it has no root: rays along +x from
/// x = -1 must hit x = 0.5, not the pole; f = 1/x alone is never hit.
#[test]
fn poles_are_not_surfaces() {
    let ctx = common::context();
    let mut scene = empty_scene();
    scene.implicits.push(implicit("1/x - 2", -1.0, 1.0, None));
    scene
        .implicits
        .push(Implicit { transform: DAffine3::from_translation(DVec3::Z * 5.0), ..implicit("1/x", -1.0, 1.0, None) });
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    let mut rng = Rng(10);
    let mut rays = vec![];
    for z in [0.0, 5.0] {
        for _ in 0..1000 {
            let o = DVec3::new(-2.0, rng.range(-0.4, 0.4), z + rng.range(-0.4, 0.4));
            rays.push(common::to_ray(o, DVec3::new(1.0, rng.range(-0.2, 0.2), rng.range(-0.2, 0.2))));
        }
    }
    let hits = tracer.trace(&rays).unwrap();
    for (k, (ray, hit)) in rays.iter().zip(&hits).enumerate() {
        if k < 1000 {
            let x = hit.point[0];
            assert!(hit.is_hit() && (x - 0.5).abs() < 1e-4, "{ray:?}: {hit:?}");
            assert!((Vec3::from(hit.normal) - Vec3::NEG_X).length() < 1e-3, "{hit:?}");
        } else {
            assert!(!hit.is_hit(), "the pole of 1/x is not a surface: {ray:?} {hit:?}");
        }
    }
    common::assert_no_validation_errors();
}

/// Malformed expressions are scene errors at the offending character in the file, in
/// basic, literal and multi-line strings; a string with escapes is located at its start.
#[test]
fn malformed_expressions_are_located_in_the_file() {
    let head =
        "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n[[material]]\nname = \"a\"\nalbedo = [1, 1, 1]\n";
    let err = |f: &str| {
        let src = format!("{head}[[implicit]]\nf = {f}\nbounds = [[-1, -1, -1], [1, 1, 1]]\nmaterial = \"a\"\n");
        match raywave::scene::parse_scene(&src, std::path::Path::new("/scenes/bad.toml")) {
            Err(raywave::Error::Scene { line, col, msg, .. }) => format!("{line}:{col}: {msg}"),
            other => panic!("expected an error for {f}, got {other:?}"),
        }
    };
    assert_eq!(
        err("\"x^2 + w\""),
        "9:12: unknown name \"w\" (expected x, y, z, pi or a function: sqrt, abs, sin, cos, min, max)"
    );
    assert_eq!(err("'x^2 + y $ 2'"), "9:14: unexpected character '$' in the expression");
    assert_eq!(err("\"sin(x) + (y\""), "9:15: this '(' is never closed");
    assert_eq!(err("\"x + y)\""), "9:11: unmatched ')'");
    assert_eq!(err("\"max(x) - 1\""), "9:6: max takes at least 2 arguments, got 1");
    assert_eq!(err("\"x^y\""), "9:8: the exponent must be a constant (an expression without x, y or z)");
    assert_eq!(err("\"\"\"\nx^2 +\n  cos(x, y)\"\"\""), "11:3: cos takes exactly 1 argument, got 2");
    assert_eq!(
        err("'''x^2 + y^2\n - zz'''"),
        "10:4: unknown name \"zz\" (expected x, y, z, pi or a function: sqrt, abs, sin, cos, min, max)"
    );
    assert_eq!(err("\"\\u0078 + q\""), "9:5: unknown name \"q\" (expected x, y, z, pi or a function: sqrt, abs, sin, cos, min, max) (at character 5 of the expression)");
    let table = |body: &str| {
        let src = format!("{head}[[implicit]]\n{body}material = \"a\"\n");
        match raywave::scene::parse_scene(&src, std::path::Path::new("/scenes/bad.toml")) {
            Err(raywave::Error::Scene { line, col, msg, .. }) => format!("{line}:{col}: {msg}"),
            other => panic!("expected an error for {body}, got {other:?}"),
        }
    };
    assert_eq!(
        table("f = \"x\"\nbounds = [[-1, -1, -1], [1, -2, 1]]\n"),
        "10:29: bounds: the upper corner must exceed the lower in every component, got -2 <= -1"
    );
    assert_eq!(
        table("f = \"x\"\nbounds = [[-1, -1, -1], [1, 1, 1]]\nlipschitz = 0\n"),
        "11:13: lipschitz must be > 0, got 0"
    );
    assert!(table("f = \"x\"\n").contains("missing field `bounds`"));
    // A valid table loads, with its transform.
    let ok = format!(
        "{head}[[implicit]]\nf = '{TANGLECUBE}'\nbounds = [[-3, -3, -3], [3, 3, 3]]\nlipschitz = 2\nmaterial = \"a\"\n\
         transform = [{{ scale = 0.5 }}]\n"
    );
    let scene = raywave::scene::parse_scene(&ok, std::path::Path::new("ok.toml")).unwrap();
    assert_eq!(scene.implicits[0].lipschitz, Some(2.0));
    assert_eq!(scene.implicits[0].text, TANGLECUBE);
    assert_eq!(scene.object_id(raywave::scene::ObjectRef::Implicit(0)), 0);
}

#[test]
fn golden_implicit() {
    common::assert_golden("implicit", &common::render_example("implicit.toml", 160, 120, 2), 0.02);
}
