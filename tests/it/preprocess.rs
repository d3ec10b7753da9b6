//! Image loading and the official preprocessing against `../shared/fixtures/preprocess/`, plus
//! discovery order, decoding rules and every bad input's error.

use std::path::{Path, PathBuf};

use davggt::io::images::{self, composite_over_white};
use davggt::io::preprocess::{
    self, PreprocessMode, PreprocessOptions, frames_from_metadata, load_and_preprocess,
    resample::resize_bicubic,
};
use davggt::io::tensorfile;

use crate::common;

const FILES: [&str; 5] = [
    "images/kitchen_00.png",
    "images/room_no_overlap_1.png",
    "images/room_no_overlap_2.jpg",
    "images/oil_painting.png",
    "images/kitchen_00_rot90.png",
];

fn opts(mode: PreprocessMode) -> PreprocessOptions {
    PreprocessOptions { mode, size: 518 }
}

fn mode_name(mode: PreprocessMode) -> &'static str {
    match mode {
        PreprocessMode::Crop => "crop",
        PreprocessMode::Pad => "pad",
    }
}

/// The fixture's `u8` batch for a mode, as [S,3,H,W] values 0..=255 in f32.
fn fixture_batch(dir: &Path, mode: PreprocessMode) -> tensorfile::HostTensor {
    tensorfile::read_one(
        &dir.join("preprocess.safetensors"),
        &format!("{}.batch_u8", mode_name(mode)),
    )
    .unwrap()
}

/// Largest |ours − official| in 8-bit levels over one frame.
fn max_level_diff(ours: &[f32], official_u8: &[f32]) -> f32 {
    ours.iter()
        .zip(official_u8)
        .map(|(&a, &e)| (a * 255.0 - e).abs())
        .fold(0.0, f32::max)
}

#[test]
fn batch_parity_with_official_loader_both_modes() {
    let Some(dir) = common::fixtures("preprocess") else {
        return;
    };
    let paths: Vec<PathBuf> = FILES.iter().map(|f| dir.join(f)).collect();
    for mode in [PreprocessMode::Crop, PreprocessMode::Pad] {
        let batch = load_and_preprocess(&paths, &opts(mode)).unwrap();
        let want = fixture_batch(&dir, mode);
        assert_eq!(batch.shape.to_vec(), want.shape, "{mode} batch shape");
        let per = batch.shape[1] * batch.shape[2] * batch.shape[3];
        for (i, f) in FILES.iter().enumerate() {
            let ours = &batch.images[i * per..(i + 1) * per];
            let official = &want.data[i * per..(i + 1) * per];
            let d = max_level_diff(ours, official);
            eprintln!("{mode} {f}: max |Δ| = {d}/255");
            if f.ends_with(".png") {
                // Bit-exact: the very f32 the official code produces (u8 / 255).
                let exact = ours
                    .iter()
                    .zip(official)
                    .all(|(&a, &e)| a == (e as u8) as f32 / 255.0);
                assert!(exact, "{mode} {f}: not bit-exact (max {d}/255)");
            } else {
                assert!(d <= 2.0 + 1e-3, "{mode} {f}: {d}/255 > 2/255");
            }
        }
    }
}

#[test]
fn single_image_shapes_and_windows_match_fixture() {
    let Some(dir) = common::fixtures("preprocess") else {
        return;
    };
    let json = common::json(&dir.join("preprocess.json"));
    for mode in [PreprocessMode::Crop, PreprocessMode::Pad] {
        let want = fixture_batch(&dir, mode);
        let (bh, bw) = (want.shape[2], want.shape[3]);
        let paths: Vec<PathBuf> = FILES.iter().map(|f| dir.join(f)).collect();
        let batch = load_and_preprocess(&paths, &opts(mode)).unwrap();
        for (i, entry) in json[mode_name(mode)]["single"]
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
        {
            let file = entry["file"].as_str().unwrap();
            let shape: Vec<usize> = serde_json::from_value(entry["shape_chw"].clone()).unwrap();
            let tl: Vec<usize> =
                serde_json::from_value(entry["window_in_batch_top_left"].clone()).unwrap();
            let one = load_and_preprocess(&[dir.join(file)], &opts(mode)).unwrap();
            assert_eq!(one.shape[1..].to_vec(), shape, "{mode} {file}");
            let (h, w) = (shape[1], shape[2]);
            // The single result is the batch's window at (top, left).
            let mut worst = 0f32;
            for c in 0..3 {
                for y in 0..h {
                    for x in 0..w {
                        let ours = one.images[(c * h + y) * w + x];
                        let off = want.data[((i * 3 + c) * bh + tl[0] + y) * bw + tl[1] + x];
                        worst = worst.max((ours * 255.0 - off).abs());
                    }
                }
            }
            let tol = if file.ends_with(".jpg") { 2.0 } else { 0.0 };
            assert!(worst <= tol + 1e-3, "{mode} {file}: {worst}/255");
            // In the batch, this frame sits at (top, left) on top of its own placement.
            let [px, py] = batch.frames[i].placement;
            let [ox, oy] = one.frames[0].placement;
            assert_eq!([py - oy, px - ox], [tl[0], tl[1]], "{mode} {file} window");
        }
    }
}

