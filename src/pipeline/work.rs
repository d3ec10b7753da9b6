//! The work directory of a staged run and its files: `plan.json` (the [`Manifest`]),
//! `tokens/K.safetensors` (chunk K's encoder tokens, as the token cache holds them),
//! `chunks/K.safetensors` (chunk K's predictions, exactly as held in memory) and
//! `similarity.safetensors`. Every file is written atomically, so a reader finds a whole file
//! or none, and concurrent writers of one chunk leave one of their identical results.

use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use half::f16;
use safetensors::{Dtype, SafeTensors};
use serde::{Deserialize, Serialize};

use super::cache::TokenDtype;
use super::chunk_model::EncodedFrames;
use super::options::ReconstructOptions;
use super::run::{ChunkLayout, RunRecord};
use crate::geometry::camera::{Camera, Intrinsics};
use crate::io::fingerprint::{self, FileDigest};
use crate::io::preprocess::PreprocessOptions;
use crate::scene::{FramePrediction, ImageSize};

/// The layout of a work directory this davggt reads and writes.
pub const FORMAT: &str = "davggt-work/1";

/// The one metadata key of every safetensors file here: one key keeps the header's bytes
/// deterministic (safetensors writes its metadata map in hash order).
const META_KEY: &str = "davggt";

/// One input photo: as the user named it (the exports' `source`), where it was found, and its
/// content.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputFile {
    pub path: String,
    pub absolute: PathBuf,
    pub bytes: u64,
    pub sha256: String,
}

impl InputFile {
    /// Hashes `path` (named as the user named it).
    pub fn read(path: &Path) -> Result<InputFile> {
        let absolute =
            std::path::absolute(path).with_context(|| format!("resolving {}", path.display()))?;
        let d = fingerprint::file_digest(path)?;
        Ok(InputFile {
            path: path.display().to_string(),
            absolute,
            bytes: d.bytes,
            sha256: d.sha256,
        })
    }

    /// Fails, naming the file, when it is gone or its size differs (a stat: cheap enough for
    /// every input in every chunk job).
    pub fn check_size(&self) -> Result<()> {
        let meta = std::fs::metadata(&self.absolute).with_context(|| {
            format!(
                "input {} (planned as {}) cannot be read",
                self.absolute.display(),
                self.path
            )
        })?;
        ensure!(
            meta.len() == self.bytes,
            "input {} changed since the plan: {} bytes, planned with {}",
            self.absolute.display(),
            meta.len(),
            self.bytes
        );
        Ok(())
    }

    /// Fails, naming the file, when its content differs from the plan's.
    pub fn check_content(&self) -> Result<()> {
        self.check_size()?;
        let d = fingerprint::file_digest(&self.absolute)?;
        ensure!(
            d.sha256 == self.sha256,
            "input {} changed since the plan: its SHA-256 is {}, planned with {}",
            self.absolute.display(),
            d.sha256,
            self.sha256
        );
        Ok(())
    }
}

/// The weights a plan ran with.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "kind")]
pub enum WeightsIdentity {
    /// A checkpoint, identified by [`fingerprint::checkpoint_digest`]; the path is where it
    /// was, not part of the identity (another machine may keep it elsewhere).
    Checkpoint {
        path: PathBuf,
        bytes: u64,
        sampled_sha256: String,
    },
    /// Seeded random weights of the configured shapes.
    Random { seed: u64 },
}

impl WeightsIdentity {
    pub fn checkpoint(path: &Path) -> Result<WeightsIdentity> {
        let FileDigest { bytes, sha256 } = fingerprint::checkpoint_digest(path)?;
        Ok(WeightsIdentity::Checkpoint {
            path: std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf()),
            bytes,
            sampled_sha256: sha256,
        })
    }

    fn describe(&self) -> String {
        match self {
            WeightsIdentity::Checkpoint {
                path,
                bytes,
                sampled_sha256,
            } => format!(
                "{} ({bytes} bytes, sampled SHA-256 {sampled_sha256})",
                path.display()
            ),
            WeightsIdentity::Random { seed } => format!("random weights of seed {seed}"),
        }
    }

    fn same(&self, other: &WeightsIdentity) -> bool {
        match (self, other) {
            (
                WeightsIdentity::Checkpoint {
                    bytes: a,
                    sampled_sha256: ha,
                    ..
                },
                WeightsIdentity::Checkpoint {
                    bytes: b,
                    sampled_sha256: hb,
                    ..
                },
            ) => a == b && ha == hb,
            (a, b) => a == b,
        }
    }
}

