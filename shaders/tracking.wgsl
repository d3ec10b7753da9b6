// The track head's operations: bilinear point samples (PyTorch's grid_sample with
// align_corners = True), correlation windows around each track, 2×2 average pooling and
// multi-head cross-attention. The host references are in src/ops/tracking.rs; each kernel keeps
// their tap order and weights so the results differ only by f32 rounding.
//
// Every entry point takes one invocation per item of a linear index spread over x and y
// (`row_groups` = the dispatch's x size), so no dispatch dimension exceeds the device limit.
// Coordinates are compared with the map's extent as floats before any conversion to an
// integer: a point far outside the map must not wrap into it.

const WG: u32 = 64u;

fn linear_index(wid: vec3<u32>, li: u32, row_groups: u32) -> u32 {
    return (wid.x + wid.y * row_groups) * WG + li;
}

// grid_sample's coordinate after the official normalisation: on an axis of size 1 every
// coordinate lands on the single pixel (it divides by max(size − 1, 1)).
fn source_coord(x: f32, size: u32, border: bool) -> f32 {
    if size == 1u {
        return 0.0;
    }
    if border {
        return clamp(x, 0.0, f32(size - 1u));
    }
    return x;
}

fn inside(v: f32, size: u32) -> bool {
    return v >= 0.0 && v < f32(size);
}

// ---------------------------------------------------------------------------------------------
// sample_points: map [B, H, W, C], points [B, P, 2] → [B, P, C]; one invocation per output
// value (channel fastest, so a workgroup reads a point's corners as runs of channels).

