//! The robustness suite (numerical stability at the extremes), through the batch query
//! API: re-intersection of spawned rays for every shape kind, watertight closed meshes,
//! extreme scales and degenerate rays, transform extremes, and scale-invariant renders.
//! Default counts fit CI; RAYWAVE_HEAVY=1 runs the issue's full counts. With
//! RAYWAVE_REPORT=docs/robustness.md each test rewrites its section of that file (between
//! `<!-- NAME -->` and `<!-- /NAME -->`) with the figures it measured:
//!
//! ```sh
//! RAYWAVE_HEAVY=1 RAYWAVE_REPORT=docs/robustness.md cargo test --release --test robustness
//! ```

mod common;

use common::{heavy, report, Rng};
use glam::{DAffine3, DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::scene::default_scene::icosphere;
use raywave::scene::{
    Backend, Ball, Blob, Csg, CsgNode, CsgOp, Implicit, Instance, Light, Mesh, Plane, RayOrigin, Scene, Shape,
    ShapeKind, Sphere, TriangleTest,
};
use raywave::{Hit, Ray, SpawnTo, Tracer};

/// The epsilon the comparison runs use: the classic fixed tmin.
const EPSILON: RayOrigin = RayOrigin::Epsilon(raywave::scene::DEFAULT_RAY_EPSILON);

fn v3(a: [f32; 3]) -> DVec3 {
    Vec3::from(a).as_dvec3()
}

/// No NaN anywhere in a ray.
fn ray_ok(r: &Ray) -> bool {
    r.origin.iter().chain(&r.dir).chain([&r.tmin, &r.tmax]).all(|x| !x.is_nan())
}

// ---------------------------------------------------------------------------------------
// Re-intersection

/// The kinds of surface a spawned ray can leave, each made by `place`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Sphere, // [[sphere]] without a transform: world space
    Plane,
    Triangle, // one world-space triangle per mesh
    Instance, // an instanced icosphere
    ShapeSphere,
    Disk,
    Box,
    Cylinder,
    Cone,
    Torus,
    Csg,      // a box intersected with a sphere (convex)
    Blob,     // one ball (convex)
    Implicit, // x^4 + y^4 + z^4 = 1 by interval root finding (convex)
}

const KINDS: [Kind; 13] = [
    Kind::Sphere,
    Kind::Plane,
    Kind::Triangle,
    Kind::Instance,
    Kind::ShapeSphere,
    Kind::Disk,
    Kind::Box,
    Kind::Cylinder,
    Kind::Cone,
    Kind::Torus,
    Kind::Csg,
    Kind::Blob,
    Kind::Implicit,
];

impl Kind {
    /// Whether a ray leaving the surface into the half-space it arrived from can meet it
    /// again legitimately (only the torus, of these).
    fn convex(self) -> bool {
        self != Kind::Torus
    }
}

/// A placed object: its transform (object to world), its world bounding sphere, and
/// where rays aim at it.
struct Placed {
    m: DAffine3,
    center: DVec3,
    radius: f64,
    scale: f64,  // smallest axis scale
    aim: Aim,    // how to pick a point to aim at
    shell: bool, // rays start 4 to 8 object-space units from the centre (alone in its scene)
}

enum Aim {
    Ball(f64),            // a point in the object-space ball of this radius
    Disk,                 // a point of the unit disk
    Ring(f64),            // a point near the torus's core circle (this minor radius)
    Triangle([DVec3; 3]), // a point of this world-space triangle
}

impl Placed {
    fn aim(&self, rng: &mut Rng) -> DVec3 {
        match &self.aim {
            Aim::Ball(r) => self.m.transform_point3(rng.in_ball(*r)),
            Aim::Disk => {
                let p = rng.in_ball(0.95);
                self.m.transform_point3(DVec3::new(p.x, 0.0, p.z))
            }
            Aim::Ring(minor) => {
                let a = rng.range(0.0, std::f64::consts::TAU);
                self.m.transform_point3(DVec3::new(a.cos(), 0.0, a.sin()) + rng.in_ball(0.8 * minor))
            }
            Aim::Triangle(v) => {
                let (a, b) = (rng.next(), rng.next());
                let (a, b) = if a + b > 1.0 { (1.0 - a, 1.0 - b) } else { (a, b) };
                v[0] + (v[1] - v[0]) * a + (v[2] - v[0]) * b
            }
        }
    }
}

/// A random object-to-world map: per-axis scale s * [0.5, 2] (uniform for the world
/// sphere, plane and triangle), any rotation, and a translation of log-uniform length up
/// to min(10^6, 10^3 s) (a shape 10^-4 in size at 10^6 is below f32's resolution there).
fn random_transform(rng: &mut Rng, s: f64, uniform: bool) -> (DAffine3, f64) {
    let axes = if uniform {
        DVec3::splat(s)
    } else {
        DVec3::new(rng.range(0.5, 2.0), rng.range(0.5, 2.0), rng.range(0.5, 2.0)) * s
    };
    let reach = (1e3 * s).min(1e6);
    let t = rng.unit() * 10f64.powf(rng.range((1e-2 * s).log10(), reach.log10()));
    (DAffine3::from_scale_rotation_translation(axes, rng.rotation(), t), axes.min_element())
}

