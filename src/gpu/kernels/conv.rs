//! Conv2d and kernel=stride transposed conv on NCHW (shaders/conv.wgsl).
//!
//! Both are implicit GEMMs, output channels × pixels reduced over Cin·kh·kw, with a kernel shaped
//! for lavapipe (uniform weight loads, rows of pixels per lane, no workgroup memory). The launcher
//! plans chunks over images, output channels and input channels so that every binding fits the
//! storage-binding limit and no invocation loops near Mesa 22.3's 65,535-iteration cap: later
//! Cin chunks accumulate onto the output.
use std::sync::OnceLock;

use crate::gpu::{Access, DType, Gpu, GpuError, Kernel, Result, Tensor};

const SRC: &str = include_str!("../../../shaders/conv.wgsl");
const ACCESS: &[Access] = &[Access::Read, Access::Read, Access::Read, Access::ReadWrite];
/// Output channels per workgroup (the `8` unrolled in conv.wgsl).
const CO_BLOCK: usize = 8;
/// Lanes per workgroup (`WG` in conv.wgsl).
const WG: usize = 64;
/// Budget of loop iterations per invocation for one dispatch: well under the 65,535 at which
/// Mesa 22.3 silently stops every loop of the shader.
const MAX_TRIPS: usize = 24_000;

/// Weight/bias storage types of one shader variant.
#[derive(Clone, Copy, PartialEq, Eq)]
struct Variant {
    w16: bool,
    b16: bool,
}

fn source(v: Variant) -> &'static str {
    static SRCS: [OnceLock<String>; 4] = [
        OnceLock::new(),
        OnceLock::new(),
        OnceLock::new(),
        OnceLock::new(),
    ];
    let i = v.w16 as usize + 2 * v.b16 as usize;
    if i == 0 {
        return SRC;
    }
    SRCS[i].get_or_init(|| {
        let mut s = String::from("enable f16;\n");
        let mut body = SRC.to_string();
        if v.w16 {
            body = body.replace("alias wtype = f32;", "alias wtype = f16;");
        }
        if v.b16 {
            body = body.replace("alias btype = f32;", "alias btype = f16;");
        }
        s += &body;
        s
    })
}

