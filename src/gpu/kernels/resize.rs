//! Bilinear resize, align_corners = true (shaders/resize.wgsl).
//!
//! Planes are processed in chunks whose input and output both fit one storage binding; a plane
//! too large for that is split into bands of output rows, each bound with exactly the input rows
//! its taps reach.
use crate::gpu::{Access, DType, Gpu, GpuError, Kernel, Result, Tensor};

const KERNEL: Kernel = Kernel {
    name: "resize",
    source: include_str!("../../../shaders/resize.wgsl"),
    entry: "resize_bilinear",
    storage: &[Access::Read, Access::ReadWrite],
    has_params: true,
};
const WG: usize = 256;

/// First source index of output `o` (the shader's integer split of o·(in−1)/(out−1)).
fn src0(o: usize, n_out: usize, n_in: usize) -> usize {
    let den = n_out.max(2) - 1;
    (o * (n_in - 1) / den).min(n_in - 1)
}

pub fn resize_bilinear(gpu: &Gpu, x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    const OP: &str = "resize_bilinear";
    if x.dims() != 4 || h == 0 || w == 0 {
        return Err(GpuError::Shape {
            op: OP,
            msg: format!("{:?} -> {h}x{w}", x.shape()),
        });
    }
    if x.dtype() != DType::F32 {
        return Err(GpuError::Shape {
            op: OP,
            msg: format!("input must be f32 (got {:?})", x.dtype()),
        });
    }
    let (n, c, hi, wi) = (x.dim(0), x.dim(1), x.dim(2), x.dim(3));
    let planes = n * c;
    let y = Tensor::empty(gpu, &[n, c, h, w], DType::F32)?;
    if planes == 0 {
        return Ok(y);
    }
    if hi == 0 || wi == 0 {
        return Err(GpuError::Shape {
            op: OP,
            msg: format!("empty input {:?}", x.shape()),
        });
    }
    let maxe = Tensor::max_binding_elems(gpu, DType::F32);
    let (pin, pout) = (hi * wi, h * w);
    let per_chunk = (maxe / pin.max(pout)).min(planes);
    if per_chunk >= 1 {
        for p0 in (0..planes).step_by(per_chunk) {
            let np = per_chunk.min(planes - p0);
            let xb = x.bind_elems(gpu, p0 * pin, np * pin)?;
            let yb = y.bind_elems(gpu, p0 * pout, np * pout)?;
            launch(gpu, &xb, &yb, [hi, wi, h, w, np, 0, h, 0, hi])?;
        }
        return Ok(y);
    }
    // One plane does not fit: bands of output rows.
    if wi * 2 > maxe || w > maxe {
        return Err(GpuError::Shape {
            op: OP,
            msg: format!(
                "rows of {:?} -> {h}x{w} exceed the storage-binding limit of {} bytes",
                x.shape(),
                gpu.limits.max_storage_binding
            ),
        });
    }
    for p in 0..planes {
        let mut oy0 = 0;
        while oy0 < h {
            // The largest band whose input rows [lo, hi) and output rows fit.
            let mut rows = (maxe / w).min(h - oy0);
            let (lo, hi_row) = loop {
                let lo = src0(oy0, h, hi);
                let hi_row = (src0(oy0 + rows - 1, h, hi) + 2).min(hi);
                if (hi_row - lo) * wi <= maxe || rows == 1 {
                    break (lo, hi_row);
                }
                rows = rows.div_ceil(2);
            };
            if (hi_row - lo) * wi > maxe {
                return Err(GpuError::Shape {
                    op: OP,
                    msg: format!(
                        "one output row of {:?} needs too many input rows",
                        x.shape()
                    ),
                });
            }
            let xb = x.bind_elems(gpu, p * pin + lo * wi, (hi_row - lo) * wi)?;
            let yb = y.bind_elems(gpu, p * pout + oy0 * w, rows * w)?;
            launch(gpu, &xb, &yb, [hi, wi, h, w, 1, oy0, rows, lo, hi_row])?;
            oy0 += rows;
        }
    }
    Ok(y)
}

/// `g` = [h, w, ho, wo, planes, oy0, rows, iy_lo, iy_hi].
fn launch(
    gpu: &Gpu,
    xb: &crate::gpu::Binding<'_>,
    yb: &crate::gpu::Binding<'_>,
    g: [usize; 9],
) -> Result<()> {
    let total = g[4] * g[6] * g[3];
    let grid = gpu.grid(total.div_ceil(WG) as u32);
    let mut params = [0u32; 12];
    for (d, s) in params.iter_mut().zip(g) {
        *d = s as u32;
    }
    params[9] = xb.elem_shift;
    params[10] = yb.elem_shift;
    params[11] = grid[0];
    gpu.launch(&KERNEL, &[], &[xb, yb], bytemuck::cast_slice(&params), grid)
}