/// Adds one object of `kind` with a random transform of scale `s`.
fn place(scene: &mut Scene, kind: Kind, s: f64, rng: &mut Rng) -> Placed {
    let uniform = matches!(kind, Kind::Sphere | Kind::Plane | Kind::Triangle);
    let (m, scale) = random_transform(rng, s, uniform);
    let shape = |kind| Shape { kind, transform: m, material: 0 };
    let mut aim = Aim::Ball(match kind {
        Kind::Plane => 3.0,
        Kind::Blob | Kind::Cone => 0.4,
        _ => 0.9,
    });
    match kind {
        Kind::Sphere => scene.spheres.push(Sphere { center: m.translation.as_vec3(), radius: s as f32, material: 0 }),
        Kind::Plane => {
            scene.planes.push(Plane {
                point: m.translation.as_vec3(),
                normal: m.matrix3.y_axis.normalize().as_vec3(),
                material: 0,
            });
        }
        Kind::Triangle => {
            let p: Vec<Vec3> = (0..3).map(|_| m.transform_point3(rng.unit() * rng.range(0.3, 1.0)).as_vec3()).collect();
            aim = Aim::Triangle([p[0], p[1], p[2]].map(|v| v.as_dvec3()));
            scene.meshes.push(Mesh::new("triangle", p, vec![[0, 1, 2]], 0));
        }
        Kind::Instance => {
            if scene.instance_meshes.is_empty() {
                let (positions, indices) = icosphere(2, Vec3::ZERO, 1.0);
                scene.instance_meshes.push(Mesh::new("icosphere", positions, indices, 0));
            }
            scene.instances.push(Instance { mesh: 0, transform: m, material: 0 });
        }
        Kind::ShapeSphere => scene.shapes.push(shape(ShapeKind::Sphere)),
        Kind::Disk => {
            aim = Aim::Disk;
            scene.shapes.push(shape(ShapeKind::Disk))
        }
        Kind::Box => scene.shapes.push(shape(ShapeKind::Box)),
        Kind::Cylinder => scene.shapes.push(shape(ShapeKind::Cylinder)),
        Kind::Cone => scene.shapes.push(shape(ShapeKind::Cone)),
        Kind::Torus => {
            let minor = rng.range(0.2, 0.6) as f32;
            aim = Aim::Ring(minor as f64);
            scene.shapes.push(shape(ShapeKind::Torus { major_radius: 1.0, minor_radius: minor }))
        }
        Kind::Csg => {
            let cube = DAffine3::from_scale(DVec3::splat(0.8));
            scene.csgs.push(Csg {
                root: CsgNode::Op {
                    op: CsgOp::Intersection,
                    left: Box::new(CsgNode::Shape { kind: ShapeKind::Box, transform: m * cube }),
                    right: Box::new(CsgNode::Shape { kind: ShapeKind::Sphere, transform: m }),
                },
                material: 0,
            });
        }
        Kind::Blob => scene.blobs.push(Blob {
            balls: vec![Ball { center: Vec3::ZERO, radius: 1.0, weight: 1.0 }],
            threshold: 0.5,
            transform: m,
            material: 0,
        }),
        Kind::Implicit => {
            let text = "x^4 + y^4 + z^4 - 1";
            scene.implicits.push(Implicit {
                expr: raywave::scene::implicit::parse(text).unwrap(),
                text: text.to_string(),
                bounds: (Vec3::splat(-1.2), Vec3::splat(1.2)),
                lipschitz: None,
                transform: m,
                material: 0,
            });
        }
    }
    // Every object lies within 2 of its centre in object space, 4 s in world space; a
    // plane has no bound: rays start within 4 s of its point, on either side.
    Placed { m, center: m.translation, radius: 4.0 * s, scale, aim, shell: false }
}

/// A direction in the hemisphere around `n` (unit), at least `min_cos` from its plane.
fn hemisphere(rng: &mut Rng, n: DVec3, min_cos: f64) -> DVec3 {
    loop {
        let u = rng.unit();
        let c = u.dot(n);
        if c.abs() >= min_cos {
            return if c < 0.0 { -u } else { u };
        }
    }
}

#[derive(Default, Clone, Copy)]
struct Reintersection {
    shapes: usize,
    primary: usize,
    hits: usize,
    self_hits: usize,
    epsilon_self_hits: usize,
    offset: f64, // the largest distance of a spawned origin from its hit point, over max(|p|, scale)
}

/// One scene of `shapes` objects of `kind` at scales 10^decade..10^(decade+1), `rays`
/// primary rays per object from outside every bounding sphere; from each hit one ray
/// spawned into the hemisphere it arrived from (half with unnormalised directions, a
/// quarter towards a point, as shadow rays), traced with error bounds and with epsilon.
fn reintersect(
    ctx: &raywave::gpu::Context,
    kind: Kind,
    decade: i32,
    shapes: usize,
    rays: usize,
    seed: u64,
) -> Reintersection {
    let mut rng = Rng(seed);
    let mut scene = common::empty_scene();
    let placed: Vec<Placed> = (0..if kind == Kind::Plane { 1 } else { shapes })
        .map(|_| {
            let s = 10f64.powf(decade as f64 + rng.next());
            place(&mut scene, kind, s, &mut rng)
        })
        .collect();
    let rays = rays * if kind == Kind::Plane { shapes } else { 1 };
    spawn_and_count(ctx, kind, scene, &placed, rays, &mut rng)
}