struct SampleParams {
    h: u32,
    w: u32,
    c: u32,
    p: u32,
    total: u32,      // outputs in this launch
    border: u32,
    shift_map: u32,
    shift_pts: u32,
    shift_out: u32,
    row_groups: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<storage, read> sp_map: array<f32>;
@group(0) @binding(1) var<storage, read> sp_pts: array<f32>;
@group(0) @binding(2) var<storage, read_write> sp_out: array<f32>;
@group(0) @binding(3) var<uniform> sp: SampleParams;

// One corner's contribution; a corner outside the map adds nothing (the reference skips it).
fn sample_corner(base: u32, cx: f32, cy: f32, wt: f32) -> f32 {
    if !(inside(cx, sp.w) && inside(cy, sp.h)) {
        return 0.0;
    }
    return wt * sp_map[base + (u32(cy) * sp.w + u32(cx)) * sp.c];
}

@compute @workgroup_size(WG)
fn sample_points(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = linear_index(wid, li, sp.row_groups);
    if i >= sp.total {
        return;
    }
    let ch = i % sp.c;
    let pt = i / sp.c;
    let bl = pt / sp.p;
    let border = sp.border != 0u;
    let x = source_coord(sp_pts[sp.shift_pts + 2u * pt], sp.w, border);
    let y = source_coord(sp_pts[sp.shift_pts + 2u * pt + 1u], sp.h, border);
    let x0 = floor(x);
    let y0 = floor(y);
    let x1 = x0 + 1.0;
    let y1 = y0 + 1.0;
    let base = sp.shift_map + bl * sp.h * sp.w * sp.c + ch;
    // nw, ne, sw, se: grid_sample's order, as the reference sums them.
    var acc = 0.0;
    acc += sample_corner(base, x0, y0, (x1 - x) * (y1 - y));
    acc += sample_corner(base, x1, y0, (x - x0) * (y1 - y));
    acc += sample_corner(base, x0, y1, (x1 - x) * (y - y0));
    acc += sample_corner(base, x1, y1, (x - x0) * (y - y0));
    sp_out[sp.shift_out + i] = acc;
}

// ---------------------------------------------------------------------------------------------
// corr_windows: map [S, H, W, C] (frames s0 .. s0 + ns of it bound), feats [N, S, C], coords
// [N, S, 2] → out [N, S, (2r + 1)²], out[n, s, a·(2r + 1) + b] the zero-padded bilinear sample
// at (x + a − r, y + b − r) dotted with the track's feature, over √C.
//
// The window's offsets are integers, so all its samples share their fractional parts: the
// window reads a (2r + 2)-square grid of pixels, each dotted with the feature once. One
// invocation owns a window row a (fixed x, 2r + 1 values of y): it walks the 2r + 2 grid rows,
// dotting the feature with the pixels of columns x0 and x0 + 1, and emits output b from grid
// rows b and b + 1. Per grid row that is one feature load and two map loads for 2·C FMAs
// (vec4 loads where C % 4 = 0), against 1 + 4 loads for 4·C FMAs and 2.7× the work per window
// for one invocation per output.

struct CorrParams {
    h: u32,
    w: u32,
    c: u32,           // channels, in loads (vec4s in corr_windows4)
    s: u32,           // frames of feats and coords
    s0: u32,          // first frame of this launch
    ns: u32,          // frames in this launch
    radius: u32,
    total: u32,       // invocations: N · ns · (2r + 1)
    shift_map: u32,   // in loads
    shift_feats: u32, // in loads
    shift_coords: u32,
    shift_out: u32,
    row_groups: u32,
    scale: f32,
    inv_sqrt_c: f32,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> cw_map: array<f32>;
@group(0) @binding(0) var<storage, read> cw_map4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> cw_feats: array<f32>;
@group(0) @binding(1) var<storage, read> cw_feats4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> cw_coords: array<f32>;
@group(0) @binding(3) var<storage, read_write> cw_out: array<f32>;
@group(0) @binding(4) var<uniform> cw: CorrParams;

// One invocation's window row.
struct WindowRow {
    feat: u32,    // the feature's first load
    frame: u32,   // the frame's first map load
    out: u32,     // the row's first output
    col0: u32,    // pixel columns x0 and x0 + 1, clamped into the map
    col1: u32,
    in0: bool,    // whether they lie inside it
    in1: bool,
    wx0: f32,     // their weights
    wx1: f32,
    cy: f32,      // the track's y on this level
    ybase: f32,   // grid row 0's y, and the step between grid rows (0 on a 1-pixel axis)
    ystep: f32,
}

fn window_row(i: u32) -> WindowRow {
    let side = 2u * cw.radius + 1u;
    let a = i % side;
    let rest = i / side;
    let s = cw.s0 + rest % cw.ns;
    let n = rest / cw.ns;
    let row = n * cw.s + s;
    let r = f32(cw.radius);
    let cx = cw_coords[cw.shift_coords + 2u * row] * cw.scale;
    let cy = cw_coords[cw.shift_coords + 2u * row + 1u] * cw.scale;
    // x exactly as the reference computes it: its window offset is (a − r).
    let x = source_coord(cx + (f32(a) - r), cw.w, false);
    let x0 = floor(x);
    let x1 = x0 + 1.0;
    let wmax = f32(cw.w - 1u);
    var t: WindowRow;
    t.feat = cw.shift_feats + row * cw.c;
    t.frame = cw.shift_map + (s - cw.s0) * cw.h * cw.w * cw.c;
    t.out = cw.shift_out + row * side * side + a * side;
    t.col0 = u32(clamp(x0, 0.0, wmax));
    t.col1 = u32(clamp(x1, 0.0, wmax));
    t.in0 = inside(x0, cw.w);
    t.in1 = inside(x1, cw.w);
    t.wx0 = x1 - x;
    t.wx1 = x - x0;
    t.cy = cy;
    if cw.h == 1u {
        t.ybase = 0.0;
        t.ystep = 0.0;
    } else {
        t.ybase = floor(cy) - r;
        t.ystep = 1.0;
    }
    return t;
}

fn grid_y(t: WindowRow, j: u32) -> f32 {
    return t.ybase + f32(j) * t.ystep;
}

// First map load of grid row j's pixel column `col` (clamped into the map).
fn pixel(t: WindowRow, j: u32, col: u32) -> u32 {
    let yi = u32(clamp(grid_y(t, j), 0.0, f32(cw.h - 1u)));
    return t.frame + (yi * cw.w + col) * cw.c;
}

// Zeros padding: a grid pixel outside the map contributes nothing.
fn masked(t: WindowRow, j: u32, d: vec2<f32>) -> vec2<f32> {
    let row_in = inside(grid_y(t, j), cw.h);
    return vec2<f32>(select(0.0, d.x, row_in && t.in0), select(0.0, d.y, row_in && t.in1));
}

// Output b from the dots of grid rows b (`lo`) and b + 1 (`hi`), with the reference's weights.
fn store_window(t: WindowRow, b: u32, lo: vec2<f32>, hi: vec2<f32>) {
    // y exactly as the reference computes it. Its floor is grid row b's y, or one more where
    // cy + (b − r) rounded up onto an integer; then the reference's second row has weight 0
    // and its first is grid row b + 1.
    let y = source_coord(t.cy + (f32(b) - f32(cw.radius)), cw.h, false);
    let y0 = floor(y);
    let on_lo = y0 == grid_y(t, b);
    let wy_lo = select(0.0, (y0 + 1.0) - y, on_lo);
    let wy_hi = select((y0 + 1.0) - y, y - y0, on_lo);
    // nw, ne, sw, se.
    var acc = (t.wx0 * wy_lo) * lo.x;
    acc += (t.wx1 * wy_lo) * lo.y;
    acc += (t.wx0 * wy_hi) * hi.x;
    acc += (t.wx1 * wy_hi) * hi.y;
    cw_out[t.out + b] = acc * cw.inv_sqrt_c;
}

fn grid_row_dots(t: WindowRow, j: u32) -> vec2<f32> {
    let p0 = pixel(t, j, t.col0);
    let p1 = pixel(t, j, t.col1);
    var d0 = 0.0;
    var d1 = 0.0;
    for (var k = 0u; k < cw.c; k++) {
        let f = cw_feats[t.feat + k];
        d0 += f * cw_map[p0 + k];
        d1 += f * cw_map[p1 + k];
    }
    return masked(t, j, vec2<f32>(d0, d1));
}

fn grid_row_dots4(t: WindowRow, j: u32) -> vec2<f32> {
    let p0 = pixel(t, j, t.col0);
    let p1 = pixel(t, j, t.col1);
    var d0 = 0.0;
    var d1 = 0.0;
    for (var k = 0u; k < cw.c; k++) {
        let f = cw_feats4[t.feat + k];
        d0 += dot(f, cw_map4[p0 + k]);
        d1 += dot(f, cw_map4[p1 + k]);
    }
    return masked(t, j, vec2<f32>(d0, d1));
}

@compute @workgroup_size(WG)
fn corr_windows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = linear_index(wid, li, cw.row_groups);
    if i >= cw.total {
        return;
    }
    let t = window_row(i);
    var lo = grid_row_dots(t, 0u);
    for (var j = 1u; j <= 2u * cw.radius + 1u; j++) {
        let hi = grid_row_dots(t, j);
        store_window(t, j - 1u, lo, hi);
        lo = hi;
    }
}

@compute @workgroup_size(WG)
fn corr_windows4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = linear_index(wid, li, cw.row_groups);
    if i >= cw.total {
        return;
    }
    let t = window_row(i);
    var lo = grid_row_dots4(t, 0u);
    for (var j = 1u; j <= 2u * cw.radius + 1u; j++) {
        let hi = grid_row_dots4(t, j);
        store_window(t, j - 1u, lo, hi);
        lo = hi;
    }
}

