//! Copies that change layout: transpose, narrow, concatenate (shaders/layout.wgsl).
//!
//! All of them work on f32 and f16 storage (the output keeps the input's dtype) and split their
//! work so that each binding fits the storage-binding limit: whole slabs/rows per dispatch when
//! they fit, else blocks of rows, else pieces of one row.
use std::sync::OnceLock;

use crate::gpu::{Access, Binding, DType, Gpu, GpuError, Kernel, Result, Tensor};

const SRC: &str = include_str!("../../../shaders/layout.wgsl");
const ACCESS: &[Access] = &[Access::Read, Access::ReadWrite];
const WG: usize = 256;

fn kernel(entry: &'static str, dtype: DType) -> Kernel {
    static F16: OnceLock<String> = OnceLock::new();
    let (name, source) = match dtype {
        DType::F32 => ("layout", SRC),
        DType::F16 => (
            "layout_f16",
            F16.get_or_init(|| {
                format!(
                    "enable f16;\n{}",
                    SRC.replace("alias etype = f32;", "alias etype = f16;")
                )
            })
            .as_str(),
        ),
    };
    Kernel {
        name,
        source,
        entry,
        storage: ACCESS,
        has_params: true,
    }
}

fn err(op: &'static str, msg: String) -> GpuError {
    GpuError::Shape { op, msg }
}

fn check_dtype(gpu: &Gpu, op: &'static str, dtype: DType) -> Result<()> {
    if dtype == DType::F16 && !gpu.has_f16() {
        return Err(GpuError::MissingFeatures(format!(
            "SHADER_F16 ({op} on f16)"
        )));
    }
    Ok(())
}

/// `p` = [n_a, n_b, n_c, big_b, big_c, b0, c0]; `total` invocations.
fn launch(
    gpu: &Gpu,
    entry: &'static str,
    dtype: DType,
    src: &Binding<'_>,
    dst: &Binding<'_>,
    p: [usize; 7],
    total: usize,
) -> Result<()> {
    if total == 0 {
        return Ok(());
    }
    let grid = gpu.grid(total.div_ceil(WG) as u32);
    let mut params = [0u32; 12];
    for (d, s) in params.iter_mut().zip(p) {
        *d = s as u32;
    }
    params[7] = src.elem_shift;
    params[8] = dst.elem_shift;
    params[9] = grid[0];
    gpu.launch(
        &kernel(entry, dtype),
        &[],
        &[src, dst],
        bytemuck::cast_slice(&params),
        grid,
    )
}

pub fn transpose12(gpu: &Gpu, x: &Tensor) -> Result<Tensor> {
    const OP: &str = "transpose12";
    if x.dims() != 3 {
        return Err(err(OP, format!("{:?} (need [A, B, C])", x.shape())));
    }
    check_dtype(gpu, OP, x.dtype())?;
    let (a, b, c) = (x.dim(0), x.dim(1), x.dim(2));
    let y = Tensor::empty(gpu, &[a, c, b], x.dtype())?;
    let slab = b * c;
    if slab == 0 || a == 0 {
        return Ok(y);
    }
    let maxe = Tensor::max_binding_elems(gpu, x.dtype());
    let per = maxe / slab;
    if per >= 1 {
        for a0 in (0..a).step_by(per) {
            let na = per.min(a - a0);
            let xb = x.bind_elems(gpu, a0 * slab, na * slab)?;
            let yb = y.bind_elems(gpu, a0 * slab, na * slab)?;
            launch(
                gpu,
                OP,
                x.dtype(),
                &xb,
                &yb,
                [na, b, c, b, c, 0, 0],
                na * slab,
            )?;
        }
        return Ok(y);
    }
    // A slab is too big: (b-block × c-block) tiles, the input bound as whole rows of C for the
    // b-block and the output as whole rows of B for the c-block.
    let nb = maxe / c;
    let nc = maxe / b;
    if nb == 0 || nc == 0 {
        return Err(err(
            OP,
            format!(
                "rows of {:?} exceed the storage-binding limit of {} bytes",
                x.shape(),
                gpu.limits.max_storage_binding
            ),
        ));
    }
    for ai in 0..a {
        for b0 in (0..b).step_by(nb) {
            let lb = nb.min(b - b0);
            let xb = x.bind_elems(gpu, ai * slab + b0 * c, lb * c)?;
            for c0 in (0..c).step_by(nc) {
                let lc = nc.min(c - c0);
                let yb = y.bind_elems(gpu, ai * slab + c0 * b, lc * b)?;
                launch(
                    gpu,
                    OP,
                    x.dtype(),
                    &xb,
                    &yb,
                    [1, lb, lc, b, c, b0, c0],
                    lb * lc,
                )?;
            }
        }
    }
    Ok(y)
}

