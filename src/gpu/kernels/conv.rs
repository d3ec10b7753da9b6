//! Conv2d and kernel=stride transposed conv on NCHW (shaders/conv.wgsl).
//!
//! Both are implicit GEMMs, output channels × pixels reduced over Cin·kh·kw, with a kernel shaped
//! for lavapipe (uniform weight loads, rows of pixels per lane, no workgroup memory). The launcher
//! plans chunks over images, output channels and input channels so that every binding fits the
//! storage-binding limit and no invocation loops near Mesa 22.3's 65,535-iteration cap: later
//! Cin chunks accumulate onto the output.
use std::sync::OnceLock;

use crate::gpu::{Access, AdapterClass, DType, Gpu, GpuError, Kernel, Result, Tensor};

const SRC: &str = include_str!("../../../shaders/conv.wgsl");
const ACCESS: &[Access] = &[
    Access::Read,
    Access::Read,
    Access::Read,
    Access::ReadWrite,
    Access::Read,
];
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

/// conv_rls (conv_rl with its x loads shared over the subgroup), generated from conv.wgsl into
/// a module of its own: naga rejects a whole module that uses subgroup operations on a device
/// without them.
const SRC_SUBGROUP: &str = include_str!("../../../shaders/conv_subgroup.wgsl");

/// The source of one storage variant of conv.wgsl, or of conv_subgroup.wgsl with `subgroup`.
fn source(v: Variant, subgroup: bool) -> &'static str {
    static SRCS: [OnceLock<String>; 8] = [const { OnceLock::new() }; 8];
    let base = if subgroup { SRC_SUBGROUP } else { SRC };
    let i = v.w16 as usize + 2 * v.b16 as usize;
    if i == 0 {
        return base;
    }
    SRCS[i + 4 * subgroup as usize].get_or_init(|| {
        let mut s = String::from("enable f16;\n");
        let mut body = base.to_string();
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

fn kernel(entry: &'static str, v: Variant, subgroup: bool) -> Kernel {
    // The pipeline cache keys on name + entry, so each storage variant needs its own name.
    let name = match (subgroup, v.w16, v.b16) {
        (false, false, false) => "conv",
        (false, true, false) => "conv_w16",
        (false, false, true) => "conv_b16",
        (false, true, true) => "conv_w16_b16",
        (true, false, false) => "conv_subgroup",
        (true, true, false) => "conv_subgroup_w16",
        (true, false, true) => "conv_subgroup_b16",
        (true, true, true) => "conv_subgroup_w16_b16",
    };
    Kernel {
        name,
        source: source(v, subgroup),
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
    /// conv_rl (lavapipe design); the mode selects conv by output rows, flat 1×1, or transposed.
    Rl(RlMode),
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum RlMode {
    Conv = 0,
    Transposed = 2,
}

/// Rows per lane × lanes of conv_rl, and its output pixels per workgroup.
const RL_ROWS: usize = 128;
const RL_PIXELS: usize = 16;

impl Op {
    fn entry(self) -> &'static str {
        match self {
            Op::Conv3x3 => "conv3x3",
            Op::Conv1x1 => "conv1x1",
            Op::ConvAny => "conv_any",
            Op::ConvT => "convt",
            Op::Rl(_) => "conv_rl",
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
            // One iteration per 4 channels per tap (rounded up: the tap loop counts too).
            Op::Rl(_) => self.taps().div_ceil(4),
        }
    }
    fn taps(&self) -> usize {
        match self.op {
            Op::Rl(RlMode::Transposed) => 1,
            _ => self.kh * self.kw,
        }
    }
    fn is_transposed(&self) -> bool {
        matches!(self.op, Op::ConvT | Op::Rl(RlMode::Transposed))
    }
    /// Pixel runs per output row (conv3x3: 8 per lane, conv_any: 4).
    fn nbx(&self) -> usize {
        match self.op {
            Op::Conv3x3 => self.wo.div_ceil(8),
            Op::ConvAny => self.wo.div_ceil(4),
            Op::Conv1x1 | Op::ConvT | Op::Rl(_) => 0,
        }
    }
    /// Workgroups along x for one image.
    fn groups_x(&self) -> usize {
        match self.op {
            Op::Conv3x3 | Op::ConvAny => (self.ho * self.nbx()).div_ceil(WG),
            Op::Conv1x1 | Op::ConvT => (self.h * self.w).div_ceil(8).div_ceil(WG),
            Op::Rl(RlMode::Conv) => (self.ho * self.wo).div_ceil(RL_PIXELS),
            Op::Rl(RlMode::Transposed) => (self.h * self.w).div_ceil(RL_PIXELS),
        }
    }
    /// Workgroups along y for `co` output channels.
    fn groups_y(&self, co: usize) -> usize {
        match self.op {
            Op::Rl(_) => (co * self.cols_per_co()).div_ceil(RL_ROWS),
            _ => (co * self.cols_per_co()).div_ceil(CO_BLOCK),
        }
    }
    /// Columns of the GEMM per output channel.
    fn cols_per_co(&self) -> usize {
        if self.is_transposed() {
            self.kh * self.kw
        } else {
            1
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
    let op = if use_rl(gpu, ci, co, kh == 3 && kw == 3 && stride == 1) {
        Op::Rl(RlMode::Conv)
    } else if kh == 3 && kw == 3 && stride == 1 {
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
    let op = if use_rl(gpu, ci, co * k * k, false) {
        Op::Rl(RlMode::Transposed)
    } else {
        Op::ConvT
    };
    let g = Geometry {
        op,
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

/// Whether conv_rl runs: on CPU adapters (its design targets lavapipe), for Cin a multiple of 4
/// (it reduces 4 channels per step) and enough GEMM rows to fill its 128-row workgroups. With
/// fewer rows its idle lanes cost more than the other kernels lose: measured on lavapipe, conv3x3
/// beats it below 128 rows (128→32 at 392×518: 5.1 vs 2.2 GFLOP per CPU-second), conv1x1 and
/// conv_any below about 64.
fn use_rl(gpu: &Gpu, ci: usize, rows: usize, conv3x3: bool) -> bool {
    let min_rows = if conv3x3 { 128 } else { 64 };
    gpu.class == AdapterClass::Cpu && ci.is_multiple_of(4) && rows >= min_rows
}

/// Chunk sizes: images per dispatch, output channels and input channels per dispatch.
struct Plan {
    imgs: usize,
    co: usize,
    ci: usize,
}

fn plan(gpu: &Gpu, g: &Geometry, wdt: DType) -> Result<Plan> {
    let op = if g.is_transposed() {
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
    // conv_rl reduces whole groups of 4 channels.
    let quantum = if matches!(g.op, Op::Rl(_)) { 4 } else { 1 };
    let mut ci = g.ci.min(MAX_TRIPS / g.trips_per_ci()).max(quantum);
    if ci * hw > max_f {
        ci = max_f / hw.max(1);
    }
    ci -= ci % quantum;
    if ci == 0 {
        return Err(too_big("one input channel plane"));
    }
    let mut co = g.co;
    if co * hwo > max_f {
        co = max_f / hwo.max(1);
    }
    match g.op {
        // The weight binding covers [co chunk, all Cin, k, k].
        // (conv_rl's packed weights, [rows, taps, Cin], likewise cover whole rows.)
        Op::Conv3x3 | Op::Conv1x1 | Op::ConvAny | Op::Rl(_) => {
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
    if g.groups_y(co) > lim {
        co = (lim * CO_BLOCK / g.cols_per_co()).max(1);
    }
    if g.groups_x() > lim {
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
    // conv_rl with the x loads shared over the subgroup where a workgroup is one subgroup.
    let k = match g.op {
        Op::Rl(_) if super::matmul::subgroup_is_workgroup(gpu) => kernel("conv_rls", v, true),
        op => kernel(op.entry(), v, false),
    };
    let pl = plan(gpu, g, w.dtype())?;
    // conv_rl reads the weight as [rows, taps, Cin]: a transpose of Conv2d's [Cout, Cin, kh·kw]
    // (nothing to do for 1×1) and of ConvTranspose2d's [Cin, Cout·k·k].
    let packed;
    let w = match g.op {
        Op::Rl(RlMode::Transposed) => {
            packed = super::layout::transpose12(gpu, &w.reshape(&[1, g.ci, g.co * g.kh * g.kw])?)?;
            &packed
        }
        // The vec4 view needs every row to start on a multiple of 4 elements.
        Op::Rl(_) if g.kh * g.kw > 1 || !w.offset().is_multiple_of(4) => {
            packed = super::layout::transpose12(gpu, &w.reshape(&[g.co, g.ci, g.kh * g.kw])?)?;
            &packed
        }
        _ => w,
    };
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
                let mode = match g.op {
                    Op::Rl(m) => m as u32,
                    _ => 0,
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
                    mode,
                    0,
                    0,
                ];
                let groups = [g.groups_x() as u32, g.groups_y(nco) as u32, ni as u32];
                gpu.launch(
                    &k,
                    &[],
                    &[&xb, &wb, &bb, &yb, &wb],
                    bytemuck::cast_slice(&params),
                    groups,
                )?;
            }
        }
    }
    Ok(y)
}

/// Figures for `davggt bench kernels`: (label, GFLOP/s) for the DPT head's expensive shapes,
/// best of a few runs after a warm-up (which also pays the shader JIT). Convolutions count
/// 2·Cout·Cin·kh·kw FLOP per output pixel (2·Cin per output element for the transposed conv);
/// the resize counts 9 FLOP per output element (three lerps). Inputs are random; errors are
/// skipped as a failed figure (NaN) rather than aborting the benchmark.
pub fn bench(gpu: &Gpu) -> Vec<(String, f64)> {
    use super::resize::resize_bilinear;
    let rnd = |n: usize, seed: u32| -> Vec<f32> {
        let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
            })
            .collect()
    };
    let time = |f: &dyn Fn() -> Result<Tensor>| -> Result<f64> {
        drop(f()?);
        gpu.sync()?;
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let t = std::time::Instant::now();
            let y = f()?;
            gpu.sync()?;
            best = best.min(t.elapsed().as_secs_f64());
            drop(y);
        }
        Ok(best)
    };
    let mut out = Vec::new();
    let mut record = |label: String, flop: f64, r: Result<f64>| {
        out.push((label, r.map_or(f64::NAN, |s| flop / s / 1e9)));
    };
    let conv = |ci: usize, co: usize, k: usize, h: usize, w: usize| -> Result<f64> {
        let x = Tensor::from_f32(gpu, &rnd(ci * h * w, 1), &[1, ci, h, w])?;
        let wt = Tensor::from_f32(gpu, &rnd(co * ci * k * k, 2), &[co, ci, k, k])?;
        let b = Tensor::from_f32(gpu, &rnd(co, 3), &[co])?;
        time(&|| conv2d(gpu, &x, &wt, Some(&b), 1, k / 2))
    };
    record(
        "conv2d 3x3 256->256 @112x148".into(),
        2.0 * 256.0 * 256.0 * 9.0 * 112.0 * 148.0,
        conv(256, 256, 3, 112, 148),
    );
    record(
        "conv2d 1x1 2048->1024 @28x37".into(),
        2.0 * 2048.0 * 1024.0 * 28.0 * 37.0,
        conv(2048, 1024, 1, 28, 37),
    );
    let convt = || -> Result<f64> {
        let x = Tensor::from_f32(gpu, &rnd(256 * 28 * 37, 4), &[1, 256, 28, 37])?;
        let wt = Tensor::from_f32(gpu, &rnd(256 * 256 * 16, 5), &[256, 256, 4, 4])?;
        let b = Tensor::from_f32(gpu, &rnd(256, 6), &[256])?;
        time(&|| conv_transpose2d(gpu, &x, &wt, Some(&b)))
    };
    record(
        "conv_transpose2d 4x4/4 256->256 @28x37".into(),
        2.0 * 256.0 * 256.0 * 16.0 * 28.0 * 37.0,
        convt(),
    );
    let resize = || -> Result<f64> {
        let x = Tensor::from_f32(gpu, &rnd(128 * 224 * 296, 7), &[1, 128, 224, 296])?;
        time(&|| resize_bilinear(gpu, &x, 392, 518))
    };
    record(
        "resize_bilinear 128ch 224x296->392x518".into(),
        9.0 * 128.0 * 392.0 * 518.0,
        resize(),
    );
    out
}
