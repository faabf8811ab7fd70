// The prefix sum shared by the compact stage (queue children) and the adaptive stage
// (active pixels): a thread sums each run of WORKGROUP_SIZE values (run_end), then one
// workgroup scans the run totals in place (scan_block_sums, by a Hillis-Steele scan of
// its threads' partial sums: the only workgroup barriers of either stage).

var<workgroup> partial: array<u32, WORKGROUP_SIZE>;

// The end of the run of WORKGROUP_SIZE values starting at `first`, clipped to
// params.count: the runs that a thread each sums and scatters (compact, adaptive).
fn run_end(first: u32) -> u32 {
    return min(first + WORKGROUP_SIZE, params.count);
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

// Run by one workgroup over the totals of params.count values' blocks: each thread sums a
// contiguous run of blocks, the runs are scanned, and each thread rewrites its blocks'
// totals as exclusive offsets. Returns the sum of every block.
fn scan_block_sums(local: u32) -> u32 {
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
    return partial[WORKGROUP_SIZE - 1u];
}
