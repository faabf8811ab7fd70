// CSG objects (layout::SHAPE_CSG): per ray, every primitive of the tree gives its list of
// ray-interval spans over the whole line (entry and exit t, each with the surface it
// crosses), and the lists are combined bottom-up by the set operations (Roth 1982), the
// tree's records in postfix order evaluated on a stack of span lists. The generated
// header gives CSG_STACK (the deepest stack this scene's trees need), CSG_MAX_SPANS (the
// most spans kept per list; the scene loader rejects trees that could need more) and
// csg_prim_spans / csg_prim_surface, switching over the primitive kinds present.
// A boundary's surface code: (node index within the tree) * 16 + part * 2 + flip, flip
// set on the surfaces of a difference's right operand (their outward normal is inward).
// The closest hit is the first boundary beyond tmin: an entry, or an exit when the ray
// starts inside. The same list answers any-hit queries, so shadows agree with it.

const CSG_WIDTH: u32 = 2u * CSG_MAX_SPANS; // boundaries per list
const CSG_FLIP: u32 = 1u;

var<private> csg_t: array<real, CSG_ENTRIES>; // (CSG_STACK + 1) lists: the last is scratch
var<private> csg_s: array<u32, CSG_ENTRIES>;
var<private> csg_n: array<u32, CSG_LISTS>; // boundaries in each list

// Appends the span [t0, t1] (skipped when empty or NaN) to list `level`.
fn csg_push(level: u32, t0: real, s0: u32, t1: real, s1: u32) {
    let n = csg_n[level];
    if !(t0 <= t1) || n + 2u > CSG_WIDTH {
        return;
    }
    let at = level * CSG_WIDTH + n;
    csg_t[at] = t0;
    csg_s[at] = s0;
    csg_t[at + 1u] = t1;
    csg_s[at + 1u] = s1;
    csg_n[level] = n + 2u;
}

// The unit sphere's span: the quadratic's two roots, as unit_sphere_intersect.
fn csg_sphere_spans(o: vec3<real>, d: vec3<real>, level: u32, code: u32) {
    let a = dot(d, d);
    let b = dot(o, d);
    let c = dot(o, o) - 1.0;
    let l = o - (b / a) * d;
    let disc = a * (1.0 - dot(l, l));
    if !(disc >= 0.0) {
        return;
    }
    let t = shape_quadratic_roots(a, b, c, disc);
    csg_push(level, min(t.x, t.y), code, max(t.x, t.y), code);
}

// The slab interval of one axis of [-1, 1] (lo, hi) and the ray's sense along it; an
// axis the ray is parallel to is (-inf, inf) or empty.
fn csg_slab(o: real, d: real) -> vec2<real> {
    if d == 0.0 {
        return select(vec2<real>(1.0, -1.0), vec2<real>(-3.0e38, 3.0e38), abs(o) <= 1.0);
    }
    let ta = (-1.0 - o) / d;
    let tb = (1.0 - o) / d;
    return vec2<real>(min(ta, tb), max(ta, tb));
}

// The box [-1, 1]^3: parts 2 * axis + (0 for the +face, 1 for the -face), as box.wgsl.
fn csg_box_spans(o: vec3<real>, d: vec3<real>, level: u32, code: u32) {
    var near = real(-3.0e38);
    var far = real(3.0e38);
    var near_part = 0u;
    var far_part = 0u;
    for (var k = 0u; k < 3u; k += 1u) {
        let s = csg_slab(o[k], d[k]);
        if s.x > near {
            near = s.x;
            near_part = 2u * k + select(0u, 1u, d[k] > 0.0);
        }
        if s.y < far {
            far = s.y;
            far_part = 2u * k + select(1u, 0u, d[k] > 0.0);
        }
    }
    csg_push(level, near, code + 2u * near_part, far, code + 2u * far_part);
}