#[test]
fn resampler_is_bit_exact_on_pillow_decoded_jpeg_pixels() {
    let Some(dir) = common::fixtures("preprocess") else {
        return;
    };
    let decoded = tensorfile::read_one(
        &dir.join("preprocess.safetensors"),
        "decoded.room_no_overlap_2",
    )
    .unwrap();
    let (h, w) = (decoded.shape[0], decoded.shape[1]);
    let src: Vec<u8> = decoded.data.iter().map(|&v| v as u8).collect();
    let out = resize_bicubic(&src, w, h, 3, 518, 392);
    for mode in [PreprocessMode::Crop, PreprocessMode::Pad] {
        let want = fixture_batch(&dir, mode);
        let (bh, bw) = (want.shape[2], want.shape[3]);
        let top = 63; // (518 − 392) / 2, from the fixture's window table
        for c in 0..3 {
            for y in 0..392 {
                for x in 0..518 {
                    let off = want.data[((2 * 3 + c) * bh + top + y) * bw + x];
                    assert_eq!(
                        out[(y * 518 + x) * 3 + c] as f32,
                        off,
                        "{mode} c{c} y{y} x{x}"
                    );
                }
            }
        }
    }
}

#[test]
fn jpeg_decoder_matches_pillow_libjpeg_turbo() {
    let Some(dir) = common::fixtures("preprocess") else {
        return;
    };
    let decoded = tensorfile::read_one(
        &dir.join("preprocess.safetensors"),
        "decoded.room_no_overlap_2",
    )
    .unwrap();
    let img = images::decode(&dir.join("images/room_no_overlap_2.jpg")).unwrap();
    assert_eq!(
        [img.height, img.width],
        [decoded.shape[0], decoded.shape[1]]
    );
    let worst = img
        .data
        .iter()
        .zip(&decoded.data)
        .map(|(&a, &e)| (a as f32 - e).abs())
        .fold(0.0, f32::max);
    eprintln!("JPEG decode vs Pillow: max |Δ| = {worst}");
    assert_eq!(
        worst, 0.0,
        "JPEG pixels differ from Pillow's by up to {worst}"
    );
}

