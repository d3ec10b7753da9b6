//! Exports round trips: every format written by `export_all` is read back by an independent reader
//! (PLY, COLMAP text and binary and .npy in `common::readers`, 16-bit PNG through `image`, GLB
//! through `gltf`) and checked against the synthetic predictions it came from, with the
//! conventions recomputed here from first principles rather than through the library's helpers.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use davggt::io::export::{self, ColmapTracks, ConfFilter, ExportOptions, PointSource};
use davggt::scene::{Camera, FramePrediction, FrameWindow, Intrinsics, Photo, Reconstruction};
use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::readers::{read_colmap_bin, read_colmap_text, read_npy, read_ply};
use crate::common::{json, listing, tree};

// ---------------------------------------------------------------------------------------------
// Synthetic scene
// ---------------------------------------------------------------------------------------------

/// How a test frame was preprocessed, kept here so the test can map pixels independently of
/// `FrameWindow`.
#[derive(Clone, Copy, Debug)]
struct Prep {
    original: (u32, u32),
    resized: (u32, u32),
    crop: (u32, u32),
    pad: (u32, u32),
    model: (u32, u32),
}

impl Prep {
    /// Original-photo coordinates (pixel centres at index + 0.5, as COLMAP) of model pixel (u, v).
    fn original_of_model_pixel(&self, u: u32, v: u32) -> (f64, f64) {
        let xr = u as f64 + 0.5 - self.pad.0 as f64 + self.crop.0 as f64;
        let yr = v as f64 + 0.5 - self.pad.1 as f64 + self.crop.1 as f64;
        (
            xr * self.original.0 as f64 / self.resized.0 as f64,
            yr * self.original.1 as f64 / self.resized.1 as f64,
        )
    }

    fn on_photo(&self, u: u32, v: u32) -> bool {
        let (x, y) = self.original_of_model_pixel(u, v);
        x >= 0.0 && y >= 0.0 && x < self.original.0 as f64 && y < self.original.1 as f64
    }
}

/// Official-preprocessing-like frames: a landscape crop padded to the batch's height, a portrait
/// centre-crop, a pad-mode landscape, and an odd-sized one-to-one frame.
fn preps() -> Vec<Prep> {
    vec![
        Prep {
            original: (61, 45),
            resized: (28, 21),
            crop: (0, 0),
            pad: (0, 3),
            model: (28, 28),
        },
        Prep {
            original: (40, 70),
            resized: (28, 49),
            crop: (0, 10),
            pad: (0, 0),
            model: (28, 28),
        },
        Prep {
            original: (70, 40),
            resized: (28, 16),
            crop: (0, 0),
            pad: (0, 6),
            model: (28, 28),
        },
        Prep {
            original: (17, 9),
            resized: (17, 9),
            crop: (0, 0),
            pad: (0, 0),
            model: (17, 9),
        },
    ]
}

fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> Matrix3<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let angle = rng.random_range(-max_angle..max_angle);
    *UnitQuaternion::from_scaled_axis(axis.normalize() * angle)
        .to_rotation_matrix()
        .matrix()
}

fn extrinsic_of(r: &Matrix3<f64>, t: &Vector3<f64>) -> [[f64; 4]; 3] {
    let mut e = [[0.0; 4]; 3];
    for i in 0..3 {
        for j in 0..3 {
            e[i][j] = r[(i, j)];
        }
        e[i][3] = t[i];
    }
    e
}

fn r_of(e: &[[f64; 4]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| e[i][j])
}

fn t_of(e: &[[f64; 4]; 3]) -> Vector3<f64> {
    Vector3::new(e[0][3], e[1][3], e[2][3])
}

/// One frame as the checks below read it: its prediction and its photo side by side, cameras as
/// plain row-major matrices.
struct Frame<'a> {
    source: &'a str,
    model_size: (u32, u32),
    window: FrameWindow,
    extrinsic: [[f64; 4]; 3],
    intrinsic: [[f64; 3]; 3],
    depth: &'a [f32],
    depth_conf: &'a [f32],
    colors: &'a [[u8; 3]],
}

fn view<'a>(f: &'a FramePrediction, p: &'a Photo) -> Frame<'a> {
    Frame {
        source: &p.source,
        model_size: (f.width as u32, f.height as u32),
        window: p.window,
        extrinsic: f.camera.extrinsic,
        intrinsic: f.camera.intrinsics.to_matrix(),
        depth: &f.depth,
        depth_conf: &f.depth_conf,
        colors: &p.colors,
    }
}

fn views(r: &Reconstruction) -> Vec<Frame<'_>> {
    r.frames
        .iter()
        .zip(&r.photos)
        .map(|(f, p)| view(f, p))
        .collect()
}

/// Independent unprojection, as VGGT's: integer pixel indices, `X = Rᵀ(x_cam − t)`.
fn unproject_here(f: &Frame, u: u32, v: u32, d: f64) -> Vector3<f64> {
    let k = f.intrinsic;
    let xc = Vector3::new(
        (u as f64 - k[0][2]) * d / k[0][0],
        (v as f64 - k[1][2]) * d / k[1][1],
        d,
    );
    r_of(&f.extrinsic).transpose() * (xc - t_of(&f.extrinsic))
}

