//! Multi-head attention with qk-norm and 2-D RoPE (shaders/attention.wgsl).
//!
//! `split_heads` rearranges qkv into one contiguous block per head (normalised, rotated, q
//! pre-scaled); `flash` then runs online-softmax attention per (head, sequence group, query
//! slice, key chunk). Key chunks bound every invocation's loop trips whatever the sequence
//! length, and all bindings are slices, so sequences of 100k tokens stay under the storage
//! binding limit.
use super::elementwise::{as_f32, shape_err, slices};
use super::matmul::{RL_ROWS_PER_WG, Strided, launch_strided_rl};
use crate::gpu::{Access, AdapterClass, DType, Gpu, Kernel, Result, Tensor};
use crate::ops::{QkNorm, Rope};

const SRC: &str = include_str!("../../../shaders/attention.wgsl");
const SPLIT_HEADS: Kernel = Kernel {
    name: "attention.split_heads",
    source: SRC,
    entry: "split_heads",
    storage: &[
        Access::Read,
        Access::Read,
        Access::Read,
        Access::Read,
        Access::Read,
        Access::Read,
        Access::ReadWrite,
    ],
    has_params: true,
};
const FLASH: Kernel = Kernel {
    name: "attention.flash",
    source: SRC,
    entry: "flash",
    storage: &[
        Access::Read,
        Access::Read,
        Access::ReadWrite,
        Access::ReadWrite,
        Access::ReadWrite,
    ],
    has_params: true,
};

/// The row softmax for devices whose subgroup is the workgroup (vec4 loads, subgroup
/// reductions), in a module of its own: naga rejects a whole module that uses subgroup
/// operations on a device without them.
const SOFTMAX_ROWS_SG: Kernel = Kernel {
    name: "attention.softmax_rows_sg",
    source: include_str!("../../../shaders/softmax_subgroup.wgsl"),
    entry: "softmax_rows_sg",
    storage: &[Access::ReadWrite],
    has_params: true,
};

const SOFTMAX_ROWS: Kernel = Kernel {
    name: "attention.softmax_rows",
    source: SRC,
    entry: "softmax_rows",
    storage: &[Access::ReadWrite],
    has_params: true,
};

const MAX_HEAD_DIM: usize = 128;
/// Longest sequence for the unfused route: P·V loops over keys 4 at a time.
const MAX_UNFUSED_SEQ: usize = 200_000;
/// Queries per flash workgroup (one per lane) and tokens per split_heads workgroup.
const WG: usize = 64;
/// Loop trips one flash invocation may spend on its key chunk: well under Mesa 22.3's 65,535,
/// counting every loop as if the compiler unrolled none of them.
const TRIP_BUDGET: usize = 48_000;

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct SplitParams {
    rows: u32,
    row0: u32,
    seq: u32,
    c: u32,
    head: u32,
    shift_qkv: u32,
    shift_out: u32,
    flags: u32,
    npos: u32,
    shift_qw: u32,
    shift_qb: u32,
    shift_kw: u32,
    shift_kb: u32,
    row_groups: u32,
    eps: f32,
    q_scale: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct FlashParams {
    nq: u32,
    nk: u32,
    seq: u32,
    c4: u32,
    head: u32,
    flags: u32,
    shift_q4: u32,
    shift_kv4: u32,
    shift_o4: u32,
    shift_ml2: u32,
    shift_out4: u32,
    _pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Default, bytemuck::Pod, bytemuck::Zeroable)]
struct SoftmaxParams {
    rows: u32,
    width: u32,
    shift: u32,
    row_groups: u32,
    ld: u32,
    _pad: [u32; 3],
}

/// Which attention route a launch takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// Online-softmax flash kernel: any length, never materialises scores.
    Flash,
    /// S = Q·Kᵀ, row softmax, P·V on the rows-per-lane matmul, in blocks of query rows whose
    /// scores fit one binding (faster on CPU adapters, where the matmul kernel is ~5× the
    /// flash kernel's throughput).
    Unfused,
}

/// The route [`attention`] picks: unfused on CPU adapters while at least one full
/// rows-per-lane block of score rows fits a binding and P·V's k loop (seq/4 trips) stays far
/// under the 65,535-trip cap; flash otherwise.
pub fn route(gpu: &Gpu, seq: usize) -> Route {
    let max = Tensor::max_binding_elems(gpu, DType::F32);
    if gpu.class == AdapterClass::Cpu
        && seq <= MAX_UNFUSED_SEQ
        && max / seq.next_multiple_of(4).max(1) >= RL_ROWS_PER_WG
    {
        Route::Unfused
    } else {
        Route::Flash
    }
}

