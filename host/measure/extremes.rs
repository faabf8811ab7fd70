//! Exact at the extremes (issue 11): families of rays at far, tiny, grazing and badly
//! scaled configurations, their answers computed on the CPU in higher precision than the
//! mode under test, and the scoring of a tracer's hits into the columns of
//! `docs/robustness.md` (wrong hit or miss, t outside tolerance, wrong object, normal
//! error, NaN, self-hits, differences under direction scaling).
//!
//! Every input is exactly representable in f32 (positions, radii, transforms whose linear
//! part and translation are f32 values with an exactly representable inverse), so the
//! reference answers the question the tracer was asked, not a nearby one. The reference
//! takes the ray into each object's frame in f64 (differences of f32 values are exact
//! there), solves in f64 with error-free transformations where cancellation matters (the
//! discriminant, the plane's distance), and reports with each hit the sensitivity of its t
//! to relative perturbations of the problem's coefficients (a root's condition number).
//!
//! Three modes are scored: the tracer in f32, the tracer in f64 (`[render] precision =
//! "f64"`), and the textbook formulas emulated on the CPU in f32 (`naive`).
//!
//! The ambiguity rule (the only excuse): a ray is ambiguous when the exact answer changes
//! (hit or miss, object, primitive, or face of the object) for some sideways shift of its
//! origin by `AMBIGUITY_ULPS * 2^-53 * S`, S the distance of the origin from the object's
//! anchor (its centre, translation, first vertex or point): the reference's own error
//! bound, in every mode. Or when a second surface lies within the mode's t tolerance of
//! the first. Failures of rays within the same shift scaled to the mode's roundoff (2^-24
//! for f32: the error any f32 test makes taking the ray into the object's frame) are not
//! excused but counted apart ("within f32 rounding").
//!
//! This module imports `workloads` only of the measurement files.

use super::workloads::SplitMix64;
use crate::bvh::BvhPreset;
use crate::gpu::Context;
use crate::layout::{Hit, Ray};
use crate::scene::{
    Ball, Blob, Csg, CsgNode, CsgOp, Implicit, Instance, Mesh, ObjectRef, Plane, Precision, RayOrigin, Scene, Shape,
    ShapeKind, Sphere, TriangleTest,
};
use crate::{SpawnTo, Tracer};
use glam::{DAffine3, DMat3, DVec3, Vec3};

/// Sideways shifts of this many units of roundoff times the origin's distance from the
/// object's anchor make a ray ambiguous (see the module's documentation).
pub const AMBIGUITY_ULPS: f64 = 8.0;
/// Relative t tolerance of the f32 modes (about 168 ulps), times (t + the root's
/// sensitivity) on curved surfaces.
pub const T_TOL_F32: f64 = 1e-5;
/// Relative t tolerance of the f64 mode beyond the final rounding of t to f32 (one f32 ulp).
pub const T_TOL_F64: f64 = 1e-12;
/// A normal further than this from the reference's (radians) is wrong.
pub const NORMAL_TOL: f64 = 1e-3;

const U32: f64 = 5.960464477539063e-8; // 2^-24
const U64: f64 = 1.1102230246251565e-16; // 2^-53

// ---------------------------------------------------------------------------------------
// Objects

/// One object of a family, in exactly representable data.
#[derive(Clone, Debug)]
pub enum Obj {
    /// A world-space `[[sphere]]`.
    Sphere { c: Vec3, r: f32 },
    /// An infinite plane through `p` with normal `n` (f32, a fixed point of `normalize`).
    Plane { p: Vec3, n: Vec3 },
    /// One world-space mesh (triangles of its own).
    Mesh { v: Vec<Vec3>, tris: Vec<[u32; 3]> },
    /// An analytic shape placed by `m` (object to world).
    Shape { kind: ShapeKind, m: DAffine3 },
    /// A unit icosphere (1 subdivision) instanced by `m`.
    Instance { m: DAffine3 },
    /// The box [-0.8, 0.8]^3 intersected with the unit sphere, placed by `m`.
    Csg { m: DAffine3 },
    /// One ball (centre 0, R 1, weight 1) at threshold 0.5, placed by `m`: the sphere of
    /// radius sqrt(1 - 0.5^(1/3)).
    Blob { m: DAffine3 },
    /// x^4 + y^4 + z^4 = 1 in the box [-1.2, 1.2]^3, placed by `m`.
    Implicit { m: DAffine3 },
}

const BLOB_THRESHOLD: f64 = 0.5;
const IMPLICIT_TEXT: &str = "x^4 + y^4 + z^4 - 1";

impl Obj {
    /// A short name of the object's kind, for tables.
    pub fn kind_name(&self) -> &'static str {
        match self {
            Obj::Sphere { .. } => "sphere",
            Obj::Plane { .. } => "plane",
            Obj::Mesh { .. } => "triangles",
            Obj::Shape { kind, .. } => match kind {
                ShapeKind::Sphere => "transformed sphere",
                ShapeKind::Disk => "disk",
                ShapeKind::Box => "box",
                ShapeKind::Cylinder => "cylinder",
                ShapeKind::Cone => "cone",
                ShapeKind::Torus { .. } => "torus",
            },
            Obj::Instance { .. } => "instance",
            Obj::Csg { .. } => "CSG",
            Obj::Blob { .. } => "blob",
            Obj::Implicit { .. } => "implicit",
        }
    }

    /// The point the object's frame is measured from (see the ambiguity rule).
    fn anchor(&self) -> DVec3 {
        match self {
            Obj::Sphere { c, .. } => c.as_dvec3(),
            Obj::Plane { p, .. } => p.as_dvec3(),
            Obj::Mesh { v, .. } => v[0].as_dvec3(),
            Obj::Shape { m, .. } | Obj::Instance { m } | Obj::Csg { m } | Obj::Blob { m } | Obj::Implicit { m } => {
                m.translation
            }
        }
    }
}

/// A family's scene: the objects, built as a `Scene` (one grey material) by [`scene_of`].
pub fn scene_of(objs: &[Obj], precision: Precision) -> (Scene, Vec<u32>) {
    let mut s = Scene::empty();
    s.settings.precision = precision;
    let mut refs = Vec::new();
    for o in objs {
        refs.push(match o {
            Obj::Sphere { c, r } => {
                s.spheres.push(Sphere { center: *c, radius: *r, material: 0 });
                ObjectRef::Sphere(s.spheres.len() - 1)
            }
            Obj::Plane { p, n } => {
                s.planes.push(Plane { point: *p, normal: *n, material: 0 });
                ObjectRef::Plane(s.planes.len() - 1)
            }
            Obj::Mesh { v, tris } => {
                s.meshes.push(Mesh::new("triangles", v.clone(), tris.clone(), 0));
                ObjectRef::Mesh(s.meshes.len() - 1)
            }
            Obj::Shape { kind, m } => {
                s.shapes.push(Shape { kind: *kind, transform: *m, material: 0 });
                ObjectRef::Shape(s.shapes.len() - 1)
            }
            Obj::Instance { m } => {
                if s.instance_meshes.is_empty() {
                    let (p, t) = crate::scene::default_scene::icosphere(1, Vec3::ZERO, 1.0);
                    s.instance_meshes.push(Mesh::new("icosphere", p, t, 0));
                }
                s.instances.push(Instance { mesh: 0, transform: *m, material: 0 });
                ObjectRef::Instance(s.instances.len() - 1)
            }
            Obj::Csg { m } => {
                s.csgs.push(Csg {
                    root: CsgNode::Op {
                        op: CsgOp::Intersection,
                        left: Box::new(CsgNode::Shape { kind: ShapeKind::Box, transform: csg_box_placement(m) }),
                        right: Box::new(CsgNode::Shape { kind: ShapeKind::Sphere, transform: *m }),
                    },
                    material: 0,
                });
                ObjectRef::Csg(s.csgs.len() - 1)
            }
            Obj::Blob { m } => {
                s.blobs.push(Blob {
                    balls: vec![Ball { center: Vec3::ZERO, radius: 1.0, weight: 1.0 }],
                    threshold: BLOB_THRESHOLD as f32,
                    transform: *m,
                    material: 0,
                });
                ObjectRef::Blob(s.blobs.len() - 1)
            }
            Obj::Implicit { m } => {
                s.implicits.push(Implicit {
                    expr: crate::scene::implicit::parse(IMPLICIT_TEXT).expect("the implicit family's expression"),
                    text: IMPLICIT_TEXT.to_string(),
                    bounds: (Vec3::splat(-1.2), Vec3::splat(1.2)),
                    lipschitz: None,
                    transform: *m,
                    material: 0,
                });
                ObjectRef::Implicit(s.implicits.len() - 1)
            }
        });
    }
    let ids = refs.iter().map(|&r| s.object_id(r)).collect();
    (s, ids)
}

// ---------------------------------------------------------------------------------------
// Error-free transformations (Knuth's two-sum, the fma two-product) and what they build.

fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

fn two_prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

/// sum a_i b_i as if in twice the working precision (Ogita, Rump, Oishi's Dot2), rounded once.
fn dot2(a: &[f64], b: &[f64]) -> f64 {
    let (mut s, mut c) = (0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        let (p, e) = two_prod(x, y);
        let (t, f) = two_sum(s, p);
        s = t;
        c += e + f;
    }
    s + c
}

fn ddot(a: DVec3, b: DVec3) -> f64 {
    dot2(&a.to_array(), &b.to_array())
}

/// b^2 - a c with one rounding (Kahan's accurate discriminant).
fn discriminant(a: f64, b: f64, c: f64) -> f64 {
    dot2(&[b, -a], &[b, c])
}