// ---------------------------------------------------------------------------------------------
// avg_pool2: [B, H, W, C] → [B, H/2, W/2, C] (floor); one invocation per output pixel, looping
// over its channels (vec4s in avg_pool2_4), so the index arithmetic (integer divisions, which
// llvmpipe scalarises) is paid once per pixel. Summed in the reference's order: the same bits.

struct PoolParams {
    h: u32,
    w: u32,
    c: u32,          // channels, in loads
    ho: u32,
    wo: u32,
    total: u32,      // output pixels in this launch
    shift_in: u32,   // in loads
    shift_out: u32,
    row_groups: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> pl_in: array<f32>;
@group(0) @binding(0) var<storage, read> pl_in4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> pl_out: array<f32>;
@group(0) @binding(1) var<storage, read_write> pl_out4: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> pl: PoolParams;

// (first load of the pixel's top-left input, first load of its output).
fn pool_pixel(i: u32) -> vec2<u32> {
    let ox = i % pl.wo;
    let oy = (i / pl.wo) % pl.ho;
    let bl = i / (pl.wo * pl.ho);
    return vec2<u32>(
        pl.shift_in + ((bl * pl.h + 2u * oy) * pl.w + 2u * ox) * pl.c,
        pl.shift_out + i * pl.c,
    );
}

@compute @workgroup_size(WG)
fn avg_pool2(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = linear_index(wid, li, pl.row_groups);
    if i >= pl.total {
        return;
    }
    let at = pool_pixel(i);
    let row = pl.w * pl.c;
    for (var k = 0u; k < pl.c; k++) {
        let p = at.x + k;
        pl_out[at.y + k] = (((pl_in[p] + pl_in[p + pl.c]) + pl_in[p + row]) + pl_in[p + row + pl.c]) / 4.0;
    }
}

@compute @workgroup_size(WG)
fn avg_pool2_4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = linear_index(wid, li, pl.row_groups);
    if i >= pl.total {
        return;
    }
    let at = pool_pixel(i);
    let row = pl.w * pl.c;
    for (var k = 0u; k < pl.c; k++) {
        let p = at.x + k;
        pl_out4[at.y + k] = (((pl_in4[p] + pl_in4[p + pl.c]) + pl_in4[p + row]) + pl_in4[p + row + pl.c]) / 4.0;
    }
}

