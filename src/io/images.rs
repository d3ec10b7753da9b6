//! Image discovery and decoding (natural sort, EXIF orientation, RGBA over white).
//!
//! Decoding yields what the official loader's `Image.open(p)` → (RGBA: `alpha_composite` onto
//! white) → `convert("RGB")` yields, as 8-bit RGB, so that the resampler sees Pillow's pixels:
//! - 8-bit grey / palette / RGB: as stored (palette expanded, low bit depths scaled to 0..255 as
//!   Pillow's `L;1/2/4` unpackers do).
//! - Alpha is composited over white only where Pillow opens the file as mode `RGBA`: PNG colour
//!   type 6, 16-bit PNG grey+alpha (Pillow opens `LA;16B` as RGBA), and any other format decoded
//!   with colour + alpha (WebP, TIFF, BMP with an alpha mask). A `tRNS` chunk (palette, grey or RGB
//!   PNG) and 8-bit grey+alpha are *not* composited: Pillow opens those as `P`/`L`/`RGB`/`LA`,
//!   the official code only composites `RGBA`, and `convert("RGB")` drops the transparency.
//! - 16-bit samples keep their high byte, as Pillow's `RGB;16B`/`RGBA;16B` unpackers do.
//!   Deliberate deviation: Pillow opens 16-bit grey as `I;16`, whose `convert("RGB")` clips at
//!   255 (so almost every 16-bit grey photo turns white); we take the high byte like every other
//!   16-bit mode instead.
//! - EXIF orientation is applied (JPEG, PNG `eXIf`, WebP, TIFF). The official loader does not do
//!   this (`Image.open` ignores the tag), so for a rotated-by-tag photo we hand the model the
//!   upright image the user sees, not the stored one.

use std::cmp::Ordering;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use image::metadata::Orientation;
use image::{DynamicImage, ImageDecoder, ImageFormat, ImageReader};

/// File extensions a directory or glob is searched for (case-insensitive). Files named
/// explicitly are decoded whatever their extension.
pub const IMAGE_EXTENSIONS: &[&str] = &["jpg", "jpeg", "png", "webp", "bmp", "tif", "tiff"];

/// An 8-bit RGB image, row-major, interleaved (HWC).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
    /// The EXIF orientation that was applied (1 = none, 2..=8 as in the EXIF spec).
    pub exif_orientation: u8,
}

/// Whether a path names a file with one of [`IMAGE_EXTENSIONS`].
pub fn has_image_extension(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .map(|e| IMAGE_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)))
        .unwrap_or(false)
}

fn is_glob_pattern(s: &str) -> bool {
    s.contains(['*', '?', '['])
}

fn is_hidden(p: &Path) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with('.'))
}

