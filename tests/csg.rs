//! CSG objects against a host f64 reference written here (span lists per primitive,
//! combined bottom-up by the set operations): trees over every closed shape kind, plain
//! and under random transforms (scale 1e-3 to 1e3 per axis, any rotation), >= 100,000
//! rays per case through `Tracer::trace` and `Tracer::occluded`; the span-limit error;
//! the die's golden image.
//!
//! A ray counts as near an edge (and is not compared) when moving it sideways by
//! delta = 1e-4 of the object's world size, in any of 8 directions, changes the
//! reference's hit or miss or the surface it hits (which primitive, which part, whether
//! flipped), moves the hit along the ray by more than 50 delta or turns its normal by
//! more than 0.05: silhouettes, the seams where one primitive's surface meets another's
//! and span boundaries that nearly coincide alike. Every other ray must agree on hit or
//! miss, t within 1e-4 relative, the unit normal within 1e-3 (flipped on subtracted
//! parts), the hit point and the object id; any-hit must agree with closest-hit.

mod common;

use glam::{DAffine3, DQuat, DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::scene::{transformed_bounds, Csg, CsgNode, CsgOp, ShapeKind};
use raywave::{Ray, Tracer};

use common::{empty_scene, Rng};

/// Random transforms for the CSG and blob tests.
impl Rng {
    /// translate * rotate * scale: an overall size log-uniform in [1e-3, 1e3] times a
    /// per-axis factor log-uniform in [1/10, 10], each axis clamped to [1e-3, 1e3].
    fn transform(&mut self) -> DAffine3 {
        let size = self.range(-3.0, 3.0);
        let scale = DVec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0))
            .map(|e| 10f64.powf((size + e).clamp(-3.0, 3.0)));
        let translation = self.unit() * self.range(0.0, 3.0) * scale.max_element();
        DAffine3::from_scale_rotation_translation(scale, self.rotation(), translation)
    }
}

/// The real roots of a t^2 + 2 b t + c, sorted (empty when none or degenerate).
fn quadratic(a: f64, b: f64, c: f64) -> Option<(f64, f64)> {
    let disc = b * b - a * c;
    if disc < 0.0 || a == 0.0 {
        return None;
    }
    let q = -(b + b.signum() * disc.sqrt());
    let (r0, r1) = (q / a, c / q);
    Some((r0.min(r1), r0.max(r1)))
}

/// A boundary of a span: t and its surface code (postfix node index * 16 + part * 2 +
/// flip), as the GPU encodes it.
type Boundary = (f64, u32);

const BIG: f64 = f64::INFINITY;

/// The slab |x| <= 1 along one axis: (lo, hi), the whole line or empty when parallel.
fn slab(o: f64, d: f64) -> (f64, f64) {
    if d == 0.0 {
        return if o.abs() <= 1.0 { (-BIG, BIG) } else { (1.0, -1.0) };
    }
    let (a, b) = ((-1.0 - o) / d, (1.0 - o) / d);
    (a.min(b), a.max(b))
}