fn scene(seed: u64) -> (Reconstruction, Vec<Prep>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let preps = preps();
    let mut frames = Vec::new();
    let mut photos = Vec::new();
    for (i, p) in preps.iter().enumerate() {
        let (w, h) = p.model;
        let (r, t) = if i == 0 {
            (Matrix3::identity(), Vector3::zeros())
        } else {
            (
                random_rotation(&mut rng, 0.6),
                Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-0.5..0.5),
                ),
            )
        };
        let f = rng.random_range(20.0..40.0);
        let intrinsics = Intrinsics {
            fx: f,
            fy: f * rng.random_range(0.9..1.1),
            cx: w as f64 / 2.0,
            cy: h as f64 / 2.0,
        };
        let n = (w * h) as usize;
        let depth: Vec<f32> = (0..n).map(|_| rng.random_range(1.0..5.0)).collect();
        let depth_conf: Vec<f32> = (0..n).map(|_| rng.random_range(1.0..10.0)).collect();
        let colors: Vec<[u8; 3]> = (0..n)
            .map(|_| [rng.random(), rng.random(), rng.random()])
            .collect();
        let mut frame = FramePrediction {
            width: w as usize,
            height: h as usize,
            camera: Camera {
                extrinsic: extrinsic_of(&r, &t),
                intrinsics,
            },
            depth,
            depth_conf,
            world_points: None,
            world_points_conf: None,
        };
        let photo = Photo {
            source: format!("photos/img_{i}.jpg"),
            original_size: p.original,
            window: FrameWindow::from_resize(p.original, p.resized, p.crop, p.pad),
            colors,
        };
        let wp: Vec<[f32; 3]> = (0..n)
            .map(|k| {
                let (u, v) = ((k as u32) % w, (k as u32) / w);
                let x = unproject_here(&view(&frame, &photo), u, v, frame.depth[k] as f64);
                [
                    x.x as f32 + rng.random_range(-0.01..0.01),
                    x.y as f32,
                    x.z as f32,
                ]
            })
            .collect();
        frame.world_points = Some(wp);
        frame.world_points_conf = Some((0..n).map(|_| rng.random_range(1.0..10.0)).collect());
        frames.push(frame);
        photos.push(photo);
    }
    (Reconstruction::new(frames, photos), preps)
}

/// numpy.percentile (linear), by sorting: independent of the library's selection-based one.
fn numpy_percentile(v: &[f32], p: f64) -> f32 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let pos = p / 100.0 * (s.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    (s[lo] as f64 + (pos - lo as f64) * (s[hi] as f64 - s[lo] as f64)) as f32
}

/// An expected exported point: (frame, u, v, xyz, rgb, conf).
type ExpectedPoint = (usize, u32, u32, Vector3<f64>, [u8; 3], f32);

