//! The real VGGT behind [`ChunkModel`]: DINO on image batches, aggregator + heads on cached
//! tokens, on any [`Backend`] (the GPU, or the CPU reference).
//!
//! Adapter point for `davggt reconstruct`: build a [`FrameSource`] over the preprocessed images
//! (`io::preprocess`), a `Vggt` from `--weights`/`--config`/`--random-weights`, and hand
//! `VggtChunkModel::new(backend, model, frames)` to [`super::reconstruct`].

use anyhow::{Context, Result, ensure};

use super::chunk_model::{ChunkModel, ChunkTracks, EncodedFrames};
use crate::model::{Taps, TrackHead, Vggt};
use crate::ops::{Backend, DeviceMemory};
use crate::partition::{Descriptors, Similarity, SimilarityBackend};
use crate::scene::{FramePrediction, ImageSize, Photo};

/// Where frame images come from: `[3, H, W]` RGB in [0, 1], already preprocessed to the model
/// input size (VGGT's crop mode: width 518, height a multiple of 14).
pub trait FrameSource {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The size of every frame.
    fn size(&self) -> ImageSize;
    fn load(&self, frame: usize) -> Result<Vec<f32>>;
    /// The photo of `frame`; frames given as tensors get a mid-grey stand-in.
    fn photo(&self, frame: usize) -> Result<Photo> {
        let s = self.size();
        Ok(Photo::unnamed(frame, s.width, s.height))
    }
}

/// Frames already in memory.
pub struct MemoryFrames {
    pub h: usize,
    pub w: usize,
    pub images: Vec<Vec<f32>>,
}

impl FrameSource for MemoryFrames {
    fn len(&self) -> usize {
        self.images.len()
    }
    fn size(&self) -> ImageSize {
        ImageSize {
            width: self.w,
            height: self.h,
        }
    }
    fn load(&self, frame: usize) -> Result<Vec<f32>> {
        let img = self
            .images
            .get(frame)
            .with_context(|| format!("frame {frame} is out of range"))?;
        ensure!(
            img.len() == 3 * self.h * self.w,
            "frame {frame} has {} values, expected 3×{}×{}",
            img.len(),
            self.h,
            self.w
        );
        Ok(img.clone())
    }
}

/// What a backend needs to run chunks: the operations, its memory accounting and the
/// descriptor similarity (on the device where there is one).
pub trait ChunkBackend: Backend + DeviceMemory + SimilarityBackend {}

impl<T: Backend + DeviceMemory + SimilarityBackend> ChunkBackend for T {}

pub struct VggtChunkModel<B: Backend> {
    pub backend: B,
    pub model: Vggt<B>,
    pub source: Box<dyn FrameSource>,
    /// The track head and its query points (in each chunk's first frame), when points are
    /// tracked; each chunk's tracks are kept.
    pub tracker: Option<ChunkTracker<B>>,
}

pub struct ChunkTracker<B: Backend> {
    pub head: TrackHead<B>,
    pub queries: Vec<[f32; 2]>,
    found: Vec<ChunkTracks>,
}

impl<B: Backend> ChunkTracker<B> {
    pub fn new(head: TrackHead<B>, queries: Vec<[f32; 2]>) -> Self {
        ChunkTracker {
            head,
            queries,
            found: Vec::new(),
        }
    }
}

impl<B: ChunkBackend> VggtChunkModel<B> {
    pub fn new(backend: B, model: Vggt<B>, source: Box<dyn FrameSource>) -> Result<Self> {
        let ImageSize {
            width: w,
            height: h,
        } = source.size();
        let p = model.cfg.patch_size();
        ensure!(
            h > 0 && w > 0 && h % p == 0 && w % p == 0,
            "frames of {h}×{w} are not a multiple of the patch size {p}"
        );
        Ok(VggtChunkModel {
            backend,
            model,
            source,
            tracker: None,
        })
    }

    /// Tracks `queries` of each chunk's first frame with `head` in every chunk run.
    pub fn with_tracker(mut self, head: TrackHead<B>, queries: Vec<[f32; 2]>) -> Result<Self> {
        let s = self.source.size();
        TrackHead::<B>::check_queries(&queries, s.height, s.width)?;
        self.model.opts.also_keep = head.cfg.intermediate_layer_idx.to_vec();
        self.tracker = Some(ChunkTracker::new(head, queries));
        Ok(self)
    }
}

