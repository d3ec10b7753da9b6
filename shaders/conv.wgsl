// Conv2d and kernel=stride ConvTranspose2d on NCHW as implicit GEMMs: output channels × pixels,
// reduced over Cin·kh·kw. Shaped for lavapipe (wgpu-lavapipe.md §3.1): each workgroup owns 8
// output channels chosen from workgroup_id only, so every weight load is uniform across the
// subgroup (one scalar load + broadcast); each lane owns a run of consecutive output pixels held
// in named vec4 accumulators; no workgroup memory, no barriers. The host splits Cin into chunks
// (accumulate = 1 adds onto y) so no invocation loops anywhere near Mesa 22.3's 65,535-iteration
// cap, and splits images/channels so every binding fits the storage-binding limit.
//
// The f16-weight variants are this file with the `wtype`/`btype` aliases switched to f16 and
// `enable f16;` prepended by the launcher (src/gpu/kernels/conv.rs); arithmetic stays f32.

alias wtype = f32;
alias btype = f32;

struct Params {
    n_ci: u32,       // input channels in this chunk
    ci0: u32,        // first input channel of the chunk (global)
    ci_total: u32,   // Cin
    n_co: u32,       // output channels in this chunk
    co0: u32,        // first output channel of the chunk (global)
    co_total: u32,   // Cout
    h: u32,
    w: u32,
    ho: u32,
    wo: u32,
    stride: u32,
    pad: u32,
    kh: u32,
    kw: u32,
    nbx: u32,        // pixel runs per output row (conv3x3, conv_any)
    accumulate: u32, // 1: add onto y (later Cin chunks); bias only on the first chunk
    has_bias: u32,
    sx: u32,         // element shifts of the bindings
    sw: u32,
    sb: u32,
    sy: u32,
    mode: u32,       // conv_rl: 0 conv, 2 transposed conv
}

// x binding starts at x[img0, ci0]; w binding at w[co0] (conv) or w[ci0] (transposed);
// bias binding covers all of Cout; y binding starts at y[img0, co0].
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w: array<wtype>;
@group(0) @binding(2) var<storage, read> bias: array<btype>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
// conv_rl's view of the (packed) weight as vec4s along Cin; the other kernels get w bound here
// too and ignore it.
@group(0) @binding(4) var<storage, read> wv: array<vec4<wtype>>;
@group(0) @binding(5) var<uniform> p: Params;

override WG: u32 = 64u;

fn wl(i: u32) -> f32 {
    return f32(w[i]);
}

// Zero outside the image (the padding); the index is clamped so the load stays in the binding.
fn ld(row: u32, ix: i32, row_ok: bool) -> f32 {
    let ok = row_ok && ix >= 0 && ix < i32(p.w);
    let v = x[row + u32(clamp(ix, 0, i32(p.w) - 1))];
    return select(0.0, v, ok);
}

fn bias_of(co_local: u32) -> f32 {
    if (p.has_bias == 0u || p.accumulate != 0u) {
        return 0.0;
    }
    return f32(bias[p.sb + p.co0 + co_local]);
}

// Stores `n` (≤ 8) consecutive outputs starting at y[o]: onto y when accumulating.
fn store8(o: u32, n: u32, a: vec4<f32>, b: vec4<f32>, add: f32) {
    let v = array<f32, 8>(a.x, a.y, a.z, a.w, b.x, b.y, b.z, b.w);
    for (var k = 0u; k < n; k++) {
        var r = v[k] + add;
        if (p.accumulate != 0u) {
            r += y[o + k];
        }
        y[o + k] = r;
    }
}

fn store4(o: u32, n: u32, a: vec4<f32>, add: f32) {
    let v = array<f32, 4>(a.x, a.y, a.z, a.w);
    for (var k = 0u; k < n; k++) {
        var r = v[k] + add;
        if (p.accumulate != 0u) {
            r += y[o + k];
        }
        y[o + k] = r;
    }
}


// 3×3, stride 1. A lane's 8 outputs in a row need 10 inputs per (ci, dy) for all 3 taps, so each
// divergent load feeds 24 FMAs per channel.
@compute @workgroup_size(WG)
fn conv3x3(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    // No early return: lanes past the end compute a clamped copy and store nothing, so control
    // flow stays uniform and the weight loads stay scalar broadcasts.
    let blk = wid.x * WG + li;
    let live = blk / p.nbx < p.ho;
    let oy = min(blk / p.nbx, p.ho - 1u);
    let ox0 = (blk % p.nbx) * 8u;
    let img = wid.z;
    let cb = wid.y * 8u;
    let hw = p.h * p.w;
    let xb = p.sx + img * p.ci_total * hw;
    let w0 = p.sw + (min(cb + 0u, p.n_co - 1u) * p.ci_total + p.ci0) * 9u;
    let w1 = p.sw + (min(cb + 1u, p.n_co - 1u) * p.ci_total + p.ci0) * 9u;
    let w2 = p.sw + (min(cb + 2u, p.n_co - 1u) * p.ci_total + p.ci0) * 9u;
    let w3 = p.sw + (min(cb + 3u, p.n_co - 1u) * p.ci_total + p.ci0) * 9u;
    let w4 = p.sw + (min(cb + 4u, p.n_co - 1u) * p.ci_total + p.ci0) * 9u;
    let w5 = p.sw + (min(cb + 5u, p.n_co - 1u) * p.ci_total + p.ci0) * 9u;
    let w6 = p.sw + (min(cb + 6u, p.n_co - 1u) * p.ci_total + p.ci0) * 9u;
    let w7 = p.sw + (min(cb + 7u, p.n_co - 1u) * p.ci_total + p.ci0) * 9u;
    var a0l = vec4<f32>(0.0);
    var a0r = vec4<f32>(0.0);
    var a1l = vec4<f32>(0.0);
    var a1r = vec4<f32>(0.0);
    var a2l = vec4<f32>(0.0);
    var a2r = vec4<f32>(0.0);
    var a3l = vec4<f32>(0.0);
    var a3r = vec4<f32>(0.0);
    var a4l = vec4<f32>(0.0);
    var a4r = vec4<f32>(0.0);
    var a5l = vec4<f32>(0.0);
    var a5r = vec4<f32>(0.0);
    var a6l = vec4<f32>(0.0);
    var a6r = vec4<f32>(0.0);
    var a7l = vec4<f32>(0.0);
    var a7r = vec4<f32>(0.0);
    let ixb = i32(ox0) - i32(p.pad);
    for (var ci = 0u; ci < p.n_ci; ci++) {
        let xp = xb + ci * hw;
        for (var dy = 0u; dy < 3u; dy++) {
            let iy = i32(oy + dy) - i32(p.pad);
            let row_ok = iy >= 0 && iy < i32(p.h);
            let row = xp + u32(clamp(iy, 0, i32(p.h) - 1)) * p.w;
            let v0 = ld(row, ixb + 0, row_ok);
            let v1 = ld(row, ixb + 1, row_ok);
            let v2 = ld(row, ixb + 2, row_ok);
            let v3 = ld(row, ixb + 3, row_ok);
            let v4 = ld(row, ixb + 4, row_ok);
            let v5 = ld(row, ixb + 5, row_ok);
            let v6 = ld(row, ixb + 6, row_ok);
            let v7 = ld(row, ixb + 7, row_ok);
            let v8 = ld(row, ixb + 8, row_ok);
            let v9 = ld(row, ixb + 9, row_ok);
            let t = ci * 9u + dy * 3u;
            {
                let l = vec4<f32>(v0, v1, v2, v3);
                let r = vec4<f32>(v4, v5, v6, v7);
                let k0 = vec4<f32>(wl(w0 + t + 0u));
                let k1 = vec4<f32>(wl(w1 + t + 0u));
                let k2 = vec4<f32>(wl(w2 + t + 0u));
                let k3 = vec4<f32>(wl(w3 + t + 0u));
                let k4 = vec4<f32>(wl(w4 + t + 0u));
                let k5 = vec4<f32>(wl(w5 + t + 0u));
                let k6 = vec4<f32>(wl(w6 + t + 0u));
                let k7 = vec4<f32>(wl(w7 + t + 0u));
                a0l = fma(l, k0, a0l);
                a0r = fma(r, k0, a0r);
                a1l = fma(l, k1, a1l);
                a1r = fma(r, k1, a1r);
                a2l = fma(l, k2, a2l);
                a2r = fma(r, k2, a2r);
                a3l = fma(l, k3, a3l);
                a3r = fma(r, k3, a3r);
                a4l = fma(l, k4, a4l);
                a4r = fma(r, k4, a4r);
                a5l = fma(l, k5, a5l);
                a5r = fma(r, k5, a5r);
                a6l = fma(l, k6, a6l);
                a6r = fma(r, k6, a6r);
                a7l = fma(l, k7, a7l);
                a7r = fma(r, k7, a7r);
            }
            {
                let l = vec4<f32>(v1, v2, v3, v4);
                let r = vec4<f32>(v5, v6, v7, v8);
                let k0 = vec4<f32>(wl(w0 + t + 1u));
                let k1 = vec4<f32>(wl(w1 + t + 1u));
                let k2 = vec4<f32>(wl(w2 + t + 1u));
                let k3 = vec4<f32>(wl(w3 + t + 1u));
                let k4 = vec4<f32>(wl(w4 + t + 1u));
                let k5 = vec4<f32>(wl(w5 + t + 1u));
                let k6 = vec4<f32>(wl(w6 + t + 1u));
                let k7 = vec4<f32>(wl(w7 + t + 1u));
                a0l = fma(l, k0, a0l);
                a0r = fma(r, k0, a0r);
                a1l = fma(l, k1, a1l);
                a1r = fma(r, k1, a1r);
                a2l = fma(l, k2, a2l);
                a2r = fma(r, k2, a2r);
                a3l = fma(l, k3, a3l);
                a3r = fma(r, k3, a3r);
                a4l = fma(l, k4, a4l);
                a4r = fma(r, k4, a4r);
                a5l = fma(l, k5, a5l);
                a5r = fma(r, k5, a5r);
                a6l = fma(l, k6, a6l);
                a6r = fma(r, k6, a6r);
                a7l = fma(l, k7, a7l);
                a7r = fma(r, k7, a7r);
            }
            {
                let l = vec4<f32>(v2, v3, v4, v5);
                let r = vec4<f32>(v6, v7, v8, v9);
                let k0 = vec4<f32>(wl(w0 + t + 2u));
                let k1 = vec4<f32>(wl(w1 + t + 2u));
                let k2 = vec4<f32>(wl(w2 + t + 2u));
                let k3 = vec4<f32>(wl(w3 + t + 2u));
                let k4 = vec4<f32>(wl(w4 + t + 2u));
                let k5 = vec4<f32>(wl(w5 + t + 2u));
                let k6 = vec4<f32>(wl(w6 + t + 2u));
                let k7 = vec4<f32>(wl(w7 + t + 2u));
                a0l = fma(l, k0, a0l);
                a0r = fma(r, k0, a0r);
                a1l = fma(l, k1, a1l);
                a1r = fma(r, k1, a1r);
                a2l = fma(l, k2, a2l);
                a2r = fma(r, k2, a2r);
                a3l = fma(l, k3, a3l);
                a3r = fma(r, k3, a3r);
                a4l = fma(l, k4, a4l);
                a4r = fma(r, k4, a4r);
                a5l = fma(l, k5, a5l);
                a5r = fma(r, k5, a5r);
                a6l = fma(l, k6, a6l);
                a6r = fma(r, k6, a6r);
                a7l = fma(l, k7, a7l);
                a7r = fma(r, k7, a7r);
            }
        }
    }
    let n = select(0u, min(8u, p.wo - ox0), live);
    let hwo = p.ho * p.wo;
    let ob = p.sy + img * p.co_total * hwo + oy * p.wo + ox0;
    if (cb + 0u < p.n_co) { store8(ob + (cb + 0u) * hwo, n, a0l, a0r, bias_of(cb + 0u)); }
    if (cb + 1u < p.n_co) { store8(ob + (cb + 1u) * hwo, n, a1l, a1r, bias_of(cb + 1u)); }
    if (cb + 2u < p.n_co) { store8(ob + (cb + 2u) * hwo, n, a2l, a2r, bias_of(cb + 2u)); }
    if (cb + 3u < p.n_co) { store8(ob + (cb + 3u) * hwo, n, a3l, a3r, bias_of(cb + 3u)); }
    if (cb + 4u < p.n_co) { store8(ob + (cb + 4u) * hwo, n, a4l, a4r, bias_of(cb + 4u)); }
    if (cb + 5u < p.n_co) { store8(ob + (cb + 5u) * hwo, n, a5l, a5r, bias_of(cb + 5u)); }
    if (cb + 6u < p.n_co) { store8(ob + (cb + 6u) * hwo, n, a6l, a6r, bias_of(cb + 6u)); }
    if (cb + 7u < p.n_co) { store8(ob + (cb + 7u) * hwo, n, a7l, a7r, bias_of(cb + 7u)); }
}

