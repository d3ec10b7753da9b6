//! Checkpoint access by official `state_dict` key names: the expected key list derived from a
//! [`Config`], a memory-mapped safetensors reader (f32/f16/bf16 → f32), one-message verification,
//! and seeded random weights of the right shapes for checkpoint-free benchmarks.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use memmap2::Mmap;

use super::config::{Config, DptConfig, TrackConfig};

/// What a parameter is; decides its random initialisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Linear / conv weight.
    Weight,
    Bias,
    NormWeight,
    NormBias,
    /// LayerScale gamma.
    Gamma,
    /// Learned tokens and position embeddings.
    Token,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Spec {
    pub name: String,
    pub shape: Vec<usize>,
    pub kind: Kind,
}

impl Spec {
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
}

struct KeyList(Vec<Spec>);

impl KeyList {
    fn push(&mut self, name: String, shape: &[usize], kind: Kind) {
        self.0.push(Spec {
            name,
            shape: shape.to_vec(),
            kind,
        });
    }
    fn linear(&mut self, p: &str, out: usize, inp: usize) {
        self.push(format!("{p}.weight"), &[out, inp], Kind::Weight);
        self.push(format!("{p}.bias"), &[out], Kind::Bias);
    }
    fn conv(&mut self, p: &str, out: usize, inp: usize, k: usize, bias: bool) {
        self.push(format!("{p}.weight"), &[out, inp, k, k], Kind::Weight);
        if bias {
            self.push(format!("{p}.bias"), &[out], Kind::Bias);
        }
    }
    fn norm(&mut self, p: &str, d: usize) {
        self.push(format!("{p}.weight"), &[d], Kind::NormWeight);
        self.push(format!("{p}.bias"), &[d], Kind::NormBias);
    }
    /// `vggt/layers/block.py` Block (also the DINO NestedTensorBlock).
    fn block(&mut self, p: &str, dim: usize, hidden: usize, qk_head_dim: Option<usize>) {
        self.norm(&format!("{p}.norm1"), dim);
        self.linear(&format!("{p}.attn.qkv"), 3 * dim, dim);
        if let Some(hd) = qk_head_dim {
            self.norm(&format!("{p}.attn.q_norm"), hd);
            self.norm(&format!("{p}.attn.k_norm"), hd);
        }
        self.linear(&format!("{p}.attn.proj"), dim, dim);
        self.push(format!("{p}.ls1.gamma"), &[dim], Kind::Gamma);
        self.norm(&format!("{p}.norm2"), dim);
        self.linear(&format!("{p}.mlp.fc1"), hidden, dim);
        self.linear(&format!("{p}.mlp.fc2"), dim, hidden);
        self.push(format!("{p}.ls2.gamma"), &[dim], Kind::Gamma);
    }
    fn dpt(
        &mut self,
        p: &str,
        dim_in: usize,
        features: usize,
        oc: [usize; 4],
        out: Option<(usize, usize)>,
    ) {
        self.norm(&format!("{p}.norm"), dim_in);
        for (i, &c) in oc.iter().enumerate() {
            self.conv(&format!("{p}.projects.{i}"), c, dim_in, 1, true);
        }
        // ConvTranspose2d weights are [in, out, k, k]; in = out here.
        self.conv(&format!("{p}.resize_layers.0"), oc[0], oc[0], 4, true);
        self.conv(&format!("{p}.resize_layers.1"), oc[1], oc[1], 2, true);
        self.conv(&format!("{p}.resize_layers.3"), oc[3], oc[3], 3, true);
        for (i, &c) in oc.iter().enumerate() {
            self.conv(
                &format!("{p}.scratch.layer{}_rn", i + 1),
                features,
                c,
                3,
                false,
            );
        }
        for r in 1..=4 {
            let q = format!("{p}.scratch.refinenet{r}");
            self.conv(&format!("{q}.out_conv"), features, features, 1, true);
            for u in 1..=2 {
                if r == 4 && u == 1 {
                    continue;
                }
                for c in 1..=2 {
                    let n = format!("{q}.resConfUnit{u}.conv{c}");
                    self.conv(&n, features, features, 3, true);
                }
            }
        }
        match out {
            Some((hf2, od)) => {
                let f2 = features / 2;
                self.conv(&format!("{p}.scratch.output_conv1"), f2, features, 3, true);
                self.conv(&format!("{p}.scratch.output_conv2.0"), hf2, f2, 3, true);
                self.conv(&format!("{p}.scratch.output_conv2.2"), od, hf2, 1, true);
            }
            None => self.conv(
                &format!("{p}.scratch.output_conv1"),
                features,
                features,
                3,
                true,
            ),
        }
    }
}