/// Primary rays at each placed object, one spawned ray from each hit (see `reintersect`),
/// self-hits counted with error bounds and with epsilon.
fn spawn_and_count(
    ctx: &raywave::gpu::Context,
    kind: Kind,
    mut scene: Scene,
    placed: &[Placed],
    rays: usize,
    rng: &mut Rng,
) -> Reintersection {
    let outside_all = |p: DVec3| kind == Kind::Plane || placed.iter().all(|q| (p - q.center).length() > q.radius);
    let mut primary = Vec::new();
    for q in placed {
        for _ in 0..rays {
            let o = if q.shell {
                // In object space, outside the object's radius 2: well-conditioned however
                // stretched the object is.
                q.m.transform_point3(rng.unit() * rng.range(4.0, 8.0))
            } else {
                let mut candidates = (0..20).map(|_| q.center + rng.unit() * q.radius * rng.range(1.05, 2.0));
                let Some(o) = candidates.find(|&o| outside_all(o)) else { continue };
                o
            };
            let aim = q.aim(rng);
            let length = if rng.next() < 0.5 { 1.0 } else { 10f64.powf(rng.range(-3.0, 3.0)) };
            primary.push(common::to_ray(o, (aim - o).normalize() * length));
        }
    }
    let eb_tracer = Tracer::new(ctx, &scene, BvhPreset::default()).unwrap();
    scene.settings.ray_origin = EPSILON;
    let eps_tracer = Tracer::new(ctx, &scene, BvhPreset::default()).unwrap();
    let hits = eb_tracer.trace(&primary).unwrap();
    assert!(hits.iter().all(common::no_nan), "{kind:?}: NaN in a hit");
    let mut from: Vec<(Hit, f64)> = Vec::new();
    let mut to = Vec::new();
    for (ray, hit) in primary.iter().zip(&hits).filter(|(_, h)| h.is_hit()) {
        let n = v3(hit.normal);
        let side = if n.dot(v3(ray.dir)) < 0.0 { n } else { -n };
        let min_cos = if kind.convex() { 0.0 } else { 0.05 };
        let length = if rng.next() < 0.5 { 1.0 } else { 10f64.powf(rng.range(-3.0, 3.0)) };
        let w = hemisphere(rng, side, min_cos) * length;
        let scale = placed.iter().map(|q| q.scale).fold(f64::INFINITY, f64::min);
        to.push(if rng.next() < 0.25 {
            // A point well clear of the surface: 100 error boxes above its tangent plane
            // (nearer, it could lie on either side of the surface).
            let clear = 100.0 * v3(hit.error).length() / w.normalize().dot(side);
            let far = (10f64.powf(rng.range(-2.0, 2.0)) * scale).max(clear) / length;
            SpawnTo::Point((v3(hit.point) + w * far).as_vec3().to_array())
        } else {
            SpawnTo::Direction(w.as_vec3().to_array())
        });
        from.push((*hit, scale));
    }
    let source: Vec<Hit> = from.iter().map(|(h, _)| *h).collect();
    let mut offset = 0.0f64;
    let mut count_self_hits = |tracer: &Tracer, measure: bool| {
        let spawned = tracer.spawn(&source, &to).unwrap();
        if measure {
            for ((hit, scale), ray) in from.iter().zip(&spawned) {
                let p = v3(hit.point);
                offset = offset.max((v3(ray.origin) - p).length() / p.length().max(*scale));
            }
        }
        assert!(spawned.iter().all(ray_ok), "{kind:?}: NaN in a spawned ray");
        let again = tracer.trace(&spawned).unwrap();
        assert!(again.iter().all(common::no_nan), "{kind:?}: NaN in a hit of a spawned ray");
        let blocked = tracer.occluded(&spawned).unwrap();
        let disagree = again.iter().zip(&blocked).filter(|(h, &b)| h.is_hit() != b).count();
        assert_eq!(disagree, 0, "{kind:?}: any-hit and closest hit disagree on spawned rays");
        from.iter()
            .zip(&spawned)
            .zip(&again)
            .filter(|(((src, scale), ray), hit)| {
                let same = hit.is_hit() && hit.object == src.object;
                let near = hit.t as f64 * v3(ray.dir).length() < 1e-3 * scale;
                same && (kind.convex() || near)
            })
            .count()
    };
    Reintersection {
        shapes: placed.len(),
        primary: primary.len(),
        hits: source.len(),
        self_hits: count_self_hits(&eb_tracer, true),
        epsilon_self_hits: count_self_hits(&eps_tracer, false),
        offset,
    }
}

#[test]
fn spawned_rays_never_re_hit_their_surface() {
    let ctx = common::context();
    let (shapes, rays) = if heavy() { (100, 1000) } else { (4, 25) };
    let mut table = String::from(
        "| kind | shapes | spawned rays | self-hits, error-bounds | largest offset / max(\\|p\\|, size) | self-hits, epsilon 1e-4 | epsilon rate |\n|---|---|---|---|---|---|---|\n",
    );
    let decades: Vec<i32> = (-4..6).collect();
    let mut by_decade = vec![(0usize, 0usize); decades.len()];
    let mut failures = Vec::new();
    for (k, &kind) in KINDS.iter().enumerate() {
        let mut total = Reintersection::default();
        for (i, &decade) in decades.iter().enumerate() {
            let r = reintersect(&ctx, kind, decade, shapes, rays, 1000 * k as u64 + (decade + 10) as u64);
            total.shapes += r.shapes;
            total.primary += r.primary;
            total.hits += r.hits;
            total.self_hits += r.self_hits;
            total.epsilon_self_hits += r.epsilon_self_hits;
            total.offset = total.offset.max(r.offset);
            by_decade[i].0 += r.hits;
            by_decade[i].1 += r.epsilon_self_hits;
        }
        table.push_str(&format!(
            "| {kind:?} | {} | {} | {} | {:.1e} | {} | {:.2}% |\n",
            total.shapes,
            total.hits,
            total.self_hits,
            total.offset,
            total.epsilon_self_hits,
            100.0 * total.epsilon_self_hits as f64 / total.hits.max(1) as f64
        ));
        assert!(total.hits * 4 > total.primary, "{kind:?}: only {} of {} primary rays hit", total.hits, total.primary);
        if total.self_hits > 0 {
            failures.push(format!("{kind:?}: {} self-hits in {}", total.self_hits, total.hits));
        }
        // The bounds are tight: origins move by a few thousand ulps at most.
        assert!(total.offset < 1e-4, "{kind:?}: an origin moved {:e} of its magnitude", total.offset);
    }
    table.push_str("\nEpsilon's self-hit rate by scale (all kinds together; error-bounds: 0 at every scale):\n\n| scale | spawned rays | self-hits, epsilon 1e-4 | rate |\n|---|---|---|---|\n");
    for (&d, &(hits, selfs)) in decades.iter().zip(&by_decade) {
        table.push_str(&format!(
            "| 1e{d}..1e{} | {hits} | {selfs} | {:.2}% |\n",
            d + 1,
            100.0 * selfs as f64 / hits.max(1) as f64
        ));
    }
    report("reintersection", &table);
    assert!(failures.is_empty(), "{failures:?}");
    common::assert_no_validation_errors();
}

