// Linear layers: Y = X·Wᵀ + b (PyTorch layout, W is [out, in]) with fused epilogues
// (GELU with exact erf; residual + LayerScale `r + γ ⊙ y`). Two designs behind one launcher:
//
// * `linear_rl` (CPU adapters such as lavapipe): every invocation owns R = 16 rows and the
//   workgroup owns C = 16 output columns picked from workgroup_id alone, so every W load is at a
//   subgroup-uniform address (one scalar load + broadcast on llvmpipe), no workgroup memory, no
//   barriers. The 16×16 block is unrolled into named accumulators (arrays were slower there).
//   See shared/docs/wgpu-lavapipe.md §3.1.
// * `linear_tiled` (GPUs): a 64×64 output tile per workgroup, K staged through workgroup memory
//   in BK-wide slabs, 4×4 outputs per invocation.
//
// W is bound as raw 32-bit words so one source serves f32 and f16 weights (W_F16 selects
// unpack2x16float); accumulation is always f32. The K loop advances 4 (rl) or BK (tiled) per
// trip, so K = 4096 is 1024 trips, far under Mesa 22.3's 65,535-iteration cap.
// The unrolled body of linear_rl is regular; it is written by shaders/matmul_gen.py.

struct Params {
    m: u32,         // rows in this slice
    n: u32,         // output columns in this slice
    k: u32,
    ldo: u32,       // row stride of out / residual (all output columns)
    col0: u32,      // first output column of this slice (bias, gamma, out, residual)
    shift_x: u32,
    shift_w: u32,
    shift_b: u32,
    shift_r: u32,
    shift_g: u32,
    shift_out: u32,
    epi: u32,       // 0 none, 1 GELU, 2 residual
    flags: u32,     // bit 0: bias, bit 1: gamma
    ldx: u32,       // row stride of x
    ldw: u32,       // stride of W between output columns
    skw: u32,       // stride of W along k (1 for a Linear weight; >1 reads Vᵀ in place)
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
// The same binding seen as vec4s, for linear_rl4 (rows of x 16-byte aligned, k % 4 == 0).
@group(0) @binding(0) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> w: array<u32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read> res: array<f32>;
@group(0) @binding(4) var<storage, read> gamma: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;
@group(0) @binding(6) var<uniform> p: Params;

override W_F16: bool = false;
// linear_rl: lanes per workgroup (rows per workgroup = 16 · L).
override L: u32 = 8u;
// linear_tiled: invocations per workgroup along columns / rows, and the K slab width. The tile
// is (4·TY) × (4·TX) outputs; the slabs must fit the workgroup arrays below.
override TX: u32 = 16u;
override TY: u32 = 16u;
override BK: u32 = 16u;
const SLAB: u32 = 2048u;

fn wload(e: u32) -> f32 {
    if W_F16 {
        let pair = unpack2x16float(w[e >> 1u]);
        return select(pair.x, pair.y, (e & 1u) == 1u);
    }
    return bitcast<f32>(w[e]);
}

const SQRT1_2: f32 = 0.70710678118654752;
const TWO_OVER_SQRT_PI: f32 = 1.1283791670955126;

// Same erf as elementwise.wgsl (about 1e-7 absolute): series near 0, Numerical Recipes' erfc
// Chebyshev fit elsewhere.
fn erf_f32(v: f32) -> f32 {
    let z = abs(v);
    if z < 0.5 {
        let x2 = v * v;
        let s = 1.0 + x2 * (-1.0 / 3.0 + x2 * (1.0 / 10.0 + x2 * (-1.0 / 42.0 + x2 * (1.0 / 216.0 + x2 * (-1.0 / 1320.0)))));
        return TWO_OVER_SQRT_PI * v * s;
    }
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 + t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    return sign(v) * (1.0 - t * exp(-z * z + poly));
}

fn epilogue(row: u32, c: u32, acc: f32) {
    var y = acc;
    let col = p.col0 + c;
    if (p.flags & 1u) != 0u {
        y += bias[p.shift_b + col];
    }
    if p.epi == 1u {
        y = 0.5 * y * (1.0 + erf_f32(y * SQRT1_2));
    } else if p.epi == 2u {
        var g = 1.0;
        if (p.flags & 2u) != 0u {
            g = gamma[p.shift_g + col];
        }
        y = fma(g, y, res[p.shift_r + row * p.ldo + col]);
    }
    out[p.shift_out + row * p.ldo + col] = y;
}

fn store4(row: u32, c: u32, v: vec4<f32>) {
    if row >= p.m {
        return;
    }
    if c < p.n { epilogue(row, c, v.x); }
    if c + 1u < p.n { epilogue(row, c + 1u, v.y); }
    if c + 2u < p.n { epilogue(row, c + 2u, v.z); }
    if c + 3u < p.n { epilogue(row, c + 3u, v.w); }
}

@compute @workgroup_size(L)
fn linear_rl(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = wid.x * 16u;
    let row0 = (wid.y * L + lid.x) * 16u;
    let km1 = p.k - 1u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    // Rows and columns past the edge read the last valid one (results are discarded); k past
    // the end reads the last k and is zeroed through the mask.

    let xb0 = p.shift_x + min(row0 + 0u, mm1) * p.ldx;
    let xb1 = p.shift_x + min(row0 + 1u, mm1) * p.ldx;
    let xb2 = p.shift_x + min(row0 + 2u, mm1) * p.ldx;
    let xb3 = p.shift_x + min(row0 + 3u, mm1) * p.ldx;
    let xb4 = p.shift_x + min(row0 + 4u, mm1) * p.ldx;
    let xb5 = p.shift_x + min(row0 + 5u, mm1) * p.ldx;
    let xb6 = p.shift_x + min(row0 + 6u, mm1) * p.ldx;
    let xb7 = p.shift_x + min(row0 + 7u, mm1) * p.ldx;
    let xb8 = p.shift_x + min(row0 + 8u, mm1) * p.ldx;
    let xb9 = p.shift_x + min(row0 + 9u, mm1) * p.ldx;
    let xb10 = p.shift_x + min(row0 + 10u, mm1) * p.ldx;
    let xb11 = p.shift_x + min(row0 + 11u, mm1) * p.ldx;
    let xb12 = p.shift_x + min(row0 + 12u, mm1) * p.ldx;
    let xb13 = p.shift_x + min(row0 + 13u, mm1) * p.ldx;
    let xb14 = p.shift_x + min(row0 + 14u, mm1) * p.ldx;
    let xb15 = p.shift_x + min(row0 + 15u, mm1) * p.ldx;
    let wb0 = p.shift_w + min(col0 + 0u, nm1) * p.ldw;
    let wb1 = p.shift_w + min(col0 + 1u, nm1) * p.ldw;
    let wb2 = p.shift_w + min(col0 + 2u, nm1) * p.ldw;
    let wb3 = p.shift_w + min(col0 + 3u, nm1) * p.ldw;
    let wb4 = p.shift_w + min(col0 + 4u, nm1) * p.ldw;
    let wb5 = p.shift_w + min(col0 + 5u, nm1) * p.ldw;
    let wb6 = p.shift_w + min(col0 + 6u, nm1) * p.ldw;
    let wb7 = p.shift_w + min(col0 + 7u, nm1) * p.ldw;
    let wb8 = p.shift_w + min(col0 + 8u, nm1) * p.ldw;
    let wb9 = p.shift_w + min(col0 + 9u, nm1) * p.ldw;
    let wb10 = p.shift_w + min(col0 + 10u, nm1) * p.ldw;
    let wb11 = p.shift_w + min(col0 + 11u, nm1) * p.ldw;
    let wb12 = p.shift_w + min(col0 + 12u, nm1) * p.ldw;
    let wb13 = p.shift_w + min(col0 + 13u, nm1) * p.ldw;
    let wb14 = p.shift_w + min(col0 + 14u, nm1) * p.ldw;
    let wb15 = p.shift_w + min(col0 + 15u, nm1) * p.ldw;
    var acc0_0 = vec4<f32>(0.0); var acc0_1 = vec4<f32>(0.0); var acc0_2 = vec4<f32>(0.0); var acc0_3 = vec4<f32>(0.0);
    var acc1_0 = vec4<f32>(0.0); var acc1_1 = vec4<f32>(0.0); var acc1_2 = vec4<f32>(0.0); var acc1_3 = vec4<f32>(0.0);
    var acc2_0 = vec4<f32>(0.0); var acc2_1 = vec4<f32>(0.0); var acc2_2 = vec4<f32>(0.0); var acc2_3 = vec4<f32>(0.0);
    var acc3_0 = vec4<f32>(0.0); var acc3_1 = vec4<f32>(0.0); var acc3_2 = vec4<f32>(0.0); var acc3_3 = vec4<f32>(0.0);
    var acc4_0 = vec4<f32>(0.0); var acc4_1 = vec4<f32>(0.0); var acc4_2 = vec4<f32>(0.0); var acc4_3 = vec4<f32>(0.0);
    var acc5_0 = vec4<f32>(0.0); var acc5_1 = vec4<f32>(0.0); var acc5_2 = vec4<f32>(0.0); var acc5_3 = vec4<f32>(0.0);
    var acc6_0 = vec4<f32>(0.0); var acc6_1 = vec4<f32>(0.0); var acc6_2 = vec4<f32>(0.0); var acc6_3 = vec4<f32>(0.0);
    var acc7_0 = vec4<f32>(0.0); var acc7_1 = vec4<f32>(0.0); var acc7_2 = vec4<f32>(0.0); var acc7_3 = vec4<f32>(0.0);
    var acc8_0 = vec4<f32>(0.0); var acc8_1 = vec4<f32>(0.0); var acc8_2 = vec4<f32>(0.0); var acc8_3 = vec4<f32>(0.0);
    var acc9_0 = vec4<f32>(0.0); var acc9_1 = vec4<f32>(0.0); var acc9_2 = vec4<f32>(0.0); var acc9_3 = vec4<f32>(0.0);
    var acc10_0 = vec4<f32>(0.0); var acc10_1 = vec4<f32>(0.0); var acc10_2 = vec4<f32>(0.0); var acc10_3 = vec4<f32>(0.0);
    var acc11_0 = vec4<f32>(0.0); var acc11_1 = vec4<f32>(0.0); var acc11_2 = vec4<f32>(0.0); var acc11_3 = vec4<f32>(0.0);
    var acc12_0 = vec4<f32>(0.0); var acc12_1 = vec4<f32>(0.0); var acc12_2 = vec4<f32>(0.0); var acc12_3 = vec4<f32>(0.0);
    var acc13_0 = vec4<f32>(0.0); var acc13_1 = vec4<f32>(0.0); var acc13_2 = vec4<f32>(0.0); var acc13_3 = vec4<f32>(0.0);
    var acc14_0 = vec4<f32>(0.0); var acc14_1 = vec4<f32>(0.0); var acc14_2 = vec4<f32>(0.0); var acc14_3 = vec4<f32>(0.0);
    var acc15_0 = vec4<f32>(0.0); var acc15_1 = vec4<f32>(0.0); var acc15_2 = vec4<f32>(0.0); var acc15_3 = vec4<f32>(0.0);
    for (var k = 0u; k < p.k; k += 4u) {
        let k1 = min(k + 1u, km1);
        let k2 = min(k + 2u, km1);
        let k3 = min(k + 3u, km1);
        let kw0 = k * p.skw;
        let kw1 = k1 * p.skw;
        let kw2 = k2 * p.skw;
        let kw3 = k3 * p.skw;
        let mask = select(vec4<f32>(0.0), vec4<f32>(1.0), vec4<u32>(k, k + 1u, k + 2u, k + 3u) < vec4<u32>(p.k));
        let wk0_0 = vec4<f32>(wload(wb0 + kw0), wload(wb1 + kw0), wload(wb2 + kw0), wload(wb3 + kw0));
        let wk0_1 = vec4<f32>(wload(wb4 + kw0), wload(wb5 + kw0), wload(wb6 + kw0), wload(wb7 + kw0));
        let wk0_2 = vec4<f32>(wload(wb8 + kw0), wload(wb9 + kw0), wload(wb10 + kw0), wload(wb11 + kw0));
        let wk0_3 = vec4<f32>(wload(wb12 + kw0), wload(wb13 + kw0), wload(wb14 + kw0), wload(wb15 + kw0));
        let wk1_0 = vec4<f32>(wload(wb0 + kw1), wload(wb1 + kw1), wload(wb2 + kw1), wload(wb3 + kw1));
        let wk1_1 = vec4<f32>(wload(wb4 + kw1), wload(wb5 + kw1), wload(wb6 + kw1), wload(wb7 + kw1));
        let wk1_2 = vec4<f32>(wload(wb8 + kw1), wload(wb9 + kw1), wload(wb10 + kw1), wload(wb11 + kw1));
        let wk1_3 = vec4<f32>(wload(wb12 + kw1), wload(wb13 + kw1), wload(wb14 + kw1), wload(wb15 + kw1));
        let wk2_0 = vec4<f32>(wload(wb0 + kw2), wload(wb1 + kw2), wload(wb2 + kw2), wload(wb3 + kw2));
        let wk2_1 = vec4<f32>(wload(wb4 + kw2), wload(wb5 + kw2), wload(wb6 + kw2), wload(wb7 + kw2));
        let wk2_2 = vec4<f32>(wload(wb8 + kw2), wload(wb9 + kw2), wload(wb10 + kw2), wload(wb11 + kw2));
        let wk2_3 = vec4<f32>(wload(wb12 + kw2), wload(wb13 + kw2), wload(wb14 + kw2), wload(wb15 + kw2));
        let wk3_0 = vec4<f32>(wload(wb0 + kw3), wload(wb1 + kw3), wload(wb2 + kw3), wload(wb3 + kw3));
        let wk3_1 = vec4<f32>(wload(wb4 + kw3), wload(wb5 + kw3), wload(wb6 + kw3), wload(wb7 + kw3));
        let wk3_2 = vec4<f32>(wload(wb8 + kw3), wload(wb9 + kw3), wload(wb10 + kw3), wload(wb11 + kw3));
        let wk3_3 = vec4<f32>(wload(wb12 + kw3), wload(wb13 + kw3), wload(wb14 + kw3), wload(wb15 + kw3));
        let a0 = vec4<f32>(x[xb0 + k], x[xb0 + k1], x[xb0 + k2], x[xb0 + k3]) * mask;
        acc0_0 = fma(vec4<f32>(a0.x), wk0_0, acc0_0); acc0_1 = fma(vec4<f32>(a0.x), wk0_1, acc0_1); acc0_2 = fma(vec4<f32>(a0.x), wk0_2, acc0_2); acc0_3 = fma(vec4<f32>(a0.x), wk0_3, acc0_3);
        acc0_0 = fma(vec4<f32>(a0.y), wk1_0, acc0_0); acc0_1 = fma(vec4<f32>(a0.y), wk1_1, acc0_1); acc0_2 = fma(vec4<f32>(a0.y), wk1_2, acc0_2); acc0_3 = fma(vec4<f32>(a0.y), wk1_3, acc0_3);
        acc0_0 = fma(vec4<f32>(a0.z), wk2_0, acc0_0); acc0_1 = fma(vec4<f32>(a0.z), wk2_1, acc0_1); acc0_2 = fma(vec4<f32>(a0.z), wk2_2, acc0_2); acc0_3 = fma(vec4<f32>(a0.z), wk2_3, acc0_3);
        acc0_0 = fma(vec4<f32>(a0.w), wk3_0, acc0_0); acc0_1 = fma(vec4<f32>(a0.w), wk3_1, acc0_1); acc0_2 = fma(vec4<f32>(a0.w), wk3_2, acc0_2); acc0_3 = fma(vec4<f32>(a0.w), wk3_3, acc0_3);
        let a1 = vec4<f32>(x[xb1 + k], x[xb1 + k1], x[xb1 + k2], x[xb1 + k3]) * mask;
        acc1_0 = fma(vec4<f32>(a1.x), wk0_0, acc1_0); acc1_1 = fma(vec4<f32>(a1.x), wk0_1, acc1_1); acc1_2 = fma(vec4<f32>(a1.x), wk0_2, acc1_2); acc1_3 = fma(vec4<f32>(a1.x), wk0_3, acc1_3);
        acc1_0 = fma(vec4<f32>(a1.y), wk1_0, acc1_0); acc1_1 = fma(vec4<f32>(a1.y), wk1_1, acc1_1); acc1_2 = fma(vec4<f32>(a1.y), wk1_2, acc1_2); acc1_3 = fma(vec4<f32>(a1.y), wk1_3, acc1_3);
        acc1_0 = fma(vec4<f32>(a1.z), wk2_0, acc1_0); acc1_1 = fma(vec4<f32>(a1.z), wk2_1, acc1_1); acc1_2 = fma(vec4<f32>(a1.z), wk2_2, acc1_2); acc1_3 = fma(vec4<f32>(a1.z), wk2_3, acc1_3);
        acc1_0 = fma(vec4<f32>(a1.w), wk3_0, acc1_0); acc1_1 = fma(vec4<f32>(a1.w), wk3_1, acc1_1); acc1_2 = fma(vec4<f32>(a1.w), wk3_2, acc1_2); acc1_3 = fma(vec4<f32>(a1.w), wk3_3, acc1_3);
        let a2 = vec4<f32>(x[xb2 + k], x[xb2 + k1], x[xb2 + k2], x[xb2 + k3]) * mask;
        acc2_0 = fma(vec4<f32>(a2.x), wk0_0, acc2_0); acc2_1 = fma(vec4<f32>(a2.x), wk0_1, acc2_1); acc2_2 = fma(vec4<f32>(a2.x), wk0_2, acc2_2); acc2_3 = fma(vec4<f32>(a2.x), wk0_3, acc2_3);
        acc2_0 = fma(vec4<f32>(a2.y), wk1_0, acc2_0); acc2_1 = fma(vec4<f32>(a2.y), wk1_1, acc2_1); acc2_2 = fma(vec4<f32>(a2.y), wk1_2, acc2_2); acc2_3 = fma(vec4<f32>(a2.y), wk1_3, acc2_3);
        acc2_0 = fma(vec4<f32>(a2.z), wk2_0, acc2_0); acc2_1 = fma(vec4<f32>(a2.z), wk2_1, acc2_1); acc2_2 = fma(vec4<f32>(a2.z), wk2_2, acc2_2); acc2_3 = fma(vec4<f32>(a2.z), wk2_3, acc2_3);
        acc2_0 = fma(vec4<f32>(a2.w), wk3_0, acc2_0); acc2_1 = fma(vec4<f32>(a2.w), wk3_1, acc2_1); acc2_2 = fma(vec4<f32>(a2.w), wk3_2, acc2_2); acc2_3 = fma(vec4<f32>(a2.w), wk3_3, acc2_3);
        let a3 = vec4<f32>(x[xb3 + k], x[xb3 + k1], x[xb3 + k2], x[xb3 + k3]) * mask;
        acc3_0 = fma(vec4<f32>(a3.x), wk0_0, acc3_0); acc3_1 = fma(vec4<f32>(a3.x), wk0_1, acc3_1); acc3_2 = fma(vec4<f32>(a3.x), wk0_2, acc3_2); acc3_3 = fma(vec4<f32>(a3.x), wk0_3, acc3_3);
        acc3_0 = fma(vec4<f32>(a3.y), wk1_0, acc3_0); acc3_1 = fma(vec4<f32>(a3.y), wk1_1, acc3_1); acc3_2 = fma(vec4<f32>(a3.y), wk1_2, acc3_2); acc3_3 = fma(vec4<f32>(a3.y), wk1_3, acc3_3);
        acc3_0 = fma(vec4<f32>(a3.z), wk2_0, acc3_0); acc3_1 = fma(vec4<f32>(a3.z), wk2_1, acc3_1); acc3_2 = fma(vec4<f32>(a3.z), wk2_2, acc3_2); acc3_3 = fma(vec4<f32>(a3.z), wk2_3, acc3_3);
        acc3_0 = fma(vec4<f32>(a3.w), wk3_0, acc3_0); acc3_1 = fma(vec4<f32>(a3.w), wk3_1, acc3_1); acc3_2 = fma(vec4<f32>(a3.w), wk3_2, acc3_2); acc3_3 = fma(vec4<f32>(a3.w), wk3_3, acc3_3);
        let a4 = vec4<f32>(x[xb4 + k], x[xb4 + k1], x[xb4 + k2], x[xb4 + k3]) * mask;
        acc4_0 = fma(vec4<f32>(a4.x), wk0_0, acc4_0); acc4_1 = fma(vec4<f32>(a4.x), wk0_1, acc4_1); acc4_2 = fma(vec4<f32>(a4.x), wk0_2, acc4_2); acc4_3 = fma(vec4<f32>(a4.x), wk0_3, acc4_3);
        acc4_0 = fma(vec4<f32>(a4.y), wk1_0, acc4_0); acc4_1 = fma(vec4<f32>(a4.y), wk1_1, acc4_1); acc4_2 = fma(vec4<f32>(a4.y), wk1_2, acc4_2); acc4_3 = fma(vec4<f32>(a4.y), wk1_3, acc4_3);
        acc4_0 = fma(vec4<f32>(a4.z), wk2_0, acc4_0); acc4_1 = fma(vec4<f32>(a4.z), wk2_1, acc4_1); acc4_2 = fma(vec4<f32>(a4.z), wk2_2, acc4_2); acc4_3 = fma(vec4<f32>(a4.z), wk2_3, acc4_3);
        acc4_0 = fma(vec4<f32>(a4.w), wk3_0, acc4_0); acc4_1 = fma(vec4<f32>(a4.w), wk3_1, acc4_1); acc4_2 = fma(vec4<f32>(a4.w), wk3_2, acc4_2); acc4_3 = fma(vec4<f32>(a4.w), wk3_3, acc4_3);
        let a5 = vec4<f32>(x[xb5 + k], x[xb5 + k1], x[xb5 + k2], x[xb5 + k3]) * mask;
        acc5_0 = fma(vec4<f32>(a5.x), wk0_0, acc5_0); acc5_1 = fma(vec4<f32>(a5.x), wk0_1, acc5_1); acc5_2 = fma(vec4<f32>(a5.x), wk0_2, acc5_2); acc5_3 = fma(vec4<f32>(a5.x), wk0_3, acc5_3);
        acc5_0 = fma(vec4<f32>(a5.y), wk1_0, acc5_0); acc5_1 = fma(vec4<f32>(a5.y), wk1_1, acc5_1); acc5_2 = fma(vec4<f32>(a5.y), wk1_2, acc5_2); acc5_3 = fma(vec4<f32>(a5.y), wk1_3, acc5_3);
        acc5_0 = fma(vec4<f32>(a5.z), wk2_0, acc5_0); acc5_1 = fma(vec4<f32>(a5.z), wk2_1, acc5_1); acc5_2 = fma(vec4<f32>(a5.z), wk2_2, acc5_2); acc5_3 = fma(vec4<f32>(a5.z), wk2_3, acc5_3);
        acc5_0 = fma(vec4<f32>(a5.w), wk3_0, acc5_0); acc5_1 = fma(vec4<f32>(a5.w), wk3_1, acc5_1); acc5_2 = fma(vec4<f32>(a5.w), wk3_2, acc5_2); acc5_3 = fma(vec4<f32>(a5.w), wk3_3, acc5_3);
        let a6 = vec4<f32>(x[xb6 + k], x[xb6 + k1], x[xb6 + k2], x[xb6 + k3]) * mask;
        acc6_0 = fma(vec4<f32>(a6.x), wk0_0, acc6_0); acc6_1 = fma(vec4<f32>(a6.x), wk0_1, acc6_1); acc6_2 = fma(vec4<f32>(a6.x), wk0_2, acc6_2); acc6_3 = fma(vec4<f32>(a6.x), wk0_3, acc6_3);
        acc6_0 = fma(vec4<f32>(a6.y), wk1_0, acc6_0); acc6_1 = fma(vec4<f32>(a6.y), wk1_1, acc6_1); acc6_2 = fma(vec4<f32>(a6.y), wk1_2, acc6_2); acc6_3 = fma(vec4<f32>(a6.y), wk1_3, acc6_3);
        acc6_0 = fma(vec4<f32>(a6.z), wk2_0, acc6_0); acc6_1 = fma(vec4<f32>(a6.z), wk2_1, acc6_1); acc6_2 = fma(vec4<f32>(a6.z), wk2_2, acc6_2); acc6_3 = fma(vec4<f32>(a6.z), wk2_3, acc6_3);
        acc6_0 = fma(vec4<f32>(a6.w), wk3_0, acc6_0); acc6_1 = fma(vec4<f32>(a6.w), wk3_1, acc6_1); acc6_2 = fma(vec4<f32>(a6.w), wk3_2, acc6_2); acc6_3 = fma(vec4<f32>(a6.w), wk3_3, acc6_3);
        let a7 = vec4<f32>(x[xb7 + k], x[xb7 + k1], x[xb7 + k2], x[xb7 + k3]) * mask;
        acc7_0 = fma(vec4<f32>(a7.x), wk0_0, acc7_0); acc7_1 = fma(vec4<f32>(a7.x), wk0_1, acc7_1); acc7_2 = fma(vec4<f32>(a7.x), wk0_2, acc7_2); acc7_3 = fma(vec4<f32>(a7.x), wk0_3, acc7_3);
        acc7_0 = fma(vec4<f32>(a7.y), wk1_0, acc7_0); acc7_1 = fma(vec4<f32>(a7.y), wk1_1, acc7_1); acc7_2 = fma(vec4<f32>(a7.y), wk1_2, acc7_2); acc7_3 = fma(vec4<f32>(a7.y), wk1_3, acc7_3);
        acc7_0 = fma(vec4<f32>(a7.z), wk2_0, acc7_0); acc7_1 = fma(vec4<f32>(a7.z), wk2_1, acc7_1); acc7_2 = fma(vec4<f32>(a7.z), wk2_2, acc7_2); acc7_3 = fma(vec4<f32>(a7.z), wk2_3, acc7_3);
        acc7_0 = fma(vec4<f32>(a7.w), wk3_0, acc7_0); acc7_1 = fma(vec4<f32>(a7.w), wk3_1, acc7_1); acc7_2 = fma(vec4<f32>(a7.w), wk3_2, acc7_2); acc7_3 = fma(vec4<f32>(a7.w), wk3_3, acc7_3);
        let a8 = vec4<f32>(x[xb8 + k], x[xb8 + k1], x[xb8 + k2], x[xb8 + k3]) * mask;
        acc8_0 = fma(vec4<f32>(a8.x), wk0_0, acc8_0); acc8_1 = fma(vec4<f32>(a8.x), wk0_1, acc8_1); acc8_2 = fma(vec4<f32>(a8.x), wk0_2, acc8_2); acc8_3 = fma(vec4<f32>(a8.x), wk0_3, acc8_3);
        acc8_0 = fma(vec4<f32>(a8.y), wk1_0, acc8_0); acc8_1 = fma(vec4<f32>(a8.y), wk1_1, acc8_1); acc8_2 = fma(vec4<f32>(a8.y), wk1_2, acc8_2); acc8_3 = fma(vec4<f32>(a8.y), wk1_3, acc8_3);
        acc8_0 = fma(vec4<f32>(a8.z), wk2_0, acc8_0); acc8_1 = fma(vec4<f32>(a8.z), wk2_1, acc8_1); acc8_2 = fma(vec4<f32>(a8.z), wk2_2, acc8_2); acc8_3 = fma(vec4<f32>(a8.z), wk2_3, acc8_3);
        acc8_0 = fma(vec4<f32>(a8.w), wk3_0, acc8_0); acc8_1 = fma(vec4<f32>(a8.w), wk3_1, acc8_1); acc8_2 = fma(vec4<f32>(a8.w), wk3_2, acc8_2); acc8_3 = fma(vec4<f32>(a8.w), wk3_3, acc8_3);
        let a9 = vec4<f32>(x[xb9 + k], x[xb9 + k1], x[xb9 + k2], x[xb9 + k3]) * mask;
        acc9_0 = fma(vec4<f32>(a9.x), wk0_0, acc9_0); acc9_1 = fma(vec4<f32>(a9.x), wk0_1, acc9_1); acc9_2 = fma(vec4<f32>(a9.x), wk0_2, acc9_2); acc9_3 = fma(vec4<f32>(a9.x), wk0_3, acc9_3);
        acc9_0 = fma(vec4<f32>(a9.y), wk1_0, acc9_0); acc9_1 = fma(vec4<f32>(a9.y), wk1_1, acc9_1); acc9_2 = fma(vec4<f32>(a9.y), wk1_2, acc9_2); acc9_3 = fma(vec4<f32>(a9.y), wk1_3, acc9_3);
        acc9_0 = fma(vec4<f32>(a9.z), wk2_0, acc9_0); acc9_1 = fma(vec4<f32>(a9.z), wk2_1, acc9_1); acc9_2 = fma(vec4<f32>(a9.z), wk2_2, acc9_2); acc9_3 = fma(vec4<f32>(a9.z), wk2_3, acc9_3);
        acc9_0 = fma(vec4<f32>(a9.w), wk3_0, acc9_0); acc9_1 = fma(vec4<f32>(a9.w), wk3_1, acc9_1); acc9_2 = fma(vec4<f32>(a9.w), wk3_2, acc9_2); acc9_3 = fma(vec4<f32>(a9.w), wk3_3, acc9_3);
        let a10 = vec4<f32>(x[xb10 + k], x[xb10 + k1], x[xb10 + k2], x[xb10 + k3]) * mask;
        acc10_0 = fma(vec4<f32>(a10.x), wk0_0, acc10_0); acc10_1 = fma(vec4<f32>(a10.x), wk0_1, acc10_1); acc10_2 = fma(vec4<f32>(a10.x), wk0_2, acc10_2); acc10_3 = fma(vec4<f32>(a10.x), wk0_3, acc10_3);
        acc10_0 = fma(vec4<f32>(a10.y), wk1_0, acc10_0); acc10_1 = fma(vec4<f32>(a10.y), wk1_1, acc10_1); acc10_2 = fma(vec4<f32>(a10.y), wk1_2, acc10_2); acc10_3 = fma(vec4<f32>(a10.y), wk1_3, acc10_3);
        acc10_0 = fma(vec4<f32>(a10.z), wk2_0, acc10_0); acc10_1 = fma(vec4<f32>(a10.z), wk2_1, acc10_1); acc10_2 = fma(vec4<f32>(a10.z), wk2_2, acc10_2); acc10_3 = fma(vec4<f32>(a10.z), wk2_3, acc10_3);
        acc10_0 = fma(vec4<f32>(a10.w), wk3_0, acc10_0); acc10_1 = fma(vec4<f32>(a10.w), wk3_1, acc10_1); acc10_2 = fma(vec4<f32>(a10.w), wk3_2, acc10_2); acc10_3 = fma(vec4<f32>(a10.w), wk3_3, acc10_3);
        let a11 = vec4<f32>(x[xb11 + k], x[xb11 + k1], x[xb11 + k2], x[xb11 + k3]) * mask;
        acc11_0 = fma(vec4<f32>(a11.x), wk0_0, acc11_0); acc11_1 = fma(vec4<f32>(a11.x), wk0_1, acc11_1); acc11_2 = fma(vec4<f32>(a11.x), wk0_2, acc11_2); acc11_3 = fma(vec4<f32>(a11.x), wk0_3, acc11_3);
        acc11_0 = fma(vec4<f32>(a11.y), wk1_0, acc11_0); acc11_1 = fma(vec4<f32>(a11.y), wk1_1, acc11_1); acc11_2 = fma(vec4<f32>(a11.y), wk1_2, acc11_2); acc11_3 = fma(vec4<f32>(a11.y), wk1_3, acc11_3);
        acc11_0 = fma(vec4<f32>(a11.z), wk2_0, acc11_0); acc11_1 = fma(vec4<f32>(a11.z), wk2_1, acc11_1); acc11_2 = fma(vec4<f32>(a11.z), wk2_2, acc11_2); acc11_3 = fma(vec4<f32>(a11.z), wk2_3, acc11_3);
        acc11_0 = fma(vec4<f32>(a11.w), wk3_0, acc11_0); acc11_1 = fma(vec4<f32>(a11.w), wk3_1, acc11_1); acc11_2 = fma(vec4<f32>(a11.w), wk3_2, acc11_2); acc11_3 = fma(vec4<f32>(a11.w), wk3_3, acc11_3);
        let a12 = vec4<f32>(x[xb12 + k], x[xb12 + k1], x[xb12 + k2], x[xb12 + k3]) * mask;
        acc12_0 = fma(vec4<f32>(a12.x), wk0_0, acc12_0); acc12_1 = fma(vec4<f32>(a12.x), wk0_1, acc12_1); acc12_2 = fma(vec4<f32>(a12.x), wk0_2, acc12_2); acc12_3 = fma(vec4<f32>(a12.x), wk0_3, acc12_3);
        acc12_0 = fma(vec4<f32>(a12.y), wk1_0, acc12_0); acc12_1 = fma(vec4<f32>(a12.y), wk1_1, acc12_1); acc12_2 = fma(vec4<f32>(a12.y), wk1_2, acc12_2); acc12_3 = fma(vec4<f32>(a12.y), wk1_3, acc12_3);
        acc12_0 = fma(vec4<f32>(a12.z), wk2_0, acc12_0); acc12_1 = fma(vec4<f32>(a12.z), wk2_1, acc12_1); acc12_2 = fma(vec4<f32>(a12.z), wk2_2, acc12_2); acc12_3 = fma(vec4<f32>(a12.z), wk2_3, acc12_3);
        acc12_0 = fma(vec4<f32>(a12.w), wk3_0, acc12_0); acc12_1 = fma(vec4<f32>(a12.w), wk3_1, acc12_1); acc12_2 = fma(vec4<f32>(a12.w), wk3_2, acc12_2); acc12_3 = fma(vec4<f32>(a12.w), wk3_3, acc12_3);
        let a13 = vec4<f32>(x[xb13 + k], x[xb13 + k1], x[xb13 + k2], x[xb13 + k3]) * mask;
        acc13_0 = fma(vec4<f32>(a13.x), wk0_0, acc13_0); acc13_1 = fma(vec4<f32>(a13.x), wk0_1, acc13_1); acc13_2 = fma(vec4<f32>(a13.x), wk0_2, acc13_2); acc13_3 = fma(vec4<f32>(a13.x), wk0_3, acc13_3);
        acc13_0 = fma(vec4<f32>(a13.y), wk1_0, acc13_0); acc13_1 = fma(vec4<f32>(a13.y), wk1_1, acc13_1); acc13_2 = fma(vec4<f32>(a13.y), wk1_2, acc13_2); acc13_3 = fma(vec4<f32>(a13.y), wk1_3, acc13_3);
        acc13_0 = fma(vec4<f32>(a13.z), wk2_0, acc13_0); acc13_1 = fma(vec4<f32>(a13.z), wk2_1, acc13_1); acc13_2 = fma(vec4<f32>(a13.z), wk2_2, acc13_2); acc13_3 = fma(vec4<f32>(a13.z), wk2_3, acc13_3);
        acc13_0 = fma(vec4<f32>(a13.w), wk3_0, acc13_0); acc13_1 = fma(vec4<f32>(a13.w), wk3_1, acc13_1); acc13_2 = fma(vec4<f32>(a13.w), wk3_2, acc13_2); acc13_3 = fma(vec4<f32>(a13.w), wk3_3, acc13_3);
        let a14 = vec4<f32>(x[xb14 + k], x[xb14 + k1], x[xb14 + k2], x[xb14 + k3]) * mask;
        acc14_0 = fma(vec4<f32>(a14.x), wk0_0, acc14_0); acc14_1 = fma(vec4<f32>(a14.x), wk0_1, acc14_1); acc14_2 = fma(vec4<f32>(a14.x), wk0_2, acc14_2); acc14_3 = fma(vec4<f32>(a14.x), wk0_3, acc14_3);
        acc14_0 = fma(vec4<f32>(a14.y), wk1_0, acc14_0); acc14_1 = fma(vec4<f32>(a14.y), wk1_1, acc14_1); acc14_2 = fma(vec4<f32>(a14.y), wk1_2, acc14_2); acc14_3 = fma(vec4<f32>(a14.y), wk1_3, acc14_3);
        acc14_0 = fma(vec4<f32>(a14.z), wk2_0, acc14_0); acc14_1 = fma(vec4<f32>(a14.z), wk2_1, acc14_1); acc14_2 = fma(vec4<f32>(a14.z), wk2_2, acc14_2); acc14_3 = fma(vec4<f32>(a14.z), wk2_3, acc14_3);
        acc14_0 = fma(vec4<f32>(a14.w), wk3_0, acc14_0); acc14_1 = fma(vec4<f32>(a14.w), wk3_1, acc14_1); acc14_2 = fma(vec4<f32>(a14.w), wk3_2, acc14_2); acc14_3 = fma(vec4<f32>(a14.w), wk3_3, acc14_3);
        let a15 = vec4<f32>(x[xb15 + k], x[xb15 + k1], x[xb15 + k2], x[xb15 + k3]) * mask;
        acc15_0 = fma(vec4<f32>(a15.x), wk0_0, acc15_0); acc15_1 = fma(vec4<f32>(a15.x), wk0_1, acc15_1); acc15_2 = fma(vec4<f32>(a15.x), wk0_2, acc15_2); acc15_3 = fma(vec4<f32>(a15.x), wk0_3, acc15_3);
        acc15_0 = fma(vec4<f32>(a15.y), wk1_0, acc15_0); acc15_1 = fma(vec4<f32>(a15.y), wk1_1, acc15_1); acc15_2 = fma(vec4<f32>(a15.y), wk1_2, acc15_2); acc15_3 = fma(vec4<f32>(a15.y), wk1_3, acc15_3);
        acc15_0 = fma(vec4<f32>(a15.z), wk2_0, acc15_0); acc15_1 = fma(vec4<f32>(a15.z), wk2_1, acc15_1); acc15_2 = fma(vec4<f32>(a15.z), wk2_2, acc15_2); acc15_3 = fma(vec4<f32>(a15.z), wk2_3, acc15_3);
        acc15_0 = fma(vec4<f32>(a15.w), wk3_0, acc15_0); acc15_1 = fma(vec4<f32>(a15.w), wk3_1, acc15_1); acc15_2 = fma(vec4<f32>(a15.w), wk3_2, acc15_2); acc15_3 = fma(vec4<f32>(a15.w), wk3_3, acc15_3);
    }
    store4(row0 + 0u, col0 + 0u, acc0_0); store4(row0 + 0u, col0 + 4u, acc0_1); store4(row0 + 0u, col0 + 8u, acc0_2); store4(row0 + 0u, col0 + 12u, acc0_3);
    store4(row0 + 1u, col0 + 0u, acc1_0); store4(row0 + 1u, col0 + 4u, acc1_1); store4(row0 + 1u, col0 + 8u, acc1_2); store4(row0 + 1u, col0 + 12u, acc1_3);
    store4(row0 + 2u, col0 + 0u, acc2_0); store4(row0 + 2u, col0 + 4u, acc2_1); store4(row0 + 2u, col0 + 8u, acc2_2); store4(row0 + 2u, col0 + 12u, acc2_3);
    store4(row0 + 3u, col0 + 0u, acc3_0); store4(row0 + 3u, col0 + 4u, acc3_1); store4(row0 + 3u, col0 + 8u, acc3_2); store4(row0 + 3u, col0 + 12u, acc3_3);
    store4(row0 + 4u, col0 + 0u, acc4_0); store4(row0 + 4u, col0 + 4u, acc4_1); store4(row0 + 4u, col0 + 8u, acc4_2); store4(row0 + 4u, col0 + 12u, acc4_3);
    store4(row0 + 5u, col0 + 0u, acc5_0); store4(row0 + 5u, col0 + 4u, acc5_1); store4(row0 + 5u, col0 + 8u, acc5_2); store4(row0 + 5u, col0 + 12u, acc5_3);
    store4(row0 + 6u, col0 + 0u, acc6_0); store4(row0 + 6u, col0 + 4u, acc6_1); store4(row0 + 6u, col0 + 8u, acc6_2); store4(row0 + 6u, col0 + 12u, acc6_3);
    store4(row0 + 7u, col0 + 0u, acc7_0); store4(row0 + 7u, col0 + 4u, acc7_1); store4(row0 + 7u, col0 + 8u, acc7_2); store4(row0 + 7u, col0 + 12u, acc7_3);
    store4(row0 + 8u, col0 + 0u, acc8_0); store4(row0 + 8u, col0 + 4u, acc8_1); store4(row0 + 8u, col0 + 8u, acc8_2); store4(row0 + 8u, col0 + 12u, acc8_3);
    store4(row0 + 9u, col0 + 0u, acc9_0); store4(row0 + 9u, col0 + 4u, acc9_1); store4(row0 + 9u, col0 + 8u, acc9_2); store4(row0 + 9u, col0 + 12u, acc9_3);
    store4(row0 + 10u, col0 + 0u, acc10_0); store4(row0 + 10u, col0 + 4u, acc10_1); store4(row0 + 10u, col0 + 8u, acc10_2); store4(row0 + 10u, col0 + 12u, acc10_3);
    store4(row0 + 11u, col0 + 0u, acc11_0); store4(row0 + 11u, col0 + 4u, acc11_1); store4(row0 + 11u, col0 + 8u, acc11_2); store4(row0 + 11u, col0 + 12u, acc11_3);
    store4(row0 + 12u, col0 + 0u, acc12_0); store4(row0 + 12u, col0 + 4u, acc12_1); store4(row0 + 12u, col0 + 8u, acc12_2); store4(row0 + 12u, col0 + 12u, acc12_3);
    store4(row0 + 13u, col0 + 0u, acc13_0); store4(row0 + 13u, col0 + 4u, acc13_1); store4(row0 + 13u, col0 + 8u, acc13_2); store4(row0 + 13u, col0 + 12u, acc13_3);
    store4(row0 + 14u, col0 + 0u, acc14_0); store4(row0 + 14u, col0 + 4u, acc14_1); store4(row0 + 14u, col0 + 8u, acc14_2); store4(row0 + 14u, col0 + 12u, acc14_3);
    store4(row0 + 15u, col0 + 0u, acc15_0); store4(row0 + 15u, col0 + 4u, acc15_1); store4(row0 + 15u, col0 + 8u, acc15_2); store4(row0 + 15u, col0 + 12u, acc15_3);
}

@compute @workgroup_size(L)
fn linear_rl4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = wid.x * 16u;
    let row0 = (wid.y * L + lid.x) * 16u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let ldx4 = p.ldx / 4u;
    let sx4 = p.shift_x / 4u;
    let xq0 = sx4 + min(row0 + 0u, mm1) * ldx4;
    let xq1 = sx4 + min(row0 + 1u, mm1) * ldx4;
    let xq2 = sx4 + min(row0 + 2u, mm1) * ldx4;
    let xq3 = sx4 + min(row0 + 3u, mm1) * ldx4;
    let xq4 = sx4 + min(row0 + 4u, mm1) * ldx4;
    let xq5 = sx4 + min(row0 + 5u, mm1) * ldx4;
    let xq6 = sx4 + min(row0 + 6u, mm1) * ldx4;
    let xq7 = sx4 + min(row0 + 7u, mm1) * ldx4;
    let xq8 = sx4 + min(row0 + 8u, mm1) * ldx4;
    let xq9 = sx4 + min(row0 + 9u, mm1) * ldx4;
    let xq10 = sx4 + min(row0 + 10u, mm1) * ldx4;
    let xq11 = sx4 + min(row0 + 11u, mm1) * ldx4;
    let xq12 = sx4 + min(row0 + 12u, mm1) * ldx4;
    let xq13 = sx4 + min(row0 + 13u, mm1) * ldx4;
    let xq14 = sx4 + min(row0 + 14u, mm1) * ldx4;
    let xq15 = sx4 + min(row0 + 15u, mm1) * ldx4;
    let wb0 = p.shift_w + min(col0 + 0u, nm1) * p.ldw;
    let wb1 = p.shift_w + min(col0 + 1u, nm1) * p.ldw;
    let wb2 = p.shift_w + min(col0 + 2u, nm1) * p.ldw;
    let wb3 = p.shift_w + min(col0 + 3u, nm1) * p.ldw;
    let wb4 = p.shift_w + min(col0 + 4u, nm1) * p.ldw;
    let wb5 = p.shift_w + min(col0 + 5u, nm1) * p.ldw;
    let wb6 = p.shift_w + min(col0 + 6u, nm1) * p.ldw;
    let wb7 = p.shift_w + min(col0 + 7u, nm1) * p.ldw;
    let wb8 = p.shift_w + min(col0 + 8u, nm1) * p.ldw;
    let wb9 = p.shift_w + min(col0 + 9u, nm1) * p.ldw;
    let wb10 = p.shift_w + min(col0 + 10u, nm1) * p.ldw;
    let wb11 = p.shift_w + min(col0 + 11u, nm1) * p.ldw;
    let wb12 = p.shift_w + min(col0 + 12u, nm1) * p.ldw;
    let wb13 = p.shift_w + min(col0 + 13u, nm1) * p.ldw;
    let wb14 = p.shift_w + min(col0 + 14u, nm1) * p.ldw;
    let wb15 = p.shift_w + min(col0 + 15u, nm1) * p.ldw;
    var acc0_0 = vec4<f32>(0.0); var acc0_1 = vec4<f32>(0.0); var acc0_2 = vec4<f32>(0.0); var acc0_3 = vec4<f32>(0.0);
    var acc1_0 = vec4<f32>(0.0); var acc1_1 = vec4<f32>(0.0); var acc1_2 = vec4<f32>(0.0); var acc1_3 = vec4<f32>(0.0);
    var acc2_0 = vec4<f32>(0.0); var acc2_1 = vec4<f32>(0.0); var acc2_2 = vec4<f32>(0.0); var acc2_3 = vec4<f32>(0.0);
    var acc3_0 = vec4<f32>(0.0); var acc3_1 = vec4<f32>(0.0); var acc3_2 = vec4<f32>(0.0); var acc3_3 = vec4<f32>(0.0);
    var acc4_0 = vec4<f32>(0.0); var acc4_1 = vec4<f32>(0.0); var acc4_2 = vec4<f32>(0.0); var acc4_3 = vec4<f32>(0.0);
    var acc5_0 = vec4<f32>(0.0); var acc5_1 = vec4<f32>(0.0); var acc5_2 = vec4<f32>(0.0); var acc5_3 = vec4<f32>(0.0);
    var acc6_0 = vec4<f32>(0.0); var acc6_1 = vec4<f32>(0.0); var acc6_2 = vec4<f32>(0.0); var acc6_3 = vec4<f32>(0.0);
    var acc7_0 = vec4<f32>(0.0); var acc7_1 = vec4<f32>(0.0); var acc7_2 = vec4<f32>(0.0); var acc7_3 = vec4<f32>(0.0);
    var acc8_0 = vec4<f32>(0.0); var acc8_1 = vec4<f32>(0.0); var acc8_2 = vec4<f32>(0.0); var acc8_3 = vec4<f32>(0.0);
    var acc9_0 = vec4<f32>(0.0); var acc9_1 = vec4<f32>(0.0); var acc9_2 = vec4<f32>(0.0); var acc9_3 = vec4<f32>(0.0);
    var acc10_0 = vec4<f32>(0.0); var acc10_1 = vec4<f32>(0.0); var acc10_2 = vec4<f32>(0.0); var acc10_3 = vec4<f32>(0.0);
    var acc11_0 = vec4<f32>(0.0); var acc11_1 = vec4<f32>(0.0); var acc11_2 = vec4<f32>(0.0); var acc11_3 = vec4<f32>(0.0);
    var acc12_0 = vec4<f32>(0.0); var acc12_1 = vec4<f32>(0.0); var acc12_2 = vec4<f32>(0.0); var acc12_3 = vec4<f32>(0.0);
    var acc13_0 = vec4<f32>(0.0); var acc13_1 = vec4<f32>(0.0); var acc13_2 = vec4<f32>(0.0); var acc13_3 = vec4<f32>(0.0);
    var acc14_0 = vec4<f32>(0.0); var acc14_1 = vec4<f32>(0.0); var acc14_2 = vec4<f32>(0.0); var acc14_3 = vec4<f32>(0.0);
    var acc15_0 = vec4<f32>(0.0); var acc15_1 = vec4<f32>(0.0); var acc15_2 = vec4<f32>(0.0); var acc15_3 = vec4<f32>(0.0);
    for (var k = 0u; k < p.k; k += 4u) {
        let kq = k / 4u;
        let kw0 = k * p.skw;
        let kw1 = kw0 + p.skw;
        let kw2 = kw1 + p.skw;
        let kw3 = kw2 + p.skw;
        let wk0_0 = vec4<f32>(wload(wb0 + kw0), wload(wb1 + kw0), wload(wb2 + kw0), wload(wb3 + kw0));
        let wk0_1 = vec4<f32>(wload(wb4 + kw0), wload(wb5 + kw0), wload(wb6 + kw0), wload(wb7 + kw0));
        let wk0_2 = vec4<f32>(wload(wb8 + kw0), wload(wb9 + kw0), wload(wb10 + kw0), wload(wb11 + kw0));
        let wk0_3 = vec4<f32>(wload(wb12 + kw0), wload(wb13 + kw0), wload(wb14 + kw0), wload(wb15 + kw0));
        let wk1_0 = vec4<f32>(wload(wb0 + kw1), wload(wb1 + kw1), wload(wb2 + kw1), wload(wb3 + kw1));
        let wk1_1 = vec4<f32>(wload(wb4 + kw1), wload(wb5 + kw1), wload(wb6 + kw1), wload(wb7 + kw1));
        let wk1_2 = vec4<f32>(wload(wb8 + kw1), wload(wb9 + kw1), wload(wb10 + kw1), wload(wb11 + kw1));
        let wk1_3 = vec4<f32>(wload(wb12 + kw1), wload(wb13 + kw1), wload(wb14 + kw1), wload(wb15 + kw1));
        let wk2_0 = vec4<f32>(wload(wb0 + kw2), wload(wb1 + kw2), wload(wb2 + kw2), wload(wb3 + kw2));
        let wk2_1 = vec4<f32>(wload(wb4 + kw2), wload(wb5 + kw2), wload(wb6 + kw2), wload(wb7 + kw2));
        let wk2_2 = vec4<f32>(wload(wb8 + kw2), wload(wb9 + kw2), wload(wb10 + kw2), wload(wb11 + kw2));
        let wk2_3 = vec4<f32>(wload(wb12 + kw2), wload(wb13 + kw2), wload(wb14 + kw2), wload(wb15 + kw2));
        let wk3_0 = vec4<f32>(wload(wb0 + kw3), wload(wb1 + kw3), wload(wb2 + kw3), wload(wb3 + kw3));
        let wk3_1 = vec4<f32>(wload(wb4 + kw3), wload(wb5 + kw3), wload(wb6 + kw3), wload(wb7 + kw3));
        let wk3_2 = vec4<f32>(wload(wb8 + kw3), wload(wb9 + kw3), wload(wb10 + kw3), wload(wb11 + kw3));
        let wk3_3 = vec4<f32>(wload(wb12 + kw3), wload(wb13 + kw3), wload(wb14 + kw3), wload(wb15 + kw3));
        let a0 = x4[xq0 + kq];
        acc0_0 = fma(vec4<f32>(a0.x), wk0_0, acc0_0); acc0_1 = fma(vec4<f32>(a0.x), wk0_1, acc0_1); acc0_2 = fma(vec4<f32>(a0.x), wk0_2, acc0_2); acc0_3 = fma(vec4<f32>(a0.x), wk0_3, acc0_3);
        acc0_0 = fma(vec4<f32>(a0.y), wk1_0, acc0_0); acc0_1 = fma(vec4<f32>(a0.y), wk1_1, acc0_1); acc0_2 = fma(vec4<f32>(a0.y), wk1_2, acc0_2); acc0_3 = fma(vec4<f32>(a0.y), wk1_3, acc0_3);
        acc0_0 = fma(vec4<f32>(a0.z), wk2_0, acc0_0); acc0_1 = fma(vec4<f32>(a0.z), wk2_1, acc0_1); acc0_2 = fma(vec4<f32>(a0.z), wk2_2, acc0_2); acc0_3 = fma(vec4<f32>(a0.z), wk2_3, acc0_3);
        acc0_0 = fma(vec4<f32>(a0.w), wk3_0, acc0_0); acc0_1 = fma(vec4<f32>(a0.w), wk3_1, acc0_1); acc0_2 = fma(vec4<f32>(a0.w), wk3_2, acc0_2); acc0_3 = fma(vec4<f32>(a0.w), wk3_3, acc0_3);
        let a1 = x4[xq1 + kq];
        acc1_0 = fma(vec4<f32>(a1.x), wk0_0, acc1_0); acc1_1 = fma(vec4<f32>(a1.x), wk0_1, acc1_1); acc1_2 = fma(vec4<f32>(a1.x), wk0_2, acc1_2); acc1_3 = fma(vec4<f32>(a1.x), wk0_3, acc1_3);
        acc1_0 = fma(vec4<f32>(a1.y), wk1_0, acc1_0); acc1_1 = fma(vec4<f32>(a1.y), wk1_1, acc1_1); acc1_2 = fma(vec4<f32>(a1.y), wk1_2, acc1_2); acc1_3 = fma(vec4<f32>(a1.y), wk1_3, acc1_3);
        acc1_0 = fma(vec4<f32>(a1.z), wk2_0, acc1_0); acc1_1 = fma(vec4<f32>(a1.z), wk2_1, acc1_1); acc1_2 = fma(vec4<f32>(a1.z), wk2_2, acc1_2); acc1_3 = fma(vec4<f32>(a1.z), wk2_3, acc1_3);
        acc1_0 = fma(vec4<f32>(a1.w), wk3_0, acc1_0); acc1_1 = fma(vec4<f32>(a1.w), wk3_1, acc1_1); acc1_2 = fma(vec4<f32>(a1.w), wk3_2, acc1_2); acc1_3 = fma(vec4<f32>(a1.w), wk3_3, acc1_3);
        let a2 = x4[xq2 + kq];
        acc2_0 = fma(vec4<f32>(a2.x), wk0_0, acc2_0); acc2_1 = fma(vec4<f32>(a2.x), wk0_1, acc2_1); acc2_2 = fma(vec4<f32>(a2.x), wk0_2, acc2_2); acc2_3 = fma(vec4<f32>(a2.x), wk0_3, acc2_3);
        acc2_0 = fma(vec4<f32>(a2.y), wk1_0, acc2_0); acc2_1 = fma(vec4<f32>(a2.y), wk1_1, acc2_1); acc2_2 = fma(vec4<f32>(a2.y), wk1_2, acc2_2); acc2_3 = fma(vec4<f32>(a2.y), wk1_3, acc2_3);
        acc2_0 = fma(vec4<f32>(a2.z), wk2_0, acc2_0); acc2_1 = fma(vec4<f32>(a2.z), wk2_1, acc2_1); acc2_2 = fma(vec4<f32>(a2.z), wk2_2, acc2_2); acc2_3 = fma(vec4<f32>(a2.z), wk2_3, acc2_3);
        acc2_0 = fma(vec4<f32>(a2.w), wk3_0, acc2_0); acc2_1 = fma(vec4<f32>(a2.w), wk3_1, acc2_1); acc2_2 = fma(vec4<f32>(a2.w), wk3_2, acc2_2); acc2_3 = fma(vec4<f32>(a2.w), wk3_3, acc2_3);
        let a3 = x4[xq3 + kq];
        acc3_0 = fma(vec4<f32>(a3.x), wk0_0, acc3_0); acc3_1 = fma(vec4<f32>(a3.x), wk0_1, acc3_1); acc3_2 = fma(vec4<f32>(a3.x), wk0_2, acc3_2); acc3_3 = fma(vec4<f32>(a3.x), wk0_3, acc3_3);
        acc3_0 = fma(vec4<f32>(a3.y), wk1_0, acc3_0); acc3_1 = fma(vec4<f32>(a3.y), wk1_1, acc3_1); acc3_2 = fma(vec4<f32>(a3.y), wk1_2, acc3_2); acc3_3 = fma(vec4<f32>(a3.y), wk1_3, acc3_3);
        acc3_0 = fma(vec4<f32>(a3.z), wk2_0, acc3_0); acc3_1 = fma(vec4<f32>(a3.z), wk2_1, acc3_1); acc3_2 = fma(vec4<f32>(a3.z), wk2_2, acc3_2); acc3_3 = fma(vec4<f32>(a3.z), wk2_3, acc3_3);
        acc3_0 = fma(vec4<f32>(a3.w), wk3_0, acc3_0); acc3_1 = fma(vec4<f32>(a3.w), wk3_1, acc3_1); acc3_2 = fma(vec4<f32>(a3.w), wk3_2, acc3_2); acc3_3 = fma(vec4<f32>(a3.w), wk3_3, acc3_3);
        let a4 = x4[xq4 + kq];
        acc4_0 = fma(vec4<f32>(a4.x), wk0_0, acc4_0); acc4_1 = fma(vec4<f32>(a4.x), wk0_1, acc4_1); acc4_2 = fma(vec4<f32>(a4.x), wk0_2, acc4_2); acc4_3 = fma(vec4<f32>(a4.x), wk0_3, acc4_3);
        acc4_0 = fma(vec4<f32>(a4.y), wk1_0, acc4_0); acc4_1 = fma(vec4<f32>(a4.y), wk1_1, acc4_1); acc4_2 = fma(vec4<f32>(a4.y), wk1_2, acc4_2); acc4_3 = fma(vec4<f32>(a4.y), wk1_3, acc4_3);
        acc4_0 = fma(vec4<f32>(a4.z), wk2_0, acc4_0); acc4_1 = fma(vec4<f32>(a4.z), wk2_1, acc4_1); acc4_2 = fma(vec4<f32>(a4.z), wk2_2, acc4_2); acc4_3 = fma(vec4<f32>(a4.z), wk2_3, acc4_3);
        acc4_0 = fma(vec4<f32>(a4.w), wk3_0, acc4_0); acc4_1 = fma(vec4<f32>(a4.w), wk3_1, acc4_1); acc4_2 = fma(vec4<f32>(a4.w), wk3_2, acc4_2); acc4_3 = fma(vec4<f32>(a4.w), wk3_3, acc4_3);
        let a5 = x4[xq5 + kq];
        acc5_0 = fma(vec4<f32>(a5.x), wk0_0, acc5_0); acc5_1 = fma(vec4<f32>(a5.x), wk0_1, acc5_1); acc5_2 = fma(vec4<f32>(a5.x), wk0_2, acc5_2); acc5_3 = fma(vec4<f32>(a5.x), wk0_3, acc5_3);
        acc5_0 = fma(vec4<f32>(a5.y), wk1_0, acc5_0); acc5_1 = fma(vec4<f32>(a5.y), wk1_1, acc5_1); acc5_2 = fma(vec4<f32>(a5.y), wk1_2, acc5_2); acc5_3 = fma(vec4<f32>(a5.y), wk1_3, acc5_3);
        acc5_0 = fma(vec4<f32>(a5.z), wk2_0, acc5_0); acc5_1 = fma(vec4<f32>(a5.z), wk2_1, acc5_1); acc5_2 = fma(vec4<f32>(a5.z), wk2_2, acc5_2); acc5_3 = fma(vec4<f32>(a5.z), wk2_3, acc5_3);
        acc5_0 = fma(vec4<f32>(a5.w), wk3_0, acc5_0); acc5_1 = fma(vec4<f32>(a5.w), wk3_1, acc5_1); acc5_2 = fma(vec4<f32>(a5.w), wk3_2, acc5_2); acc5_3 = fma(vec4<f32>(a5.w), wk3_3, acc5_3);
        let a6 = x4[xq6 + kq];
        acc6_0 = fma(vec4<f32>(a6.x), wk0_0, acc6_0); acc6_1 = fma(vec4<f32>(a6.x), wk0_1, acc6_1); acc6_2 = fma(vec4<f32>(a6.x), wk0_2, acc6_2); acc6_3 = fma(vec4<f32>(a6.x), wk0_3, acc6_3);
        acc6_0 = fma(vec4<f32>(a6.y), wk1_0, acc6_0); acc6_1 = fma(vec4<f32>(a6.y), wk1_1, acc6_1); acc6_2 = fma(vec4<f32>(a6.y), wk1_2, acc6_2); acc6_3 = fma(vec4<f32>(a6.y), wk1_3, acc6_3);
        acc6_0 = fma(vec4<f32>(a6.z), wk2_0, acc6_0); acc6_1 = fma(vec4<f32>(a6.z), wk2_1, acc6_1); acc6_2 = fma(vec4<f32>(a6.z), wk2_2, acc6_2); acc6_3 = fma(vec4<f32>(a6.z), wk2_3, acc6_3);
        acc6_0 = fma(vec4<f32>(a6.w), wk3_0, acc6_0); acc6_1 = fma(vec4<f32>(a6.w), wk3_1, acc6_1); acc6_2 = fma(vec4<f32>(a6.w), wk3_2, acc6_2); acc6_3 = fma(vec4<f32>(a6.w), wk3_3, acc6_3);
        let a7 = x4[xq7 + kq];
        acc7_0 = fma(vec4<f32>(a7.x), wk0_0, acc7_0); acc7_1 = fma(vec4<f32>(a7.x), wk0_1, acc7_1); acc7_2 = fma(vec4<f32>(a7.x), wk0_2, acc7_2); acc7_3 = fma(vec4<f32>(a7.x), wk0_3, acc7_3);
        acc7_0 = fma(vec4<f32>(a7.y), wk1_0, acc7_0); acc7_1 = fma(vec4<f32>(a7.y), wk1_1, acc7_1); acc7_2 = fma(vec4<f32>(a7.y), wk1_2, acc7_2); acc7_3 = fma(vec4<f32>(a7.y), wk1_3, acc7_3);
        acc7_0 = fma(vec4<f32>(a7.z), wk2_0, acc7_0); acc7_1 = fma(vec4<f32>(a7.z), wk2_1, acc7_1); acc7_2 = fma(vec4<f32>(a7.z), wk2_2, acc7_2); acc7_3 = fma(vec4<f32>(a7.z), wk2_3, acc7_3);
        acc7_0 = fma(vec4<f32>(a7.w), wk3_0, acc7_0); acc7_1 = fma(vec4<f32>(a7.w), wk3_1, acc7_1); acc7_2 = fma(vec4<f32>(a7.w), wk3_2, acc7_2); acc7_3 = fma(vec4<f32>(a7.w), wk3_3, acc7_3);
        let a8 = x4[xq8 + kq];
        acc8_0 = fma(vec4<f32>(a8.x), wk0_0, acc8_0); acc8_1 = fma(vec4<f32>(a8.x), wk0_1, acc8_1); acc8_2 = fma(vec4<f32>(a8.x), wk0_2, acc8_2); acc8_3 = fma(vec4<f32>(a8.x), wk0_3, acc8_3);
        acc8_0 = fma(vec4<f32>(a8.y), wk1_0, acc8_0); acc8_1 = fma(vec4<f32>(a8.y), wk1_1, acc8_1); acc8_2 = fma(vec4<f32>(a8.y), wk1_2, acc8_2); acc8_3 = fma(vec4<f32>(a8.y), wk1_3, acc8_3);
        acc8_0 = fma(vec4<f32>(a8.z), wk2_0, acc8_0); acc8_1 = fma(vec4<f32>(a8.z), wk2_1, acc8_1); acc8_2 = fma(vec4<f32>(a8.z), wk2_2, acc8_2); acc8_3 = fma(vec4<f32>(a8.z), wk2_3, acc8_3);
        acc8_0 = fma(vec4<f32>(a8.w), wk3_0, acc8_0); acc8_1 = fma(vec4<f32>(a8.w), wk3_1, acc8_1); acc8_2 = fma(vec4<f32>(a8.w), wk3_2, acc8_2); acc8_3 = fma(vec4<f32>(a8.w), wk3_3, acc8_3);
        let a9 = x4[xq9 + kq];
        acc9_0 = fma(vec4<f32>(a9.x), wk0_0, acc9_0); acc9_1 = fma(vec4<f32>(a9.x), wk0_1, acc9_1); acc9_2 = fma(vec4<f32>(a9.x), wk0_2, acc9_2); acc9_3 = fma(vec4<f32>(a9.x), wk0_3, acc9_3);
        acc9_0 = fma(vec4<f32>(a9.y), wk1_0, acc9_0); acc9_1 = fma(vec4<f32>(a9.y), wk1_1, acc9_1); acc9_2 = fma(vec4<f32>(a9.y), wk1_2, acc9_2); acc9_3 = fma(vec4<f32>(a9.y), wk1_3, acc9_3);
        acc9_0 = fma(vec4<f32>(a9.z), wk2_0, acc9_0); acc9_1 = fma(vec4<f32>(a9.z), wk2_1, acc9_1); acc9_2 = fma(vec4<f32>(a9.z), wk2_2, acc9_2); acc9_3 = fma(vec4<f32>(a9.z), wk2_3, acc9_3);
        acc9_0 = fma(vec4<f32>(a9.w), wk3_0, acc9_0); acc9_1 = fma(vec4<f32>(a9.w), wk3_1, acc9_1); acc9_2 = fma(vec4<f32>(a9.w), wk3_2, acc9_2); acc9_3 = fma(vec4<f32>(a9.w), wk3_3, acc9_3);
        let a10 = x4[xq10 + kq];
        acc10_0 = fma(vec4<f32>(a10.x), wk0_0, acc10_0); acc10_1 = fma(vec4<f32>(a10.x), wk0_1, acc10_1); acc10_2 = fma(vec4<f32>(a10.x), wk0_2, acc10_2); acc10_3 = fma(vec4<f32>(a10.x), wk0_3, acc10_3);
        acc10_0 = fma(vec4<f32>(a10.y), wk1_0, acc10_0); acc10_1 = fma(vec4<f32>(a10.y), wk1_1, acc10_1); acc10_2 = fma(vec4<f32>(a10.y), wk1_2, acc10_2); acc10_3 = fma(vec4<f32>(a10.y), wk1_3, acc10_3);
        acc10_0 = fma(vec4<f32>(a10.z), wk2_0, acc10_0); acc10_1 = fma(vec4<f32>(a10.z), wk2_1, acc10_1); acc10_2 = fma(vec4<f32>(a10.z), wk2_2, acc10_2); acc10_3 = fma(vec4<f32>(a10.z), wk2_3, acc10_3);
        acc10_0 = fma(vec4<f32>(a10.w), wk3_0, acc10_0); acc10_1 = fma(vec4<f32>(a10.w), wk3_1, acc10_1); acc10_2 = fma(vec4<f32>(a10.w), wk3_2, acc10_2); acc10_3 = fma(vec4<f32>(a10.w), wk3_3, acc10_3);
        let a11 = x4[xq11 + kq];
        acc11_0 = fma(vec4<f32>(a11.x), wk0_0, acc11_0); acc11_1 = fma(vec4<f32>(a11.x), wk0_1, acc11_1); acc11_2 = fma(vec4<f32>(a11.x), wk0_2, acc11_2); acc11_3 = fma(vec4<f32>(a11.x), wk0_3, acc11_3);
        acc11_0 = fma(vec4<f32>(a11.y), wk1_0, acc11_0); acc11_1 = fma(vec4<f32>(a11.y), wk1_1, acc11_1); acc11_2 = fma(vec4<f32>(a11.y), wk1_2, acc11_2); acc11_3 = fma(vec4<f32>(a11.y), wk1_3, acc11_3);
        acc11_0 = fma(vec4<f32>(a11.z), wk2_0, acc11_0); acc11_1 = fma(vec4<f32>(a11.z), wk2_1, acc11_1); acc11_2 = fma(vec4<f32>(a11.z), wk2_2, acc11_2); acc11_3 = fma(vec4<f32>(a11.z), wk2_3, acc11_3);
        acc11_0 = fma(vec4<f32>(a11.w), wk3_0, acc11_0); acc11_1 = fma(vec4<f32>(a11.w), wk3_1, acc11_1); acc11_2 = fma(vec4<f32>(a11.w), wk3_2, acc11_2); acc11_3 = fma(vec4<f32>(a11.w), wk3_3, acc11_3);
        let a12 = x4[xq12 + kq];
        acc12_0 = fma(vec4<f32>(a12.x), wk0_0, acc12_0); acc12_1 = fma(vec4<f32>(a12.x), wk0_1, acc12_1); acc12_2 = fma(vec4<f32>(a12.x), wk0_2, acc12_2); acc12_3 = fma(vec4<f32>(a12.x), wk0_3, acc12_3);
        acc12_0 = fma(vec4<f32>(a12.y), wk1_0, acc12_0); acc12_1 = fma(vec4<f32>(a12.y), wk1_1, acc12_1); acc12_2 = fma(vec4<f32>(a12.y), wk1_2, acc12_2); acc12_3 = fma(vec4<f32>(a12.y), wk1_3, acc12_3);
        acc12_0 = fma(vec4<f32>(a12.z), wk2_0, acc12_0); acc12_1 = fma(vec4<f32>(a12.z), wk2_1, acc12_1); acc12_2 = fma(vec4<f32>(a12.z), wk2_2, acc12_2); acc12_3 = fma(vec4<f32>(a12.z), wk2_3, acc12_3);
        acc12_0 = fma(vec4<f32>(a12.w), wk3_0, acc12_0); acc12_1 = fma(vec4<f32>(a12.w), wk3_1, acc12_1); acc12_2 = fma(vec4<f32>(a12.w), wk3_2, acc12_2); acc12_3 = fma(vec4<f32>(a12.w), wk3_3, acc12_3);
        let a13 = x4[xq13 + kq];
        acc13_0 = fma(vec4<f32>(a13.x), wk0_0, acc13_0); acc13_1 = fma(vec4<f32>(a13.x), wk0_1, acc13_1); acc13_2 = fma(vec4<f32>(a13.x), wk0_2, acc13_2); acc13_3 = fma(vec4<f32>(a13.x), wk0_3, acc13_3);
        acc13_0 = fma(vec4<f32>(a13.y), wk1_0, acc13_0); acc13_1 = fma(vec4<f32>(a13.y), wk1_1, acc13_1); acc13_2 = fma(vec4<f32>(a13.y), wk1_2, acc13_2); acc13_3 = fma(vec4<f32>(a13.y), wk1_3, acc13_3);
        acc13_0 = fma(vec4<f32>(a13.z), wk2_0, acc13_0); acc13_1 = fma(vec4<f32>(a13.z), wk2_1, acc13_1); acc13_2 = fma(vec4<f32>(a13.z), wk2_2, acc13_2); acc13_3 = fma(vec4<f32>(a13.z), wk2_3, acc13_3);
        acc13_0 = fma(vec4<f32>(a13.w), wk3_0, acc13_0); acc13_1 = fma(vec4<f32>(a13.w), wk3_1, acc13_1); acc13_2 = fma(vec4<f32>(a13.w), wk3_2, acc13_2); acc13_3 = fma(vec4<f32>(a13.w), wk3_3, acc13_3);
        let a14 = x4[xq14 + kq];
        acc14_0 = fma(vec4<f32>(a14.x), wk0_0, acc14_0); acc14_1 = fma(vec4<f32>(a14.x), wk0_1, acc14_1); acc14_2 = fma(vec4<f32>(a14.x), wk0_2, acc14_2); acc14_3 = fma(vec4<f32>(a14.x), wk0_3, acc14_3);
        acc14_0 = fma(vec4<f32>(a14.y), wk1_0, acc14_0); acc14_1 = fma(vec4<f32>(a14.y), wk1_1, acc14_1); acc14_2 = fma(vec4<f32>(a14.y), wk1_2, acc14_2); acc14_3 = fma(vec4<f32>(a14.y), wk1_3, acc14_3);
        acc14_0 = fma(vec4<f32>(a14.z), wk2_0, acc14_0); acc14_1 = fma(vec4<f32>(a14.z), wk2_1, acc14_1); acc14_2 = fma(vec4<f32>(a14.z), wk2_2, acc14_2); acc14_3 = fma(vec4<f32>(a14.z), wk2_3, acc14_3);
        acc14_0 = fma(vec4<f32>(a14.w), wk3_0, acc14_0); acc14_1 = fma(vec4<f32>(a14.w), wk3_1, acc14_1); acc14_2 = fma(vec4<f32>(a14.w), wk3_2, acc14_2); acc14_3 = fma(vec4<f32>(a14.w), wk3_3, acc14_3);
        let a15 = x4[xq15 + kq];
        acc15_0 = fma(vec4<f32>(a15.x), wk0_0, acc15_0); acc15_1 = fma(vec4<f32>(a15.x), wk0_1, acc15_1); acc15_2 = fma(vec4<f32>(a15.x), wk0_2, acc15_2); acc15_3 = fma(vec4<f32>(a15.x), wk0_3, acc15_3);
        acc15_0 = fma(vec4<f32>(a15.y), wk1_0, acc15_0); acc15_1 = fma(vec4<f32>(a15.y), wk1_1, acc15_1); acc15_2 = fma(vec4<f32>(a15.y), wk1_2, acc15_2); acc15_3 = fma(vec4<f32>(a15.y), wk1_3, acc15_3);
        acc15_0 = fma(vec4<f32>(a15.z), wk2_0, acc15_0); acc15_1 = fma(vec4<f32>(a15.z), wk2_1, acc15_1); acc15_2 = fma(vec4<f32>(a15.z), wk2_2, acc15_2); acc15_3 = fma(vec4<f32>(a15.z), wk2_3, acc15_3);
        acc15_0 = fma(vec4<f32>(a15.w), wk3_0, acc15_0); acc15_1 = fma(vec4<f32>(a15.w), wk3_1, acc15_1); acc15_2 = fma(vec4<f32>(a15.w), wk3_2, acc15_2); acc15_3 = fma(vec4<f32>(a15.w), wk3_3, acc15_3);
    }
    store4(row0 + 0u, col0 + 0u, acc0_0); store4(row0 + 0u, col0 + 4u, acc0_1); store4(row0 + 0u, col0 + 8u, acc0_2); store4(row0 + 0u, col0 + 12u, acc0_3);
    store4(row0 + 1u, col0 + 0u, acc1_0); store4(row0 + 1u, col0 + 4u, acc1_1); store4(row0 + 1u, col0 + 8u, acc1_2); store4(row0 + 1u, col0 + 12u, acc1_3);
    store4(row0 + 2u, col0 + 0u, acc2_0); store4(row0 + 2u, col0 + 4u, acc2_1); store4(row0 + 2u, col0 + 8u, acc2_2); store4(row0 + 2u, col0 + 12u, acc2_3);
    store4(row0 + 3u, col0 + 0u, acc3_0); store4(row0 + 3u, col0 + 4u, acc3_1); store4(row0 + 3u, col0 + 8u, acc3_2); store4(row0 + 3u, col0 + 12u, acc3_3);
    store4(row0 + 4u, col0 + 0u, acc4_0); store4(row0 + 4u, col0 + 4u, acc4_1); store4(row0 + 4u, col0 + 8u, acc4_2); store4(row0 + 4u, col0 + 12u, acc4_3);
    store4(row0 + 5u, col0 + 0u, acc5_0); store4(row0 + 5u, col0 + 4u, acc5_1); store4(row0 + 5u, col0 + 8u, acc5_2); store4(row0 + 5u, col0 + 12u, acc5_3);
    store4(row0 + 6u, col0 + 0u, acc6_0); store4(row0 + 6u, col0 + 4u, acc6_1); store4(row0 + 6u, col0 + 8u, acc6_2); store4(row0 + 6u, col0 + 12u, acc6_3);
    store4(row0 + 7u, col0 + 0u, acc7_0); store4(row0 + 7u, col0 + 4u, acc7_1); store4(row0 + 7u, col0 + 8u, acc7_2); store4(row0 + 7u, col0 + 12u, acc7_3);
    store4(row0 + 8u, col0 + 0u, acc8_0); store4(row0 + 8u, col0 + 4u, acc8_1); store4(row0 + 8u, col0 + 8u, acc8_2); store4(row0 + 8u, col0 + 12u, acc8_3);
    store4(row0 + 9u, col0 + 0u, acc9_0); store4(row0 + 9u, col0 + 4u, acc9_1); store4(row0 + 9u, col0 + 8u, acc9_2); store4(row0 + 9u, col0 + 12u, acc9_3);
    store4(row0 + 10u, col0 + 0u, acc10_0); store4(row0 + 10u, col0 + 4u, acc10_1); store4(row0 + 10u, col0 + 8u, acc10_2); store4(row0 + 10u, col0 + 12u, acc10_3);
    store4(row0 + 11u, col0 + 0u, acc11_0); store4(row0 + 11u, col0 + 4u, acc11_1); store4(row0 + 11u, col0 + 8u, acc11_2); store4(row0 + 11u, col0 + 12u, acc11_3);
    store4(row0 + 12u, col0 + 0u, acc12_0); store4(row0 + 12u, col0 + 4u, acc12_1); store4(row0 + 12u, col0 + 8u, acc12_2); store4(row0 + 12u, col0 + 12u, acc12_3);
    store4(row0 + 13u, col0 + 0u, acc13_0); store4(row0 + 13u, col0 + 4u, acc13_1); store4(row0 + 13u, col0 + 8u, acc13_2); store4(row0 + 13u, col0 + 12u, acc13_3);
    store4(row0 + 14u, col0 + 0u, acc14_0); store4(row0 + 14u, col0 + 4u, acc14_1); store4(row0 + 14u, col0 + 8u, acc14_2); store4(row0 + 14u, col0 + 12u, acc14_3);
    store4(row0 + 15u, col0 + 0u, acc15_0); store4(row0 + 15u, col0 + 4u, acc15_1); store4(row0 + 15u, col0 + 8u, acc15_2); store4(row0 + 15u, col0 + 12u, acc15_3);
}