// 1×1, stride 1, no padding: a plain GEMM per image, [Cout × Cin] · [Cin × H·W].
@compute @workgroup_size(WG)
fn conv1x1(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let hw = p.h * p.w;
    let live = (wid.x * WG + li) * 8u < hw;
    let q0 = select(0u, (wid.x * WG + li) * 8u, live);
    let img = wid.z;
    let cb = wid.y * 8u;
    let xb = p.sx + img * p.ci_total * hw + q0;
    let last = hw - 1u - q0;
    let w0 = p.sw + min(cb + 0u, p.n_co - 1u) * p.ci_total + p.ci0;
    let w1 = p.sw + min(cb + 1u, p.n_co - 1u) * p.ci_total + p.ci0;
    let w2 = p.sw + min(cb + 2u, p.n_co - 1u) * p.ci_total + p.ci0;
    let w3 = p.sw + min(cb + 3u, p.n_co - 1u) * p.ci_total + p.ci0;
    let w4 = p.sw + min(cb + 4u, p.n_co - 1u) * p.ci_total + p.ci0;
    let w5 = p.sw + min(cb + 5u, p.n_co - 1u) * p.ci_total + p.ci0;
    let w6 = p.sw + min(cb + 6u, p.n_co - 1u) * p.ci_total + p.ci0;
    let w7 = p.sw + min(cb + 7u, p.n_co - 1u) * p.ci_total + p.ci0;
    var a0l = vec4<f32>(0.0);
    var a0r = vec4<f32>(0.0);
    var a1l = vec4<f32>(0.0);
    var a1r = vec4<f32>(0.0);
    var a2l = vec4<f32>(0.0);
    var a2r = vec4<f32>(0.0);
    var a3l = vec4<f32>(0.0);
    var a3r = vec4<f32>(0.0);
    var a4l = vec4<f32>(0.0);
    var a4r = vec4<f32>(0.0);
    var a5l = vec4<f32>(0.0);
    var a5r = vec4<f32>(0.0);
    var a6l = vec4<f32>(0.0);
    var a6r = vec4<f32>(0.0);
    var a7l = vec4<f32>(0.0);
    var a7r = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.n_ci; ci++) {
        let xp = xb + ci * hw;
        let v0 = x[xp + min(0u, last)];
        let v1 = x[xp + min(1u, last)];
        let v2 = x[xp + min(2u, last)];
        let v3 = x[xp + min(3u, last)];
        let v4 = x[xp + min(4u, last)];
        let v5 = x[xp + min(5u, last)];
        let v6 = x[xp + min(6u, last)];
        let v7 = x[xp + min(7u, last)];
        let l = vec4<f32>(v0, v1, v2, v3);
        let r = vec4<f32>(v4, v5, v6, v7);
        let k0 = vec4<f32>(wl(w0 + ci));
        let k1 = vec4<f32>(wl(w1 + ci));
        let k2 = vec4<f32>(wl(w2 + ci));
        let k3 = vec4<f32>(wl(w3 + ci));
        let k4 = vec4<f32>(wl(w4 + ci));
        let k5 = vec4<f32>(wl(w5 + ci));
        let k6 = vec4<f32>(wl(w6 + ci));
        let k7 = vec4<f32>(wl(w7 + ci));
        a0l = fma(l, k0, a0l);
        a0r = fma(r, k0, a0r);
        a1l = fma(l, k1, a1l);
        a1r = fma(r, k1, a1r);
        a2l = fma(l, k2, a2l);
        a2r = fma(r, k2, a2r);
        a3l = fma(l, k3, a3l);
        a3r = fma(r, k3, a3r);
        a4l = fma(l, k4, a4l);
        a4r = fma(r, k4, a4r);
        a5l = fma(l, k5, a5l);
        a5r = fma(r, k5, a5r);
        a6l = fma(l, k6, a6l);
        a6r = fma(r, k6, a6r);
        a7l = fma(l, k7, a7l);
        a7r = fma(r, k7, a7r);
    }
    let n = select(0u, min(8u, hw - q0), live);
    let ob = p.sy + img * p.co_total * hw + q0;
    if (cb + 0u < p.n_co) { store8(ob + (cb + 0u) * hw, n, a0l, a0r, bias_of(cb + 0u)); }
    if (cb + 1u < p.n_co) { store8(ob + (cb + 1u) * hw, n, a1l, a1r, bias_of(cb + 1u)); }
    if (cb + 2u < p.n_co) { store8(ob + (cb + 2u) * hw, n, a2l, a2r, bias_of(cb + 2u)); }
    if (cb + 3u < p.n_co) { store8(ob + (cb + 3u) * hw, n, a3l, a3r, bias_of(cb + 3u)); }
    if (cb + 4u < p.n_co) { store8(ob + (cb + 4u) * hw, n, a4l, a4r, bias_of(cb + 4u)); }
    if (cb + 5u < p.n_co) { store8(ob + (cb + 5u) * hw, n, a5l, a5r, bias_of(cb + 5u)); }
    if (cb + 6u < p.n_co) { store8(ob + (cb + 6u) * hw, n, a6l, a6r, bias_of(cb + 6u)); }
    if (cb + 7u < p.n_co) { store8(ob + (cb + 7u) * hw, n, a7l, a7r, bias_of(cb + 7u)); }
}