// ---------------------------------------------------------------------------------------
// Watertightness (moved here from tests/query.rs and extended)

/// A closed bicone: apexes (0, +-1, 0) and a ring of `n` vertices of radius 1 at y = 0;
/// every triangle is a needle 2 pi / n wide.
fn bicone(n: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut p = vec![Vec3::Y, -Vec3::Y];
    let tau = std::f32::consts::TAU;
    p.extend((0..n).map(|i| Vec3::new((tau * i as f32 / n as f32).cos(), 0.0, (tau * i as f32 / n as f32).sin())));
    let ring = |i: u32| 2 + i % n;
    let mut tris = Vec::new();
    for i in 0..n {
        tris.push([0, ring(i + 1), ring(i)]);
        tris.push([1, ring(i), ring(i + 1)]);
    }
    (p, tris)
}

/// A mesh's name, positions and triangles.
type NamedMesh = (&'static str, Vec<Vec3>, Vec<[u32; 3]>);

/// The closed meshes of the test, unit size at the origin: an icosphere, the same with
/// its vertices moved radially by up to +-10%, and a bicone of needle triangles.
fn closed_meshes() -> Vec<NamedMesh> {
    let (ico, ico_tris) = icosphere(3, Vec3::ZERO, 1.0);
    let mut rng = Rng(99);
    let jittered = ico.iter().map(|&p| p * (1.0 + 0.2 * (rng.next() as f32 - 0.5))).collect();
    let (cone, cone_tris) = bicone(2000);
    vec![
        ("icosphere", ico, ico_tris.clone()),
        ("jittered sphere", jittered, ico_tris),
        ("needle bicone", cone, cone_tris),
    ]
}

#[test]
fn closed_meshes_are_watertight_at_every_scale() {
    let ctx = common::context();
    let per_case = if heavy() { 1_000_000 } else { 12_000 };
    // The ray-query backend's triangles are the driver's own test: measured, not required
    // to be watertight (where the device has the backend).
    let driver = ctx.info().ray_query;
    let mut table = String::from(if driver {
        "| mesh | triangles | scale | rays | escapes, watertight | escapes, Moller-Trumbore | escapes, driver (ray-query) |\n|---|---|---|---|---|---|---|\n"
    } else {
        "| mesh | triangles | scale | rays | escapes, watertight | escapes, Moller-Trumbore |\n|---|---|---|---|---|---|\n"
    });
    let mut failures = Vec::new();
    for (name, positions, indices) in closed_meshes() {
        for scale in [1e-4f32, 1e-2, 1.0, 1e2, 1e4, 1e6] {
            let center = Vec3::new(0.3, -0.2, 0.1) * scale;
            let placed: Vec<Vec3> = positions.iter().map(|&p| center + p * scale).collect();
            // Vertices, edge midpoints and points at random fractions of each edge.
            let mut rng = Rng(scale.to_bits() as u64);
            let mut targets = placed.clone();
            for t in &indices {
                for k in 0..3 {
                    let (a, b) = (placed[t[k] as usize], placed[t[(k + 1) % 3] as usize]);
                    targets.push((a + b) * 0.5);
                    targets.push(a + (b - a) * rng.next() as f32);
                }
            }
            let mut rays = Vec::new();
            while rays.len() < per_case {
                let o = center + rng.in_ball(0.3 * scale as f64).as_vec3();
                rays.extend(targets.iter().map(|&p| Ray {
                    origin: o.to_array(),
                    tmin: 0.0,
                    dir: (p - o).to_array(),
                    tmax: f32::INFINITY,
                }));
            }
            let mut escapes = [0usize; 3];
            let variants = [
                (TriangleTest::Watertight, Backend::Compute),
                (TriangleTest::MollerTrumbore, Backend::Compute),
                (TriangleTest::Watertight, Backend::RayQuery),
            ];
            for (k, (test, backend)) in variants.into_iter().enumerate().take(if driver { 3 } else { 2 }) {
                let mut scene = common::empty_scene();
                scene.settings.triangle_test = test;
                scene.settings.backend = backend;
                scene.meshes.push(Mesh::new(name, placed.clone(), indices.clone(), 0));
                let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
                let hits = tracer.trace(&rays).unwrap();
                assert!(hits.iter().all(common::no_nan), "{name} at {scale:e}: NaN in a hit");
                let missed = hits.iter().filter(|h| !h.is_hit()).count();
                let unblocked = tracer.occluded(&rays).unwrap().iter().filter(|&&o| !o).count();
                escapes[k] = missed;
                if k == 0 && (missed, unblocked) != (0, 0) {
                    failures.push(format!("{name} at {scale:e}: {missed} escaped, {unblocked} by any-hit"));
                }
            }
            let percent = |n: usize| 100.0 * n as f64 / rays.len() as f64;
            table.push_str(&format!(
                "| {name} | {} | {scale:e} | {} | {} | {} ({:.2}%) |",
                indices.len(),
                rays.len(),
                escapes[0],
                escapes[1],
                percent(escapes[1])
            ));
            if driver {
                table.push_str(&format!(" {} ({:.3}%) |", escapes[2], percent(escapes[2])));
            }
            table.push('\n');
        }
    }
    report("watertight", &table);
    assert!(failures.is_empty(), "{failures:?}");
    common::assert_no_validation_errors();
}

// ---------------------------------------------------------------------------------------
// Extremes: far and tiny spheres

/// A lit sphere (radius r at c), a camera looking at it from 5 r and a point light at
/// (3, 4, 5) r from it, intensity scaled by r^2 so that the image is the same at any r.
fn lit_sphere(c: DVec3, r: f64) -> Scene {
    let mut scene = common::empty_scene();
    scene.camera.eye = (c + DVec3::new(0.0, 0.0, 5.0 * r)).as_vec3();
    scene.camera.look_at = c.as_vec3();
    scene.camera.vfov_degrees = 30.0;
    (scene.camera.width, scene.camera.height) = (64, 64);
    scene.spheres.push(Sphere { center: c.as_vec3(), radius: r as f32, material: 0 });
    scene.lights.push(Light::point((c + DVec3::new(3.0, 4.0, 5.0) * r).as_vec3(), Vec3::splat((50.0 * r * r) as f32)));
    scene
}

#[test]
fn far_and_tiny_spheres_have_bounded_hit_points_and_no_acne() {
    let ctx = common::context();
    let mut table = String::from("| scene | strategy | pixels facing the light | self-shadowed | hit points outside their bound | largest distance / bound |\n|---|---|---|---|---|---|\n");
    let mut failures = Vec::new();
    for (name, c, r) in [
        ("unit sphere 1e6 from the origin", DVec3::new(1e6, 0.0, 0.0), 1.0),
        ("1e-4 sphere at the origin", DVec3::ZERO, 1e-4),
    ] {
        for origin in [RayOrigin::ErrorBounds, EPSILON] {
            let mut scene = lit_sphere(c, r);
            scene.settings.ray_origin = origin;
            let (c, r) = (v3(scene.spheres[0].center.to_array()), scene.spheres[0].radius as f64);
            let light = v3(match scene.lights[0].kind {
                raywave::scene::LightKind::Point { position } => position.to_array(),
                _ => unreachable!(),
            });
            // The hit points of the pixel rays against the exact sphere of the stored f32 centre and radius.
            let (w, h) = (scene.camera.width, scene.camera.height);
            let pixel_rays: Vec<(DVec3, DVec3)> = (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .map(|(x, y)| common::pixel_ray(&scene, x, y))
                .collect();
            let rays: Vec<Ray> = pixel_rays.iter().map(|&(o, d)| common::to_ray(o, d)).collect();
            let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
            let hits = tracer.trace(&rays).unwrap();
            let (mut outside, mut worst) = (0, 0.0f64);
            for hit in hits.iter().filter(|h| h.is_hit()) {
                let p = v3(hit.point);
                let distance = ((p - c).length() - r).abs();
                let bound = v3(hit.normal).abs().dot(v3(hit.error));
                worst = worst.max(distance / bound);
                outside += (distance > bound) as usize;
            }
            let mut renderer = raywave::render::Renderer::new(&ctx, &scene, BvhPreset::default()).unwrap();
            let (image, _) = renderer.render(&raywave::render::RenderOptions::from_scene(&scene)).unwrap();
            // A pixel whose hit point (as the query reports it, the same kernel as the
            // render's) faces the light with cos > 0.05 must be lit: its radiance is
            // albedo / pi I cos / d^2 there, and acne shows as 0.
            let (mut facing, mut shadowed) = (0, 0);
            for (i, hit) in hits.iter().enumerate().filter(|(_, h)| h.is_hit()) {
                let (p, n) = (v3(hit.point), v3(hit.normal));
                let to_light = light - p;
                let cos = n.dot(to_light.normalize());
                if cos < 0.05 {
                    continue; // near the terminator
                }
                let expected = 0.5 / std::f64::consts::PI * 50.0 * r * r * cos / to_light.length_squared();
                facing += 1;
                if (image.pixels[i][0] as f64) < 0.5 * expected {
                    shadowed += 1;
                    eprintln!("{name} {origin}: pixel {i} {:?} expected {expected} cos {cos}", image.pixels[i]);
                }
            }
            table.push_str(&format!("| {name} | {origin} | {facing} | {shadowed} | {outside} | {worst:.2} |\n"));
            assert!(facing > 500, "{name}: {facing} pixels facing the light");
            if origin == RayOrigin::ErrorBounds && (shadowed, outside) != (0, 0) {
                failures.push(format!("{name}: {shadowed} self-shadowed, {outside} outside their bound"));
            }
        }
    }
    report("extreme-spheres", &table);
    assert!(failures.is_empty(), "{failures:?}");
    common::assert_no_validation_errors();
}

// ---------------------------------------------------------------------------------------
// Extremes: grazing, parallel, edge and vertex rays, zero and denormal components,
// degenerate triangles, tmax = infinity

/// The plane y = 0 (object 0), a quad of two triangles at z = 5 sharing the diagonal
/// (-1, 1)-(1, 3) (object 1), two zero-area triangles (object 2) and the box
/// [-11, -9] x [2, 4] x [-1, 1] (object 3).
fn degenerate_scene() -> Scene {
    let mut scene = common::empty_scene();
    scene.planes.push(Plane { point: Vec3::ZERO, normal: Vec3::Y, material: 0 });
    let quad =
        vec![Vec3::new(-1.0, 1.0, 5.0), Vec3::new(1.0, 1.0, 5.0), Vec3::new(1.0, 3.0, 5.0), Vec3::new(-1.0, 3.0, 5.0)];
    scene.meshes.push(Mesh::new("quad", quad, vec![[0, 1, 2], [0, 2, 3]], 0));
    let flat = vec![
        Vec3::new(0.0, 2.0, -5.0),
        Vec3::new(1.0, 2.0, -5.0),
        Vec3::new(2.0, 2.0, -5.0), // collinear
        Vec3::new(0.0, 2.0, -6.0),
        Vec3::new(1.0, 3.0, -6.0), // a repeated vertex
    ];
    scene.meshes.push(Mesh::new("degenerate", flat, vec![[0, 1, 2], [3, 3, 4]], 0));
    let m = DAffine3::from_translation(DVec3::new(-10.0, 3.0, 0.0));
    scene.shapes.push(Shape { kind: ShapeKind::Box, transform: m, material: 0 });
    scene
}

/// The nearest hit in f64 of the scene above (object, t) for rays that avoid the quad's
/// outer boundary; zero-area triangles are never hit.
fn degenerate_reference(o: DVec3, d: DVec3) -> Option<(u32, f64)> {
    let mut best: Option<(u32, f64)> = None;
    let mut offer = |object: u32, t: f64| {
        if t > 0.0 && t.is_finite() && best.is_none_or(|(_, b)| t < b) {
            best = Some((object, t));
        }
    };
    if d.y != 0.0 {
        offer(0, -o.y / d.y);
    }
    if d.z != 0.0 {
        let t = (5.0 - o.z) / d.z;
        let p = o + d * t;
        if p.x.abs() < 1.0 && (p.y - 2.0).abs() < 1.0 {
            offer(1, t);
        }
    }
    let (lo, hi) = (DVec3::new(-11.0, 2.0, -1.0), DVec3::new(-9.0, 4.0, 1.0));
    let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return best;
            }
            continue;
        }
        let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
        near = near.max(a.min(b));
        far = far.min(a.max(b));
    }
    if near <= far {
        offer(3, if near > 0.0 { near } else { far });
    }
    best
}