/// A primitive's spans over the whole line (object space), as boundary pairs.
fn prim_spans(kind: ShapeKind, o: DVec3, d: DVec3, code: u32) -> Vec<Boundary> {
    let mut out = vec![];
    let mut push = |t0: f64, p0: u32, t1: f64, p1: u32| {
        if t0 <= t1 {
            out.push((t0, code + 2 * p0));
            out.push((t1, code + 2 * p1));
        }
    };
    match kind {
        ShapeKind::Sphere => {
            if let Some((t0, t1)) = quadratic(d.dot(d), o.dot(d), o.dot(o) - 1.0) {
                push(t0, 0, t1, 0);
            }
        }
        ShapeKind::Box => {
            let (mut near, mut far) = ((-BIG, 0), (BIG, 0));
            for k in 0..3 {
                let (lo, hi) = slab(o[k], d[k]);
                if lo > near.0 {
                    near = (lo, 2 * k as u32 + (d[k] > 0.0) as u32);
                }
                if hi < far.0 {
                    far = (hi, 2 * k as u32 + (d[k] <= 0.0) as u32);
                }
            }
            push(near.0, near.1, far.0, far.1);
        }
        ShapeKind::Cylinder => {
            let a = d.x * d.x + d.z * d.z;
            let body = if a > 0.0 {
                quadratic(a, o.x * d.x + o.z * d.z, o.x * o.x + o.z * o.z - 1.0)
            } else if o.x * o.x + o.z * o.z <= 1.0 {
                Some((-BIG, BIG))
            } else {
                None
            };
            if let Some((b0, b1)) = body {
                let y = slab(o.y, d.y);
                let (enter, leave) = if d.y > 0.0 { (2, 1) } else { (1, 2) };
                push(b0.max(y.0), if y.0 > b0 { enter } else { 0 }, b1.min(y.1), if y.1 < b1 { leave } else { 0 });
            }
        }
        ShapeKind::Cone => {
            let h = 1.0 - o.y;
            let a = d.x * d.x + d.z * d.z - 0.25 * d.y * d.y;
            let b = o.x * d.x + o.z * d.z + 0.25 * h * d.y;
            let c = o.x * o.x + o.z * o.z - 0.25 * h * h;
            let mut pieces = vec![];
            if a == 0.0 {
                if b > 0.0 {
                    pieces.push((-BIG, -c / (2.0 * b)));
                } else if b < 0.0 {
                    pieces.push((-c / (2.0 * b), BIG));
                } else if c <= 0.0 {
                    pieces.push((-BIG, BIG));
                }
            } else if let Some((r0, r1)) = quadratic(a, b, c) {
                if a > 0.0 {
                    pieces.push((r0, r1));
                } else {
                    pieces.push((-BIG, r0));
                    pieces.push((r1, BIG));
                }
            } else if a < 0.0 {
                pieces.push((-BIG, BIG));
            }
            let y = slab(o.y, d.y);
            let best = pieces
                .iter()
                .map(|&(lo, hi)| (lo.max(y.0), hi.min(y.1), lo, hi))
                .filter(|p| p.0 <= p.1)
                .max_by(|p, q| (p.1 - p.0).total_cmp(&(q.1 - q.0)));
            if let Some((t0, t1, lo, hi)) = best {
                let p0 = if y.0 > lo && d.y > 0.0 { 1 } else { 0 };
                let p1 = if y.1 < hi && d.y < 0.0 { 1 } else { 0 };
                push(t0, p0, t1, p1);
            }
        }
        ShapeKind::Torus { major_radius, minor_radius } => {
            let roots = common::torus_line_roots(o, d, major_radius as f64, minor_radius as f64);
            for pair in roots.chunks_exact(2) {
                push(pair[0], 0, pair[1], 0);
            }
        }
        ShapeKind::Disk => unreachable!("not closed"),
    }
    out
}

/// Combines two boundary lists by `op` (the GPU's merge, in f64).
fn combine(a: &[Boundary], b: &[Boundary], op: CsgOp) -> Vec<Boundary> {
    let (mut i, mut j, mut in_a, mut in_b, mut inside) = (0, 0, false, false, false);
    let mut out = vec![];
    while i < a.len() || j < b.len() {
        let from_a = j >= b.len() || (i < a.len() && a[i].0 <= b[j].0);
        let (t, s) = if from_a {
            in_a = i % 2 == 0;
            i += 1;
            a[i - 1]
        } else {
            in_b = j % 2 == 0;
            j += 1;
            (b[j - 1].0, b[j - 1].1 ^ (op == CsgOp::Difference) as u32)
        };
        let now = match op {
            CsgOp::Union => in_a || in_b,
            CsgOp::Intersection => in_a && in_b,
            CsgOp::Difference => in_a && !in_b,
        };
        if now != inside {
            out.push((t, s));
            inside = now;
        }
    }
    out
}

/// The tree's primitives in postfix order, with the index each has among all records.
struct Prim {
    kind: ShapeKind,
    to_object: DAffine3,
    index: u32,
}

fn prims(node: &CsgNode, next: &mut u32, out: &mut Vec<Prim>) {
    match node {
        CsgNode::Shape { kind, transform } => {
            out.push(Prim { kind: *kind, to_object: transform.inverse(), index: *next });
            *next += 1;
        }
        CsgNode::Op { left, right, .. } => {
            prims(left, next, out);
            prims(right, next, out);
            *next += 1;
        }
    }
}

struct Reference {
    root: CsgNode,
    prims: Vec<Prim>,
}

impl Reference {
    fn new(root: &CsgNode) -> Reference {
        let mut v = vec![];
        prims(root, &mut 0, &mut v);
        Reference { root: root.clone(), prims: v }
    }

    fn spans(&self, node: &CsgNode, o: DVec3, d: DVec3, next: &mut usize) -> Vec<Boundary> {
        match node {
            CsgNode::Shape { kind, .. } => {
                let p = &self.prims[*next];
                *next += 1;
                prim_spans(*kind, p.to_object.transform_point3(o), p.to_object.transform_vector3(d), p.index * 16)
            }
            CsgNode::Op { op, left, right } => {
                let a = self.spans(left, o, d, next);
                let b = self.spans(right, o, d, next);
                combine(&a, &b, *op)
            }
        }
    }

