//! Frames for `davggt reconstruct`: the official preprocessing kept as u8 model-input pixels.
//!
//! [`super::vggt_chunk_model::FrameSource`] hands out one frame at a time as f32; holding N frames of f32
//! (`load_and_preprocess`'s batch) would cost 4× the u8 pixels, and the u8 pixels are the
//! colours the exports need anyway.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use rayon::prelude::*;

use super::vggt_chunk_model::FrameSource;
use crate::io::preprocess::{self, FrameInfo, PreprocessOptions};
use crate::scene::{ImageSize, Photo};

/// Every frame preprocessed and padded to the batch's largest H and W with white, exactly as
/// [`preprocess::load_and_preprocess`] pads a mixed-size batch (top/left get ⌊Δ/2⌋).
pub struct PreprocessedFrames {
    h: usize,
    w: usize,
    /// `H·W·3` RGB (HWC) per frame, batch padding included.
    pixels: Vec<Vec<u8>>,
    /// Windows with the batch padding in `placement` and `model_size` = (W, H).
    infos: Vec<FrameInfo>,
}

impl PreprocessedFrames {
    /// Decodes and preprocesses in parallel; the first failing file (in input order) is the
    /// error.
    pub fn load(paths: &[PathBuf], opts: &PreprocessOptions) -> Result<Self> {
        opts.validate()?;
        if paths.is_empty() {
            bail!("no images given");
        }
        let frames = paths
            .par_iter()
            .map(|p| preprocess::preprocess_file(p, opts))
            .collect::<Vec<_>>()
            .into_iter()
            .collect::<Result<Vec<_>>>()?;
        let h = frames.iter().map(|f| f.height).max().unwrap_or(0);
        let w = frames.iter().map(|f| f.width).max().unwrap_or(0);
        if frames.iter().any(|f| f.height != h || f.width != w) {
            tracing::warn!(
                "images have different shapes after preprocessing; padding them to {w}×{h} \
                 with white, as the official loader does"
            );
        }
        let mut pixels = Vec::with_capacity(frames.len());
        let mut infos = Vec::with_capacity(frames.len());
        for f in frames {
            let (top, left) = ((h - f.height) / 2, (w - f.width) / 2);
            let padded = if (f.height, f.width) == (h, w) {
                f.pixels
            } else {
                let mut out = vec![255u8; h * w * 3];
                for y in 0..f.height {
                    let d = ((top + y) * w + left) * 3;
                    out[d..d + f.width * 3]
                        .copy_from_slice(&f.pixels[y * f.width * 3..(y + 1) * f.width * 3]);
                }
                out
            };
            let mut info = f.info;
            info.placement = [info.placement[0] + left, info.placement[1] + top];
            info.model_size = [w, h];
            pixels.push(padded);
            infos.push(info);
        }
        Ok(PreprocessedFrames {
            h,
            w,
            pixels,
            infos,
        })
    }

    pub fn infos(&self) -> &[FrameInfo] {
        &self.infos
    }

    /// Frame `i`'s model-input colours, `[H·W]` row-major.
    pub fn colors(&self, i: usize) -> Vec<[u8; 3]> {
        self.pixels[i]
            .chunks_exact(3)
            .map(|p| [p[0], p[1], p[2]])
            .collect()
    }
}

impl FrameSource for PreprocessedFrames {
    fn len(&self) -> usize {
        self.pixels.len()
    }

    fn size(&self) -> ImageSize {
        ImageSize {
            width: self.w,
            height: self.h,
        }
    }

    /// `[3, H, W]` in [0, 1]: `u8 / 255` as the official loader.
    fn load(&self, frame: usize) -> Result<Vec<f32>> {
        let px = self
            .pixels
            .get(frame)
            .with_context(|| format!("frame {frame} is out of range"))?;
        let plane = self.h * self.w;
        let mut out = vec![0f32; 3 * plane];
        for (o, p) in px.chunks_exact(3).enumerate() {
            for c in 0..3 {
                out[c * plane + o] = f32::from(p[c]) / 255.0;
            }
        }
        Ok(out)
    }

    fn photo(&self, frame: usize) -> Result<Photo> {
        let info = self
            .infos
            .get(frame)
            .with_context(|| format!("frame {frame} is out of range"))?;
        Ok(Photo {
            source: info.path.display().to_string(),
            original_size: (info.original_size[0] as u32, info.original_size[1] as u32),
            window: info.window(),
            colors: self.colors(frame),
        })
    }
}

/// The CLI keeps the frames (for colours and windows) after the chunk model took its source.
impl<T: FrameSource + ?Sized> FrameSource for Arc<T> {
    fn len(&self) -> usize {
        (**self).len()
    }
    fn size(&self) -> ImageSize {
        (**self).size()
    }
    fn load(&self, frame: usize) -> Result<Vec<f32>> {
        (**self).load(frame)
    }
    fn photo(&self, frame: usize) -> Result<Photo> {
        (**self).photo(frame)
    }
}
