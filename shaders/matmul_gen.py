# Writes shaders/matmul.wgsl, shaders/matmul_subgroup.wgsl and the launcher's tile sizes,
# src/gpu/kernels/matmul_tiles.rs, so the sizes live here alone (the unrolled rows-per-lane
# bodies are regular; edit here, then run `python3 shaders/matmul_gen.py [OUT_DIR]`: the Rust
# file goes beside the shaders when OUT_DIR is given, into src/gpu/kernels/ otherwise).
import os
# Rows per lane and columns per workgroup of linear_rl (MM_R / MM_C to try others; the launcher's
# RL_ROWS / RL_COLS must match). Measured on lavapipe, 2 cores, GFLOP/s at m = 1041 / 4164:
# 16x16 15.7 / 17.2, 16x8 14.9 / 16.5, 32x8 15.1 / 17.4, 8x16 12.2 / 12.5, 32x4 10.2 / 11.9
# (1024->3072 at m = 1041, 1024->4096 at m = 4164).
R, C = int(os.environ.get('MM_R', 16)), int(os.environ.get('MM_C', 16))
B = C // 4
o = []
w = o.append
HEADER = """// Linear layers: Y = X·Wᵀ + b (PyTorch layout, W is [out, in]) with fused epilogues
// (GELU with exact erf; residual + LayerScale `r + γ ⊙ y`). Designs behind one launcher:
//
// * Rows per lane, for CPU adapters such as lavapipe: every invocation owns R rows and the
//   workgroup owns C output columns, no workgroup memory, no barriers, the block unrolled into
//   named accumulators (arrays were slower there). On llvmpipe (Mesa 22.3) every storage load
//   inside a loop takes a per-lane slow path (a loop over the 8 lanes with a bounds check, a
//   scalar load and an insert per component) whatever its address, because its uniform fast
//   path needs an address built from constants alone and no active exec mask. So what counts
//   is load instructions per FMA: `linear_rl` reads x and W as scalars, `linear_rl4` x as
//   vec4s, `linear_rlw` x and W as vec4s along k; `linear_rls` (matmul_subgroup.wgsl) loads
//   each lane's share of W and hands it to the others with subgroup broadcasts.
// * `linear_cl{R}`: the few-rows form (lanes own columns) for m up to a few dozen.
// * `linear_tiled` (GPUs): a 64×64 output tile per workgroup, K staged through workgroup memory
//   in BK-wide slabs, 4×4 outputs per invocation.
//
// W is bound as raw 32-bit words so one source serves f32 and f16 weights (W_F16 selects
// unpack2x16float; the vec4 variants have an f16 twin); accumulation is always f32. The K loop
// advances 4 (rl) or BK (tiled) per trip, so K = 4096 is 1024 trips, far under Mesa 22.3's
// 65,535-iteration cap.

"""
SUB_HEADER = """// Linear layers on CPU adapters whose subgroup is the whole workgroup (lavapipe: 8 lanes):
// Y = X·Wᵀ + b with the epilogues of matmul.wgsl. Every lane owns SR rows, the workgroup SC
// columns; each lane loads W for its own SC / 8 columns (one vec4 along k, or two words of four
// f16) and constant-lane subgroupBroadcasts hand every column to every lane, so a k-step of 4
// costs SR + SC / 8 load instructions for SR·SC·4 FMAs. The broadcasts are scalar: Mesa 22.3
// does not split vector subgroup operations. Kept apart from matmul.wgsl because naga rejects a
// whole module that uses subgroup operations on a device without them.

"""
PRELUDE = """struct Params {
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
// The same binding seen as vec4s (f32 weights) or as pairs of words (four f16), for linear_rlw.
@group(0) @binding(1) var<storage, read> w4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> w2: array<vec2<u32>>;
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

"""
w(HEADER + PRELUDE)
w("""@compute @workgroup_size(L)
fn linear_rl(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = wid.x * __RLC__u;
    let row0 = (wid.y * L + lid.x) * __RLR__u;
    let km1 = p.k - 1u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    // Rows and columns past the edge read the last valid one (results are discarded); k past
    // the end reads the last k and is zeroed through the mask.
""")
def rl_body(vec_x, vec_w_cols=False):
    """The linear_rl loop body; vec_x: x rows 16-byte aligned and k % 4 == 0 (linear_rl4);
    vec_w_cols: W contiguous across columns (ldw = 1: Vᵀ read in place) and 16-byte aligned at
    every k, n % 4 == 0, so 4 adjacent columns are one vec4 (linear_rl4c); x's rows padded with
    zeros to a multiple of 4 instead of k % 4 == 0."""
    for r in range(R):
        if vec_x:
            w(f"    let xq{r} = sx4 + min(row0 + {r}u, mm1) * ldx4;")
        else:
            w(f"    let xb{r} = p.shift_x + min(row0 + {r}u, mm1) * p.ldx;")
    if vec_w_cols:
        for b in range(B):
            w(f"    let wc{b} = p.shift_w + min(col0 + {4*b}u, p.n - 4u);")
    else:
        for c in range(C):
            w(f"    let wb{c} = p.shift_w + min(col0 + {c}u, nm1) * p.ldw;")
    for r in range(R):
        w("    " + " ".join(f"var acc{r}_{b} = vec4<f32>(0.0);" for b in range(B)))
    if vec_w_cols:
        # k need not be a multiple of 4: x's rows hold zeros past k (the caller pads them), and
        # W's k index is clamped to the last one, so the tail adds exact zeros.
        w("""    let km1 = p.k - 1u;
    for (var k = 0u; k < p.k; k += 4u) {
        let kq = k / 4u;
        let kw0 = k * p.skw;
        let kw1 = min(k + 1u, km1) * p.skw;
        let kw2 = min(k + 2u, km1) * p.skw;
        let kw3 = min(k + 3u, km1) * p.skw;""")
    elif vec_x:
        w("""    for (var k = 0u; k < p.k; k += 4u) {
        let kq = k / 4u;
        let kw0 = k * p.skw;
        let kw1 = kw0 + p.skw;
        let kw2 = kw1 + p.skw;
        let kw3 = kw2 + p.skw;""")
    else:
        w(K_CLAMPED)
    # W as vec4s across 4 adjacent columns at one k (wk{j}_{b}: k + j, columns 4b..4b+3), so the
    # body is plain broadcast-FMAs (for linear_cl8 this ran 1.8x faster than `a * mat4x4`; the
    # same for linear_rl within noise).
    for j in range(4):
        for b in range(B):
            if vec_w_cols:
                w(f"        let wk{j}_{b} = w4[(wc{b} + kw{j}) / 4u];")
            else:
                cols = ", ".join(f"wload(wb{c} + kw{j})" for c in range(4*b, 4*b+4))
                w(f"        let wk{j}_{b} = vec4<f32>({cols});")
    for r in range(R):
        if vec_x:
            w(f"        let a{r} = x4[xq{r} + kq];")
        else:
            w(f"        let a{r} = vec4<f32>(x[xb{r} + k], x[xb{r} + k1], x[xb{r} + k2], x[xb{r} + k3]) * mask;")
        for j, comp in enumerate("xyzw"):
            w("        " + " ".join(f"acc{r}_{b} = fma(vec4<f32>(a{r}.{comp}), wk{j}_{b}, acc{r}_{b});" for b in range(B)))
    w("    }")
    for r in range(R):
        w("    " + " ".join(f"store4(row0 + {r}u, col0 + {4*b}u, acc{r}_{b});" for b in range(B)))
    w("}")