fn dpt_head(k: &mut KeyList, p: &str, h: &DptConfig) {
    k.dpt(
        p,
        h.dim_in,
        h.features,
        h.out_channels,
        Some((h.head_features_2, h.output_dim)),
    );
}

/// Every tensor of the official `state_dict` for `cfg`, with shapes (the track head included
/// when the config has one).
pub fn expected_keys(cfg: &Config) -> Vec<Spec> {
    let mut k = KeyList(Vec::new());
    let a = &cfg.aggregator;
    let d = &cfg.dino;
    let c = a.embed_dim;
    let nreg = a.num_register_tokens;
    k.push("aggregator.camera_token".into(), &[1, 2, 1, c], Kind::Token);
    k.push(
        "aggregator.register_token".into(),
        &[1, 2, nreg, c],
        Kind::Token,
    );
    let pe = "aggregator.patch_embed";
    let grid = d.img_size / d.patch_size;
    let dc = d.embed_dim;
    k.push(format!("{pe}.cls_token"), &[1, 1, dc], Kind::Token);
    k.push(
        format!("{pe}.pos_embed"),
        &[1, 1 + grid * grid, dc],
        Kind::Token,
    );
    k.push(
        format!("{pe}.register_tokens"),
        &[1, d.num_register_tokens, dc],
        Kind::Token,
    );
    k.push(format!("{pe}.mask_token"), &[1, dc], Kind::Token);
    k.conv(&format!("{pe}.patch_embed.proj"), dc, 3, d.patch_size, true);
    let dino_hidden = (dc as f64 * d.mlp_ratio) as usize;
    for i in 0..d.depth {
        k.block(&format!("{pe}.blocks.{i}"), dc, dino_hidden, None);
    }
    k.norm(&format!("{pe}.norm"), dc);
    let hidden = (c as f64 * a.mlp_ratio) as usize;
    let hd = c / a.num_heads;
    for stack in ["frame_blocks", "global_blocks"] {
        for i in 0..a.depth {
            k.block(&format!("aggregator.{stack}.{i}"), c, hidden, Some(hd));
        }
    }
    let cam = &cfg.camera;
    let cd = cam.dim_in;
    let ch = (cd as f64 * cam.mlp_ratio) as usize;
    for i in 0..cam.trunk_depth {
        k.block(&format!("camera_head.trunk.{i}"), cd, ch, None);
    }
    k.norm("camera_head.token_norm", cd);
    k.norm("camera_head.trunk_norm", cd);
    k.push(
        "camera_head.empty_pose_tokens".into(),
        &[1, 1, 9],
        Kind::Token,
    );
    k.linear("camera_head.embed_pose", cd, 9);
    k.linear("camera_head.poseLN_modulation.1", 3 * cd, cd);
    k.linear("camera_head.pose_branch.fc1", cd / 2, cd);
    k.linear("camera_head.pose_branch.fc2", 9, cd / 2);
    dpt_head(&mut k, "depth_head", &cfg.depth);
    dpt_head(&mut k, "point_head", &cfg.point);
    if let Some(t) = &cfg.track {
        track_head(&mut k, t);
    }
    k.0
}

