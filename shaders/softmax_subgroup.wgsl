// Row softmax in place for the unfused attention (attention.wgsl's `softmax_rows`), on CPU
// adapters whose subgroup is the whole workgroup (lavapipe: 8 lanes). One 8-lane workgroup per
// row: the lanes read the row as vec4s (the score rows are padded to a multiple of 4 and start
// 16-byte aligned) and reduce with subgroupMax / subgroupAdd, with no workgroup memory or
// barriers; on llvmpipe every load in a loop costs a per-lane loop, so a quarter of the load
// instructions of the scalar kernel. Scores are in log2 units (q carries log2 e), hence exp2.
// The padding past `width` is written as zeros (P·V reads it). Kept apart from attention.wgsl
// because naga rejects a whole module that uses subgroup operations on a device without them.

struct SoftmaxParams {
    rows: u32,
    width: u32,
    shift: u32,
    row_groups: u32,
    // Row stride, a multiple of 4 here (as is `shift`).
    ld: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read_write> scores4: array<vec4<f32>>;
@group(0) @binding(1) var<uniform> smp: SoftmaxParams;

const NEG: f32 = -3.0e38;
const LANES: u32 = 8u;

@compute @workgroup_size(8)
fn softmax_rows_sg(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let row = wid.x + wid.y * smp.row_groups;
    // The whole workgroup leaves together, so the subgroup operations below see every lane.
    if row >= smp.rows { return; }
    let lid = lid3.x;
    let base = (smp.shift + row * smp.ld) / 4u;
    let n4 = smp.ld / 4u;
    let width = vec4<u32>(smp.width);
    let lane4 = vec4<u32>(0u, 1u, 2u, 3u);
    var m = vec4<f32>(NEG);
    for (var i = lid; i < n4; i += LANES) {
        let inside = vec4<u32>(4u * i) + lane4 < width;
        m = max(m, select(vec4<f32>(NEG), scores4[base + i], inside));
    }
    let row_max = subgroupMax(max(max(m.x, m.y), max(m.z, m.w)));
    var s = vec4<f32>(0.0);
    for (var i = lid; i < n4; i += LANES) {
        let inside = vec4<u32>(4u * i) + lane4 < width;
        let e = select(vec4<f32>(0.0), exp2(scores4[base + i] - row_max), inside);
        scores4[base + i] = e;
        s += e;
    }
    let inv = 1.0 / subgroupAdd(s.x + s.y + s.z + s.w);
    for (var i = lid; i < n4; i += LANES) { scores4[base + i] = scores4[base + i] * inv; }
}