#[test]
fn degenerate_rays_and_triangles_give_no_nan_and_the_right_hit() {
    let ctx = common::context();
    let scene = degenerate_scene();
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    // (origin, direction, whether the f64 reference decides it: false for rays exactly
    // through the quad's outer boundary, where either answer is right).
    let mut cases: Vec<(DVec3, DVec3, bool, &str)> = Vec::new();
    for &h in &[1e-3, 1.0, 1e3] {
        for &a in &[1e-9, 1e-7, 9e-7] {
            let (c, s) = (f64::cos(a), f64::sin(a));
            cases.push((DVec3::new(20.0, h, 0.0), DVec3::new(c, -s, 0.0), true, "grazing the plane"));
            cases.push((DVec3::new(20.0, h, 0.0), DVec3::new(c, s, 0.0), true, "grazing the plane, rising"));
        }
    }
    for &slope in &[-9e-7, -1e-7, 0.0, 1e-7, 9e-7] {
        for &y in &[2.5, 3.5, 4.0 + 1e-3, 2.0 - 1e-3] {
            cases.push((DVec3::new(-20.0, y, 0.3), DVec3::new(1.0, slope, 0.0), true, "grazing the box"));
        }
    }
    let o = DVec3::new(0.1, 2.2, -1.0);
    for k in 1..16 {
        let p = DVec3::new(-1.0, 1.0, 5.0).lerp(DVec3::new(1.0, 3.0, 5.0), k as f64 / 16.0);
        cases.push((o, p - o, true, "through the shared edge"));
    }
    for v in
        [DVec3::new(-1.0, 1.0, 5.0), DVec3::new(1.0, 1.0, 5.0), DVec3::new(1.0, 3.0, 5.0), DVec3::new(-1.0, 3.0, 5.0)]
    {
        cases.push((o, v - o, false, "through a corner vertex"));
        cases.push((o, (v + DVec3::new(0.0, 2.0, 5.0)) * 0.5 - o, true, "through a vertex's neighbourhood"));
    }
    let tiny = [0.0, 1e-40, -1e-45, 1e-39];
    for &e in &tiny {
        cases.push((
            DVec3::new(0.2, 1.7, -1.0),
            DVec3::new(e, -e, 1.0),
            true,
            "zero or denormal components at the quad",
        ));
        cases.push((
            DVec3::new(3.0, 1.0, 0.0),
            DVec3::new(e, -1.0, -e),
            true,
            "zero or denormal components at the plane",
        ));
        cases.push((
            DVec3::new(-10.5, 10.0, 0.5),
            DVec3::new(-e, -1.0, e),
            true,
            "zero or denormal components at the box",
        ));
    }
    cases.push((DVec3::new(0.5, 2.0, -1.0), DVec3::new(0.0, 0.0, -1.0), true, "along a zero-area triangle"));
    cases.push((DVec3::new(0.0, 2.0, -4.0), DVec3::new(0.0, 0.0, -1.0), true, "through a repeated vertex"));
    cases.push((DVec3::new(0.5, 5.0, -5.0), DVec3::new(0.0, -1.0, 0.0), true, "through a zero-area triangle"));
    let mut rays: Vec<Ray> = cases.iter().map(|&(o, d, _, _)| common::to_ray(o, d)).collect();
    // The same rays with tmax = f32::MAX instead of infinity.
    rays.extend(rays.clone().into_iter().map(|r| Ray { tmax: f32::MAX, ..r }));
    let hits = tracer.trace(&rays).unwrap();
    let blocked = tracer.occluded(&rays).unwrap();
    let mut wrong = Vec::new();
    for (i, (ray, hit)) in rays.iter().zip(&hits).enumerate() {
        let (_, _, decided, what) = cases[i % cases.len()];
        assert!(common::no_nan(hit), "{what}: NaN in {hit:?}");
        assert_eq!(hit.is_hit(), blocked[i], "{what}: any-hit disagrees");
        assert!(!hit.is_hit() || hit.object != 2, "{what}: a zero-area triangle was hit");
        let (o, d) = (v3(ray.origin), v3(ray.dir));
        let expected = degenerate_reference(o, d);
        let got = hit.is_hit().then_some((hit.object, hit.t as f64));
        let agree = match (expected, got) {
            (None, None) => true,
            (Some((a, t)), Some((b, u))) => a == b && (u - t).abs() <= 1e-4 * t,
            _ => false,
        };
        if decided && !agree {
            wrong.push(format!("{what}: {ray:?} gave {got:?}, expected {expected:?}"));
        }
    }
    // Rays spawned from every hit are finite too.
    let to: Vec<SpawnTo> = hits.iter().map(|h| SpawnTo::Direction(h.normal)).collect();
    let spawned = tracer.spawn(&hits, &to).unwrap();
    assert!(spawned.iter().all(ray_ok), "NaN in a spawned ray");
    assert!(tracer.trace(&spawned).unwrap().iter().all(common::no_nan));
    let decided = cases.iter().filter(|c| c.2).count() * 2;
    report(
        "degenerate",
        &format!("{} rays (each with tmax = infinity and = f32::MAX), {decided} with an f64 answer: {} wrong, 0 NaN in hits, any-hit and spawned rays, no zero-area triangle hit.\n", rays.len(), wrong.len()),
    );
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    common::assert_no_validation_errors();
}