/// `track_head.*`: the feature extractor (a DPT without output_conv2) and
/// `BaseTrackerPredictor` with its `EfficientUpdateFormer`.
fn track_head(k: &mut KeyList, t: &TrackConfig) {
    k.dpt(
        "track_head.feature_extractor",
        t.dim_in,
        t.features,
        t.out_channels,
        None,
    );
    let p = "track_head.tracker";
    let latent = t.features;
    let hidden = t.hidden_size;
    let mlp = t.mlp_hidden();
    let tin = t.transformer_dim();
    k.push(format!("{p}.query_ref_token"), &[1, 2, tin], Kind::Token);
    k.linear(&format!("{p}.corr_mlp.fc1"), hidden, t.corr_dim());
    k.linear(&format!("{p}.corr_mlp.fc2"), latent, hidden);
    let u = format!("{p}.updateformer");
    if t.use_spaceatt {
        k.push(
            format!("{u}.virual_tracks"),
            &[1, t.num_virtual_tracks, 1, hidden],
            Kind::Token,
        );
    }
    k.norm(&format!("{u}.input_norm"), tin);
    k.linear(&format!("{u}.input_transform"), hidden, tin);
    k.norm(&format!("{u}.output_norm"), hidden);
    k.linear(&format!("{u}.flow_head"), latent + 2, hidden);
    let attn = |k: &mut KeyList, q: &str| {
        k.push(
            format!("{q}.in_proj_weight"),
            &[3 * hidden, hidden],
            Kind::Weight,
        );
        k.push(format!("{q}.in_proj_bias"), &[3 * hidden], Kind::Bias);
        k.linear(&format!("{q}.out_proj"), hidden, hidden);
    };
    let self_stacks: &[&str] = if t.use_spaceatt {
        &["time_blocks", "space_virtual_blocks"]
    } else {
        &["time_blocks"]
    };
    for stack in self_stacks {
        for i in 0..t.depth {
            let b = format!("{u}.{stack}.{i}");
            k.norm(&format!("{b}.norm1"), hidden);
            k.norm(&format!("{b}.norm2"), hidden);
            attn(k, &format!("{b}.attn"));
            k.linear(&format!("{b}.mlp.fc1"), mlp, hidden);
            k.linear(&format!("{b}.mlp.fc2"), hidden, mlp);
        }
    }
    if t.use_spaceatt {
        for stack in ["space_point2virtual_blocks", "space_virtual2point_blocks"] {
            for i in 0..t.depth {
                let b = format!("{u}.{stack}.{i}");
                k.norm(&format!("{b}.norm1"), hidden);
                k.norm(&format!("{b}.norm_context"), hidden);
                k.norm(&format!("{b}.norm2"), hidden);
                attn(k, &format!("{b}.cross_attn"));
                k.linear(&format!("{b}.mlp.fc1"), mlp, hidden);
                k.linear(&format!("{b}.mlp.fc2"), hidden, mlp);
            }
        }
    }
    k.norm(&format!("{p}.fmap_norm"), latent);
    k.norm(&format!("{p}.ffeat_norm"), latent);
    k.linear(&format!("{p}.ffeat_updater.0"), latent, latent);
    k.linear(&format!("{p}.vis_predictor.0"), 1, latent);
    if t.predict_conf {
        k.linear(&format!("{p}.conf_predictor.0"), 1, latent);
    }
}

/// Every tensor of the track head for `t`, with shapes.
pub fn track_keys(t: &TrackConfig) -> Vec<Spec> {
    let mut k = KeyList(Vec::new());
    track_head(&mut k, t);
    k.0
}

/// Keys the model never reads: accepted when present, ignored.
pub fn is_ignored_key(name: &str) -> bool {
    name.starts_with("track_head.")
}

/// One tensor entry of a safetensors header.
#[derive(Debug, Clone)]
pub struct Entry {
    pub dtype: String,
    pub shape: Vec<usize>,
    pub start: usize,
    pub end: usize,
}