# The k loop head of the kernels that read x as scalars: k past the end reads the last k and is
# zeroed through the mask.
K_CLAMPED = """    for (var k = 0u; k < p.k; k += 4u) {
        let k1 = min(k + 1u, km1);
        let k2 = min(k + 2u, km1);
        let k3 = min(k + 3u, km1);
        let kw0 = k * p.skw;
        let kw1 = k1 * p.skw;
        let kw2 = k2 * p.skw;
        let kw3 = k3 * p.skw;
        let mask = select(vec4<f32>(0.0), vec4<f32>(1.0), vec4<u32>(k, k + 1u, k + 2u, k + 3u) < vec4<u32>(p.k));"""

rl_body(False)

# linear_rl4: linear_rl when every row of x starts 16-byte aligned and k % 4 == 0: each lane
# reads its 4 k-values of a row as one vec4 (one gather instead of four) and needs no mask.
w("""
@compute @workgroup_size(L)
fn linear_rl4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = wid.x * __RLC__u;
    let row0 = (wid.y * L + lid.x) * __RLR__u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let ldx4 = p.ldx / 4u;
    let sx4 = p.shift_x / 4u;""")
rl_body(True)
# linear_rl4c: linear_rl4 where W runs along columns (P·V with V read in place as Vᵀ).
w("""
@compute @workgroup_size(L)
fn linear_rl4c(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let col0 = wid.x * __RLC__u;
    let row0 = (wid.y * L + lid.x) * __RLR__u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let ldx4 = p.ldx / 4u;
    let sx4 = p.shift_x / 4u;""")
