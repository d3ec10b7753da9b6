//! What a chunk run needs from the model, and the host arrays it returns.

use anyhow::{Result, ensure};

use crate::partition::{Descriptors, Similarity};

/// Normalised DINO patch tokens of a batch of frames, `[frames, patches, dim]` row-major f32,
/// exactly what the aggregator consumes.
#[derive(Debug, Clone)]
pub struct EncodedFrames {
    pub frames: usize,
    pub patches: usize,
    pub dim: usize,
    pub tokens: Vec<f32>,
}

/// One chunk's predictions on the host, frames in chunk order (position 0 = the anchor), all
/// row-major f32 as VGGT returns them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChunkPredictions {
    pub frames: usize,
    pub h: usize,
    pub w: usize,
    /// `[S, 3, 4]` camera-from-world, in the chunk's own world (≈ the anchor's camera).
    pub extrinsic: Vec<f32>,
    /// `[S, 3, 3]`.
    pub intrinsic: Vec<f32>,
    /// `[S, H, W]`.
    pub depth: Vec<f32>,
    /// `[S, H, W]`.
    pub depth_conf: Vec<f32>,
    /// `[S, H, W, 3]` point-head map in the chunk's world, when the model runs the point head.
    pub world_points: Option<Vec<f32>>,
    /// `[S, H, W]`.
    pub world_points_conf: Option<Vec<f32>>,
}

impl ChunkPredictions {
    /// Checks every array against `frames × h × w` so the merge can index without panicking.
    pub fn validate(&self, frames: usize) -> Result<()> {
        let (s, hw) = (self.frames, self.h * self.w);
        ensure!(
            s == frames,
            "the model returned {s} frames for a chunk of {frames}"
        );
        ensure!(
            hw > 0,
            "the model returned an empty {}×{} map",
            self.h,
            self.w
        );
        let check = |name: &str, len: usize, per: usize| {
            ensure!(
                len == s * per,
                "chunk predictions: {name} has {len} values, expected {}",
                s * per
            );
            Ok(())
        };
        check("extrinsic", self.extrinsic.len(), 12)?;
        check("intrinsic", self.intrinsic.len(), 9)?;
        check("depth", self.depth.len(), hw)?;
        check("depth_conf", self.depth_conf.len(), hw)?;
        if let Some(p) = &self.world_points {
            check("world_points", p.len(), hw * 3)?;
        }
        if let Some(c) = &self.world_points_conf {
            check("world_points_conf", c.len(), hw)?;
        }
        Ok(())
    }
}

/// The model as the pipeline sees it. Frames are input indices 0..N−1; the implementation
/// knows where their (preprocessed) images come from.
pub trait ChunkModel {
    /// Number of input frames.
    fn frames(&self) -> usize;
    /// The model input size (H, W) every frame is preprocessed to.
    fn image_size(&self) -> (usize, usize);
    /// DINO on the given frames (one mini-batch).
    fn encode(&mut self, frames: &[usize]) -> Result<EncodedFrames>;
    /// Aggregator + camera + depth (+ point) heads from cached tokens `[S, Np, C]` of the chunk's
    /// frames in chunk order (the first is the reference frame).
    fn run_chunk(&mut self, tokens: &EncodedFrames) -> Result<ChunkPredictions>;
    /// The N×N cosine similarity of the descriptors (the host by default; a GPU model may
    /// override it).
    fn similarity(&mut self, descriptors: Descriptors) -> Result<Similarity> {
        Ok(Similarity::from_descriptors(descriptors))
    }
    /// Peak device bytes since the last reset, if the model runs on a device that counts them.
    fn peak_gpu_bytes(&self) -> Option<u64> {
        None
    }
    /// Peak bytes held by live tensors since the last reset (without the idle pool): what the
    /// run needs on a device of that size, since a budget frees the pool first.
    fn peak_live_gpu_bytes(&self) -> Option<u64> {
        None
    }
    fn reset_peak_gpu_bytes(&mut self) {}
    /// Returns pooled device buffers to the driver between stages (the authors' `empty_cache`),
    /// so what one stage pooled does not count against the next.
    fn release_device_memory(&mut self) {}
}
