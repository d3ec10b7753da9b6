//! Elementwise kernels (shaders/elementwise.wgsl), plus the helpers the other dense launchers
//! share: output allocation, f16 → f32 widening of small parameter tensors, binding-sized slices.
use crate::gpu::{Access, DType, Gpu, GpuError, Kernel, Result, Tensor};
use crate::ops::{Binary, Unary};

const SRC: &str = include_str!("../../../shaders/elementwise.wgsl");
const RW: &[Access] = &[Access::Read, Access::Read, Access::ReadWrite];

const fn kernel(name: &'static str, entry: &'static str) -> Kernel {
    Kernel {
        name,
        source: SRC,
        entry,
        storage: RW,
        has_params: true,
    }
}

const UNARY: Kernel = kernel("elementwise.unary", "unary");
const BINARY: Kernel = kernel("elementwise.binary", "binary");
const ADD_BROADCAST: Kernel = kernel("elementwise.add_broadcast", "add_broadcast");
const AFFINE: Kernel = kernel("elementwise.affine", "affine");
const WIDEN_F16: Kernel = kernel("elementwise.widen_f16", "widen_f16");

const WG: usize = 256;

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    op: u32,
    shift_x: u32,
    shift_y: u32,
    shift_out: u32,
    period: u32,
    phase: u32,
    row_groups: u32,
    a: f32,
    b: f32,
    _pad: [u32; 2],
}

pub(crate) fn shape_err(op: &'static str, msg: String) -> GpuError {
    GpuError::Shape { op, msg }
}

/// `[start, start+len)` pieces of `0..total`, each at most `max` long.
pub(crate) fn slices(total: usize, max: usize) -> impl Iterator<Item = (usize, usize)> {
    let max = max.max(1);
    (0..total.div_ceil(max)).map(move |i| (i * max, max.min(total - i * max)))
}

/// The tensor as f32: itself when it already is, else a widened copy (weights uploaded as f16
/// reach kernels that read them as f32, e.g. biases, LayerNorm parameters, position embeddings).
pub(crate) fn as_f32(gpu: &Gpu, t: &Tensor) -> Result<Tensor> {
    match t.dtype() {
        DType::F32 => Ok(t.clone()),
        DType::F16 => {
            let out = Tensor::empty(gpu, t.shape(), DType::F32)?;
            run_slices(gpu, &WIDEN_F16, t, None, &out, Params::default())?;
            Ok(out)
        }
    }
}

/// Launches `k` over binding-sized slices of `x` (and `y`, same length unless broadcast).
fn run_slices(
    gpu: &Gpu,
    k: &Kernel,
    x: &Tensor,
    y: Option<&Tensor>,
    out: &Tensor,
    base: Params,
) -> Result<()> {
    let n = x.numel();
    let max = Tensor::max_binding_elems(gpu, DType::F32);
    let broadcast = base.period > 0;
    for (start, len) in slices(n, max) {
        let bx = x.bind_elems(gpu, start, len)?;
        let bo = out.bind_elems(gpu, start, len)?;
        let by = match y {
            Some(y) if broadcast => y.bind(gpu)?,
            Some(y) => y.bind_elems(gpu, start, len)?,
            None => x.bind_elems(gpu, start, len)?,
        };
        let groups = len.div_ceil(WG) as u32;
        let grid = gpu.grid(groups);
        let p = Params {
            n: len as u32,
            shift_x: bx.elem_shift,
            shift_y: by.elem_shift,
            shift_out: bo.elem_shift,
            phase: if broadcast {
                (start % base.period as usize) as u32
            } else {
                0
            },
            row_groups: grid[0],
            ..base
        };
        gpu.launch(k, &[], &[&bx, &by, &bo], bytemuck::bytes_of(&p), grid)?;
    }
    Ok(())
}

fn unary_code(op: Unary) -> u32 {
    match op {
        Unary::Gelu => 0,
        Unary::Relu => 1,
        Unary::Silu => 2,
        Unary::Exp => 3,
        Unary::Expp1 => 4,
        Unary::InvLog => 5,
    }
}

pub fn unary(gpu: &Gpu, x: &Tensor, op: Unary) -> Result<Tensor> {
    let x = as_f32(gpu, x)?;
    let out = Tensor::empty(gpu, x.shape(), DType::F32)?;
    let p = Params {
        op: unary_code(op),
        ..Default::default()
    };
    run_slices(gpu, &UNARY, &x, None, &out, p)?;
    Ok(out)
}

pub fn binary(gpu: &Gpu, a: &Tensor, b: &Tensor, op: Binary) -> Result<Tensor> {
    if a.shape() != b.shape() {
        return Err(shape_err(
            "binary",
            format!("{:?} vs {:?}", a.shape(), b.shape()),
        ));
    }
    let a = as_f32(gpu, a)?;
    let b = as_f32(gpu, b)?;
    let out = Tensor::empty(gpu, a.shape(), DType::F32)?;
    let p = Params {
        op: match op {
            Binary::Add => 0,
            Binary::Sub => 1,
            Binary::Mul => 2,
        },
        ..Default::default()
    };
    run_slices(gpu, &BINARY, &a, Some(&b), &out, p)?;
    Ok(out)
}

pub fn add_broadcast(gpu: &Gpu, x: &Tensor, e: &Tensor) -> Result<Tensor> {
    let period = e.numel();
    if period == 0 || !x.numel().is_multiple_of(period) {
        return Err(shape_err(
            "add_broadcast",
            format!("{:?} + {:?}", x.shape(), e.shape()),
        ));
    }
    if period > Tensor::max_binding_elems(gpu, DType::F32) {
        return Err(shape_err(
            "add_broadcast",
            format!(
                "broadcast operand {:?} exceeds one storage binding",
                e.shape()
            ),
        ));
    }
    let x = as_f32(gpu, x)?;
    let e = as_f32(gpu, e)?;
    let out = Tensor::empty(gpu, x.shape(), DType::F32)?;
    let p = Params {
        period: period as u32,
        ..Default::default()
    };
    run_slices(gpu, &ADD_BROADCAST, &x, Some(&e), &out, p)?;
    Ok(out)
}

pub fn affine(gpu: &Gpu, x: &Tensor, a: f32, b: f32) -> Result<Tensor> {
    let x = as_f32(gpu, x)?;
    let out = Tensor::empty(gpu, x.shape(), DType::F32)?;
    let p = Params {
        a,
        b,
        ..Default::default()
    };
    run_slices(gpu, &AFFINE, &x, None, &out, p)?;
    Ok(out)
}
