//! Host token cache: every frame's patch tokens as f16 (half the host memory of f32; f32 on
//! request, for runs that must equal a direct VGGT call bit for bit), in memory up to a byte
//! budget and in an anonymous file (of a chosen folder, or the system's temporary one) beyond it,
//! gathered per chunk.

use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::PathBuf;

use anyhow::{Context, Result, ensure};
use half::f16;

use super::chunk_model::EncodedFrames;

/// How tokens are stored on the host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TokenDtype {
    #[default]
    F16,
    F32,
}

impl TokenDtype {
    pub fn bytes(self) -> usize {
        match self {
            TokenDtype::F16 => 2,
            TokenDtype::F32 => 4,
        }
    }
}

enum Slot {
    Empty,
    /// Little-endian values of the cache's dtype.
    Memory(Vec<u8>),
    /// Byte offset in the spill file.
    Spilled(u64),
}

/// Where the tokens live and how much of each.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CacheStats {
    pub frames: usize,
    pub bytes_in_memory: u64,
    pub bytes_spilled: u64,
    pub frames_spilled: usize,
}

pub struct TokenCache {
    patches: usize,
    dim: usize,
    dtype: TokenDtype,
    budget_bytes: u64,
    slots: Vec<Slot>,
    spill: Option<File>,
    spill_dir: Option<PathBuf>,
    spill_len: u64,
    stats: CacheStats,
}

impl TokenCache {
    /// A cache for `frames` frames of `[patches, dim]` tokens holding at most `budget_bytes` in
    /// memory (`u64::MAX`: never spill; 0: spill everything).
    pub fn new(frames: usize, patches: usize, dim: usize, budget_bytes: u64) -> TokenCache {
        Self::with_dtype(frames, patches, dim, budget_bytes, TokenDtype::F16)
    }

    pub fn with_dtype(
        frames: usize,
        patches: usize,
        dim: usize,
        budget_bytes: u64,
        dtype: TokenDtype,
    ) -> TokenCache {
        TokenCache {
            patches,
            dim,
            dtype,
            budget_bytes,
            slots: (0..frames).map(|_| Slot::Empty).collect(),
            spill: None,
            spill_dir: None,
            spill_len: 0,
            stats: CacheStats::default(),
        }
    }

    /// Spill into an anonymous file of `dir` rather than the system's temporary folder (which
    /// may be memory).
    pub fn spilling_into(mut self, dir: Option<PathBuf>) -> TokenCache {
        self.spill_dir = dir;
        self
    }

    fn frame_values(&self) -> usize {
        self.patches * self.dim
    }

    pub fn stats(&self) -> CacheStats {
        self.stats
    }

    /// Stores the tokens of `frames` (in the batch's order), rounding to the cache's dtype.
    pub fn put(&mut self, frames: &[usize], batch: &EncodedFrames) -> Result<()> {
        ensure!(
            batch.frames == frames.len()
                && batch.patches == self.patches
                && batch.dim == self.dim
                && batch.tokens.len() == frames.len() * self.frame_values(),
            "token batch [{}, {}, {}] ({} values) does not match {} frames of [{}, {}]",
            batch.frames,
            batch.patches,
            batch.dim,
            batch.tokens.len(),
            frames.len(),
            self.patches,
            self.dim
        );
        let per = self.frame_values();
        let bytes = (per * self.dtype.bytes()) as u64;
        for (j, &f) in frames.iter().enumerate() {
            ensure!(
                f < self.slots.len(),
                "frame {f} is out of range for the token cache"
            );
            ensure!(
                matches!(self.slots[f], Slot::Empty),
                "frame {f} was encoded twice"
            );
            let src = &batch.tokens[j * per..(j + 1) * per];
            let raw: Vec<u8> = match self.dtype {
                TokenDtype::F16 => src
                    .iter()
                    .flat_map(|&v| f16::from_f32(v).to_le_bytes())
                    .collect(),
                TokenDtype::F32 => src.iter().flat_map(|&v| v.to_le_bytes()).collect(),
            };
            if self.stats.bytes_in_memory + bytes <= self.budget_bytes {
                self.stats.bytes_in_memory += bytes;
                self.slots[f] = Slot::Memory(raw);
            } else {
                let file = match &mut self.spill {
                    Some(file) => file,
                    None => {
                        let file = match &self.spill_dir {
                            Some(d) => tempfile::tempfile_in(d).with_context(|| {
                                format!("creating the token spill file in {}", d.display())
                            })?,
                            None => {
                                tempfile::tempfile().context("creating the token spill file")?
                            }
                        };
                        self.spill.insert(file)
                    }
                };
                file.write_all(&raw)
                    .context("writing the token spill file")?;
                self.slots[f] = Slot::Spilled(self.spill_len);
                self.spill_len += bytes;
                self.stats.bytes_spilled += bytes;
                self.stats.frames_spilled += 1;
            }
            self.stats.frames += 1;
        }
        Ok(())
    }

    /// The tokens of `frames`, in that order, as f32 `[len, patches, dim]`.
    pub fn gather(&self, frames: &[usize]) -> Result<EncodedFrames> {
        let per = self.frame_values();
        let mut tokens = Vec::with_capacity(frames.len() * per);
        let mut buf = vec![0u8; per * self.dtype.bytes()];
        let dtype = self.dtype;
        let decode = |raw: &[u8], out: &mut Vec<f32>| match dtype {
            TokenDtype::F16 => out.extend(
                raw.chunks_exact(2)
                    .map(|b| f16::from_le_bytes([b[0], b[1]]).to_f32()),
            ),
            TokenDtype::F32 => out.extend(
                raw.chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            ),
        };
        for &f in frames {
            match self.slots.get(f) {
                Some(Slot::Memory(v)) => decode(v, &mut tokens),
                Some(Slot::Spilled(off)) => {
                    let file = self.spill.as_ref().expect("spilled frames have a file");
                    file.read_exact_at(&mut buf, *off)
                        .context("reading the token spill file")?;
                    decode(&buf, &mut tokens);
                }
                Some(Slot::Empty) => anyhow::bail!("frame {f} has no cached tokens"),
                None => anyhow::bail!("frame {f} is out of range for the token cache"),
            }
        }
        Ok(EncodedFrames {
            frames: frames.len(),
            patches: self.patches,
            dim: self.dim,
            tokens,
        })
    }
}