// ---------------------------------------------------------------------------------------------
// cross_attention: q [B, Lq, C], kv [B, Lk, 2C] (keys then values, heads contiguous in each)
// → [B, Lq, C]. One invocation per (batch, head, query), or per 4 queries in the vec4 variant,
// with its queries and outputs in registers,
// an online softmax over keys four at a time (the last block's missing keys get score −∞ and
// read the last key again, so no load leaves the binding). Invocations of a workgroup share
// batch and head where Lq allows, and so read the same keys.

struct AttnParams {
    lq: u32,
    lk: u32,
    c: u32,         // channels of q and out, in loads (vec4s in cross_attention4)
    d: u32,         // head_dim, in loads
    heads: u32,
    total: u32,     // invocations: batches in this launch · heads · Lq
    shift_q: u32,   // in loads
    shift_kv: u32,
    shift_out: u32,
    row_groups: u32,
    scale: f32,     // 1/√head_dim
    _pad: u32,
}

const NEG: f32 = -3.0e38;
const MAX_D: u32 = 128u;
const MAX_D4: u32 = 32u;

@group(0) @binding(0) var<storage, read> ca_q: array<f32>;
@group(0) @binding(0) var<storage, read> ca_q4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> ca_kv: array<f32>;
@group(0) @binding(1) var<storage, read> ca_kv4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> ca_out: array<f32>;
@group(0) @binding(2) var<storage, read_write> ca_out4: array<vec4<f32>>;
@group(0) @binding(3) var<uniform> ca: AttnParams;

// (first load of the query row's head, first load of key 0's head) for invocation i.
fn attn_rows(i: u32) -> vec2<u32> {
    let qi = i % ca.lq;
    let bh = i / ca.lq;
    let h = bh % ca.heads;
    let bl = bh / ca.heads;
    return vec2<u32>((bl * ca.lq + qi) * ca.c + h * ca.d, bl * ca.lk * 2u * ca.c + h * ca.d);
}

// The four key rows of the block starting at key j (clamped to the last key).
fn key_block(kbase: u32, j: u32) -> vec4<u32> {
    let last = ca.lk - 1u;
    let stride = 2u * ca.c;
    return kbase + vec4<u32>(j, min(j + 1u, last), min(j + 2u, last), min(j + 3u, last)) * stride;
}