rl_body(True, vec_w_cols=True)
# linear_rlw / linear_rlw16: linear_rl4 with W read as one vec4 along k per output column
# (`array<vec4<f32>>`, or `array<vec2<u32>>` holding four f16), when W's rows start 16-byte
# aligned (8-byte for f16) and k % 4 == 0. Every storage load inside a loop takes llvmpipe's
# per-lane slow path whatever its address, so what counts there is load instructions per FMA:
# linear_rl4 issues R vec4 x loads and 4·C scalar W loads per k-step of 4, this one R + C vec4
# loads. The accumulators are scalars, one per (row, column): acc += dot over the 4 k-values.
def scalar_stores(emit, rows, cols):
    """The epilogue of every scalar accumulator acc{r}_{c} inside the output."""
    for r in range(rows):
        emit(f"    if row0 + {r}u < p.m {{")
        for c in range(cols):
            emit(f"        if col0 + {c}u < p.n {{ epilogue(row0 + {r}u, col0 + {c}u, acc{r}_{c}); }}")
        emit("    }")
WR, WC = int(os.environ.get('MM_WR', 16)), int(os.environ.get('MM_WC', 16))
def rlw_body(f16):
    w(f"""
@compute @workgroup_size(L)
fn linear_rlw{'16' if f16 else ''}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {{
    let col0 = wid.x * {WC}u;
    let row0 = (wid.y * L + lid.x) * {WR}u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let ldx4 = p.ldx / 4u;
    let sx4 = p.shift_x / 4u;
    let ldw4 = p.ldw / 4u;
    let sw4 = p.shift_w / 4u;""")
    for r in range(WR):
        w(f"    let xq{r} = sx4 + min(row0 + {r}u, mm1) * ldx4;")
    for c in range(WC):
        w(f"    let wq{c} = sw4 + min(col0 + {c}u, nm1) * ldw4;")
    for r in range(WR):
        w("    " + " ".join(f"var acc{r}_{c} = 0.0;" for c in range(WC)))
    w("""    for (var kq = 0u; kq < p.k / 4u; kq++) {""")
    for c in range(WC):
        if f16:
            w(f"        let h{c} = w2[wq{c} + kq];")
            w(f"        let b{c} = vec4<f32>(unpack2x16float(h{c}.x), unpack2x16float(h{c}.y));")
        else:
            w(f"        let b{c} = w4[wq{c} + kq];")
    for r in range(WR):
        w(f"        let a{r} = x4[xq{r} + kq];")
        for c in range(WC):
            w(f"        acc{r}_{c} = fma(a{r}.x, b{c}.x, fma(a{r}.y, b{c}.y, fma(a{r}.z, b{c}.z, fma(a{r}.w, b{c}.w, acc{r}_{c}))));")
    w("    }")
    scalar_stores(w, WR, WC)
    w("}")
