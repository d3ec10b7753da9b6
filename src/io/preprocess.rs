//! The official `load_and_preprocess_images` (crop / pad), with a Pillow-exact bicubic resampler.
//!
//! Per image: decode as Pillow does ([`images::decode`]), resize with
//! Pillow BICUBIC to a width of `size` (crop) or a longest side of `size` (pad), the other side
//! `round_half_even(side · size / other / 14) · 14`; crop mode keeps the centred `size` rows of a
//! portrait, pad mode pads to `size × size` with white; a batch of mixed shapes is padded to the
//! largest height and width with white, top/left getting ⌊Δ/2⌋. Pixels become `u8 / 255` in f32.
//!
//! Every frame keeps a [`FrameInfo`] mapping model pixels back to the original photo.

#[path = "resample.rs"]
pub mod resample;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::camera::FrameWindow;
use crate::io::images::{self, RgbImage};

/// The side of one ViT patch: every model input side is a multiple of it.
pub const PATCH_SIZE: usize = 14;
/// The official target side.
pub const DEFAULT_SIZE: usize = 518;
/// Metadata key of the per-frame [`FrameInfo`] list (a JSON array) in `--dump` files.
pub const FRAMES_METADATA_KEY: &str = "frames";

/// How an image is fitted to the model's input (the official `mode` argument).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PreprocessMode {
    /// Width becomes `size`; portraits keep their centred `size` rows.
    #[default]
    Crop,
    /// Longest side becomes `size`; padded with white to `size × size`.
    Pad,
}

impl std::fmt::Display for PreprocessMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PreprocessMode::Crop => "crop",
            PreprocessMode::Pad => "pad",
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PreprocessOptions {
    pub mode: PreprocessMode,
    /// Target side in pixels (518 officially); any multiple of [`PATCH_SIZE`].
    pub size: usize,
}

impl Default for PreprocessOptions {
    fn default() -> Self {
        PreprocessOptions {
            mode: PreprocessMode::Crop,
            size: DEFAULT_SIZE,
        }
    }
}

impl PreprocessOptions {
    pub fn validate(&self) -> Result<()> {
        if self.size == 0 || !self.size.is_multiple_of(PATCH_SIZE) {
            bail!(
                "size {} is not a positive multiple of the {PATCH_SIZE}-pixel patch (e.g. 518, 616, 714)",
                self.size
            );
        }
        // A model input is at most size × size pixels; past the image limit it could not even
        // be held as a picture (and VGGT was trained at 518).
        let largest = (images::MAX_PIXELS as f64).sqrt() as usize / PATCH_SIZE * PATCH_SIZE;
        if self.size > largest {
            bail!(
                "size {} is too large: a {0}×{0} model input exceeds the {} pixels an image may have (at most {largest}; VGGT was trained at 518)",
                self.size,
                images::MAX_PIXELS
            );
        }
        Ok(())
    }
}

/// Where one frame's pixels came from, so model outputs can be mapped back to the photo.
///
/// Coordinates are continuous with pixel `i` covering `[i, i + 1)` (its centre at `i + 0.5`),
/// the convention of Pillow's resampler and of VGGT's principal point at (W/2, H/2). Chain:
/// original photo (after EXIF orientation) --resize--> `resized_size` --keep `crop`-->
/// placed at `placement` in the `model_size` input (the rest is white padding).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameInfo {
    /// The file as given or discovered.
    pub path: PathBuf,
    /// [width, height] of the photo after EXIF orientation.
    pub original_size: [usize; 2],
    /// EXIF orientation that was applied (1 = none).
    pub exif_orientation: u8,
    /// [width, height] after the bicubic resize, before crop / pad.
    pub resized_size: [usize; 2],
    /// [x, y, width, height] of the resized image that is kept (crop mode drops rows).
    pub crop: [usize; 4],
    /// [x, y] of the kept region's top-left corner in the model input (pad-mode padding plus
    /// batch padding).
    pub placement: [usize; 2],
    /// [width, height] of the model input (the batch tensor's W, H).
    pub model_size: [usize; 2],
}