/// A straightforward f64 bicubic (Keys a = −0.5, antialiased support, Pillow's window and
/// pass order, 8-bit intermediate rounded half up): the resampler may differ from it only by
/// the fixed-point weights, at most one level per pass.
fn reference_resize(src: &[u8], w: usize, h: usize, ow: usize, oh: usize) -> Vec<f64> {
    fn kernel(x: f64) -> f64 {
        let x = x.abs();
        if x < 1.0 {
            1.5 * x * x * x - 2.5 * x * x + 1.0
        } else if x < 2.0 {
            -0.5 * (x * x * x - 5.0 * x * x + 8.0 * x - 4.0)
        } else {
            0.0
        }
    }
    fn taps(n_in: usize, n_out: usize) -> Vec<(usize, Vec<f64>)> {
        let scale = n_in as f64 / n_out as f64;
        let fs = scale.max(1.0);
        let support = 2.0 * fs;
        (0..n_out)
            .map(|o| {
                let c = (o as f64 + 0.5) * scale;
                let lo = ((c - support + 0.5).trunc() as i64).max(0) as usize;
                let hi = ((c + support + 0.5).trunc() as i64).min(n_in as i64) as usize;
                let ws: Vec<f64> = (lo..hi)
                    .map(|i| kernel((i as f64 - c + 0.5) / fs))
                    .collect();
                let s: f64 = ws.iter().sum();
                (lo, ws.iter().map(|v| v / s).collect())
            })
            .collect()
    }
    let (th, tv) = (taps(w, ow), taps(h, oh));
    let q = |v: f64| (v + 0.5).floor().clamp(0.0, 255.0);
    let vfirst = preprocess::resample::vertical_first(w, h, ow, oh) && ow != w && oh != h;
    let px = |img: &[f64], iw: usize, x: usize, y: usize, c: usize| img[(y * iw + x) * 3 + c];
    let src: Vec<f64> = src.iter().map(|&v| v as f64).collect();
    let horizontal = |img: &[f64], rows: usize| -> Vec<f64> {
        if ow == w {
            return img.to_vec();
        }
        let mut out = vec![0.0; rows * ow * 3];
        for y in 0..rows {
            for (x, (lo, ws)) in th.iter().enumerate() {
                for c in 0..3 {
                    let s: f64 = ws
                        .iter()
                        .enumerate()
                        .map(|(k, wk)| wk * px(img, w, lo + k, y, c))
                        .sum();
                    out[(y * ow + x) * 3 + c] = q(s);
                }
            }
        }
        out
    };
    let vertical = |img: &[f64], iw: usize| -> Vec<f64> {
        if oh == h {
            return img.to_vec();
        }
        let mut out = vec![0.0; oh * iw * 3];
        for (y, (lo, ws)) in tv.iter().enumerate() {
            for x in 0..iw {
                for c in 0..3 {
                    let s: f64 = ws
                        .iter()
                        .enumerate()
                        .map(|(k, wk)| wk * px(img, iw, x, lo + k, c))
                        .sum();
                    out[(y * iw + x) * 3 + c] = q(s);
                }
            }
        }
        out
    };
    if vfirst {
        let t = vertical(&src, w);
        horizontal(&t, oh)
    } else {
        let t = horizontal(&src, h);
        vertical(&t, ow)
    }
}

#[test]
fn resampler_matches_float_reference_on_odd_shapes() {
    let shapes = [
        (1, 1, 5, 3),
        (7, 1, 3, 1),
        (1, 9, 1, 4),
        (13, 17, 29, 5),
        (40, 3, 7, 11),
        (31, 45, 31, 20),
        (19, 23, 8, 23),
        (30, 50, 28, 45), // tall reduction: vertical pass first
        (23, 11, 23, 11),
    ];
    for (i, &(w, h, ow, oh)) in shapes.iter().enumerate() {
        let src: Vec<u8> = common::rand_vec(w * h * 3, i as u64)
            .iter()
            .map(|v| ((v + 1.0) * 127.5) as u8)
            .collect();
        let ours = resize_bicubic(&src, w, h, 3, ow, oh);
        assert_eq!(ours.len(), ow * oh * 3);
        if (w, h) == (ow, oh) {
            assert_eq!(ours, src, "same size must copy");
            continue;
        }
        let want = reference_resize(&src, w, h, ow, oh);
        let worst = ours
            .iter()
            .zip(&want)
            .map(|(&a, &e)| (a as f64 - e).abs())
            .fold(0.0, f64::max);
        let passes = (ow != w) as u32 + (oh != h) as u32;
        assert!(worst <= passes as f64, "{w}x{h}->{ow}x{oh}: {worst} levels");
    }
}

fn write_png(path: &Path, img: image::DynamicImage) {
    img.save_with_format(path, image::ImageFormat::Png).unwrap();
}

fn grey(w: u32, h: u32, v: u8) -> image::DynamicImage {
    image::DynamicImage::ImageRgb8(image::RgbImage::from_pixel(w, h, image::Rgb([v, v, v])))
}

#[test]
fn directory_and_glob_are_in_natural_order() {
    let dir = tempfile::tempdir().unwrap();
    for n in ["10.png", "2.png", "1.png", "frame_0003.jpg"] {
        write_png(&dir.path().join(n), grey(16, 16, 100));
    }
    std::fs::write(dir.path().join("notes.txt"), "not an image").unwrap();
    write_png(&dir.path().join(".hidden.png"), grey(16, 16, 1));
    let names = |v: Vec<PathBuf>| -> Vec<String> {
        v.iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect()
    };
    let d = dir.path().to_string_lossy().into_owned();
    assert_eq!(
        names(images::discover(std::slice::from_ref(&d)).unwrap()),
        ["1.png", "2.png", "10.png", "frame_0003.jpg"]
    );
    let pattern = format!("{d}/*.png");
    assert_eq!(
        names(images::discover(&[pattern]).unwrap()),
        ["1.png", "2.png", "10.png"]
    );
    // Explicit files keep the order given.
    let explicit = vec![format!("{d}/10.png"), format!("{d}/2.png")];
    assert_eq!(
        names(images::discover(&explicit).unwrap()),
        ["10.png", "2.png"]
    );
}