impl<B: ChunkBackend> ChunkModel for VggtChunkModel<B> {
    fn frames(&self) -> usize {
        self.source.len()
    }

    fn image_size(&self) -> ImageSize {
        self.source.size()
    }

    fn encode(&mut self, frames: &[usize]) -> Result<EncodedFrames> {
        let ImageSize {
            width: w,
            height: h,
        } = self.source.size();
        let mut images = Vec::with_capacity(frames.len() * 3 * h * w);
        for &f in frames {
            images.extend(self.source.load(f)?);
        }
        let b = &self.backend;
        let x = b.upload(&images, &[frames.len(), 3, h, w])?;
        let t = self.model.encode_frames(b, &x)?;
        let shape = b.shape(&t);
        ensure!(
            shape.len() == 3 && shape[0] == frames.len(),
            "patch tokens of shape {shape:?} for {} frames",
            frames.len()
        );
        Ok(EncodedFrames {
            frames: shape[0],
            patches: shape[1],
            dim: shape[2],
            tokens: b.download(&t)?,
        })
    }

    fn run_chunk(&mut self, tokens: &EncodedFrames) -> Result<Vec<FramePrediction>> {
        self.run_tokens(tokens, None)
    }

    fn run_chunk_of(
        &mut self,
        tokens: &EncodedFrames,
        frames: &[usize],
    ) -> Result<Vec<FramePrediction>> {
        self.run_tokens(tokens, Some(frames))
    }

    fn chunk_tracks(&self) -> Vec<ChunkTracks> {
        self.tracker
            .as_ref()
            .map_or(Vec::new(), |t| t.found.clone())
    }

    fn photo(&self, i: usize) -> Result<Photo> {
        self.source.photo(i)
    }

    fn similarity(&mut self, descriptors: Descriptors) -> Result<Similarity> {
        Ok(self.backend.similarity(descriptors)?)
    }

    fn peak_gpu_bytes(&self) -> Option<u64> {
        self.backend.peak_bytes()
    }

    fn peak_live_gpu_bytes(&self) -> Option<u64> {
        self.backend.peak_live_bytes()
    }

    fn reset_peak_gpu_bytes(&mut self) {
        self.backend.reset_peak();
    }

    fn release_device_memory(&mut self) {
        self.backend.trim();
    }
}

impl<B: ChunkBackend> VggtChunkModel<B> {
    /// Aggregator and heads on a chunk's tokens, and the track head when there is one and the
    /// chunk's frames are known.
    fn run_tokens(
        &mut self,
        tokens: &EncodedFrames,
        frames: Option<&[usize]>,
    ) -> Result<Vec<FramePrediction>> {
        let ImageSize {
            width: w,
            height: h,
        } = self.source.size();
        let b = &self.backend;
        let t = b.upload(&tokens.tokens, &[tokens.frames, tokens.patches, tokens.dim])?;
        let p = self.model.forward_from_tokens(b, &t, h, w)?;
        if let (Some(tr), Some(frames)) = (&mut self.tracker, frames) {
            let tracks = tr.head.forward(
                b,
                &p,
                self.model.cfg.aggregator.patch_start_idx(),
                &tr.queries,
                &mut Taps::off(),
            )?;
            // A chunk run again (a re-chunked reference) keeps its last tracks only.
            tr.found.retain(|c| c.frames != frames);
            tr.found.push(ChunkTracks {
                frames: frames.to_vec(),
                tracks,
            });
        }
        let s = tokens.frames;
        // Only what the merge needs comes back: the aggregated tokens stay on the device and are
        // freed with `p`.
        let last = p
            .pose_enc_list
            .last()
            .context("the camera head returned no pose encoding")?;
        let pose = b.download(last)?;
        ensure!(
            pose.len() == s * 9,
            "pose encoding of {} values",
            pose.len()
        );
        crate::scene::split_frames(
            &pose,
            &b.download(&p.depth)?,
            &b.download(&p.depth_conf)?,
            &b.download(&p.world_points)?,
            &b.download(&p.world_points_conf)?,
            (h, w),
        )
    }
}