// Any kernel size, stride and padding (DINO's 14×14/14 patch conv, the stride-2 3×3 of DPT level 3).
@compute @workgroup_size(WG)
fn conv_any(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    // No early return: lanes past the end compute a clamped copy and store nothing, so control
    // flow stays uniform and the weight loads stay scalar broadcasts.
    let blk = wid.x * WG + li;
    let live = blk / p.nbx < p.ho;
    let oy = min(blk / p.nbx, p.ho - 1u);
    let ox0 = (blk % p.nbx) * 4u;
    let img = wid.z;
    let cb = wid.y * 8u;
    let hw = p.h * p.w;
    let kk = p.kh * p.kw;
    let xb = p.sx + img * p.ci_total * hw;
    let w0 = p.sw + (min(cb + 0u, p.n_co - 1u) * p.ci_total + p.ci0) * kk;
    let w1 = p.sw + (min(cb + 1u, p.n_co - 1u) * p.ci_total + p.ci0) * kk;
    let w2 = p.sw + (min(cb + 2u, p.n_co - 1u) * p.ci_total + p.ci0) * kk;
    let w3 = p.sw + (min(cb + 3u, p.n_co - 1u) * p.ci_total + p.ci0) * kk;
    let w4 = p.sw + (min(cb + 4u, p.n_co - 1u) * p.ci_total + p.ci0) * kk;
    let w5 = p.sw + (min(cb + 5u, p.n_co - 1u) * p.ci_total + p.ci0) * kk;
    let w6 = p.sw + (min(cb + 6u, p.n_co - 1u) * p.ci_total + p.ci0) * kk;
    let w7 = p.sw + (min(cb + 7u, p.n_co - 1u) * p.ci_total + p.ci0) * kk;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    var a4 = vec4<f32>(0.0);
    var a5 = vec4<f32>(0.0);
    var a6 = vec4<f32>(0.0);
    var a7 = vec4<f32>(0.0);
    let s = i32(p.stride);
    let ix0 = i32(ox0) * s - i32(p.pad);
    for (var ci = 0u; ci < p.n_ci; ci++) {
        let xp = xb + ci * hw;
        for (var dy = 0u; dy < p.kh; dy++) {
            let iy = i32(oy * p.stride + dy) - i32(p.pad);
            let row_ok = iy >= 0 && iy < i32(p.h);
            let row = xp + u32(clamp(iy, 0, i32(p.h) - 1)) * p.w;
            let t0 = (ci * p.kh + dy) * p.kw;
            for (var dx = 0u; dx < p.kw; dx++) {
                let ix = ix0 + i32(dx);
                let l = vec4<f32>(ld(row, ix, row_ok), ld(row, ix + s, row_ok), ld(row, ix + 2 * s, row_ok), ld(row, ix + 3 * s, row_ok));
                let t = t0 + dx;
                a0 = fma(l, vec4<f32>(wl(w0 + t)), a0);
                a1 = fma(l, vec4<f32>(wl(w1 + t)), a1);
                a2 = fma(l, vec4<f32>(wl(w2 + t)), a2);
                a3 = fma(l, vec4<f32>(wl(w3 + t)), a3);
                a4 = fma(l, vec4<f32>(wl(w4 + t)), a4);
                a5 = fma(l, vec4<f32>(wl(w5 + t)), a5);
                a6 = fma(l, vec4<f32>(wl(w6 + t)), a6);
                a7 = fma(l, vec4<f32>(wl(w7 + t)), a7);
            }
        }
    }
    let n = select(0u, min(4u, p.wo - ox0), live);
    let hwo = p.ho * p.wo;
    let ob = p.sy + img * p.co_total * hwo + oy * p.wo + ox0;
    if (cb + 0u < p.n_co) { store4(ob + (cb + 0u) * hwo, n, a0, bias_of(cb + 0u)); }
    if (cb + 1u < p.n_co) { store4(ob + (cb + 1u) * hwo, n, a1, bias_of(cb + 1u)); }
    if (cb + 2u < p.n_co) { store4(ob + (cb + 2u) * hwo, n, a2, bias_of(cb + 2u)); }
    if (cb + 3u < p.n_co) { store4(ob + (cb + 3u) * hwo, n, a3, bias_of(cb + 3u)); }
    if (cb + 4u < p.n_co) { store4(ob + (cb + 4u) * hwo, n, a4, bias_of(cb + 4u)); }
    if (cb + 5u < p.n_co) { store4(ob + (cb + 5u) * hwo, n, a5, bias_of(cb + 5u)); }
    if (cb + 6u < p.n_co) { store4(ob + (cb + 6u) * hwo, n, a6, bias_of(cb + 6u)); }
    if (cb + 7u < p.n_co) { store4(ob + (cb + 7u) * hwo, n, a7, bias_of(cb + 7u)); }
}

// ConvTranspose2d with kernel = stride = k, padding 0: the taps do not overlap, so it is one GEMM
// per image, [Cout·k·k × Cin] · [Cin × H·W], scattered into k×k blocks. A workgroup owns 8
// consecutive (o, dy, dx) columns of the weight [Cin, Cout·k·k] (uniform loads); a lane owns 8
// consecutive input pixels.
@compute @workgroup_size(WG)
fn convt(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let hw = p.h * p.w;
    let live = (wid.x * WG + li) * 8u < hw;
    let q0 = select(0u, (wid.x * WG + li) * 8u, live);
    let img = wid.z;
    let k = p.kh;
    let kk = k * k;
    let ncol = p.n_co * kk;
    let row_len = p.co_total * kk;
    let cb = wid.y * 8u;
    let xb = p.sx + img * p.ci_total * hw + q0;
    let last = hw - 1u - q0;
    let w0 = p.sw + p.co0 * kk + min(cb + 0u, ncol - 1u);
    let w1 = p.sw + p.co0 * kk + min(cb + 1u, ncol - 1u);
    let w2 = p.sw + p.co0 * kk + min(cb + 2u, ncol - 1u);
    let w3 = p.sw + p.co0 * kk + min(cb + 3u, ncol - 1u);
    let w4 = p.sw + p.co0 * kk + min(cb + 4u, ncol - 1u);
    let w5 = p.sw + p.co0 * kk + min(cb + 5u, ncol - 1u);
    let w6 = p.sw + p.co0 * kk + min(cb + 6u, ncol - 1u);
    let w7 = p.sw + p.co0 * kk + min(cb + 7u, ncol - 1u);
    var a0l = vec4<f32>(0.0);
    var a0r = vec4<f32>(0.0);
    var a1l = vec4<f32>(0.0);
    var a1r = vec4<f32>(0.0);
    var a2l = vec4<f32>(0.0);
    var a2r = vec4<f32>(0.0);
    var a3l = vec4<f32>(0.0);
    var a3r = vec4<f32>(0.0);
    var a4l = vec4<f32>(0.0);
    var a4r = vec4<f32>(0.0);
    var a5l = vec4<f32>(0.0);
    var a5r = vec4<f32>(0.0);
    var a6l = vec4<f32>(0.0);
    var a6r = vec4<f32>(0.0);
    var a7l = vec4<f32>(0.0);
    var a7r = vec4<f32>(0.0);
    for (var ci = 0u; ci < p.n_ci; ci++) {
        let xp = xb + ci * hw;
        let v0 = x[xp + min(0u, last)];
        let v1 = x[xp + min(1u, last)];
        let v2 = x[xp + min(2u, last)];
        let v3 = x[xp + min(3u, last)];
        let v4 = x[xp + min(4u, last)];
        let v5 = x[xp + min(5u, last)];
        let v6 = x[xp + min(6u, last)];
        let v7 = x[xp + min(7u, last)];
        let l = vec4<f32>(v0, v1, v2, v3);
        let r = vec4<f32>(v4, v5, v6, v7);
        let wr = ci * row_len;
        let k0 = vec4<f32>(wl(w0 + wr));
        let k1 = vec4<f32>(wl(w1 + wr));
        let k2 = vec4<f32>(wl(w2 + wr));
        let k3 = vec4<f32>(wl(w3 + wr));
        let k4 = vec4<f32>(wl(w4 + wr));
        let k5 = vec4<f32>(wl(w5 + wr));
        let k6 = vec4<f32>(wl(w6 + wr));
        let k7 = vec4<f32>(wl(w7 + wr));
        a0l = fma(l, k0, a0l);
        a0r = fma(r, k0, a0r);
        a1l = fma(l, k1, a1l);
        a1r = fma(r, k1, a1r);
        a2l = fma(l, k2, a2l);
        a2r = fma(r, k2, a2r);
        a3l = fma(l, k3, a3l);
        a3r = fma(r, k3, a3r);
        a4l = fma(l, k4, a4l);
        a4r = fma(r, k4, a4r);
        a5l = fma(l, k5, a5l);
        a5r = fma(r, k5, a5r);
        a6l = fma(l, k6, a6l);
        a6r = fma(r, k6, a6r);
        a7l = fma(l, k7, a7l);
        a7r = fma(r, k7, a7r);
    }
    let n = select(0u, min(8u, hw - q0), live);
    if (cb + 0u < ncol) { convt_store(img, cb + 0u, q0, n, a0l, a0r); }
    if (cb + 1u < ncol) { convt_store(img, cb + 1u, q0, n, a1l, a1r); }
    if (cb + 2u < ncol) { convt_store(img, cb + 2u, q0, n, a2l, a2r); }
    if (cb + 3u < ncol) { convt_store(img, cb + 3u, q0, n, a3l, a3r); }
    if (cb + 4u < ncol) { convt_store(img, cb + 4u, q0, n, a4l, a4r); }
    if (cb + 5u < ncol) { convt_store(img, cb + 5u, q0, n, a5l, a5r); }
    if (cb + 6u < ncol) { convt_store(img, cb + 6u, q0, n, a6l, a6r); }
    if (cb + 7u < ncol) { convt_store(img, cb + 7u, q0, n, a7l, a7r); }
}