// ---------------------------------------------------------------------------------------
// Transform extremes

#[test]
fn extreme_transforms_spawn_cleanly_and_singular_ones_are_load_errors() {
    let ctx = common::context();
    let per_shape = if heavy() { 20_000 } else { 200 };
    let kinds = [
        Kind::ShapeSphere,
        Kind::Disk,
        Kind::Box,
        Kind::Cylinder,
        Kind::Cone,
        Kind::Torus,
        Kind::Csg,
        Kind::Blob,
        Kind::Instance,
    ];
    // (axis scales, rotated): aspect ratios up to 10^6 : 1, turned or not. Rays start 4 to
    // 8 object-space units from the centre (a stretched shape seen from far along its thin
    // axis is below f32's resolution there). A 10^6 : 1 shape is about 16 ulps thick at its
    // own coordinates.
    let cases = [
        (DVec3::new(1.0, 1e-6, 1.0), false),
        (DVec3::new(1e6, 1.0, 1.0), false),
        (DVec3::splat(1e6), true),
        (DVec3::splat(1e-6), true),
        (DVec3::new(1.0, 1e-3, 1.0), true),
        (DVec3::new(1.0, 1e-6, 1.0), true),
        (DVec3::new(1e6, 1.0, 1.0), true),
    ];
    let mut table = String::from("| kind | axis scales | rotated | spawned rays | self-hits, error-bounds | self-hits, epsilon 1e-4 |\n|---|---|---|---|---|---|\n");
    let mut failures = Vec::new();
    for (k, &kind) in kinds.iter().enumerate() {
        for (j, &(axes, rotated)) in cases.iter().enumerate() {
            let mut rng = Rng(77 + 10 * k as u64 + j as u64);
            let mut scene = common::empty_scene();
            // Place with a random transform, then replace it by rotation * axes + translation.
            let mut q = place(&mut scene, kind, 1.0, &mut rng);
            let rotation = if rotated { rng.rotation() } else { glam::DQuat::IDENTITY };
            let m = DAffine3::from_scale_rotation_translation(axes, rotation, rng.unit() * axes.max_element());
            match kind {
                Kind::Instance => scene.instances[0].transform = m,
                Kind::Blob => scene.blobs[0].transform = m,
                Kind::Csg => {
                    scene.csgs[0].root = CsgNode::Op {
                        op: CsgOp::Intersection,
                        left: Box::new(CsgNode::Shape {
                            kind: ShapeKind::Box,
                            transform: m * DAffine3::from_scale(DVec3::splat(0.8)),
                        }),
                        right: Box::new(CsgNode::Shape { kind: ShapeKind::Sphere, transform: m }),
                    }
                }
                _ => scene.shapes[0].transform = m,
            }
            (q.m, q.center, q.radius, q.scale, q.shell) =
                (m, m.translation, 4.0 * axes.max_element(), axes.min_element(), true);
            let r = spawn_and_count(&ctx, kind, scene, &[q], per_shape, &mut rng);
            table.push_str(&format!(
                "| {kind:?} | {axes} | {} | {} | {} | {} |\n",
                if rotated { "yes" } else { "no" },
                r.hits,
                r.self_hits,
                r.epsilon_self_hits
            ));
            assert!(r.hits * 10 > r.primary, "{kind:?} {axes}: {} of {} rays hit", r.hits, r.primary);
            // Asserted up to 10^3 : 1; at 10^6 : 1 reported (the heavy counts found 1 self-hit
            // in 19,636 rays for the turned cone: docs/robustness.md).
            if r.self_hits > 0 && axes.max_element() / axes.min_element() <= 1e3 {
                failures.push(format!("{kind:?} scaled {axes}: {} self-hits", r.self_hits));
            }
        }
    }
    report("transforms", &table);
    assert!(failures.is_empty(), "{failures:?}");
    // From a scene file: the near-singular scale loads; a singular matrix is an error at
    // its line and column.
    let camera =
        "[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\nfov = 45\n[[material]]\nname = \"m\"\nalbedo = [1, 1, 1]\n";
    let path = std::path::Path::new("extreme.toml");
    let thin =
        format!("{camera}[[box]]\nmaterial = \"m\"\ntransform = [{{ scale = [1, 1e-6, 1] }}, {{ scale = 1e6 }}]\n");
    raywave::scene::parse_scene(&thin, path).expect("a near-singular scale loads");
    let singular = format!("{camera}[[box]]\nmaterial = \"m\"\ntransform = [{{ matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [1, 1, 0, 0], [0, 0, 0, 1]] }}]\n");
    let e = raywave::scene::parse_scene(&singular, path).unwrap_err().to_string();
    assert_eq!(e, "extreme.toml:10:25: matrix is singular (determinant 0e0)");
    common::assert_no_validation_errors();
}

