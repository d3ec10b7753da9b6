//! The native CPU backend: [`Backend`] over host memory, made fast. Every op runs on the
//! backend's own thread pool (`threads`, default all cores); dense products go through the
//! `gemm` crate's SIMD micro-kernels with the Linear epilogues fused per output block;
//! attention is blocked online softmax; convolutions are GEMMs on packed patches; buffers come
//! from a pool; checkpoint weights are used in place from the memory map (f16 / bf16 ones
//! widened a block at a time).
//!
//! [`super::cpu::Cpu`] stays the plain-loop reference: every fast path here is tested against
//! it on odd shapes.

pub mod amx;
pub mod attention;
pub mod conv;
pub mod gemm;
pub mod pool;
pub mod simd;
mod tensor;

use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use super::cpu::{apply_unary, bilinear_tap, l2_normalize_into, mean1_into};
use super::shapes::{self, err as shape_err, rows_cols};
use super::{
    Backend, Binary, Epilogue, MappedWeight, OpError, QkNorm, Result, Rope, Unary, WeightDType,
};
pub use pool::HostMemoryStats;
use pool::{BufferPool, PoolBuf};
pub use tensor::HostTensor;
use tensor::{HalfBits, PackedWeight, Store};

/// How the CPU backend multiplies a Linear's activations by its weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MatmulPrecision {
    /// `Bf16x3` where the CPU has AMX tiles, else `F32`.
    #[default]
    Auto,
    /// f32 fused multiply-adds (AVX-512 / AVX2 / NEON).
    F32,
    /// AMX tiles, each f32 split into two bf16 and three products summed in f32: about 16
    /// significant bits per product (f32 has 24, bf16 8). Weights stored as f16 stay on the
    /// f32 route, so they keep their halved footprint.
    Bf16x3,
    /// AMX tiles on values rounded to bf16 (8 significant bits), summed in f32: the precision
    /// VGGT's authors run on GPUs (bf16 autocast), not the f32 reference's.
    Bf16,
}

impl MatmulPrecision {
    pub fn name(self) -> &'static str {
        match self {
            MatmulPrecision::Auto => "auto",
            MatmulPrecision::F32 => "f32",
            MatmulPrecision::Bf16x3 => "bf16x3",
            MatmulPrecision::Bf16 => "bf16",
        }
    }

    /// What `self` means on this CPU: `Auto` resolved, and an AMX mode refused where the CPU
    /// (or the OS) gives no AMX tiles.
    pub fn resolve(self) -> crate::ops::Result<MatmulPrecision> {
        let amx = amx::available();
        match self {
            MatmulPrecision::Auto if amx => Ok(MatmulPrecision::Bf16x3),
            MatmulPrecision::Auto => Ok(MatmulPrecision::F32),
            MatmulPrecision::Bf16x3 | MatmulPrecision::Bf16 if !amx => Err(OpError::Host(format!(
                "matmul precision {} needs Intel AMX bf16 tiles, which this CPU (or its OS) \
                 does not offer; use f32",
                self.name()
            ))),
            p => Ok(p),
        }
    }
}

/// Options of the native CPU backend.
#[derive(Debug, Clone, Default)]
pub struct HostOptions {
    /// Worker threads; `None` = every core.
    pub threads: Option<usize>,
    /// Keep f32 weights as f16 in memory (halves their footprint; computing stays f32).
    pub weights_f16: bool,
    /// Most idle bytes the buffer pool keeps (default 1 GiB).
    pub pool_bytes: Option<u64>,
    /// Add up wall time per op (see [`Host::profile_report`]).
    pub profile: bool,
    /// How Linear layers multiply.
    pub matmul: MatmulPrecision,
}

/// Wall time and calls per op.
type ProfileTable = std::sync::Mutex<std::collections::BTreeMap<&'static str, (f64, u64)>>;

/// The native CPU backend. Cloning shares the thread pool and the buffer pool.
#[derive(Clone)]
pub struct Host {
    threads: usize,
    workers: Arc<rayon::ThreadPool>,
    bufs: Arc<BufferPool>,
    weights_f16: bool,
    profile: Option<Arc<ProfileTable>>,
    /// Resolved: never `Auto`.
    matmul: MatmulPrecision,
}