impl FrameInfo {
    /// The photo ↔ model-input map: scale = resized / original, offset = placement − crop (the
    /// placement holds pad-mode and batch padding).
    pub fn window(&self) -> FrameWindow {
        let u = |v: usize| v as u32;
        FrameWindow::from_resize(
            (u(self.original_size[0]), u(self.original_size[1])),
            (u(self.resized_size[0]), u(self.resized_size[1])),
            (u(self.crop[0]), u(self.crop[1])),
            (u(self.placement[0]), u(self.placement[1])),
        )
    }

    /// `[x0, y0, x1, y1)` of the model-input pixels holding image content (not padding).
    pub fn content_in_model(&self) -> [usize; 4] {
        [
            self.placement[0],
            self.placement[1],
            self.placement[0] + self.crop[2],
            self.placement[1] + self.crop[3],
        ]
    }

    /// Whether model pixel (column `u`, row `v`) shows the photo (rather than padding).
    pub fn is_content(&self, u: usize, v: usize) -> bool {
        let [x0, y0, x1, y1] = self.content_in_model();
        (x0..x1).contains(&u) && (y0..y1).contains(&v)
    }

    /// `[x0, y0, x1, y1]` of the original photo that the model sees (continuous coordinates).
    pub fn visible_in_original(&self) -> [f64; 4] {
        let [x0, y0, x1, y1] = self.content_in_model();
        let w = self.window();
        let a = w.model_to_original(glam::DVec2::new(x0 as f64, y0 as f64));
        let b = w.model_to_original(glam::DVec2::new(x1 as f64, y1 as f64));
        [a.x, a.y, b.x, b.y]
    }
}

/// One image after resize and crop / pad, before batch padding.
#[derive(Debug, Clone)]
pub struct PreprocessedImage {
    /// `height × width × 3` RGB, row-major (HWC).
    pub pixels: Vec<u8>,
    pub width: usize,
    pub height: usize,
    /// Its mapping, with `placement` / `model_size` for the frame on its own.
    pub info: FrameInfo,
}