/// Roots of a t^2 + 2 b t + c, ascending, with each one's sensitivity: the change of the
/// root per unit relative perturbation of every coefficient, sum |coef| t^i / |p'(t)|.
fn quadratic(a: f64, b: f64, c: f64) -> Vec<(f64, f64)> {
    let sens = |t: f64| (a.abs() * t * t + 2.0 * b.abs() * t.abs() + c.abs()) / (2.0 * (a * t + b)).abs();
    if a == 0.0 {
        return if b == 0.0 { vec![] } else { vec![(-c / (2.0 * b), (c / (2.0 * b)).abs())] };
    }
    let disc = discriminant(a, b, c);
    if disc < 0.0 {
        return vec![];
    }
    let q = -(b + disc.sqrt().copysign(b));
    let (t1, t2) = if q == 0.0 { (0.0, 0.0) } else { (q / a, c / q) };
    let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
    vec![(lo, sens(lo)), (hi, sens(hi))]
}

// ---------------------------------------------------------------------------------------
// The reference

/// One crossing of a surface by the line o + t d: t, the world normal (outward, unit),
/// the face (part) of the object, and t's sensitivity (see `quadratic`; 0 on flat faces).
#[derive(Clone, Copy, Debug)]
struct Crossing {
    t: f64,
    n: DVec3,
    part: u32,
    sens: f64,
}

/// The reference answer of a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefHit {
    pub t: f64,
    pub normal: DVec3,
    pub obj: usize, // index into the family's objects
    pub prim: u32,  // triangle index in its mesh (0 otherwise)
    pub part: u32,  // face of the object (box face, cylinder body or cap, ...)
    pub sens: f64,  // t's sensitivity to relative perturbations of the coefficients
}

fn linear(m: &DAffine3) -> (DMat3, DVec3) {
    (m.matrix3.inverse(), m.translation)
}

/// The CSG family's box child, m scaled by 0.8, moved to the map whose inverse is its f32
/// rounding (the renderer stores that inverse, so the question stays exactly posed).
fn csg_box_placement(m: &DAffine3) -> DAffine3 {
    let placed = *m * DAffine3::from_scale(DVec3::splat(0.8));
    let stored = placed.matrix3.inverse().as_mat3().as_dmat3();
    DAffine3::from_mat3_translation(stored.inverse(), placed.translation.as_vec3().as_dvec3())
}

/// (o, d) in the object frame of m: M^-1 (o - T), M^-1 d, with o - T exact.
fn to_object(m: &DAffine3, o: DVec3, d: DVec3) -> (DVec3, DVec3, DMat3) {
    let (inv, t) = linear(m);
    (inv * (o - t), inv * d, inv)
}

fn world_normal(inv: &DMat3, n: DVec3) -> DVec3 {
    (inv.transpose() * n).normalize()
}

/// Crossings of the unit sphere scaled by `r` (object frame).
fn sphere_crossings(o: DVec3, d: DVec3, r: f64) -> Vec<Crossing> {
    let c = ddot(o, o) - r * r;
    let c = if c.abs() < 1e-3 * r * r { dot2(&[o.x, o.y, o.z, -r], &[o.x, o.y, o.z, r]) } else { c };
    quadratic(ddot(d, d), ddot(o, d), c)
        .into_iter()
        .map(|(t, sens)| Crossing { t, n: (o + t * d) / r, part: 0, sens })
        .collect()
}

fn box_crossings(o: DVec3, d: DVec3, h: f64) -> Vec<Crossing> {
    let (mut near, mut far) = ((f64::NEG_INFINITY, 0usize), (f64::INFINITY, 0usize));
    for k in 0..3 {
        if d[k] == 0.0 {
            if o[k] < -h || o[k] > h {
                return vec![];
            }
            continue;
        }
        let (a, b) = ((-h - o[k]) / d[k], (h - o[k]) / d[k]);
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        if lo > near.0 {
            near = (lo, k);
        }
        if hi < far.0 {
            far = (hi, k);
        }
    }
    if near.0 > far.0 || !near.0.is_finite() {
        return vec![];
    }
    let face = |k: usize, sign: f64| {
        let mut n = DVec3::ZERO;
        n[k] = sign;
        n
    };
    let (kn, kf) = (near.1, far.1);
    vec![
        Crossing { t: near.0, n: face(kn, -d[kn].signum()), part: (2 * kn + (d[kn] < 0.0) as usize) as u32, sens: 0.0 },
        Crossing { t: far.0, n: face(kf, d[kf].signum()), part: (2 * kf + (d[kf] > 0.0) as usize) as u32, sens: 0.0 },
    ]
}

fn cylinder_crossings(o: DVec3, d: DVec3) -> Vec<Crossing> {
    let mut out = Vec::new();
    let c = dot2(&[o.x, o.z, -1.0], &[o.x, o.z, 1.0]);
    for (t, sens) in quadratic(d.x * d.x + d.z * d.z, o.x * d.x + o.z * d.z, c) {
        let p = o + t * d;
        if p.y.abs() <= 1.0 {
            out.push(Crossing { t, n: DVec3::new(p.x, 0.0, p.z), part: 0, sens });
        }
    }
    if d.y != 0.0 {
        for (y, part) in [(1.0, 1), (-1.0, 2)] {
            let t = (y - o.y) / d.y;
            let p = o + t * d;
            if p.x * p.x + p.z * p.z <= 1.0 {
                out.push(Crossing { t, n: DVec3::new(0.0, y, 0.0), part, sens: 0.0 });
            }
        }
    }
    out
}

fn cone_crossings(o: DVec3, d: DVec3) -> Vec<Crossing> {
    let mut out = Vec::new();
    // x^2 + z^2 - w^2 with w = (1 - y) / 2.
    let (ow, dw) = ((1.0 - o.y) / 2.0, -d.y / 2.0);
    let a = dot2(&[d.x, d.z, -dw], &[d.x, d.z, dw]);
    let b = dot2(&[o.x, o.z, -ow], &[d.x, d.z, dw]);
    let c = dot2(&[o.x, o.z, -ow], &[o.x, o.z, ow]);
    for (t, sens) in quadratic(a, b, c) {
        let p = o + t * d;
        if p.y.abs() <= 1.0 {
            out.push(Crossing { t, n: DVec3::new(2.0 * p.x, (1.0 - p.y) / 2.0, 2.0 * p.z), part: 0, sens });
        }
    }
    if d.y != 0.0 {
        let t = (-1.0 - o.y) / d.y;
        let p = o + t * d;
        if p.x * p.x + p.z * p.z <= 1.0 {
            out.push(Crossing { t, n: -DVec3::Y, part: 1, sens: 0.0 });
        }
    }
    out
}

/// Real roots in [lo, hi] of the polynomial with coefficients `c` (c[i] of s^i), by
/// isolation through the derivative's roots (monotone pieces) and bisection in f64.
pub fn poly_roots(c: &[f64], lo: f64, hi: f64) -> Vec<f64> {
    let eval = |s: f64| c.iter().rev().fold(0.0, |acc, &k| acc * s + k);
    let mut splits = vec![lo];
    if c.len() > 2 {
        let derivative: Vec<f64> = c.iter().enumerate().skip(1).map(|(i, &k)| i as f64 * k).collect();
        splits.extend(poly_roots(&derivative, lo, hi));
    }
    splits.push(hi);
    let mut roots = vec![];
    for w in splits.windows(2) {
        let (mut a, mut b) = (w[0], w[1]);
        let (fa, fb) = (eval(a), eval(b));
        if fa == 0.0 {
            roots.push(a);
            continue;
        }
        if (fa < 0.0) == (fb < 0.0) {
            continue;
        }
        for _ in 0..200 {
            let m = 0.5 * (a + b);
            if m == a || m == b {
                break;
            }
            if (eval(m) < 0.0) == (fa < 0.0) {
                a = m;
            } else {
                b = m;
            }
        }
        roots.push(0.5 * (a + b));
    }
    roots
}

/// The line o + t d against the ring torus (R = big, r = small) about the y axis: the
/// quartic in s, the distance along d / |d| from the line's closest approach p to the
/// centre (well scaled, |s| <= 1.05 (R + r) inside the bounding sphere), and its real roots
/// there, isolated by `poly_roots` in f64.
pub struct TorusLine {
    pub p: DVec3,
    pub dn: DVec3,
    pub dl: f64,
    pub t0: f64, // t of p
    pub quartic: [f64; 5],
    pub roots: Vec<f64>, // s of each crossing, ascending
}

pub fn torus_line(o: DVec3, d: DVec3, big: f64, small: f64) -> TorusLine {
    let dl = d.length();
    let dn = d / dl;
    let t0 = -o.dot(dn) / dl;
    let p = o + t0 * d;
    let bound = 1.05 * (big + small); // strictly outside the outer equator
    let (m, e) = (p.dot(dn), p.length_squared() + big * big - small * small);
    let (a2, a1, a0) = (dn.x * dn.x + dn.z * dn.z, 2.0 * (p.x * dn.x + p.z * dn.z), p.x * p.x + p.z * p.z);
    let r2 = 4.0 * big * big;
    let quartic = [e * e - r2 * a0, 4.0 * m * e - r2 * a1, 4.0 * m * m + 2.0 * e - r2 * a2, 4.0 * m, 1.0];
    let roots = if p.length_squared() >= bound * bound {
        vec![]
    } else {
        let h = (bound * bound - p.length_squared()).sqrt();
        poly_roots(&quartic, -h, h)
    };
    TorusLine { p, dn, dl, t0, quartic, roots }
}

fn torus_crossings(o: DVec3, d: DVec3, big: f64, small: f64) -> Vec<Crossing> {
    let TorusLine { p, dn, dl, t0, quartic: c, roots } = torus_line(o, d, big, small);
    let deriv = |s: f64| c.iter().enumerate().skip(1).map(|(i, &k)| i as f64 * k * s.powi(i as i32 - 1)).sum::<f64>();
    roots
        .into_iter()
        .map(|s| {
            let q = p + s * dn;
            let k = q.length_squared() + big * big - small * small;
            let n = 4.0 * k * q - 8.0 * big * big * DVec3::new(q.x, 0.0, q.z);
            let sens =
                c.iter().enumerate().map(|(i, &k)| k.abs() * s.abs().powi(i as i32)).sum::<f64>() / deriv(s).abs() / dl;
            Crossing { t: t0 + s / dl, n, part: 0, sens }
        })
        .collect()
}