impl std::fmt::Debug for Host {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Host({} threads)", self.threads)
    }
}

/// Elements per parallel task of a memory-bound loop.
const GRAIN: usize = 1 << 15;

impl Host {
    pub fn new(opts: HostOptions) -> crate::ops::Result<Host> {
        let threads = opts
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
            .max(1);
        let workers = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("davggt-cpu-{i}"))
            .build()
            .map_err(|e| OpError::Host(format!("starting {threads} CPU threads: {e}")))?;
        Ok(Host {
            threads,
            workers: Arc::new(workers),
            bufs: BufferPool::new(opts.pool_bytes.unwrap_or(1 << 30)),
            weights_f16: opts.weights_f16,
            profile: opts.profile.then(|| Arc::new(ProfileTable::default())),
            matmul: opts.matmul.resolve()?,
        })
    }

    /// How this backend's Linear layers multiply (never `Auto`).
    pub fn matmul_precision(&self) -> MatmulPrecision {
        self.matmul
    }

    /// The slot for a weight's tile-layout copy, when this backend multiplies on AMX and the
    /// weight is a matrix a Linear may read.
    fn pack_slot(&self, shape: &[usize]) -> Option<Arc<OnceLock<PackedWeight>>> {
        let amx = matches!(self.matmul, MatmulPrecision::Bf16x3 | MatmulPrecision::Bf16);
        let matrix = shape.len() == 2 && shape[0] > 1 && shape[1] > 1;
        let conv = shape.len() == 4 && shape[0] > 1;
        (amx && (matrix || conv)).then(|| Arc::new(OnceLock::new()))
    }

    /// `w`'s tile-layout copy, packed now if this is its first product; `None` when the
    /// product stays on the f32 route.
    fn packed_weight<'a>(&self, w: &'a HostTensor) -> Option<&'a amx::Packed> {
        let slot = w.packed.as_ref()?;
        // Every product of a packable weight takes the tiles, few-row ones too (they are bound
        // by reading the weight either way): a result must not depend on how many rows share
        // the product, so frames batched differently give the same bits.
        if let Some(p) = slot.get() {
            return Some(&p.packed);
        }
        let half = w.half_bits().map(|(_, bf16)| bf16);
        let precise = self.matmul == MatmulPrecision::Bf16x3;
        // f16 weights keep their 16-bit footprint on the f32 route; only bf16x3 needs it.
        if precise && half == Some(false) {
            return None;
        }
        let (n, k) = (w.shape[0], w.shape[1]);
        let p = slot.get_or_init(|| {
            let keep_lo = precise && half.is_none();
            let packed = amx::pack_weight(n, k, keep_lo, &|c0, c1| {
                let mut scratch = Vec::new();
                w.rows(k, c0, c1, &mut scratch).to_vec()
            });
            w.release_mapped_pages();
            let live = self.bufs.count(packed.bytes());
            PackedWeight {
                packed,
                _live: live,
            }
        });
        Some(&p.packed)
    }

    /// A convolution weight `[co, ci, kh, kw]` as the left operand of its tile products, packed
    /// on first use; `None` when the convolution stays on the f32 route.
    fn packed_conv_weight<'a>(&self, w: &'a HostTensor) -> Option<&'a amx::Packed> {
        let slot = w.packed.as_ref()?;
        if let Some(p) = slot.get() {
            return Some(&p.packed);
        }
        let precise = self.matmul == MatmulPrecision::Bf16x3;
        if precise && w.half_bits().is_some_and(|(_, bf16)| !bf16) {
            return None;
        }
        let p = slot.get_or_init(|| {
            let co = w.shape[0];
            let kk = w.numel() / co;
            let packed = amx::pack_left_weight(&w.values(), co, kk, precise);
            w.release_mapped_pages();
            let live = self.bufs.count(packed.bytes());
            PackedWeight {
                packed,
                _live: live,
            }
        });
        Some(&p.packed)
    }

    /// A weight held only in tile layout (no f32 copy), counted as live while it exists.
    fn tiles_only(
        &self,
        slot: Arc<OnceLock<PackedWeight>>,
        packed: amx::Packed,
        shape: &[usize],
    ) -> HostTensor {
        let live = self.bufs.count(packed.bytes());
        let _ = slot.set(PackedWeight {
            packed,
            _live: live,
        });
        HostTensor {
            store: Arc::new(Store::Tiles),
            shape: shape.to_vec(),
            packed: Some(slot),
        }
    }

    /// The per-op table since the last call (when profiling), then reset.
    pub fn profile_report(&self) -> Option<String> {
        let p = self.profile.as_ref()?;
        let table = std::mem::take(&mut *p.lock().unwrap());
        let total: f64 = table.values().map(|v| v.0).sum();
        let mut rows: Vec<_> = table.into_iter().collect();
        rows.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
        let mut s = format!(
            "  {:<18} {:>9} {:>7} {:>8}\n",
            "op", "seconds", "share", "calls"
        );
        for (name, (secs, calls)) in rows {
            s += &format!(
                "  {name:<18} {secs:>9.3} {:>6.1}% {calls:>8}\n",
                100.0 * secs / total.max(1e-12)
            );
        }
        let m = self.bufs.stats();
        s += &format!(
            "  buffers so far: {} fresh ({:.1} MB faulted in), {} reused\n",
            m.fresh,
            m.fresh_bytes as f64 / 1e6,
            m.reuses
        );
        Some(s)
    }

    /// Times `f` under `op` when profiling.
    fn timed<R>(&self, op: &'static str, f: impl FnOnce() -> R) -> R {
        let Some(p) = &self.profile else {
            return f();
        };
        let t = std::time::Instant::now();
        let r = f();
        let dt = t.elapsed().as_secs_f64();
        let mut table = p.lock().unwrap();
        let e = table.entry(op).or_insert((0.0, 0));
        e.0 += dt;
        e.1 += 1;
        r
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    pub fn memory(&self) -> HostMemoryStats {
        self.bufs.stats()
    }

    pub fn reset_peak(&self) {
        self.bufs.reset_peak();
    }

    /// Frees the idle pooled buffers.
    pub fn trim(&self) {
        self.bufs.trim();
    }

    pub(crate) fn run<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        self.workers.install(f)
    }

    fn out(&self, len: usize) -> PoolBuf {
        self.bufs.take(len)
    }

    fn tensor(&self, buf: PoolBuf, shape: &[usize]) -> HostTensor {
        HostTensor::from_buf(buf, shape)
    }

    /// `f` over `x`'s values into a new tensor of the same shape, in parallel chunks.
    fn map(&self, x: &HostTensor, f: impl Fn(&[f32], &mut [f32]) + Sync) -> HostTensor {
        let xv = x.values();
        let mut out = self.out(xv.len());
        self.run(|| {
            out.data
                .par_chunks_mut(GRAIN)
                .zip(xv.par_chunks(GRAIN))
                .for_each(|(o, i)| f(i, o))
        });
        self.tensor(out, &x.shape)
    }

    fn check_numel(op: &'static str, n: usize, shape: &[usize]) -> Result<()> {
        if n != shape.iter().product::<usize>() {
            return Err(shape_err(op, format!("{n} elements for shape {shape:?}")));
        }
        Ok(())
    }

    /// Whether a weight of this shape is a matrix the GEMMs read (kept in 16 bits when stored
    /// so), rather than a vector or a token table other ops read as f32.
    pub fn is_matrix(shape: &[usize]) -> bool {
        shape.len() >= 2 && shape[0] > 1 && shape.iter().product::<usize>() >= 4096
    }
}