/// Expected exported points for depth unprojection, computed here.
fn expected_points(recon: &Reconstruction, preps: &[Prep], pct: f64) -> Vec<ExpectedPoint> {
    let vs = views(recon);
    let mut cand = Vec::new();
    for (fi, f) in vs.iter().enumerate() {
        let (w, h) = f.model_size;
        for v in 0..h {
            for u in 0..w {
                if preps[fi].on_photo(u, v) {
                    cand.push((fi, u, v));
                }
            }
        }
    }
    let confs: Vec<f32> = cand
        .iter()
        .map(|&(fi, u, v)| vs[fi].depth_conf[(v * vs[fi].model_size.0 + u) as usize])
        .collect();
    let thr = numpy_percentile(&confs, pct);
    cand.into_iter()
        .zip(confs)
        .filter(|(_, c)| *c >= thr)
        .map(|((fi, u, v), c)| {
            let f = &vs[fi];
            let i = (v * f.model_size.0 + u) as usize;
            (
                fi,
                u,
                v,
                unproject_here(f, u, v, f.depth[i] as f64),
                f.colors[i],
                c,
            )
        })
        .collect()
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn export(
    recon: &Reconstruction,
    opts: &ExportOptions,
) -> (tempfile::TempDir, PathBuf, export::ExportSummary) {
    let t = tmp();
    let out = t.path().join("results");
    let s = export::export_all(recon, &out, opts).unwrap();
    (t, out, s)
}

fn quat_to_r(q: [f64; 4]) -> Matrix3<f64> {
    let uq = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    *uq.to_rotation_matrix().matrix()
}

/// serde_json's default float parser may be one ulp off the (exact, shortest) text it reads.
fn json_f64_eq(a: f64, b: f64) -> bool {
    (a - b).abs() <= 2.0 * f64::EPSILON * b.abs()
}

fn max_abs(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).abs().max()
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[test]
fn ply_matches_independent_unprojection_and_percentile_filter() {
    let (recon, preps) = scene(1);
    let (_t, out, summary) = export(&recon, &ExportOptions::default());
    let expected = expected_points(&recon, &preps, 50.0);
    let ply = read_ply(&out.join("points.ply"));
    assert_eq!(ply.len(), expected.len());
    assert_eq!(summary.points, expected.len());
    // The median filter keeps about half the on-photo pixels.
    let on_photo: usize = recon
        .frames
        .iter()
        .zip(&preps)
        .map(|(f, p)| {
            (0..f.height as u32)
                .flat_map(|v| (0..f.width as u32).map(move |u| (u, v)))
                .filter(|&(u, v)| p.on_photo(u, v))
                .count()
        })
        .sum();
    assert!(
        ply.len() >= on_photo / 2 && ply.len() <= on_photo / 2 + 2,
        "{} of {on_photo}",
        ply.len()
    );
    let mut worst = 0.0f64;
    for (p, e) in ply.iter().zip(&expected) {
        for k in 0..3 {
            worst = worst.max((p.xyz[k] as f64 - e.3[k]).abs() / (1.0 + e.3[k].abs()));
        }
        assert_eq!(p.rgb, e.4);
        assert_eq!(p.conf, e.5);
        assert_eq!(p.frame as usize, e.0);
    }
    // f32 storage of f64 points: half an ulp of f32 relative.
    assert!(worst < 1.2e-7, "worst PLY xyz error {worst:e}");
}

#[test]
fn colmap_text_round_trip_and_conventions() {
    let (recon, preps) = scene(2);
    let opts = ExportOptions {
        colmap_tracks: ColmapTracks::SourceFrame,
        ..Default::default()
    };
    let (_t, out, _) = export(&recon, &opts);
    let m = read_colmap_text(&out.join("sparse/0"));
    assert_eq!(m.cams.len(), recon.frames.len());
    assert_eq!(m.imgs.len(), recon.frames.len());
    for (i, f) in views(&recon).iter().enumerate() {
        let c = &m.cams[i];
        let p = preps[i];
        assert_eq!((c.id, c.model.as_str()), (i as u32 + 1, "PINHOLE"));
        assert_eq!((c.w, c.h), (p.original.0 as u64, p.original.1 as u64));
        // Intrinsics at the original size, in COLMAP's convention: a model pixel index u has
        // edge coordinate u + 0.5, which maps through resize/crop/pad.
        let sx = p.resized.0 as f64 / p.original.0 as f64;
        let sy = p.resized.1 as f64 / p.original.1 as f64;
        let k = f.intrinsic;
        let want = [
            k[0][0] / sx,
            k[1][1] / sy,
            (k[0][2] + 0.5 - p.pad.0 as f64 + p.crop.0 as f64) / sx,
            (k[1][2] + 0.5 - p.pad.1 as f64 + p.crop.1 as f64) / sy,
        ];
        for (j, (got, want)) in c.params.iter().zip(want).enumerate() {
            assert!(
                (got - want).abs() < 1e-9,
                "cam {i} param {j}: {got} vs {want}"
            );
        }
        let im = &m.imgs[i];
        assert_eq!((im.id, im.cam), (i as u32 + 1, i as u32 + 1));
        assert_eq!(im.name, format!("img_{i}.jpg"));
        // w first, w ≥ 0, unit, and it rotates world into camera exactly as R does.
        let qn: f64 = im.q.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((qn - 1.0).abs() < 1e-12 && im.q[0] >= 0.0, "{:?}", im.q);
        let r = r_of(&f.extrinsic);
        assert!(
            max_abs(&quat_to_r(im.q), &r) < 1e-12,
            "frame {i} rotation from quaternion"
        );
        let t: [f64; 3] = t_of(&f.extrinsic).into();
        assert_eq!(im.t, t);
    }
    // Frame 0 is the world: identity quaternion.
    assert_eq!(m.imgs[0].q, [1.0, 0.0, 0.0, 0.0]);
    // Points: the same set as the PLY, each observed once, 2D ↔ 3D ids consistent.
    let ply = read_ply(&out.join("points.ply"));
    assert_eq!(m.pts.len(), ply.len());
    let obs: usize = m.imgs.iter().map(|i| i.pts.len()).sum();
    assert_eq!(obs, m.pts.len());
    for (p, v) in m.pts.iter().zip(&ply) {
        for k in 0..3 {
            assert_eq!(p.xyz[k] as f32, v.xyz[k]);
        }
        assert_eq!(p.rgb, v.rgb);
        assert_eq!(p.track.len(), 1);
        let (img, idx) = p.track[0];
        assert_eq!(m.imgs[img as usize - 1].pts[idx as usize].2, p.id as i64);
        assert!(p.err >= 0.0 && p.err < 1e-9, "reprojection error {}", p.err);
    }
}

#[test]
fn colmap_binary_equals_text() {
    let (recon, _) = scene(3);
    let opts = ExportOptions {
        colmap_binary: true,
        ..Default::default()
    };
    let (_t, out, s) = export(&recon, &opts);
    let dir = out.join("sparse/0");
    let text = read_colmap_text(&dir);
    let bin = read_colmap_bin(&dir);
    assert!(!bin.pts.is_empty());
    // `{}` formatting of f64 round-trips exactly, so the two must be identical.
    assert_eq!(text, bin);
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        assert!(s.files.contains(&PathBuf::from("sparse/0").join(f)));
    }
}

#[test]
fn colmap_without_tracks_has_empty_point_lines() {
    let (recon, _) = scene(4);
    let opts = ExportOptions {
        colmap_tracks: ColmapTracks::Omitted,
        ..Default::default()
    };
    let (_t, out, _) = export(&recon, &opts);
    let m = read_colmap_text(&out.join("sparse/0"));
    assert_eq!(m.imgs.len(), recon.frames.len());
    assert!(m.imgs.iter().all(|i| i.pts.is_empty()));
    assert!(!m.pts.is_empty() && m.pts.iter().all(|p| p.track.is_empty()));
}