fn present(s: vec4<f32>, j: u32) -> vec4<f32> {
    let k = vec4<u32>(j, j + 1u, j + 2u, j + 3u);
    return select(vec4<f32>(NEG), s * ca.scale, k < vec4<u32>(ca.lk));
}

@compute @workgroup_size(WG)
fn cross_attention(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = linear_index(wid, li, ca.row_groups);
    if i >= ca.total {
        return;
    }
    let rows = attn_rows(i);
    let qb = ca.shift_q + rows.x;
    let kbase = ca.shift_kv + rows.y;
    var q: array<f32, MAX_D>;
    var o: array<f32, MAX_D>;
    for (var t = 0u; t < ca.d; t++) {
        q[t] = ca_q[qb + t];
        o[t] = 0.0;
    }
    var m = NEG;
    var l = 0.0;
    for (var j = 0u; j < ca.lk; j += 4u) {
        let r = key_block(kbase, j);
        var s = vec4<f32>(0.0);
        for (var t = 0u; t < ca.d; t++) {
            s += q[t] * vec4<f32>(ca_kv[r.x + t], ca_kv[r.y + t], ca_kv[r.z + t], ca_kv[r.w + t]);
        }
        s = present(s, j);
        let mx = max(m, max(max(s.x, s.y), max(s.z, s.w)));
        let corr = exp(m - mx);
        let p = exp(s - mx);
        l = l * corr + ((p.x + p.y) + (p.z + p.w));
        let v = r + ca.c;
        for (var t = 0u; t < ca.d; t++) {
            o[t] = o[t] * corr + dot(p, vec4<f32>(ca_kv[v.x + t], ca_kv[v.y + t], ca_kv[v.z + t], ca_kv[v.w + t]));
        }
        m = mx;
    }
    let inv = 1.0 / l;
    for (var t = 0u; t < ca.d; t++) {
        ca_out[ca.shift_out + rows.x + t] = o[t] * inv;
    }
}

// The vec4 variant gives each invocation 4 consecutive queries of one (batch, head): every key
// and value load serves all four (2 vec4 loads per 32 FMAs). Each query's arithmetic is the
// single-query kernel's, in the same order.
// (row of the first query, first load of key 0's head, the head's first channel load).
fn attn_rows4(i: u32) -> vec3<u32> {
    let blocks = (ca.lq + 3u) / 4u;
    let qi = 4u * (i % blocks);
    let bh = i / blocks;
    let h = bh % ca.heads;
    let bl = bh / ca.heads;
    return vec3<u32>(bl * ca.lq + qi, bl * ca.lk * 2u * ca.c + h * ca.d, h * ca.d);
}

fn scores_of(q: vec4<f32>, k0: vec4<f32>, k1: vec4<f32>, k2: vec4<f32>, k3: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(dot(q, k0), dot(q, k1), dot(q, k2), dot(q, k3));
}

fn weighted(o: vec4<f32>, corr: f32, p: vec4<f32>, v0: vec4<f32>, v1: vec4<f32>, v2: vec4<f32>, v3: vec4<f32>) -> vec4<f32> {
    var acc = o * corr;
    acc = fma(vec4<f32>(p.x), v0, acc);
    acc = fma(vec4<f32>(p.y), v1, acc);
    acc = fma(vec4<f32>(p.z), v2, acc);
    acc = fma(vec4<f32>(p.w), v3, acc);
    return acc;
}

fn hsum(p: vec4<f32>) -> f32 {
    return (p.x + p.y) + (p.z + p.w);
}

fn hmax(s: vec4<f32>) -> f32 {
    return max(max(s.x, s.y), max(s.z, s.w));
}