/// The model a plan ran: its description and its weights.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelIdentity {
    /// Where the description came from (a `--config` file, or the built-in VGGT-1B).
    pub config: String,
    /// SHA-256 of the description as parsed, so the same model read from another file (or
    /// spelled differently) is the same model.
    pub config_sha256: String,
    pub weights: WeightsIdentity,
}

impl ModelIdentity {
    pub fn new(
        config_source: String,
        config: &crate::model::Config,
        weights: WeightsIdentity,
    ) -> Self {
        ModelIdentity {
            config: config_source,
            // Debug prints every field, floats in their shortest round-trip form.
            config_sha256: fingerprint::sha256_bytes(format!("{config:?}").as_bytes()),
            weights,
        }
    }

    /// Fails, naming both, when `now` is another model than the plan's.
    pub fn check_same(&self, now: &ModelIdentity) -> Result<()> {
        ensure!(
            self.config_sha256 == now.config_sha256,
            "the model description differs from the plan's: {} now, {} at plan time",
            now.config,
            self.config
        );
        ensure!(
            self.weights.same(&now.weights),
            "the weights differ from the plan's: {} now, {} at plan time",
            now.weights.describe(),
            self.weights.describe()
        );
        Ok(())
    }
}

/// What went into a plan: everything that shapes its results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The folder relative input paths were named from.
    pub cwd: PathBuf,
    pub inputs: Vec<InputFile>,
    pub model: ModelIdentity,
    pub preprocess: PreprocessOptions,
    pub options: ReconstructOptions,
    /// The device the plan ran on: another one gives other bits.
    pub device: String,
}

/// `plan.json`: the provenance, the chunks as run, and what the plan measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub davggt_version: String,
    /// SHA-256 over the provenance, the layout and the token files: every chunk result
    /// records it, so a result of another plan is known stale.
    pub plan_id: String,
    pub provenance: Provenance,
    pub frames: usize,
    pub image_size: ImageSize,
    pub layout: ChunkLayout,
    /// SHA-256 of each chunk's token file, checked before the chunk runs.
    pub token_sha256: Vec<String>,
    /// SHA-256 of `similarity.safetensors`, when the run partitioned.
    pub similarity_sha256: Option<String>,
    /// The plan's stage figures and notes.
    pub record: RunRecord,
}

impl Manifest {
    /// The chunk count K; chunks are 0..K−1, chunk 0 run by the plan.
    pub fn chunks(&self) -> usize {
        self.layout.chunks.len()
    }

    /// The frames of chunk `k`, or an error naming the valid range.
    pub fn chunk_frames(&self, k: usize) -> Result<&[usize]> {
        let kk = self.chunks();
        self.layout
            .chunks
            .get(k)
            .map(Vec::as_slice)
            .with_context(|| format!("there is no chunk {k}: the plan has chunks 0..{}", kk - 1))
    }

    /// The identity every result of this plan carries.
    pub fn compute_plan_id(
        provenance: &Provenance,
        layout: &ChunkLayout,
        token_sha256: &[String],
        similarity_sha256: Option<&str>,
    ) -> String {
        let v = serde_json::json!({
            "format": FORMAT,
            "provenance": provenance,
            "layout": layout,
            "token_sha256": token_sha256,
            "similarity_sha256": similarity_sha256,
        });
        fingerprint::sha256_bytes(v.to_string().as_bytes())
    }
}

/// What a chunk result records beside its predictions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChunkMeta {
    pub format: String,
    pub plan_id: String,
    pub chunk: usize,
    pub frames: Vec<usize>,
    /// The device it ran on.
    pub device: String,
    pub seconds: f64,
    pub peak_gpu_bytes: Option<u64>,
    pub peak_live_gpu_bytes: Option<u64>,
}

/// Whether chunk K's result can be merged.
#[derive(Debug, Clone, PartialEq)]
pub enum ChunkState {
    Done(ChunkMeta),
    Missing,
    /// A result of another plan, or a file that is no chunk result; the text says which.
    Stale(String),
}

/// A work directory.
pub struct WorkDir {
    root: PathBuf,
}