    /// The closest boundary at t > 0: (t, unit world normal, surface code).
    fn hit(&self, o: DVec3, d: DVec3) -> Option<(f64, DVec3, u32)> {
        let list = self.spans(&self.root, o, d, &mut 0);
        let &(t, code) = list.iter().find(|b| b.0 > 0.0)?;
        let p = self.prims.iter().find(|p| p.index == code / 16).unwrap();
        let q = p.to_object.transform_point3(o + t * d);
        let part = (code / 2) % 8;
        let n = match p.kind {
            ShapeKind::Sphere => q,
            ShapeKind::Box => {
                let mut n = DVec3::ZERO;
                n[(part / 2) as usize] = if part % 2 == 0 { 1.0 } else { -1.0 };
                n
            }
            ShapeKind::Cylinder => match part {
                0 => DVec3::new(q.x, 0.0, q.z),
                1 => DVec3::Y,
                _ => -DVec3::Y,
            },
            ShapeKind::Cone => {
                if part == 0 {
                    DVec3::new(q.x, 0.25 * (1.0 - q.y), q.z)
                } else {
                    -DVec3::Y
                }
            }
            ShapeKind::Torus { major_radius, .. } => {
                let k = 1.0 - major_radius as f64 / (q.x * q.x + q.z * q.z).sqrt();
                DVec3::new(q.x * k, q.y, q.z * k)
            }
            ShapeKind::Disk => unreachable!(),
        };
        let sign = if code & 1 == 1 { -1.0 } else { 1.0 };
        Some((t, sign * (p.to_object.matrix3.transpose() * n).normalize(), code))
    }
}

