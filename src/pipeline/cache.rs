//! Host token cache: every frame's patch tokens as f16 (half the host memory of f32), in memory
//! up to a byte budget and in an anonymous temporary file beyond it, gathered per chunk.

use std::fs::File;
use std::io::Write;
use std::os::unix::fs::FileExt;

use anyhow::{Context, Result, ensure};
use half::f16;

use super::model::EncodedFrames;

enum Slot {
    Empty,
    Memory(Vec<f16>),
    /// Byte offset in the spill file.
    Spilled(u64),
}

/// Where the tokens live and how much of each.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct CacheStats {
    pub frames: usize,
    pub bytes_in_memory: u64,
    pub bytes_spilled: u64,
    pub frames_spilled: usize,
}

pub struct TokenCache {
    patches: usize,
    dim: usize,
    budget_bytes: u64,
    slots: Vec<Slot>,
    spill: Option<File>,
    spill_len: u64,
    stats: CacheStats,
}

impl TokenCache {
    /// A cache for `frames` frames of `[patches, dim]` tokens holding at most `budget_bytes` in
    /// memory (`u64::MAX`: never spill; 0: spill everything).
    pub fn new(frames: usize, patches: usize, dim: usize, budget_bytes: u64) -> TokenCache {
        TokenCache {
            patches,
            dim,
            budget_bytes,
            slots: (0..frames).map(|_| Slot::Empty).collect(),
            spill: None,
            spill_len: 0,
            stats: CacheStats::default(),
        }
    }

    fn frame_values(&self) -> usize {
        self.patches * self.dim
    }

    pub fn stats(&self) -> CacheStats {
        self.stats
    }

    /// Stores the tokens of `frames` (in the batch's order), rounding to f16.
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
        let bytes = (per * 2) as u64;
        for (j, &f) in frames.iter().enumerate() {
            ensure!(
                f < self.slots.len(),
                "frame {f} is out of range for the token cache"
            );
            ensure!(
                matches!(self.slots[f], Slot::Empty),
                "frame {f} was encoded twice"
            );
            let half: Vec<f16> = batch.tokens[j * per..(j + 1) * per]
                .iter()
                .map(|&v| f16::from_f32(v))
                .collect();
            if self.stats.bytes_in_memory + bytes <= self.budget_bytes {
                self.stats.bytes_in_memory += bytes;
                self.slots[f] = Slot::Memory(half);
            } else {
                let file = match &mut self.spill {
                    Some(file) => file,
                    None => self
                        .spill
                        .insert(tempfile::tempfile().context("creating the token spill file")?),
                };
                file.write_all(bytemuck::cast_slice(&half))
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
        let mut buf = vec![f16::ZERO; per];
        for &f in frames {
            match self.slots.get(f) {
                Some(Slot::Memory(v)) => tokens.extend(v.iter().map(|x| x.to_f32())),
                Some(Slot::Spilled(off)) => {
                    let file = self.spill.as_ref().expect("spilled frames have a file");
                    file.read_exact_at(bytemuck::cast_slice_mut(&mut buf), *off)
                        .context("reading the token spill file")?;
                    tokens.extend(buf.iter().map(|x| x.to_f32()));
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
