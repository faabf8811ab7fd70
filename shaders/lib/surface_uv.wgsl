// The texture coordinates of a hit: interpolated from the mesh's per-vertex (u, v) when the
// object has them (object_uv_base), else the shape's own (u, v).
fn surface_uv(hit: Hit) -> vec2<f32> {
    let base = object_uv_base[hit.object];
    if base == NO_TEXTURE {
        return vec2<f32>(hit.u, hit.v);
    }
    // For triangles, the hit's (u, v) are the barycentrics b1 and b2.
    let t = tri_uvs[base + hit.prim];
    return t.uv0 * (1.0 - hit.u - hit.v) + t.uv1 * hit.u + t.uv2 * hit.v;
}