fn err_of<T: std::fmt::Debug>(r: anyhow::Result<T>) -> String {
    format!("{:#}", r.unwrap_err())
}

#[test]
fn bad_inputs_give_clear_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let o = PreprocessOptions::default();

    // Truncated PNG.
    write_png(&p("ok.png"), grey(64, 48, 7));
    let bytes = std::fs::read(p("ok.png")).unwrap();
    std::fs::write(p("truncated.png"), &bytes[..bytes.len() / 2]).unwrap();
    let e = err_of(load_and_preprocess(&[p("truncated.png")], &o));
    assert!(
        e.contains("truncated.png") && e.contains("cannot decode"),
        "{e}"
    );

    // Truncated JPEG (libjpeg would pad it with grey; we refuse, as Pillow does).
    let mut jpeg = Vec::new();
    let noisy = image::RgbImage::from_fn(128, 96, |x, y| {
        image::Rgb([
            (x * 7 % 256) as u8,
            (y * 13 % 256) as u8,
            ((x * y) % 256) as u8,
        ])
    });
    image::DynamicImage::ImageRgb8(noisy)
        .write_to(
            &mut std::io::Cursor::new(&mut jpeg),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    std::fs::write(p("cut.jpg"), &jpeg[..jpeg.len() * 3 / 4]).unwrap();
    let e = err_of(load_and_preprocess(&[p("cut.jpg")], &o));
    assert!(e.contains("cut.jpg") && e.contains("truncated"), "{e}");

    // A text file named .jpg.
    std::fs::write(p("text.jpg"), "hello, not a JPEG").unwrap();
    let e = err_of(load_and_preprocess(&[p("text.jpg")], &o));
    assert!(
        e.contains("text.jpg") && e.contains("not a recognised image"),
        "{e}"
    );

    // Smaller than one patch.
    write_png(&p("tiny.png"), grey(10, 10, 3));
    let e = err_of(load_and_preprocess(&[p("tiny.png")], &o));
    assert!(
        e.contains("tiny.png") && e.contains("smaller than one 14×14 patch"),
        "{e}"
    );

    // So elongated that a side rounds below one patch.
    write_png(&p("strip.png"), grey(2000, 20, 3));
    let e = err_of(load_and_preprocess(&[p("strip.png")], &o));
    assert!(
        e.contains("strip.png") && e.contains("too elongated"),
        "{e}"
    );

    // Empty directory, directory without images, nonexistent path, nothing at all.
    let empty = p("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = err_of(images::discover(&[empty.to_string_lossy().into_owned()]));
    assert!(
        e.contains("empty") && e.contains("contains no images"),
        "{e}"
    );
    let docs = p("docs");
    std::fs::create_dir(&docs).unwrap();
    std::fs::write(docs.join("readme.txt"), "x").unwrap();
    let e = err_of(images::discover(&[docs.to_string_lossy().into_owned()]));
    assert!(
        e.contains("docs") && e.contains("contains no images"),
        "{e}"
    );
    let missing = p("missing.png").to_string_lossy().into_owned();
    let e = err_of(images::discover(std::slice::from_ref(&missing)));
    assert!(
        e.contains("missing.png") && e.contains("no such file"),
        "{e}"
    );
    let e = err_of(images::discover(&[format!(
        "{}/*.webp",
        dir.path().display()
    )]));
    assert!(e.contains("matches no images"), "{e}");
    assert!(err_of(images::discover(&[])).contains("no images given"));
    assert!(err_of(load_and_preprocess(&[], &o)).contains("no images"));

    // A size that is not a multiple of the patch.
    let bad = PreprocessOptions {
        mode: PreprocessMode::Crop,
        size: 500,
    };
    let e = err_of(load_and_preprocess(&[p("ok.png")], &bad));
    assert!(e.contains("500") && e.contains("multiple"), "{e}");

    // One bad file among good ones fails the batch, naming the bad one.
    let e = err_of(load_and_preprocess(&[p("ok.png"), p("text.jpg")], &o));
    assert!(e.contains("text.jpg"), "{e}");
}

/// A JPEG with an EXIF APP1 segment carrying `orientation`, built by hand (the encoder has no
/// EXIF support): TIFF header, one IFD entry (0x0112, SHORT).
fn jpeg_with_orientation(img: &image::DynamicImage, orientation: u16) -> Vec<u8> {
    let mut plain = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut plain),
        image::ImageFormat::Jpeg,
    )
    .unwrap();
    let mut tiff = b"MM\0\x2a\0\0\0\x08".to_vec();
    tiff.extend_from_slice(&1u16.to_be_bytes());
    tiff.extend_from_slice(&0x0112u16.to_be_bytes());
    tiff.extend_from_slice(&3u16.to_be_bytes());
    tiff.extend_from_slice(&1u32.to_be_bytes());
    tiff.extend_from_slice(&orientation.to_be_bytes());
    tiff.extend_from_slice(&[0, 0, 0, 0, 0, 0]);
    let mut payload = b"Exif\0\0".to_vec();
    payload.extend_from_slice(&tiff);
    let mut out = plain[..2].to_vec(); // SOI
    out.extend_from_slice(&[0xFF, 0xE1]);
    out.extend_from_slice(&((payload.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(&payload);
    out.extend_from_slice(&plain[2..]);
    out
}

#[test]
fn exif_orientation_is_applied() {
    // 64×32: left half red, right half blue.
    let img = image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(64, 32, |x, _| {
        if x < 32 {
            image::Rgb([230, 20, 20])
        } else {
            image::Rgb([20, 20, 230])
        }
    }));
    let dir = tempfile::tempdir().unwrap();
    let red_at = |im: &images::RgbImage, x: usize, y: usize| {
        let p = &im.data[(y * im.width + x) * 3..][..3];
        p[0] > 150 && p[2] < 100
    };
    // 1: as stored.
    std::fs::write(dir.path().join("o1.jpg"), jpeg_with_orientation(&img, 1)).unwrap();
    let a = images::decode(&dir.path().join("o1.jpg")).unwrap();
    assert_eq!((a.width, a.height, a.exif_orientation), (64, 32, 1));
    assert!(red_at(&a, 8, 16) && !red_at(&a, 56, 16));
    // 6: rotate 90° clockwise to display: the left (red) half ends up on top.
    std::fs::write(dir.path().join("o6.jpg"), jpeg_with_orientation(&img, 6)).unwrap();
    let b = images::decode(&dir.path().join("o6.jpg")).unwrap();
    assert_eq!((b.width, b.height, b.exif_orientation), (32, 64, 6));
    assert!(red_at(&b, 16, 8) && !red_at(&b, 16, 56));
    // The frame records the upright size.
    let batch =
        load_and_preprocess(&[dir.path().join("o6.jpg")], &PreprocessOptions::default()).unwrap();
    assert_eq!(batch.frames[0].original_size, [32, 64]);
}

#[test]
fn alpha_and_bit_depth_follow_pillow() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (16u32, 16u32);
    // RGBA (colour type 6): composited over white with Pillow's integer rounding.
    let rgba = image::RgbaImage::from_fn(w, h, |x, y| {
        image::Rgba([(x * 16) as u8, (y * 16) as u8, 77, ((x + y) * 8) as u8])
    });
    write_png(
        &dir.path().join("rgba.png"),
        image::DynamicImage::ImageRgba8(rgba.clone()),
    );
    let got = images::decode(&dir.path().join("rgba.png")).unwrap();
    for (i, p) in rgba.pixels().enumerate() {
        for c in 0..3 {
            assert_eq!(got.data[i * 3 + c], composite_over_white(p[c], p[3]));
        }
    }
    // 8-bit grey + alpha: Pillow opens it as LA, and the official code only composites RGBA.
    let la = image::GrayAlphaImage::from_fn(w, h, |x, _| image::LumaA([(x * 10) as u8, 0]));
    write_png(
        &dir.path().join("la.png"),
        image::DynamicImage::ImageLumaA8(la.clone()),
    );
    let got = images::decode(&dir.path().join("la.png")).unwrap();
    for (i, p) in la.pixels().enumerate() {
        assert_eq!(&got.data[i * 3..i * 3 + 3], &[p[0]; 3]);
    }
    // 16-bit RGB: the high byte, as Pillow's RGB;16B unpacker.
    let rgb16 = image::ImageBuffer::<image::Rgb<u16>, _>::from_fn(w, h, |x, y| {
        image::Rgb([(x * 4000) as u16, (y * 4000 + 255) as u16, 65535])
    });
    write_png(
        &dir.path().join("rgb16.png"),
        image::DynamicImage::ImageRgb16(rgb16.clone()),
    );
    let got = images::decode(&dir.path().join("rgb16.png")).unwrap();
    for (i, p) in rgb16.pixels().enumerate() {
        for c in 0..3 {
            assert_eq!(got.data[i * 3 + c], (p[c] >> 8) as u8);
        }
    }
}