fn implicit_crossings(o: DVec3, d: DVec3) -> Vec<Crossing> {
    let Some(&[entry, exit]) = box_crossings(o, d, 1.2).iter().map(|c| c.t).collect::<Vec<_>>().get(..2) else {
        return vec![];
    };
    let f = |t: f64| {
        let p = o + t * d;
        p.x.powi(4) + p.y.powi(4) + p.z.powi(4) - 1.0
    };
    let (lo, hi) = (entry.max(0.0), exit);
    if lo >= hi {
        return vec![];
    }
    let steps = 4096;
    let mut a = lo;
    for i in 1..=steps {
        let b = lo + (hi - lo) * i as f64 / steps as f64;
        if (f(a) < 0.0) != (f(b) < 0.0) {
            let (mut x, mut y) = (a, b);
            let fx = f(x) < 0.0;
            for _ in 0..200 {
                let m = 0.5 * (x + y);
                if m == x || m == y {
                    break;
                }
                if (f(m) < 0.0) == fx {
                    x = m;
                } else {
                    y = m;
                }
            }
            let t = 0.5 * (x + y);
            let p = o + t * d;
            let g = 4.0 * DVec3::new(p.x.powi(3), p.y.powi(3), p.z.powi(3));
            let scale = p.x.powi(4) + p.y.powi(4) + p.z.powi(4) + 1.0;
            return vec![Crossing { t, n: g, part: 0, sens: scale / g.dot(d).abs() }];
        }
        a = b;
    }
    vec![]
}

/// Exact-ish triangle crossing in f64: signed volumes for the inside test, the plane for t.
fn triangle_crossing(o: DVec3, d: DVec3, v: [DVec3; 3]) -> Option<Crossing> {
    let (a, b, c) = (v[0] - o, v[1] - o, v[2] - o);
    let s = [d.dot(b.cross(c)), d.dot(c.cross(a)), d.dot(a.cross(b))];
    // Edges and vertices belong to the triangle (a closed mesh has no gap there); a ray
    // in the triangle's plane (all three zero) does not cross it.
    let inside = (s.iter().all(|&x| x >= 0.0) || s.iter().all(|&x| x <= 0.0)) && s.iter().any(|&x| x != 0.0);
    if !inside {
        return None;
    }
    let n = (v[1] - v[0]).cross(v[2] - v[0]);
    let t = ddot(n, a) / ddot(n, d);
    Some(Crossing { t, n: n.normalize(), part: 0, sens: 0.0 })
}

/// Every crossing of object `obj` by o + t d, each with its primitive index.
fn crossings(obj: &Obj, o: DVec3, d: DVec3) -> Vec<(Crossing, u32)> {
    let shaped = |m: &DAffine3, f: &dyn Fn(DVec3, DVec3) -> Vec<Crossing>| {
        let (oo, od, inv) = to_object(m, o, d);
        f(oo, od).into_iter().map(|c| (Crossing { n: world_normal(&inv, c.n), ..c }, 0)).collect::<Vec<_>>()
    };
    match obj {
        Obj::Sphere { c, r } => sphere_crossings(o - c.as_dvec3(), d, *r as f64)
            .into_iter()
            .map(|c| (Crossing { n: c.n.normalize(), ..c }, 0))
            .collect(),
        Obj::Plane { p, n } => {
            // The plane as the scene gives it: through p, normal n (any length).
            let n = n.as_dvec3();
            let den = ddot(n, d);
            if den == 0.0 {
                return vec![];
            }
            vec![(Crossing { t: ddot(n, p.as_dvec3() - o) / den, n: n.normalize(), part: 0, sens: 0.0 }, 0)]
        }
        Obj::Mesh { v, tris } => tris
            .iter()
            .enumerate()
            .filter_map(|(i, t)| triangle_crossing(o, d, t.map(|k| v[k as usize].as_dvec3())).map(|c| (c, i as u32)))
            .collect(),
        Obj::Shape { kind, m } => match *kind {
            ShapeKind::Sphere => shaped(m, &|o, d| sphere_crossings(o, d, 1.0)),
            ShapeKind::Disk => shaped(m, &|o, d| {
                if d.y == 0.0 {
                    return vec![];
                }
                let t = -o.y / d.y;
                let p = o + t * d;
                if p.x * p.x + p.z * p.z <= 1.0 {
                    vec![Crossing { t, n: DVec3::Y, part: 0, sens: 0.0 }]
                } else {
                    vec![]
                }
            }),
            ShapeKind::Box => shaped(m, &|o, d| box_crossings(o, d, 1.0)),
            ShapeKind::Cylinder => shaped(m, &cylinder_crossings),
            ShapeKind::Cone => shaped(m, &cone_crossings),
            ShapeKind::Torus { major_radius, minor_radius } => {
                shaped(m, &|o, d| torus_crossings(o, d, major_radius as f64, minor_radius as f64))
            }
        },
        Obj::Instance { m } => {
            let (p, t) = crate::scene::default_scene::icosphere(1, Vec3::ZERO, 1.0);
            let (oo, od, inv) = to_object(m, o, d);
            t.iter()
                .enumerate()
                .filter_map(|(i, tri)| {
                    let c = triangle_crossing(oo, od, tri.map(|k| p[k as usize].as_dvec3()))?;
                    Some((Crossing { n: world_normal(&inv, c.n), ..c }, i as u32))
                })
                .collect()
        }
        Obj::Csg { m } => {
            // Each child in its own frame (t is the same in every frame): the box's is the
            // one its stored f32 M^-1 holds exactly (csg_box_placement).
            let b: Vec<Crossing> =
                shaped(&csg_box_placement(m), &|o, d| box_crossings(o, d, 1.0)).into_iter().map(|(c, _)| c).collect();
            let s: Vec<Crossing> = shaped(m, &|o, d| sphere_crossings(o, d, 1.0)).into_iter().map(|(c, _)| c).collect();
            if b.len() < 2 || s.len() < 2 {
                return vec![];
            }
            let enter = if b[0].t > s[0].t { b[0] } else { Crossing { part: 6, ..s[0] } };
            let leave = if b[1].t < s[1].t { b[1] } else { Crossing { part: 6, ..s[1] } };
            if enter.t > leave.t {
                vec![]
            } else {
                vec![(enter, 0), (leave, 0)]
            }
        }
        Obj::Blob { m } => {
            let rho = (1.0 - BLOB_THRESHOLD.cbrt()).sqrt();
            shaped(m, &|o, d| sphere_crossings(o, d, rho))
        }
        Obj::Implicit { m } => shaped(m, &implicit_crossings),
    }
}

/// The closest crossing with t > 0 of all objects, and the next one (of another object,
/// primitive or face) for the coincidence check.
fn closest(objs: &[Obj], o: DVec3, d: DVec3) -> (Option<RefHit>, Option<RefHit>) {
    let mut all: Vec<RefHit> = Vec::new();
    for (i, obj) in objs.iter().enumerate() {
        for (c, prim) in crossings(obj, o, d) {
            if c.t > 0.0 && c.t.is_finite() {
                all.push(RefHit { t: c.t, normal: c.n, obj: i, prim, part: c.part, sens: c.sens });
            }
        }
    }
    all.sort_by(|a, b| a.t.total_cmp(&b.t));
    let first = all.first().copied();
    let second = first.and_then(|f| all.iter().find(|h| (h.obj, h.prim, h.part) != (f.obj, f.prim, f.part)).copied());
    (first, second)
}

/// What the reference says of one ray for a mode.
#[derive(Clone, Copy, Debug)]
pub struct Expected {
    pub hit: Option<RefHit>,
    /// Excused: the reference's own error bound decides nothing (see the module's rule).
    pub ambiguous: bool,
    /// Within the mode's rounding margin (8 ulps of the mode, not of the reference): not
    /// excused, but counted apart, so that failures no test in that precision could avoid
    /// from rounding its inputs to the object's frame can be told from the others.
    pub marginal: bool,
}

/// The mode under test.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    F32,
    F64,
    /// The textbook formulas in f32, on the CPU (`naive`).
    Naive,
}

impl Mode {
    pub const ALL: [Mode; 3] = [Mode::F32, Mode::F64, Mode::Naive];

    pub fn name(self) -> &'static str {
        match self {
            Mode::F32 => "f32",
            Mode::F64 => "f64",
            Mode::Naive => "naive f32",
        }
    }

    fn roundoff(self) -> f64 {
        if self == Mode::F64 {
            U64
        } else {
            U32
        }
    }

    /// The largest |t - t_ref| accepted for a hit of `r`.
    pub fn t_tolerance(self, r: &RefHit) -> f64 {
        match self {
            Mode::F64 => {
                let ulp = (r.t as f32).abs();
                let ulp = (f32::from_bits(ulp.to_bits() + 1) - ulp) as f64;
                ulp + T_TOL_F64 * (r.t + r.sens)
            }
            _ => T_TOL_F32 * (r.t + r.sens),
        }
    }
}