/// A synthetic scene end to end: random cameras and depth → export → read COLMAP back →
/// project every written point with its written camera → the original-photo pixel it came from.
#[test]
fn synthetic_scene_points_project_back_to_original_pixels() {
    for seed in [10u64, 11, 12] {
        let (recon, preps) = scene(seed);
        let opts = ExportOptions {
            conf_filter: ConfFilter::None,
            colmap_binary: true,
            colmap_tracks: ColmapTracks::SourceFrame,
            ..Default::default()
        };
        let (_t, out, _) = export(&recon, &opts);
        for model in [
            read_colmap_text(&out.join("sparse/0")),
            read_colmap_bin(&out.join("sparse/0")),
        ] {
            // Every on-photo pixel became a point.
            let on_photo: usize = recon
                .frames
                .iter()
                .zip(&preps)
                .map(|(f, p)| {
                    (0..f.height as u32)
                        .flat_map(|v| (0..f.width as u32).map(move |u| (u, v)))
                        .filter(|&(u, v)| p.on_photo(u, v))
                        .count()
                })
                .sum();
            assert_eq!(model.pts.len(), on_photo);
            // Source pixels, found here by unprojecting every on-photo pixel independently.
            let mut sources: HashMap<usize, Vec<(u32, u32, Vector3<f64>)>> = HashMap::new();
            for (fi, f) in views(&recon).iter().enumerate() {
                for v in 0..f.model_size.1 {
                    for u in 0..f.model_size.0 {
                        if preps[fi].on_photo(u, v) {
                            let d = f.depth[(v * f.model_size.0 + u) as usize] as f64;
                            sources
                                .entry(fi)
                                .or_default()
                                .push((u, v, unproject_here(f, u, v, d)));
                        }
                    }
                }
            }
            let mut worst = 0.0f64;
            for p in &model.pts {
                let (img_id, idx) = p.track[0];
                let im = &model.imgs[img_id as usize - 1];
                let cam = &model.cams[im.cam as usize - 1];
                let fi = img_id as usize - 1;
                let x = Vector3::from(p.xyz);
                let (u, v, _) = sources[&fi]
                    .iter()
                    .min_by(|a, b| (a.2 - x).norm().partial_cmp(&(b.2 - x).norm()).unwrap())
                    .copied()
                    .unwrap();
                let (ex, ey) = preps[fi].original_of_model_pixel(u, v);
                // Project with the written camera only.
                let xc = quat_to_r(im.q) * x + Vector3::from(im.t);
                assert!(xc.z > 0.0);
                let px = cam.params[0] * xc.x / xc.z + cam.params[2];
                let py = cam.params[1] * xc.y / xc.z + cam.params[3];
                worst = worst.max((px - ex).abs()).max((py - ey).abs());
                // The written observation is that same pixel, and lies on the photo.
                let (ox, oy, pid) = im.pts[idx as usize];
                assert_eq!(pid, p.id as i64);
                assert!((ox - ex).abs() < 1e-9 && (oy - ey).abs() < 1e-9);
                assert!(ox >= 0.0 && oy >= 0.0 && ox < cam.w as f64 && oy < cam.h as f64);
            }
            assert!(worst < 1e-3, "seed {seed}: worst reprojection {worst:e} px");
            eprintln!("seed {seed}: worst reprojection onto original pixels {worst:.3e} px");
        }
    }
}

#[test]
fn transforms_json_is_opengl_inverse_of_extrinsic() {
    let (recon, _) = scene(5);
    let (_t, out, _) = export(&recon, &ExportOptions::default());
    let doc = json(&out.join("transforms.json"));
    let cm = read_colmap_text(&out.join("sparse/0"));
    assert_eq!(doc["camera_model"], "OPENCV");
    assert_eq!(doc["ply_file_path"], "points.ply");
    let frames = doc["frames"].as_array().unwrap();
    assert_eq!(frames.len(), recon.frames.len());
    let flip = Matrix4::from_diagonal(&nalgebra::Vector4::new(1.0, -1.0, -1.0, 1.0));
    for (i, (fr, f)) in frames.iter().zip(views(&recon)).enumerate() {
        assert_eq!(fr["file_path"], f.source);
        let m = Matrix4::from_fn(|r, c| fr["transform_matrix"][r][c].as_f64().unwrap());
        let e = &f.extrinsic;
        let w2c = Matrix4::from_fn(|r, c| {
            if r < 3 {
                e[r][c]
            } else if c == 3 {
                1.0
            } else {
                0.0
            }
        });
        let c2w = w2c.try_inverse().unwrap();
        let err = (m - c2w * flip).abs().max();
        assert!(
            err < 1e-12,
            "frame {i}: transform_matrix vs inverse(extrinsic)·flip: {err:e}"
        );
        let c = &cm.cams[i];
        for (key, j) in [("fl_x", 0), ("fl_y", 1), ("cx", 2), ("cy", 3)] {
            assert!(json_f64_eq(fr[key].as_f64().unwrap(), c.params[j]), "{key}");
        }
        assert_eq!(fr["w"].as_u64().unwrap(), c.w);
        assert_eq!(fr["h"].as_u64().unwrap(), c.h);
    }
}