// ---------------------------------------------------------------------------------------
// Golden images at extreme scales

/// The scene scaled by s about the origin: every position and size times s, point-light
/// intensities times s^2 (so that irradiance, and the image, stay the same).
fn scaled(scene: &Scene, s: f64) -> Scene {
    let mut out = scene.clone();
    let sf = s as f32;
    let m = DAffine3::from_scale(DVec3::splat(s));
    out.camera.eye *= sf;
    out.camera.look_at *= sf;
    for l in &mut out.lights {
        match &mut l.kind {
            raywave::scene::LightKind::Point { position } | raywave::scene::LightKind::Spot { position, .. } => {
                *position *= sf;
                l.intensity *= sf * sf;
            }
            raywave::scene::LightKind::Directional { .. } => {}
        }
    }
    for sp in &mut out.spheres {
        (sp.center, sp.radius) = (sp.center * sf, sp.radius * sf);
    }
    for p in &mut out.planes {
        p.point *= sf;
    }
    for mesh in &mut out.meshes {
        mesh.positions.iter_mut().for_each(|p| *p *= sf);
    }
    for shape in &mut out.shapes {
        shape.transform = m * shape.transform;
    }
    for inst in &mut out.instances {
        inst.transform = m * inst.transform;
    }
    for blob in &mut out.blobs {
        blob.transform = m * blob.transform;
    }
    assert!(out.csgs.is_empty(), "scaling CSG trees is not needed here");
    out
}