rlw_body(False)
rlw_body(True)
# linear_cl{R}: the few-rows form (camera head, small frames). Lanes own 4 adjacent output
# columns each, the workgroup owns R rows; x loads are uniform, W loads per lane.
for RR in (1, 2, 4, 8):
    w(f"""
// Few-rows variant ({RR} rows per workgroup): every lane owns 4 adjacent output columns, so x is
// read at uniform addresses and each lane streams its own 4 rows of W. linear_rl would spend
// (128 - m) / 128 of its work on rows past the end when m is small (the camera head has m = S).
@compute @workgroup_size(L)
fn linear_cl{RR}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {{
    let col0 = (wid.x * L + lid.x) * 4u;
    let row0 = wid.y * {RR}u;
    let km1 = p.k - 1u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;""")
    for r in range(RR):
        w(f"    let xb{r} = p.shift_x + min(row0 + {r}u, mm1) * p.ldx;")
    for c in range(4):
        w(f"    let wb{c} = p.shift_w + min(col0 + {c}u, nm1) * p.ldw;")
    for r in range(RR):
        w(f"    var acc{r} = vec4<f32>(0.0);")
    w(K_CLAMPED)
    for j in range(4):
        cols = ", ".join(f"wload(wb{c} + kw{j})" for c in range(4))
        w(f"        let wk{j} = vec4<f32>({cols});")
    for r in range(RR):
        w(f"        let a{r} = vec4<f32>(x[xb{r} + k], x[xb{r} + k1], x[xb{r} + k2], x[xb{r} + k3]) * mask;")
        w("        " + " ".join(f"acc{r} = fma(vec4<f32>(a{r}.{comp}), wk{j}, acc{r});" for j, comp in enumerate("xyzw")))
    w("    }")
    for r in range(RR):
        w(f"    store4(row0 + {r}u, col0, acc{r});")
    w("}")

w("""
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
}""")

# shaders/matmul_subgroup.wgsl: linear_rls / linear_rls16 (see SUB_HEADER). Measured on lavapipe,
# 2 cores, f32, the six VGGT shapes: 8x32 36-44 GFLOP/s, against 15-23 for linear_rlw (16x16).
SR, SC = int(os.environ.get('MM_SR', 8)), int(os.environ.get('MM_SC', 32))
SL = 8
so = []
def sw(t):
    so.append(t)