#[test]
fn depth_and_conf_maps_round_trip() {
    let (mut recon, _) = scene(6);
    // A non-finite depth must not break the maps (written as 0 in the PNG, kept in the .npy).
    recon.frames[3].depth[5] = f32::NAN;
    let (_t, out, _) = export(&recon, &ExportOptions::default());
    let cams = json(&out.join("cameras.json"));
    let mut padding = 0;
    for (i, f) in views(&recon).iter().enumerate() {
        let (w, h) = f.model_size;
        let (ow, oh) = recon.photos[i].original_size;
        // Pixels whose centre falls off the photo (padding) are written as 0.
        let on_photo = |k: usize| {
            let (u, v) = ((k % w as usize) as f64 + 0.5, (k / w as usize) as f64 + 0.5);
            let o = f.window.model_to_original(glam::DVec2::new(u, v));
            o.x >= 0.0 && o.y >= 0.0 && o.x < ow as f64 && o.y < oh as f64
        };
        padding += (0..f.depth.len()).filter(|&k| !on_photo(k)).count();
        let masked = |m: &[f32]| -> Vec<f32> {
            m.iter()
                .enumerate()
                .map(|(k, &x)| if on_photo(k) { x } else { 0.0 })
                .collect()
        };
        let (depth, conf) = (masked(f.depth), masked(f.depth_conf));
        for (dir, data, key) in [
            ("depth", &depth, "depth_png_scale"),
            ("conf", &conf, "conf_png_scale"),
        ] {
            let (shape, back) = read_npy(&out.join(format!("{dir}/{i:04}.npy")));
            assert_eq!(shape, vec![h as usize, w as usize]);
            assert_eq!(back.len(), data.len());
            for (a, b) in back.iter().zip(data.iter()) {
                assert!(a.to_bits() == b.to_bits(), "{dir} npy value");
            }
            let img = image::open(out.join(format!("{dir}/{i:04}.png"))).unwrap();
            let img = match img {
                image::DynamicImage::ImageLuma16(b) => b,
                other => panic!("{dir} png is {:?}, not 16-bit grey", other.color()),
            };
            assert_eq!(img.dimensions(), (w, h));
            let scale = cams["frames"][i][key].as_f64().unwrap();
            let finite_max = data
                .iter()
                .filter(|x| x.is_finite())
                .fold(0.0f32, |a, &b| a.max(b));
            assert!((scale * finite_max as f64 - 65535.0).abs() < 1e-6, "{key}");
            let mut top = 0u16;
            for (k, px) in img.pixels().enumerate() {
                let v = px.0[0];
                top = top.max(v);
                if data[k].is_finite() {
                    let err = (v as f64 / scale - data[k] as f64).abs();
                    assert!(err <= 0.5 / scale + 1e-9, "{dir} png quantisation {err}");
                } else {
                    assert_eq!(v, 0);
                }
            }
            assert_eq!(top, 65535);
        }
    }
    assert!(padding > 0, "no frame of the scene has padding to check");
}