/// A memory-mapped safetensors checkpoint.
pub struct WeightFile {
    pub path: PathBuf,
    mmap: Arc<Mmap>,
    pub entries: BTreeMap<String, Entry>,
}

impl WeightFile {
    pub fn open(path: &Path) -> Result<WeightFile> {
        if path.is_dir() {
            anyhow::bail!(
                "{} is a folder; give the checkpoint file inside it (e.g. model.safetensors)",
                path.display()
            );
        }
        let f = File::open(path).with_context(|| format!("opening {}", path.display()))?;
        // SAFETY: the file is opened read-only; a concurrent truncation by another process is
        // the usual mmap caveat and would be a user error.
        let mmap =
            unsafe { Mmap::map(&f) }.with_context(|| format!("mapping {}", path.display()))?;
        let bad =
            |why: &str| anyhow::anyhow!("{} is not a safetensors file: {why}", path.display());
        if mmap.len() < 8 {
            return Err(bad("shorter than 8 bytes"));
        }
        let n = u64::from_le_bytes(mmap[..8].try_into().unwrap()) as usize;
        if n > mmap.len() - 8 {
            return Err(bad("header length exceeds the file"));
        }
        let header: serde_json::Value =
            serde_json::from_slice(&mmap[8..8 + n]).map_err(|e| bad(&format!("header: {e}")))?;
        let obj = header
            .as_object()
            .ok_or_else(|| bad("header is not an object"))?;
        let data_start = 8 + n;
        let mut entries = BTreeMap::new();
        for (name, v) in obj {
            if name == "__metadata__" {
                continue;
            }
            let dtype = v
                .get("dtype")
                .and_then(|x| x.as_str())
                .ok_or_else(|| bad(&format!("{name} has no dtype")))?
                .to_string();
            let shape: Vec<usize> = v
                .get("shape")
                .and_then(|x| x.as_array())
                .and_then(|a| a.iter().map(|d| d.as_u64().map(|d| d as usize)).collect())
                .ok_or_else(|| bad(&format!("{name} has no valid shape")))?;
            let offs: Vec<usize> = v
                .get("data_offsets")
                .and_then(|x| x.as_array())
                .and_then(|a| a.iter().map(|d| d.as_u64().map(|d| d as usize)).collect())
                .filter(|o: &Vec<usize>| o.len() == 2 && o[0] <= o[1])
                .ok_or_else(|| bad(&format!("{name} has no valid data_offsets")))?;
            if offs[1] > mmap.len() - data_start {
                return Err(bad(&format!(
                    "{name}'s data lies beyond the end of the file"
                )));
            }
            let width = match dtype.as_str() {
                "F64" | "I64" | "U64" => 8,
                "F32" | "I32" | "U32" => 4,
                "F16" | "BF16" | "I16" | "U16" => 2,
                "U8" | "I8" | "BOOL" => 1,
                other => return Err(bad(&format!("{name} has the unsupported dtype {other}"))),
            };
            let bytes = shape
                .iter()
                .try_fold(width, |a: usize, &d| a.checked_mul(d));
            if bytes != Some(offs[1] - offs[0]) {
                return Err(bad(&format!(
                    "{name}: shape {shape:?} of {dtype} does not fit its {} data bytes",
                    offs[1] - offs[0]
                )));
            }
            entries.insert(
                name.clone(),
                Entry {
                    dtype,
                    shape,
                    start: data_start + offs[0],
                    end: data_start + offs[1],
                },
            );
        }
        Ok(WeightFile {
            path: path.to_path_buf(),
            mmap: Arc::new(mmap),
            entries,
        })
    }