/// Keys per flash dispatch beyond which the key loop is split: long enough that reloading the
/// running state per chunk costs nothing measurable (2·d values per query against 2048·2·d
/// multiply-adds), short enough that splitting is the everyday path, tested at small sizes.
const KEY_CHUNK: usize = 2048;

/// Keys per flash dispatch for head_dim `d`: each step of 8 keys costs 2·d/4 + 2 trips (if the
/// compiler unrolls nothing), plus 4·d/4 outside the key loop.
pub fn key_chunk(d: usize) -> usize {
    let per_step = 2 * (d / 4) + 2;
    (8 * ((TRIP_BUDGET - 4 * (d / 4)) / per_step)).min(KEY_CHUNK)
}

/// The cos/sin table `[positions][row, col][d/4][cos, sin]`, computed exactly as the CPU
/// reference's `rope_head` does.
fn rope_table(rope: &Rope, d: usize) -> Vec<f32> {
    let half = d / 2;
    let quarter = half / 2;
    let mut t = Vec::with_capacity(rope.positions.len() * 2 * quarter * 2);
    for pos in &rope.positions {
        for p in pos {
            for k in 0..quarter {
                let inv_freq = 1.0 / (rope.base as f64).powf(2.0 * k as f64 / half as f64);
                let theta = (*p as f64 * inv_freq) as f32;
                let (sn, cs) = theta.sin_cos();
                t.push(cs);
                t.push(sn);
            }
        }
    }
    t
}

pub fn attention(
    gpu: &Gpu,
    qkv: &Tensor,
    heads: usize,
    qk: Option<QkNorm<'_, Tensor>>,
    rope: Option<&Rope>,
) -> Result<Tensor> {
    let seq = if qkv.dims() == 3 { qkv.dim(1) } else { 0 };
    attention_via(gpu, qkv, heads, qk, rope, route(gpu, seq))
}

