//! Linear layers and matmuls (shaders/matmul.wgsl).
//!
//! One launcher, two kernels picked by [`AdapterClass`]: rows-per-lane without workgroup memory
//! on CPU adapters (lavapipe), a workgroup-tiled kernel on GPUs. Both take f32 or f16 weights and
//! fuse bias and the epilogue. Work is split over row slices (and, for weights above one storage
//! binding, column slices) so every binding stays under the device limit.
use super::elementwise::{as_f32, shape_err, slices};
use crate::gpu::{Access, AdapterClass, Binding, DType, Gpu, Kernel, Result, Tensor};
use crate::ops::Epilogue;

// The tile sizes, written by shaders/matmul_gen.py with the shaders.
#[path = "matmul_tiles.rs"]
mod tiles;
use tiles::{GT_TILE, RL_COLS, RL_ROWS, RLS_COLS, RLS_LANES, RLS_ROWS, RLW_COLS, RLW_ROWS};

const SRC: &str = include_str!("../../../shaders/matmul.wgsl");
/// The subgroup variants, in a module of their own: naga rejects a whole module that uses
/// subgroup operations on a device without them.
const SRC_SUBGROUP: &str = include_str!("../../../shaders/matmul_subgroup.wgsl");
const STORAGE: &[Access] = &[
    Access::Read,
    Access::Read,
    Access::Read,
    Access::Read,
    Access::Read,
    Access::ReadWrite,
];
const LINEAR_RL: Kernel = Kernel {
    name: "matmul.linear_rl",
    source: SRC,
    entry: "linear_rl",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_RL4: Kernel = Kernel {
    name: "matmul.linear_rl4",
    source: SRC,
    entry: "linear_rl4",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_RL4C: Kernel = Kernel {
    name: "matmul.linear_rl4c",
    source: SRC,
    entry: "linear_rl4c",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_RLW: Kernel = Kernel {
    name: "matmul.linear_rlw",
    source: SRC,
    entry: "linear_rlw",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_RLW16: Kernel = Kernel {
    name: "matmul.linear_rlw16",
    source: SRC,
    entry: "linear_rlw16",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_RLS: Kernel = Kernel {
    name: "matmul.linear_rls",
    source: SRC_SUBGROUP,
    entry: "linear_rls",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_RLS16: Kernel = Kernel {
    name: "matmul.linear_rls16",
    source: SRC_SUBGROUP,
    entry: "linear_rls16",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_GT: Kernel = Kernel {
    name: "matmul.linear_gt",
    source: SRC,
    entry: "linear_gt",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_GT16: Kernel = Kernel {
    name: "matmul.linear_gt16",
    source: SRC,
    entry: "linear_gt16",
    storage: STORAGE,
    has_params: true,
};
const LINEAR_TILED: Kernel = Kernel {
    name: "matmul.linear_tiled",
    source: SRC,
    entry: "linear_tiled",
    storage: STORAGE,
    has_params: true,
};

const fn cl_kernel(name: &'static str, entry: &'static str) -> Kernel {
    Kernel {
        name,
        source: SRC,
        entry,
        storage: STORAGE,
        has_params: true,
    }
}
/// linear_cl{R}: the few-rows variants on CPU adapters, R rows per workgroup.
const LINEAR_CL: [(usize, Kernel); 4] = [
    (1, cl_kernel("matmul.linear_cl1", "linear_cl1")),
    (2, cl_kernel("matmul.linear_cl2", "linear_cl2")),
    (4, cl_kernel("matmul.linear_cl4", "linear_cl4")),
    (8, cl_kernel("matmul.linear_cl8", "linear_cl8")),
];
/// Up to this many rows the few-rows kernels win on lavapipe (1024→4096: 2.1 GFLOP/s at m = 1
/// against 0.1 for linear_rl, 7.3 against 3.9 at m = 32, even at m = 64).
const CL_MAX_ROWS: usize = 48;
/// Lanes per linear_cl workgroup (4 output columns each).
const CL_LANES: usize = 8;

/// Up to this many rows the few-rows kernels beat linear_rls (64 rows per workgroup) on
/// lavapipe (1024→4096: 2.0 against 0.4 GFLOP/s at m = 1, 5.1 against 1.6 at 4, even at 11,
/// 7.3 against 19.1 at 32).
const CL_MAX_ROWS_SUBGROUP: usize = 10;

/// The few-rows kernel for `m` rows, if `m` is small enough that the rows-per-lane kernels
/// would idle (`max_rows`: [`CL_MAX_ROWS`], or [`CL_MAX_ROWS_SUBGROUP`] where linear_rls runs).
fn few_rows_kernel(m: usize, max_rows: usize) -> Option<&'static (usize, Kernel)> {
    if m > max_rows {
        return None;
    }
    LINEAR_CL
        .iter()
        .rev()
        .find(|(r, _)| *r <= m)
        .or(LINEAR_CL.first())
}

/// How W is laid out for one launch: the stride between output columns and along k, its
/// binding's element shift, and whether it holds f16.
#[derive(Clone, Copy)]
struct WLayout {
    ldw: usize,
    skw: usize,
    shift_w: u32,
    f16: bool,
    /// Output columns of the launch.
    n: usize,
}

/// The rows-per-lane variant for one launch and its (rows, columns) per workgroup. With every
/// row of x on a 16-byte boundary and k % 4 == 0, x is read as vec4s (linear_rl4: 15–20%
/// faster on lavapipe than linear_rl); when W's rows are aligned the same way (8 bytes for
/// f16) and contiguous along k, W is read as one vec4 per column too (linear_rlw /
/// linear_rlw16, a quarter of the W load instructions), and where the workgroup is exactly
/// one subgroup each lane loads only its share of W and broadcasts it (linear_rls /
/// linear_rls16). W running along columns (P·V with V read in place) takes 4 columns per vec4
/// (linear_rl4c) where every k is aligned.
fn rl_variant(
    gpu: &Gpu,
    k: usize,
    ldx: usize,
    shift_x: u32,
    x_padded: bool,
    w: WLayout,
) -> RlVariant {
    let scalar_x = RlVariant {
        kernel: &LINEAR_RL,
        rows: RL_ROWS * RL_LANES,
        cols: RL_COLS,
    };
    if !ldx.is_multiple_of(4) || !shift_x.is_multiple_of(4) {
        return scalar_x;
    }
    // W running along columns (Vᵀ read in place), aligned at every k: 4 columns per vec4. It
    // also takes k % 4 != 0 when x's rows are padded with zeros.
    let cols4 = w.ldw == 1
        && !w.f16
        && w.skw.is_multiple_of(4)
        && w.shift_w.is_multiple_of(4)
        && w.n.is_multiple_of(4);
    if !k.is_multiple_of(4) {
        return if cols4 && x_padded {
            RlVariant {
                kernel: &LINEAR_RL4C,
                ..scalar_x
            }
        } else {
            scalar_x
        };
    }
    if w.skw != 1 || !w.ldw.is_multiple_of(4) || !w.shift_w.is_multiple_of(4) {
        return RlVariant {
            kernel: if cols4 { &LINEAR_RL4C } else { &LINEAR_RL4 },
            ..scalar_x
        };
    }
    if subgroup_is_workgroup(gpu) {
        return RlVariant {
            kernel: if w.f16 { &LINEAR_RLS16 } else { &LINEAR_RLS },
            rows: RLS_ROWS * RLS_LANES,
            cols: RLS_COLS,
        };
    }
    RlVariant {
        kernel: if w.f16 { &LINEAR_RLW16 } else { &LINEAR_RLW },
        rows: RLW_ROWS * RL_LANES,
        cols: RLW_COLS,
    }
}

#[derive(Clone, Copy)]
struct RlVariant {
    kernel: &'static Kernel,
    rows: usize,
    cols: usize,
}

/// Whether the subgroup variants (linear_rls, conv_rls) may run: subgroup operations are
/// available and every subgroup has exactly `RLS_LANES` lanes, the workgroup size they are
/// written for.
pub(crate) fn subgroup_is_workgroup(gpu: &Gpu) -> bool {
    gpu.features.contains(wgpu::Features::SUBGROUP)
        && gpu.info.subgroup_min_size == RLS_LANES as u32
        && gpu.info.subgroup_max_size == RLS_LANES as u32
}

/// The rows-per-lane kernels' workgroup size `L` (one llvmpipe SIMD op covers 8 lanes).
const RL_LANES: usize = 8;
/// linear_tiled: TX × TY invocations with 4×4 outputs each, K slabs of BK.
const TILE_TX: usize = 16;
const TILE_TY: usize = 16;
const TILE_BK: usize = 16;

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    m: u32,
    n: u32,
    k: u32,
    ldo: u32,
    col0: u32,
    shift_x: u32,
    shift_w: u32,
    shift_b: u32,
    shift_r: u32,
    shift_g: u32,
    shift_out: u32,
    epi: u32,
    flags: u32,
    ldx: u32,
    ldw: u32,
    skw: u32,
}

/// One strided product `out[r, col0 + c] = Σ_k x[r·ldx + k] · W[c·ldw + k·skw]` on the
/// rows-per-lane kernel, no bias or epilogue: the building block of unfused attention
/// (S = Q·Kᵀ with K read in place, O = P·V with V read in place as Vᵀ).
pub(crate) struct Strided<'a> {
    pub x: &'a Binding<'a>,
    pub ldx: usize,
    pub w: &'a Binding<'a>,
    pub ldw: usize,
    pub skw: usize,
    pub out: &'a Binding<'a>,
    pub ldo: usize,
    pub col0: usize,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    /// x's rows hold zeros from k up to the next multiple of 4 (within `ldx`).
    pub x_padded: bool,
}

pub(crate) fn launch_strided_rl(gpu: &Gpu, s: &Strided<'_>) -> Result<()> {
    let p = Params {
        m: s.m as u32,
        n: s.n as u32,
        k: s.k as u32,
        ldo: s.ldo as u32,
        col0: s.col0 as u32,
        shift_x: s.x.elem_shift,
        shift_w: s.w.elem_shift,
        shift_b: 0,
        shift_r: 0,
        shift_g: 0,
        shift_out: s.out.elem_shift,
        epi: 0,
        flags: 0,
        ldx: s.ldx as u32,
        ldw: s.ldw as u32,
        skw: s.skw as u32,
    };
    let wl = WLayout {
        ldw: s.ldw,
        skw: s.skw,
        shift_w: s.w.elem_shift,
        f16: false,
        n: s.n,
    };
    let v = rl_variant(gpu, s.k, s.ldx, s.x.elem_shift, s.x_padded, wl);
    let groups = [s.n.div_ceil(v.cols) as u32, s.m.div_ceil(v.rows) as u32, 1];
    gpu.launch(
        v.kernel,
        &[("W_F16", 0.0), ("L", RL_LANES as f64)],
        &[s.x, s.w, s.x, s.x, s.x, s.out],
        bytemuck::bytes_of(&p),
        groups,
    )
}

/// Rows per rows-per-lane workgroup (callers slicing rows keep slices a multiple of it).
pub(crate) const RL_ROWS_PER_WG: usize = RL_ROWS * RL_LANES;

pub fn linear(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    e: Epilogue<'_, Tensor>,
) -> Result<Tensor> {
    let k = *x.shape().last().unwrap_or(&0);
    if x.dims() == 0 || w.dims() != 2 || w.dim(1) != k {
        return Err(shape_err(
            "linear",
            format!("x {:?} with weight {:?}", x.shape(), w.shape()),
        ));
    }
    let n = w.dim(0);
    let m = x.numel().checked_div(k).unwrap_or(0);
    if let Some(b) = b.filter(|b| b.numel() != n) {
        return Err(shape_err(
            "linear",
            format!("bias {:?} for {n} outputs", b.shape()),
        ));
    }
    let (epi, residual, gamma) = match e {
        Epilogue::None => (0u32, None, None),
        Epilogue::Gelu => (1, None, None),
        Epilogue::Residual { residual, gamma } => {
            if residual.numel() != m * n {
                return Err(shape_err(
                    "linear",
                    format!("residual {:?} for [{m}, {n}]", residual.shape()),
                ));
            }
            if let Some(g) = gamma.filter(|g| g.numel() != n) {
                return Err(shape_err(
                    "linear",
                    format!("gamma {:?} for {n}", g.shape()),
                ));
            }
            (2, Some(residual), gamma)
        }
    };
    let mut shape = x.shape().to_vec();
    *shape.last_mut().unwrap() = n;
    if k == 0 {
        return Err(shape_err(
            "linear",
            format!("x {:?} has no input features", x.shape()),
        ));
    }
    let out = Tensor::empty(gpu, &shape, DType::F32)?;
    if m == 0 || n == 0 {
        return Ok(out);
    }
    let max32 = Tensor::max_binding_elems(gpu, DType::F32);
    let maxw = Tensor::max_binding_elems(gpu, w.dtype());
    if k > maxw || k > max32 || n > max32 {
        return Err(shape_err(
            "linear",
            format!(
                "a row of x {:?} / W {:?} exceeds one storage binding",
                x.shape(),
                w.shape()
            ),
        ));
    }
    let x = as_f32(gpu, x)?;
    let b = b.map(|t| as_f32(gpu, t)).transpose()?;
    let residual = residual.map(|t| as_f32(gpu, t)).transpose()?;
    let gamma = gamma.map(|t| as_f32(gpu, t)).transpose()?;
    let w_f16 = w.dtype() == DType::F16;
    let flags = b.is_some() as u32 | ((gamma.is_some() as u32) << 1);
    // Where linear_rls will run (x's alignment is checked per slice), it wins from 11 rows up.
    let cl_max_rows = if subgroup_is_workgroup(gpu) && k.is_multiple_of(4) {
        CL_MAX_ROWS_SUBGROUP
    } else {
        CL_MAX_ROWS
    };

    let (kernel, rows_per_wg, cols_per_wg, constants): (
        &'static Kernel,
        usize,
        usize,
        Vec<(&str, f64)>,
    ) = match (gpu.class, few_rows_kernel(m, cl_max_rows)) {
        (AdapterClass::Cpu, Some((r, kern))) => (
            kern,
            *r,
            4 * CL_LANES,
            vec![("W_F16", w_f16 as u32 as f64), ("L", CL_LANES as f64)],
        ),
        // The slices are planned for the smallest tile of the rows-per-lane variants; each
        // launch then takes its own (below).
        (AdapterClass::Cpu, None) => (
            &LINEAR_RL,
            (RL_ROWS.min(RLW_ROWS) * RL_LANES).min(RLS_ROWS * RLS_LANES),
            RL_COLS.min(RLW_COLS).min(RLS_COLS),
            vec![("W_F16", w_f16 as u32 as f64), ("L", RL_LANES as f64)],
        ),
        // Slices planned for the smaller tile; each launch takes its own (below).
        (AdapterClass::Gpu, _) => (
            &LINEAR_TILED,
            (4 * TILE_TY).min(GT_TILE),
            (4 * TILE_TX).min(GT_TILE),
            vec![
                ("W_F16", w_f16 as u32 as f64),
                ("TX", TILE_TX as f64),
                ("TY", TILE_TY as f64),
                ("BK", TILE_BK as f64),
            ],
        ),
    };
    let max_wg = gpu.limits.max_workgroups_per_dim as usize;
    // Column slices keep W's binding under the limit; row slices keep x, out and residual there.
    let cols_per_slice = (maxw / k).min(max_wg * cols_per_wg).max(1);
    let rows_per_slice = (max32 / k.max(n)).min(max_wg * rows_per_wg).max(1);
    for (c0, nc) in slices(n, cols_per_slice) {
        let bw = w.bind_elems(gpu, c0 * k, nc * k)?;
        for (r0, nr) in slices(m, rows_per_slice) {
            let bx = x.bind_elems(gpu, r0 * k, nr * k)?;
            let bo = out.bind_elems(gpu, r0 * n, nr * n)?;
            let bb = match &b {
                Some(t) => t.bind(gpu)?,
                None => x.bind_elems(gpu, r0 * k, 1)?,
            };
            let br = match &residual {
                Some(t) => t.bind_elems(gpu, r0 * n, nr * n)?,
                None => x.bind_elems(gpu, r0 * k, 1)?,
            };
            let bg = match &gamma {
                Some(t) => t.bind(gpu)?,
                None => x.bind_elems(gpu, r0 * k, 1)?,
            };
            let p = Params {
                m: nr as u32,
                n: nc as u32,
                k: k as u32,
                ldo: n as u32,
                col0: c0 as u32,
                shift_x: bx.elem_shift,
                shift_w: bw.elem_shift,
                shift_b: bb.elem_shift,
                shift_r: br.elem_shift,
                shift_g: bg.elem_shift,
                shift_out: bo.elem_shift,
                epi,
                flags,
                ldx: k as u32,
                ldw: k as u32,
                skw: 1,
            };
            let (kernel, rows_per_wg, cols_per_wg) = if std::ptr::eq(kernel, &LINEAR_RL) {
                let wl = WLayout {
                    ldw: k,
                    skw: 1,
                    shift_w: bw.elem_shift,
                    f16: w_f16,
                    n: nc,
                };
                let v = rl_variant(gpu, k, k, bx.elem_shift, false, wl);
                (v.kernel, v.rows, v.cols)
            } else if std::ptr::eq(kernel, &LINEAR_TILED)
                && !gpu.simple_gpu_linear
                && k.is_multiple_of(4)
                && bx.elem_shift.is_multiple_of(4)
                && bw.elem_shift.is_multiple_of(4)
            {
                // Register-tiled: x and W read as vec4s along k (both rows are k long).
                let gt = if w_f16 { &LINEAR_GT16 } else { &LINEAR_GT };
                (gt, GT_TILE, GT_TILE)
            } else {
                (kernel, rows_per_wg, cols_per_wg)
            };
            let groups = [
                nc.div_ceil(cols_per_wg) as u32,
                nr.div_ceil(rows_per_wg) as u32,
                1,
            ];
            gpu.launch(
                kernel,
                &constants,
                &[&bx, &bw, &bb, &br, &bg, &bo],
                bytemuck::bytes_of(&p),
                groups,
            )?;
        }
    }
    Ok(out)
}
