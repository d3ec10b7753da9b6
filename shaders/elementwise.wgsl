// Elementwise kernels: unary activations, same-shape binary ops, broadcast add, scalar affine,
// and the f16 → f32 widening the launchers use for small f16 parameter tensors.
// One invocation per element; the launcher splits tensors larger than one storage binding into
// binding-sized slices and passes each slice's element shifts.

struct Params {
    n: u32,          // elements in this slice
    op: u32,         // Unary / Binary discriminant
    shift_x: u32,    // element shift of x's (or a's) binding
    shift_y: u32,    // element shift of b's / e's binding
    shift_out: u32,
    period: u32,     // add_broadcast: e.numel()
    phase: u32,      // add_broadcast: (slice start) % period
    row_groups: u32, // workgroups per grid row (Gpu::grid)
    a: f32,
    b: f32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> y: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var<uniform> p: Params;

const SQRT1_2: f32 = 0.70710678118654752;
const TWO_OVER_SQRT_PI: f32 = 1.1283791670955126;

// erf in f32 to about 1e-7 absolute: Maclaurin series where it converges fast (|x| < 0.5, next
// term < 2e-8), otherwise the Chebyshev-fitted erfc of Numerical Recipes (fractional error
// < 1.2e-7), which stays accurate in the tails where 1 − erf is tiny.
fn erf_f32(x: f32) -> f32 {
    let z = abs(x);
    if z < 0.5 {
        let x2 = x * x;
        let s = 1.0 + x2 * (-1.0 / 3.0 + x2 * (1.0 / 10.0 + x2 * (-1.0 / 42.0 + x2 * (1.0 / 216.0 + x2 * (-1.0 / 1320.0)))));
        return TWO_OVER_SQRT_PI * x * s;
    }
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 + t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let erfc = t * exp(-z * z + poly);
    return sign(x) * (1.0 - erfc);
}

fn gelu(v: f32) -> f32 {
    return 0.5 * v * (1.0 + erf_f32(v * SQRT1_2));
}

// expm1 without the cancellation of exp(x) − 1 near 0 (Kahan's trick: the rounding error of
// u = exp(x) cancels in (u − 1) / log(u)).
fn expm1_f32(v: f32) -> f32 {
    let u = exp(v);
    if u == 1.0 {
        return v;
    }
    let um1 = u - 1.0;
    if um1 == -1.0 {
        return -1.0;
    }
    if abs(v) > 1.0 {
        return um1;
    }
    return um1 * v / log(u);
}

fn apply_unary(v: f32, op: u32) -> f32 {
    switch op {
        case 0u: { return gelu(v); }
        case 1u: { return max(v, 0.0); }
        case 2u: { return v / (1.0 + exp(-v)); }
        case 3u: { return exp(v); }
        case 4u: { return 1.0 + exp(v); }
        default: { return sign(v) * expm1_f32(abs(v)); }
    }
}

fn index(wid: vec3<u32>, lid: vec3<u32>) -> u32 {
    return (wid.x + wid.y * p.row_groups) * 256u + lid.x;
}

@compute @workgroup_size(256)
fn unary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = index(wid, lid);
    if i >= p.n { return; }
    out[p.shift_out + i] = apply_unary(x[p.shift_x + i], p.op);
}

@compute @workgroup_size(256)
fn binary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = index(wid, lid);
    if i >= p.n { return; }
    let a = x[p.shift_x + i];
    let b = y[p.shift_y + i];
    var r: f32;
    switch p.op {
        case 0u: { r = a + b; }
        case 1u: { r = a - b; }
        default: { r = a * b; }
    }
    out[p.shift_out + i] = r;
}

@compute @workgroup_size(256)
fn add_broadcast(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = index(wid, lid);
    if i >= p.n { return; }
    out[p.shift_out + i] = x[p.shift_x + i] + y[p.shift_y + (p.phase + i) % p.period];
}

@compute @workgroup_size(256)
fn affine(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = index(wid, lid);
    if i >= p.n { return; }
    out[p.shift_out + i] = fma(p.a, x[p.shift_x + i], p.b);
}

// f16 storage → f32. The f16 tensor is bound through `x` and read as raw 32-bit words (a bitcast
// moves bits, it does no float arithmetic), so this works without the f16 shader extension.
// shift_x counts f16 elements.
@compute @workgroup_size(256)
fn widen_f16(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = index(wid, lid);
    if i >= p.n { return; }
    let e = p.shift_x + i;
    let pair = unpack2x16float(bitcast<u32>(x[e >> 1u]));
    out[p.shift_out + i] = select(pair.x, pair.y, (e & 1u) == 1u);
}