impl Backend for Host {
    type T = HostTensor;

    fn name(&self) -> String {
        let matmul = match self.matmul {
            MatmulPrecision::F32 => String::new(),
            p => format!(", AMX {}", p.name()),
        };
        format!("cpu ({} threads, {}{matmul})", self.threads, simd::isa())
    }

    fn upload(&self, data: &[f32], shape: &[usize]) -> Result<HostTensor> {
        Self::check_numel("upload", data.len(), shape)?;
        let mut b = self.out(data.len());
        b.data.copy_from_slice(data);
        Ok(self.tensor(b, shape))
    }

    fn upload_with(&self, shape: &[usize], fill: &dyn Fn(&mut [f32])) -> Result<HostTensor> {
        // A fresh temporary of this size would be new pages every call (the allocator
        // returns large blocks to the system); a pooled buffer is pages already touched.
        let mut b = self.out(shape.iter().product());
        fill(&mut b.data);
        Ok(self.tensor(b, shape))
    }

    fn upload_weight(&self, data: &[f32], shape: &[usize]) -> Result<HostTensor> {
        Self::check_numel("upload_weight", data.len(), shape)?;
        if self.weights_f16 && Self::is_matrix(shape) {
            let bits: Vec<u16> = data
                .iter()
                .map(|&v| half::f16::from_f32(v).to_bits())
                .collect();
            let counted = Some(self.bufs.count(2 * bits.len() as u64));
            return Ok(HostTensor {
                store: Arc::new(Store::Half {
                    bits: HalfBits::Owned(bits),
                    bf16: false,
                    _live: counted,
                }),
                shape: shape.to_vec(),
                packed: self.pack_slot(shape),
            });
        }
        if let Some(slot) = self.pack_slot(shape).filter(|_| shape.len() == 2) {
            // Straight to tiles, the f32 copy never made: the weight is held once.
            let (n, k) = (shape[0], shape[1]);
            let packed =
                self.run(|| amx::pack_weight(n, k, true, &|c0, c1| data[c0 * k..c1 * k].to_vec()));
            return Ok(self.tiles_only(slot, packed, shape));
        }
        if let Some(slot) = self.pack_slot(shape) {
            // A convolution weight `[co, ci, kh, kw]`: the left operand of its products, also
            // held only as tiles (with its low halves, so its values read back at 16 bits).
            let co = shape[0];
            let kk = data.len() / co;
            let packed = self.run(|| amx::pack_left_weight(data, co, kk, true));
            return Ok(self.tiles_only(slot, packed, shape));
        }
        let mut v = pool::fresh(data.len());
        v.copy_from_slice(data);
        Ok(self.tensor(self.bufs.adopt(v), shape))
    }