// The capped cylinder: the body's interval (x^2 + z^2 <= 1) cut by the slab |y| <= 1.
// Parts: 0 body, 1 top cap, 2 bottom cap, as cylinder.wgsl.
fn csg_cylinder_spans(o: vec3<real>, d: vec3<real>, level: u32, code: u32) {
    var b0 = real(-3.0e38);
    var b1 = real(3.0e38);
    let a = d.x * d.x + d.z * d.z;
    if a > 0.0 {
        let b = o.x * d.x + o.z * d.z;
        let c = o.x * o.x + o.z * o.z - 1.0;
        let l = o.xz - (b / a) * d.xz;
        let disc = a * (1.0 - dot(l, l));
        if !(disc >= 0.0) {
            return;
        }
        let t = shape_quadratic_roots(a, b, c, disc);
        b0 = min(t.x, t.y);
        b1 = max(t.x, t.y);
    } else if o.x * o.x + o.z * o.z > 1.0 {
        return;
    }
    let y = csg_slab(o.y, d.y);
    // Entering the slab through y = -1 (bottom cap, 2) when d.y > 0, else through the top.
    let enter_cap = select(1u, 2u, d.y > 0.0);
    let leave_cap = select(2u, 1u, d.y > 0.0);
    let t0 = max(b0, y.x);
    let t1 = min(b1, y.y);
    csg_push(level, t0, code + 2u * select(0u, enter_cap, y.x > b0), t1, code + 2u * select(0u, leave_cap, y.y < b1));
}

// The capped cone: inside the double cone (f <= 0, f as cone.wgsl) within the slab
// |y| <= 1, which holds only the lower nappe, so the result is one interval. The double
// cone's inside along the line is [s0, s1] (a > 0), or (-inf, s0] and [s1, inf) (a < 0),
// or a half line (a = 0); each piece is cut by the slab and the non-empty one kept.
// Parts: 0 body, 1 cap (y = -1).
fn csg_cone_spans(o: vec3<real>, d: vec3<real>, level: u32, code: u32) {
    let ts = -dot(o, d) / dot(d, d);
    let p = o + ts * d;
    let h = 1.0 - p.y;
    let a = d.x * d.x + d.z * d.z - 0.25 * d.y * d.y;
    let b = p.x * d.x + p.z * d.z + 0.25 * h * d.y;
    let c = p.x * p.x + p.z * p.z - 0.25 * h * h;
    var lo = array<real, 2>(3.0e38, 3.0e38);
    var hi = array<real, 2>(-3.0e38, -3.0e38);
    let disc = b * b - a * c;
    if a == 0.0 {
        // 2 b s + c <= 0
        if b > 0.0 {
            lo[0] = -3.0e38;
            hi[0] = ts - c / (2.0 * b);
        } else if b < 0.0 {
            lo[0] = ts - c / (2.0 * b);
            hi[0] = 3.0e38;
        } else if c <= 0.0 {
            lo[0] = -3.0e38;
            hi[0] = 3.0e38;
        }
    } else if disc >= 0.0 {
        let s = shape_quadratic_roots(a, b, c, disc);
        let r0 = ts + min(s.x, s.y);
        let r1 = ts + max(s.x, s.y);
        if a > 0.0 {
            lo[0] = r0;
            hi[0] = r1;
        } else {
            lo[0] = -3.0e38;
            hi[0] = r0;
            lo[1] = r1;
            hi[1] = 3.0e38;
        }
    } else if a < 0.0 {
        lo[0] = -3.0e38;
        hi[0] = 3.0e38;
    }
    let y = csg_slab(o.y, d.y);
    var best0 = real(3.0e38);
    var best1 = real(-3.0e38);
    var part0 = 0u;
    var part1 = 0u;
    for (var k = 0u; k < 2u; k += 1u) {
        let t0 = max(lo[k], y.x);
        let t1 = min(hi[k], y.y);
        if t0 <= t1 && t1 - t0 >= best1 - best0 {
            best0 = t0;
            best1 = t1;
            // The slab face crossed is the cap only at y = -1 (entered there when d.y > 0).
            part0 = select(0u, select(0u, 1u, d.y > 0.0), y.x > lo[k]);
            part1 = select(0u, select(1u, 0u, d.y > 0.0), y.y < hi[k]);
        }
    }
    csg_push(level, best0, code + 2u * part0, best1, code + 2u * part1);
}