fn convt_store(img: u32, col: u32, q0: u32, n: u32, a: vec4<f32>, b: vec4<f32>) {
    let k = p.kh;
    let kk = k * k;
    let o = col / kk;
    let dy = (col % kk) / k;
    let dx = col % k;
    let add = bias_of(o);
    let hwo = p.ho * p.wo;
    let ob = p.sy + (img * p.co_total + o) * hwo;
    let v = array<f32, 8>(a.x, a.y, a.z, a.w, b.x, b.y, b.z, b.w);
    for (var t = 0u; t < n; t++) {
        let q = q0 + t;
        let oi = ob + ((q / p.w) * k + dy) * p.wo + (q % p.w) * k + dx;
        var r = v[t] + add;
        if (p.accumulate != 0u) {
            r += y[oi];
        }
        y[oi] = r;
    }
}

// The lavapipe design of wgpu-lavapipe.md §3.1 ("rl r16 c16 l8") as an implicit GEMM: A is the
// weight packed as [rows, taps, Cin] (rows = Cout, or Cout·k·k for the transposed conv), B is
// the im2col of x, never materialised. Each of the 8 lanes owns 16 rows (divergent weight loads
// along Cin); the workgroup owns 16 output pixels, so every x load and its padding mask is uniform
// (a scalar load and a broadcast). 256 accumulators per lane in named vec4s. Cin is a multiple
// of 4 (the host falls back to the kernels above otherwise).
@compute @workgroup_size(8)
fn conv_rl(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let img = wid.z;
    let kk = p.kh * p.kw;
    let transposed = p.mode == 2u;
    let taps = select(kk, 1u, transposed);
    let n_rows = select(p.n_co, p.n_co * kk, transposed);
    let rb = wid.y * 128u + li * 16u;
    let hw = p.h * p.w;
    let xb = p.sx + img * p.ci_total * hw;
    let wstride = taps * p.ci_total;
    // The workgroup's 16 output pixels run on in row-major order across row ends (no padding
    // waste on narrow maps); their positions are uniform.
    let q0 = wid.x * 16u;
    let hwo = p.ho * p.wo;
    let last_q = select(hwo, hw, transposed) - 1u;
    let px0 = min(q0 + 0u, last_q);
    let oy0 = px0 / p.wo;
    let ox0 = px0 % p.wo;
    let px1 = min(q0 + 1u, last_q);
    let oy1 = px1 / p.wo;
    let ox1 = px1 % p.wo;
    let px2 = min(q0 + 2u, last_q);
    let oy2 = px2 / p.wo;
    let ox2 = px2 % p.wo;
    let px3 = min(q0 + 3u, last_q);
    let oy3 = px3 / p.wo;
    let ox3 = px3 % p.wo;
    let px4 = min(q0 + 4u, last_q);
    let oy4 = px4 / p.wo;
    let ox4 = px4 % p.wo;
    let px5 = min(q0 + 5u, last_q);
    let oy5 = px5 / p.wo;
    let ox5 = px5 % p.wo;
    let px6 = min(q0 + 6u, last_q);
    let oy6 = px6 / p.wo;
    let ox6 = px6 % p.wo;
    let px7 = min(q0 + 7u, last_q);
    let oy7 = px7 / p.wo;
    let ox7 = px7 % p.wo;
    let px8 = min(q0 + 8u, last_q);
    let oy8 = px8 / p.wo;
    let ox8 = px8 % p.wo;
    let px9 = min(q0 + 9u, last_q);
    let oy9 = px9 / p.wo;
    let ox9 = px9 % p.wo;
    let px10 = min(q0 + 10u, last_q);
    let oy10 = px10 / p.wo;
    let ox10 = px10 % p.wo;
    let px11 = min(q0 + 11u, last_q);
    let oy11 = px11 / p.wo;
    let ox11 = px11 % p.wo;
    let px12 = min(q0 + 12u, last_q);
    let oy12 = px12 / p.wo;
    let ox12 = px12 % p.wo;
    let px13 = min(q0 + 13u, last_q);
    let oy13 = px13 / p.wo;
    let ox13 = px13 % p.wo;
    let px14 = min(q0 + 14u, last_q);
    let oy14 = px14 / p.wo;
    let ox14 = px14 % p.wo;
    let px15 = min(q0 + 15u, last_q);
    let oy15 = px15 / p.wo;
    let ox15 = px15 % p.wo;
    let w0 = (p.sw + min(rb + 0u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w1 = (p.sw + min(rb + 1u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w2 = (p.sw + min(rb + 2u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w3 = (p.sw + min(rb + 3u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w4 = (p.sw + min(rb + 4u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w5 = (p.sw + min(rb + 5u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w6 = (p.sw + min(rb + 6u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w7 = (p.sw + min(rb + 7u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w8 = (p.sw + min(rb + 8u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w9 = (p.sw + min(rb + 9u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w10 = (p.sw + min(rb + 10u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w11 = (p.sw + min(rb + 11u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w12 = (p.sw + min(rb + 12u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w13 = (p.sw + min(rb + 13u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w14 = (p.sw + min(rb + 14u, n_rows - 1u) * wstride + p.ci0) / 4u;
    let w15 = (p.sw + min(rb + 15u, n_rows - 1u) * wstride + p.ci0) / 4u;
    var a0_0 = vec4<f32>(0.0);
    var a0_1 = vec4<f32>(0.0);
    var a0_2 = vec4<f32>(0.0);
    var a0_3 = vec4<f32>(0.0);
    var a1_0 = vec4<f32>(0.0);
    var a1_1 = vec4<f32>(0.0);
    var a1_2 = vec4<f32>(0.0);
    var a1_3 = vec4<f32>(0.0);
    var a2_0 = vec4<f32>(0.0);
    var a2_1 = vec4<f32>(0.0);
    var a2_2 = vec4<f32>(0.0);
    var a2_3 = vec4<f32>(0.0);
    var a3_0 = vec4<f32>(0.0);
    var a3_1 = vec4<f32>(0.0);
    var a3_2 = vec4<f32>(0.0);
    var a3_3 = vec4<f32>(0.0);
    var a4_0 = vec4<f32>(0.0);
    var a4_1 = vec4<f32>(0.0);
    var a4_2 = vec4<f32>(0.0);
    var a4_3 = vec4<f32>(0.0);
    var a5_0 = vec4<f32>(0.0);
    var a5_1 = vec4<f32>(0.0);
    var a5_2 = vec4<f32>(0.0);
    var a5_3 = vec4<f32>(0.0);
    var a6_0 = vec4<f32>(0.0);
    var a6_1 = vec4<f32>(0.0);
    var a6_2 = vec4<f32>(0.0);
    var a6_3 = vec4<f32>(0.0);
    var a7_0 = vec4<f32>(0.0);
    var a7_1 = vec4<f32>(0.0);
    var a7_2 = vec4<f32>(0.0);
    var a7_3 = vec4<f32>(0.0);
    var a8_0 = vec4<f32>(0.0);
    var a8_1 = vec4<f32>(0.0);
    var a8_2 = vec4<f32>(0.0);
    var a8_3 = vec4<f32>(0.0);
    var a9_0 = vec4<f32>(0.0);
    var a9_1 = vec4<f32>(0.0);
    var a9_2 = vec4<f32>(0.0);
    var a9_3 = vec4<f32>(0.0);
    var a10_0 = vec4<f32>(0.0);
    var a10_1 = vec4<f32>(0.0);
    var a10_2 = vec4<f32>(0.0);
    var a10_3 = vec4<f32>(0.0);
    var a11_0 = vec4<f32>(0.0);
    var a11_1 = vec4<f32>(0.0);
    var a11_2 = vec4<f32>(0.0);
    var a11_3 = vec4<f32>(0.0);
    var a12_0 = vec4<f32>(0.0);
    var a12_1 = vec4<f32>(0.0);
    var a12_2 = vec4<f32>(0.0);
    var a12_3 = vec4<f32>(0.0);
    var a13_0 = vec4<f32>(0.0);
    var a13_1 = vec4<f32>(0.0);
    var a13_2 = vec4<f32>(0.0);
    var a13_3 = vec4<f32>(0.0);
    var a14_0 = vec4<f32>(0.0);
    var a14_1 = vec4<f32>(0.0);
    var a14_2 = vec4<f32>(0.0);
    var a14_3 = vec4<f32>(0.0);
    var a15_0 = vec4<f32>(0.0);
    var a15_1 = vec4<f32>(0.0);
    var a15_2 = vec4<f32>(0.0);
    var a15_3 = vec4<f32>(0.0);
    for (var t = 0u; t < taps; t++) {
        let dy = t / p.kw;
        let dx = t % p.kw;

        let iy0 = i32(oy0 * p.stride + dy) - i32(p.pad);
        let ix0 = i32(ox0 * p.stride + dx) - i32(p.pad);
        let m0 = transposed || (iy0 >= 0 && iy0 < i32(p.h) && ix0 >= 0 && ix0 < i32(p.w));
        let o0 = select(u32(clamp(iy0, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix0, 0, i32(p.w) - 1)), px0, transposed);
        let iy1 = i32(oy1 * p.stride + dy) - i32(p.pad);
        let ix1 = i32(ox1 * p.stride + dx) - i32(p.pad);
        let m1 = transposed || (iy1 >= 0 && iy1 < i32(p.h) && ix1 >= 0 && ix1 < i32(p.w));
        let o1 = select(u32(clamp(iy1, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix1, 0, i32(p.w) - 1)), px1, transposed);
        let iy2 = i32(oy2 * p.stride + dy) - i32(p.pad);
        let ix2 = i32(ox2 * p.stride + dx) - i32(p.pad);
        let m2 = transposed || (iy2 >= 0 && iy2 < i32(p.h) && ix2 >= 0 && ix2 < i32(p.w));
        let o2 = select(u32(clamp(iy2, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix2, 0, i32(p.w) - 1)), px2, transposed);
        let iy3 = i32(oy3 * p.stride + dy) - i32(p.pad);
        let ix3 = i32(ox3 * p.stride + dx) - i32(p.pad);
        let m3 = transposed || (iy3 >= 0 && iy3 < i32(p.h) && ix3 >= 0 && ix3 < i32(p.w));
        let o3 = select(u32(clamp(iy3, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix3, 0, i32(p.w) - 1)), px3, transposed);
        let iy4 = i32(oy4 * p.stride + dy) - i32(p.pad);
        let ix4 = i32(ox4 * p.stride + dx) - i32(p.pad);
        let m4 = transposed || (iy4 >= 0 && iy4 < i32(p.h) && ix4 >= 0 && ix4 < i32(p.w));
        let o4 = select(u32(clamp(iy4, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix4, 0, i32(p.w) - 1)), px4, transposed);
        let iy5 = i32(oy5 * p.stride + dy) - i32(p.pad);
        let ix5 = i32(ox5 * p.stride + dx) - i32(p.pad);
        let m5 = transposed || (iy5 >= 0 && iy5 < i32(p.h) && ix5 >= 0 && ix5 < i32(p.w));
        let o5 = select(u32(clamp(iy5, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix5, 0, i32(p.w) - 1)), px5, transposed);
        let iy6 = i32(oy6 * p.stride + dy) - i32(p.pad);
        let ix6 = i32(ox6 * p.stride + dx) - i32(p.pad);
        let m6 = transposed || (iy6 >= 0 && iy6 < i32(p.h) && ix6 >= 0 && ix6 < i32(p.w));
        let o6 = select(u32(clamp(iy6, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix6, 0, i32(p.w) - 1)), px6, transposed);
        let iy7 = i32(oy7 * p.stride + dy) - i32(p.pad);
        let ix7 = i32(ox7 * p.stride + dx) - i32(p.pad);
        let m7 = transposed || (iy7 >= 0 && iy7 < i32(p.h) && ix7 >= 0 && ix7 < i32(p.w));
        let o7 = select(u32(clamp(iy7, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix7, 0, i32(p.w) - 1)), px7, transposed);
        let iy8 = i32(oy8 * p.stride + dy) - i32(p.pad);
        let ix8 = i32(ox8 * p.stride + dx) - i32(p.pad);
        let m8 = transposed || (iy8 >= 0 && iy8 < i32(p.h) && ix8 >= 0 && ix8 < i32(p.w));
        let o8 = select(u32(clamp(iy8, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix8, 0, i32(p.w) - 1)), px8, transposed);
        let iy9 = i32(oy9 * p.stride + dy) - i32(p.pad);
        let ix9 = i32(ox9 * p.stride + dx) - i32(p.pad);
        let m9 = transposed || (iy9 >= 0 && iy9 < i32(p.h) && ix9 >= 0 && ix9 < i32(p.w));
        let o9 = select(u32(clamp(iy9, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix9, 0, i32(p.w) - 1)), px9, transposed);
        let iy10 = i32(oy10 * p.stride + dy) - i32(p.pad);
        let ix10 = i32(ox10 * p.stride + dx) - i32(p.pad);
        let m10 = transposed || (iy10 >= 0 && iy10 < i32(p.h) && ix10 >= 0 && ix10 < i32(p.w));
        let o10 = select(u32(clamp(iy10, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix10, 0, i32(p.w) - 1)), px10, transposed);
        let iy11 = i32(oy11 * p.stride + dy) - i32(p.pad);
        let ix11 = i32(ox11 * p.stride + dx) - i32(p.pad);
        let m11 = transposed || (iy11 >= 0 && iy11 < i32(p.h) && ix11 >= 0 && ix11 < i32(p.w));
        let o11 = select(u32(clamp(iy11, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix11, 0, i32(p.w) - 1)), px11, transposed);
        let iy12 = i32(oy12 * p.stride + dy) - i32(p.pad);
        let ix12 = i32(ox12 * p.stride + dx) - i32(p.pad);
        let m12 = transposed || (iy12 >= 0 && iy12 < i32(p.h) && ix12 >= 0 && ix12 < i32(p.w));
        let o12 = select(u32(clamp(iy12, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix12, 0, i32(p.w) - 1)), px12, transposed);
        let iy13 = i32(oy13 * p.stride + dy) - i32(p.pad);
        let ix13 = i32(ox13 * p.stride + dx) - i32(p.pad);
        let m13 = transposed || (iy13 >= 0 && iy13 < i32(p.h) && ix13 >= 0 && ix13 < i32(p.w));
        let o13 = select(u32(clamp(iy13, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix13, 0, i32(p.w) - 1)), px13, transposed);
        let iy14 = i32(oy14 * p.stride + dy) - i32(p.pad);
        let ix14 = i32(ox14 * p.stride + dx) - i32(p.pad);
        let m14 = transposed || (iy14 >= 0 && iy14 < i32(p.h) && ix14 >= 0 && ix14 < i32(p.w));
        let o14 = select(u32(clamp(iy14, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix14, 0, i32(p.w) - 1)), px14, transposed);
        let iy15 = i32(oy15 * p.stride + dy) - i32(p.pad);
        let ix15 = i32(ox15 * p.stride + dx) - i32(p.pad);
        let m15 = transposed || (iy15 >= 0 && iy15 < i32(p.h) && ix15 >= 0 && ix15 < i32(p.w));
        let o15 = select(u32(clamp(iy15, 0, i32(p.h) - 1)) * p.w + u32(clamp(ix15, 0, i32(p.w) - 1)), px15, transposed);
        let wt = t * p.ci_total / 4u;
        for (var c = 0u; c < p.n_ci; c += 4u) {
            let k0 = vec4<f32>(wv[w0 + wt + c / 4u]);
            let k1 = vec4<f32>(wv[w1 + wt + c / 4u]);
            let k2 = vec4<f32>(wv[w2 + wt + c / 4u]);
            let k3 = vec4<f32>(wv[w3 + wt + c / 4u]);
            let k4 = vec4<f32>(wv[w4 + wt + c / 4u]);
            let k5 = vec4<f32>(wv[w5 + wt + c / 4u]);
            let k6 = vec4<f32>(wv[w6 + wt + c / 4u]);
            let k7 = vec4<f32>(wv[w7 + wt + c / 4u]);
            let k8 = vec4<f32>(wv[w8 + wt + c / 4u]);
            let k9 = vec4<f32>(wv[w9 + wt + c / 4u]);
            let k10 = vec4<f32>(wv[w10 + wt + c / 4u]);
            let k11 = vec4<f32>(wv[w11 + wt + c / 4u]);
            let k12 = vec4<f32>(wv[w12 + wt + c / 4u]);
            let k13 = vec4<f32>(wv[w13 + wt + c / 4u]);
            let k14 = vec4<f32>(wv[w14 + wt + c / 4u]);
            let k15 = vec4<f32>(wv[w15 + wt + c / 4u]);
            {
                let xc = xb + (c + 0u) * hw;
                let b0 = vec4<f32>(select(0.0, x[xc + o0], m0), select(0.0, x[xc + o1], m1), select(0.0, x[xc + o2], m2), select(0.0, x[xc + o3], m3));
                let b1 = vec4<f32>(select(0.0, x[xc + o4], m4), select(0.0, x[xc + o5], m5), select(0.0, x[xc + o6], m6), select(0.0, x[xc + o7], m7));
                let b2 = vec4<f32>(select(0.0, x[xc + o8], m8), select(0.0, x[xc + o9], m9), select(0.0, x[xc + o10], m10), select(0.0, x[xc + o11], m11));
                let b3 = vec4<f32>(select(0.0, x[xc + o12], m12), select(0.0, x[xc + o13], m13), select(0.0, x[xc + o14], m14), select(0.0, x[xc + o15], m15));
                let s0 = vec4<f32>(k0.x);
                a0_0 = fma(s0, b0, a0_0);
                a0_1 = fma(s0, b1, a0_1);
                a0_2 = fma(s0, b2, a0_2);
                a0_3 = fma(s0, b3, a0_3);
                let s1 = vec4<f32>(k1.x);
                a1_0 = fma(s1, b0, a1_0);
                a1_1 = fma(s1, b1, a1_1);
                a1_2 = fma(s1, b2, a1_2);
                a1_3 = fma(s1, b3, a1_3);
                let s2 = vec4<f32>(k2.x);
                a2_0 = fma(s2, b0, a2_0);
                a2_1 = fma(s2, b1, a2_1);
                a2_2 = fma(s2, b2, a2_2);
                a2_3 = fma(s2, b3, a2_3);
                let s3 = vec4<f32>(k3.x);
                a3_0 = fma(s3, b0, a3_0);
                a3_1 = fma(s3, b1, a3_1);
                a3_2 = fma(s3, b2, a3_2);
                a3_3 = fma(s3, b3, a3_3);
                let s4 = vec4<f32>(k4.x);
                a4_0 = fma(s4, b0, a4_0);
                a4_1 = fma(s4, b1, a4_1);
                a4_2 = fma(s4, b2, a4_2);
                a4_3 = fma(s4, b3, a4_3);
                let s5 = vec4<f32>(k5.x);
                a5_0 = fma(s5, b0, a5_0);
                a5_1 = fma(s5, b1, a5_1);
                a5_2 = fma(s5, b2, a5_2);
                a5_3 = fma(s5, b3, a5_3);
                let s6 = vec4<f32>(k6.x);
                a6_0 = fma(s6, b0, a6_0);
                a6_1 = fma(s6, b1, a6_1);
                a6_2 = fma(s6, b2, a6_2);
                a6_3 = fma(s6, b3, a6_3);
                let s7 = vec4<f32>(k7.x);
                a7_0 = fma(s7, b0, a7_0);
                a7_1 = fma(s7, b1, a7_1);
                a7_2 = fma(s7, b2, a7_2);
                a7_3 = fma(s7, b3, a7_3);
                let s8 = vec4<f32>(k8.x);
                a8_0 = fma(s8, b0, a8_0);
                a8_1 = fma(s8, b1, a8_1);
                a8_2 = fma(s8, b2, a8_2);
                a8_3 = fma(s8, b3, a8_3);
                let s9 = vec4<f32>(k9.x);
                a9_0 = fma(s9, b0, a9_0);
                a9_1 = fma(s9, b1, a9_1);
                a9_2 = fma(s9, b2, a9_2);
                a9_3 = fma(s9, b3, a9_3);
                let s10 = vec4<f32>(k10.x);
                a10_0 = fma(s10, b0, a10_0);
                a10_1 = fma(s10, b1, a10_1);
                a10_2 = fma(s10, b2, a10_2);
                a10_3 = fma(s10, b3, a10_3);
                let s11 = vec4<f32>(k11.x);
                a11_0 = fma(s11, b0, a11_0);
                a11_1 = fma(s11, b1, a11_1);
                a11_2 = fma(s11, b2, a11_2);
                a11_3 = fma(s11, b3, a11_3);
                let s12 = vec4<f32>(k12.x);
                a12_0 = fma(s12, b0, a12_0);
                a12_1 = fma(s12, b1, a12_1);
                a12_2 = fma(s12, b2, a12_2);
                a12_3 = fma(s12, b3, a12_3);
                let s13 = vec4<f32>(k13.x);
                a13_0 = fma(s13, b0, a13_0);
                a13_1 = fma(s13, b1, a13_1);
                a13_2 = fma(s13, b2, a13_2);
                a13_3 = fma(s13, b3, a13_3);
                let s14 = vec4<f32>(k14.x);
                a14_0 = fma(s14, b0, a14_0);
                a14_1 = fma(s14, b1, a14_1);
                a14_2 = fma(s14, b2, a14_2);
                a14_3 = fma(s14, b3, a14_3);
                let s15 = vec4<f32>(k15.x);
                a15_0 = fma(s15, b0, a15_0);
                a15_1 = fma(s15, b1, a15_1);
                a15_2 = fma(s15, b2, a15_2);
                a15_3 = fma(s15, b3, a15_3);
            }
            {
                let xc = xb + (c + 1u) * hw;
                let b0 = vec4<f32>(select(0.0, x[xc + o0], m0), select(0.0, x[xc + o1], m1), select(0.0, x[xc + o2], m2), select(0.0, x[xc + o3], m3));
                let b1 = vec4<f32>(select(0.0, x[xc + o4], m4), select(0.0, x[xc + o5], m5), select(0.0, x[xc + o6], m6), select(0.0, x[xc + o7], m7));
                let b2 = vec4<f32>(select(0.0, x[xc + o8], m8), select(0.0, x[xc + o9], m9), select(0.0, x[xc + o10], m10), select(0.0, x[xc + o11], m11));
                let b3 = vec4<f32>(select(0.0, x[xc + o12], m12), select(0.0, x[xc + o13], m13), select(0.0, x[xc + o14], m14), select(0.0, x[xc + o15], m15));
                let s0 = vec4<f32>(k0.y);
                a0_0 = fma(s0, b0, a0_0);
                a0_1 = fma(s0, b1, a0_1);
                a0_2 = fma(s0, b2, a0_2);
                a0_3 = fma(s0, b3, a0_3);
                let s1 = vec4<f32>(k1.y);
                a1_0 = fma(s1, b0, a1_0);
                a1_1 = fma(s1, b1, a1_1);
                a1_2 = fma(s1, b2, a1_2);
                a1_3 = fma(s1, b3, a1_3);
                let s2 = vec4<f32>(k2.y);
                a2_0 = fma(s2, b0, a2_0);
                a2_1 = fma(s2, b1, a2_1);
                a2_2 = fma(s2, b2, a2_2);
                a2_3 = fma(s2, b3, a2_3);
                let s3 = vec4<f32>(k3.y);
                a3_0 = fma(s3, b0, a3_0);
                a3_1 = fma(s3, b1, a3_1);
                a3_2 = fma(s3, b2, a3_2);
                a3_3 = fma(s3, b3, a3_3);
                let s4 = vec4<f32>(k4.y);
                a4_0 = fma(s4, b0, a4_0);
                a4_1 = fma(s4, b1, a4_1);
                a4_2 = fma(s4, b2, a4_2);
                a4_3 = fma(s4, b3, a4_3);
                let s5 = vec4<f32>(k5.y);
                a5_0 = fma(s5, b0, a5_0);
                a5_1 = fma(s5, b1, a5_1);
                a5_2 = fma(s5, b2, a5_2);
                a5_3 = fma(s5, b3, a5_3);
                let s6 = vec4<f32>(k6.y);
                a6_0 = fma(s6, b0, a6_0);
                a6_1 = fma(s6, b1, a6_1);
                a6_2 = fma(s6, b2, a6_2);
                a6_3 = fma(s6, b3, a6_3);
                let s7 = vec4<f32>(k7.y);
                a7_0 = fma(s7, b0, a7_0);
                a7_1 = fma(s7, b1, a7_1);
                a7_2 = fma(s7, b2, a7_2);
                a7_3 = fma(s7, b3, a7_3);
                let s8 = vec4<f32>(k8.y);
                a8_0 = fma(s8, b0, a8_0);
                a8_1 = fma(s8, b1, a8_1);
                a8_2 = fma(s8, b2, a8_2);
                a8_3 = fma(s8, b3, a8_3);
                let s9 = vec4<f32>(k9.y);
                a9_0 = fma(s9, b0, a9_0);
                a9_1 = fma(s9, b1, a9_1);
                a9_2 = fma(s9, b2, a9_2);
                a9_3 = fma(s9, b3, a9_3);
                let s10 = vec4<f32>(k10.y);
                a10_0 = fma(s10, b0, a10_0);
                a10_1 = fma(s10, b1, a10_1);
                a10_2 = fma(s10, b2, a10_2);
                a10_3 = fma(s10, b3, a10_3);
                let s11 = vec4<f32>(k11.y);
                a11_0 = fma(s11, b0, a11_0);
                a11_1 = fma(s11, b1, a11_1);
                a11_2 = fma(s11, b2, a11_2);
                a11_3 = fma(s11, b3, a11_3);
                let s12 = vec4<f32>(k12.y);
                a12_0 = fma(s12, b0, a12_0);
                a12_1 = fma(s12, b1, a12_1);
                a12_2 = fma(s12, b2, a12_2);
                a12_3 = fma(s12, b3, a12_3);
                let s13 = vec4<f32>(k13.y);
                a13_0 = fma(s13, b0, a13_0);
                a13_1 = fma(s13, b1, a13_1);
                a13_2 = fma(s13, b2, a13_2);
                a13_3 = fma(s13, b3, a13_3);
                let s14 = vec4<f32>(k14.y);
                a14_0 = fma(s14, b0, a14_0);
                a14_1 = fma(s14, b1, a14_1);
                a14_2 = fma(s14, b2, a14_2);
                a14_3 = fma(s14, b3, a14_3);
                let s15 = vec4<f32>(k15.y);
                a15_0 = fma(s15, b0, a15_0);
                a15_1 = fma(s15, b1, a15_1);
                a15_2 = fma(s15, b2, a15_2);
                a15_3 = fma(s15, b3, a15_3);
            }
            {
                let xc = xb + (c + 2u) * hw;
                let b0 = vec4<f32>(select(0.0, x[xc + o0], m0), select(0.0, x[xc + o1], m1), select(0.0, x[xc + o2], m2), select(0.0, x[xc + o3], m3));
                let b1 = vec4<f32>(select(0.0, x[xc + o4], m4), select(0.0, x[xc + o5], m5), select(0.0, x[xc + o6], m6), select(0.0, x[xc + o7], m7));
                let b2 = vec4<f32>(select(0.0, x[xc + o8], m8), select(0.0, x[xc + o9], m9), select(0.0, x[xc + o10], m10), select(0.0, x[xc + o11], m11));
                let b3 = vec4<f32>(select(0.0, x[xc + o12], m12), select(0.0, x[xc + o13], m13), select(0.0, x[xc + o14], m14), select(0.0, x[xc + o15], m15));
                let s0 = vec4<f32>(k0.z);
                a0_0 = fma(s0, b0, a0_0);
                a0_1 = fma(s0, b1, a0_1);
                a0_2 = fma(s0, b2, a0_2);
                a0_3 = fma(s0, b3, a0_3);
                let s1 = vec4<f32>(k1.z);
                a1_0 = fma(s1, b0, a1_0);
                a1_1 = fma(s1, b1, a1_1);
                a1_2 = fma(s1, b2, a1_2);
                a1_3 = fma(s1, b3, a1_3);
                let s2 = vec4<f32>(k2.z);
                a2_0 = fma(s2, b0, a2_0);
                a2_1 = fma(s2, b1, a2_1);
                a2_2 = fma(s2, b2, a2_2);
                a2_3 = fma(s2, b3, a2_3);
                let s3 = vec4<f32>(k3.z);
                a3_0 = fma(s3, b0, a3_0);
                a3_1 = fma(s3, b1, a3_1);
                a3_2 = fma(s3, b2, a3_2);
                a3_3 = fma(s3, b3, a3_3);
                let s4 = vec4<f32>(k4.z);
                a4_0 = fma(s4, b0, a4_0);
                a4_1 = fma(s4, b1, a4_1);
                a4_2 = fma(s4, b2, a4_2);
                a4_3 = fma(s4, b3, a4_3);
                let s5 = vec4<f32>(k5.z);
                a5_0 = fma(s5, b0, a5_0);
                a5_1 = fma(s5, b1, a5_1);
                a5_2 = fma(s5, b2, a5_2);
                a5_3 = fma(s5, b3, a5_3);
                let s6 = vec4<f32>(k6.z);
                a6_0 = fma(s6, b0, a6_0);
                a6_1 = fma(s6, b1, a6_1);
                a6_2 = fma(s6, b2, a6_2);
                a6_3 = fma(s6, b3, a6_3);
                let s7 = vec4<f32>(k7.z);
                a7_0 = fma(s7, b0, a7_0);
                a7_1 = fma(s7, b1, a7_1);
                a7_2 = fma(s7, b2, a7_2);
                a7_3 = fma(s7, b3, a7_3);
                let s8 = vec4<f32>(k8.z);
                a8_0 = fma(s8, b0, a8_0);
                a8_1 = fma(s8, b1, a8_1);
                a8_2 = fma(s8, b2, a8_2);
                a8_3 = fma(s8, b3, a8_3);
                let s9 = vec4<f32>(k9.z);
                a9_0 = fma(s9, b0, a9_0);
                a9_1 = fma(s9, b1, a9_1);
                a9_2 = fma(s9, b2, a9_2);
                a9_3 = fma(s9, b3, a9_3);
                let s10 = vec4<f32>(k10.z);
                a10_0 = fma(s10, b0, a10_0);
                a10_1 = fma(s10, b1, a10_1);
                a10_2 = fma(s10, b2, a10_2);
                a10_3 = fma(s10, b3, a10_3);
                let s11 = vec4<f32>(k11.z);
                a11_0 = fma(s11, b0, a11_0);
                a11_1 = fma(s11, b1, a11_1);
                a11_2 = fma(s11, b2, a11_2);
                a11_3 = fma(s11, b3, a11_3);
                let s12 = vec4<f32>(k12.z);
                a12_0 = fma(s12, b0, a12_0);
                a12_1 = fma(s12, b1, a12_1);
                a12_2 = fma(s12, b2, a12_2);
                a12_3 = fma(s12, b3, a12_3);
                let s13 = vec4<f32>(k13.z);
                a13_0 = fma(s13, b0, a13_0);
                a13_1 = fma(s13, b1, a13_1);
                a13_2 = fma(s13, b2, a13_2);
                a13_3 = fma(s13, b3, a13_3);
                let s14 = vec4<f32>(k14.z);
                a14_0 = fma(s14, b0, a14_0);
                a14_1 = fma(s14, b1, a14_1);
                a14_2 = fma(s14, b2, a14_2);
                a14_3 = fma(s14, b3, a14_3);
                let s15 = vec4<f32>(k15.z);
                a15_0 = fma(s15, b0, a15_0);
                a15_1 = fma(s15, b1, a15_1);
                a15_2 = fma(s15, b2, a15_2);
                a15_3 = fma(s15, b3, a15_3);
            }
            {
                let xc = xb + (c + 3u) * hw;
                let b0 = vec4<f32>(select(0.0, x[xc + o0], m0), select(0.0, x[xc + o1], m1), select(0.0, x[xc + o2], m2), select(0.0, x[xc + o3], m3));
                let b1 = vec4<f32>(select(0.0, x[xc + o4], m4), select(0.0, x[xc + o5], m5), select(0.0, x[xc + o6], m6), select(0.0, x[xc + o7], m7));
                let b2 = vec4<f32>(select(0.0, x[xc + o8], m8), select(0.0, x[xc + o9], m9), select(0.0, x[xc + o10], m10), select(0.0, x[xc + o11], m11));
                let b3 = vec4<f32>(select(0.0, x[xc + o12], m12), select(0.0, x[xc + o13], m13), select(0.0, x[xc + o14], m14), select(0.0, x[xc + o15], m15));
                let s0 = vec4<f32>(k0.w);
                a0_0 = fma(s0, b0, a0_0);
                a0_1 = fma(s0, b1, a0_1);
                a0_2 = fma(s0, b2, a0_2);
                a0_3 = fma(s0, b3, a0_3);
                let s1 = vec4<f32>(k1.w);
                a1_0 = fma(s1, b0, a1_0);
                a1_1 = fma(s1, b1, a1_1);
                a1_2 = fma(s1, b2, a1_2);
                a1_3 = fma(s1, b3, a1_3);
                let s2 = vec4<f32>(k2.w);
                a2_0 = fma(s2, b0, a2_0);
                a2_1 = fma(s2, b1, a2_1);
                a2_2 = fma(s2, b2, a2_2);
                a2_3 = fma(s2, b3, a2_3);
                let s3 = vec4<f32>(k3.w);
                a3_0 = fma(s3, b0, a3_0);
                a3_1 = fma(s3, b1, a3_1);
                a3_2 = fma(s3, b2, a3_2);
                a3_3 = fma(s3, b3, a3_3);
                let s4 = vec4<f32>(k4.w);
                a4_0 = fma(s4, b0, a4_0);
                a4_1 = fma(s4, b1, a4_1);
                a4_2 = fma(s4, b2, a4_2);
                a4_3 = fma(s4, b3, a4_3);
                let s5 = vec4<f32>(k5.w);
                a5_0 = fma(s5, b0, a5_0);
                a5_1 = fma(s5, b1, a5_1);
                a5_2 = fma(s5, b2, a5_2);
                a5_3 = fma(s5, b3, a5_3);
                let s6 = vec4<f32>(k6.w);
                a6_0 = fma(s6, b0, a6_0);
                a6_1 = fma(s6, b1, a6_1);
                a6_2 = fma(s6, b2, a6_2);
                a6_3 = fma(s6, b3, a6_3);
                let s7 = vec4<f32>(k7.w);
                a7_0 = fma(s7, b0, a7_0);
                a7_1 = fma(s7, b1, a7_1);
                a7_2 = fma(s7, b2, a7_2);
                a7_3 = fma(s7, b3, a7_3);
                let s8 = vec4<f32>(k8.w);
                a8_0 = fma(s8, b0, a8_0);
                a8_1 = fma(s8, b1, a8_1);
                a8_2 = fma(s8, b2, a8_2);
                a8_3 = fma(s8, b3, a8_3);
                let s9 = vec4<f32>(k9.w);
                a9_0 = fma(s9, b0, a9_0);
                a9_1 = fma(s9, b1, a9_1);
                a9_2 = fma(s9, b2, a9_2);
                a9_3 = fma(s9, b3, a9_3);
                let s10 = vec4<f32>(k10.w);
                a10_0 = fma(s10, b0, a10_0);
                a10_1 = fma(s10, b1, a10_1);
                a10_2 = fma(s10, b2, a10_2);
                a10_3 = fma(s10, b3, a10_3);
                let s11 = vec4<f32>(k11.w);
                a11_0 = fma(s11, b0, a11_0);
                a11_1 = fma(s11, b1, a11_1);
                a11_2 = fma(s11, b2, a11_2);
                a11_3 = fma(s11, b3, a11_3);
                let s12 = vec4<f32>(k12.w);
                a12_0 = fma(s12, b0, a12_0);
                a12_1 = fma(s12, b1, a12_1);
                a12_2 = fma(s12, b2, a12_2);
                a12_3 = fma(s12, b3, a12_3);
                let s13 = vec4<f32>(k13.w);
                a13_0 = fma(s13, b0, a13_0);
                a13_1 = fma(s13, b1, a13_1);
                a13_2 = fma(s13, b2, a13_2);
                a13_3 = fma(s13, b3, a13_3);
                let s14 = vec4<f32>(k14.w);
                a14_0 = fma(s14, b0, a14_0);
                a14_1 = fma(s14, b1, a14_1);
                a14_2 = fma(s14, b2, a14_2);
                a14_3 = fma(s14, b3, a14_3);
                let s15 = vec4<f32>(k15.w);
                a15_0 = fma(s15, b0, a15_0);
                a15_1 = fma(s15, b1, a15_1);
                a15_2 = fma(s15, b2, a15_2);
                a15_3 = fma(s15, b3, a15_3);
            }
        }
    }
    if (rb + 0u < n_rows) { store_rl(img, rb + 0u, q0, a0_0, a0_1, a0_2, a0_3); }
    if (rb + 1u < n_rows) { store_rl(img, rb + 1u, q0, a1_0, a1_1, a1_2, a1_3); }
    if (rb + 2u < n_rows) { store_rl(img, rb + 2u, q0, a2_0, a2_1, a2_2, a2_3); }
    if (rb + 3u < n_rows) { store_rl(img, rb + 3u, q0, a3_0, a3_1, a3_2, a3_3); }
    if (rb + 4u < n_rows) { store_rl(img, rb + 4u, q0, a4_0, a4_1, a4_2, a4_3); }
    if (rb + 5u < n_rows) { store_rl(img, rb + 5u, q0, a5_0, a5_1, a5_2, a5_3); }
    if (rb + 6u < n_rows) { store_rl(img, rb + 6u, q0, a6_0, a6_1, a6_2, a6_3); }
    if (rb + 7u < n_rows) { store_rl(img, rb + 7u, q0, a7_0, a7_1, a7_2, a7_3); }
    if (rb + 8u < n_rows) { store_rl(img, rb + 8u, q0, a8_0, a8_1, a8_2, a8_3); }
    if (rb + 9u < n_rows) { store_rl(img, rb + 9u, q0, a9_0, a9_1, a9_2, a9_3); }
    if (rb + 10u < n_rows) { store_rl(img, rb + 10u, q0, a10_0, a10_1, a10_2, a10_3); }
    if (rb + 11u < n_rows) { store_rl(img, rb + 11u, q0, a11_0, a11_1, a11_2, a11_3); }
    if (rb + 12u < n_rows) { store_rl(img, rb + 12u, q0, a12_0, a12_1, a12_2, a12_3); }
    if (rb + 13u < n_rows) { store_rl(img, rb + 13u, q0, a13_0, a13_1, a13_2, a13_3); }
    if (rb + 14u < n_rows) { store_rl(img, rb + 14u, q0, a14_0, a14_1, a14_2, a14_3); }
    if (rb + 15u < n_rows) { store_rl(img, rb + 15u, q0, a15_0, a15_1, a15_2, a15_3); }
}

fn store_rl(img: u32, row: u32, q0: u32, a0: vec4<f32>, a1: vec4<f32>, a2: vec4<f32>, a3: vec4<f32>) {
    let v = array<f32, 16>(a0.x, a0.y, a0.z, a0.w, a1.x, a1.y, a1.z, a1.w, a2.x, a2.y, a2.z, a2.w, a3.x, a3.y, a3.z, a3.w);
    let hwo = p.ho * p.wo;
    let k = p.kh;
    let kk = p.kh * p.kw;
    var n = 0u;
    var ob = 0u;
    var add = 0.0;
    if (p.mode != 2u) {
        n = min(16u, hwo - q0);
        ob = p.sy + (img * p.co_total + row) * hwo + q0;
        add = bias_of(row);
    } else {
        n = min(16u, p.h * p.w - q0);
        add = bias_of(row / kk);
    }
    for (var j = 0u; j < n; j++) {
        var oi = ob + j;
        if (p.mode == 2u) {
            let o = row / kk;
            let dy = (row % kk) / k;
            let dx = row % k;
            let q = q0 + j;
            oi = p.sy + (img * p.co_total + o) * hwo + ((q / p.w) * k + dy) * p.wo + (q % p.w) * k + dx;
        }
        var r = v[j] + add;
        if (p.accumulate != 0u) {
            r += y[oi];
        }
        y[oi] = r;
    }
}