    fn upload_mapped_weight(&self, w: &MappedWeight<'_>, shape: &[usize]) -> Result<HostTensor> {
        Self::check_numel("upload_weight", w.numel(), shape)?;
        let aligned = w.start.is_multiple_of(w.dtype.bytes()) && cfg!(target_endian = "little");
        let store = match w.dtype {
            WeightDType::F32 if aligned && !self.weights_f16 => Store::MappedF32 {
                map: w.map.clone(),
                start: w.start,
                len: w.numel(),
            },
            WeightDType::F16 | WeightDType::Bf16 if aligned && Self::is_matrix(shape) => {
                Store::Half {
                    bits: HalfBits::Mapped {
                        map: w.map.clone(),
                        start: w.start,
                        len: w.numel(),
                    },
                    bf16: w.dtype == WeightDType::Bf16,
                    _live: None,
                }
            }
            _ => return self.upload_weight(&w.to_f32(), shape),
        };
        Ok(HostTensor {
            store: Arc::new(store),
            shape: shape.to_vec(),
            packed: self.pack_slot(shape),
        })
    }

    fn download(&self, x: &HostTensor) -> Result<Vec<f32>> {
        Ok(x.values().into_owned())
    }

    fn shape(&self, x: &HostTensor) -> Vec<usize> {
        x.shape.clone()
    }

    fn reshape(&self, x: &HostTensor, shape: &[usize]) -> Result<HostTensor> {
        shapes::reshape(&x.shape, shape)?;
        Ok(HostTensor {
            store: x.store.clone(),
            shape: shape.to_vec(),
            // The tile copy is of the [n, k] matrix; another shape is another matrix.
            packed: x.packed.clone().filter(|_| shape == x.shape.as_slice()),
        })
    }

