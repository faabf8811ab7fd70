// The hit on an instance's triangle, completed (composed with instances under either
// backend; the traversal that finds it is lib/instance.wgsl's, or the driver's under the
// ray-query backend). During traversal Hit.object = KIND_INST, Hit.prim = the slot in
// blas_prims, Hit.material = the slot in inst_prims and (Hit.u, Hit.v) the barycentrics
// of v1 and v2 in the mesh's object space.

// M^-1's linear part in `wide`, applied to v.
fn inst_linear_wide(s: Instance, v: vec3<wide>) -> vec3<wide> {
    return vec3<wide>(dot(vec3<wide>(s.to_object0.xyz), v), dot(vec3<wide>(s.to_object1.xyz), v), dot(vec3<wide>(s.to_object2.xyz), v));
}

// A world point in the instance's object space, in `wide`: L^-1 ((p - T_hi) - T_lo).
fn inst_origin_wide(s: Instance, p: vec3<f32>) -> vec3<wide> {
    let t_hi = vec3<wide>(vec3<f32>(s.to_world0.w, s.to_world1.w, s.to_world2.w));
    let t_lo = vec3<wide>(vec3<f32>(s.to_object0.w, s.to_object1.w, s.to_object2.w));
    return inst_linear_wide(s, (vec3<wide>(p) - t_hi) - t_lo);
}

fn inst_finalize(ray: Ray, hit: ptr<function, Hit>) {
    let inst = inst_prims_at((*hit).material);
    let tri = blas_prims_at((*hit).prim);
    // The object-space normal by the inverse transpose, (M^-1)^T n: the rows of M^-1
    // weighted by n's components. This is the normal of the mesh baked into world space
    // with M (whose winding is reversed under a mirroring M, det M < 0: the front side
    // stays the same side of the surface).
    let n = cross(tri.v1 - tri.v0, tri.v2 - tri.v0);
    let to_object = Affine(inst.to_object0, inst.to_object1, inst.to_object2);
    (*hit).normal = affine_normal_back(to_object, n);
    // The object-space point from the barycentrics, then to world space with its error.
    let q = barycentric_point(tri.v0, tri.v1, tri.v2, (*hit).u, (*hit).v);
    let p = point_error_to_world(Affine(inst.to_world0, inst.to_world1, inst.to_world2), to_object, q);
    (*hit).point = p.p;
    (*hit).error = p.err;
    if inst.det_sign < 0.0 {
        // As a mesh baked into world space: a mirrored mesh has v1 and v2 swapped.
        let u = (*hit).u;
        (*hit).u = (*hit).v;
        (*hit).v = u;
    }
    (*hit).object = inst.object;
    (*hit).material = inst.material;
    (*hit).prim = tri.prim;
}
