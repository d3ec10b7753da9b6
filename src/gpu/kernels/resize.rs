//! Bilinear resize, align_corners = true (shaders/resize.wgsl).
//!
//! Planes are processed in chunks whose input and output both fit one storage binding; a plane
//! too large for that is split into bands of output rows, each bound with exactly the input rows
//! its taps reach.
use crate::gpu::{Access, Binding, DType, Gpu, GpuError, Kernel, Result, Tensor};

const KERNEL: Kernel = Kernel {
    name: "resize",
    source: include_str!("../../../shaders/resize.wgsl"),
    entry: "resize_bilinear",
    storage: &[Access::Read, Access::Read, Access::ReadWrite],
    has_params: true,
};
const WG: usize = 64;
/// Planes per invocation (`PPL` in resize.wgsl).
const PPL: usize = 16;

/// The taps of output `o`: (floor, floor + 1 clamped, fraction) of o·(in−1)/(out−1), split
/// exactly in integers.
fn tap(o: usize, n_out: usize, n_in: usize) -> (u32, u32, f32) {
    let den = n_out.max(2) - 1;
    let num = o * (n_in - 1);
    let i0 = (num / den).min(n_in - 1);
    (
        i0 as u32,
        (i0 + 1).min(n_in - 1) as u32,
        (num % den) as f32 / den as f32,
    )
}

fn err(msg: String) -> GpuError {
    GpuError::Shape {
        op: "resize_bilinear",
        msg,
    }
}

pub fn resize_bilinear(gpu: &Gpu, x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    if x.dims() != 4 || h == 0 || w == 0 {
        return Err(err(format!("{:?} -> {h}x{w}", x.shape())));
    }
    if x.dtype() != DType::F32 {
        return Err(err(format!("input must be f32 (got {:?})", x.dtype())));
    }
    let (n, c, hi, wi) = (x.dim(0), x.dim(1), x.dim(2), x.dim(3));
    let planes = n * c;
    let y = Tensor::empty(gpu, &[n, c, h, w], DType::F32)?;
    if planes == 0 {
        return Ok(y);
    }
    if hi == 0 || wi == 0 {
        return Err(err(format!("empty input {:?}", x.shape())));
    }
    let lim = gpu.limits.max_workgroups_per_dim as usize;
    if w.div_ceil(WG) > lim {
        return Err(err(format!("output width {w} needs too many workgroups")));
    }
    // The tap table: columns, then rows, each as (i0, i1, fraction) with the indices' bits.
    let mut table = Vec::with_capacity(3 * (w + h));
    for (o, n_out, n_in) in (0..w).map(|o| (o, w, wi)).chain((0..h).map(|o| (o, h, hi))) {
        let (a, b, f) = tap(o, n_out, n_in);
        table.extend([f32::from_bits(a), f32::from_bits(b), f]);
    }
    let taps = Tensor::from_f32(gpu, &table, &[table.len()])?;
    let maxe = Tensor::max_binding_elems(gpu, DType::F32);
    if table.len() > maxe {
        return Err(err(format!("tap table for {h}x{w} exceeds a binding")));
    }
    let (pin, pout) = (hi * wi, h * w);
    let per_chunk = (maxe / pin.max(pout)).min(planes).min(lim);
    if per_chunk >= 1 && h <= lim {
        for p0 in (0..planes).step_by(per_chunk) {
            let np = per_chunk.min(planes - p0);
            let xb = x.bind_elems(gpu, p0 * pin, np * pin)?;
            let yb = y.bind_elems(gpu, p0 * pout, np * pout)?;
            let tb = taps.bind(gpu)?;
            launch(gpu, &xb, &tb, &yb, [hi, wi, h, w, 0], 0, [w, h, np])?;
        }
        return Ok(y);
    }
    // One plane does not fit: bands of output rows.
    if wi * 2 > maxe || w > maxe {
        return Err(err(format!(
            "rows of {:?} -> {h}x{w} exceed the storage-binding limit of {} bytes",
            x.shape(),
            gpu.limits.max_storage_binding
        )));
    }
    for p in 0..planes {
        let mut oy0 = 0;
        while oy0 < h {
            // The largest band whose input rows [lo, hi) and output rows fit.
            let mut rows = (maxe / w).min(h - oy0).min(lim);
            let (lo, hi_row) = loop {
                let lo = tap(oy0, h, hi).0 as usize;
                let hi_row = tap(oy0 + rows - 1, h, hi).1 as usize + 1;
                if (hi_row - lo) * wi <= maxe || rows == 1 {
                    break (lo, hi_row);
                }
                rows = rows.div_ceil(2);
            };
            if (hi_row - lo) * wi > maxe {
                return Err(err(format!(
                    "one output row of {:?} needs too many input rows",
                    x.shape()
                )));
            }
            let xb = x.bind_elems(gpu, p * pin + lo * wi, (hi_row - lo) * wi)?;
            let yb = y.bind_elems(gpu, p * pout + oy0 * w, rows * w)?;
            // The band's row taps start at row oy0 of the table.
            let tb = taps.bind_elems(gpu, 0, table.len())?;
            launch(gpu, &xb, &tb, &yb, [hi, wi, rows, w, lo], oy0, [w, rows, 1])?;
            oy0 += rows;
        }
    }
    Ok(y)
}

/// `g` = [h, w, rows in the output binding, wo, first input row held]; `row0` = the first
/// output row (its taps' offset in the table); `grid` = [wo, rows, planes].
fn launch(
    gpu: &Gpu,
    xb: &Binding<'_>,
    tb: &Binding<'_>,
    yb: &Binding<'_>,
    g: [usize; 5],
    row0: usize,
    grid: [usize; 3],
) -> Result<()> {
    let params: [u32; 10] = [
        g[0] as u32,
        g[1] as u32,
        g[2] as u32,
        g[3] as u32,
        g[4] as u32,
        xb.elem_shift,
        yb.elem_shift,
        tb.elem_shift,
        tb.elem_shift + 3 * (g[3] + row0) as u32,
        grid[2] as u32,
    ];
    gpu.launch(
        &KERNEL,
        &[],
        &[xb, tb, yb],
        bytemuck::cast_slice(&params),
        [
            grid[0].div_ceil(WG) as u32,
            grid[1] as u32,
            grid[2].div_ceil(PPL) as u32,
        ],
    )
}