    /// One tensor's bytes in place, with their storage type.
    pub fn mapped(&self, name: &str) -> Result<crate::ops::MappedWeight<'_>> {
        use crate::ops::WeightDType;
        let e = self
            .entries
            .get(name)
            .with_context(|| format!("{} has no tensor {name}", self.path.display()))?;
        let dtype = match e.dtype.as_str() {
            "F32" => WeightDType::F32,
            "F16" => WeightDType::F16,
            "BF16" => WeightDType::Bf16,
            other => bail!("tensor {name}: dtype {other} is not supported (F32, F16, BF16)"),
        };
        let n: usize = e.shape.iter().product();
        if e.end - e.start != n * dtype.bytes() {
            bail!(
                "tensor {name}: {} bytes for shape {:?} in {}",
                e.end - e.start,
                e.shape,
                e.dtype
            );
        }
        Ok(crate::ops::MappedWeight {
            map: &self.mmap,
            start: e.start,
            end: e.end,
            dtype,
        })
    }

    /// One tensor converted to f32.
    pub fn read_f32(&self, name: &str) -> Result<Vec<f32>> {
        let e = self
            .entries
            .get(name)
            .with_context(|| format!("{} has no tensor {name}", self.path.display()))?;
        let n: usize = e.shape.iter().product();
        let bytes = &self.mmap[e.start..e.end];
        let width = match e.dtype.as_str() {
            "F32" => 4,
            "F16" | "BF16" => 2,
            other => bail!("tensor {name}: dtype {other} is not supported (F32, F16, BF16)"),
        };
        if bytes.len() != n * width {
            bail!(
                "tensor {name}: {} bytes for shape {:?} in {}",
                bytes.len(),
                e.shape,
                e.dtype
            );
        }
        Ok(match e.dtype.as_str() {
            "F32" => bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                .collect(),
            "F16" => bytes
                .chunks_exact(2)
                .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                .collect(),
            _ => bytes
                .chunks_exact(2)
                .map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32())
                .collect(),
        })
    }
}

/// Differences between a checkpoint and the expected layout.
#[derive(Debug, Default, Clone)]
pub struct Mismatch {
    pub missing: Vec<String>,
    pub unexpected: Vec<String>,
    pub shape: Vec<(String, Vec<usize>, Vec<usize>)>,
    pub dtype: Vec<(String, String)>,
}

impl Mismatch {
    pub fn is_empty(&self) -> bool {
        self.missing.is_empty()
            && self.unexpected.is_empty()
            && self.shape.is_empty()
            && self.dtype.is_empty()
    }
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let list = |f: &mut std::fmt::Formatter<'_>, title: &str, v: Vec<String>| {
            if v.is_empty() {
                return Ok(());
            }
            writeln!(f, "  {} {title}:", v.len())?;
            for s in v.iter().take(40) {
                writeln!(f, "    {s}")?;
            }
            if v.len() > 40 {
                writeln!(f, "    … and {} more", v.len() - 40)?;
            }
            Ok(())
        };
        list(f, "missing key(s)", self.missing.clone())?;
        list(f, "unexpected key(s)", self.unexpected.clone())?;
        list(
            f,
            "shape mismatch(es)",
            self.shape
                .iter()
                .map(|(n, have, want)| format!("{n}: file has {have:?}, expected {want:?}"))
                .collect(),
        )?;
        list(
            f,
            "unsupported dtype(s)",
            self.dtype
                .iter()
                .map(|(n, d)| format!("{n}: {d} (F32, F16 and BF16 are supported)"))
                .collect(),
        )
    }
}

/// Compares a file's tensors with the expected layout (track-head keys are accepted either way).
pub fn compare(file: &WeightFile, expected: &[Spec]) -> Mismatch {
    let mut m = compare_present(file, expected, is_ignored_key);
    let want: HashMap<&str, &Spec> = expected.iter().map(|s| (s.name.as_str(), s)).collect();
    for name in file.entries.keys() {
        if !want.contains_key(name.as_str()) && !is_ignored_key(name) {
            m.unexpected.push(name.clone());
        }
    }
    m
}