/// The reference answer of ray (o, d) aimed at object `target`, for `mode`: the closest
/// hit, and whether the ambiguity rule excuses the ray.
pub fn expected(objs: &[Obj], target: usize, ray: &Ray, mode: Mode) -> Expected {
    let (o, d) = (Vec3::from(ray.origin).as_dvec3(), Vec3::from(ray.dir).as_dvec3());
    let (hit, second) = closest(objs, o, d);
    let key = |h: &Option<RefHit>| h.map(|h| (h.obj, h.prim, h.part));
    let anchor = hit.map_or(target, |h| h.obj);
    let distance = (o - objs[anchor].anchor()).length();
    let (s1, s2) = d.normalize().any_orthonormal_pair();
    let shifted = |delta: f64| {
        (0..8).any(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            let o2 = o + (s1 * a.cos() + s2 * a.sin()) * delta;
            key(&closest(objs, o2, d).0) != key(&hit)
        })
    };
    // The shift is at least a few f64 ulps of the origin's own coordinates: below that,
    // o + shift rounds back to o far from the world origin, and nothing would be probed.
    let floor = 4.0 * U64 * 2.0 * o.abs().max_element();
    let ambiguous = shifted((AMBIGUITY_ULPS * U64 * distance).max(floor));
    let marginal = ambiguous || (mode != Mode::F64 && shifted(AMBIGUITY_ULPS * mode.roundoff() * distance));
    let coincident = match (hit, second) {
        (Some(h), Some(s)) => (s.t - h.t).abs() <= mode.t_tolerance(&h),
        _ => false,
    };
    Expected { hit, ambiguous: ambiguous || coincident, marginal }
}

// ---------------------------------------------------------------------------------------
// The textbook formulas in f32

/// The naive answer: (object index, prim, t, normal) in f32, or None. `None` from the
/// outer Option: the family holds a kind the textbook does not cover (CSG, blob,
/// implicit, torus).
pub fn naive(objs: &[Obj], ray: &Ray, tmin: f32) -> Option<Option<(usize, u32, f32, Vec3)>> {
    let (o, d) = (Vec3::from(ray.origin), Vec3::from(ray.dir));
    let mut best: Option<(usize, u32, f32, Vec3)> = None;
    let mut offer = |i: usize, prim: u32, t: f32, n: Vec3| {
        if t > tmin && best.is_none_or(|b| t < b.2) {
            best = Some((i, prim, t, n));
        }
    };
    for (i, obj) in objs.iter().enumerate() {
        match obj {
            Obj::Sphere { c, r } => {
                if let Some(t) = naive_quadratic(d.dot(d), (o - *c).dot(d), (o - *c).dot(o - *c) - r * r, tmin) {
                    offer(i, 0, t, (o + t * d - *c).normalize());
                }
            }
            Obj::Plane { p, n } => {
                let n = n.normalize();
                let t = (n.dot(*p) - n.dot(o)) / n.dot(d);
                offer(i, 0, t, n);
            }
            Obj::Mesh { v, tris } => {
                for (k, tri) in tris.iter().enumerate() {
                    if let Some((t, n)) = moller_trumbore(o, d, tri.map(|j| v[j as usize])) {
                        offer(i, k as u32, t, n);
                    }
                }
            }
            Obj::Shape { kind, m } => {
                let (a, b) = naive_inverse(m);
                let (oo, od) = (a * o + b, a * d);
                let hit = match kind {
                    ShapeKind::Sphere => {
                        naive_quadratic(od.dot(od), oo.dot(od), oo.dot(oo) - 1.0, tmin).map(|t| (t, oo + t * od))
                    }
                    ShapeKind::Disk => {
                        let t = -oo.y / od.y;
                        let p = oo + t * od;
                        (p.x * p.x + p.z * p.z <= 1.0).then_some((t, Vec3::Y))
                    }
                    ShapeKind::Box => naive_box(oo, od, tmin),
                    ShapeKind::Cylinder => naive_cylinder(oo, od, tmin),
                    ShapeKind::Cone => naive_cone(oo, od, tmin),
                    ShapeKind::Torus { .. } => return None,
                };
                if let Some((t, n)) = hit {
                    offer(i, 0, t, (a.transpose() * n).normalize());
                }
            }
            Obj::Instance { m } => {
                let (a, b) = naive_inverse(m);
                let (oo, od) = (a * o + b, a * d);
                let (p, tris) = crate::scene::default_scene::icosphere(1, Vec3::ZERO, 1.0);
                for (k, tri) in tris.iter().enumerate() {
                    if let Some((t, n)) = moller_trumbore(oo, od, tri.map(|j| p[j as usize])) {
                        offer(i, k as u32, t, (a.transpose() * n).normalize());
                    }
                }
            }
            Obj::Csg { .. } | Obj::Blob { .. } | Obj::Implicit { .. } => return None,
        }
    }
    Some(best)
}

/// M^-1 in f32 with the translation folded in, as a textbook stores it.
fn naive_inverse(m: &DAffine3) -> (glam::Mat3, Vec3) {
    let inv = m.inverse();
    (inv.matrix3.as_mat3(), inv.translation.as_vec3())
}

/// The smallest root above tmin of a t^2 + 2 b t + c, by the plain formula.
fn naive_quadratic(a: f32, b: f32, c: f32, tmin: f32) -> Option<f32> {
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    if t > tmin {
        return Some(t);
    }
    let t = (-b + disc.sqrt()) / a;
    (t > tmin).then_some(t)
}

fn moller_trumbore(o: Vec3, d: Vec3, v: [Vec3; 3]) -> Option<(f32, Vec3)> {
    let (e1, e2) = (v[1] - v[0], v[2] - v[0]);
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det == 0.0 {
        return None;
    }
    let s = o - v[0];
    let u = s.dot(p) / det;
    let q = s.cross(e1);
    let w = d.dot(q) / det;
    if u < 0.0 || w < 0.0 || u + w > 1.0 {
        return None;
    }
    Some((e2.dot(q) / det, e1.cross(e2).normalize()))
}

fn naive_box(o: Vec3, d: Vec3, tmin: f32) -> Option<(f32, Vec3)> {
    let inv = d.recip();
    let (a, b) = ((-Vec3::ONE - o) * inv, (Vec3::ONE - o) * inv);
    let (lo, hi) = (a.min(b), a.max(b));
    let (near, far) = (lo.max_element(), hi.min_element());
    if near > far {
        return None;
    }
    let (t, v) = if near > tmin { (near, lo) } else { (far, hi) };
    if t <= tmin {
        return None;
    }
    let k = (0..3).find(|&k| v[k] == t).unwrap_or(0);
    let p = o + t * d;
    let mut n = Vec3::ZERO;
    n[k] = p[k].signum();
    Some((t, n))
}

fn naive_cylinder(o: Vec3, d: Vec3, tmin: f32) -> Option<(f32, Vec3)> {
    let mut best: Option<(f32, Vec3)> = None;
    let mut offer = |t: f32, n: Vec3| {
        if t > tmin && best.is_none_or(|b| t < b.0) {
            best = Some((t, n));
        }
    };
    let (a, b, c) = (d.x * d.x + d.z * d.z, o.x * d.x + o.z * d.z, o.x * o.x + o.z * o.z - 1.0);
    let disc = b * b - a * c;
    if disc >= 0.0 {
        for t in [(-b - disc.sqrt()) / a, (-b + disc.sqrt()) / a] {
            let p = o + t * d;
            if p.y.abs() <= 1.0 {
                offer(t, Vec3::new(p.x, 0.0, p.z));
            }
        }
    }
    for y in [1.0f32, -1.0] {
        let t = (y - o.y) / d.y;
        let p = o + t * d;
        if p.x * p.x + p.z * p.z <= 1.0 {
            offer(t, Vec3::new(0.0, y, 0.0));
        }
    }
    best
}

fn naive_cone(o: Vec3, d: Vec3, tmin: f32) -> Option<(f32, Vec3)> {
    let mut best: Option<(f32, Vec3)> = None;
    let mut offer = |t: f32, n: Vec3| {
        if t > tmin && best.is_none_or(|b| t < b.0) {
            best = Some((t, n));
        }
    };
    let (ow, dw) = ((1.0 - o.y) / 2.0, -d.y / 2.0);
    let a = d.x * d.x + d.z * d.z - dw * dw;
    let b = o.x * d.x + o.z * d.z - ow * dw;
    let c = o.x * o.x + o.z * o.z - ow * ow;
    let disc = b * b - a * c;
    if disc >= 0.0 {
        for t in [(-b - disc.sqrt()) / a, (-b + disc.sqrt()) / a] {
            let p = o + t * d;
            if p.y.abs() <= 1.0 {
                offer(t, Vec3::new(2.0 * p.x, (1.0 - p.y) / 2.0, 2.0 * p.z));
            }
        }
    }
    let t = (-1.0 - o.y) / d.y;
    let p = o + t * d;
    if p.x * p.x + p.z * p.z <= 1.0 {
        offer(t, -Vec3::Y);
    }
    best
}

// ---------------------------------------------------------------------------------------
// Families

/// A ray of a family: the ray, the object it is aimed at, and for the direction-scale
/// family the index of its k = 0 twin and k (d scaled by 2^k).
#[derive(Clone, Copy, Debug)]
pub struct FamilyRay {
    pub ray: Ray,
    pub target: usize,
    pub scaled_from: Option<(usize, i32)>,
}

/// A family: a name (its row in the table), objects and rays. `spawn` asks for the
/// self-hit count (the objects are convex: a mirror ray never meets them again);
/// `separate` traces each object's rays in a scene of its own (infinite planes would
/// otherwise catch each other's rays), the figures summed.
pub struct Family {
    pub name: String,
    pub objs: Vec<Obj>,
    pub rays: Vec<FamilyRay>,
    pub spawn: bool,
    pub separate: bool,
}

/// Uniform numbers from the shared splitmix64.
pub struct Rng(SplitMix64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(SplitMix64(seed))
    }

    pub fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    pub fn unit(&mut self) -> DVec3 {
        loop {
            let p = DVec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            let l = p.length_squared();
            if l > 1e-6 && l <= 1.0 {
                return p / l.sqrt();
            }
        }
    }
}

fn ray(o: DVec3, d: DVec3) -> Ray {
    Ray { origin: o.as_vec3().to_array(), tmin: 0.0, dir: d.as_vec3().to_array(), tmax: f32::INFINITY }
}

