//! What a chunk run needs from the model.

use anyhow::{Result, ensure};

use crate::model::TrackOutputs;
use crate::partition::{Descriptors, Similarity};
use crate::scene::{FramePrediction, ImageSize, Photo};

/// Normalised DINO patch tokens of a batch of frames, `[frames, patches, dim]` row-major f32,
/// exactly what the aggregator consumes.
#[derive(Debug, Clone)]
pub struct EncodedFrames {
    pub frames: usize,
    pub patches: usize,
    pub dim: usize,
    pub tokens: Vec<f32>,
}

/// The track head's output for one chunk: its query points are in the chunk's first frame.
#[derive(Debug, Clone)]
pub struct ChunkTracks {
    /// Input frames in chunk order.
    pub frames: Vec<usize>,
    pub tracks: TrackOutputs,
}

/// Checks a chunk's predictions against its frames and the input size, so the merge can index
/// without panicking.
pub fn check_chunk(p: &[FramePrediction], frames: usize, size: ImageSize) -> Result<()> {
    let (h, w) = (size.height, size.width);
    ensure!(
        p.len() == frames,
        "the model returned {} frames for a chunk of {frames}",
        p.len()
    );
    for (j, f) in p.iter().enumerate() {
        ensure!(
            (f.height, f.width) == (h, w),
            "the model predicted {}×{} maps for {h}×{w} frames",
            f.height,
            f.width
        );
        f.check_lengths()
            .map_err(|e| e.context(format!("chunk predictions, position {j}")))?;
    }
    Ok(())
}

/// The model as the pipeline sees it. Frames are input indices 0..N−1; the implementation
/// knows where their (preprocessed) images come from.
pub trait ChunkModel {
    /// Number of input frames.
    fn frames(&self) -> usize;
    /// The model input size every frame is preprocessed to.
    fn image_size(&self) -> ImageSize;
    /// DINO on the given frames (one mini-batch).
    fn encode(&mut self, frames: &[usize]) -> Result<EncodedFrames>;
    /// Aggregator + camera + depth (+ point) heads from cached tokens `[S, Np, C]` of the chunk's
    /// frames in chunk order (the first is the reference frame).
    fn run_chunk(&mut self, tokens: &EncodedFrames) -> Result<Vec<FramePrediction>>;
    /// [`ChunkModel::run_chunk`] told which input frames the tokens are (in chunk order), so a
    /// model that also tracks points can file its tracks under the chunk's frames.
    fn run_chunk_of(
        &mut self,
        tokens: &EncodedFrames,
        frames: &[usize],
    ) -> Result<Vec<FramePrediction>> {
        let _ = frames;
        self.run_chunk(tokens)
    }
    /// The track head's tracks of every chunk run so far (a chunk run twice: its last run),
    /// when the model tracks points.
    fn chunk_tracks(&self) -> Vec<ChunkTracks> {
        Vec::new()
    }
    /// The photo frame `i` came from; a frame without one gets a mid-grey stand-in named by its
    /// index.
    fn photo(&self, i: usize) -> Result<Photo> {
        let s = self.image_size();
        Ok(Photo::unnamed(i, s.width, s.height))
    }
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

/// One chunk through the aggregator and heads from its tokens (`[S, patches, dim]` in chunk
/// order), checked so the merge can index without panicking.
pub fn run_chunk(
    model: &mut dyn ChunkModel,
    tokens: &EncodedFrames,
    frames: &[usize],
) -> Result<Vec<FramePrediction>> {
    ensure!(
        tokens.frames == frames.len(),
        "{} frames of tokens for a chunk of {}",
        tokens.frames,
        frames.len()
    );
    let p = model.run_chunk_of(tokens, frames)?;
    check_chunk(&p, frames.len(), model.image_size())?;
    // As the authors' `empty_cache`: each chunk starts from the weights alone.
    model.release_device_memory();
    Ok(p)
}