/// The expected tensors a file lacks (unless `may_lack` them) or holds with another shape or
/// an unsupported dtype; the file's other tensors are not looked at.
fn compare_present(file: &WeightFile, expected: &[Spec], may_lack: fn(&str) -> bool) -> Mismatch {
    let mut m = Mismatch::default();
    for s in expected {
        match file.entries.get(&s.name) {
            None if may_lack(&s.name) => {}
            None => m.missing.push(s.name.clone()),
            Some(e) => {
                if e.shape != s.shape {
                    m.shape
                        .push((s.name.clone(), e.shape.clone(), s.shape.clone()));
                }
                if !matches!(e.dtype.as_str(), "F32" | "F16" | "BF16") {
                    m.dtype.push((s.name.clone(), e.dtype.clone()));
                }
            }
        }
    }
    m
}

/// Where parameters come from.
pub enum Source {
    File(WeightFile),
    /// Seeded random weights of the expected shapes (no checkpoint; for benchmarks).
    Random {
        seed: u64,
    },
}

/// A verified weight source: every tensor the model reads is known to exist with its shape.
pub struct Weights {
    pub source: Source,
    specs: HashMap<String, Spec>,
}

impl Weights {
    /// Opens and verifies a checkpoint against `cfg`: one error listing every difference.
    pub fn open(path: &Path, cfg: &Config) -> Result<Weights> {
        let file = WeightFile::open(path)?;
        Weights::from_file(file, cfg)
    }

    pub fn from_file(file: WeightFile, cfg: &Config) -> Result<Weights> {
        let expected = expected_keys(cfg);
        let m = compare(&file, &expected);
        if !m.is_empty() {
            bail!(
                "{} does not match the model configuration:\n{m}",
                file.path.display()
            );
        }
        check_finite(&file, &expected)?;
        Ok(Weights {
            source: Source::File(file),
            specs: expected.into_iter().map(|s| (s.name.clone(), s)).collect(),
        })
    }

    /// Opens a checkpoint for the track head alone: every `track_head.*` tensor `t` needs must
    /// be there with its shape (other tensors, e.g. the rest of `model.safetensors`, are left
    /// unread).
    pub fn open_track(path: &Path, t: &TrackConfig) -> Result<Weights> {
        let file = WeightFile::open(path)?;
        let expected = track_keys(t);
        let m = compare_present(&file, &expected, |_| false);
        if !m.is_empty() {
            bail!(
                "{} does not hold the track head of this configuration:\n{m}",
                file.path.display()
            );
        }
        check_finite(&file, &expected)?;
        Ok(Weights {
            source: Source::File(file),
            specs: expected.into_iter().map(|s| (s.name.clone(), s)).collect(),
        })
    }

    /// Seeded random track-head weights (no checkpoint; for benchmarks).
    pub fn random_track(t: &TrackConfig, seed: u64) -> Weights {
        Weights {
            source: Source::Random { seed },
            specs: track_keys(t)
                .into_iter()
                .map(|s| (s.name.clone(), s))
                .collect(),
        }
    }

    pub fn random(cfg: &Config, seed: u64) -> Weights {
        Weights {
            source: Source::Random { seed },
            specs: expected_keys(cfg)
                .into_iter()
                .map(|s| (s.name.clone(), s))
                .collect(),
        }
    }

    pub fn spec(&self, name: &str) -> Result<&Spec> {
        self.specs
            .get(name)
            .with_context(|| format!("the model asked for {name}, which the configuration lacks"))
    }

    /// A tensor's bytes in the mapped checkpoint (`None` for random weights).
    pub fn mapped(&self, name: &str) -> Result<Option<crate::ops::MappedWeight<'_>>> {
        self.spec(name)?;
        match &self.source {
            Source::File(f) => Ok(Some(f.mapped(name)?)),
            Source::Random { .. } => Ok(None),
        }
    }

    /// A tensor as f32 with its shape.
    pub fn get(&self, name: &str) -> Result<(Vec<f32>, Vec<usize>)> {
        let spec = self.spec(name)?;
        let data = match &self.source {
            Source::File(f) => f.read_f32(name)?,
            Source::Random { seed } => random_weight(spec, *seed),
        };
        Ok((data, spec.shape.clone()))
    }
}

