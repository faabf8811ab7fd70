// The triangle's t from its plane (composed with the watertight test, whose t it is, and
// under the ray-query backend, which takes it for the driver's triangles' t).

// The distance along dir to the triangle's plane, dot(n, v - o) / dot(n, dir), with n the
// cross product of the two shortest edges: their angle is the triangle's largest, at
// least 60 degrees, so n keeps its digits for needles, where the t interpolated from the
// edge functions loses them (relative 1e-4 for an edge 2^-12 of the others) to the
// cancellation in det = u + v + w. In `wide` arithmetic (f64 where the device has it:
// the edges, from the vertices as stored, and their products are then exact, and t is
// rounded once to f32).
fn tri_plane_t(tri: Triangle, origin: vec3<wide>, dir: vec3<wide>) -> f32 {
    let v0 = vec3<wide>(tri.v0);
    let v1 = vec3<wide>(tri.v1);
    let v2 = vec3<wide>(tri.v2);
    let e0 = v1 - v0;
    let e1 = v2 - v1;
    let e2 = v0 - v2;
    let l = vec3<wide>(dot(e0, e0), dot(e1, e1), dot(e2, e2));
    // cross(e0, e1) = cross(e1, e2) = cross(e2, e0): the same normal from any pair.
    var n = cross(e0, e1);
    var p = v1;
    if l.x >= l.y && l.x >= l.z {
        n = cross(e1, e2);
        p = v2;
    } else if l.y >= l.z {
        n = cross(e2, e0);
        p = v0;
    }
    return f32(dot(n, p - origin) / dot(n, dir));
}
