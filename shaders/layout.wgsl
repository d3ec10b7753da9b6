// Layout copies: [A, B, C] → [A, C, B] transposes and strided 2-D block copies (narrow, cat).
// The element type is an alias so the launcher can run the same copies on f16 storage
// (it switches the alias and prepends `enable f16;`).

alias etype = f32;

struct Params {
    // transpose12: n_a slabs of an (n_b × n_c) block; copy2d: rows × len.
    n_a: u32,
    n_b: u32,
    n_c: u32,
    big_b: u32,  // B: output row length (transpose12) / destination row stride (copy2d)
    big_c: u32,  // C: input row length (transpose12) / source row stride (copy2d)
    b0: u32,     // first b of the block (transpose12)
    c0: u32,     // first c of the block (transpose12)
    sx: u32,
    sy: u32,
    nwg_x: u32,
}

@group(0) @binding(0) var<storage, read> src: array<etype>;
@group(0) @binding(1) var<storage, read_write> dst: array<etype>;
@group(0) @binding(2) var<uniform> p: Params;

override WG: u32 = 256u;

// The src binding starts at x[a0, b0, 0] and covers n_b rows of C; the dst binding starts at
// y[a0, c0, 0] and covers n_c rows of B. With whole slabs (b0 = c0 = 0) a slab is B·C apart in
// both. Output order (b fastest) keeps the stores contiguous.
@compute @workgroup_size(WG)
fn transpose12(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let idx = (wid.x + wid.y * p.nwg_x) * WG + li;
    let per_a = p.n_b * p.n_c;
    if (idx >= p.n_a * per_a) {
        return;
    }
    let a = idx / per_a;
    let rem = idx % per_a;
    let c = rem / p.n_b;
    let b = rem % p.n_b;
    let slab = a * p.big_b * p.big_c;
    dst[p.sy + slab + c * p.big_b + p.b0 + b] = src[p.sx + slab + b * p.big_c + p.c0 + c];
}

// dst[r·big_b + j] = src[r·big_c + j] for r < n_a rows, j < n_b (the bindings start at the
// first element of the block in each tensor).
@compute @workgroup_size(WG)
fn copy2d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let idx = (wid.x + wid.y * p.nwg_x) * WG + li;
    if (idx >= p.n_a * p.n_b) {
        return;
    }
    let r = idx / p.n_b;
    let j = idx % p.n_b;
    dst[p.sy + r * p.big_b + j] = src[p.sx + r * p.big_c + j];
}