/// What the model receives.
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[S, 3, H, W]` in [0, 1], row-major.
    pub images: Vec<f32>,
    pub shape: [usize; 4],
    pub frames: Vec<FrameInfo>,
    pub options: PreprocessOptions,
}

impl Batch {
    /// `--dump` metadata: the frames (JSON), mode and size.
    pub fn metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert(
            FRAMES_METADATA_KEY.to_string(),
            serde_json::to_string(&self.frames).expect("FrameInfo serialises"),
        );
        m.insert("mode".to_string(), self.options.mode.to_string());
        m.insert("size".to_string(), self.options.size.to_string());
        m
    }

    /// Writes `images` and the metadata atomically.
    pub fn write_safetensors(&self, path: &Path) -> Result<()> {
        crate::io::tensorfile::write(
            path,
            &[(
                "images".to_string(),
                self.shape.to_vec(),
                self.images.clone(),
            )],
            &self.metadata(),
        )
    }
}

/// The frames stored in a `--dump` file's metadata.
pub fn frames_from_metadata(meta: &BTreeMap<String, String>) -> Result<Vec<FrameInfo>> {
    let s = meta
        .get(FRAMES_METADATA_KEY)
        .context("no per-frame windows in the metadata (not a `davggt preprocess` file?)")?;
    serde_json::from_str(s).context("malformed per-frame windows in the metadata")
}

/// Python's `round` on a double: halves go to the even neighbour.
fn round_half_even(x: f64) -> f64 {
    x.round_ties_even()
}

/// The official `round(side · (target / other) / 14) · 14`, in that f64 order.
fn scaled_side(side: usize, other: usize, target: usize) -> usize {
    let v = side as f64 * (target as f64 / other as f64) / PATCH_SIZE as f64;
    round_half_even(v) as usize * PATCH_SIZE
}

/// [width, height] an image of `width × height` is resized to, before crop / pad.
pub fn resized_size(width: usize, height: usize, opts: &PreprocessOptions) -> [usize; 2] {
    let t = opts.size;
    match opts.mode {
        PreprocessMode::Pad if height > width => [scaled_side(width, height, t), t],
        _ => [t, scaled_side(height, width, t)],
    }
}

/// The model input [width, height] the batch of `paths` is preprocessed to, from the files'
/// headers alone (no pixel decoded): each image's crop or pad size, then the largest of each
/// side, as the batch is padded. Images whose header cannot be read are left out.
pub fn batch_size_from_headers(paths: &[PathBuf], opts: &PreprocessOptions) -> Option<[usize; 2]> {
    let sizes: Vec<[usize; 2]> = paths
        .par_iter()
        .filter_map(|p| images::header_size(p))
        .map(|(w, h)| {
            let [rw, rh] = resized_size(w, h, opts);
            match opts.mode {
                PreprocessMode::Crop => [rw, rh.min(opts.size)],
                PreprocessMode::Pad => [opts.size, opts.size],
            }
        })
        .collect();
    let w = sizes.iter().map(|s| s[0]).max()?;
    let h = sizes.iter().map(|s| s[1]).max()?;
    Some([w, h])
}

/// Resize and crop / pad one decoded image (`path` is only recorded and named in errors).
pub fn preprocess_image(
    img: &RgbImage,
    path: &Path,
    opts: &PreprocessOptions,
) -> Result<PreprocessedImage> {
    opts.validate()?;
    let (w, h) = (img.width, img.height);
    if w < PATCH_SIZE || h < PATCH_SIZE {
        bail!(
            "{} is {w}×{h}, smaller than one {PATCH_SIZE}×{PATCH_SIZE} patch",
            path.display()
        );
    }
    let [rw, rh] = resized_size(w, h, opts);
    if rw < PATCH_SIZE || rh < PATCH_SIZE {
        // The short side rounds (half to even) to at least one patch once size·short/long > 7.
        let need = (7 * w.max(h) / w.min(h) + 1).div_ceil(PATCH_SIZE) * PATCH_SIZE;
        let pad = PreprocessOptions {
            mode: PreprocessMode::Pad,
            ..*opts
        };
        let [pw, ph] = resized_size(w, h, &pad);
        let hint = if opts.mode == PreprocessMode::Crop && pw >= PATCH_SIZE && ph >= PATCH_SIZE {
            format!("try --mode pad, or --size {need} or more")
        } else {
            format!("it needs --size {need} or more")
        };
        bail!(
            "{} is {w}×{h}: too elongated, it would be resized to {rw}×{rh}, less than one \
             {PATCH_SIZE}-pixel patch across ({hint})",
            path.display()
        );
    }
    let resized = resample::resize_bicubic(&img.data, w, h, 3, rw, rh);
    let t = opts.size;
    let (pixels, width, height, crop, placement) = match opts.mode {
        PreprocessMode::Crop if rh > t => {
            let top = (rh - t) / 2;
            let rows = resized[top * rw * 3..(top + t) * rw * 3].to_vec();
            (rows, rw, t, [0, top, rw, t], [0, 0])
        }
        PreprocessMode::Crop => (resized, rw, rh, [0, 0, rw, rh], [0, 0]),
        PreprocessMode::Pad => {
            let (top, left) = ((t - rh) / 2, (t - rw) / 2);
            let padded = pad_white(&resized, rw, rh, t, t, top, left);
            (padded, t, t, [0, 0, rw, rh], [left, top])
        }
    };
    Ok(PreprocessedImage {
        pixels,
        width,
        height,
        info: FrameInfo {
            path: path.to_path_buf(),
            original_size: [w, h],
            exif_orientation: img.exif_orientation,
            resized_size: [rw, rh],
            crop,
            placement,
            model_size: [width, height],
        },
    })
}

/// Decode, resize and crop / pad one file.
pub fn preprocess_file(path: &Path, opts: &PreprocessOptions) -> Result<PreprocessedImage> {
    let img = images::decode(path)?;
    preprocess_image(&img, path, opts)
}

fn pad_white(
    src: &[u8],
    w: usize,
    h: usize,
    out_w: usize,
    out_h: usize,
    top: usize,
    left: usize,
) -> Vec<u8> {
    let mut out = vec![255u8; out_w * out_h * 3];
    for y in 0..h {
        let d = ((top + y) * out_w + left) * 3;
        out[d..d + w * 3].copy_from_slice(&src[y * w * 3..(y + 1) * w * 3]);
    }
    out
}

/// Stacks frames into `[S, 3, H, W]`, padding each to the largest H and W with white, centred
/// with top/left getting ⌊Δ/2⌋ (the official mixed-shape rule).
pub fn assemble(frames: Vec<PreprocessedImage>, opts: &PreprocessOptions) -> Result<Batch> {
    if frames.is_empty() {
        bail!("no images to preprocess");
    }
    let max_h = frames.iter().map(|f| f.height).max().unwrap_or(0);
    let max_w = frames.iter().map(|f| f.width).max().unwrap_or(0);
    if frames.iter().any(|f| f.height != max_h || f.width != max_w) {
        tracing::warn!(
            "images have different shapes after preprocessing; padding them to {max_w}×{max_h} \
             with white, as the official loader does"
        );
    }
    let plane = max_h * max_w;
    let mut images = vec![1.0f32; frames.len() * 3 * plane];
    let mut infos = Vec::with_capacity(frames.len());
    for (s, f) in frames.into_iter().enumerate() {
        let (top, left) = ((max_h - f.height) / 2, (max_w - f.width) / 2);
        let dst = &mut images[s * 3 * plane..(s + 1) * 3 * plane];
        for y in 0..f.height {
            for x in 0..f.width {
                let p = &f.pixels[(y * f.width + x) * 3..][..3];
                let o = (top + y) * max_w + left + x;
                for c in 0..3 {
                    dst[c * plane + o] = f32::from(p[c]) / 255.0;
                }
            }
        }
        let mut info = f.info;
        info.placement = [info.placement[0] + left, info.placement[1] + top];
        info.model_size = [max_w, max_h];
        infos.push(info);
    }
    Ok(Batch {
        images,
        shape: [infos.len(), 3, max_h, max_w],
        frames: infos,
        options: *opts,
    })
}

/// The official `load_and_preprocess_images(paths, mode)` at `opts.size`: decodes in parallel;
/// the first failing file (in input order) is the error.
pub fn load_and_preprocess(paths: &[PathBuf], opts: &PreprocessOptions) -> Result<Batch> {
    opts.validate()?;
    if paths.is_empty() {
        bail!("no images given");
    }
    let results: Vec<Result<PreprocessedImage>> =
        paths.par_iter().map(|p| preprocess_file(p, opts)).collect();
    let frames = results.into_iter().collect::<Result<Vec<_>>>()?;
    assemble(frames, opts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_sizes() {
        let crop = PreprocessOptions::default();
        let pad = PreprocessOptions {
            mode: PreprocessMode::Pad,
            size: 518,
        };
        assert_eq!(resized_size(640, 480, &crop), [518, 392]);
        assert_eq!(resized_size(779, 520, &crop), [518, 350]);
        assert_eq!(resized_size(520, 779, &crop), [518, 770]);
        assert_eq!(resized_size(520, 779, &pad), [350, 518]);
        assert_eq!(resized_size(912, 596, &pad), [518, 336]);
    }

    #[test]
    fn halves_round_to_even() {
        // 27.5 · 14 = 385 and 26.5 · 14 = 371 rows at width 518 (w = 518, exact ratios).
        assert_eq!(scaled_side(385, 518, 518), 28 * 14);
        assert_eq!(scaled_side(371, 518, 518), 26 * 14);
    }

    #[test]
    fn mapping_round_trips() {
        let f = FrameInfo {
            path: "x".into(),
            original_size: [520, 779],
            exif_orientation: 1,
            resized_size: [518, 770],
            crop: [0, 126, 518, 518],
            placement: [0, 0],
            model_size: [518, 518],
        };
        let w = f.window();
        let o = w.model_to_original(glam::DVec2::ZERO);
        assert!((o.x - 0.0).abs() < 1e-12 && (o.y - 126.0 * 779.0 / 770.0).abs() < 1e-9);
        let o = w.model_to_original(w.original_to_model(glam::DVec2::new(100.0, 400.0)));
        assert!((o.x - 100.0).abs() < 1e-9 && (o.y - 400.0).abs() < 1e-9);
    }
}