/// Natural order: runs of digits compare by value (`2.jpg` < `10.jpg`), other text
/// case-insensitively; ties fall back to the plain byte order so the order is total.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    fn chunks(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let bytes = s.as_bytes();
        for i in 1..=bytes.len() {
            if i == bytes.len() || bytes[i].is_ascii_digit() != bytes[start].is_ascii_digit() {
                out.push((bytes[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    let (ca, cb) = (chunks(a), chunks(b));
    for (&(da, sa), &(db, sb)) in ca.iter().zip(&cb) {
        let ord = if da && db {
            let (ta, tb) = (sa.trim_start_matches('0'), sb.trim_start_matches('0'));
            ta.len().cmp(&tb.len()).then_with(|| ta.cmp(tb))
        } else {
            sa.to_lowercase().cmp(&sb.to_lowercase())
        };
        if ord != Ordering::Equal {
            return ord;
        }
    }
    ca.len().cmp(&cb.len()).then_with(|| a.cmp(b))
}

fn natural_sort(paths: &mut [PathBuf]) {
    paths.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
}

/// Expands the inputs, in the order given, into image files: a directory gives its image files
/// (not recursive, hidden files skipped) in natural order; an existing file is taken as is; a
/// glob pattern gives its matching image files in natural order. Every input must yield at
/// least one image.
pub fn discover(inputs: &[String]) -> Result<Vec<PathBuf>> {
    if inputs.is_empty() {
        bail!("no images given (pass image files, a directory or a glob pattern)");
    }
    let mut out = Vec::new();
    for input in inputs {
        let p = Path::new(input);
        if p.is_dir() {
            let mut found = Vec::new();
            let entries =
                std::fs::read_dir(p).with_context(|| format!("cannot list directory {input}"))?;
            for e in entries {
                let e = e.with_context(|| format!("cannot list directory {input}"))?;
                let path = e.path();
                if path.is_file() && has_image_extension(&path) && !is_hidden(&path) {
                    found.push(path);
                }
            }
            if found.is_empty() {
                bail!(
                    "directory {input} contains no images (looked for {})",
                    IMAGE_EXTENSIONS.join(", ")
                );
            }
            natural_sort(&mut found);
            out.extend(found);
        } else if p.exists() {
            out.push(p.to_path_buf());
        } else if is_glob_pattern(input) {
            // As a shell does: `*` does not match a leading dot.
            let options = glob::MatchOptions {
                require_literal_leading_dot: true,
                ..Default::default()
            };
            let matches = glob::glob_with(input, options)
                .with_context(|| format!("invalid glob pattern {input:?}"))?;
            let mut found = Vec::new();
            for m in matches {
                let path = m.with_context(|| format!("while expanding {input:?}"))?;
                if path.is_file() && has_image_extension(&path) {
                    found.push(path);
                }
            }
            if found.is_empty() {
                bail!("pattern {input:?} matches no images");
            }
            natural_sort(&mut found);
            out.extend(found);
        } else {
            bail!("{input}: no such file or directory");
        }
    }
    Ok(out)
}

/// Pillow's `alpha_composite` of one channel value `c` with alpha `a` over opaque white, exactly
/// (Pillow's integer path: 7 extra bits of precision, division by 255 via shifts).
pub fn composite_over_white(c: u8, a: u8) -> u8 {
    if a == 0 {
        return 255;
    }
    let (c, a) = (u32::from(c), u32::from(a));
    const BITS: u32 = 7;
    let blend = 255 * (255 - a);
    let outa255 = a * 255 + blend;
    let coef1 = a * 255 * 255 * (1 << BITS) / outa255;
    let coef2 = 255 * (1 << BITS) - coef1;
    let tmp = c * coef1 + 255 * coef2 + (0x80 << BITS);
    (((((tmp >> 8) + tmp) >> 8) >> BITS).min(255)) as u8
}

/// For PNG: whether Pillow opens it as `RGBA` (colour type 6, or 16-bit grey+alpha).
fn png_opens_as_rgba(bytes: &[u8]) -> bool {
    // Signature (8), IHDR length (4), "IHDR" (4), width (4), height (4), depth, colour type.
    if bytes.len() < 26 || &bytes[12..16] != b"IHDR" {
        return false;
    }
    let (depth, colour) = (bytes[24], bytes[25]);
    colour == 6 || (colour == 4 && depth == 16)
}

/// Samples reduced to 8 bits, with the channel count.
fn samples_u8(img: DynamicImage) -> (Vec<u8>, usize) {
    fn hi(v: &[u16]) -> Vec<u8> {
        v.iter().map(|&x| (x >> 8) as u8).collect()
    }
    fn f(v: &[f32]) -> Vec<u8> {
        v.iter()
            .map(|&x| (x.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect()
    }
    match img {
        DynamicImage::ImageLuma8(b) => (b.into_raw(), 1),
        DynamicImage::ImageLumaA8(b) => (b.into_raw(), 2),
        DynamicImage::ImageRgb8(b) => (b.into_raw(), 3),
        DynamicImage::ImageRgba8(b) => (b.into_raw(), 4),
        DynamicImage::ImageLuma16(b) => (hi(b.as_raw()), 1),
        DynamicImage::ImageLumaA16(b) => (hi(b.as_raw()), 2),
        DynamicImage::ImageRgb16(b) => (hi(b.as_raw()), 3),
        DynamicImage::ImageRgba16(b) => (hi(b.as_raw()), 4),
        DynamicImage::ImageRgb32F(b) => (f(b.as_raw()), 3),
        DynamicImage::ImageRgba32F(b) => (f(b.as_raw()), 4),
        other => (other.to_rgb8().into_raw(), 3),
    }
}

/// Pillow-equivalent RGB from decoded samples.
fn to_rgb(samples: &[u8], channels: usize, composite: bool) -> Vec<u8> {
    let n = samples.len() / channels;
    let mut out = Vec::with_capacity(n * 3);
    for px in samples.chunks_exact(channels) {
        let (rgb, a) = match channels {
            1 => ([px[0]; 3], 255),
            2 => ([px[0]; 3], px[1]),
            3 => ([px[0], px[1], px[2]], 255),
            _ => ([px[0], px[1], px[2]], px[3]),
        };
        if composite {
            out.extend(rgb.map(|c| composite_over_white(c, a)));
        } else {
            out.extend(rgb);
        }
    }
    out
}

/// The most pixels an image may have: Pillow's own limit (twice `MAX_IMAGE_PIXELS`, where it
/// raises `DecompressionBombError`), so the official loader refuses the same images. A small
/// compressed file can hold a huge image; this is checked from the header, before decoding.
pub const MAX_PIXELS: u64 = 2 * 89_478_485;

/// Width and height of an image file as [`decode`] would return them (EXIF rotations
/// applied), from its header alone; `None` when the header cannot be read (decoding the file
/// then names the problem).
pub fn header_size(path: &Path) -> Option<(usize, usize)> {
    let reader = ImageReader::open(path).ok()?.with_guessed_format().ok()?;
    let mut decoder = reader.into_decoder().ok()?;
    let (w, h) = decoder.dimensions();
    let turned = matches!(decoder.orientation().map(|o| o.to_exif()), Ok(5..=8));
    let (w, h) = (w as usize, h as usize);
    Some(if turned { (h, w) } else { (w, h) })
}

/// Decodes an image file into Pillow-equivalent 8-bit RGB (see the module documentation).
pub fn decode(path: &Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    decode_bytes(&bytes, path)
}

/// [`decode`] on bytes already read; `path` only names the file in errors.
pub fn decode_bytes(bytes: &[u8], path: &Path) -> Result<RgbImage> {
    let name = path.display().to_string();
    let reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .with_context(|| format!("cannot read {name}"))?;
    let Some(format) = reader.format() else {
        bail!("{name} is not a recognised image file (expected JPEG, PNG, WebP, BMP or TIFF)");
    };
    let header = ImageReader::with_format(Cursor::new(bytes), format).into_dimensions();
    if let Ok((w, h)) = header
        && w as u64 * h as u64 > MAX_PIXELS
    {
        bail!(
            "{name} is {w}×{h} = {} pixels, more than the {MAX_PIXELS} an image may have (Pillow's limit, which the official loader shares); downscale it first",
            w as u64 * h as u64
        );
    }
    let jpeg = format == ImageFormat::Jpeg;
    // A decoder bug must not take the whole batch down with a panic: report it as this file's
    // error instead.
    type Decoded = (Option<DynamicImage>, Orientation, (u32, u32));
    let decoded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(
        || -> image::ImageResult<Decoded> {
            let mut decoder = reader.into_decoder()?;
            // A malformed EXIF block is not worth rejecting the photo for.
            let orientation = decoder.orientation().unwrap_or(Orientation::NoTransforms);
            let dims = decoder.dimensions();
            // JPEG pixels come from libjpeg below; the image crate only reads the headers.
            let img = if jpeg {
                None
            } else {
                Some(DynamicImage::from_decoder(decoder)?)
            };
            Ok((img, orientation, dims))
        },
    ));
    let (img, orientation, dims) = match decoded {
        Ok(Ok(v)) => v,
        Ok(Err(e)) => bail!("cannot decode {name} ({format:?}): {e}"),
        Err(_) => bail!("cannot decode {name} ({format:?}): the decoder failed on this file"),
    };
    let img = match img {
        Some(img) => img,
        None => {
            // Pillow decodes with libjpeg-turbo; the image crate's decoder differs by up to 4
            // levels (IDCT, chroma upsampling, colour conversion), more than the 2/255 budget
            // after resizing. mozjpeg is libjpeg-turbo's decoder: Pillow's pixels exactly.
            if let Some((w, h, rgb)) = decode_jpeg_libjpeg(bytes, &name)?
                && (w as u32, h as u32) == dims
            {
                return finish(w, h, rgb, orientation, &name);
            }
            // CMYK / arithmetic-coded JPEGs: the image crate's pixels.
            let decoded = std::panic::catch_unwind(|| image::load_from_memory(bytes));
            match decoded {
                Ok(Ok(img)) => img,
                Ok(Err(e)) => bail!("cannot decode {name} (Jpeg): {e}"),
                Err(_) => bail!("cannot decode {name} (Jpeg): the decoder failed on this file"),
            }
        }
    };
    let composite = if format == ImageFormat::Png {
        png_opens_as_rgba(bytes)
    } else {
        img.color().has_alpha() && img.color().has_color()
    };
    let (w, h) = (img.width(), img.height());
    let (samples, channels) = samples_u8(img);
    let rgb = to_rgb(&samples, channels, composite);
    finish(w as usize, h as usize, rgb, orientation, &name)
}

fn finish(
    w: usize,
    h: usize,
    rgb: Vec<u8>,
    orientation: Orientation,
    name: &str,
) -> Result<RgbImage> {
    let buf = image::RgbImage::from_raw(w as u32, h as u32, rgb)
        .with_context(|| format!("{name}: decoded buffer does not match {w}×{h}"))?;
    let mut img = DynamicImage::ImageRgb8(buf);
    img.apply_orientation(orientation);
    let img = img.into_rgb8();
    Ok(RgbImage {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.into_raw(),
        exif_orientation: orientation.to_exif(),
    })
}

/// A byte source that remembers whether the decoder asked for data past the end (a truncated
/// file: libjpeg would otherwise pad it silently with grey, where Pillow raises).
struct EofFlagReader<'a> {
    data: &'a [u8],
    pos: usize,
    hit_eof: bool,
}

impl std::io::Read for EofFlagReader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = std::io::BufRead::fill_buf(self)?.len().min(buf.len());
        buf[..n].copy_from_slice(&self.data[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}

impl std::io::BufRead for EofFlagReader<'_> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        if self.pos >= self.data.len() {
            self.hit_eof = true;
        }
        Ok(&self.data[self.pos.min(self.data.len())..])
    }
    fn consume(&mut self, n: usize) {
        self.pos = (self.pos + n).min(self.data.len());
    }
}

/// RGB pixels through libjpeg-turbo's decoder (ISLOW IDCT, fancy upsampling: Pillow's
/// defaults). `Ok(None)` where libjpeg cannot produce RGB (CMYK, arithmetic coding).
fn decode_jpeg_libjpeg(bytes: &[u8], name: &str) -> Result<Option<(usize, usize, Vec<u8>)>> {
    /// Width, height, RGB and whether the data ran out before the end of the image.
    type Pixels = (usize, usize, Vec<u8>, bool);
    let run = || -> std::io::Result<Option<Pixels>> {
        let reader = EofFlagReader {
            data: bytes,
            pos: 0,
            hit_eof: false,
        };
        let d = mozjpeg::Decompress::new_reader(reader)?;
        use mozjpeg::ColorSpace as Cs;
        if !matches!(
            d.color_space(),
            Cs::JCS_GRAYSCALE | Cs::JCS_YCbCr | Cs::JCS_RGB
        ) {
            return Ok(None);
        }
        let mut started = d.rgb()?;
        let (w, h) = (started.width(), started.height());
        let px: Vec<[u8; 3]> = started.read_scanlines()?;
        let reader = started.finish_into_inner()?;
        Ok(Some((
            w,
            h,
            bytemuck::cast_slice(&px).to_vec(),
            reader.hit_eof,
        )))
    };
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(Ok(Some((w, h, rgb, truncated)))) => {
            if truncated {
                bail!("cannot decode {name} (Jpeg): the file is truncated");
            }
            if rgb.len() != w * h * 3 {
                bail!("cannot decode {name} (Jpeg): incomplete image data");
            }
            Ok(Some((w, h, rgb)))
        }
        Ok(Ok(None)) => Ok(None),
        Ok(Err(e)) => bail!("cannot decode {name} (Jpeg): {e}"),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .unwrap_or_else(|| "libjpeg failed".to_string());
            if msg.contains("Arithmetic") || msg.contains("arithmetic") {
                return Ok(None);
            }
            bail!("cannot decode {name} (Jpeg): {msg}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v: Vec<String> = ["10.jpg", "2.jpg", "1.jpg", "a10b", "a2b", "A3b", "002.jpg"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            ["1.jpg", "002.jpg", "2.jpg", "10.jpg", "a2b", "A3b", "a10b"]
        );
    }

    #[test]
    fn composite_is_near_exact_blend() {
        for a in 0..=255u32 {
            for c in 0..=255u32 {
                let got = composite_over_white(c as u8, a as u8) as f64;
                let exact = (c * a + 255 * (255 - a)) as f64 / 255.0;
                assert!((got - exact).abs() <= 1.0, "c={c} a={a}: {got} vs {exact}");
                if a == 255 {
                    assert_eq!(got as u32, c);
                }
            }
        }
    }
}
