// Multi-head self-attention from a packed qkv projection, in two kernels:
//
// * `split_heads`: one invocation per (token, head) reads that head's q, k, v from qkv
//   [B·L, 3·C] (features [3][heads][head_dim]), applies the optional qk LayerNorm over head_dim
//   and the optional 2-D RoPE, folds the softmax scale (and log2 e, for exp2) into q, and writes
//   head-major qkvh [heads, B·L, 3, head_dim] so one head's rows are contiguous.
// * `flash`: one query per lane, online softmax over keys in steps of 8 (never materialising
//   the L×L scores). Key and value rows are indexed from workgroup-uniform values only, so on
//   CPU adapters every K/V load is one scalar load and a broadcast. A dispatch covers one key
//   chunk; the running (max, sum, accumulator) state lives in a buffer between chunks, so no
//   invocation's loop count grows with the sequence (Mesa 22.3 truncates loops after 65,535
//   iterations).

struct SplitParams {
    rows: u32,      // tokens in this slice
    row0: u32,      // first token (global, over B·L) of this slice
    seq: u32,       // L
    c: u32,         // model width C
    head: u32,
    shift_qkv: u32,
    shift_out: u32,
    flags: u32,     // bit 0: qk-norm, bit 1: rope
    npos: u32,      // rope positions
    shift_qw: u32,
    shift_qb: u32,
    shift_kw: u32,
    shift_kb: u32,
    row_groups: u32,
    eps: f32,
    q_scale: f32,
}

override HD4: u32 = 16u;      // head_dim / 4
const MAX_HD: u32 = 128u;

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> qw: array<f32>;
@group(0) @binding(2) var<storage, read> qb: array<f32>;
@group(0) @binding(3) var<storage, read> kw: array<f32>;
@group(0) @binding(4) var<storage, read> kb: array<f32>;
// [npos][row, col][head_dim/4][cos, sin], computed on the host exactly as the CPU reference.
@group(0) @binding(5) var<storage, read> rope_cs: array<f32>;
@group(0) @binding(6) var<storage, read_write> qkvh: array<f32>;
@group(0) @binding(7) var<uniform> sp: SplitParams;

var<private> hv: array<f32, MAX_HD>;

fn norm_head(w_shift: u32, b_shift: u32, is_q: bool) {
    let d = 4u * HD4;
    var s = 0.0;
    for (var i = 0u; i < d; i++) { s += hv[i]; }
    let mean = s / f32(d);
    var v = 0.0;
    for (var i = 0u; i < d; i++) { let t = hv[i] - mean; v = fma(t, t, v); }
    let inv = inverseSqrt(v / f32(d) + sp.eps);
    for (var i = 0u; i < d; i++) {
        var wv: f32;
        var bv: f32;
        if is_q { wv = qw[w_shift + i]; bv = qb[b_shift + i]; } else { wv = kw[w_shift + i]; bv = kb[b_shift + i]; }
        hv[i] = (hv[i] - mean) * inv * wv + bv;
    }
}

fn rope_head(pos: u32) {
    let quarter = HD4;
    for (var h = 0u; h < 2u; h++) {
        let base = h * 2u * quarter;
        for (var k = 0u; k < quarter; k++) {
            let t = ((pos * 2u + h) * quarter + k) * 2u;
            let cs = rope_cs[t];
            let sn = rope_cs[t + 1u];
            let a = hv[base + k];
            let b = hv[base + k + quarter];
            hv[base + k] = a * cs - b * sn;
            hv[base + k + quarter] = b * cs + a * sn;
        }
    }
}

@compute @workgroup_size(64)
fn split_heads(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = (wid.x + wid.y * sp.row_groups) * 64u + lid.x;
    if r >= sp.rows { return; }
    let d = 4u * HD4;
    let src = sp.shift_qkv + r * 3u * sp.c + sp.head * d;
    let dst = sp.shift_out + r * 3u * d;
    let pos = ((sp.row0 + r) % sp.seq) % max(sp.npos, 1u);
    for (var part = 0u; part < 3u; part++) {
        for (var i = 0u; i < d; i++) { hv[i] = qkv[src + part * sp.c + i]; }
        if part < 2u {
            if (sp.flags & 1u) != 0u {
                if part == 0u { norm_head(sp.shift_qw, sp.shift_qb, true); } else { norm_head(sp.shift_kw, sp.shift_kb, false); }
            }
            if (sp.flags & 2u) != 0u { rope_head(pos); }
        }
        let scale = select(1.0, sp.q_scale, part == 0u);
        for (var i = 0u; i < d; i++) { qkvh[dst + part * d + i] = hv[i] * scale; }
    }
}

