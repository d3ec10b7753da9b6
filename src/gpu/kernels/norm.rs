//! LayerNorm (shaders/norm.wgsl).
use super::elementwise::{as_f32, shape_err, slices};
use crate::gpu::{Access, DType, Gpu, Kernel, Result, Tensor};

const LAYER_NORM: Kernel = Kernel {
    name: "norm.layer_norm",
    source: include_str!("../../../shaders/norm.wgsl"),
    entry: "layer_norm",
    storage: &[Access::Read, Access::Read, Access::Read, Access::ReadWrite],
    has_params: true,
};

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    rows: u32,
    width: u32,
    shift_x: u32,
    shift_out: u32,
    shift_w: u32,
    shift_b: u32,
    flags: u32,
    row_groups: u32,
    eps: f32,
    _pad: [u32; 3],
}

pub fn layer_norm(
    gpu: &Gpu,
    x: &Tensor,
    w: Option<&Tensor>,
    b: Option<&Tensor>,
    eps: f32,
) -> Result<Tensor> {
    let width = *x.shape().last().unwrap_or(&0);
    if x.dims() == 0 || width == 0 {
        return Err(shape_err(
            "layer_norm",
            format!("input {:?} has no last axis to normalise", x.shape()),
        ));
    }
    for t in [w, b].into_iter().flatten() {
        if t.numel() != width {
            return Err(shape_err(
                "layer_norm",
                format!("param {:?} for width {width}", t.shape()),
            ));
        }
    }
    if eps.is_nan() || eps < 0.0 {
        return Err(shape_err("layer_norm", format!("eps {eps} must be ≥ 0")));
    }
    let max = Tensor::max_binding_elems(gpu, DType::F32);
    if width > max {
        return Err(shape_err(
            "layer_norm",
            format!("a row of {width} values exceeds one storage binding"),
        ));
    }
    let x = as_f32(gpu, x)?;
    let w = w.map(|t| as_f32(gpu, t)).transpose()?;
    let b = b.map(|t| as_f32(gpu, t)).transpose()?;
    let rows = x.numel() / width;
    let out = Tensor::empty(gpu, x.shape(), DType::F32)?;
    // Narrow rows keep most lanes of a wide workgroup idle; 64 suits VGGT's 1024–2048 widths.
    let wg: u32 = if width <= 256 { 32 } else { 64 };
    let flags = w.is_some() as u32 | ((b.is_some() as u32) << 1);
    for (r0, nr) in slices(rows, max / width) {
        let bx = x.bind_elems(gpu, r0 * width, nr * width)?;
        let bo = out.bind_elems(gpu, r0 * width, nr * width)?;
        let bw = match &w {
            Some(t) => t.bind(gpu)?,
            None => x.bind_elems(gpu, r0 * width, 1)?,
        };
        let bb = match &b {
            Some(t) => t.bind(gpu)?,
            None => x.bind_elems(gpu, r0 * width, 1)?,
        };
        let grid = gpu.grid(nr as u32);
        let p = Params {
            rows: nr as u32,
            width: width as u32,
            shift_x: bx.elem_shift,
            shift_out: bo.elem_shift,
            shift_w: bw.elem_shift,
            shift_b: bb.elem_shift,
            flags,
            row_groups: grid[0],
            eps,
            _pad: [0; 3],
        };
        gpu.launch(
            &LAYER_NORM,
            &[("WG", wg as f64)],
            &[&bx, &bw, &bb, &bo],
            bytemuck::bytes_of(&p),
            grid,
        )?;
    }
    Ok(out)
}