// Combines list `la` (left) and `la + 1` (right) by `op` into list `la`: a merge of the
// boundaries in t order that tracks whether the ray is inside each operand and emits a
// boundary wherever the result's inside changes.
fn csg_combine(la: u32, op: u32) {
    let lb = la + 1u;
    let na = csg_n[la];
    let nb = csg_n[lb];
    let base_a = la * CSG_WIDTH;
    let base_b = lb * CSG_WIDTH;
    let base_o = CSG_STACK * CSG_WIDTH;
    var i = 0u;
    var j = 0u;
    var in_a = false;
    var in_b = false;
    var inside = false;
    var out = 0u;
    for (var step = 0u; step < 2u * CSG_WIDTH; step += 1u) {
        if i >= na && j >= nb {
            break;
        }
        var from_a = j >= nb;
        if i < na && j < nb {
            from_a = csg_t[base_a + i] <= csg_t[base_b + j];
        }
        var t: real;
        var s: u32;
        if from_a {
            t = csg_t[base_a + i];
            s = csg_s[base_a + i];
            in_a = (i & 1u) == 0u;
            i += 1u;
        } else {
            t = csg_t[base_b + j];
            s = csg_s[base_b + j];
            if op == CSG_DIFFERENCE {
                s ^= CSG_FLIP;
            }
            in_b = (j & 1u) == 0u;
            j += 1u;
        }
        var now = in_a && !in_b;
        if op == CSG_UNION {
            now = in_a || in_b;
        } else if op == CSG_INTERSECTION {
            now = in_a && in_b;
        }
        if now != inside && out < CSG_WIDTH {
            csg_t[base_o + out] = t;
            csg_s[base_o + out] = s;
            out += 1u;
            inside = now;
        }
    }
    for (var k = 0u; k < out; k += 1u) {
        csg_t[base_a + k] = csg_t[base_o + k];
        csg_s[base_a + k] = csg_s[base_o + k];
    }
    csg_n[la] = out & ~1u;
}

// The closest boundary of the CSG tree at shape_prims[header] in (tmin, tmax), its
// surface code as the part. (o, d): the world ray (a CSG leaf's transform is identity).
fn csg_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, header: u32) -> ShapeHit {
    let count = shape_prims_at(header).object;
    var top = 0u;
    for (var k = 0u; k < count; k += 1u) {
        let node = shape_prims_at(header + 1u + k);
        if node.kind >= CSG_UNION {
            top -= 1u;
            csg_combine(top - 1u, node.kind);
        } else {
            csg_n[top] = 0u;
            csg_prim_spans(node, shape_point_to_object_real(node, o), shape_dir_to_object_real(node, d), top, k * 16u);
            top += 1u;
        }
    }
    for (var k = 0u; k < csg_n[0]; k += 1u) {
        let t = csg_t[k];
        if t > tmin {
            if t < tmax {
                return ShapeHit(t, csg_s[k]);
            }
            break;
        }
    }
    return shape_miss();
}

// Normal and (u, v) of the CSG hit: the primitive's surface, flipped on subtracted parts.
fn csg_finalize(s: Shape, ray: Ray, hit: ptr<function, Hit>) {
    let code = u32((*hit).u);
    var node = shape_prims_at(bitcast<u32>(s.param) + 1u + code / 16u);
    let part = (code / 2u) % 8u;
    let p = vec3<f32>(shape_point_to_object_real(node, vec3<real>(ray.origin)) + real((*hit).t) * shape_dir_to_object_real(node, vec3<real>(ray.dir)));
    var surface = csg_prim_surface(node, p, part);
    if (code & CSG_FLIP) != 0u {
        surface.normal = -surface.normal;
    }
    node.object = s.object;
    node.material = s.material;
    shape_finish(node, ray, surface, hit);
}