/// The world bounding box of a tree's primitives: (centre, half diagonal).
fn world_size(root: &CsgNode) -> (DVec3, f64) {
    let (mut wlo, mut whi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    let mut stack = vec![root];
    while let Some(n) = stack.pop() {
        match n {
            CsgNode::Shape { kind, transform } => {
                let (lo, hi) = kind.bounds();
                let (a, b) = transformed_bounds(transform, DVec3::from(lo), DVec3::from(hi));
                (wlo, whi) = (wlo.min(a), whi.max(b));
            }
            CsgNode::Op { left, right, .. } => {
                stack.push(left);
                stack.push(right);
            }
        }
    }
    ((wlo + whi) * 0.5, (whi - wlo).length() * 0.5)
}

#[derive(Default, Debug)]
struct Counts {
    rays: usize,
    compared: usize,
    hits: usize,
    flipped: usize,       // hits on a subtracted surface
    loose_normals: usize, // normals off by 1e-3 to 2e-3
}

impl Counts {
    fn add(&mut self, seen: common::Compared) {
        (self.rays, self.compared, self.hits) =
            (self.rays + seen.rays, self.compared + seen.compared, self.hits + seen.hits);
    }
}

fn check_tree(ctx: &raywave::gpu::Context, root: &CsgNode, rays: &[Ray], counts: &mut Counts) {
    let mut scene = empty_scene();
    scene.csgs.push(Csg { root: root.clone(), material: 0 });
    let reference = Reference::new(root);
    let delta = 1e-4 * world_size(root).1;
    let mut seen = common::Compared::default();
    let no_skip = |_: DVec3, _: DVec3, _: &common::Exact<u32>| false;
    common::compare_with_reference(
        ctx,
        &scene,
        rays,
        delta,
        &mut seen,
        |o, d| reference.hit(o, d),
        no_skip,
        |ray, hit, _, _, normal, &code| {
            // f32 rounding through a transform of aspect ratio up to 100 can turn a torus
            // normal by a little more than 1e-3 (seen: 1 ray in 16,000 hits, 1.15e-3); allow
            // 1 in 5,000 hits up to 2e-3, none beyond.
            let n = Vec3::from(hit.normal).as_dvec3();
            let error = (n - normal).length();
            assert!(error < 2e-3, "normal {n} vs {normal} (surface {code}), {ray:?}");
            counts.loose_normals += (error >= 1e-3) as usize;
            counts.flipped += (code & 1) as usize;
        },
    );
    counts.add(seen);
}

/// `n` rays from a shell of 3 to 6 times the tree's world size around its centre, aimed
/// at points within 0.8 of its size from the centre.
fn rays_at(root: &CsgNode, n: usize, rng: &mut Rng) -> Vec<Ray> {
    let (center, size) = world_size(root);
    (0..n)
        .map(|_| {
            let o = center + rng.unit() * size * rng.range(3.0, 6.0);
            let target = center + rng.unit() * size * rng.range(0.0, 0.8);
            common::to_ray(o, target - o)
        })
        .collect()
}

fn shape(kind: ShapeKind, transform: DAffine3) -> CsgNode {
    CsgNode::Shape { kind, transform }
}

fn op(op: CsgOp, left: CsgNode, right: CsgNode) -> CsgNode {
    CsgNode::Op { op, left: Box::new(left), right: Box::new(right) }
}

fn at(scale: f64, x: f64, y: f64, z: f64) -> DAffine3 {
    DAffine3::from_scale_rotation_translation(DVec3::splat(scale), DQuat::IDENTITY, DVec3::new(x, y, z))
}

/// A die-like tree, left deep: (box & sphere) - sphere - cylinder (a hole through it).
fn die_tree() -> CsgNode {
    let rounded = op(
        CsgOp::Intersection,
        shape(ShapeKind::Box, DAffine3::IDENTITY),
        shape(ShapeKind::Sphere, at(1.35, 0.0, 0.0, 0.0)),
    );
    let dimple = op(CsgOp::Difference, rounded, shape(ShapeKind::Sphere, at(0.5, 0.0, 0.2, 1.0)));
    let hole = DAffine3::from_scale_rotation_translation(
        DVec3::new(0.3, 2.0, 0.3),
        DQuat::from_rotation_z(0.4),
        DVec3::new(0.3, 0.0, 0.0),
    );
    op(CsgOp::Difference, dimple, shape(ShapeKind::Cylinder, hole))
}

/// A right-nested tree over every closed kind: (torus | cone) - (box & sphere), with the
/// torus's two spans and a nested intersection on the subtracted side.
fn mixed_tree() -> CsgNode {
    let torus = shape(ShapeKind::Torus { major_radius: 1.0, minor_radius: 0.35 }, DAffine3::from_rotation_x(0.3));
    let cone = shape(
        ShapeKind::Cone,
        DAffine3::from_scale_rotation_translation(
            DVec3::new(0.6, 1.2, 0.6),
            DQuat::IDENTITY,
            DVec3::new(0.0, 0.3, 0.0),
        ),
    );
    let cutter = op(
        CsgOp::Intersection,
        shape(
            ShapeKind::Box,
            DAffine3::from_scale_rotation_translation(
                DVec3::splat(0.7),
                DQuat::from_rotation_y(0.5),
                DVec3::new(0.8, 0.4, 0.6),
            ),
        ),
        shape(ShapeKind::Sphere, at(0.9, 0.7, 0.4, 0.6)),
    );
    op(CsgOp::Difference, op(CsgOp::Union, torus, cone), cutter)
}

/// `tree` with `m` applied to every primitive (m * transform).
fn moved(node: &CsgNode, m: DAffine3) -> CsgNode {
    match node {
        CsgNode::Shape { kind, transform } => shape(*kind, m * *transform),
        CsgNode::Op { op: o, left, right } => op(*o, moved(left, m), moved(right, m)),
    }
}

const RAYS_PER_CASE: usize = 100_000;

fn plain_case(tree: CsgNode, seed: u64) {
    let ctx = common::context();
    let mut rng = Rng(seed);
    let mut counts = Counts::default();
    check_tree(&ctx, &tree, &rays_at(&tree, RAYS_PER_CASE, &mut rng), &mut counts);
    eprintln!("{counts:?}");
    assert_eq!(counts.loose_normals, 0, "{counts:?}");
    assert!(
        counts.compared > counts.rays * 8 / 10 && counts.hits > counts.rays / 10 && counts.flipped > 100,
        "{counts:?}"
    );
    common::assert_no_validation_errors();
}

fn transformed_case(tree: CsgNode, seed: u64) {
    let ctx = common::context();
    let mut rng = Rng(seed);
    let mut counts = Counts::default();
    for _ in 0..10 {
        let t = moved(&tree, rng.transform());
        let rays = rays_at(&t, RAYS_PER_CASE / 10, &mut rng);
        check_tree(&ctx, &t, &rays, &mut counts);
    }
    eprintln!("transformed: {counts:?}");
    assert!(counts.loose_normals * 5000 <= counts.hits, "{counts:?}");
    assert!(counts.compared > counts.rays / 3 && counts.hits > counts.rays / 20 && counts.flipped > 100, "{counts:?}");
    common::assert_no_validation_errors();
}

#[test]
fn csg_die_tree() {
    plain_case(die_tree(), 1);
}

#[test]
fn csg_die_tree_transformed() {
    transformed_case(die_tree(), 2);
}

#[test]
fn csg_mixed_tree() {
    plain_case(mixed_tree(), 3);
}

#[test]
fn csg_mixed_tree_transformed() {
    transformed_case(mixed_tree(), 4);
}

/// Rays that start inside a CSG object hit the exit first; a finite tmax limits any-hit.
#[test]
fn csg_rays_from_inside_and_short_rays() {
    let ctx = common::context();
    let mut scene = empty_scene();
    scene.csgs.push(Csg { root: die_tree(), material: 0 });
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    let reference = Reference::new(&die_tree());
    let mut rng = Rng(5);
    let mut rays = vec![];
    for _ in 0..2000 {
        let o = rng.unit() * rng.range(0.0, 0.25) + DVec3::new(-0.6, 0.0, -0.3);
        rays.push(common::to_ray(o, rng.unit()));
    }
    let hits = tracer.trace(&rays).unwrap();
    let mut short = vec![];
    for (ray, hit) in rays.iter().zip(&hits) {
        let (o, d) = (Vec3::from(ray.origin).as_dvec3(), Vec3::from(ray.dir).as_dvec3());
        let (t, normal, _) = reference.hit(o, d).expect("inside: the exit");
        assert!(hit.is_hit() && ((hit.t as f64) - t).abs() <= 1e-4 * t.max(1e-3), "{hit:?} vs {t}");
        assert!((Vec3::from(hit.normal).as_dvec3() - normal).length() < 1e-3 || normal.dot(d) < 1e-3);
        short.push(Ray { tmax: hit.t * 0.99, ..*ray });
        short.push(Ray { tmax: hit.t * 1.01, ..*ray });
    }
    let occluded = tracer.occluded(&short).unwrap();
    for (k, &blocked) in occluded.iter().enumerate() {
        assert_eq!(blocked, k % 2 == 1, "{:?}", short[k]);
    }
    common::assert_no_validation_errors();
}

#[test]
fn span_limit_is_a_scene_error() {
    let head =
        "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n[[material]]\nname = \"a\"\nalbedo = [1, 1, 1]\n";
    let t = "{ shape = \"torus\", major_radius = 1, minor_radius = 0.2 }";
    // Four tori: 8 spans, the limit; a fifth makes 10.
    let four = format!("{{ op = \"union\", left = {{ op = \"union\", left = {t}, right = {t} }}, right = {{ op = \"union\", left = {t}, right = {t} }} }}");
    let ok = format!(
        "{head}[[csg]]\nmaterial = \"a\"\nop = \"intersection\"\nleft = {four}\nright = {{ shape = \"box\" }}\n"
    );
    assert!(raywave::scene::parse_scene(&ok, std::path::Path::new("ok.toml")).is_ok());
    let bad = format!("{head}[[csg]]\nmaterial = \"a\"\nop = \"union\"\nleft = {four}\nright = {t}\n");
    match raywave::scene::parse_scene(&bad, std::path::Path::new("/scenes/bad.toml")) {
        Err(raywave::Error::Scene { line, col, msg, path }) => {
            assert_eq!((line, col), (10, 6), "{msg}");
            assert!(msg.starts_with("this CSG node can need 10 ray-interval spans, more than the 8"), "{msg}");
            assert!(path.ends_with("bad.toml"));
        }
        other => panic!("expected a scene error, got {other:?}"),
    }
}

#[test]
fn golden_csg() {
    common::assert_golden("csg", &common::render_example("csg.toml", 160, 120, 2), 0.02);
}

// ---- Blobby objects ----

use raywave::scene::{Ball, Blob};

/// The f64 reference of a blob in object space: along o + t d the field is, between
/// consecutive entries and exits of the balls' spheres of influence, a polynomial of
/// degree 6 in t (each ball's (1 - r^2 / R^2)^3, r^2 quadratic in t); the first real root
/// of F - T beyond t = 0 is found piece by piece by root isolation (the derivatives'
/// roots split each piece into monotone parts) and bisection in f64: dense and exact,
/// with no step that could pass over a thin part.
fn blob_reference(blob: &Blob, o: DVec3, d: DVec3) -> Option<(f64, DVec3)> {
    let t_of = |b: &Ball| {
        let c = b.center.as_dvec3();
        let r = b.radius as f64;
        let oc = o - c;
        let (a, bb, cc) = (d.dot(d), oc.dot(d), oc.dot(oc) - r * r);
        let disc = bb * bb - a * cc;
        (disc > 0.0).then(|| ((-bb - disc.sqrt()) / a, (-bb + disc.sqrt()) / a))
    };
    let spans: Vec<(usize, f64, f64)> =
        blob.balls.iter().enumerate().filter_map(|(i, b)| t_of(b).map(|(t0, t1)| (i, t0, t1))).collect();
    let mut cuts: Vec<f64> = spans.iter().flat_map(|s| [s.1, s.2]).filter(|&t| t > 0.0).collect();
    cuts.push(0.0);
    cuts.sort_by(f64::total_cmp);
    let threshold = blob.threshold as f64;
    for w in cuts.windows(2) {
        let (lo, hi) = (w[0], w[1]);
        let mid = 0.5 * (lo + hi);
        // F - T on this piece: sum over the balls whose sphere holds the piece.
        let mut poly = [0.0f64; 7];
        poly[0] = -threshold;
        for &(i, t0, t1) in &spans {
            if !(t0 <= mid && mid <= t1) {
                continue;
            }
            let b = &blob.balls[i];
            let (c, r2, wt) = (b.center.as_dvec3(), (b.radius as f64).powi(2), b.weight as f64);
            // Expanded about the piece's start, in the distance s along the unit direction
            // (t = lo + s / |d|), so that the coefficients stay well scaled:
            // u(s) = 1 - |oc + s dn|^2 / R^2 = g + h s + k s^2.
            let dn = d.normalize();
            let oc = o + lo * d - c;
            let (g, h, k) = (1.0 - oc.dot(oc) / r2, -2.0 * oc.dot(dn) / r2, -1.0 / r2);
            let u = [g, h, k];
            let mut u2 = [0.0; 5];
            for (x, ux) in u.iter().enumerate() {
                for (y, uy) in u.iter().enumerate() {
                    u2[x + y] += ux * uy;
                }
            }
            for (x, ux) in u2.iter().enumerate() {
                for (y, uy) in u.iter().enumerate() {
                    poly[x + y] += wt * ux * uy;
                }
            }
        }
        let dl = d.length();
        let root = common::poly_roots(&poly, 0.0, (hi - lo) * dl).into_iter().map(|s| lo + s / dl).find(|&t| t > 0.0);
        if let Some(t) = root {
            let p = o + t * d;
            let mut grad = DVec3::ZERO;
            for b in &blob.balls {
                let q = p - b.center.as_dvec3();
                let r2 = (b.radius as f64).powi(2);
                let x = 1.0 - q.length_squared() / r2;
                if x > 0.0 {
                    grad += -6.0 * b.weight as f64 * x * x / r2 * q;
                }
            }
            return Some((t, -grad));
        }
    }
    None
}

struct BlobRef {
    blob: Blob,
    to_object: DAffine3,
}

impl BlobRef {
    /// The cosine between the object-space ray and the object-space normal at the hit.
    fn object_cos(&self, o: DVec3, d: DVec3) -> f64 {
        let (oo, od) = (self.to_object.transform_point3(o), self.to_object.transform_vector3(d));
        blob_reference(&self.blob, oo, od).map_or(1.0, |(_, n)| n.normalize().dot(od.normalize()))
    }

    fn hit(&self, o: DVec3, d: DVec3) -> Option<(f64, DVec3)> {
        let (oo, od) = (self.to_object.transform_point3(o), self.to_object.transform_vector3(d));
        blob_reference(&self.blob, oo, od).map(|(t, n)| (t, (self.to_object.matrix3.transpose() * n).normalize()))
    }
}

/// (world centre, world size) of a blob: its balls' spheres through the transform.
fn blob_size(blob: &Blob) -> (DVec3, f64) {
    let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    for b in &blob.balls {
        let r = DVec3::splat(b.radius as f64);
        let (a, z) = transformed_bounds(&blob.transform, b.center.as_dvec3() - r, b.center.as_dvec3() + r);
        (lo, hi) = (lo.min(a), hi.max(z));
    }
    ((lo + hi) * 0.5, (hi - lo).length() * 0.5)
}

fn check_blob(ctx: &raywave::gpu::Context, blob: &Blob, rays: &[Ray], counts: &mut Counts) {
    let mut scene = empty_scene();
    scene.blobs.push(blob.clone());
    let reference = BlobRef { blob: blob.clone(), to_object: blob.transform.inverse() };
    let size = blob_size(blob).1;
    let exact = |o, d| reference.hit(o, d).map(|(t, n)| (t, n, ()));
    // A grazing hit in object space (where the field is defined and evaluated in f32)
    // is a silhouette too, however the transform tilts it in the world.
    let grazing = |o, d, e: &common::Exact<()>| e.is_some() && reference.object_cos(o, d).abs() < 0.02;
    let mut seen = common::Compared::default();
    common::compare_with_reference(
        ctx,
        &scene,
        rays,
        1e-4 * size,
        &mut seen,
        exact,
        grazing,
        |ray, hit, o, _, normal, _| {
            // The f32 hit point o + t d is off by ~eps |o|, which tilts the normal by up to
            // ~100x that over the blob's size where the field bends fast: allowed for rays
            // from far away.
            let n = Vec3::from(hit.normal).as_dvec3();
            let tolerance = 1e-3 + 100.0 * f32::EPSILON as f64 * o.length() / size;
            assert!((n - normal).length() < tolerance, "normal {n} vs {normal}, {ray:?}");
        },
    );
    counts.add(seen);
}

fn blob_rays(blob: &Blob, n: usize, rng: &mut Rng) -> Vec<Ray> {
    let (center, size) = blob_size(blob);
    (0..n)
        .map(|_| {
            let o = center + rng.unit() * size * rng.range(3.0, 6.0);
            let target = center + rng.unit() * size * rng.range(0.0, 0.7);
            common::to_ray(o, target - o)
        })
        .collect()
}

/// Five balls of different radii and weights (one negative), merging.
fn test_blob() -> Blob {
    let ball = |x: f32, y: f32, z: f32, radius: f32, weight: f32| Ball { center: Vec3::new(x, y, z), radius, weight };
    Blob {
        balls: vec![
            ball(-0.8, 0.0, 0.0, 1.0, 1.0),
            ball(0.5, 0.3, 0.0, 0.8, 1.0),
            ball(0.0, -0.6, 0.4, 0.7, 1.5),
            ball(0.3, 0.9, -0.3, 0.6, 0.8),
            ball(-0.3, 0.1, 0.7, 0.5, -0.6),
        ],
        threshold: 0.3,
        transform: DAffine3::IDENTITY,
        material: 0,
    }
}

#[test]
fn blob_against_reference() {
    let ctx = common::context();
    let mut rng = Rng(11);
    let blob = test_blob();
    let mut counts = Counts::default();
    check_blob(&ctx, &blob, &blob_rays(&blob, RAYS_PER_CASE, &mut rng), &mut counts);
    eprintln!("blob: {counts:?}");
    assert!(counts.compared > counts.rays * 8 / 10 && counts.hits > counts.rays / 10, "{counts:?}");
    common::assert_no_validation_errors();
}

#[test]
fn blob_transformed() {
    let ctx = common::context();
    let mut rng = Rng(12);
    let mut counts = Counts::default();
    for _ in 0..10 {
        let blob = Blob { transform: rng.transform(), ..test_blob() };
        let rays = blob_rays(&blob, RAYS_PER_CASE / 10, &mut rng);
        check_blob(&ctx, &blob, &rays, &mut counts);
    }
    eprintln!("blob transformed: {counts:?}");
    assert!(counts.compared > counts.rays / 3 && counts.hits > counts.rays / 20, "{counts:?}");
    common::assert_no_validation_errors();
}

/// Rays from 1,000 to 3,000 blob sizes away: there the march's smallest step (a fraction
/// of the span between the balls' spheres) is below f32's resolution of t, and a march
/// that does not advance by at least one representable t stalls and misses.
#[test]
fn blob_seen_from_far_away() {
    let ctx = common::context();
    let mut rng = Rng(14);
    let blob = test_blob();
    let (center, size) = blob_size(&blob);
    let rays: Vec<Ray> = (0..10_000)
        .map(|_| {
            let o = center + rng.unit() * size * rng.range(1000.0, 3000.0);
            let target = center + rng.unit() * size * rng.range(0.0, 0.5);
            common::to_ray(o, target - o)
        })
        .collect();
    let mut counts = Counts::default();
    check_blob(&ctx, &blob, &rays, &mut counts);
    eprintln!("blob from far away: {counts:?}");
    assert!(counts.hits > counts.rays / 2, "{counts:?}");
    common::assert_no_validation_errors();
}

/// Two balls of radius 1, 1.6 apart, with the threshold just under the field at the
/// midpoint (2 (1 - 0.64)^3 = 0.0933): a neck far thinner than a ball's radius. Rays
/// across the neck must all hit it, though marching in steps of the ball radius from
/// the spheres' entry would step over it.
#[test]
fn blob_thin_neck() {
    let ctx = common::context();
    let ball = |x: f32| Ball { center: Vec3::new(x, 0.0, 0.0), radius: 1.0, weight: 1.0 };
    let blob =
        Blob { balls: vec![ball(-0.8), ball(0.8)], threshold: 0.093, transform: DAffine3::IDENTITY, material: 0 };
    let reference = BlobRef { blob: blob.clone(), to_object: DAffine3::IDENTITY };
    let mut rng = Rng(13);
    let mut rays = vec![];
    let mut widths = vec![];
    while rays.len() < 10_000 {
        // From far off the axis, aimed at the neck (x near 0, within its radius).
        let angle = rng.range(0.0, std::f64::consts::TAU);
        let o = DVec3::new(rng.range(-0.01, 0.01), 4.0 * angle.cos(), 4.0 * angle.sin());
        let target = DVec3::new(rng.range(-0.01, 0.01), rng.range(-0.02, 0.02), rng.range(-0.02, 0.02));
        let d = target - o;
        let Some((t, _)) = reference.hit(o, d) else { continue };
        // The chord of the neck along this ray: the exit, traced from just inside.
        let inside = o + (t + 1e-9) * d;
        let exit = reference.hit(inside, d).map(|h| h.0).unwrap_or(0.0);
        let chord = exit * d.length();
        // Fixed steps of the radius from the sphere entry: the samples F - T.
        let entry = reference.blob.balls.iter().map(|b| {
            let oc = o - b.center.as_dvec3();
            let (a, bb, cc) = (d.dot(d), oc.dot(d), oc.dot(oc) - 1.0);
            (-bb - (bb * bb - a * cc).max(0.0).sqrt()) / a
        });
        let start = entry.fold(f64::INFINITY, f64::min);
        let field = |p: DVec3| -> f64 {
            blob.balls.iter().map(|b| (1.0 - (p - b.center.as_dvec3()).length_squared()).max(0.0).powi(3)).sum()
        };
        let marched_hit = (0..8).any(|k| field(o + (start + k as f64 / d.length()) * d) > 0.093);
        assert!(!marched_hit || chord > 0.0, "setup");
        if !marched_hit {
            widths.push(chord);
            rays.push(common::to_ray(o, d));
        }
    }
    let widest = widths.iter().cloned().fold(0.0, f64::max);
    assert!(widest < 0.2, "the neck is thin: chords up to {widest}");
    let mut scene = empty_scene();
    scene.blobs.push(blob.clone());
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    let hits = tracer.trace(&rays).unwrap();
    let occluded = tracer.occluded(&rays).unwrap();
    for ((ray, hit), blocked) in rays.iter().zip(&hits).zip(occluded) {
        let (o, d) = (Vec3::from(ray.origin).as_dvec3(), Vec3::from(ray.dir).as_dvec3());
        let (t, normal) = reference.hit(o, d).unwrap();
        assert!(hit.is_hit() && blocked, "the neck was stepped over: {ray:?}");
        assert!(((hit.t as f64) - t).abs() <= 1e-4 * t, "t = {} vs {t}", hit.t);
        assert!((Vec3::from(hit.normal).as_dvec3() - normal).length() < 1e-3);
    }
    common::assert_no_validation_errors();
}

#[test]
fn blob_scene_errors() {
    let head =
        "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n[[material]]\nname = \"a\"\nalbedo = [1, 1, 1]\n";
    let err = |body: &str| match raywave::scene::parse_scene(&format!("{head}{body}"), std::path::Path::new("b.toml")) {
        Err(raywave::Error::Scene { line, col, msg, .. }) => format!("{line}:{col}: {msg}"),
        other => panic!("expected an error, got {other:?}"),
    };
    assert_eq!(
        err("[[blob]]\nthreshold = 0\nballs = [{ center = [0, 0, 0], radius = 1 }]\nmaterial = \"a\"\n"),
        "9:13: threshold must be > 0, got 0"
    );
    assert_eq!(
        err("[[blob]]\nthreshold = 1\nballs = [{ center = [0, 0, 0], radius = -1 }]\nmaterial = \"a\"\n"),
        "10:41: radius must be > 0, got -1"
    );
    assert_eq!(err("[[blob]]\nthreshold = 1\nballs = []\nmaterial = \"a\"\n"), "10:9: a blob needs at least one ball");
}

#[test]
fn golden_blobs() {
    common::assert_golden("blobs", &common::render_example("blobs.toml", 160, 120, 2), 0.02);
}