/// [`attention`] on a chosen route (tests and benchmarks compare the two).
pub fn attention_via(
    gpu: &Gpu,
    qkv: &Tensor,
    heads: usize,
    qk: Option<QkNorm<'_, Tensor>>,
    rope: Option<&Rope>,
    via: Route,
) -> Result<Tensor> {
    if qkv.dims() != 3 || heads == 0 || !qkv.dim(2).is_multiple_of(3 * heads) {
        return Err(shape_err(
            "attention",
            format!("qkv {:?} with {heads} heads", qkv.shape()),
        ));
    }
    let (bsz, l, c) = (qkv.dim(0), qkv.dim(1), qkv.dim(2) / 3);
    let d = c / heads;
    if d == 0 || !d.is_multiple_of(4) || d > MAX_HEAD_DIM {
        return Err(shape_err(
            "attention",
            format!("head_dim {d} (must be a multiple of 4, at most {MAX_HEAD_DIM})"),
        ));
    }
    if let Some(n) = &qk {
        for t in [n.q_weight, n.q_bias, n.k_weight, n.k_bias] {
            if t.numel() != d {
                return Err(shape_err(
                    "attention",
                    format!("qk-norm parameter {:?} for head_dim {d}", t.shape()),
                ));
            }
        }
    }
    if rope.is_some_and(|r| r.positions.is_empty()) {
        return Err(shape_err("attention", "rope without positions".into()));
    }
    let out = Tensor::empty(gpu, &[bsz, l, c], DType::F32)?;
    let rows = bsz * l;
    if rows == 0 {
        return Ok(out);
    }
    let qkv = as_f32(gpu, qkv)?;
    let norm = qk
        .map(|n| -> Result<_> {
            Ok((
                as_f32(gpu, n.q_weight)?,
                as_f32(gpu, n.q_bias)?,
                as_f32(gpu, n.k_weight)?,
                as_f32(gpu, n.k_bias)?,
                n.eps,
            ))
        })
        .transpose()?;
    let rope_cs = rope
        .map(|r| Tensor::from_f32(gpu, &rope_table(r, d), &[r.positions.len(), 2, d / 4, 2]))
        .transpose()?;
    let max = Tensor::max_binding_elems(gpu, DType::F32);
    if 3 * c > max {
        return Err(shape_err(
            "attention",
            format!("a qkv row of {} values exceeds one binding", 3 * c),
        ));
    }
    let hd4 = [("HD4", (d / 4) as f64)];
    let qkvh = Tensor::empty(gpu, &[heads, rows, 3, d], DType::F32)?;

    // 1. split_heads, one dispatch per (head, token slice).
    let flags = norm.is_some() as u32 | ((rope.is_some() as u32) << 1);
    let q_scale = (1.0 / (d as f64).sqrt() * std::f64::consts::LOG2_E) as f32;
    for h in 0..heads {
        for (r0, nr) in slices(rows, max / (3 * c)) {
            let bq = qkv.bind_elems(gpu, r0 * 3 * c, nr * 3 * c)?;
            let bo = qkvh.bind_elems(gpu, (h * rows + r0) * 3 * d, nr * 3 * d)?;
            let dummy = || qkv.bind_elems(gpu, r0 * 3 * c, 1);
            let (bqw, bqb, bkw, bkb, eps) = match &norm {
                Some((qw, qb, kw, kb, eps)) => (
                    qw.bind(gpu)?,
                    qb.bind(gpu)?,
                    kw.bind(gpu)?,
                    kb.bind(gpu)?,
                    *eps,
                ),
                None => (dummy()?, dummy()?, dummy()?, dummy()?, 0.0),
            };
            let brope = match &rope_cs {
                Some(t) => t.bind(gpu)?,
                None => dummy()?,
            };
            let grid = gpu.grid(nr.div_ceil(WG) as u32);
            let p = SplitParams {
                rows: nr as u32,
                row0: r0 as u32,
                seq: l as u32,
                c: c as u32,
                head: h as u32,
                shift_qkv: bq.elem_shift,
                shift_out: bo.elem_shift,
                flags,
                npos: rope.map_or(0, |r| r.positions.len() as u32),
                shift_qw: bqw.elem_shift,
                shift_qb: bqb.elem_shift,
                shift_kw: bkw.elem_shift,
                shift_kb: bkb.elem_shift,
                row_groups: grid[0],
                eps,
                q_scale,
            };
            gpu.launch(
                &SPLIT_HEADS,
                &hd4,
                &[&bq, &bqw, &bqb, &bkw, &bkb, &brope, &bo],
                bytemuck::bytes_of(&p),
                grid,
            )?;
        }
    }

    if via == Route::Unfused {
        unfused(gpu, &qkvh, &out, heads, bsz, l, d)?;
        return Ok(out);
    }

    // 2. flash. Sequences are grouped per dispatch when a group's rows fit one binding;
    // otherwise one sequence at a time, its queries sliced to fit.
    let row_elems = (3 * d).max(c);
    let max_wg = gpu.limits.max_workgroups_per_dim as usize;
    let group = (max / (l * row_elems)).min(max_wg);
    let (seqs_per, q_per) = if group >= 1 {
        (group, l)
    } else {
        (1, (max / row_elems).min(max_wg * WG))
    };
    let kc = key_chunk(d).min(max / (3 * d));
    let multi = l > kc;
    let state_rows = if multi { rows } else { 1 };
    let o_state = Tensor::empty(gpu, &[state_rows, d], DType::F32)?;
    let ml_state = Tensor::empty(gpu, &[state_rows, 2], DType::F32)?;
    for h in 0..heads {
        let head_row = h * rows;
        for (b0, nb) in slices(bsz, seqs_per) {
            for (q0, nq) in slices(l, q_per) {
                let first_row = b0 * l + q0;
                let span = (nb - 1) * l + nq;
                let bq = qkvh.bind_elems(gpu, (head_row + first_row) * 3 * d, span * 3 * d)?;
                let bout = out.bind_elems(gpu, first_row * c, span * c)?;
                let (bo, bml) = if multi {
                    (
                        o_state.bind_elems(gpu, first_row * d, span * d)?,
                        ml_state.bind_elems(gpu, first_row * 2, span * 2)?,
                    )
                } else {
                    (o_state.bind(gpu)?, ml_state.bind(gpu)?)
                };
                let chunks: Vec<(usize, usize)> = slices(l, kc).collect();
                for (ci, &(k0, nk)) in chunks.iter().enumerate() {
                    let kspan = (nb - 1) * l + nk;
                    let bkv =
                        qkvh.bind_elems(gpu, (head_row + b0 * l + k0) * 3 * d, kspan * 3 * d)?;
                    let p = FlashParams {
                        nq: nq as u32,
                        nk: nk as u32,
                        seq: l as u32,
                        c4: (c / 4) as u32,
                        head: h as u32,
                        flags: (ci == 0) as u32 | (((ci + 1 == chunks.len()) as u32) << 1),
                        shift_q4: bq.elem_shift / 4,
                        shift_kv4: bkv.elem_shift / 4,
                        shift_o4: bo.elem_shift / 4,
                        shift_ml2: bml.elem_shift / 2,
                        shift_out4: bout.elem_shift / 4,
                        _pad: 0,
                    };
                    gpu.launch(
                        &FLASH,
                        &hd4,
                        &[&bq, &bkv, &bo, &bml, &bout],
                        bytemuck::bytes_of(&p),
                        [nq.div_ceil(WG) as u32, nb as u32, 1],
                    )?;
                }
            }
        }
    }
    Ok(out)
}