/// `dst[r, dst_col + j] = src[r, src_col + j]` for `r < rows`, `j < len`, split to fit bindings.
#[allow(clippy::too_many_arguments)]
fn copy2d(
    gpu: &Gpu,
    src: &Tensor,
    src_stride: usize,
    src_col: usize,
    dst: &Tensor,
    dst_stride: usize,
    dst_col: usize,
    rows: usize,
    len: usize,
) -> Result<()> {
    if rows == 0 || len == 0 {
        return Ok(());
    }
    let maxe = Tensor::max_binding_elems(gpu, src.dtype());
    // A block of n rows spans (n−1)·stride + len elements in each tensor.
    let per = if len <= maxe {
        ((maxe - len) / src_stride.max(dst_stride).max(1) + 1).min(rows)
    } else {
        0
    };
    if per >= 1 {
        for r0 in (0..rows).step_by(per) {
            let n = per.min(rows - r0);
            let sb = src.bind_elems(gpu, r0 * src_stride + src_col, (n - 1) * src_stride + len)?;
            let db = dst.bind_elems(gpu, r0 * dst_stride + dst_col, (n - 1) * dst_stride + len)?;
            launch(
                gpu,
                "copy2d",
                src.dtype(),
                &sb,
                &db,
                [n, len, 0, dst_stride, src_stride, 0, 0],
                n * len,
            )?;
        }
        return Ok(());
    }
    // One row is longer than a binding: pieces of each row.
    for r in 0..rows {
        for j0 in (0..len).step_by(maxe) {
            let n = maxe.min(len - j0);
            let sb = src.bind_elems(gpu, r * src_stride + src_col + j0, n)?;
            let db = dst.bind_elems(gpu, r * dst_stride + dst_col + j0, n)?;
            launch(
                gpu,
                "copy2d",
                src.dtype(),
                &sb,
                &db,
                [1, n, 0, n, n, 0, 0],
                n,
            )?;
        }
    }
    Ok(())
}

pub fn narrow1(gpu: &Gpu, x: &Tensor, start: usize, len: usize) -> Result<Tensor> {
    const OP: &str = "narrow1";
    if x.dims() < 2 || start + len > x.dim(1) {
        return Err(err(
            OP,
            format!("{:?}[:, {start}..{}]", x.shape(), start + len),
        ));
    }
    check_dtype(gpu, OP, x.dtype())?;
    let inner: usize = x.shape()[2..].iter().product();
    let mut shape = x.shape().to_vec();
    shape[1] = len;
    let y = Tensor::empty(gpu, &shape, x.dtype())?;
    let b = x.dim(1);
    copy2d(
        gpu,
        x,
        b * inner,
        start * inner,
        &y,
        len * inner,
        0,
        x.dim(0),
        len * inner,
    )?;
    Ok(y)
}

pub fn narrow_last(gpu: &Gpu, x: &Tensor, start: usize, len: usize) -> Result<Tensor> {
    const OP: &str = "narrow_last";
    let c = x.shape().last().copied().unwrap_or(1);
    if x.dims() == 0 || start + len > c {
        return Err(err(
            OP,
            format!("{:?}[.., {start}..{}]", x.shape(), start + len),
        ));
    }
    check_dtype(gpu, OP, x.dtype())?;
    let rows = x.numel().checked_div(c).unwrap_or(0);
    let mut shape = x.shape().to_vec();
    *shape.last_mut().unwrap() = len;
    let y = Tensor::empty(gpu, &shape, x.dtype())?;
    copy2d(gpu, x, c, start, &y, len, 0, rows, len)?;
    Ok(y)
}

pub fn cat1(gpu: &Gpu, parts: &[&Tensor]) -> Result<Tensor> {
    const OP: &str = "cat1";
    let first = parts.first().ok_or_else(|| err(OP, "no parts".into()))?;
    if first.dims() < 2 {
        return Err(err(OP, format!("{:?} (need rank ≥ 2)", first.shape())));
    }
    for p in parts {
        if p.dims() != first.dims()
            || p.dim(0) != first.dim(0)
            || p.shape()[2..] != first.shape()[2..]
            || p.dtype() != first.dtype()
        {
            return Err(err(
                OP,
                format!(
                    "{:?} {:?} with {:?} {:?}",
                    first.shape(),
                    first.dtype(),
                    p.shape(),
                    p.dtype()
                ),
            ));
        }
    }
    check_dtype(gpu, OP, first.dtype())?;
    let inner: usize = first.shape()[2..].iter().product();
    let total: usize = parts.iter().map(|p| p.dim(1)).sum();
    let mut shape = first.shape().to_vec();
    shape[1] = total;
    let y = Tensor::empty(gpu, &shape, first.dtype())?;
    let mut off = 0;
    for p in parts {
        let bp = p.dim(1);
        copy2d(
            gpu,
            p,
            bp * inner,
            0,
            &y,
            total * inner,
            off * inner,
            first.dim(0),
            bp * inner,
        )?;
        off += bp;
    }
    Ok(y)
}

pub fn cat_last(gpu: &Gpu, parts: &[&Tensor]) -> Result<Tensor> {
    const OP: &str = "cat_last";
    let first = parts.first().ok_or_else(|| err(OP, "no parts".into()))?;
    if first.dims() == 0 {
        return Err(err(OP, "rank-0 tensor".into()));
    }
    let lead = &first.shape()[..first.dims() - 1];
    for p in parts {
        if p.dims() != first.dims()
            || &p.shape()[..p.dims() - 1] != lead
            || p.dtype() != first.dtype()
        {
            return Err(err(
                OP,
                format!(
                    "{:?} {:?} with {:?} {:?}",
                    first.shape(),
                    first.dtype(),
                    p.shape(),
                    p.dtype()
                ),
            ));
        }
    }
    check_dtype(gpu, OP, first.dtype())?;
    let rows: usize = lead.iter().product();
    let total: usize = parts.iter().map(|p| p.dim(p.dims() - 1)).sum();
    let mut shape = first.shape().to_vec();
    *shape.last_mut().unwrap() = total;
    let y = Tensor::empty(gpu, &shape, first.dtype())?;
    let mut off = 0;
    for p in parts {
        let c = p.dim(p.dims() - 1);
        copy2d(gpu, p, c, 0, &y, total, off, rows, c)?;
        off += c;
    }
    Ok(y)
}
