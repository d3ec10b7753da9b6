//! Token mean, L2 normalisation and the N×N similarity (Gram) matrix (shaders/reduce.wgsl).
//!
//! Every launcher binds only ranges that fit the storage-binding limit (frames for `mean1`, rows
//! for `l2_normalize`, row blocks for `gram`) and keeps each invocation's loop trips far below
//! Mesa 22.3's 65,535 cap by splitting long reductions into accumulating launches.
use crate::gpu::{Access, DType, Gpu, GpuError, Kernel, Result, Tensor};

const SOURCE: &str = include_str!("../../../shaders/reduce.wgsl");

const MEAN1: Kernel = Kernel {
    name: "reduce.mean1",
    source: SOURCE,
    entry: "mean1",
    storage: &[Access::Read, Access::ReadWrite],
    has_params: true,
};
const L2: Kernel = Kernel {
    name: "reduce.l2_normalize",
    source: SOURCE,
    entry: "l2_normalize",
    storage: &[Access::Read, Access::ReadWrite],
    has_params: true,
};
const GRAM: Kernel = Kernel {
    name: "reduce.gram",
    source: SOURCE,
    entry: "gram",
    storage: &[Access::Read, Access::Read, Access::ReadWrite],
    has_params: true,
};

/// Loop trips one invocation may run per launch (well below the 65,535 cap).
const MAX_TRIPS: usize = 16_384;
/// gram tile: 8 lanes × 16 rows by 16 columns per workgroup.
const GRAM_TILE_ROWS: usize = 128;
const GRAM_TILE_COLS: usize = 16;

fn need_f32(op: &'static str, t: &Tensor) -> Result<()> {
    if t.dtype() != DType::F32 {
        return Err(GpuError::Shape {
            op,
            msg: format!("needs an f32 tensor, got {:?}", t.dtype()),
        });
    }
    Ok(())
}

fn u32_of(op: &'static str, v: usize) -> Result<u32> {
    u32::try_from(v).map_err(|_| GpuError::Shape {
        op,
        msg: format!("{v} exceeds the 32-bit index range of the kernel"),
    })
}

fn params(words: &[u32]) -> Vec<u8> {
    let mut v: Vec<u8> = bytemuck::cast_slice(words).to_vec();
    v.resize(v.len().div_ceil(16) * 16, 0);
    v
}

/// Mean over axis 1 of `[A, B, C]` → `[A, C]`.
pub fn mean1(gpu: &Gpu, x: &Tensor) -> Result<Tensor> {
    need_f32("mean1", x)?;
    if x.dims() != 3 || x.dim(1) == 0 {
        return Err(GpuError::Shape {
            op: "mean1",
            msg: format!("needs [A, B, C] with B ≥ 1, got {:?}", x.shape()),
        });
    }
    let (a, b, c) = (x.dim(0), x.dim(1), x.dim(2));
    let out = Tensor::empty(gpu, &[a, c], DType::F32)?;
    if a == 0 || c == 0 {
        return Ok(out);
    }
    let max_elems = Tensor::max_binding_elems(gpu, DType::F32);
    // A launch sums rows b0..b1 of frames f0..f0+nf: its x range is (nf − 1)·B·C + (b1 − b0)·C.
    let b_step = MAX_TRIPS.min(b).min((max_elems / c).max(1));
    if b_step * c > max_elems {
        return Err(GpuError::Shape {
            op: "mean1",
            msg: format!("one token row of {c} channels exceeds the binding limit"),
        });
    }
    let inv_len = 1.0f32 / b as f32;
    for b0 in (0..b).step_by(b_step) {
        let bl = b_step.min(b - b0);
        let frames_per = if a == 1 {
            1
        } else {
            (1 + (max_elems - bl * c) / (b * c)).min(a)
        };
        for f0 in (0..a).step_by(frames_per) {
            let nf = frames_per.min(a - f0);
            let xs = x.bind_elems(gpu, (f0 * b + b0) * c, (nf - 1) * b * c + bl * c)?;
            let os = out.bind_elems(gpu, f0 * c, nf * c)?;
            let n = nf * c;
            let p = params(&[
                u32_of("mean1", nf)?,
                u32_of("mean1", b)?,
                u32_of("mean1", c)?,
                xs.elem_shift,
                os.elem_shift,
                u32_of("mean1", b0)?,
                u32_of("mean1", b0 + bl)?,
                u32::from(b0 > 0),
                inv_len.to_bits(),
                0,
                0,
                0,
            ]);
            gpu.launch(
                &MEAN1,
                &[],
                &[&xs, &os],
                &p,
                gpu.grid(u32_of("mean1", n.div_ceil(64))?),
            )?;
        }
    }
    Ok(out)
}

