// The compact stage: pack the children that shade left in fixed slots (2i, 2i + 1; their
// number in child_count[i]) into the next queue, in parent order, by an exclusive prefix
// sum: scan_blocks scans each workgroup's counts, scan_sums scans the block totals (one
// workgroup) and writes the total to queue_count[0], scatter moves the rays. The scan is
// lib/scan.wgsl's.

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn scan_blocks(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    let c = select(0u, child_count[i], i < params.count);
    partial[local] = c;
    scan_partial(local);
    if i < params.count {
        child_offset[i] = partial[local] - c;
    }
    if local == WORKGROUP_SIZE - 1u {
        block_sums[block_index(group)] = partial[local];
    }
}

// One workgroup: the block totals become exclusive offsets (lib/scan.wgsl).
@compute @workgroup_size(WORKGROUP_SIZE)
fn scan_sums(@builtin(local_invocation_index) local: u32) {
    let total = scan_block_sums(local);
    if local == WORKGROUP_SIZE - 1u {
        queue_count[0] = total;
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn scatter(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let base = block_sums[block_index(group)] + child_offset[i];
    for (var k = 0u; k < child_count[i]; k += 1u) {
        next_rays[base + k] = child_rays[2u * i + k];
        next_paths[base + k] = child_paths[2u * i + k];
    }
}