// Few-rows variant (1 rows per workgroup): every lane owns 4 adjacent output columns, so x is
// read at uniform addresses and each lane streams its own 4 rows of W. linear_rl would spend
// (128 - m) / 128 of its work on rows past the end when m is small (the camera head has m = S).
@compute @workgroup_size(L)
fn linear_cl1(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = (wid.x * L + lid.x) * 4u;
    let row0 = wid.y * 1u;
    let km1 = p.k - 1u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let xb0 = p.shift_x + min(row0 + 0u, mm1) * p.ldx;
    let wb0 = p.shift_w + min(col0 + 0u, nm1) * p.ldw;
    let wb1 = p.shift_w + min(col0 + 1u, nm1) * p.ldw;
    let wb2 = p.shift_w + min(col0 + 2u, nm1) * p.ldw;
    let wb3 = p.shift_w + min(col0 + 3u, nm1) * p.ldw;
    var acc0 = vec4<f32>(0.0);
    for (var k = 0u; k < p.k; k += 4u) {
        let k1 = min(k + 1u, km1);
        let k2 = min(k + 2u, km1);
        let k3 = min(k + 3u, km1);
        let kw0 = k * p.skw;
        let kw1 = k1 * p.skw;
        let kw2 = k2 * p.skw;
        let kw3 = k3 * p.skw;
        let mask = select(vec4<f32>(0.0), vec4<f32>(1.0), vec4<u32>(k, k + 1u, k + 2u, k + 3u) < vec4<u32>(p.k));
        let wk0 = vec4<f32>(wload(wb0 + kw0), wload(wb1 + kw0), wload(wb2 + kw0), wload(wb3 + kw0));
        let wk1 = vec4<f32>(wload(wb0 + kw1), wload(wb1 + kw1), wload(wb2 + kw1), wload(wb3 + kw1));
        let wk2 = vec4<f32>(wload(wb0 + kw2), wload(wb1 + kw2), wload(wb2 + kw2), wload(wb3 + kw2));
        let wk3 = vec4<f32>(wload(wb0 + kw3), wload(wb1 + kw3), wload(wb2 + kw3), wload(wb3 + kw3));
        let a0 = vec4<f32>(x[xb0 + k], x[xb0 + k1], x[xb0 + k2], x[xb0 + k3]) * mask;
        acc0 = fma(vec4<f32>(a0.x), wk0, acc0); acc0 = fma(vec4<f32>(a0.y), wk1, acc0); acc0 = fma(vec4<f32>(a0.z), wk2, acc0); acc0 = fma(vec4<f32>(a0.w), wk3, acc0);
    }
    store4(row0 + 0u, col0, acc0);
}