    fn linear(
        &self,
        x: &HostTensor,
        w: &HostTensor,
        b: Option<&HostTensor>,
        epilogue: Epilogue<'_, HostTensor>,
    ) -> Result<HostTensor> {
        self.timed("linear", || {
            let residual_shapes = match &epilogue {
                Epilogue::Residual { residual, gamma } => {
                    Some((residual.shape.as_slice(), gamma.map(|g| g.shape.as_slice())))
                }
                _ => None,
            };
            let (m, k, n) = shapes::linear(
                &x.shape,
                &w.shape,
                b.map(|b| b.shape.as_slice()),
                residual_shapes,
            )?;
            let xv = x.values();
            let bv = b.map(|b| b.values());
            let (res, gam) = match epilogue {
                Epilogue::Residual { residual, gamma } => {
                    (Some(residual.values()), gamma.map(|g| g.values()))
                }
                _ => (None, None),
            };
            let epi = match (&epilogue, &res) {
                (Epilogue::None, _) => gemm::Epi::None,
                (Epilogue::Gelu, _) => gemm::Epi::Gelu,
                (Epilogue::Residual { .. }, Some(r)) => gemm::Epi::Residual {
                    residual: r,
                    gamma: gam.as_deref(),
                },
                (Epilogue::Residual { .. }, None) => unreachable!("residual read above"),
            };
            let mut out = self.out(m * n);
            self.run(|| match self.packed_weight(w) {
                Some(p) => gemm::linear_amx(
                    &xv,
                    m,
                    k,
                    p,
                    self.matmul == MatmulPrecision::Bf16x3,
                    n,
                    bv.as_deref(),
                    epi,
                    &mut out.data,
                ),
                None => gemm::linear(
                    &xv,
                    m,
                    k,
                    w,
                    n,
                    bv.as_deref(),
                    epi,
                    &mut out.data,
                    self.threads,
                ),
            });
            let mut shape = x.shape.clone();
            *shape.last_mut().unwrap() = n;
            Ok(self.tensor(out, &shape))
        })
    }

    fn layer_norm(
        &self,
        x: &HostTensor,
        w: Option<&HostTensor>,
        b: Option<&HostTensor>,
        eps: f32,
    ) -> Result<HostTensor> {
        self.timed("layer_norm", || {
            let (r, c) = rows_cols(&x.shape);
            for p in [w, b].into_iter().flatten() {
                if p.numel() != c {
                    return Err(shape_err(
                        "layer_norm",
                        format!("param {:?} for width {c}", p.shape),
                    ));
                }
            }
            let xv = x.values();
            let (wv, bv) = (w.map(|w| w.values()), b.map(|b| b.values()));
            let mut out = self.out(r * c);
            if let Some(rows) = GRAIN.checked_div(c) {
                let rows_per_task = rows.max(1);
                self.run(|| {
                    out.data
                        .par_chunks_mut(rows_per_task * c)
                        .zip(xv.par_chunks(rows_per_task * c))
                        .for_each(|(o, i)| {
                            for (orow, irow) in o.chunks_exact_mut(c).zip(i.chunks_exact(c)) {
                                simd::layer_norm_row(irow, wv.as_deref(), bv.as_deref(), eps, orow);
                            }
                        })
                });
            }
            Ok(self.tensor(out, &x.shape))
        })
    }

    fn unary(&self, x: &HostTensor, op: Unary) -> Result<HostTensor> {
        self.timed("unary", || {
            Ok(match op {
                Unary::Gelu => self.map(x, |i, o| {
                    o.copy_from_slice(i);
                    simd::gelu_slice(o);
                }),
                _ => self.map(x, |i, o| {
                    for (o, &v) in o.iter_mut().zip(i) {
                        *o = apply_unary(v, op);
                    }
                }),
            })
        })
    }

    fn binary(&self, a: &HostTensor, b: &HostTensor, op: Binary) -> Result<HostTensor> {
        self.timed("binary", || {
            if a.shape != b.shape {
                return Err(shape_err(
                    "binary",
                    format!("{:?} vs {:?}", a.shape, b.shape),
                ));
            }
            let (av, bv) = (a.values(), b.values());
            let mut out = self.out(av.len());
            self.run(|| {
                out.data
                    .par_chunks_mut(GRAIN)
                    .zip(av.par_chunks(GRAIN).zip(bv.par_chunks(GRAIN)))
                    .for_each(|(o, (x, y))| {
                        for ((o, &x), &y) in o.iter_mut().zip(x).zip(y) {
                            *o = match op {
                                Binary::Add => x + y,
                                Binary::Sub => x - y,
                                Binary::Mul => x * y,
                            };
                        }
                    })
            });
            Ok(self.tensor(out, &a.shape))
        })
    }