/// Rays from 2 to 5 radii `r` from `centre` aimed at `aim(rng)`; one in eight misses by
/// at least a radius (aimed beside the bounding sphere of radius `bound`).
fn rays_at(
    rng: &mut Rng,
    n: usize,
    target: usize,
    centre: DVec3,
    r: f64,
    bound: f64,
    mut aim: impl FnMut(&mut Rng) -> DVec3,
) -> Vec<FamilyRay> {
    (0..n)
        .map(|i| {
            let o = centre + rng.unit() * r * rng.range(2.5, 5.0);
            let o = o.as_vec3().as_dvec3();
            let p = if i % 8 == 7 {
                let to = (centre - o).normalize();
                let side = to.any_orthonormal_vector();
                centre + side * (bound + r) * rng.range(1.5, 2.0)
            } else {
                aim(rng)
            };
            FamilyRay { ray: ray(o, p - o), target, scaled_from: None }
        })
        .collect()
}

fn f32_point(p: DVec3) -> Vec3 {
    p.as_vec3()
}

/// Family 1: spheres of radius 1 at 10^2..10^7 from the origin (log-uniform).
pub fn far_spheres(spheres: usize, per: usize, seed: u64) -> Family {
    let mut rng = Rng::new(seed);
    let mut objs = Vec::new();
    let mut rays = Vec::new();
    for i in 0..spheres {
        let dist = 10f64.powf(rng.range(2.0, 7.0));
        let c = f32_point(rng.unit() * dist);
        objs.push(Obj::Sphere { c, r: 1.0 });
        let cd = c.as_dvec3();
        rays.extend(rays_at(&mut rng, per, i, cd, 1.0, 1.0, |rng| cd + rng.unit()));
    }
    Family { name: "far spheres (r 1 at 1e2..1e7)".into(), objs, rays, spawn: true, separate: false }
}

/// Family 2: spheres of radius 10^-2..10^-8 within a few radii of the origin; with
/// `at_one`, radius 10^-2..10^-7 with centres at distance 1..2 from it (where 10^-7 is
/// about one ulp of the coordinates: the hit point can round onto the centre).
pub fn tiny_spheres(spheres: usize, per: usize, seed: u64, at_one: bool) -> Family {
    let mut rng = Rng::new(seed);
    let mut objs = Vec::new();
    let mut rays = Vec::new();
    let smallest = if at_one { -7.0 } else { -8.0 };
    for i in 0..spheres {
        let r = 10f64.powf(rng.range(smallest, -2.0)) as f32;
        let c = if at_one { rng.unit() * rng.range(1.0, 2.0) } else { rng.unit() * r as f64 * rng.range(0.0, 3.0) };
        let c = f32_point(c);
        objs.push(Obj::Sphere { c, r });
        let (cd, rd) = (c.as_dvec3(), r as f64);
        rays.extend(rays_at(&mut rng, per, i, cd, rd, rd, |rng| cd + rng.unit() * rd));
    }
    let name = if at_one { "tiny spheres (r 1e-7..1e-2 at 1..2)" } else { "tiny spheres (r 1e-8..1e-2 at 0..3 r)" };
    Family { name: name.into(), objs, rays, spawn: true, separate: false }
}

/// Every kind of object the scene format has, of size about 1, placed by `m` (for the
/// world sphere, plane and triangles: moved by its translation).
pub fn every_kind(m: DAffine3) -> Vec<Obj> {
    let t = m.translation.as_vec3();
    let quad = |y: f32| {
        let v = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(x, z)| t + Vec3::new(x, y, z));
        Obj::Mesh { v: v.to_vec(), tris: vec![[0, 2, 1], [0, 3, 2]] }
    };
    vec![
        Obj::Sphere { c: t, r: 1.0 },
        Obj::Plane { p: t, n: Vec3::Y },
        quad(0.0),
        Obj::Instance { m },
        Obj::Shape { kind: ShapeKind::Box, m },
        Obj::Shape { kind: ShapeKind::Disk, m },
        Obj::Shape { kind: ShapeKind::Cylinder, m },
        Obj::Shape { kind: ShapeKind::Cone, m },
        Obj::Shape { kind: ShapeKind::Torus { major_radius: 1.0, minor_radius: 0.375 }, m },
        Obj::Shape { kind: ShapeKind::Sphere, m: m * DAffine3::from_scale(DVec3::new(1.0, 0.5, 2.0)) },
        Obj::Csg { m },
        Obj::Blob { m },
        Obj::Implicit { m },
    ]
}

/// A random point to aim at on object `obj` (chosen in its object frame, then moved to
/// the world).
pub fn aim_at(obj: &Obj, rng: &mut Rng) -> DVec3 {
    let inside = |rng: &mut Rng, r: f64| loop {
        let p = DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        if p.length_squared() <= 1.0 {
            return p * r;
        }
    };
    match obj {
        Obj::Sphere { c, r } => c.as_dvec3() + inside(rng, 0.95 * *r as f64),
        Obj::Plane { p, .. } => p.as_dvec3() + DVec3::new(rng.range(-1.0, 1.0), 0.0, rng.range(-1.0, 1.0)),
        Obj::Mesh { v, tris } => {
            let tri = tris[(rng.uniform() * tris.len() as f64) as usize % tris.len()].map(|k| v[k as usize].as_dvec3());
            let (a, b) = (rng.uniform(), rng.uniform());
            let (a, b) = if a + b > 1.0 { (1.0 - a, 1.0 - b) } else { (a, b) };
            tri[0] + (tri[1] - tri[0]) * a + (tri[2] - tri[0]) * b
        }
        Obj::Shape { kind: ShapeKind::Disk, m } => {
            let p = inside(rng, 0.95);
            m.transform_point3(DVec3::new(p.x, 0.0, p.z))
        }
        Obj::Shape { kind: ShapeKind::Torus { .. }, m } => {
            let a = rng.range(0.0, std::f64::consts::TAU);
            m.transform_point3(DVec3::new(a.cos(), 0.0, a.sin()) + inside(rng, 0.3))
        }
        Obj::Shape { kind: ShapeKind::Cone, m } => m.transform_point3(inside(rng, 0.4)),
        Obj::Blob { m } => m.transform_point3(inside(rng, 0.4)),
        Obj::Shape { m, .. } | Obj::Instance { m } | Obj::Csg { m } | Obj::Implicit { m } => {
            m.transform_point3(inside(rng, 0.85))
        }
    }
}

/// Family 3: for each kind, `per` rays at one object of size 1 near the origin, and the
/// same rays with d scaled by 2^k for k in `ks` (k = 0 first).
pub fn direction_scale(obj: Obj, per: usize, ks: &[i32], seed: u64) -> Family {
    let mut rng = Rng::new(seed);
    let centre = obj.anchor();
    let base = rays_at(&mut rng, per, 0, centre, 1.0, 2.5, |rng| aim_at(&obj, rng));
    let base: Vec<FamilyRay> = base
        .into_iter()
        .map(|r| {
            // Plane: origins above it (the aim's side).
            let mut r = r;
            if matches!(obj, Obj::Plane { .. }) && r.ray.origin[1] < centre.y as f32 {
                r.ray.origin[1] = 2.0 * centre.y as f32 - r.ray.origin[1];
            }
            r
        })
        .collect();
    let mut rays = base.clone();
    for &k in ks.iter().filter(|&&k| k != 0) {
        let s = 2f32.powi(k);
        for (i, b) in base.iter().enumerate() {
            let dir = b.ray.dir.map(|x| x * s);
            rays.push(FamilyRay { ray: Ray { dir, ..b.ray }, target: 0, scaled_from: Some((i, k)) });
        }
    }
    Family {
        name: format!("direction scale 2^k: {}", obj.kind_name()),
        objs: vec![obj],
        rays,
        spawn: false,
        separate: false,
    }
}

/// A transform to place a shape: a random rotation whose inverse (world to object, what
/// the renderer stores, rounded to f32) has f32 entries already, then translation `t`
/// (f32). The reference inverts the f64 matrix back to those f32 entries (to 1e-16).
pub fn exact_placement(rng: &mut Rng, t: DVec3) -> DAffine3 {
    let q = glam::DQuat::from_axis_angle(rng.unit(), rng.range(0.0, std::f64::consts::TAU));
    let inv = DMat3::from_quat(q).as_mat3().as_dmat3();
    DAffine3::from_mat3_translation(inv.inverse(), t.as_vec3().as_dvec3())
}

/// Family 4: one object of size 1 placed 10^6 from the origin by a rotation and a
/// translation (`exact_placement`; with `rotated` false, the translation alone).
pub fn far_shape(make: impl Fn(DAffine3) -> Obj, per: usize, seed: u64, rotated: bool) -> Family {
    let mut rng = Rng::new(seed);
    let t = (rng.unit() * 1e6).as_vec3().as_dvec3();
    let m = if rotated { exact_placement(&mut rng, t) } else { DAffine3::from_translation(t) };
    let obj = make(m);
    let rays = rays_at(&mut rng, per, 0, t, 1.0, 2.5, |rng| aim_at(&obj, rng));
    let name = format!("{} at 1e6{}", obj.kind_name(), if rotated { ", rotated" } else { "" });
    Family { name, objs: vec![obj], rays, spawn: true, separate: false }
}

/// The unit box [-1, 1]^3 as 12 triangles moved by m, vertices rounded to f32 (the
/// comparison of family 4).
pub fn box_triangles(m: DAffine3) -> Obj {
    let sign = |b: bool| if b { 1.0 } else { -1.0 };
    let v: Vec<Vec3> = (0..8)
        .map(|i| m.transform_point3(DVec3::new(sign(i & 1 != 0), sign(i & 2 != 0), sign(i & 4 != 0))).as_vec3())
        .collect();
    // Faces counter-clockwise seen from outside.
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let tris = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    Obj::Mesh { v, tris }
}

/// A unit f32 vector near n, normalised in f32 again and again until `normalize` leaves it
/// unchanged or 8 times (it may cycle between two neighbours; the reference uses the
/// renderer's own f32 normalisation of whatever the scene holds, so either is exact).
pub fn stable_normal(n: DVec3) -> Vec3 {
    let mut v = n.normalize().as_vec3();
    for _ in 0..8 {
        let w = v.normalize();
        if w == v {
            return v;
        }
        v = w;
    }
    v
}