/// Unfused attention over split heads: per (head, sequence, block of query rows) one S = Q·Kᵀ,
/// one row softmax and one P·V straight into the head's columns of `out`.
fn unfused(
    gpu: &Gpu,
    qkvh: &Tensor,
    out: &Tensor,
    heads: usize,
    bsz: usize,
    l: usize,
    d: usize,
) -> Result<()> {
    let max = Tensor::max_binding_elems(gpu, DType::F32);
    let c = heads * d;
    let rows = bsz * l;
    // Score rows padded to a multiple of 4 (zeros, written by the softmax) so P·V reads them as
    // vec4s.
    let ls = l.next_multiple_of(4);
    let mut block = (max / ls).min(l);
    if block < l {
        block -= block % RL_ROWS_PER_WG;
    }
    if block == 0 {
        return Err(shape_err(
            "attention",
            format!("unfused attention: a score row of {l} keys exceeds one binding"),
        ));
    }
    let s = Tensor::empty(gpu, &[block, ls], DType::F32)?;
    let stride = 3 * d;
    for h in 0..heads {
        for b in 0..bsz {
            let base = (h * rows + b * l) * stride;
            let kb = qkvh.bind_elems(gpu, base + d, (l - 1) * stride + d)?;
            let vb = qkvh.bind_elems(gpu, base + 2 * d, (l - 1) * stride + d)?;
            for (q0, nq) in slices(l, block) {
                let qb = qkvh.bind_elems(gpu, base + q0 * stride, (nq - 1) * stride + d)?;
                let sb = s.bind_elems(gpu, 0, nq * ls)?;
                launch_strided_rl(
                    gpu,
                    &Strided {
                        x: &qb,
                        ldx: stride,
                        w: &kb,
                        ldw: stride,
                        skw: 1,
                        out: &sb,
                        ldo: ls,
                        col0: 0,
                        m: nq,
                        n: l,
                        k: d,
                        x_padded: false,
                    },
                )?;
                let grid = gpu.grid(nq as u32);
                let p = SoftmaxParams {
                    rows: nq as u32,
                    width: l as u32,
                    shift: sb.elem_shift,
                    row_groups: grid[0],
                    ld: ls as u32,
                    _pad: [0; 3],
                };
                // Score rows are padded to a multiple of 4; aligned, they take the subgroup form.
                let softmax = if super::matmul::subgroup_is_workgroup(gpu)
                    && sb.elem_shift.is_multiple_of(4)
                {
                    &SOFTMAX_ROWS_SG
                } else {
                    &SOFTMAX_ROWS
                };
                gpu.launch(softmax, &[], &[&sb], bytemuck::bytes_of(&p), grid)?;
                let ob = out.bind_elems(gpu, (b * l + q0) * c, nq * c)?;
                launch_strided_rl(
                    gpu,
                    &Strided {
                        x: &sb,
                        ldx: ls,
                        w: &vb,
                        ldw: 1,
                        skw: stride,
                        out: &ob,
                        ldo: c,
                        col0: h * d,
                        m: nq,
                        n: d,
                        k: l,
                        // The row softmax zeroes each score row's padding.
                        x_padded: true,
                    },
                )?;
            }
        }
    }
    Ok(())
}