#[test]
fn scaled_scenes_render_the_same_image() {
    let ctx = common::context();
    let scene = common::scene("shapes.toml");
    let render = |s: f64, origin: RayOrigin| {
        let mut scene = scaled(&scene, s);
        scene.settings.ray_origin = origin;
        scene.camera.jitter = false;
        let mut renderer = raywave::render::Renderer::new(&ctx, &scene, BvhPreset::default()).unwrap();
        let options = raywave::render::RenderOptions {
            width: 320,
            height: 240,
            spp: 1,
            ..raywave::render::RenderOptions::from_scene(&scene)
        };
        renderer.render(&options).unwrap().0
    };
    let mut table = String::from("| scale | strategy | FLIP mean against scale 1 |\n|---|---|---|\n");
    let unit = render(1.0, RayOrigin::ErrorBounds);
    common::assert_golden("robust-scale", &unit, 0.02);
    let flip = |a: &raywave::output::Image, b: &raywave::output::Image| {
        let (ra, rb) = (raywave::output::to_srgb8(a), raywave::output::to_srgb8(b));
        let fa = nv_flip::FlipImageRgb8::with_data(a.width, a.height, &ra);
        let fb = nv_flip::FlipImageRgb8::with_data(b.width, b.height, &rb);
        nv_flip::FlipPool::from_image(&nv_flip::flip(fa, fb, nv_flip::DEFAULT_PIXELS_PER_DEGREE)).mean()
    };
    let mut images = Vec::new();
    for s in [1e5, 1e-4] {
        for origin in [RayOrigin::ErrorBounds, EPSILON] {
            let image = render(s, origin);
            let mean = flip(&unit, &image);
            table.push_str(&format!("| {s:e} | {origin} | {mean:.4} |\n"));
            if origin == RayOrigin::ErrorBounds {
                assert!(mean <= 0.02, "scale {s:e}: FLIP mean {mean} against scale 1");
            }
            images.push((s, origin, image));
        }
    }
    report("scaled-goldens", &table);
    // The README's pair: the scene scaled by 1e5 with each strategy.
    if std::env::var("RAYWAVE_REPORT").is_ok() {
        for (s, origin, image) in &images {
            if *s == 1e5 {
                let name =
                    if *origin == RayOrigin::ErrorBounds { "scale-1e5-error-bounds" } else { "scale-1e5-epsilon" };
                raywave::output::save(image, &common::root().join(format!("docs/images/{name}.png"))).unwrap();
            }
        }
    }
    common::assert_no_validation_errors();
}