/// Rows divided by `max(‖row‖₂, 1e-12)` (F.normalize) over the last axis.
pub fn l2_normalize(gpu: &Gpu, x: &Tensor) -> Result<Tensor> {
    need_f32("l2_normalize", x)?;
    if x.dims() == 0 {
        return Err(GpuError::Shape {
            op: "l2_normalize",
            msg: "needs at least one axis".into(),
        });
    }
    let c = *x.shape().last().unwrap();
    let rows = x.numel().checked_div(c).unwrap_or(0);
    let out = Tensor::empty(gpu, x.shape(), DType::F32)?;
    if rows == 0 {
        return Ok(out);
    }
    let max_elems = Tensor::max_binding_elems(gpu, DType::F32);
    if c > max_elems {
        return Err(GpuError::Shape {
            op: "l2_normalize",
            msg: format!("a row of {c} values exceeds the binding limit"),
        });
    }
    if c.div_ceil(64) > MAX_TRIPS {
        return Err(GpuError::Shape {
            op: "l2_normalize",
            msg: format!("rows of {c} values exceed the kernel's loop budget"),
        });
    }
    let rows_per = (max_elems / c).min(rows);
    for r0 in (0..rows).step_by(rows_per) {
        let nr = rows_per.min(rows - r0);
        let xs = x.bind_elems(gpu, r0 * c, nr * c)?;
        let os = out.bind_elems(gpu, r0 * c, nr * c)?;
        let p = params(&[
            u32_of("l2", nr)?,
            u32_of("l2", c)?,
            xs.elem_shift,
            os.elem_shift,
        ]);
        gpu.launch(&L2, &[], &[&xs, &os], &p, gpu.grid(u32_of("l2", nr)?))?;
    }
    Ok(out)
}

/// `x · xᵀ` for `x` `[N, d]` → `[N, N]`, as one tensor (it must fit one buffer); row blocks are
/// launched so each output binding fits the binding limit.
pub fn gram(gpu: &Gpu, x: &Tensor) -> Result<Tensor> {
    need_f32("gram", x)?;
    if x.dims() != 2 {
        return Err(GpuError::Shape {
            op: "gram",
            msg: format!("needs [N, d], got {:?}", x.shape()),
        });
    }
    let n = x.dim(0);
    let out = Tensor::empty(gpu, &[n, n], DType::F32)?;
    if n == 0 {
        return Ok(out);
    }
    let max_elems = Tensor::max_binding_elems(gpu, DType::F32);
    let rows_per = (max_elems / n).clamp(1, n);
    for r0 in (0..n).step_by(rows_per) {
        let nr = rows_per.min(n - r0);
        gram_into(gpu, x, r0, nr, 0, n, &out, r0 * n, n)?;
    }
    Ok(out)
}

/// One block of the Gram matrix: `out[i, j] = x[row0 + i] · x[col0 + j]` for `out` `[rows, cols]`.
pub fn gram_block(
    gpu: &Gpu,
    x: &Tensor,
    row0: usize,
    rows: usize,
    col0: usize,
    cols: usize,
    out: &Tensor,
) -> Result<()> {
    need_f32("gram", out)?;
    if out.numel() != rows * cols {
        return Err(GpuError::Shape {
            op: "gram",
            msg: format!("output {:?} for a {rows}×{cols} block", out.shape()),
        });
    }
    gram_into(gpu, x, row0, rows, col0, cols, out, 0, cols)
}

#[allow(clippy::too_many_arguments)]
fn gram_into(
    gpu: &Gpu,
    x: &Tensor,
    row0: usize,
    rows: usize,
    col0: usize,
    cols: usize,
    out: &Tensor,
    out_first: usize,
    ldc: usize,
) -> Result<()> {
    need_f32("gram", x)?;
    if x.dims() != 2 || row0 + rows > x.dim(0) || col0 + cols > x.dim(0) {
        return Err(GpuError::Shape {
            op: "gram",
            msg: format!(
                "rows {row0}..{} and columns {col0}..{} of x {:?}",
                row0 + rows,
                col0 + cols,
                x.shape()
            ),
        });
    }
    if rows == 0 || cols == 0 {
        return Ok(());
    }
    let d = x.dim(1);
    let max_elems = Tensor::max_binding_elems(gpu, DType::F32);
    // Bind at most this many rows of x per side; a block larger than that is split further.
    let x_rows = (max_elems / d.max(1)).max(1);
    if d > max_elems {
        return Err(GpuError::Shape {
            op: "gram",
            msg: format!("a row of {d} values exceeds the binding limit"),
        });
    }
    let out_rows = ((max_elems - cols.min(max_elems)) / ldc.max(1) + 1).min(rows);
    let rstep = x_rows.min(out_rows).max(1);
    let cstep = x_rows.min(cols);
    let kstep = 4 * MAX_TRIPS;
    for rb in (0..rows).step_by(rstep) {
        let nr = rstep.min(rows - rb);
        let a = x.bind_elems(gpu, (row0 + rb) * d, nr * d)?;
        let c = out.bind_elems(gpu, out_first + rb * ldc, (nr - 1) * ldc + cols)?;
        for cb in (0..cols).step_by(cstep) {
            let nc = cstep.min(cols - cb);
            let b = x.bind_elems(gpu, (col0 + cb) * d, nc * d)?;
            let col_groups = nc.div_ceil(GRAM_TILE_COLS);
            let groups = nr.div_ceil(GRAM_TILE_ROWS) * col_groups;
            for k0 in (0..d.max(1)).step_by(kstep) {
                let k1 = (k0 + kstep).min(d);
                let p = params(&[
                    u32_of("gram", nr)?,
                    u32_of("gram", nc)?,
                    u32_of("gram", d)?,
                    u32_of("gram", ldc)?,
                    a.elem_shift,
                    b.elem_shift,
                    c.elem_shift + u32_of("gram", cb)?,
                    u32_of("gram", k0)?,
                    u32_of("gram", k1)?,
                    u32::from(k0 > 0),
                    u32_of("gram", col_groups)?,
                    0,
                ]);
                gpu.launch(
                    &GRAM,
                    &[],
                    &[&a, &b, &c],
                    &p,
                    gpu.grid(u32_of("gram", groups)?),
                )?;
            }
        }
    }
    Ok(())
}