@compute @workgroup_size(WG)
fn cross_attention4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = linear_index(wid, li, ca.row_groups);
    if i >= ca.total {
        return;
    }
    let rows = attn_rows4(i);
    let head = rows.z;
    // Rows of the four queries (the last ones repeat the last query where Lq runs out).
    let last = (rows.x / ca.lq) * ca.lq + ca.lq - 1u;
    let qr = min(vec4<u32>(rows.x) + vec4<u32>(0u, 1u, 2u, 3u), vec4<u32>(last));
    let qb = ca.shift_q + qr * ca.c + head;
    let kbase = ca.shift_kv + rows.y;
    var q0: array<vec4<f32>, MAX_D4>;
    var q1: array<vec4<f32>, MAX_D4>;
    var q2: array<vec4<f32>, MAX_D4>;
    var q3: array<vec4<f32>, MAX_D4>;
    var o0: array<vec4<f32>, MAX_D4>;
    var o1: array<vec4<f32>, MAX_D4>;
    var o2: array<vec4<f32>, MAX_D4>;
    var o3: array<vec4<f32>, MAX_D4>;
    for (var t = 0u; t < ca.d; t++) {
        q0[t] = ca_q4[qb.x + t];
        q1[t] = ca_q4[qb.y + t];
        q2[t] = ca_q4[qb.z + t];
        q3[t] = ca_q4[qb.w + t];
        o0[t] = vec4<f32>(0.0);
        o1[t] = vec4<f32>(0.0);
        o2[t] = vec4<f32>(0.0);
        o3[t] = vec4<f32>(0.0);
    }
    // Running max and sum, one lane per query.
    var m = vec4<f32>(NEG);
    var l = vec4<f32>(0.0);
    for (var j = 0u; j < ca.lk; j += 4u) {
        let r = key_block(kbase, j);
        var s0 = vec4<f32>(0.0);
        var s1 = vec4<f32>(0.0);
        var s2 = vec4<f32>(0.0);
        var s3 = vec4<f32>(0.0);
        for (var t = 0u; t < ca.d; t++) {
            let k0 = ca_kv4[r.x + t];
            let k1 = ca_kv4[r.y + t];
            let k2 = ca_kv4[r.z + t];
            let k3 = ca_kv4[r.w + t];
            s0 += scores_of(q0[t], k0, k1, k2, k3);
            s1 += scores_of(q1[t], k0, k1, k2, k3);
            s2 += scores_of(q2[t], k0, k1, k2, k3);
            s3 += scores_of(q3[t], k0, k1, k2, k3);
        }
        s0 = present(s0, j);
        s1 = present(s1, j);
        s2 = present(s2, j);
        s3 = present(s3, j);
        let mx = max(m, vec4<f32>(hmax(s0), hmax(s1), hmax(s2), hmax(s3)));
        let corr = exp(m - mx);
        let p0 = exp(s0 - mx.x);
        let p1 = exp(s1 - mx.y);
        let p2 = exp(s2 - mx.z);
        let p3 = exp(s3 - mx.w);
        l = l * corr + vec4<f32>(hsum(p0), hsum(p1), hsum(p2), hsum(p3));
        let v = r + ca.c;
        for (var t = 0u; t < ca.d; t++) {
            let v0 = ca_kv4[v.x + t];
            let v1 = ca_kv4[v.y + t];
            let v2 = ca_kv4[v.z + t];
            let v3 = ca_kv4[v.w + t];
            o0[t] = weighted(o0[t], corr.x, p0, v0, v1, v2, v3);
            o1[t] = weighted(o1[t], corr.y, p1, v0, v1, v2, v3);
            o2[t] = weighted(o2[t], corr.z, p2, v0, v1, v2, v3);
            o3[t] = weighted(o3[t], corr.w, p3, v0, v1, v2, v3);
        }
        m = mx;
    }
    let inv = 1.0 / l;
    // Only the queries that exist are written; the repeats computed the last one again.
    let ob = ca.shift_out + qr * ca.c + head;
    let n = min(4u, last + 1u - rows.x);
    for (var t = 0u; t < ca.d; t++) {
        ca_out4[ob.x + t] = o0[t] * inv.x;
        if n > 1u { ca_out4[ob.y + t] = o1[t] * inv.y; }
        if n > 2u { ca_out4[ob.z + t] = o2[t] * inv.z; }
        if n > 3u { ca_out4[ob.w + t] = o3[t] * inv.w; }
    }
}