impl WorkDir {
    pub fn new(root: &Path) -> WorkDir {
        WorkDir {
            root: root.to_path_buf(),
        }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn manifest_path(&self) -> PathBuf {
        self.root.join("plan.json")
    }

    pub fn tokens_path(&self, k: usize) -> PathBuf {
        self.root.join("tokens").join(format!("{k}.safetensors"))
    }

    pub fn chunk_path(&self, k: usize) -> PathBuf {
        self.root.join("chunks").join(format!("{k}.safetensors"))
    }

    pub fn similarity_path(&self) -> PathBuf {
        self.root.join("similarity.safetensors")
    }

    /// `plan.json`, refused with a clear error when absent or of another format.
    pub fn read_manifest(&self) -> Result<Manifest> {
        let p = self.manifest_path();
        if !p.is_file() {
            bail!(
                "{} holds no plan ({} is missing): run `davggt plan IMAGES… --work {}` first",
                self.root.display(),
                p.display(),
                self.root.display()
            );
        }
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{} is not JSON", p.display()))?;
        let format = v.get("format").and_then(|f| f.as_str()).unwrap_or("none");
        ensure!(
            format == FORMAT,
            "{} is a work directory of format {format:?}; this davggt ({}) reads {FORMAT:?}: plan again into a new work directory",
            self.root.display(),
            env!("CARGO_PKG_VERSION")
        );
        serde_json::from_value(v).with_context(|| format!("reading the plan {}", p.display()))
    }

    pub fn write_manifest(&self, m: &Manifest) -> Result<()> {
        let text = serde_json::to_string_pretty(m).context("serialising the plan")?;
        crate::io::atomic::write_bytes(&self.manifest_path(), text.as_bytes())
    }

    /// Removes `plan.json`, so that a plan being replaced is never read beside half of its
    /// successor's files.
    pub fn remove_manifest(&self) -> Result<()> {
        let p = self.manifest_path();
        match std::fs::remove_file(&p) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(e).with_context(|| format!("removing {}", p.display()))
            }
            _ => Ok(()),
        }
    }

    /// Writes chunk `k`'s tokens in the cache's dtype (f16 values widened to f32 and back are
    /// unchanged); returns the file's SHA-256.
    pub fn write_tokens(
        &self,
        k: usize,
        tokens: &EncodedFrames,
        dtype: TokenDtype,
    ) -> Result<String> {
        let (dt, bytes): (Dtype, Vec<u8>) = match dtype {
            TokenDtype::F16 => (
                Dtype::F16,
                tokens
                    .tokens
                    .iter()
                    .flat_map(|&v| f16::from_f32(v).to_le_bytes())
                    .collect(),
            ),
            TokenDtype::F32 => (
                Dtype::F32,
                tokens
                    .tokens
                    .iter()
                    .flat_map(|&v| v.to_le_bytes())
                    .collect(),
            ),
        };
        let shape = vec![tokens.frames, tokens.patches, tokens.dim];
        let meta = serde_json::json!({ "chunk": k }).to_string();
        write_safetensors(
            &self.tokens_path(k),
            &[("tokens", dt, shape, &bytes)],
            &meta,
        )
    }

    /// Chunk `k`'s tokens as f32, checked against the plan's SHA-256 of the file.
    pub fn read_tokens(&self, k: usize, sha256: &str, frames: usize) -> Result<EncodedFrames> {
        let p = self.tokens_path(k);
        let bytes = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        let got = fingerprint::sha256_bytes(&bytes);
        ensure!(
            got == sha256,
            "{} is not the plan's (SHA-256 {got}, planned {sha256}): plan again",
            p.display()
        );
        let st = SafeTensors::deserialize(&bytes)
            .with_context(|| format!("{} is not a safetensors file", p.display()))?;
        let t = st
            .tensor("tokens")
            .with_context(|| format!("{} holds no tokens", p.display()))?;
        let shape = t.shape().to_vec();
        ensure!(
            shape.len() == 3 && shape[0] == frames,
            "{}: tokens of shape {shape:?} for a chunk of {frames}",
            p.display()
        );
        let tokens = match t.dtype() {
            Dtype::F16 => bytemuck::pod_collect_to_vec::<u8, f16>(t.data())
                .into_iter()
                .map(f16::to_f32)
                .collect(),
            Dtype::F32 => bytemuck::pod_collect_to_vec::<u8, f32>(t.data()),
            other => bail!("{}: tokens of dtype {other:?}", p.display()),
        };
        Ok(EncodedFrames {
            frames,
            patches: shape[1],
            dim: shape[2],
            tokens,
        })
    }

    /// The `[N, N]` similarity; returns the file's SHA-256.
    pub fn write_similarity(&self, s: &[f32], n: usize) -> Result<String> {
        let bytes: &[u8] = bytemuck::cast_slice(s);
        write_safetensors(
            &self.similarity_path(),
            &[("similarity", Dtype::F32, vec![n, n], bytes)],
            "{}",
        )
    }

    pub fn read_similarity(&self, sha256: &str) -> Result<Vec<f32>> {
        let p = self.similarity_path();
        let bytes = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        ensure!(
            fingerprint::sha256_bytes(&bytes) == sha256,
            "{} is not the plan's: plan again",
            p.display()
        );
        let st = SafeTensors::deserialize(&bytes)
            .with_context(|| format!("{} is not a safetensors file", p.display()))?;
        let t = st
            .tensor("similarity")
            .with_context(|| format!("{} holds no similarity", p.display()))?;
        Ok(bytemuck::pod_collect_to_vec::<u8, f32>(t.data()))
    }

    /// Writes chunk `meta.chunk`'s predictions: cameras in f64 and maps in f32, the values
    /// exactly as held, so the merge of read-back results is the merge of the originals.
    pub fn write_chunk(&self, meta: &ChunkMeta, p: &[FramePrediction]) -> Result<()> {
        ensure!(!p.is_empty(), "chunk {} has no frames", meta.chunk);
        let s = p.len();
        let (h, w) = (p[0].height, p[0].width);
        let f64s = |v: Vec<f64>| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let f32s = |v: Vec<f32>| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let extrinsic = f64s(
            p.iter()
                .flat_map(|f| f.camera.extrinsic.into_iter().flatten())
                .collect(),
        );
        let k = |i: &Intrinsics| [i.fx, i.fy, i.cx, i.cy];
        let intrinsics = f64s(p.iter().flat_map(|f| k(&f.camera.intrinsics)).collect());
        let map = |g: &dyn Fn(&FramePrediction) -> &[f32]| -> Vec<u8> {
            f32s(p.iter().flat_map(|f| g(f).iter().copied()).collect())
        };
        let depth = map(&|f| &f.depth);
        let depth_conf = map(&|f| &f.depth_conf);
        let points = p.iter().all(|f| f.world_points.is_some());
        let mut tensors: Vec<(&str, Dtype, Vec<usize>, &[u8])> = vec![
            ("extrinsic", Dtype::F64, vec![s, 3, 4], &extrinsic),
            (
                "intrinsics_fx_fy_cx_cy",
                Dtype::F64,
                vec![s, 4],
                &intrinsics,
            ),
            ("depth", Dtype::F32, vec![s, h, w], &depth),
            ("depth_conf", Dtype::F32, vec![s, h, w], &depth_conf),
        ];
        let (wp, wpc);
        if points {
            wp = f32s(
                p.iter()
                    .flat_map(|f| f.world_points.iter().flatten().flatten().copied())
                    .collect(),
            );
            wpc = f32s(
                p.iter()
                    .flat_map(|f| f.world_points_conf.iter().flatten().copied())
                    .collect(),
            );
            tensors.push(("world_points", Dtype::F32, vec![s, h, w, 3], &wp));
            tensors.push(("world_points_conf", Dtype::F32, vec![s, h, w], &wpc));
        }
        let chunk = meta.chunk;
        let meta_json = serde_json::to_string(meta).context("serialising a chunk's record")?;
        write_safetensors(&self.chunk_path(chunk), &tensors, &meta_json)?;
        Ok(())
    }

    /// Whether chunk `k` holds a result of this plan: its header alone is read.
    pub fn chunk_state(&self, k: usize, m: &Manifest) -> ChunkState {
        let p = self.chunk_path(k);
        if !p.exists() {
            return ChunkState::Missing;
        }
        let meta = match read_meta(&p).and_then(|s| {
            serde_json::from_str::<ChunkMeta>(&s).context("its record is not a chunk's")
        }) {
            Ok(meta) => meta,
            Err(e) => return ChunkState::Stale(format!("{}: {e:#}", p.display())),
        };
        let frames = m.layout.chunks.get(k);
        if meta.plan_id != m.plan_id || meta.chunk != k || Some(&meta.frames) != frames {
            return ChunkState::Stale(format!(
                "{} is a result of another plan ({}), not of this one ({})",
                p.display(),
                meta.plan_id,
                m.plan_id
            ));
        }
        ChunkState::Done(meta)
    }

    /// Chunk `k`'s predictions, in chunk order.
    pub fn read_chunk(&self, k: usize, m: &Manifest) -> Result<Vec<FramePrediction>> {
        match self.chunk_state(k, m) {
            ChunkState::Done(_) => {}
            ChunkState::Missing => bail!("chunk {k} has no result yet"),
            ChunkState::Stale(why) => bail!("chunk {k} is stale: {why}"),
        }
        let p = self.chunk_path(k);
        let bytes = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        let st = SafeTensors::deserialize(&bytes)
            .with_context(|| format!("{} is not a safetensors file", p.display()))?;
        let frames = m.chunk_frames(k)?.len();
        let ImageSize {
            width: w,
            height: h,
        } = m.image_size;
        let get = |name: &str, dtype: Dtype, shape: &[usize]| -> Result<Vec<u8>> {
            let t = st
                .tensor(name)
                .with_context(|| format!("{}: no tensor {name}", p.display()))?;
            ensure!(
                t.dtype() == dtype && t.shape() == shape,
                "{}: {name} is {:?} {:?}, expected {dtype:?} {shape:?}",
                p.display(),
                t.dtype(),
                t.shape()
            );
            Ok(t.data().to_vec())
        };
        let extrinsic: Vec<f64> =
            bytemuck::pod_collect_to_vec(&get("extrinsic", Dtype::F64, &[frames, 3, 4])?);
        let intr: Vec<f64> =
            bytemuck::pod_collect_to_vec(&get("intrinsics_fx_fy_cx_cy", Dtype::F64, &[frames, 4])?);
        let depth: Vec<f32> =
            bytemuck::pod_collect_to_vec(&get("depth", Dtype::F32, &[frames, h, w])?);
        let depth_conf: Vec<f32> =
            bytemuck::pod_collect_to_vec(&get("depth_conf", Dtype::F32, &[frames, h, w])?);
        let has_points = st.tensor("world_points").is_ok();
        let (wp, wpc): (Vec<f32>, Vec<f32>) = if has_points {
            (
                bytemuck::pod_collect_to_vec(&get("world_points", Dtype::F32, &[frames, h, w, 3])?),
                bytemuck::pod_collect_to_vec(&get(
                    "world_points_conf",
                    Dtype::F32,
                    &[frames, h, w],
                )?),
            )
        } else {
            (Vec::new(), Vec::new())
        };
        let hw = h * w;
        Ok((0..frames)
            .map(|j| FramePrediction {
                width: w,
                height: h,
                camera: Camera {
                    extrinsic: std::array::from_fn(|r| {
                        std::array::from_fn(|c| extrinsic[j * 12 + r * 4 + c])
                    }),
                    intrinsics: Intrinsics {
                        fx: intr[j * 4],
                        fy: intr[j * 4 + 1],
                        cx: intr[j * 4 + 2],
                        cy: intr[j * 4 + 3],
                    },
                },
                depth: depth[j * hw..(j + 1) * hw].to_vec(),
                depth_conf: depth_conf[j * hw..(j + 1) * hw].to_vec(),
                world_points: has_points.then(|| {
                    wp[j * hw * 3..(j + 1) * hw * 3]
                        .chunks_exact(3)
                        .map(|q| [q[0], q[1], q[2]])
                        .collect()
                }),
                world_points_conf: has_points.then(|| wpc[j * hw..(j + 1) * hw].to_vec()),
            })
            .collect())
    }
}