sw(SUB_HEADER + PRELUDE)
def rls_body(f16):
    sw(f"""
@compute @workgroup_size({SL})
fn linear_rls{'16' if f16 else ''}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {{
    let col0 = wid.x * {SC}u;
    let row0 = (wid.y * {SL}u + lid.x) * {SR}u;
    let mm1 = p.m - 1u;
    let nm1 = p.n - 1u;
    let ldx4 = p.ldx / 4u;
    let sx4 = p.shift_x / 4u;
    let ldw4 = p.ldw / 4u;
    let sw4 = p.shift_w / 4u;""")
    for r in range(SR):
        sw(f"    let xq{r} = sx4 + min(row0 + {r}u, mm1) * ldx4;")
    for t in range(SC // SL):
        sw(f"    let wq{t} = sw4 + min(col0 + {t * SL}u + lid.x, nm1) * ldw4;")
    for r in range(SR):
        sw("    " + " ".join(f"var acc{r}_{c} = 0.0;" for c in range(SC)))
    sw("    for (var kq = 0u; kq < p.k / 4u; kq++) {")
    for t in range(SC // SL):
        if f16:
            sw(f"        let own{t} = w2[wq{t} + kq];")
        else:
            sw(f"        let own{t} = w4[wq{t} + kq];")
    for c in range(SC):
        t, lane = divmod(c, SL)
        if f16:
            sw(f"        let b{c} = vec4<f32>(unpack2x16float(subgroupBroadcast(own{t}.x, {lane}u)), unpack2x16float(subgroupBroadcast(own{t}.y, {lane}u)));")
        else:
            sw(f"        let b{c} = vec4<f32>(subgroupBroadcast(own{t}.x, {lane}u), subgroupBroadcast(own{t}.y, {lane}u), subgroupBroadcast(own{t}.z, {lane}u), subgroupBroadcast(own{t}.w, {lane}u));")
    for r in range(SR):
        sw(f"        let a{r} = x4[xq{r} + kq];")
        for c in range(SC):
            sw(f"        acc{r}_{c} = fma(a{r}.x, b{c}.x, fma(a{r}.y, b{c}.y, fma(a{r}.z, b{c}.z, fma(a{r}.w, b{c}.w, acc{r}_{c}))));")
    sw("    }")
    scalar_stores(sw, SR, SC)
    sw("}")
rls_body(False)
rls_body(True)

# linear_gt / linear_gt16: the GPU class's register-tiled kernel, for x rows 16-byte aligned,
# k % 4 == 0 and W's rows aligned (8-byte for f16) and contiguous along k; linear_tiled takes
# every other layout. A 128×128 output tile per workgroup of 16×16 invocations, each computing
# 8×8 outputs split as two 4-row and two 4-column halves 64 apart (so the workgroup-memory
# reads are vec4s with no two invocations of a quad reading the same bank twice); K staged in
# slabs of 8 through double-buffered workgroup memory, loaded from global memory as one vec4
# per invocation per operand and written transposed ([k][row], [k][column]); one barrier per
# slab. Accumulation is f32.
GT = 128  # linear_gt's output tile (16×16 invocations × 8×8 outputs); the body assumes it
def gt_body(f16):
    name = "linear_gt16" if f16 else "linear_gt"
    wload = ("let hw = w2[wi]; wv = vec4<f32>(unpack2x16float(hw.x), unpack2x16float(hw.y));"
             if f16 else "wv = w4[wi];")
    w(f"""
@compute @workgroup_size(16, 16)
fn {name}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {{
    let t = lid.y * 16u + lid.x;
    let row0 = wid.y * {GT}u;
    let col0 = wid.x * {GT}u;
    // The global loads: invocation t brings row / column t / 2, k-quad t % 2 of the slab.
    let lr = t / 2u;
    let lq = t % 2u;
    let xrow = row0 + lr;
    let wcol = col0 + lr;
    let xbase = (p.shift_x + min(xrow, p.m - 1u) * p.ldx) / 4u;
    let wbase = (p.shift_w + min(wcol, p.n - 1u) * p.ldw) / 4u;
    let k4 = p.k / 4u;
    let slabs = (p.k + 7u) / 8u;
    var acc: array<vec4<f32>, 16>;
    for (var i = 0u; i < 16u; i++) {{ acc[i] = vec4<f32>(0.0); }}
    // Slab 0 into buffer 0.
    var xv = vec4<f32>(0.0);
    var wv = vec4<f32>(0.0);
    if xrow < p.m && lq < k4 {{ xv = x4[xbase + lq]; }}
    if wcol < p.n && lq < k4 {{ let wi = wbase + lq; {wload} }}
    gt_stage(0u, lr, lq, xv, wv);
    workgroupBarrier();
    for (var s = 0u; s < slabs; s++) {{
        let buf = s % 2u;
        let more = s + 1u < slabs;
        if more {{
            let kq = (s + 1u) * 2u + lq;
            xv = vec4<f32>(0.0);
            wv = vec4<f32>(0.0);
            if xrow < p.m && kq < k4 {{ xv = x4[xbase + kq]; }}
            if wcol < p.n && kq < k4 {{ let wi = wbase + kq; {wload} }}
        }}
        for (var kk = 0u; kk < 8u; kk++) {{
            let base = (buf * 8u + kk) * 32u;
            let a0 = gt_x[base + lid.y];
            let a1 = gt_x[base + 16u + lid.y];
            let b0 = gt_w[base + lid.x];
            let b1 = gt_w[base + 16u + lid.x];
            let a = array<f32, 8>(a0.x, a0.y, a0.z, a0.w, a1.x, a1.y, a1.z, a1.w);
            for (var i = 0u; i < 8u; i++) {{
                acc[2u * i] = fma(vec4<f32>(a[i]), b0, acc[2u * i]);
                acc[2u * i + 1u] = fma(vec4<f32>(a[i]), b1, acc[2u * i + 1u]);
            }}
        }}
        if more {{ gt_stage(1u - buf, lr, lq, xv, wv); }}
        workgroupBarrier();
    }}
    for (var i = 0u; i < 8u; i++) {{
        let r = row0 + select(lid.y * 4u + i, 64u + lid.y * 4u + i - 4u, i >= 4u);
        store4(r, col0 + lid.x * 4u, acc[2u * i]);
        store4(r, col0 + 64u + lid.x * 4u, acc[2u * i + 1u]);
    }}
}}""")
w("""
// linear_gt's slabs: [buffer][k of 8][128 rows or columns as 32 vec4s], x and W transposed.
var<workgroup> gt_x: array<vec4<f32>, 512>;
var<workgroup> gt_w: array<vec4<f32>, 512>;

// Writes one invocation's loaded vec4s (4 k-values of row / column lr) into buffer `buf`.
fn gt_stage(buf: u32, lr: u32, lq: u32, xv: vec4<f32>, wv: vec4<f32>) {
    let v = lr / 4u;
    let c = lr % 4u;
    for (var j = 0u; j < 4u; j++) {
        let i = (buf * 8u + lq * 4u + j) * 32u + v;
        gt_x[i][c] = xv[j];
        gt_w[i][c] = wv[j];
    }
}""")
gt_body(False)
gt_body(True)
src = "\n".join(o).replace("__RLC__", str(C)).replace("__RLR__", str(R))
import sys
# Both files go to the folder given (the tests regenerate into a temporary one), else beside
# this script.
here = os.path.dirname(os.path.abspath(__file__))
dest = sys.argv[1] if len(sys.argv) > 1 else here
rust_dest = sys.argv[1] if len(sys.argv) > 1 else os.path.join(here, "..", "src", "gpu", "kernels")
RUST = f"""// Generated by shaders/matmul_gen.py: do not edit. The tile sizes of the kernels in
// shaders/matmul.wgsl and shaders/matmul_subgroup.wgsl, for their launcher (matmul.rs).

/// linear_rl, linear_rl4, linear_rl4c: rows per lane, output columns per workgroup.
pub const RL_ROWS: usize = {R};
pub const RL_COLS: usize = {C};
/// linear_rlw / linear_rlw16: rows per lane, output columns per workgroup.
pub const RLW_ROWS: usize = {WR};
pub const RLW_COLS: usize = {WC};
/// linear_rls / linear_rls16: rows per lane, output columns per workgroup, lanes (the
/// workgroup, which must be one subgroup).
pub const RLS_ROWS: usize = {SR};
pub const RLS_COLS: usize = {SC};
pub const RLS_LANES: usize = {SL};
/// linear_gt / linear_gt16: the square output tile per workgroup.
pub const GT_TILE: usize = {GT};
"""
open(os.path.join(rust_dest, "matmul_tiles.rs"), "w").write(RUST)
BANNER = ("// Generated by shaders/matmul_gen.py: do not edit. Change the generator, run\n"
          "// `python3 shaders/matmul_gen.py`, and commit both (a test regenerates and compares).\n")
open(os.path.join(dest, "matmul.wgsl"), "w").write(BANNER + src + "\n")
open(os.path.join(dest, "matmul_subgroup.wgsl"), "w").write(BANNER + "\n".join(so) + "\n")
