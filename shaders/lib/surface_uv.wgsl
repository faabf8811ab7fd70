// The texture coordinates of a hit: interpolated from the mesh's per-vertex (u, v) when the
// object has them (object_uv_base), else the shape's own (u, v).
fn surface_uv(hit: Hit) -> vec2<f32> {
    let entry = object_uv_base[hit.object];
    if entry == NO_TEXTURE {
        return vec2<f32>(hit.u, hit.v);
    }
    // For triangles, the hit's (u, v) are the barycentrics b1 and b2; a mirroring instance
    // reports them as for its mesh baked with v1 and v2 swapped.
    let t = tri_uvs_at((entry & ~UV_SWAP_BIT) + hit.prim);
    let swap = (entry & UV_SWAP_BIT) != 0u;
    let b1 = select(hit.u, hit.v, swap);
    let b2 = select(hit.v, hit.u, swap);
    return t.uv0 * (1.0 - b1 - b2) + t.uv1 * b1 + t.uv2 * b2;
}