/// One safetensors file of raw little-endian tensors and one metadata entry, written
/// atomically; returns its SHA-256.
fn write_safetensors(
    path: &Path,
    tensors: &[(&str, Dtype, Vec<usize>, &[u8])],
    meta: &str,
) -> Result<String> {
    let views = tensors
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            let v = safetensors::tensor::TensorView::new(*dtype, shape.clone(), bytes)
                .with_context(|| format!("tensor {name} of shape {shape:?}"))?;
            Ok((name.to_string(), v))
        })
        .collect::<Result<Vec<_>>>()?;
    let metadata = std::collections::HashMap::from([(META_KEY.to_string(), meta.to_string())]);
    let bytes = safetensors::serialize(views, Some(metadata))
        .with_context(|| format!("serialising {}", path.display()))?;
    crate::io::atomic::write_bytes(path, &bytes)?;
    Ok(fingerprint::sha256_bytes(&bytes))
}

/// The `davggt` metadata entry of a safetensors file, from its header alone.
fn read_meta(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path)?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len)
        .context("too short for safetensors")?;
    let n = u64::from_le_bytes(len);
    let size = f.metadata()?.len();
    ensure!(n <= size - 8, "not a safetensors file");
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header)?;
    let v: serde_json::Value =
        serde_json::from_slice(&header).context("not a safetensors header")?;
    v.get("__metadata__")
        .and_then(|m| m.get(META_KEY))
        .and_then(|s| s.as_str())
        .map(str::to_string)
        .context("no davggt record")
}