/// Family 5: planes through a point 10^6 from the origin with y = 0 and a random tilt,
/// seen from origins 10^-7..10^-6 straight above that point: rays towards the plane,
/// grazing it (10^-7..10^-5 rad) and leaving it.
pub fn far_planes(planes: usize, per: usize, seed: u64) -> Family {
    let mut rng = Rng::new(seed);
    let mut objs = Vec::new();
    let mut rays = Vec::new();
    for i in 0..planes {
        let a = rng.range(0.0, std::f64::consts::TAU);
        let p = DVec3::new(a.cos(), 0.0, a.sin()) * 1e6;
        let p = p.as_vec3();
        let n = stable_normal(DVec3::new(rng.range(-1.0, 1.0), 1.0, rng.range(-1.0, 1.0)));
        objs.push(Obj::Plane { p, n });
        let nd = n.as_dvec3();
        let (t1, t2) = nd.any_orthonormal_pair();
        for j in 0..per {
            let h = 10f64.powf(rng.range(-7.0, -6.0)) as f32;
            let o = Vec3::new(p.x, h, p.z).as_dvec3();
            let along = (t1 * rng.range(-1.0, 1.0) + t2 * rng.range(-1.0, 1.0)).normalize();
            let d = match j % 4 {
                0 | 1 => (-nd * rng.range(0.05, 1.0) + along).normalize(),
                2 => {
                    let angle = 10f64.powf(rng.range(-7.0, -5.0));
                    along * angle.cos() - nd * angle.sin()
                }
                _ => (nd * rng.range(0.05, 1.0) + along).normalize(),
            };
            rays.push(FamilyRay { ray: ray(o, d), target: i, scaled_from: None });
        }
    }
    Family { name: "planes 1e-7 above at 1e6".into(), objs, rays, spawn: true, separate: true }
}

/// Rays grazing a flat face at 10^-7..3*10^-7 rad: from `p - L u + L theta n` along
/// `u - theta n`, for points p of the face (`point`), u a tangent, n the outward normal.
fn grazing_rays(rng: &mut Rng, per: usize, mut face: impl FnMut(&mut Rng) -> (DVec3, DVec3, DVec3)) -> Vec<FamilyRay> {
    (0..per)
        .map(|_| {
            let (p, u, n) = face(rng);
            let theta = 1e-7 * rng.range(1.0, 3.0);
            let l = rng.range(0.5, 2.0);
            let o = p - l * u + l * theta * n;
            FamilyRay { ray: ray(o, u - theta * n), target: 0, scaled_from: None }
        })
        .collect()
}

/// Family 6: grazing rays on each face kind (box faces, disk, cylinder body and caps, cone
/// body and cap, triangle, plane), at the origin.
pub fn grazing(per: usize, seed: u64) -> Vec<Family> {
    let mut rng = Rng::new(seed);
    let id = DAffine3::IDENTITY;
    let tangent = |rng: &mut Rng| {
        let a = rng.range(0.0, std::f64::consts::TAU);
        DVec3::new(a.cos(), 0.0, a.sin())
    };
    let disk_point = |rng: &mut Rng, r: f64| loop {
        let (x, z) = (rng.range(-r, r), rng.range(-r, r));
        if x * x + z * z <= r * r {
            return (x, z);
        }
    };
    let mut out = Vec::new();
    let mut family = |name: &str, obj: Obj, rays: Vec<FamilyRay>| {
        out.push(Family { name: format!("grazing: {name}"), objs: vec![obj], rays, spawn: false, separate: false });
    };
    let rays = grazing_rays(&mut rng, per, |rng| {
        let (x, z) = (rng.range(-0.9, 0.9), rng.range(-0.9, 0.9));
        (DVec3::new(x, 1.0, z), tangent(rng), DVec3::Y)
    });
    family("box top face", Obj::Shape { kind: ShapeKind::Box, m: id }, rays);
    let rays = grazing_rays(&mut rng, per, |rng| {
        let (y, z) = (rng.range(-0.9, 0.9), rng.range(-0.9, 0.9));
        let a = rng.range(0.0, std::f64::consts::TAU);
        (DVec3::new(1.0, y, z), DVec3::new(0.0, a.cos(), a.sin()), DVec3::X)
    });
    family("box side face", Obj::Shape { kind: ShapeKind::Box, m: id }, rays);
    let rays = grazing_rays(&mut rng, per, |rng| {
        let (x, z) = disk_point(rng, 0.9);
        (DVec3::new(x, 0.0, z), tangent(rng), DVec3::Y)
    });
    family("disk", Obj::Shape { kind: ShapeKind::Disk, m: id }, rays);
    let rays = grazing_rays(&mut rng, per, |rng| {
        let (x, z) = disk_point(rng, 0.9);
        (DVec3::new(x, 1.0, z), tangent(rng), DVec3::Y)
    });
    family("cylinder cap", Obj::Shape { kind: ShapeKind::Cylinder, m: id }, rays);
    let rays = grazing_rays(&mut rng, per, |rng| {
        // Along a generator line of the body, upwards.
        let a = rng.range(0.0, std::f64::consts::TAU);
        let radial = DVec3::new(a.cos(), 0.0, a.sin());
        (radial + DVec3::Y * rng.range(-0.5, 0.5), DVec3::Y, radial)
    });
    family("cylinder body", Obj::Shape { kind: ShapeKind::Cylinder, m: id }, rays);
    let rays = grazing_rays(&mut rng, per, |rng| {
        // Along a generator line from the base towards the apex.
        let a = rng.range(0.0, std::f64::consts::TAU);
        let radial = DVec3::new(a.cos(), 0.0, a.sin());
        let y = rng.range(-0.3, 0.5);
        let p = radial * (1.0 - y) / 2.0 + DVec3::Y * y;
        let up = (DVec3::Y * 2.0 - radial).normalize();
        let n = (radial * 2.0 + DVec3::Y).normalize();
        (p, up, n)
    });
    family("cone body", Obj::Shape { kind: ShapeKind::Cone, m: id }, rays);
    let rays = grazing_rays(&mut rng, per, |rng| {
        let (x, z) = disk_point(rng, 0.9);
        (DVec3::new(x, -1.0, z), tangent(rng), -DVec3::Y)
    });
    family("cone cap", Obj::Shape { kind: ShapeKind::Cone, m: id }, rays);
    let tri = Obj::Mesh {
        v: vec![Vec3::new(-1.0, 0.0, -1.0), Vec3::new(-1.0, 0.0, 1.5), Vec3::new(1.5, 0.0, -1.0)],
        tris: vec![[0, 1, 2]],
    };
    let rays = grazing_rays(&mut rng, per, |rng| {
        let (x, z) = (rng.range(-0.9, 0.2), rng.range(-0.9, 0.2));
        (DVec3::new(x, 0.0, z), tangent(rng), DVec3::Y)
    });
    family("triangle", tri, rays);
    let n = stable_normal(DVec3::new(0.3, 1.0, -0.2));
    let nd = n.as_dvec3();
    let (t1, t2) = nd.any_orthonormal_pair();
    let rays = grazing_rays(&mut rng, per, |rng| {
        let a = rng.range(0.0, std::f64::consts::TAU);
        (t1 * rng.range(-1.0, 1.0) + t2 * rng.range(-1.0, 1.0), t1 * a.cos() + t2 * a.sin(), nd)
    });
    family("plane", Obj::Plane { p: Vec3::ZERO, n }, rays);
    out
}

/// Family 7: needle triangles (one edge 2^-12 of the others) and slivers (the third
/// vertex 2^-12 of the edge's length off the segment of the other two), one mesh each.
pub fn needles(triangles: usize, per: usize, seed: u64) -> Vec<Family> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::new();
    for sliver in [false, true] {
        let mut v = Vec::new();
        let mut tris = Vec::new();
        let mut aims = Vec::new();
        for i in 0..triangles {
            let base = DVec3::new(4.0 * i as f64, 0.0, 0.0);
            let a = base + rng.unit() * 0.2;
            let u = rng.unit();
            let w = u.any_orthonormal_vector();
            let b = a + u * 2.0;
            let c = if sliver {
                a + u * rng.range(0.2, 1.8) + w * 2.0 * 2f64.powi(-12)
            } else {
                b + w * 2.0 * 2f64.powi(-12)
            };
            let k = v.len() as u32;
            let (a, b, c) = (a.as_vec3(), b.as_vec3(), c.as_vec3());
            v.extend([a, b, c]);
            tris.push([k, k + 1, k + 2]);
            aims.push([a, b, c].map(|p| p.as_dvec3()));
        }
        let mut rays = Vec::new();
        for tri in &aims {
            let centre = (tri[0] + tri[1] + tri[2]) / 3.0;
            for _ in 0..per {
                let (x, y) = (rng.uniform(), rng.uniform());
                let (x, y) = if x + y > 1.0 { (1.0 - x, 1.0 - y) } else { (x, y) };
                let p = tri[0] + (tri[1] - tri[0]) * x + (tri[2] - tri[0]) * y;
                let n = (tri[1] - tri[0]).cross(tri[2] - tri[0]).normalize();
                let o = (centre + (rng.unit() + n * 1.5 * rng.range(-1.0, 1.0).signum()) * 1.5).as_vec3().as_dvec3();
                rays.push(FamilyRay { ray: ray(o, p - o), target: 0, scaled_from: None });
            }
        }
        let name = if sliver { "sliver triangles (2^-12 off collinear)" } else { "needle triangles (edge 2^-12)" };
        out.push(Family { name: name.into(), objs: vec![Obj::Mesh { v, tris }], rays, spawn: false, separate: false });
    }
    out
}