    fn add_broadcast(&self, x: &HostTensor, e: &HostTensor) -> Result<HostTensor> {
        self.timed("add_broadcast", || {
            let n = e.numel();
            if n == 0 || !x.numel().is_multiple_of(n) {
                return Err(shape_err(
                    "add_broadcast",
                    format!("{:?} + {:?}", x.shape, e.shape),
                ));
            }
            let (xv, ev) = (x.values(), e.values());
            let mut out = self.out(xv.len());
            // Chunks of the output independent of `e`'s length (one frame's map can be the
            // whole tensor); each walks `e` from its own offset, wrapping.
            self.run(|| {
                out.data
                    .par_chunks_mut(GRAIN)
                    .zip(xv.par_chunks(GRAIN))
                    .enumerate()
                    .for_each(|(ci, (o, i))| {
                        let mut at = (ci * GRAIN) % n;
                        let mut done = 0;
                        while done < o.len() {
                            let len = (n - at).min(o.len() - done);
                            let (od, id) = (&mut o[done..done + len], &i[done..done + len]);
                            for ((o, &v), &a) in od.iter_mut().zip(id).zip(&ev[at..at + len]) {
                                *o = v + a;
                            }
                            done += len;
                            at = 0;
                        }
                    })
            });
            Ok(self.tensor(out, &x.shape))
        })
    }

    fn affine(&self, x: &HostTensor, a: f32, b: f32) -> Result<HostTensor> {
        self.timed("affine", || {
            Ok(self.map(x, |i, o| {
                for (o, &v) in o.iter_mut().zip(i) {
                    *o = a * v + b;
                }
            }))
        })
    }

    fn attention(
        &self,
        qkv: &HostTensor,
        heads: usize,
        qk_norm: Option<QkNorm<'_, HostTensor>>,
        rope: Option<&Rope>,
    ) -> Result<HostTensor> {
        self.timed("attention", || {
            let (bsz, l, c, d) = shapes::attention(&qkv.shape, heads, rope)?;
            let norm_vals = match &qk_norm {
                Some(n) => {
                    let v = [n.q_weight, n.q_bias, n.k_weight, n.k_bias].map(|t| t.values());
                    if v.iter().any(|t| t.len() != d) {
                        return Err(shape_err(
                            "attention",
                            format!("qk-norm parameters for head_dim {d}"),
                        ));
                    }
                    Some((v, n.eps))
                }
                None => None,
            };
            let norm = norm_vals.as_ref().map(|(v, eps)| attention::QkNormRef {
                q_weight: &v[0],
                q_bias: &v[1],
                k_weight: &v[2],
                k_bias: &v[3],
                eps: *eps,
            });
            let qv = qkv.values();
            let mut out = self.out(bsz * l * c);
            if l > 0 && d > 0 {
                self.run(|| {
                    attention::attention(
                        &qv,
                        bsz,
                        l,
                        heads,
                        d,
                        norm.as_ref(),
                        rope,
                        &mut out.data,
                        &self.bufs,
                    )
                });
            }
            Ok(self.tensor(out, &[bsz, l, c]))
        })
    }

    fn conv2d(
        &self,
        x: &HostTensor,
        w: &HostTensor,
        b: Option<&HostTensor>,
        stride: usize,
        padding: usize,
    ) -> Result<HostTensor> {
        let op = if w.shape.len() == 4 && w.shape[2] == 1 && w.shape[3] == 1 {
            "conv2d 1x1"
        } else {
            "conv2d"
        };
        self.timed(op, || {
            let s = shapes::conv2d(
                &x.shape,
                &w.shape,
                b.map(|b| b.shape.as_slice()),
                stride,
                padding,
            )?;
            let (ho, wo) = (s.ho, s.wo);
            let (xv, bv) = (x.values(), b.map(|b| b.values()));
            let mut out = self.out(s.n * s.co * ho * wo);
            match self.run(|| self.packed_conv_weight(w)) {
                Some(wp) => {
                    let precise = self.matmul == MatmulPrecision::Bf16x3;
                    self.run(|| conv::conv2d_amx(&xv, wp, bv.as_deref(), s, precise, &mut out.data))
                }
                None => {
                    let wv = w.values();
                    self.run(|| conv::conv2d(&xv, &wv, bv.as_deref(), s, &mut out.data))
                }
            }
            Ok(self.tensor(out, &[s.n, s.co, ho, wo]))
        })
    }