/// A NaN or ∞ weight poisons every output: names the first tensor of `expected` holding one,
/// before anything runs.
fn check_finite(file: &WeightFile, expected: &[Spec]) -> Result<()> {
    use rayon::prelude::*;
    let bad = expected.par_iter().find_map_first(|s| {
        let e = file.entries.get(&s.name)?;
        first_non_finite(&e.dtype, &file.mmap[e.start..e.end]).map(|i| (&s.name, i))
    });
    if let Some((name, i)) = bad {
        bail!(
            "{}: weight {name} holds a non-finite value (element {i}); the checkpoint is damaged",
            file.path.display()
        );
    }
    Ok(())
}

/// The index of the first NaN or infinity in little-endian float data (an all-ones exponent),
/// or `None`; other dtypes are never non-finite.
fn first_non_finite(dtype: &str, bytes: &[u8]) -> Option<usize> {
    match dtype {
        "F32" => bytes.chunks_exact(4).position(|b| {
            u32::from_le_bytes([b[0], b[1], b[2], b[3]]) & 0x7f80_0000 == 0x7f80_0000
        }),
        "F16" => bytes
            .chunks_exact(2)
            .position(|b| u16::from_le_bytes([b[0], b[1]]) & 0x7c00 == 0x7c00),
        "BF16" => bytes
            .chunks_exact(2)
            .position(|b| u16::from_le_bytes([b[0], b[1]]) & 0x7f80 == 0x7f80),
        "F64" => bytes.chunks_exact(8).position(|b| {
            u64::from_le_bytes(b.try_into().unwrap()) & 0x7ff0_0000_0000_0000
                == 0x7ff0_0000_0000_0000
        }),
        _ => None,
    }
}