#[test]
fn cameras_json_states_frames_windows_and_conventions() {
    let (recon, preps) = scene(7);
    let (_t, out, _) = export(&recon, &ExportOptions::default());
    let doc = json(&out.join("cameras.json"));
    assert!(doc["world_frame"].as_str().unwrap().contains("frame 0"));
    assert!(doc["units"].as_str().unwrap().contains("arbitrary"));
    assert!(
        doc["conventions"]["extrinsic"]
            .as_str()
            .unwrap()
            .contains("camera-from-world")
    );
    let frames = doc["frames"].as_array().unwrap();
    assert_eq!(frames.len(), recon.frames.len());
    for (i, (fr, f)) in frames.iter().zip(views(&recon)).enumerate() {
        let p = preps[i];
        assert_eq!(fr["source"], f.source);
        assert_eq!(
            fr["original_size"],
            serde_json::json!({"width": p.original.0, "height": p.original.1})
        );
        assert_eq!(
            fr["model_size"],
            serde_json::json!({"width": p.model.0, "height": p.model.1})
        );
        // Every per-frame file it names exists in the results.
        for key in ["depth_npy", "depth_png", "conf_npy", "conf_png"] {
            let rel = fr["files"][key]
                .as_str()
                .unwrap_or_else(|| panic!("files.{key}"));
            assert!(out.join(rel).is_file(), "{rel}");
        }
        let win: FrameWindow = serde_json::from_value(fr["window"].clone()).unwrap();
        for (a, b) in [
            (win.scale_x, f.window.scale_x),
            (win.scale_y, f.window.scale_y),
            (win.offset_x, f.window.offset_x),
            (win.offset_y, f.window.offset_y),
        ] {
            assert!(json_f64_eq(a, b), "window {a} vs {b}");
        }
        for r in 0..3 {
            for c in 0..4 {
                let a = fr["extrinsic"][r][c].as_f64().unwrap();
                assert!(
                    json_f64_eq(a, f.extrinsic[r][c]),
                    "extrinsic {a} vs {}",
                    f.extrinsic[r][c]
                );
            }
        }
        // camera_to_world · [x; 1] inverts the extrinsic.
        let c2w = Matrix4::from_fn(|r, c| fr["camera_to_world"][r][c].as_f64().unwrap());
        let e = &f.extrinsic;
        let w2c = Matrix4::from_fn(|r, c| {
            if r < 3 {
                e[r][c]
            } else if c == 3 {
                1.0
            } else {
                0.0
            }
        });
        assert!((c2w * w2c - Matrix4::identity()).abs().max() < 1e-12);
        // Original intrinsics in the index convention: COLMAP's minus half a pixel.
        let sx = p.resized.0 as f64 / p.original.0 as f64;
        let cx = (f.intrinsic[0][2] + 0.5 - p.pad.0 as f64 + p.crop.0 as f64) / sx - 0.5;
        assert!((fr["intrinsic_original"][0][2].as_f64().unwrap() - cx).abs() < 1e-9);
        assert!(json_f64_eq(
            fr["intrinsic_model"][0][0].as_f64().unwrap(),
            f.intrinsic[0][0]
        ));
        let q: Vec<f64> = fr["quaternion_wxyz"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert!(max_abs(&quat_to_r([q[0], q[1], q[2], q[3]]), &r_of(&f.extrinsic)) < 1e-12);
        let s = &fr["depth_conf"];
        let mean = f.depth_conf.iter().map(|&x| x as f64).sum::<f64>() / f.depth_conf.len() as f64;
        assert!((s["mean"].as_f64().unwrap() - mean).abs() < 1e-9);
        for (key, pct) in [("median", 50.0), ("p5", 5.0), ("p95", 95.0)] {
            assert_eq!(
                s[key].as_f64().unwrap() as f32,
                numpy_percentile(f.depth_conf, pct),
                "{key}"
            );
        }
    }
}

#[test]
fn glb_imports_with_gltf_and_matches_points_and_cameras() {
    let (recon, _) = scene(8);
    let opts = ExportOptions {
        frustum_depth: Some(0.25),
        ..Default::default()
    };
    let (_t, out, _) = export(&recon, &opts);
    let bytes = std::fs::read(out.join("scene.glb")).unwrap();
    let (doc, buffers, _) = gltf::import_slice(&bytes).expect("scene.glb imports with gltf");
    let ply = read_ply(&out.join("points.ply"));
    let mut saw_points = false;
    let mut saw_cameras = false;
    for mesh in doc.meshes() {
        for prim in mesh.primitives() {
            let reader = prim.reader(|b| Some(&buffers[b.index()]));
            let pos: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
            let col: Vec<[f32; 3]> = reader.read_colors(0).unwrap().into_rgb_f32().collect();
            assert_eq!(pos.len(), col.len());
            match prim.mode() {
                gltf::mesh::Mode::Points => {
                    saw_points = true;
                    assert_eq!(pos.len(), ply.len());
                    for (g, p) in pos.iter().zip(&ply) {
                        // OpenCV (y down, z forward) → glTF (y up, −z forward).
                        assert_eq!(*g, [p.xyz[0], -p.xyz[1], -p.xyz[2]]);
                    }
                    for (c, p) in col.iter().zip(&ply) {
                        for (k, &got) in c.iter().enumerate() {
                            let s = p.rgb[k] as f32 / 255.0;
                            let lin = if s <= 0.04045 {
                                s / 12.92
                            } else {
                                ((s + 0.055) / 1.055).powf(2.4)
                            };
                            assert!((got - lin).abs() < 1e-6);
                        }
                    }
                }
                gltf::mesh::Mode::Lines => {
                    saw_cameras = true;
                    let n = recon.frames.len();
                    assert_eq!(pos.len(), 5 * n);
                    let idx: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
                    assert_eq!(idx.len(), 16 * n);
                    assert!(idx.iter().all(|&i| (i as usize) < pos.len()));
                    for (i, f) in views(&recon).iter().enumerate() {
                        let c = -(r_of(&f.extrinsic).transpose() * t_of(&f.extrinsic));
                        let apex = pos[5 * i];
                        let want = [c.x as f32, -c.y as f32, -c.z as f32];
                        for k in 0..3 {
                            assert!((apex[k] - want[k]).abs() < 1e-6, "frame {i} apex");
                        }
                        // Corners sit at the frustum depth in front of the camera (OpenCV z).
                        for j in 1..5 {
                            let g = pos[5 * i + j];
                            let w = Vector3::new(g[0] as f64, -g[1] as f64, -g[2] as f64);
                            let zc = (r_of(&f.extrinsic) * w + t_of(&f.extrinsic)).z;
                            assert!((zc - 0.25).abs() < 1e-5, "frame {i} corner depth {zc}");
                        }
                    }
                }
                m => panic!("unexpected primitive mode {m:?}"),
            }
        }
    }
    assert!(saw_points && saw_cameras);
}

#[test]
fn point_head_source_and_seeded_cap() {
    let (recon, preps) = scene(9);
    let opts = ExportOptions {
        point_source: PointSource::PointHead,
        conf_filter: ConfFilter::Absolute(5.0),
        ..Default::default()
    };
    let (_t, out, _) = export(&recon, &opts);
    let ply = read_ply(&out.join("points.ply"));
    let mut want = Vec::new();
    for (fi, f) in recon.frames.iter().enumerate() {
        let (w, h) = (f.width as u32, f.height as u32);
        for v in 0..h {
            for u in 0..w {
                let i = (v * w + u) as usize;
                let c = f.world_points_conf.as_ref().unwrap()[i];
                if preps[fi].on_photo(u, v) && c >= 5.0 {
                    want.push((f.world_points.as_ref().unwrap()[i], c));
                }
            }
        }
    }
    assert_eq!(ply.len(), want.len());
    for (p, (x, c)) in ply.iter().zip(&want) {
        assert_eq!(p.xyz, *x);
        assert_eq!(p.conf, *c);
    }
    // Point-head points disagree with the cameras, and COLMAP's ERROR says by how much.
    let m = read_colmap_text(&out.join("sparse/0"));
    assert!(m.pts.iter().any(|p| p.err > 1e-4));

    // The random cap: exact count, reproducible with the seed, a subset, different per seed.
    let cap = |seed| {
        let o = ExportOptions {
            max_points: Some(50),
            seed,
            glb: false,
            depth_maps: false,
            conf_maps: false,
            ..opts.clone()
        };
        let (_t, out, _) = export(&recon, &o);
        read_ply(&out.join("points.ply"))
            .into_iter()
            .map(|v| v.xyz)
            .collect::<Vec<_>>()
    };
    let a = cap(1);
    assert_eq!(a.len(), 50);
    assert_eq!(a, cap(1));
    assert_ne!(a, cap(2));
    let all: Vec<[f32; 3]> = ply.iter().map(|v| v.xyz).collect();
    assert!(a.iter().all(|x| all.contains(x)));
}

#[test]
fn min_depth_masks_near_zero_depth() {
    let (mut recon, preps) = scene(13);
    let f = &mut recon.frames[0];
    let w = f.width as u32;
    // An on-photo pixel with a near-zero depth and the highest confidence.
    let (u, v) = (0..f.height as u32)
        .flat_map(|v| (0..w).map(move |u| (u, v)))
        .find(|&(u, v)| preps[0].on_photo(u, v))
        .unwrap();
    f.depth[(v * w + u) as usize] = 1e-9;
    f.depth_conf[(v * w + u) as usize] = 100.0;
    let opts = ExportOptions {
        conf_filter: ConfFilter::Absolute(99.0),
        ..Default::default()
    };
    let (_t, out, _) = export(&recon, &opts);
    assert_eq!(read_ply(&out.join("points.ply")).len(), 0);
    let (_t, out, _) = export(
        &recon,
        &ExportOptions {
            min_depth: None,
            ..opts
        },
    );
    assert_eq!(read_ply(&out.join("points.ply")).len(), 1);
    // An empty cloud still gives a valid glb (cameras only).
    let (_t, out, _) = export(
        &recon,
        &ExportOptions {
            conf_filter: ConfFilter::Absolute(1e9),
            ..Default::default()
        },
    );
    gltf::import(out.join("scene.glb")).expect("cameras-only glb imports");
}

#[test]
fn bad_output_dirs_give_clear_errors_and_leave_nothing() {
    let (recon, _) = scene(14);
    let opts = ExportOptions::default();
    let t = tmp();

    // Existing non-empty directory: refused, untouched.
    let out = t.path().join("busy");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), b"mine").unwrap();
    let e = export::export_all(&recon, &out, &opts).unwrap_err();
    assert!(format!("{e:#}").contains("not empty"), "{e:#}");
    assert_eq!(listing(&out), vec!["keep.txt"]);
    // With overwrite it is replaced.
    let s = export::export_all(
        &recon,
        &out,
        &ExportOptions {
            overwrite: true,
            ..opts.clone()
        },
    )
    .unwrap();
    assert!(!out.join("keep.txt").exists());
    assert!(out.join("cameras.json").exists());
    let mut written: Vec<PathBuf> = s.files.clone();
    written.sort();
    let found: Vec<PathBuf> = tree(&out).into_keys().collect();
    assert_eq!(
        found, written,
        "exactly the summarised files, no temporaries"
    );

    // An existing empty directory is fine.
    let empty = t.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    export::export_all(&recon, &empty, &opts).unwrap();

    // A file where the directory should be.
    let file = t.path().join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let e = export::export_all(&recon, &file, &opts).unwrap_err();
    assert!(format!("{e:#}").contains("not a directory"), "{e:#}");
    assert_eq!(std::fs::read(&file).unwrap(), b"x");

    // Unwritable: the parent is a file (root ignores permission bits, so chmod cannot test this).
    let under = file.join("results");
    let e = export::export_all(&recon, &under, &opts).unwrap_err();
    assert!(
        format!("{e:#}").contains(&file.display().to_string()),
        "{e:#}"
    );

    // No staging or backup directories left anywhere.
    assert_eq!(listing(t.path()), vec!["a_file", "busy", "empty"]);
}

