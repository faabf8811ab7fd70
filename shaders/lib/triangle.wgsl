// Triangles. The leaf test is composed from lib/triangle_watertight.wgsl (the default)
// or lib/triangle_mt.wgsl. During traversal Hit.prim holds the slot in tri_prims, Hit.object
// the kind tag KIND_TRI and (Hit.u, Hit.v) the barycentrics of v1 and v2; tri_finalize
// fills in the rest.

fn tri_finalize(ray: Ray, hit: ptr<function, Hit>) {
    let tri = tri_prims_at((*hit).prim);
    (*hit).normal = normalize(cross(tri.v1 - tri.v0, tri.v2 - tri.v0));
    let p = barycentric_point(tri.v0, tri.v1, tri.v2, (*hit).u, (*hit).v);
    (*hit).point = p.p;
    (*hit).error = p.err;
    (*hit).object = tri.object;
    (*hit).material = tri.material;
    (*hit).prim = tri.prim;
}
