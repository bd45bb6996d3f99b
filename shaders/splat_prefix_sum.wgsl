// Pass 2: exclusive prefix sum of the per-splat tile counts (one workgroup: each thread scans a contiguous chunk,
// the chunk totals are scanned in workgroup memory, then each chunk is written with its offset). Also writes the
// total number of intersections to `total[0]`, the one value the host reads back.

@group(0) @binding(0) var<storage, read_write> counts: array<u32>;
@group(0) @binding(1) var<storage, read_write> offsets: array<u32>;
@group(0) @binding(2) var<storage, read_write> info: SplatInfo;
@group(0) @binding(3) var<storage, read_write> total: array<u32>;

var<workgroup> partial: array<u32, 256>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(local_invocation_id) lid: vec3<u32>) {
    let n = info.n;
    let per = (n + 255u) / 256u;
    let start = min(lid.x * per, n);
    let end = min(start + per, n);
    var s = 0u;
    for (var i = start; i < end; i++) { s += counts[i]; }
    partial[lid.x] = s;
    workgroupBarrier();
    for (var off = 1u; off < 256u; off = off << 1u) {
        var v = 0u;
        if (lid.x >= off) { v = partial[lid.x - off]; }
        workgroupBarrier();
        partial[lid.x] += v;
        workgroupBarrier();
    }
    var run = 0u;
    if (lid.x > 0u) { run = partial[lid.x - 1u]; }
    for (var i = start; i < end; i++) {
        offsets[i] = run;
        run += counts[i];
    }
    if (lid.x == 255u) {
        offsets[n] = partial[255];
        total[0] = partial[255];
    }
}
