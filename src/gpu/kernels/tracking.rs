//! The track head's operations (shaders/tracking.wgsl): bilinear point samples, correlation
//! windows, 2×2 average pooling and cross-attention, with the shape checks (and errors) of
//! their host references in `ops::tracking`.
//!
//! Each launcher binds batch (or frame) ranges that fit the storage-binding limit, spreads its
//! workgroups over x and y so no dispatch dimension exceeds the device limit, and keeps every
//! invocation's loop trips far below Mesa 22.3's 65,535 cap.
use super::elementwise::{as_f32, shape_err, slices};
use crate::gpu::{Access, DType, Gpu, GpuError, Kernel, Result, Tensor};
use crate::ops::{OpError, Padding, tracking};

const SRC: &str = include_str!("../../../shaders/tracking.wgsl");

const fn kernel(name: &'static str, entry: &'static str, storage: &'static [Access]) -> Kernel {
    Kernel {
        name,
        source: SRC,
        entry,
        storage,
        has_params: true,
    }
}

const SAMPLE: Kernel = kernel(
    "tracking.sample_points",
    "sample_points",
    &[Access::Read, Access::Read, Access::ReadWrite],
);
const CORR_ACCESS: &[Access] = &[Access::Read, Access::Read, Access::Read, Access::ReadWrite];
const CORR: Kernel = kernel("tracking.corr_windows", "corr_windows", CORR_ACCESS);
const CORR4: Kernel = kernel("tracking.corr_windows4", "corr_windows4", CORR_ACCESS);
const POOL_ACCESS: &[Access] = &[Access::Read, Access::ReadWrite];
const POOL: Kernel = kernel("tracking.avg_pool2", "avg_pool2", POOL_ACCESS);
const POOL4: Kernel = kernel("tracking.avg_pool2_4", "avg_pool2_4", POOL_ACCESS);
const ATTN_ACCESS: &[Access] = &[Access::Read, Access::Read, Access::ReadWrite];
const ATTN: Kernel = kernel("tracking.cross_attention", "cross_attention", ATTN_ACCESS);
const ATTN4: Kernel = kernel("tracking.cross_attention4", "cross_attention4", ATTN_ACCESS);

/// Invocations per workgroup (`WG` in tracking.wgsl).
const WG: usize = 64;
/// Loop trips one invocation may run: well under Mesa 22.3's 65,535, counting every loop as if
/// the compiler unrolled none of them.
const TRIP_BUDGET: usize = 48_000;
/// Largest head_dim `cross_attention` holds in registers (`MAX_D` in tracking.wgsl).
pub const MAX_HEAD_DIM: usize = 128;

/// The host reference's shape errors, as the GPU's.
fn op_err(e: OpError) -> GpuError {
    match e {
        OpError::Shape { op, msg } => GpuError::Shape { op, msg },
        e => GpuError::Validation(e.to_string()),
    }
}

fn u32_of(op: &'static str, v: usize) -> Result<u32> {
    u32::try_from(v).map_err(|_| shape_err(op, format!("{v} exceeds the kernel's 32-bit indices")))
}

/// Items per launch so that `per_item` elements of each operand fit one binding.
fn items_per_binding(gpu: &Gpu, op: &'static str, per_item: &[usize]) -> Result<usize> {
    let max = Tensor::max_binding_elems(gpu, DType::F32);
    let worst = per_item.iter().copied().max().unwrap_or(1).max(1);
    if worst > max {
        return Err(shape_err(
            op,
            format!("one batch needs {worst} values in a binding; the device binds at most {max}"),
        ));
    }
    Ok(max / worst)
}

fn params(words: &[u32]) -> Vec<u8> {
    let mut v: Vec<u8> = bytemuck::cast_slice(words).to_vec();
    v.resize(v.len().div_ceil(16) * 16, 0);
    v
}