#[test]
fn failures_after_writing_began_leave_no_partial_results() {
    let t = tmp();
    // A failure after three files were staged (here the caller cancelling).
    let (recon, _) = scene(15);
    let out = t.path().join("results");
    let cancel_after = |n: usize| {
        let mut seen = 0;
        move |p: &Path| {
            seen += 1;
            anyhow::ensure!(seen < n, "cancelled after {}", p.display());
            Ok(())
        }
    };
    let opts = ExportOptions::default();
    let e = export::export_all_with(&recon, &out, &opts, &mut cancel_after(3)).unwrap_err();
    assert!(format!("{e:#}").contains("cancelled after"), "{e:#}");
    assert!(listing(t.path()).is_empty(), "{:?}", listing(t.path()));

    // Failing into an existing directory with overwrite keeps the old contents.
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("old.txt"), b"old").unwrap();
    let opts = ExportOptions {
        overwrite: true,
        ..Default::default()
    };
    assert!(export::export_all_with(&recon, &out, &opts, &mut cancel_after(3)).is_err());
    assert_eq!(listing(&out), vec!["old.txt"]);
    assert_eq!(listing(t.path()), vec!["results"]);

    // Bad predictions are refused before anything is written, naming the frame.
    let (mut recon, _) = scene(16);
    recon.frames[2].depth.pop();
    let out2 = t.path().join("r2");
    let e = export::export_all(&recon, &out2, &ExportOptions::default()).unwrap_err();
    let msg = format!("{e:#}");
    assert!(msg.contains("frame 2") && msg.contains("depth"), "{msg}");
    // A skewed K cannot become a camera.
    let mut k = [20.0f32, 0.0, 14.0, 0.0, 20.0, 14.0, 0.0, 0.0, 1.0];
    k[1] = 3.0;
    let e = Camera::from_vggt(&[0.0; 12], &k).unwrap_err();
    assert!(format!("{e:#}").contains("skew"), "{e:#}");
    let (mut recon, _) = scene(16);
    recon.frames[1].camera.extrinsic[0][0] = 2.0;
    let e = export::export_all(&recon, &out2, &ExportOptions::default()).unwrap_err();
    assert!(format!("{e:#}").contains("not a rotation"), "{e:#}");
    let e = export::export_all(
        &Reconstruction::new(vec![], vec![]),
        &out2,
        &ExportOptions::default(),
    )
    .unwrap_err();
    assert!(format!("{e:#}").contains("no frames"), "{e:#}");
    let (mut recon, _) = scene(16);
    recon.frames[0].world_points = None;
    recon.frames[0].world_points_conf = None;
    let e = export::export_all(
        &recon,
        &out2,
        &ExportOptions {
            point_source: PointSource::PointHead,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(format!("{e:#}").contains("no world_points"), "{e:#}");
    assert_eq!(listing(t.path()), vec!["results"]);
}

#[test]
fn library_percentile_matches_numpy_definition() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for n in [1usize, 2, 3, 10, 101] {
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
        for p in [0.0, 12.5, 50.0, 77.0, 100.0] {
            let mut w = v.clone();
            let got = export::points::percentile(&mut w, p).unwrap();
            let want = numpy_percentile(&v, p);
            assert!(
                (got - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "n {n} p {p}: {got} vs {want}"
            );
        }
    }
    assert!(export::points::percentile(&mut [], 50.0).is_none());
}

#[test]
fn synthetic_frames_export_a_consistent_plane() {
    let (frames, photos): (Vec<_>, Vec<_>) = (0..3)
        .map(|i| {
            let window = FrameWindow::from_resize((90, 60), (21, 14), (0, 0), (0, 0));
            davggt::pipeline::synthetic::synthetic_frame(
                i,
                format!("f{i}.png"),
                (90, 60),
                (21, 14),
                window,
                vec![],
            )
        })
        .collect();
    let recon = Reconstruction::new(frames, photos);
    for source in [PointSource::DepthUnprojection, PointSource::PointHead] {
        let opts = ExportOptions {
            point_source: source,
            ..Default::default()
        };
        let (_t, out, s) = export(&recon, &opts);
        assert!(s.points > 0);
        let ply = read_ply(&out.join("points.ply"));
        // Every frame's points lie on frame 0's plane z = 3.
        for p in &ply {
            assert!((p.xyz[2] - 3.0).abs() < 1e-5, "{:?}", p.xyz);
        }
    }
    assert_eq!(
        recon.frames[0].camera.extrinsic,
        [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0]
        ]
    );
}