// Few-rows variant (2 rows per workgroup): every lane owns 4 adjacent output columns, so x is
// read at uniform addresses and each lane streams its own 4 rows of W. linear_rl would spend
// (128 - m) / 128 of its work on rows past the end when m is small (the camera head has m = S).
@compute @workgroup_size(L)
fn linear_cl2(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = (wid.x * L + lid.x) * 4u;
    let row0 = wid.y * 2u;
    let km1 = p.k - 1u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let xb0 = p.shift_x + min(row0 + 0u, mm1) * p.ldx;
    let xb1 = p.shift_x + min(row0 + 1u, mm1) * p.ldx;
    let wb0 = p.shift_w + min(col0 + 0u, nm1) * p.ldw;
    let wb1 = p.shift_w + min(col0 + 1u, nm1) * p.ldw;
    let wb2 = p.shift_w + min(col0 + 2u, nm1) * p.ldw;
    let wb3 = p.shift_w + min(col0 + 3u, nm1) * p.ldw;
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    for (var k = 0u; k < p.k; k += 4u) {
        let k1 = min(k + 1u, km1);
        let k2 = min(k + 2u, km1);
        let k3 = min(k + 3u, km1);
        let kw0 = k * p.skw;
        let kw1 = k1 * p.skw;
        let kw2 = k2 * p.skw;
        let kw3 = k3 * p.skw;
        let mask = select(vec4<f32>(0.0), vec4<f32>(1.0), vec4<u32>(k, k + 1u, k + 2u, k + 3u) < vec4<u32>(p.k));
        let wk0 = vec4<f32>(wload(wb0 + kw0), wload(wb1 + kw0), wload(wb2 + kw0), wload(wb3 + kw0));
        let wk1 = vec4<f32>(wload(wb0 + kw1), wload(wb1 + kw1), wload(wb2 + kw1), wload(wb3 + kw1));
        let wk2 = vec4<f32>(wload(wb0 + kw2), wload(wb1 + kw2), wload(wb2 + kw2), wload(wb3 + kw2));
        let wk3 = vec4<f32>(wload(wb0 + kw3), wload(wb1 + kw3), wload(wb2 + kw3), wload(wb3 + kw3));
        let a0 = vec4<f32>(x[xb0 + k], x[xb0 + k1], x[xb0 + k2], x[xb0 + k3]) * mask;
        acc0 = fma(vec4<f32>(a0.x), wk0, acc0); acc0 = fma(vec4<f32>(a0.y), wk1, acc0); acc0 = fma(vec4<f32>(a0.z), wk2, acc0); acc0 = fma(vec4<f32>(a0.w), wk3, acc0);
        let a1 = vec4<f32>(x[xb1 + k], x[xb1 + k1], x[xb1 + k2], x[xb1 + k3]) * mask;
        acc1 = fma(vec4<f32>(a1.x), wk0, acc1); acc1 = fma(vec4<f32>(a1.y), wk1, acc1); acc1 = fma(vec4<f32>(a1.z), wk2, acc1); acc1 = fma(vec4<f32>(a1.w), wk3, acc1);
    }
    store4(row0 + 0u, col0, acc0);
    store4(row0 + 1u, col0, acc1);
}