/// Launches `k` with one invocation per item of `0..total`, spread over x and y; `words` are
/// the parameters before `row_groups`, `tail` those after it.
#[allow(clippy::too_many_arguments)]
fn launch_linear(
    gpu: &Gpu,
    k: &Kernel,
    op: &'static str,
    storage: &[&crate::gpu::Binding<'_>],
    total: usize,
    words: &[u32],
    tail: &[u32],
) -> Result<()> {
    let grid = gpu.grid(u32_of(op, total.div_ceil(WG))?);
    let mut w = words.to_vec();
    w.push(grid[0]);
    w.extend_from_slice(tail);
    gpu.launch(k, &[], storage, &params(&w), grid)
}

/// Bilinear samples of `map` `[B, H, W, C]` at `points` `[B, P, 2]` → `[B, P, C]`.
pub fn sample_points(gpu: &Gpu, map: &Tensor, points: &Tensor, padding: Padding) -> Result<Tensor> {
    const OP: &str = "sample_points";
    let (b, h, w, c, p) =
        tracking::sample_points_shapes(map.shape(), points.shape()).map_err(op_err)?;
    let out = Tensor::empty(gpu, &[b, p, c], DType::F32)?;
    if p == 0 {
        return Ok(out);
    }
    let (map, points) = (as_f32(gpu, map)?, as_f32(gpu, points)?);
    let per = items_per_binding(gpu, OP, &[h * w * c, p * 2, p * c])?;
    for (b0, nb) in slices(b, per) {
        let bm = map.bind_elems(gpu, b0 * h * w * c, nb * h * w * c)?;
        let bp = points.bind_elems(gpu, b0 * p * 2, nb * p * 2)?;
        let bo = out.bind_elems(gpu, b0 * p * c, nb * p * c)?;
        let total = nb * p * c;
        let words = [
            u32_of(OP, h)?,
            u32_of(OP, w)?,
            u32_of(OP, c)?,
            u32_of(OP, p)?,
            u32_of(OP, total)?,
            u32::from(padding == Padding::Border),
            bm.elem_shift,
            bp.elem_shift,
            bo.elem_shift,
        ];
        launch_linear(gpu, &SAMPLE, OP, &[&bm, &bp, &bo], total, &words, &[])?;
    }
    Ok(out)
}

/// One pyramid level's correlation windows (see [`tracking::corr_windows`]): `map`
/// `[S, H, W, C]`, `feats` `[N, S, C]`, `coords` `[N, S, 2]` → `[N, S, (2r + 1)²]`. Launched per
/// range of frames whose maps fit one binding; the track operands are bound whole.
pub fn corr_windows(
    gpu: &Gpu,
    map: &Tensor,
    feats: &Tensor,
    coords: &Tensor,
    radius: usize,
    scale: f32,
) -> Result<Tensor> {
    const OP: &str = "corr_windows";
    let (s, h, w, c, n) = tracking::corr_windows_shapes(map.shape(), feats.shape(), coords.shape())
        .map_err(op_err)?;
    let side = 2 * radius + 1;
    let out = Tensor::empty(gpu, &[n, s, side * side], DType::F32)?;
    if n == 0 {
        return Ok(out);
    }
    // Each invocation walks 2r + 2 grid rows of C channels.
    if (side + 1) * (c + 1) > TRIP_BUDGET {
        return Err(shape_err(
            OP,
            format!("radius {radius} with {c} channels exceeds the kernel's loop budget"),
        ));
    }
    let (map, feats, coords) = (as_f32(gpu, map)?, as_f32(gpu, feats)?, as_f32(gpu, coords)?);
    items_per_binding(gpu, OP, &[feats.numel(), coords.numel(), out.numel()])?;
    let bf = feats.bind(gpu)?;
    let bc = coords.bind(gpu)?;
    let bo = out.bind(gpu)?;
    let frames_per = items_per_binding(gpu, OP, &[h * w * c])?;
    let inv_sqrt_c = 1.0 / (c as f32).sqrt();
    for (s0, ns) in slices(s, frames_per) {
        let bm = map.bind_elems(gpu, s0 * h * w * c, ns * h * w * c)?;
        let vec4 = c.is_multiple_of(4)
            && bm.elem_shift.is_multiple_of(4)
            && bf.elem_shift.is_multiple_of(4);
        let (k, lanes) = if vec4 { (&CORR4, 4) } else { (&CORR, 1) };
        let total = n * ns * side;
        let words = [
            u32_of(OP, h)?,
            u32_of(OP, w)?,
            u32_of(OP, c / lanes)?,
            u32_of(OP, s)?,
            u32_of(OP, s0)?,
            u32_of(OP, ns)?,
            u32_of(OP, radius)?,
            u32_of(OP, total)?,
            bm.elem_shift / lanes as u32,
            bf.elem_shift / lanes as u32,
            bc.elem_shift,
            bo.elem_shift,
        ];
        let tail = [scale.to_bits(), inv_sqrt_c.to_bits(), 0];
        launch_linear(gpu, k, OP, &[&bm, &bf, &bc, &bo], total, &words, &tail)?;
    }
    Ok(out)
}

/// 2×2 average pooling, stride 2, of `[B, H, W, C]` → `[B, ⌊H/2⌋, ⌊W/2⌋, C]`.
pub fn avg_pool2(gpu: &Gpu, map: &Tensor) -> Result<Tensor> {
    const OP: &str = "avg_pool2";
    let os = tracking::avg_pool2_shape(map.shape()).map_err(op_err)?;
    let (b, h, w, c) = (map.dim(0), map.dim(1), map.dim(2), map.dim(3));
    let (ho, wo) = (os[1], os[2]);
    let out = Tensor::empty(gpu, &os, DType::F32)?;
    let map = as_f32(gpu, map)?;
    let per = items_per_binding(gpu, OP, &[h * w * c])?;
    for (b0, nb) in slices(b, per) {
        let bi = map.bind_elems(gpu, b0 * h * w * c, nb * h * w * c)?;
        let bo = out.bind_elems(gpu, b0 * ho * wo * c, nb * ho * wo * c)?;
        let vec4 = c.is_multiple_of(4)
            && bi.elem_shift.is_multiple_of(4)
            && bo.elem_shift.is_multiple_of(4);
        let (k, lanes) = if vec4 { (&POOL4, 4) } else { (&POOL, 1) };
        // One invocation per output pixel; each loops over the channels.
        let total = nb * ho * wo;
        if c / lanes > TRIP_BUDGET {
            return Err(shape_err(
                OP,
                format!("{c} channels exceed the kernel's loop budget"),
            ));
        }
        let words = [
            u32_of(OP, h)?,
            u32_of(OP, w)?,
            u32_of(OP, c / lanes)?,
            u32_of(OP, ho)?,
            u32_of(OP, wo)?,
            u32_of(OP, total)?,
            bi.elem_shift / lanes as u32,
            bo.elem_shift / lanes as u32,
        ];
        launch_linear(gpu, k, OP, &[&bi, &bo], total, &words, &[])?;
    }
    Ok(out)
}

/// Multi-head attention of `q` `[B, Lq, C]` over `kv` `[B, Lk, 2C]` (keys then values) →
/// `[B, Lq, C]`: one invocation per (batch, head, query), or per 4 queries where head_dim
/// and the bindings allow vec4 loads.
pub fn cross_attention(gpu: &Gpu, q: &Tensor, kv: &Tensor, heads: usize) -> Result<Tensor> {
    const OP: &str = "cross_attention";
    let (b, lq, lk, c, d) =
        tracking::cross_attention_shapes(q.shape(), kv.shape(), heads).map_err(op_err)?;
    if d > MAX_HEAD_DIM {
        return Err(shape_err(
            OP,
            format!("head_dim {d} exceeds the kernel's {MAX_HEAD_DIM}"),
        ));
    }
    // Per block of 4 keys: d trips for the scores and d for the values, plus q and the output.
    if lk.div_ceil(4) * (2 * d + 1) + 2 * d > TRIP_BUDGET {
        return Err(shape_err(
            OP,
            format!("{lk} keys of head_dim {d} exceed the kernel's loop budget"),
        ));
    }
    let out = Tensor::empty(gpu, &[b, lq, c], DType::F32)?;
    if b == 0 || lq == 0 {
        return Ok(out);
    }
    let (q, kv) = (as_f32(gpu, q)?, as_f32(gpu, kv)?);
    let per = items_per_binding(gpu, OP, &[lq * c, lk * 2 * c])?;
    let scale = 1.0 / (d as f32).sqrt();
    for (b0, nb) in slices(b, per) {
        let bq = q.bind_elems(gpu, b0 * lq * c, nb * lq * c)?;
        let bkv = kv.bind_elems(gpu, b0 * lk * 2 * c, nb * lk * 2 * c)?;
        let bo = out.bind_elems(gpu, b0 * lq * c, nb * lq * c)?;
        let vec4 = d.is_multiple_of(4)
            && [&bq, &bkv, &bo]
                .iter()
                .all(|x| x.elem_shift.is_multiple_of(4));
        // The vec4 kernel takes 4 queries per invocation.
        let (k, lanes, per_inv) = if vec4 { (&ATTN4, 4, 4) } else { (&ATTN, 1, 1) };
        let total = nb * heads * lq.div_ceil(per_inv);
        let words = [
            u32_of(OP, lq)?,
            u32_of(OP, lk)?,
            u32_of(OP, c / lanes)?,
            u32_of(OP, d / lanes)?,
            u32_of(OP, heads)?,
            u32_of(OP, total)?,
            bq.elem_shift / lanes as u32,
            bkv.elem_shift / lanes as u32,
            bo.elem_shift / lanes as u32,
        ];
        launch_linear(
            gpu,
            k,
            OP,
            &[&bq, &bkv, &bo],
            total,
            &words,
            &[scale.to_bits(), 0],
        )?;
    }
    Ok(out)
}