#[test]
fn colmap_text_renames_names_with_spaces_and_the_binary_keeps_them() {
    let (mut recon, _) = scene(18);
    recon.photos[2].source = "photos/IMG 0002.jpg".into();
    // A name the renaming would produce is taken already.
    recon.photos[1].source = "photos/IMG_0002.jpg".into();
    let t = tmp();
    let out = t.path().join("r");
    let opts = ExportOptions {
        colmap_binary: true,
        ..Default::default()
    };
    let s = export::export_all(&recon, &out, &opts).unwrap();
    let text = read_colmap_text(&out.join("sparse/0"));
    assert_eq!(text.imgs[1].name, "IMG_0002.jpg");
    assert_eq!(text.imgs[2].name, "IMG_0002_2.jpg");
    assert_eq!(
        read_colmap_bin(&out.join("sparse/0")).imgs[2].name,
        "IMG 0002.jpg"
    );
    assert_eq!(
        json(&out.join("cameras.json"))["frames"][2]["source"],
        "photos/IMG 0002.jpg"
    );
    assert_eq!(s.notes.len(), 1, "{:?}", s.notes);
    assert!(s.notes[0].contains("IMG 0002.jpg") && s.notes[0].contains("IMG_0002_2.jpg"));
}

#[test]
fn frames_sharing_a_file_name_get_their_folders_in_colmap() {
    let (mut recon, _) = scene(19);
    recon.photos[0].source = "shoot/camA/view_0.png".into();
    recon.photos[1].source = "shoot/camB/view_0.png".into();
    recon.photos[2].source = "shoot/camB/other.png".into();
    recon.photos[3].source = "shoot/camB/other.png".into();
    let t = tmp();
    let out = t.path().join("r");
    let opts = ExportOptions {
        colmap_binary: true,
        ..Default::default()
    };
    export::export_all(&recon, &out, &opts).unwrap();
    for m in [
        read_colmap_text(&out.join("sparse/0")),
        read_colmap_bin(&out.join("sparse/0")),
    ] {
        let names: Vec<&str> = m.imgs.iter().map(|i| i.name.as_str()).collect();
        assert_eq!(
            &names[..4],
            [
                "camA/view_0.png",
                "camB/view_0.png",
                "camB/other.png",
                "camB/other_2.png"
            ]
        );
    }
}
