// The shade stage (Whitted 1980). For each ray of the chunk: on a miss, the background;
// on a hit, the ambient term, a shadow ray per light (unless the surface is a pure
// mirror or glass) carrying its unoccluded diffuse + Phong contribution, and up to two
// children: the mirror ray, or glass's reflected and refracted rays (a true ray tree:
// both are followed). Children go to fixed slots 2i and 2i + 1 with their count in
// child_count; the compact stage packs them, in parent order, into the next queue.

var<immediate> params: PassParams;

// The children of this thread's ray (at most two), kept in registers: each output buffer
// is stored to at one place only, after the branches. On lavapipe every store site
// compiles to a scatter of its own, so this keeps the kernel's compile short.
var<private> child_n: u32;
var<private> child0_dir: vec3<f32>;
var<private> child0_weight: vec3<f32>;
var<private> child1_dir: vec3<f32>;
var<private> child1_weight: vec3<f32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn shade(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let ray = ray_from_words(rays[params.offset + i]);
    let path = path_from_words(paths[params.offset + i]);
    var weight = path.weight;
    let pixel = path.pixel;
    let hit = hit_from_words(hits[i]);
    child_n = 0u;
    let d = normalize(ray.dir);
    var radiance: vec3<f32>;
    var m: Material;
    var n = vec3<f32>(0.0);
    var lit = false;
    if hit.object == NO_HIT {
        radiance = weight * background(d);
    } else {
        m = materials[hit.material];
        let front = dot(hit.normal, d) < 0.0;
        // The normal on the side the ray came from.
        n = select(-hit.normal, hit.normal, front);
        if !front && (m.flags & MAT_GLASS) != 0u {
            // The ray travelled inside this glass from its last interface: Beer-Lambert.
            weight *= exp(-m.absorption * hit.t * length(ray.dir));
        }
        radiance = weight * m.ambient * AMBIENT;
        lit = (m.flags & MAT_LIT) != 0u;
        if params.depth < params.max_depth {
            if (m.flags & MAT_GLASS) != 0u {
                spawn_glass(d, n, front, m.ior, weight);
            } else if (m.flags & MAT_MIRROR) != 0u {
                spawn_child(reflect(d, n), weight * m.mirror);
            }
        }
    }
    contrib[i] = vec4<f32>(radiance, 0.0);
    shade_lights(i, hit, m, n, d, weight, lit);
    // Children go to slots 2i and 2i + 1, leaving the hit point by the scene's ray-origin
    // strategy (lib/spawn_*.wgsl), which moves the origin to the side dir leaves on.
    let p = PointError(hit.point, hit.error);
    for (var k = 0u; k < child_n; k += 1u) {
        let first = k == 0u;
        child_rays[2u * i + k] = ray_words(spawn_ray(p, hit.normal, select(child1_dir, child0_dir, first)));
        child_paths[2u * i + k] = path_words(PathState(select(child1_weight, child0_weight, first), pixel));
    }
    child_count[i] = child_n;
}

// Queue a child ray in direction dir, unless its weight is below the cut-off.
fn spawn_child(dir: vec3<f32>, weight: vec3<f32>) {
    if max(max(weight.x, weight.y), weight.z) < params.min_weight {
        return;
    }
    if child_n == 0u {
        child0_dir = dir;
        child0_weight = weight;
    } else {
        child1_dir = dir;
        child1_weight = weight;
    }
    child_n += 1u;
}