    fn conv_transpose2d(
        &self,
        x: &HostTensor,
        w: &HostTensor,
        b: Option<&HostTensor>,
    ) -> Result<HostTensor> {
        self.timed("conv_transpose2d", || {
            let (n, ci, h, wd, co, k) =
                shapes::conv_transpose2d(&x.shape, &w.shape, b.map(|b| b.shape.as_slice()))?;
            let (xv, wv, bv) = (x.values(), w.values(), b.map(|b| b.values()));
            let mut out = self.out(n * co * h * k * wd * k);
            self.run(|| {
                conv::conv_transpose2d(&xv, &wv, bv.as_deref(), n, ci, h, wd, co, k, &mut out.data)
            });
            Ok(self.tensor(out, &[n, co, h * k, wd * k]))
        })
    }

    fn resize_bilinear(&self, x: &HostTensor, ho: usize, wo: usize) -> Result<HostTensor> {
        self.timed("resize_bilinear", || {
            shapes::resize(&x.shape, ho, wo)?;
            let (n, c, h, w) = (x.shape[0], x.shape[1], x.shape[2], x.shape[3]);
            // Source taps per output row and column, computed once.
            let taps = |out: usize, inp: usize| -> Vec<(usize, usize, f32)> {
                (0..out).map(|o| bilinear_tap(o, out, inp)).collect()
            };
            let (ty, tx) = (taps(ho, h), taps(wo, w));
            let xv = x.values();
            let mut out = self.out(n * c * ho * wo);
            self.run(|| {
                out.data
                    .par_chunks_mut(ho * wo)
                    .enumerate()
                    .for_each(|(p, dst)| {
                        let plane = &xv[p * h * w..(p + 1) * h * w];
                        for (oy, &(y0, y1, fy)) in ty.iter().enumerate() {
                            let (r0, r1) =
                                (&plane[y0 * w..(y0 + 1) * w], &plane[y1 * w..(y1 + 1) * w]);
                            let drow = &mut dst[oy * wo..(oy + 1) * wo];
                            for (d, &(x0, x1, fx)) in drow.iter_mut().zip(&tx) {
                                let top = r0[x0] * (1.0 - fx) + r0[x1] * fx;
                                let bot = r1[x0] * (1.0 - fx) + r1[x1] * fx;
                                *d = top * (1.0 - fy) + bot * fy;
                            }
                        }
                    })
            });
            Ok(self.tensor(out, &[n, c, ho, wo]))
        })
    }

    fn transpose12(&self, x: &HostTensor) -> Result<HostTensor> {
        self.timed("transpose12", || {
            if x.shape.len() != 3 {
                return Err(shape_err("transpose12", format!("{:?}", x.shape)));
            }
            let (a, b, c) = (x.shape[0], x.shape[1], x.shape[2]);
            let xv = x.values();
            let mut out = self.out(a * b * c);
            const T: usize = 32;
            if b * c > 0 {
                // Output rows (i, k) in tiles of 32 channels: each tile reads 32 contiguous
                // channels of every token and writes 32 contiguous output rows.
                self.run(|| {
                    out.data
                        .par_chunks_mut(c * b)
                        .enumerate()
                        .for_each(|(i, entry)| {
                            let src = &xv[i * b * c..(i + 1) * b * c];
                            entry
                                .par_chunks_mut(T * b)
                                .enumerate()
                                .for_each(|(t, dst)| {
                                    let k0 = t * T;
                                    let kn = T.min(c - k0);
                                    for j in 0..b {
                                        let s = &src[j * c + k0..j * c + k0 + kn];
                                        for (kk, &v) in s.iter().enumerate() {
                                            dst[kk * b + j] = v;
                                        }
                                    }
                                })
                        })
                });
            }
            Ok(self.tensor(out, &[a, c, b]))
        })
    }