struct FlashParams {
    nq: u32,        // queries per sequence in this dispatch
    nk: u32,        // keys in this chunk
    seq: u32,       // row stride between sequences (L)
    c4: u32,        // C / 4
    head: u32,
    flags: u32,     // bit 0: first key chunk (fresh state), bit 1: last (write the output)
    shift_q4: u32,  // binding shifts, in vec4 (vec2 for fml) elements
    shift_kv4: u32,
    shift_o4: u32,
    shift_ml2: u32,
    shift_out4: u32,
}

@group(0) @binding(0) var<storage, read> fq: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> fkv: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> fo: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> fml: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read_write> fout: array<vec4<f32>>;
@group(0) @binding(5) var<uniform> fp: FlashParams;

const NEG: f32 = -3.0e38;
const MAX_HD4: u32 = 32u;

@compute @workgroup_size(64)
fn flash(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = wid.x * 64u + lid.x;
    let row = wid.y * fp.seq + min(i, fp.nq - 1u);
    let stride = 3u * HD4;
    var q: array<vec4<f32>, MAX_HD4>;
    var o: array<vec4<f32>, MAX_HD4>;
    let qbase = fp.shift_q4 + row * stride;
    for (var d = 0u; d < HD4; d++) { q[d] = fq[qbase + d]; }
    var m = NEG;
    var l = 0.0;
    let obase = fp.shift_o4 + row * HD4;
    if (fp.flags & 1u) != 0u {
        for (var d = 0u; d < HD4; d++) { o[d] = vec4<f32>(0.0); }
    } else {
        for (var d = 0u; d < HD4; d++) { o[d] = fo[obase + d]; }
        let ml = fml[fp.shift_ml2 + row];
        m = ml.x;
        l = ml.y;
    }
    // Everything below indexes K/V from workgroup_id and loop counters only: uniform loads.
    let kbase = fp.shift_kv4 + wid.y * fp.seq * stride + HD4;
    let last = fp.nk - 1u;
    for (var j = 0u; j < fp.nk; j += 8u) {
        let r0 = kbase + j * stride;
        let r1 = kbase + min(j + 1u, last) * stride;
        let r2 = kbase + min(j + 2u, last) * stride;
        let r3 = kbase + min(j + 3u, last) * stride;
        let r4 = kbase + min(j + 4u, last) * stride;
        let r5 = kbase + min(j + 5u, last) * stride;
        let r6 = kbase + min(j + 6u, last) * stride;
        let r7 = kbase + min(j + 7u, last) * stride;
        var s0 = 0.0; var s1 = 0.0; var s2 = 0.0; var s3 = 0.0;
        var s4 = 0.0; var s5 = 0.0; var s6 = 0.0; var s7 = 0.0;
        for (var d = 0u; d < HD4; d++) {
            let qd = q[d];
            s0 += dot(qd, fkv[r0 + d]);
            s1 += dot(qd, fkv[r1 + d]);
            s2 += dot(qd, fkv[r2 + d]);
            s3 += dot(qd, fkv[r3 + d]);
            s4 += dot(qd, fkv[r4 + d]);
            s5 += dot(qd, fkv[r5 + d]);
            s6 += dot(qd, fkv[r6 + d]);
            s7 += dot(qd, fkv[r7 + d]);
        }
        s1 = select(NEG, s1, j + 1u < fp.nk);
        s2 = select(NEG, s2, j + 2u < fp.nk);
        s3 = select(NEG, s3, j + 3u < fp.nk);
        s4 = select(NEG, s4, j + 4u < fp.nk);
        s5 = select(NEG, s5, j + 5u < fp.nk);
        s6 = select(NEG, s6, j + 6u < fp.nk);
        s7 = select(NEG, s7, j + 7u < fp.nk);
        let mx = max(m, max(max(max(s0, s1), max(s2, s3)), max(max(s4, s5), max(s6, s7))));
        let corr = exp2(m - mx);
        let p0 = exp2(s0 - mx); let p1 = exp2(s1 - mx); let p2 = exp2(s2 - mx); let p3 = exp2(s3 - mx);
        let p4 = exp2(s4 - mx); let p5 = exp2(s5 - mx); let p6 = exp2(s6 - mx); let p7 = exp2(s7 - mx);
        l = l * corr + (((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7)));
        for (var d = 0u; d < HD4; d++) {
            var acc = o[d] * corr;
            acc = fma(vec4<f32>(p0), fkv[r0 + HD4 + d], acc);
            acc = fma(vec4<f32>(p1), fkv[r1 + HD4 + d], acc);
            acc = fma(vec4<f32>(p2), fkv[r2 + HD4 + d], acc);
            acc = fma(vec4<f32>(p3), fkv[r3 + HD4 + d], acc);
            acc = fma(vec4<f32>(p4), fkv[r4 + HD4 + d], acc);
            acc = fma(vec4<f32>(p5), fkv[r5 + HD4 + d], acc);
            acc = fma(vec4<f32>(p6), fkv[r6 + HD4 + d], acc);
            acc = fma(vec4<f32>(p7), fkv[r7 + HD4 + d], acc);
            o[d] = acc;
        }
        m = mx;
    }
    if i >= fp.nq { return; }
    if (fp.flags & 2u) != 0u {
        let inv = 1.0 / l;
        let ob = fp.shift_out4 + row * fp.c4 + fp.head * HD4;
        for (var d = 0u; d < HD4; d++) { fout[ob + d] = o[d] * inv; }
    } else {
        for (var d = 0u; d < HD4; d++) { fo[obase + d] = o[d]; }
        fml[fp.shift_ml2 + row] = vec2<f32>(m, l);
    }
}

