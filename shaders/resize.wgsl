// Bilinear resize of NCHW planes, align_corners = true: output index i reads source coordinate
// i·(in−1)/(out−1) (0 when out = 1), blending floor and floor+1 (clamped to in−1).
//
// The host splits each coordinate exactly in integers (floor = i·(in−1) div (out−1), fraction =
// remainder / (out−1)) into a tap table, so it knows which input rows a band of output rows
// needs, and the shader does no integer division (llvmpipe scalarises it). The dispatch is
// (column blocks, output rows, planes): the row's taps are uniform across the workgroup.

struct Params {
    h: u32,
    w: u32,
    ho: u32,     // output rows the y binding holds per plane
    wo: u32,
    iy_lo: u32,  // first input row the x binding holds
    sx: u32,
    sy: u32,
    st: u32,     // column taps in the table
    sr: u32,     // taps of the first output row in this dispatch
    planes: u32, // planes in this dispatch
}

// Planes per invocation: the taps are loaded once for all of them, and there are far fewer
// workgroups to schedule.
const PPL: u32 = 16u;

@group(0) @binding(0) var<storage, read> x: array<f32>;
// Per output column then per output row of the band: (i0, i1 as u32 bits, fraction).
@group(0) @binding(1) var<storage, read> taps: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<uniform> p: Params;

override WG: u32 = 64u;

@compute @workgroup_size(WG)
fn resize_bilinear(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let ox = wid.x * WG + li;
    if (ox >= p.wo) {
        return;
    }
    let r = wid.y;
    let tx = p.st + 3u * ox;
    let ty = p.sr + 3u * r;
    let x0 = bitcast<u32>(taps[tx]);
    let x1 = bitcast<u32>(taps[tx + 1u]);
    let fx = taps[tx + 2u];
    let y0 = bitcast<u32>(taps[ty]) - p.iy_lo;
    let y1 = bitcast<u32>(taps[ty + 1u]) - p.iy_lo;
    let fy = taps[ty + 2u];
    let pl0 = wid.z * PPL;
    let n = min(PPL, p.planes - pl0);
    var r0 = p.sx + pl0 * p.h * p.w + y0 * p.w;
    var r1 = p.sx + pl0 * p.h * p.w + y1 * p.w;
    var o = p.sy + (pl0 * p.ho + r) * p.wo + ox;
    for (var q = 0u; q < n; q++) {
        let top = x[r0 + x0] * (1.0 - fx) + x[r0 + x1] * fx;
        let bot = x[r1 + x0] * (1.0 - fx) + x[r1 + x1] * fx;
        y[o] = top * (1.0 - fy) + bot * fy;
        r0 += p.h * p.w;
        r1 += p.h * p.w;
        o += p.ho * p.wo;
    }
}
