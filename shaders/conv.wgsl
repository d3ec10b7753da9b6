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
}

// x binding starts at x[img0, ci0]; w binding at w[co0] (conv) or w[ci0] (transposed);
// bias binding covers all of Cout; y binding starts at y[img0, co0].
@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> w: array<wtype>;
@group(0) @binding(2) var<storage, read> bias: array<btype>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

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
    let blk = wid.x * WG + li;
    let oy = blk / p.nbx;
    if (oy >= p.ho) {
        return;
    }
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
    let n = min(8u, p.wo - ox0);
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
    let q0 = (wid.x * WG + li) * 8u;
    if (q0 >= hw) {
        return;
    }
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
    let n = min(8u, hw - q0);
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
    let blk = wid.x * WG + li;
    let oy = blk / p.nbx;
    if (oy >= p.ho) {
        return;
    }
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
    let n = min(4u, p.wo - ox0);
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
    let q0 = (wid.x * WG + li) * 8u;
    if (q0 >= hw) {
        return;
    }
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
    let n = min(8u, hw - q0);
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