// Row softmax in place, for the unfused path (S = Q·Kᵀ, softmax, P·V with the rows-per-lane
// matmul, the faster route on CPU adapters while a block of score rows fits one binding).
// Scores are in log2 units (q carries log2 e), hence exp2. One workgroup per row, fixed
// reduction tree: reproducible bits.
struct SoftmaxParams {
    rows: u32,
    width: u32,
    shift: u32,
    row_groups: u32,
    // Row stride (at least width; rounded up to 4 so P·V reads the rows as vec4s).
    ld: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read_write> scores: array<f32>;
@group(0) @binding(1) var<uniform> smp: SoftmaxParams;

const SM_WG: u32 = 64u;
var<workgroup> red: array<f32, SM_WG>;

fn tree(lid: u32, v: f32, is_max: bool) -> f32 {
    red[lid] = v;
    workgroupBarrier();
    for (var s = SM_WG / 2u; s > 0u; s = s / 2u) {
        if lid < s {
            if is_max {
                red[lid] = max(red[lid], red[lid + s]);
            } else {
                red[lid] = red[lid] + red[lid + s];
            }
        }
        workgroupBarrier();
    }
    let r = red[0];
    workgroupBarrier();
    return r;
}

@compute @workgroup_size(SM_WG)
fn softmax_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let row = wid.x + wid.y * smp.row_groups;
    if row >= smp.rows { return; }
    let lid = lid3.x;
    let base = smp.shift + row * smp.ld;
    var m = NEG;
    for (var i = lid; i < smp.width; i += SM_WG) { m = max(m, scores[base + i]); }
    m = tree(lid, m, true);
    var s = 0.0;
    for (var i = lid; i < smp.width; i += SM_WG) {
        let e = exp2(scores[base + i] - m);
        scores[base + i] = e;
        s += e;
    }
    let inv = 1.0 / tree(lid, s, false);
    for (var i = lid; i < smp.width; i += SM_WG) { scores[base + i] = scores[base + i] * inv; }
    // The padding of the row stays zero: P·V reads it (as vec4s) against a clamped V row.
    for (var i = smp.width + lid; i < smp.ld; i += SM_WG) { scores[base + i] = 0.0; }
}
