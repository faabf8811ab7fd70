// The compact stage: pack the children that shade left in fixed slots (2i, 2i + 1; their
// number in child_count[i]) into the next queue, in parent order, by an exclusive prefix
// sum: scan_blocks scans each workgroup's counts, scan_sums scans the block totals (one
// workgroup) and writes the total to queue_count[0], scatter moves the rays.

var<immediate> params: PassParams;

var<workgroup> partial: array<u32, WORKGROUP_SIZE>;

fn block_index(group: vec3<u32>) -> u32 {
    return group.y * MAX_GROUPS_X + group.x;
}

// Hillis-Steele inclusive scan of `partial` across the workgroup.
fn scan_partial(local: u32) {
    for (var step = 1u; step < WORKGROUP_SIZE; step *= 2u) {
        workgroupBarrier();
        var v = partial[local];
        if local >= step {
            v += partial[local - step];
        }
        workgroupBarrier();
        partial[local] = v;
    }
    workgroupBarrier();
}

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

// One workgroup: each thread sums a contiguous run of blocks, the runs are scanned, and
// each thread rewrites its blocks' totals as exclusive offsets.
@compute @workgroup_size(WORKGROUP_SIZE)
fn scan_sums(@builtin(local_invocation_index) local: u32) {
    let blocks = (params.count + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let per = (blocks + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let start = min(local * per, blocks);
    let end = min(start + per, blocks);
    var run = 0u;
    for (var b = start; b < end; b += 1u) {
        run += block_sums[b];
    }
    partial[local] = run;
    scan_partial(local);
    var offset = partial[local] - run;
    for (var b = start; b < end; b += 1u) {
        let s = block_sums[b];
        block_sums[b] = offset;
        offset += s;
    }
    if local == WORKGROUP_SIZE - 1u {
        queue_count[0] = partial[local];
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