/// Every family of the suite, at the test's default counts or (`heavy`) its large ones;
/// with `spawn`, the families 1, 2, 4 and 5 spawn mirror rays from their hits (family 8).
pub struct Suite {
    pub far_spheres: Family,
    pub tiny_spheres: Vec<Family>,
    pub direction_scale: Vec<Family>,
    pub far_shapes: Vec<Family>,
    pub planes: Family,
    pub grazing: Vec<Family>,
    pub needles: Vec<Family>,
}

impl Suite {
    pub fn new(heavy: bool, spawn: bool) -> Suite {
        let counts = |light: usize, full: usize| if heavy { full } else { light };
        let tiny_spheres = [false, true]
            .into_iter()
            .map(|at_one| Family { spawn, ..tiny_spheres(counts(8, 100), counts(16, 200), 12, at_one) })
            .collect();
        let step = if heavy { 10 } else { 20 };
        let ks: Vec<i32> = std::iter::once(0).chain((-100..=100).step_by(step).filter(|&k| k != 0)).collect();
        let m = DAffine3::from_translation(DVec3::new(0.25, -0.5, 0.125));
        let direction_scale = every_kind(m)
            .into_iter()
            .enumerate()
            .map(|(i, obj)| direction_scale(obj, counts(8, 100), &ks, 30 + i as u64))
            .collect();
        let kinds: [fn(DAffine3) -> Obj; 8] = [
            |m| Obj::Shape { kind: ShapeKind::Box, m },
            |m| Obj::Shape { kind: ShapeKind::Disk, m },
            |m| Obj::Shape { kind: ShapeKind::Cylinder, m },
            |m| Obj::Shape { kind: ShapeKind::Cone, m },
            |m| Obj::Shape { kind: ShapeKind::Torus { major_radius: 1.0, minor_radius: 0.375 }, m },
            |m| Obj::Shape { kind: ShapeKind::Sphere, m: m * DAffine3::from_scale(DVec3::new(1.0, 0.5, 2.0)) },
            |m| Obj::Csg { m },
            box_triangles,
        ];
        let mut far_shapes = Vec::new();
        for rotated in [false, true] {
            for (i, make) in kinds.iter().enumerate() {
                let fam = far_shape(make, counts(24, 2000), 40 + i as u64, rotated);
                // A mirror ray may meet a torus again: no self-hit count there.
                let convex = !matches!(fam.objs[0], Obj::Shape { kind: ShapeKind::Torus { .. }, .. });
                far_shapes.push(Family { spawn: spawn && convex, ..fam });
            }
        }
        Suite {
            far_spheres: Family { spawn, ..far_spheres(counts(8, 100), counts(16, 200), 11) },
            tiny_spheres,
            direction_scale,
            far_shapes,
            planes: Family { spawn, ..far_planes(counts(2, 8), counts(32, 1000), 13) },
            grazing: grazing(counts(16, 1000), 14),
            needles: needles(counts(8, 100), counts(8, 100), 15),
        }
    }

    /// All families, each once (with `spawn`, the spawning ones spawn).
    pub fn all(self) -> Vec<Family> {
        let mut out = vec![self.far_spheres];
        out.extend(self.tiny_spheres);
        out.extend(self.direction_scale);
        out.extend(self.far_shapes);
        out.push(self.planes);
        out.extend(self.grazing);
        out.extend(self.needles);
        out
    }
}

// ---------------------------------------------------------------------------------------
// Scoring

/// A family's figures in one mode (the table's columns).
#[derive(Clone, Debug, Default)]
pub struct Score {
    pub rays: usize,
    pub ambiguous: usize,
    pub wrong_hit_miss: usize,
    pub t_off: usize,
    pub wrong_object: usize,
    pub normal_off: usize,
    pub nan: usize,
    /// Rays counted wrong (hit/miss, t, object, normal) that lie within the mode's own
    /// rounding margin (`Expected::marginal`).
    pub wrong_within_rounding: usize,
    pub spawned: usize,
    pub self_hits: Option<usize>,
    /// Rays whose answer differs from their k = 0 twin's beyond t scaled by 2^-k
    /// (direction-scale family only).
    pub scale_differs: Option<usize>,
    /// The scale exponents k whose rays differ from their k = 0 twin, with how many.
    pub differing_ks: std::collections::BTreeMap<i32, usize>,
    /// Why the mode refused the family (f64 on kinds it does not cover).
    pub refused: Option<String>,
    /// The textbook does not cover a kind of this family.
    pub not_applicable: bool,
    /// A few failing rays, described.
    pub examples: Vec<String>,
    /// Device time of the family's traces (closest hit, and the spawned rays' trace).
    pub seconds: f64,
}

impl Score {
    /// Adds another part's figures (a `separate` family's scenes) to these.
    pub fn add(&mut self, o: Score) {
        self.rays += o.rays;
        self.ambiguous += o.ambiguous;
        self.wrong_hit_miss += o.wrong_hit_miss;
        self.t_off += o.t_off;
        self.wrong_object += o.wrong_object;
        self.normal_off += o.normal_off;
        self.nan += o.nan;
        self.wrong_within_rounding += o.wrong_within_rounding;
        self.spawned += o.spawned;
        let sum = |a: Option<usize>, b: Option<usize>| {
            if a.is_none() && b.is_none() {
                None
            } else {
                Some(a.unwrap_or(0) + b.unwrap_or(0))
            }
        };
        self.self_hits = sum(self.self_hits, o.self_hits);
        self.scale_differs = sum(self.scale_differs, o.scale_differs);
        for (k, n) in o.differing_ks {
            *self.differing_ks.entry(k).or_insert(0) += n;
        }
        self.refused = self.refused.take().or(o.refused);
        self.not_applicable |= o.not_applicable;
        self.seconds += o.seconds;
        let room = 6usize.saturating_sub(self.examples.len());
        self.examples.extend(o.examples.into_iter().take(room));
    }

    /// The rays counted wrong in any column (NaN, self-hits and scale differences included).
    pub fn failures(&self) -> usize {
        self.wrong_hit_miss
            + self.t_off
            + self.wrong_object
            + self.normal_off
            + self.nan
            + self.self_hits.unwrap_or(0)
            + self.scale_differs.unwrap_or(0)
    }

    fn example(&mut self, what: &str, r: &Ray, e: &Expected, got: String) {
        if self.examples.len() < 6 {
            let exp = match e.hit {
                Some(h) => {
                    format!("hit t = {:e} n = {:.6?} (object {}, prim {})", h.t, h.normal.to_array(), h.obj, h.prim)
                }
                None => "miss".into(),
            };
            self.examples.push(format!("{what}: o = {:?} d = {:?}: expected {exp}, got {got}", r.origin, r.dir));
        }
    }
}

fn angle(a: DVec3, b: DVec3) -> f64 {
    let (a, b) = (a.normalize(), b.normalize());
    if !(a.is_finite() && b.is_finite()) {
        return f64::INFINITY;
    }
    // atan2 of |a x b| and a . b: accurate at small angles.
    a.cross(b).length().atan2(a.dot(b))
}

fn hit_nan(h: &Hit) -> bool {
    [h.t, h.u, h.v].iter().chain(&h.point).chain(&h.normal).chain(&h.error).any(|x| x.is_nan())
}

/// A mode's answer to a ray: object index into the family, prim, t, normal (f32).
type Answer = Option<(usize, u32, f32, Vec3)>;

/// Scores answers against the reference (`expected` per ray, for this mode).
fn score_answers(fam: &Family, mode: Mode, answers: &[Answer], nans: &[bool], score: &mut Score) {
    for (i, (fr, ans)) in fam.rays.iter().zip(answers).enumerate() {
        score.rays += 1;
        let e = expected(&fam.objs, fr.target, &fr.ray, mode);
        let nan = nans[i] || ans.is_some_and(|a| a.2.is_nan() || a.3.is_nan());
        let got = || match ans {
            Some((obj, prim, t, n)) => format!("hit t = {t:e} n = {:?} (object {obj}, prim {prim})", n.to_array()),
            None => "miss".into(),
        };
        if nan {
            score.nan += 1;
            score.example("NaN", &fr.ray, &e, got());
        }
        if let Some((j, k)) = fr.scaled_from {
            let base = answers[j];
            let s = 2f32.powi(-k);
            let same = match (base, ans) {
                (None, None) => true,
                (Some(a), Some(b)) => a.0 == b.0 && a.1 == b.1 && (a.2 * s).to_bits() == b.2.to_bits() && a.3 == b.3,
                _ => false,
            };
            if !same {
                *score.scale_differs.get_or_insert(0) += 1;
                *score.differing_ks.entry(k).or_insert(0) += 1;
                if score.examples.len() < 6 {
                    score.examples.push(format!(
                        "2^{k}: o = {:?} d = {:?}: k = 0 gave {base:?}, 2^{k} gave {ans:?}",
                        fr.ray.origin, fr.ray.dir
                    ));
                }
            } else {
                score.scale_differs.get_or_insert(0);
            }
        }
        if e.ambiguous {
            score.ambiguous += 1;
            continue;
        }
        let before = score.wrong_hit_miss + score.t_off + score.wrong_object + score.normal_off;
        score_one(fam, mode, fr, &e, ans, &got(), score);
        if e.marginal && score.wrong_hit_miss + score.t_off + score.wrong_object + score.normal_off > before {
            score.wrong_within_rounding += 1;
        }
    }
}

/// Scores one unambiguous ray's answer into the hit/miss, object, t and normal columns.
fn score_one(fam: &Family, mode: Mode, fr: &FamilyRay, e: &Expected, ans: &Answer, got: &str, score: &mut Score) {
    {
        match (e.hit, ans) {
            (None, None) => {}
            (Some(_), None) | (None, Some(_)) => {
                score.wrong_hit_miss += 1;
                score.example("wrong hit/miss", &fr.ray, e, got.into());
            }
            (Some(h), Some((obj, prim, t, n))) => {
                let has_prims = matches!(fam.objs[h.obj], Obj::Mesh { .. } | Obj::Instance { .. });
                if h.obj != *obj || (has_prims && h.prim != *prim) {
                    score.wrong_object += 1;
                    score.example("wrong object", &fr.ray, e, got.into());
                    return;
                }
                if ((*t as f64) - h.t).abs() > mode.t_tolerance(&h) || t.is_nan() {
                    score.t_off += 1;
                    score.example("t off", &fr.ray, e, got.into());
                }
                let err = angle(n.as_dvec3(), h.normal);
                if err.is_nan() || err > NORMAL_TOL {
                    score.normal_off += 1;
                    score.example("normal off", &fr.ray, e, got.into());
                }
            }
        }
    }
}