// Few-rows variant (4 rows per workgroup): every lane owns 4 adjacent output columns, so x is
// read at uniform addresses and each lane streams its own 4 rows of W. linear_rl would spend
// (128 - m) / 128 of its work on rows past the end when m is small (the camera head has m = S).
@compute @workgroup_size(L)
fn linear_cl4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = (wid.x * L + lid.x) * 4u;
    let row0 = wid.y * 4u;
    let km1 = p.k - 1u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let xb0 = p.shift_x + min(row0 + 0u, mm1) * p.ldx;
    let xb1 = p.shift_x + min(row0 + 1u, mm1) * p.ldx;
    let xb2 = p.shift_x + min(row0 + 2u, mm1) * p.ldx;
    let xb3 = p.shift_x + min(row0 + 3u, mm1) * p.ldx;
    let wb0 = p.shift_w + min(col0 + 0u, nm1) * p.ldw;
    let wb1 = p.shift_w + min(col0 + 1u, nm1) * p.ldw;
    let wb2 = p.shift_w + min(col0 + 2u, nm1) * p.ldw;
    let wb3 = p.shift_w + min(col0 + 3u, nm1) * p.ldw;
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var k = 0u; k < p.k; k += 4u) {
        let k1 = min(k + 1u, km1);
        let k2 = min(k + 2u, km1);
        let k3 = min(k + 3u, km1);
        let kw0 = k * p.skw;
        let kw1 = k1 * p.skw;
        let kw2 = k2 * p.skw;
        let kw3 = k3 * p.skw;
        let mask = select(vec4<f32>(0.0), vec4<f32>(1.0), vec4<u32>(k, k + 1u, k + 2u, k + 3u) < vec4<u32>(p.k));
        let wk0 = vec4<f32>(wload(wb0 + kw0), wload(wb1 + kw0), wload(wb2 + kw0), wload(wb3 + kw0));
        let wk1 = vec4<f32>(wload(wb0 + kw1), wload(wb1 + kw1), wload(wb2 + kw1), wload(wb3 + kw1));
        let wk2 = vec4<f32>(wload(wb0 + kw2), wload(wb1 + kw2), wload(wb2 + kw2), wload(wb3 + kw2));
        let wk3 = vec4<f32>(wload(wb0 + kw3), wload(wb1 + kw3), wload(wb2 + kw3), wload(wb3 + kw3));
        let a0 = vec4<f32>(x[xb0 + k], x[xb0 + k1], x[xb0 + k2], x[xb0 + k3]) * mask;
        acc0 = fma(vec4<f32>(a0.x), wk0, acc0); acc0 = fma(vec4<f32>(a0.y), wk1, acc0); acc0 = fma(vec4<f32>(a0.z), wk2, acc0); acc0 = fma(vec4<f32>(a0.w), wk3, acc0);
        let a1 = vec4<f32>(x[xb1 + k], x[xb1 + k1], x[xb1 + k2], x[xb1 + k3]) * mask;
        acc1 = fma(vec4<f32>(a1.x), wk0, acc1); acc1 = fma(vec4<f32>(a1.y), wk1, acc1); acc1 = fma(vec4<f32>(a1.z), wk2, acc1); acc1 = fma(vec4<f32>(a1.w), wk3, acc1);
        let a2 = vec4<f32>(x[xb2 + k], x[xb2 + k1], x[xb2 + k2], x[xb2 + k3]) * mask;
        acc2 = fma(vec4<f32>(a2.x), wk0, acc2); acc2 = fma(vec4<f32>(a2.y), wk1, acc2); acc2 = fma(vec4<f32>(a2.z), wk2, acc2); acc2 = fma(vec4<f32>(a2.w), wk3, acc2);
        let a3 = vec4<f32>(x[xb3 + k], x[xb3 + k1], x[xb3 + k2], x[xb3 + k3]) * mask;
        acc3 = fma(vec4<f32>(a3.x), wk0, acc3); acc3 = fma(vec4<f32>(a3.y), wk1, acc3); acc3 = fma(vec4<f32>(a3.z), wk2, acc3); acc3 = fma(vec4<f32>(a3.w), wk3, acc3);
    }
    store4(row0 + 0u, col0, acc0);
    store4(row0 + 1u, col0, acc1);
    store4(row0 + 2u, col0, acc2);
    store4(row0 + 3u, col0, acc3);
}

