// The compact stage: pack the children that shade left in fixed slots (2i, 2i + 1; their
// number in child_count[i]) into the next queue, in parent order, by an exclusive prefix
// sum over runs of WORKGROUP_SIZE parents: scan_blocks sums each run's counts (a thread
// per run), scan_sums turns the run totals into exclusive offsets (one workgroup,
// lib/scan.wgsl) and writes the total to queue_count[0], and scatter moves each run's
// children in order (a thread per run). Only scan_sums synchronises a workgroup: on
// lavapipe every workgroup barrier switches each invocation's coroutine, and a scan of
// each workgroup's counts by barriers took a third of a Whitted render's device time
// (docs/benchmarks.md, "Time per kernel").

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn scan_blocks(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let r = thread_index(group, local);
    let first = r * WORKGROUP_SIZE;
    if first >= params.count {
        return;
    }
    var sum = 0u;
    for (var i = first; i < run_end(first); i += 1u) {
        sum += child_count[i];
    }
    block_sums[r] = sum;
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
    let r = thread_index(group, local);
    let first = r * WORKGROUP_SIZE;
    if first >= params.count {
        return;
    }
    var base = block_sums[r];
    for (var i = first; i < run_end(first); i += 1u) {
        let n = child_count[i];
        for (var k = 0u; k < n; k += 1u) {
            next_rays[base + k] = child_rays[2u * i + k];
            next_paths[base + k] = child_paths[2u * i + k];
        }
        base += n;
    }
}