fn kernel(entry: &'static str, v: Variant) -> Kernel {
    // The pipeline cache keys on name + entry, so each storage variant needs its own name.
    let name = match (v.w16, v.b16) {
        (false, false) => "conv",
        (true, false) => "conv_w16",
        (false, true) => "conv_b16",
        (true, true) => "conv_w16_b16",
    };
    Kernel {
        name,
        source: source(v),
        entry,
        storage: ACCESS,
        has_params: true,
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Op {
    Conv3x3,
    Conv1x1,
    ConvAny,
    ConvT,
}

impl Op {
    fn entry(self) -> &'static str {
        match self {
            Op::Conv3x3 => "conv3x3",
            Op::Conv1x1 => "conv1x1",
            Op::ConvAny => "conv_any",
            Op::ConvT => "convt",
        }
    }
}

/// Everything one launch needs besides the chunk bounds.
struct Geometry {
    op: Op,
    n: usize,
    ci: usize,
    co: usize,
    h: usize,
    w: usize,
    ho: usize,
    wo: usize,
    kh: usize,
    kw: usize,
    stride: usize,
    pad: usize,
}

impl Geometry {
    /// Loop iterations per invocation per input channel (all loops of the shader counted).
    fn trips_per_ci(&self) -> usize {
        match self.op {
            Op::Conv3x3 => 4,
            Op::Conv1x1 | Op::ConvT => 1,
            Op::ConvAny => self.kh * (self.kw + 1) + 1,
        }
    }
    /// Pixel runs per output row (conv3x3: 8 per lane, conv_any: 4).
    fn nbx(&self) -> usize {
        match self.op {
            Op::Conv3x3 => self.wo.div_ceil(8),
            Op::ConvAny => self.wo.div_ceil(4),
            Op::Conv1x1 | Op::ConvT => 0,
        }
    }
    /// Lanes one image needs.
    fn lanes(&self) -> usize {
        match self.op {
            Op::Conv3x3 | Op::ConvAny => self.ho * self.nbx(),
            Op::Conv1x1 | Op::ConvT => (self.h * self.w).div_ceil(8),
        }
    }
    /// Columns of the GEMM per output channel.
    fn cols_per_co(&self) -> usize {
        match self.op {
            Op::ConvT => self.kh * self.kw,
            _ => 1,
        }
    }
}

fn shape_err(op: &'static str, msg: String) -> GpuError {
    GpuError::Shape { op, msg }
}

fn check_f32(op: &'static str, what: &str, t: &Tensor) -> Result<()> {
    if t.dtype() != DType::F32 {
        return Err(shape_err(
            op,
            format!("{what} must be f32 (got {:?})", t.dtype()),
        ));
    }
    Ok(())
}

fn check_bias(op: &'static str, b: Option<&Tensor>, co: usize) -> Result<()> {
    if let Some(b) = b
        && b.numel() != co
    {
        return Err(shape_err(
            op,
            format!("bias {:?} for {co} output channels", b.shape()),
        ));
    }
    Ok(())
}

pub fn conv2d(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    const OP: &str = "conv2d";
    if x.dims() != 4 || w.dims() != 4 || w.dim(1) != x.dim(1) || stride == 0 {
        return Err(shape_err(
            OP,
            format!("x {:?} w {:?} stride {stride}", x.shape(), w.shape()),
        ));
    }
    check_f32(OP, "input", x)?;
    let (n, ci, h, wd) = (x.dim(0), x.dim(1), x.dim(2), x.dim(3));
    let (co, kh, kw) = (w.dim(0), w.dim(2), w.dim(3));
    check_bias(OP, b, co)?;
    if h + 2 * padding < kh || wd + 2 * padding < kw {
        return Err(shape_err(
            OP,
            format!("kernel {kh}x{kw} larger than padded input {h}x{wd}"),
        ));
    }
    let ho = (h + 2 * padding - kh) / stride + 1;
    let wo = (wd + 2 * padding - kw) / stride + 1;
    let op = if kh == 3 && kw == 3 && stride == 1 {
        Op::Conv3x3
    } else if kh == 1 && kw == 1 && stride == 1 && padding == 0 {
        Op::Conv1x1
    } else {
        Op::ConvAny
    };
    let g = Geometry {
        op,
        n,
        ci,
        co,
        h,
        w: wd,
        ho,
        wo,
        kh,
        kw,
        stride,
        pad: padding,
    };
    run(gpu, &g, x, w, b)
}

pub fn conv_transpose2d(gpu: &Gpu, x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
    const OP: &str = "conv_transpose2d";
    if x.dims() != 4 || w.dims() != 4 || w.dim(0) != x.dim(1) || w.dim(2) != w.dim(3) {
        return Err(shape_err(
            OP,
            format!("x {:?} w {:?}", x.shape(), w.shape()),
        ));
    }
    check_f32(OP, "input", x)?;
    let (n, ci, h, wd) = (x.dim(0), x.dim(1), x.dim(2), x.dim(3));
    let (co, k) = (w.dim(1), w.dim(2));
    check_bias(OP, b, co)?;
    let g = Geometry {
        op: Op::ConvT,
        n,
        ci,
        co,
        h,
        w: wd,
        ho: h * k,
        wo: wd * k,
        kh: k,
        kw: k,
        stride: k,
        pad: 0,
    };
    run(gpu, &g, x, w, b)
}

/// Chunk sizes: images per dispatch, output channels and input channels per dispatch.
struct Plan {
    imgs: usize,
    co: usize,
    ci: usize,
}

fn plan(gpu: &Gpu, g: &Geometry, wdt: DType) -> Result<Plan> {
    let op = if g.op == Op::ConvT {
        "conv_transpose2d"
    } else {
        "conv2d"
    };
    let max_f = Tensor::max_binding_elems(gpu, DType::F32);
    let max_w = Tensor::max_binding_elems(gpu, wdt);
    let hw = g.h * g.w;
    let hwo = g.ho * g.wo;
    let kk = g.kh * g.kw;
    let too_big = |what: &str| {
        shape_err(
            op,
            format!(
                "{what} exceeds the storage-binding limit of {} bytes (x [{}, {}, {}, {}])",
                gpu.limits.max_storage_binding, g.n, g.ci, g.h, g.w
            ),
        )
    };
    let mut ci = g.ci.min(MAX_TRIPS / g.trips_per_ci()).max(1);
    if ci * hw > max_f {
        ci = max_f / hw.max(1);
    }
    if ci == 0 {
        return Err(too_big("one input channel plane"));
    }
    let mut co = g.co;
    if co * hwo > max_f {
        co = max_f / hwo.max(1);
    }
    match g.op {
        // The weight binding covers [co chunk, all Cin, k, k].
        Op::Conv3x3 | Op::Conv1x1 | Op::ConvAny => {
            if co * g.ci * kk > max_w {
                co = co.min(max_w / (g.ci * kk));
            }
        }
        // The weight binding covers [ci chunk, all Cout, k, k].
        Op::ConvT => {
            if ci * g.co * kk > max_w {
                ci = max_w / (g.co * kk);
                if ci == 0 {
                    return Err(too_big("one input channel's transposed-conv weights"));
                }
            }
        }
    }
    if co == 0 {
        return Err(too_big("one output channel"));
    }
    if co > CO_BLOCK && co < g.co {
        co -= co % CO_BLOCK;
    }
    let lim = gpu.limits.max_workgroups_per_dim as usize;
    let co_groups = (co * g.cols_per_co()).div_ceil(CO_BLOCK);
    if co_groups > lim {
        co = (lim * CO_BLOCK / g.cols_per_co()).max(1);
    }
    if g.lanes().div_ceil(WG) > lim {
        return Err(shape_err(
            op,
            format!("an image of {}x{} needs too many workgroups", g.h, g.w),
        ));
    }
    // Several images per dispatch only when each image is whole in every binding.
    let mut imgs = 1;
    if ci == g.ci && co == g.co && g.n > 1 {
        let by_x = (max_f - ci * hw) / (g.ci * hw).max(1) + 1;
        let by_y = (max_f - co * hwo) / (g.co * hwo).max(1) + 1;
        imgs = g.n.min(by_x).min(by_y).min(lim);
    }
    Ok(Plan { imgs, co, ci })
}

fn run(gpu: &Gpu, g: &Geometry, x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
    if (w.dtype() == DType::F16 || b.is_some_and(|b| b.dtype() == DType::F16)) && !gpu.has_f16() {
        return Err(GpuError::MissingFeatures(
            "SHADER_F16 (f16 conv weights)".into(),
        ));
    }
    let y = Tensor::empty(gpu, &[g.n, g.co, g.ho, g.wo], DType::F32)?;
    if y.numel() == 0 {
        return Ok(y);
    }
    let v = Variant {
        w16: w.dtype() == DType::F16,
        // Without a bias the weight buffer stands in for the (unread) bias binding.
        b16: b.map_or(w.dtype(), |b| b.dtype()) == DType::F16,
    };
    let k = kernel(g.op.entry(), v);
    let pl = plan(gpu, g, w.dtype())?;
    let (hw, hwo, kk) = (g.h * g.w, g.ho * g.wo, g.kh * g.kw);
    let bb = match b {
        Some(b) => b.bind(gpu)?,
        None => w.bind_elems(gpu, 0, 1)?,
    };
    for img0 in (0..g.n).step_by(pl.imgs) {
        let ni = pl.imgs.min(g.n - img0);
        for co0 in (0..g.co).step_by(pl.co) {
            let nco = pl.co.min(g.co - co0);
            let yb = y.bind_elems(
                gpu,
                (img0 * g.co + co0) * hwo,
                ((ni - 1) * g.co + nco) * hwo,
            )?;
            for ci0 in (0..g.ci).step_by(pl.ci) {
                let nci = pl.ci.min(g.ci - ci0);
                let xb =
                    x.bind_elems(gpu, (img0 * g.ci + ci0) * hw, ((ni - 1) * g.ci + nci) * hw)?;
                let wb = match g.op {
                    Op::ConvT => w.bind_elems(gpu, ci0 * g.co * kk, nci * g.co * kk)?,
                    _ => w.bind_elems(gpu, co0 * g.ci * kk, nco * g.ci * kk)?,
                };
                let params: [u32; 24] = [
                    nci as u32,
                    ci0 as u32,
                    g.ci as u32,
                    nco as u32,
                    co0 as u32,
                    g.co as u32,
                    g.h as u32,
                    g.w as u32,
                    g.ho as u32,
                    g.wo as u32,
                    g.stride as u32,
                    g.pad as u32,
                    g.kh as u32,
                    g.kw as u32,
                    g.nbx() as u32,
                    (ci0 > 0) as u32,
                    b.is_some() as u32,
                    xb.elem_shift,
                    wb.elem_shift,
                    bb.elem_shift,
                    yb.elem_shift,
                    0,
                    0,
                    0,
                ];
                let groups = [
                    g.lanes().div_ceil(WG) as u32,
                    (nco * g.cols_per_co()).div_ceil(CO_BLOCK) as u32,
                    ni as u32,
                ];
                gpu.launch(
                    &k,
                    &[],
                    &[&xb, &wb, &bb, &yb],
                    bytemuck::cast_slice(&params),
                    groups,
                )?;
            }
        }
    }
    Ok(y)
}
