// LayerNorm over the last axis: one workgroup per row. Two passes over the row (mean, then the
// variance of the centred values) so the variance never suffers E[x²] − E[x]² cancellation; the
// partial sums are combined by a fixed tree, so results are bitwise reproducible.

struct Params {
    rows: u32,
    width: u32,
    shift_x: u32,
    shift_out: u32,
    shift_w: u32,
    shift_b: u32,
    flags: u32, // bit 0: weight present, bit 1: bias present
    row_groups: u32,
    eps: f32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

override WG: u32 = 64u;
const MAX_WG: u32 = 256u;

var<workgroup> partial: array<f32, MAX_WG>;

fn tree_sum(lid: u32, v: f32) -> f32 {
    partial[lid] = v;
    workgroupBarrier();
    var s = WG / 2u;
    loop {
        if s == 0u { break; }
        if lid < s {
            partial[lid] = partial[lid] + partial[lid + s];
        }
        workgroupBarrier();
        s = s / 2u;
    }
    let total = partial[0];
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(WG)
fn layer_norm(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let row = wid.x + wid.y * p.row_groups;
    // Whole workgroups leave together, so the barriers below stay uniform.
    if row >= p.rows { return; }
    let lid = lid3.x;
    let n = p.width;
    let base = p.shift_x + row * n;
    var s = 0.0;
    for (var i = lid; i < n; i += WG) {
        s += x[base + i];
    }
    let mean = tree_sum(lid, s) / f32(n);
    var v = 0.0;
    for (var i = lid; i < n; i += WG) {
        let d = x[base + i] - mean;
        v = fma(d, d, v);
    }
    let inv = inverseSqrt(tree_sum(lid, v) / f32(n) + p.eps);
    let has_w = (p.flags & 1u) != 0u;
    let has_b = (p.flags & 2u) != 0u;
    let obase = p.shift_out + row * n;
    for (var i = lid; i < n; i += WG) {
        var y = (x[base + i] - mean) * inv;
        if has_w { y = y * w[p.shift_w + i]; }
        if has_b { y = y + b[p.shift_b + i]; }
        out[obase + i] = y;
    }
}