    fn narrow1(&self, x: &HostTensor, start: usize, len: usize) -> Result<HostTensor> {
        self.timed("narrow1", || {
            shapes::narrow1(&x.shape, start, len)?;
            let (a, b) = (x.shape[0], x.shape[1]);
            let inner: usize = x.shape[2..].iter().product();
            let xv = x.values();
            let mut out = self.out(a * len * inner);
            if len * inner > 0 {
                for (i, o) in out.data.chunks_exact_mut(len * inner).enumerate() {
                    o.copy_from_slice(&xv[(i * b + start) * inner..(i * b + start + len) * inner]);
                }
            }
            let mut shape = x.shape.clone();
            shape[1] = len;
            Ok(self.tensor(out, &shape))
        })
    }

    fn cat1(&self, parts: &[&HostTensor]) -> Result<HostTensor> {
        self.timed("cat1", || {
            let dims: Vec<&[usize]> = parts.iter().map(|p| p.shape.as_slice()).collect();
            let shape = shapes::cat1(&dims)?;
            let (a, total) = (shape[0], shape[1]);
            let inner: usize = shape[2..].iter().product();
            let vals: Vec<_> = parts.iter().map(|p| p.values()).collect();
            let mut out = self.out(a * total * inner);
            let mut at = 0;
            for i in 0..a {
                for (p, v) in parts.iter().zip(&vals) {
                    let n = p.shape[1] * inner;
                    out.data[at..at + n].copy_from_slice(&v[i * n..(i + 1) * n]);
                    at += n;
                }
            }
            Ok(self.tensor(out, &shape))
        })
    }

    fn cat_last(&self, parts: &[&HostTensor]) -> Result<HostTensor> {
        self.timed("cat_last", || {
            let dims: Vec<&[usize]> = parts.iter().map(|p| p.shape.as_slice()).collect();
            let shape = shapes::cat_last(&dims)?;
            let (r, total) = rows_cols(&shape);
            let vals: Vec<_> = parts.iter().map(|p| p.values()).collect();
            let mut out = self.out(r * total);
            let mut at = 0;
            for i in 0..r {
                for (p, v) in parts.iter().zip(&vals) {
                    let c = *p.shape.last().unwrap();
                    out.data[at..at + c].copy_from_slice(&v[i * c..(i + 1) * c]);
                    at += c;
                }
            }
            Ok(self.tensor(out, &shape))
        })
    }

    fn narrow_last(&self, x: &HostTensor, start: usize, len: usize) -> Result<HostTensor> {
        self.timed("narrow_last", || {
            shapes::narrow_last(&x.shape, start, len)?;
            let (r, c) = rows_cols(&x.shape);
            let xv = x.values();
            let mut out = self.out(r * len);
            if len > 0 {
                for (i, o) in out.data.chunks_exact_mut(len).enumerate() {
                    o.copy_from_slice(&xv[i * c + start..i * c + start + len]);
                }
            }
            let mut shape = x.shape.clone();
            *shape.last_mut().unwrap() = len;
            Ok(self.tensor(out, &shape))
        })
    }

    fn mean1(&self, x: &HostTensor) -> Result<HostTensor> {
        let (a, b, c) = shapes::mean1(&x.shape)?;
        let xv = x.values();
        let mut out = self.out(a * c);
        mean1_into(&xv, a, b, c, &mut out.data);
        Ok(self.tensor(out, &[a, c]))
    }

    fn l2_normalize(&self, x: &HostTensor) -> Result<HostTensor> {
        let (r, c) = rows_cols(&x.shape);
        let xv = x.values();
        let mut out = self.out(r * c);
        l2_normalize_into(&xv, c, &mut out.data);
        Ok(self.tensor(out, &x.shape))
    }

    fn gram(&self, x: &HostTensor) -> Result<HostTensor> {
        if x.shape.len() != 2 {
            return Err(shape_err("gram", format!("{:?}", x.shape)));
        }
        let (n, d) = (x.shape[0], x.shape[1]);
        let xv = x.values();
        let mut out = self.out(n * n);
        // SAFETY: x is n×d; out is n×n; the product reads x transposed as the right operand.
        unsafe {
            gemm::sgemm(
                n,
                n,
                d,
                out.data.as_mut_ptr(),
                n,
                false,
                xv.as_ptr(),
                d,
                1,
                xv.as_ptr(),
                1,
                d,
            )
        };
        Ok(self.tensor(out, &[n, n]))
    }
}

#[cfg(test)]
mod tests;