#[test]
fn larger_size_and_window_mapping() {
    let dir = tempfile::tempdir().unwrap();
    // 100×37 landscape and 30×70 portrait at size 140.
    write_png(&dir.path().join("a.png"), grey(100, 37, 40));
    write_png(&dir.path().join("b.png"), grey(30, 70, 200));
    let paths = [dir.path().join("a.png"), dir.path().join("b.png")];
    for mode in [PreprocessMode::Crop, PreprocessMode::Pad] {
        let o = PreprocessOptions { mode, size: 140 };
        let batch = load_and_preprocess(&paths, &o).unwrap();
        let [s, c, hh, ww] = batch.shape;
        assert_eq!((s, c), (2, 3));
        assert!(hh % 14 == 0 && ww % 14 == 0 && hh <= 140 && ww <= 140);
        for f in &batch.frames {
            let [w, h] = f.original_size;
            assert_eq!(f.resized_size, preprocess::resized_size(w, h, &o));
            assert_eq!(f.model_size, [ww, hh]);
            // Every pixel outside the content window is white padding; inside it is the
            // (flat) photo.
            let i = batch.frames.iter().position(|g| g == f).unwrap();
            let plane = &batch.images[i * 3 * hh * ww..][..hh * ww];
            let v = if w == 100 {
                40.0 / 255.0
            } else {
                200.0 / 255.0
            };
            for y in 0..hh {
                for x in 0..ww {
                    let want = if f.is_content(x, y) { v } else { 1.0 };
                    assert_eq!(plane[y * ww + x], want, "{mode} {w}x{h} at ({x},{y})");
                }
            }
            // The content window maps back inside the original photo; the full width is
            // always visible, and in pad mode the full height too.
            let [x0, y0, x1, y1] = f.visible_in_original();
            assert!(x0.abs() < 1e-9 && (x1 - w as f64).abs() < 1e-9);
            assert!(y0 >= -1e-9 && y1 <= h as f64 + 1e-9);
            if mode == PreprocessMode::Pad {
                assert!(y0.abs() < 1e-9 && (y1 - h as f64).abs() < 1e-9);
            }
            let win = f.window();
            let centre = glam::DVec2::new(w as f64 / 2.0, h as f64 / 2.0);
            let back = win.model_to_original(win.original_to_model(centre));
            assert!((back - centre).length() < 1e-9);
        }
    }
}

