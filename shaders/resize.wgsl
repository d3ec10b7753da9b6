// Bilinear resize of NCHW planes, align_corners = true: output index i reads source coordinate
// i·(in−1)/(out−1) (0 when out = 1), blending floor and floor+1 (clamped to in−1).
//
// The coordinate is split exactly in integers (num = i·(in−1): floor = num / den, fraction =
// (num % den) / den), so the host can plan which input rows a chunk of output rows needs and the
// shader can never step outside them.

struct Params {
    h: u32,
    w: u32,
    ho: u32,
    wo: u32,
    planes: u32, // planes in this chunk
    oy0: u32,    // first output row of the chunk
    rows: u32,   // output rows in the chunk
    iy_lo: u32,  // first input row the x binding holds
    iy_hi: u32,  // one past the last input row the x binding holds
    sx: u32,
    sy: u32,
    nwg_x: u32,  // workgroups along x (the dispatch is spread over x and y)
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

override WG: u32 = 256u;

struct Tap {
    i0: u32,
    i1: u32,
    f: f32,
}

fn tap(o: u32, n_out: u32, n_in: u32) -> Tap {
    let den = max(n_out, 2u) - 1u;
    let num = o * (n_in - 1u);
    let i0 = min(num / den, n_in - 1u);
    return Tap(i0, min(i0 + 1u, n_in - 1u), f32(num % den) / f32(den));
}

@compute @workgroup_size(WG)
fn resize_bilinear(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let idx = (wid.x + wid.y * p.nwg_x) * WG + li;
    let per_plane = p.rows * p.wo;
    if (idx >= p.planes * per_plane) {
        return;
    }
    let pl = idx / per_plane;
    let rem = idx % per_plane;
    let r = rem / p.wo;
    let ox = rem % p.wo;
    let ty = tap(p.oy0 + r, p.ho, p.h);
    let tx = tap(ox, p.wo, p.w);
    let y0 = clamp(ty.i0, p.iy_lo, p.iy_hi - 1u) - p.iy_lo;
    let y1 = clamp(ty.i1, p.iy_lo, p.iy_hi - 1u) - p.iy_lo;
    let base = p.sx + pl * p.h * p.w;
    let r0 = base + y0 * p.w;
    let r1 = base + y1 * p.w;
    let fx = tx.f;
    let fy = ty.f;
    let top = x[r0 + tx.i0] * (1.0 - fx) + x[r0 + tx.i1] * fx;
    let bot = x[r1 + tx.i0] * (1.0 - fx) + x[r1 + tx.i1] * fx;
    y[p.sy + pl * p.ho * p.wo + r * p.wo + ox] = top * (1.0 - fy) + bot * fy;
}