// Few-rows variant (8 rows per workgroup): every lane owns 4 adjacent output columns, so x is
// read at uniform addresses and each lane streams its own 4 rows of W. linear_rl would spend
// (128 - m) / 128 of its work on rows past the end when m is small (the camera head has m = S).
@compute @workgroup_size(L)
fn linear_cl8(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = (wid.x * L + lid.x) * 4u;
    let row0 = wid.y * 8u;
    let km1 = p.k - 1u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let xb0 = p.shift_x + min(row0 + 0u, mm1) * p.ldx;
    let xb1 = p.shift_x + min(row0 + 1u, mm1) * p.ldx;
    let xb2 = p.shift_x + min(row0 + 2u, mm1) * p.ldx;
    let xb3 = p.shift_x + min(row0 + 3u, mm1) * p.ldx;
    let xb4 = p.shift_x + min(row0 + 4u, mm1) * p.ldx;
    let xb5 = p.shift_x + min(row0 + 5u, mm1) * p.ldx;
    let xb6 = p.shift_x + min(row0 + 6u, mm1) * p.ldx;
    let xb7 = p.shift_x + min(row0 + 7u, mm1) * p.ldx;
    let wb0 = p.shift_w + min(col0 + 0u, nm1) * p.ldw;
    let wb1 = p.shift_w + min(col0 + 1u, nm1) * p.ldw;
    let wb2 = p.shift_w + min(col0 + 2u, nm1) * p.ldw;
    let wb3 = p.shift_w + min(col0 + 3u, nm1) * p.ldw;
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    var acc4 = vec4<f32>(0.0);
    var acc5 = vec4<f32>(0.0);
    var acc6 = vec4<f32>(0.0);
    var acc7 = vec4<f32>(0.0);
    for (var k = 0u; k < p.k; k += 4u) {
        let k1 = min(k + 1u, km1);
        let k2 = min(k + 2u, km1);
        let k3 = min(k + 3u, km1);
        let kw0 = k * p.skw;
        let kw1 = k1 * p.skw;
        let kw2 = k2 * p.skw;
        let kw3 = k3 * p.skw;
        let mask = select(vec4<f32>(0.0), vec4<f32>(1.0), vec4<u32>(k, k + 1u, k + 2u, k + 3u) < vec4<u32>(p.k));
        let wk0 = vec4<f32>(wload(wb0 + kw0), wload(wb1 + kw0), wload(wb2 + kw0), wload(wb3 + kw0));
        let wk1 = vec4<f32>(wload(wb0 + kw1), wload(wb1 + kw1), wload(wb2 + kw1), wload(wb3 + kw1));
        let wk2 = vec4<f32>(wload(wb0 + kw2), wload(wb1 + kw2), wload(wb2 + kw2), wload(wb3 + kw2));
        let wk3 = vec4<f32>(wload(wb0 + kw3), wload(wb1 + kw3), wload(wb2 + kw3), wload(wb3 + kw3));
        let a0 = vec4<f32>(x[xb0 + k], x[xb0 + k1], x[xb0 + k2], x[xb0 + k3]) * mask;
        acc0 = fma(vec4<f32>(a0.x), wk0, acc0); acc0 = fma(vec4<f32>(a0.y), wk1, acc0); acc0 = fma(vec4<f32>(a0.z), wk2, acc0); acc0 = fma(vec4<f32>(a0.w), wk3, acc0);
        let a1 = vec4<f32>(x[xb1 + k], x[xb1 + k1], x[xb1 + k2], x[xb1 + k3]) * mask;
        acc1 = fma(vec4<f32>(a1.x), wk0, acc1); acc1 = fma(vec4<f32>(a1.y), wk1, acc1); acc1 = fma(vec4<f32>(a1.z), wk2, acc1); acc1 = fma(vec4<f32>(a1.w), wk3, acc1);
        let a2 = vec4<f32>(x[xb2 + k], x[xb2 + k1], x[xb2 + k2], x[xb2 + k3]) * mask;
        acc2 = fma(vec4<f32>(a2.x), wk0, acc2); acc2 = fma(vec4<f32>(a2.y), wk1, acc2); acc2 = fma(vec4<f32>(a2.z), wk2, acc2); acc2 = fma(vec4<f32>(a2.w), wk3, acc2);
        let a3 = vec4<f32>(x[xb3 + k], x[xb3 + k1], x[xb3 + k2], x[xb3 + k3]) * mask;
        acc3 = fma(vec4<f32>(a3.x), wk0, acc3); acc3 = fma(vec4<f32>(a3.y), wk1, acc3); acc3 = fma(vec4<f32>(a3.z), wk2, acc3); acc3 = fma(vec4<f32>(a3.w), wk3, acc3);
        let a4 = vec4<f32>(x[xb4 + k], x[xb4 + k1], x[xb4 + k2], x[xb4 + k3]) * mask;
        acc4 = fma(vec4<f32>(a4.x), wk0, acc4); acc4 = fma(vec4<f32>(a4.y), wk1, acc4); acc4 = fma(vec4<f32>(a4.z), wk2, acc4); acc4 = fma(vec4<f32>(a4.w), wk3, acc4);
        let a5 = vec4<f32>(x[xb5 + k], x[xb5 + k1], x[xb5 + k2], x[xb5 + k3]) * mask;
        acc5 = fma(vec4<f32>(a5.x), wk0, acc5); acc5 = fma(vec4<f32>(a5.y), wk1, acc5); acc5 = fma(vec4<f32>(a5.z), wk2, acc5); acc5 = fma(vec4<f32>(a5.w), wk3, acc5);
        let a6 = vec4<f32>(x[xb6 + k], x[xb6 + k1], x[xb6 + k2], x[xb6 + k3]) * mask;
        acc6 = fma(vec4<f32>(a6.x), wk0, acc6); acc6 = fma(vec4<f32>(a6.y), wk1, acc6); acc6 = fma(vec4<f32>(a6.z), wk2, acc6); acc6 = fma(vec4<f32>(a6.w), wk3, acc6);
        let a7 = vec4<f32>(x[xb7 + k], x[xb7 + k1], x[xb7 + k2], x[xb7 + k3]) * mask;
        acc7 = fma(vec4<f32>(a7.x), wk0, acc7); acc7 = fma(vec4<f32>(a7.y), wk1, acc7); acc7 = fma(vec4<f32>(a7.z), wk2, acc7); acc7 = fma(vec4<f32>(a7.w), wk3, acc7);
    }
    store4(row0 + 0u, col0, acc0);
    store4(row0 + 1u, col0, acc1);
    store4(row0 + 2u, col0, acc2);
    store4(row0 + 3u, col0, acc3);
    store4(row0 + 4u, col0, acc4);
    store4(row0 + 5u, col0, acc5);
    store4(row0 + 6u, col0, acc6);
    store4(row0 + 7u, col0, acc7);
}

