// Instances of shared meshes: a two-level BVH. The top level (inst_nodes over
// inst_prims, layout.wgsl's Instance) bounds each instance in world space; its leaf
// test moves the ray into the instance's object space with M^-1, the direction NOT
// normalised so that t is the same in both spaces, and traverses the bottom-level BVH
// of the instance's mesh (blas_nodes over blas_prims, object-space triangles; every
// mesh's BLAS is concatenated there, the instance's root word already rebased). The
// BLAS leaf test is the scene's triangle test, composed as blas_leaf. During traversal
// a hit has Hit.object = KIND_INST, Hit.prim = the slot in blas_prims and Hit.material =
// the slot in inst_prims; inst_finalize fills in the rest. The two traversals each keep
// their own stack of STACK_SIZE entries, at least the deeper of the two trees.

// The BLAS root of the instance being traversed (the BVH template reads KIND_ROOT).
var<private> blas_ROOT: u32;
// The instance's object-space ray in `wide` arithmetic (f64 where the device has it), for
// the BLAS test's t from the triangle's plane: the f32 local ray's rounding would be t's.
var<private> blas_origin_wide: vec3<wide>;
var<private> blas_dir_wide: vec3<wide>;

fn inst_point_to_object(s: Instance, p: vec3<f32>) -> vec3<f32> {
    return affine_point_to_object(Affine(s.to_object0, s.to_object1, s.to_object2), Affine(s.to_world0, s.to_world1, s.to_world2), p);
}

fn inst_dir_to_object(s: Instance, d: vec3<f32>) -> vec3<f32> {
    return affine_dir(Affine(s.to_object0, s.to_object1, s.to_object2), d);
}

// Tests instances first..first+count; returns true when any_hit and one was hit.
fn inst_leaf(first: u32, count: u32, ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    for (var i = first; i < first + count; i += 1u) {
        let inst = inst_prims_at(i);
        let local = Ray(inst_point_to_object(inst, ray.origin), ray.tmin, inst_dir_to_object(inst, ray.dir), ray.tmax);
        blas_ROOT = inst.root;
        blas_origin_wide = inst_origin_wide(inst, ray.origin);
        blas_dir_wide = inst_linear_wide(inst, vec3<wide>(ray.dir));
        let before = (*hit).t;
        let found = traverse_blas(local, any_hit, hit);
        if (*hit).t < before {
            (*hit).material = i; // a triangle of this instance was recorded
        }
        if found {
            return true;
        }
    }
    return false;
}
