//! Per-frame maps: `.npy` float32 (numpy format 1.0, written by hand) and 16-bit grey PNGs with a
//! per-frame scale, `value = round(x · scale)`, chosen so the frame's largest value maps to 65535.

use anyhow::{Context, Result};

/// numpy `.npy` (format 1.0) of a C-order little-endian float32 array.
pub fn npy_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    debug_assert_eq!(shape.iter().product::<usize>(), data.len());
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // The magic (6) + version (2) + length (2) + header + '\n' must be a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The scale that maps the largest finite positive value to 65535 (1 when there is none).
pub fn png16_scale(data: &[f32]) -> f64 {
    let max = data
        .iter()
        .filter(|v| v.is_finite() && **v > 0.0)
        .fold(0.0f64, |a, &v| a.max(v as f64));
    if max > 0.0 { 65535.0 / max } else { 1.0 }
}

/// A 16-bit grey PNG of `round(x · scale)`, clamped to `0..=65535`; non-finite values become 0.
pub fn png16(width: u32, height: u32, data: &[f32], scale: f64) -> Result<Vec<u8>> {
    let px: Vec<u16> = data
        .iter()
        .map(|&v| {
            if v.is_finite() {
                (v as f64 * scale).round().clamp(0.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width, height, px)
        .context("map size does not match its width and height")?;
    let mut out = std::io::Cursor::new(Vec::new());
    image::DynamicImage::ImageLuma16(img)
        .write_to(&mut out, image::ImageFormat::Png)
        .context("encoding a 16-bit PNG")?;
    Ok(out.into_inner())
}
