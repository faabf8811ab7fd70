// The watertight ray-triangle test of Woop, Benthin and Wald (JCGT 2013): vertices are
// moved into a ray-aligned frame (shear and permutation, so the ray is the +z axis) and
// the 2-D edge functions U, V, W are evaluated there. A point exactly on an edge gives an
// edge function of exactly 0 in both triangles sharing the edge, and zero is accepted by
// both: no ray passes between two triangles of a closed mesh. As in the paper, an edge
// function that comes out exactly 0 is recomputed in double precision on devices with
// shaderFloat64 (EDGE_FALLBACK, lib/float_error.wgsl's edge_functions_precise): the two
// triangles sharing an edge compute it from the same products with opposite signs, so
// the f64 value gives the edge to exactly one of them unless the ray truly meets it.

// A bound on the rounding error of t (pbrt-v4 6.8.4, "Conservative ray-triangle t"):
// from the sheared vertices (x, y; z unscaled and scaled by sz), the edge functions and
// 1 / det. A hit at t below it may lie behind the origin, as for a ray spawned just off
// this very triangle, so it is not taken. Unlike pbrt-v4's code, the shear's error is
// |s_x| max |z| with z unscaled (pbrt adds the scaled z), which keeps the bound's units
// right for directions of any length (an instance's object-space direction is M^-1 d).
// In `real` arithmetic, with gamma(n) of real's own epsilon.
fn tri_delta_t(ax: real, ay: real, bx: real, by: real, cx: real, cy: real, z: vec3<real>, shear: vec3<real>, e: vec3<real>, inv_det: real) -> real {
    let max_z = max(max(abs(z.x), abs(z.y)), abs(z.z));
    let max_zt = max_z * abs(shear.z);
    let delta_z = real_gamma(3.0) * max_zt;
    let max_xt = max(max(abs(ax), abs(bx)), abs(cx));
    let max_yt = max(max(abs(ay), abs(by)), abs(cy));
    let delta_x = real_gamma(5.0) * (max_xt + abs(shear.x) * max_z);
    let delta_y = real_gamma(5.0) * (max_yt + abs(shear.y) * max_z);
    let delta_e = 2.0 * (real_gamma(2.0) * max_xt * max_yt + delta_y * max_xt + delta_x * max_yt);
    let max_e = max(max(abs(e.x), abs(e.y)), abs(e.z));
    return 3.0 * (real_gamma(3.0) * max_e * max_zt + delta_e * max_zt + delta_z * max_e) * abs(inv_det);
}

// Tests triangles first..first+count; returns true when any_hit and one was hit. The
// arithmetic is `real`: f32, or f64 in the f64 precision mode.
fn tri_leaf(first: u32, count: u32, ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    // The ray's frame: kz the direction's largest axis, kx, ky the others (swapped when
    // dir[kz] < 0 to keep the winding), and the shear that maps dir to (0, 0, 1 / dir[kz]).
    let dir = vec3<real>(ray.dir);
    let origin = vec3<real>(ray.origin);
    let a = abs(dir);
    var kz = 2u;
    if a.x > a.y && a.x > a.z {
        kz = 0u;
    } else if a.y > a.z {
        kz = 1u;
    }
    var kx = (kz + 1u) % 3u;
    var ky = (kx + 1u) % 3u;
    if dir[kz] < 0.0 {
        let k = kx;
        kx = ky;
        ky = k;
    }
    let sz = 1.0 / dir[kz];
    let sx = dir[kx] * sz;
    let sy = dir[ky] * sz;
    for (var i = first; i < first + count; i += 1u) {
        let tri = tri_prims_at(i);
        let pa = vec3<real>(tri.v0) - origin;
        let pb = vec3<real>(tri.v1) - origin;
        let pc = vec3<real>(tri.v2) - origin;
        let ax = pa[kx] - sx * pa[kz];
        let ay = pa[ky] - sy * pa[kz];
        let bx = pb[kx] - sx * pb[kz];
        let by = pb[ky] - sy * pb[kz];
        let cx = pc[kx] - sx * pc[kz];
        let cy = pc[ky] - sy * pc[kz];
        var u = cx * by - cy * bx;
        var v = ax * cy - ay * cx;
        var w = bx * ay - by * ax;
        if EDGE_FALLBACK && (u == 0.0 || v == 0.0 || w == 0.0) {
            let e = edge_functions_precise(ax, ay, bx, by, cx, cy);
            u = e.x;
            v = e.y;
            w = e.z;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            continue;
        }
        let det = u + v + w;
        if det == 0.0 {
            continue; // seen edge-on, or a zero-area triangle
        }
        let t_scaled = (u * pa[kz] + v * pb[kz] + w * pc[kz]) * sz;
        let inv_det = 1.0 / det;
        let t = f32(t_scaled * inv_det);
        let z = vec3<real>(pa[kz], pb[kz], pc[kz]);
        if t <= f32(tri_delta_t(ax, ay, bx, by, cx, cy, z, vec3<real>(sx, sy, sz), vec3<real>(u, v, w), inv_det)) {
            continue; // not conservatively beyond the origin: at most rounding away from it
        }
        // The hit is decided; its distance is the plane's (tri_plane_t), where that is finite.
        // (An instance's BLAS passes its object-space ray as computed in `wide`.)
        let tp = tri_plane_t(tri, vec3<wide>(ray.origin), vec3<wide>(ray.dir));
        if record_hit(hit, select(t, tp, tp > 0.0 && tp < f32_infinity()), ray.tmin, i, KIND_TRI) {
            (*hit).u = f32(v * inv_det);
            (*hit).v = f32(w * inv_det);
            if any_hit {
                return true;
            }
        }
    }
    return false;
}