#[test]
fn cli_dump_round_trips_and_writes_nothing_on_error() {
    let dir = tempfile::tempdir().unwrap();
    write_png(&dir.path().join("1.png"), grey(40, 30, 10));
    write_png(&dir.path().join("2.png"), grey(30, 40, 250));
    let out = dir.path().join("batch.safetensors");
    let run = |args: &[&str]| {
        common::davggt_cmd()
            .arg("preprocess")
            .args(args)
            .output()
            .unwrap()
    };
    let d = dir.path().to_string_lossy().into_owned();
    let o = out.to_string_lossy().into_owned();
    let r = run(&[&d, "--mode", "pad", "--size", "56", "--dump", &o]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (tensors, meta) = tensorfile::read(&out).unwrap();
    assert_eq!(tensors["images"].shape, [2, 3, 56, 56]);
    let frames = frames_from_metadata(&meta).unwrap();
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[0].original_size, [40, 30]);
    assert_eq!(frames[1].original_size, [30, 40]);
    assert_eq!(meta["mode"], "pad");
    // A failing run leaves no file behind.
    std::fs::write(dir.path().join("3.png"), b"garbage").unwrap();
    let out2 = dir.path().join("never.safetensors");
    let r = run(&[&d, "--dump", &out2.to_string_lossy()]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("3.png"));
    assert!(!out2.exists());
}