/// The mirror direction of `d` about the reference normal, on the side `d` came from.
fn mirror(d: DVec3, n: DVec3) -> DVec3 {
    let n = if n.dot(d) < 0.0 { n } else { -n };
    d - 2.0 * d.dot(n) * n
}

/// Scores one family in one mode. For the tracer modes a Tracer is built for the family's
/// scene (a refusal is recorded, not a panic); with `fam.spawn`, a mirror ray is spawned
/// from every correct, unambiguous hit and its re-hits of the object left are counted
/// (`Tracer::spawn`; the naive mode: origin the hit point, tmin 1e-4 / |d|, the textbook).
pub fn score(ctx: &Context, fam: &Family, mode: Mode) -> Score {
    score_with(ctx, fam, mode, &Knobs::default())
}

/// The renderer settings that `score_with` varies beside the precision (the mode's).
#[derive(Clone, Copy, Debug, Default)]
pub struct Knobs {
    pub ray_origin: RayOrigin,
    pub triangle_test: TriangleTest,
}

/// `score` with these settings; the device time of the traces (and spawns) is added to
/// `Score::seconds`.
pub fn score_with(ctx: &Context, fam: &Family, mode: Mode, knobs: &Knobs) -> Score {
    if fam.separate && fam.objs.len() > 1 {
        let mut total = Score::default();
        for (i, obj) in fam.objs.iter().enumerate() {
            let rays = fam.rays.iter().filter(|r| r.target == i).map(|r| FamilyRay { target: 0, ..*r }).collect();
            let one =
                Family { name: fam.name.clone(), objs: vec![obj.clone()], rays, spawn: fam.spawn, separate: false };
            total.add(score_with(ctx, &one, mode, knobs));
        }
        return total;
    }
    let mut score = Score::default();
    let rays: Vec<Ray> = fam.rays.iter().map(|r| r.ray).collect();
    if mode == Mode::Naive {
        let mut answers = Vec::new();
        for r in &rays {
            match naive(&fam.objs, r, 0.0) {
                Some(a) => answers.push(a),
                None => {
                    score.not_applicable = true;
                    return score;
                }
            }
        }
        let nans = vec![false; rays.len()];
        score_answers(fam, mode, &answers, &nans, &mut score);
        if fam.spawn {
            let mut selfs = 0;
            for (fr, a) in fam.rays.iter().zip(&answers) {
                let e = expected(&fam.objs, fr.target, &fr.ray, mode);
                let (Some(h), Some((obj, _, t, _))) = (e.hit, a) else { continue };
                if e.ambiguous || h.obj != *obj {
                    continue;
                }
                let (o, d) = (Vec3::from(fr.ray.origin), Vec3::from(fr.ray.dir));
                let p = o + *t * d;
                let w = mirror(d.as_dvec3(), h.normal).as_vec3();
                let r = Ray { origin: p.to_array(), tmin: 0.0, dir: w.to_array(), tmax: f32::INFINITY };
                score.spawned += 1;
                if let Some(Some((again, ..))) = naive(&fam.objs, &r, 1e-4 / w.length()) {
                    selfs += (again == *obj) as usize;
                }
            }
            score.self_hits = Some(selfs);
        }
        return score;
    }
    let precision = if mode == Mode::F64 { Precision::F64 } else { Precision::F32 };
    let (mut scene, ids) = scene_of(&fam.objs, precision);
    scene.settings.ray_origin = knobs.ray_origin;
    scene.settings.triangle_test = knobs.triangle_test;
    let tracer = match Tracer::new(ctx, &scene, BvhPreset::default()) {
        Ok(t) => t,
        Err(e) => {
            score.rays = rays.len();
            score.refused = Some(e.to_string());
            return score;
        }
    };
    // The first dispatch pays the driver's compile (seconds on lavapipe): not timed.
    if let Err(e) = tracer.trace(&rays[..rays.len().min(32)]) {
        score.rays = rays.len();
        score.refused = Some(e.to_string());
        return score;
    }
    let hits = match tracer.trace_timed(&rays) {
        Ok((h, time)) => {
            score.seconds += time.as_secs_f64();
            h
        }
        Err(e) => {
            score.rays = rays.len();
            score.refused = Some(e.to_string());
            return score;
        }
    };
    let index_of = |object: u32| ids.iter().position(|&id| id == object);
    let answers: Vec<Answer> = hits
        .iter()
        .map(|h| h.is_hit().then(|| (index_of(h.object).unwrap_or(usize::MAX), h.prim, h.t, Vec3::from(h.normal))))
        .collect();
    let nans: Vec<bool> = hits.iter().map(hit_nan).collect();
    score_answers(fam, mode, &answers, &nans, &mut score);
    if fam.spawn {
        let mut from = Vec::new();
        let mut to = Vec::new();
        for (fr, h) in fam.rays.iter().zip(&hits) {
            let e = expected(&fam.objs, fr.target, &fr.ray, mode);
            let Some(r) = e.hit else { continue };
            if e.ambiguous || !h.is_hit() || index_of(h.object) != Some(r.obj) {
                continue;
            }
            // A ray that started inside a convex object meets it from within, and the
            // mirror ray meets it again, rightly: only hits from outside are spawned.
            let d = Vec3::from(fr.ray.dir).as_dvec3();
            let open = matches!(fam.objs[r.obj], Obj::Plane { .. } | Obj::Shape { kind: ShapeKind::Disk, .. });
            if !open && d.dot(r.normal) >= 0.0 {
                continue;
            }
            let w = mirror(d, r.normal);
            from.push(*h);
            to.push(SpawnTo::Direction(w.as_vec3().to_array()));
        }
        if from.is_empty() {
            score.self_hits = Some(0);
            return score;
        }
        match tracer.spawn(&from, &to).and_then(|s| Ok((tracer.trace_timed(&s)?, s))) {
            Ok(((again, time), spawned)) => {
                score.seconds += time.as_secs_f64();
                score.spawned = from.len();
                score.nan += spawned
                    .iter()
                    .filter(|r| r.origin.iter().chain(&r.dir).chain([&r.tmin, &r.tmax]).any(|x| x.is_nan()))
                    .count();
                score.nan += again.iter().filter(|h| hit_nan(h)).count();
                let mut selfs = 0;
                for ((src, hit), ray) in from.iter().zip(&again).zip(&spawned) {
                    if hit.is_hit() && hit.object == src.object {
                        selfs += 1;
                        if score.examples.len() < 6 {
                            score.examples.push(format!(
                                "self-hit: from {:?} (n {:?}) spawned o = {:?} d = {:?} re-hit at t = {:e}",
                                src.point, src.normal, ray.origin, ray.dir, hit.t
                            ));
                        }
                    }
                }
                score.self_hits = Some(selfs);
            }
            Err(e) => score.refused = Some(format!("spawn: {e}")),
        }
    }
    score
}

// ---------------------------------------------------------------------------------------
// The table

/// The table's header (markdown).
pub fn table_header() -> String {
    "| family | mode | rays | ambiguous | wrong hit/miss | t off | wrong object | normal > 1e-3 rad | NaN | self-hits | differs from k = 0 | of the wrong, within f32 rounding |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n".into()
}

/// One markdown row per mode of a family; a count worse than the naive formula's is marked
/// with "!".
pub fn table_rows(name: &str, scores: &[(Mode, Score)]) -> String {
    let naive = scores.iter().find(|(m, s)| *m == Mode::Naive && !s.not_applicable).map(|(_, s)| s.clone());
    let mut out = String::new();
    for (mode, s) in scores {
        if let Some(why) = &s.refused {
            let short: String = why.chars().take(60).collect();
            out.push_str(&format!("| {name} | {} | {} | refused: {short}... | | | | | | | | |\n", mode.name(), s.rays));
            continue;
        }
        if s.not_applicable {
            out.push_str(&format!("| {name} | {} | - | n/a (no textbook form) | | | | | | | | |\n", mode.name()));
            continue;
        }
        // "!": worse than the naive formula (the f64 row's t column has a tighter tolerance).
        let cell = |v: usize, n: Option<usize>| {
            let worse = *mode != Mode::Naive && n.is_some_and(|n| v > n);
            format!("{v}{}", if worse { " !" } else { "" })
        };
        let opt = |v: Option<usize>, n: Option<Option<usize>>| match v {
            Some(v) => cell(v, n.flatten()),
            None => "-".into(),
        };
        let nv = naive.as_ref();
        out.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            mode.name(),
            s.rays,
            s.ambiguous,
            cell(s.wrong_hit_miss, nv.map(|n| n.wrong_hit_miss)),
            cell(s.t_off, nv.filter(|_| *mode == Mode::F32).map(|n| n.t_off)),
            cell(s.wrong_object, nv.map(|n| n.wrong_object)),
            cell(s.normal_off, nv.map(|n| n.normal_off)),
            cell(s.nan, nv.map(|n| n.nan)),
            opt(s.self_hits, nv.map(|n| n.self_hits)),
            opt(s.scale_differs, None),
            if *mode == Mode::F64 { "-".to_string() } else { s.wrong_within_rounding.to_string() },
        ));
    }
    out
}

/// Whether a tracer mode meets the goal on a family: not refused, 0 in every
/// column, and (implied) never worse than the naive formula.
pub fn meets_goal(s: &Score) -> bool {
    s.refused.is_none() && s.failures() == 0
}