var<workgroup> tile_x: array<f32, SLAB>;
var<workgroup> tile_w: array<f32, SLAB>;

@compute @workgroup_size(TX, TY)
fn linear_tiled(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let bm = 4u * TY;
    let bn = 4u * TX;
    let row0 = wid.y * bm;
    let col0 = wid.x * bn;
    let t = lid.y * TX + lid.x;
    let threads = TX * TY;
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var k0 = 0u; k0 < p.k; k0 += BK) {
        // Stage the slabs transposed ([kk][row], [kk][col]) so the inner loop reads vec4 runs.
        for (var i = t; i < bm * BK; i += threads) {
            let r = i / BK;
            let kk = i % BK;
            let gr = row0 + r;
            let gk = k0 + kk;
            var v = 0.0;
            if gr < p.m && gk < p.k {
                v = x[p.shift_x + gr * p.ldx + gk];
            }
            tile_x[kk * bm + r] = v;
        }
        for (var i = t; i < bn * BK; i += threads) {
            let c = i / BK;
            let kk = i % BK;
            let gc = col0 + c;
            let gk = k0 + kk;
            var v = 0.0;
            if gc < p.n && gk < p.k {
                v = wload(p.shift_w + gc * p.ldw + gk * p.skw);
            }
            tile_w[kk * bn + c] = v;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk++) {
            let xo = kk * bm + lid.y * 4u;
            let wo = kk * bn + lid.x * 4u;
            let a = vec4<f32>(tile_x[xo], tile_x[xo + 1u], tile_x[xo + 2u], tile_x[xo + 3u]);
            let b = vec4<f32>(tile_w[wo], tile_w[wo + 1u], tile_w[wo + 2u], tile_w[wo + 3u]);
            acc0 = fma(vec4<f32>(a.x), b, acc0);
            acc1 = fma(vec4<f32>(a.y), b, acc1);
            acc2 = fma(vec4<f32>(a.z), b, acc2);
            acc3 = fma(vec4<f32>(a.w), b, acc3);
        }
        workgroupBarrier();
    }
    let r = row0 + lid.y * 4u;
    let c = col0 + lid.x * 4u;
    store4(r, c, acc0);
    store4(r + 1u, c, acc1);
    store4(r + 2u, c, acc2);
    store4(r + 3u, c, acc3);
}
