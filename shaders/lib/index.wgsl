// The global thread index of a 1-D dispatch split over x and y workgroup counts
// (x at most MAX_GROUPS_X, see host/gpu/kernel.rs).
const MAX_GROUPS_X: u32 = 65535u;

fn thread_index(group: vec3<u32>, local: u32) -> u32 {
    return (group.y * MAX_GROUPS_X + group.x) * WORKGROUP_SIZE + local;
}