/// Deterministic per tensor (the name is hashed into the seed), so results do not depend on the
/// order the model reads tensors. Uniform with the standard deviation of N(0, 0.02²); norm
/// weights 1, norm biases 0, LayerScale 0.1 so the residual branches matter.
fn random_tensor(spec: &Spec, seed: u64) -> Vec<f32> {
    let n = spec.numel();
    match spec.kind {
        Kind::NormWeight => return vec![1.0; n],
        Kind::NormBias => return vec![0.0; n],
        Kind::Gamma => return vec![0.1; n],
        _ => {}
    }
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in spec.name.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
    }
    let mut s = seed ^ h;
    let amp = 0.02 * 3f32.sqrt();
    (0..n)
        .map(|_| {
            // splitmix64
            s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            ((z >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * amp
        })
        .collect()
}

/// The pose delta of a random model: the camera head accumulates four deltas, so a bias of 0.25 on
/// the quaternion's real part and on both FoVs, with the delta's weights scaled down tenfold, gives
/// cameras near the identity with a field of view near 1 rad. Zero-mean weights alone give a
/// FoV ≤ 0 after the ReLU for about half the frames, an infinite focal length, and exports that
/// must refuse the frame.
const RANDOM_POSE_BIAS: [(usize, f32); 3] = [(6, 0.25), (7, 0.25), (8, 0.25)];

fn random_weight(spec: &Spec, seed: u64) -> Vec<f32> {
    let mut v = random_tensor(spec, seed);
    if spec.name == "camera_head.pose_branch.fc2.weight" {
        v.iter_mut().for_each(|x| *x *= 0.1);
    }
    if spec.name == "camera_head.pose_branch.fc2.bias" {
        for (i, b) in RANDOM_POSE_BIAS {
            if i < v.len() {
                v[i] += b;
            }
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vggt_1b_key_list_matches_the_manifest() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/reference/vggt-1b-keys.tsv");
        let Ok(text) = std::fs::read_to_string(&path) else {
            // A user's clone may lack the shared reference; CI must not.
            let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
            assert!(!ci, "{} is missing (CI=true requires it)", path.display());
            eprintln!("SKIPPED: {} not found", path.display());
            return;
        };
        let manifest: Vec<(String, Vec<usize>)> = text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.starts_with("key\t") && !l.is_empty())
            .map(|l| {
                let mut it = l.split('\t');
                let name = it.next().unwrap().to_string();
                let shape = it
                    .next()
                    .unwrap()
                    .split(',')
                    .map(|d| d.parse().unwrap())
                    .collect();
                (name, shape)
            })
            .collect();
        let ours = expected_keys(&Config::vggt_1b());
        let ours_map: HashMap<&str, &Vec<usize>> =
            ours.iter().map(|s| (s.name.as_str(), &s.shape)).collect();
        let theirs: HashMap<&str, &Vec<usize>> =
            manifest.iter().map(|(n, s)| (n.as_str(), s)).collect();
        let mut diffs = Vec::new();
        for (n, s) in &manifest {
            match ours_map.get(n.as_str()) {
                None => diffs.push(format!("missing from ours: {n}")),
                Some(o) if *o != s => diffs.push(format!("{n}: ours {o:?} manifest {s:?}")),
                _ => {}
            }
        }
        for s in &ours {
            if !theirs.contains_key(s.name.as_str()) {
                diffs.push(format!("not in the manifest: {}", s.name));
            }
        }
        assert!(diffs.is_empty(), "{}", diffs.join("\n"));
        assert_eq!(ours.len(), 1797);
        assert_eq!(manifest.len(), 1797);
        let params: usize = ours.iter().map(Spec::numel).sum();
        assert_eq!(params, 1_256_537_516);
        let no_track: usize = ours
            .iter()
            .filter(|s| !is_ignored_key(&s.name))
            .map(Spec::numel)
            .sum();
        assert_eq!(no_track, 1_190_596_120);
    }

    #[test]
    fn f32_f16_bf16_are_read_as_f32() {
        use safetensors::{Dtype, tensor::TensorView};
        let vals = [1.5f32, -0.25, 3.0];
        let f32b: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
        let f16b: Vec<u8> = vals
            .iter()
            .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
            .collect();
        let bf16b: Vec<u8> = vals
            .iter()
            .flat_map(|v| half::bf16::from_f32(*v).to_le_bytes())
            .collect();
        let views = vec![
            ("a", TensorView::new(Dtype::F32, vec![3], &f32b).unwrap()),
            ("b", TensorView::new(Dtype::F16, vec![3], &f16b).unwrap()),
            (
                "c",
                TensorView::new(Dtype::BF16, vec![1, 3], &bf16b).unwrap(),
            ),
        ];
        let bytes = safetensors::serialize(views, None).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.safetensors");
        std::fs::write(&p, bytes).unwrap();
        let f = WeightFile::open(&p).unwrap();
        for k in ["a", "b", "c"] {
            assert_eq!(f.read_f32(k).unwrap(), vals, "{k}");
        }
        assert_eq!(f.entries["c"].shape, vec![1, 3]);
        std::fs::write(&p, b"\x05\0\0\0\0\0\0\0{}").unwrap();
        let e = WeightFile::open(&p).err().unwrap().to_string();
        assert!(e.contains("not a safetensors file"), "{e}");
    }

    #[test]
    fn random_weights_are_deterministic_and_shaped() {
        let cfg = Config::vggt_1b();
        let w = Weights::random(&cfg, 7);
        let (a, s) = w.get("camera_head.embed_pose.weight").unwrap();
        let (b, _) = w.get("camera_head.embed_pose.weight").unwrap();
        assert_eq!(s, vec![2048, 9]);
        assert_eq!(a, b);
        let (c, _) = Weights::random(&cfg, 8)
            .get("camera_head.embed_pose.weight")
            .unwrap();
        assert_ne!(a, c);
        let std = (a.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
        assert!((std - 0.02).abs() < 0.002, "std {std}");
        let (ln, _) = w.get("camera_head.token_norm.weight").unwrap();
        assert!(ln.iter().all(|&v| v == 1.0));
    }
}
