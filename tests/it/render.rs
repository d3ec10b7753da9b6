//! `davggt render` and `preview.png`: synthetic results folders with known points and cameras,
//! drawn headless (lavapipe here), and checked pixel by pixel against projections computed here
//! from the camera matrices (`K [R|t] X`, integer pixel centres as `cameras.json` states).

use std::path::{Path, PathBuf};

use davggt::io::export::{PointCloud, ply};
use davggt::view::{
    Bounds, ColorMode, RenderOptions, SceneData, Style, ViewChoice, frame_color, render_image,
};
use glam::{DMat3, DVec2, DVec3};
use serde_json::json;

use crate::common::{self, davggt, json, tiny};

/// A test camera: camera-from-world rotation and translation, `K`, photo size.
#[derive(Clone, Copy)]
pub(crate) struct Cam {
    pub(crate) r: DMat3,
    pub(crate) t: DVec3,
    pub(crate) k: [[f64; 3]; 3],
    pub(crate) size: (u32, u32),
}

impl Cam {
    /// A camera at `centre` with rotation `r` (camera from world).
    pub(crate) fn at(
        centre: DVec3,
        r: DMat3,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        size: (u32, u32),
    ) -> Cam {
        Cam {
            r,
            t: -(r * centre),
            k: [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]],
            size,
        }
    }

    /// `K [R|t] X`, dehomogenised: integer pixel centres.
    pub(crate) fn project(&self, x: DVec3) -> DVec2 {
        let c = self.r * x + self.t;
        let k = self.k;
        DVec2::new(
            (k[0][0] * c.x + k[0][1] * c.y + k[0][2] * c.z) / c.z,
            (k[1][1] * c.y + k[1][2] * c.z) / c.z,
        )
    }

    /// The world point seen at pixel `p` at depth `d`.
    pub(crate) fn unproject(&self, p: DVec2, d: f64) -> DVec3 {
        let k = self.k;
        let y = (p.y - k[1][2]) / k[1][1];
        let x = (p.x - k[0][2] - k[0][1] * y) / k[0][0];
        self.r.transpose() * (DVec3::new(x * d, y * d, d) - self.t)
    }

    fn centre(&self) -> DVec3 {
        -(self.r.transpose() * self.t)
    }
}

/// A point: position, colour, confidence, frame.
pub(crate) type Pt = (DVec3, [u8; 3], f32, u32);

/// Writes `points.ply` with the library's PLY writer and a `cameras.json` holding the fields a
/// results folder has for each frame.
pub(crate) fn write_results(dir: &Path, points: &[Pt], cams: &[Cam]) {
    std::fs::create_dir_all(dir).unwrap();
    let pc = PointCloud {
        xyz: points.iter().map(|p| p.0.to_array()).collect(),
        rgb: points.iter().map(|p| p.1).collect(),
        conf: points.iter().map(|p| p.2).collect(),
        frame: points.iter().map(|p| p.3).collect(),
        pixel: vec![(0, 0); points.len()],
        threshold: None,
    };
    std::fs::write(dir.join("points.ply"), ply::ply_bytes(&pc, "test")).unwrap();
    let frames: Vec<_> = cams
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let r = c.r;
            json!({
                "index": i,
                "extrinsic": (0..3).map(|row| {
                    let rr = r.row(row);
                    vec![rr.x, rr.y, rr.z, c.t[row]]
                }).collect::<Vec<_>>(),
                "intrinsic_original": c.k,
                "original_size": {"width": c.size.0, "height": c.size.1},
            })
        })
        .collect();
    std::fs::write(
        dir.join("cameras.json"),
        serde_json::to_vec_pretty(&json!({"generator": "test", "frames": frames})).unwrap(),
    )
    .unwrap();
}

fn render(dir: &Path, opts: &RenderOptions) -> Option<image::RgbaImage> {
    let gpu = common::gpu()?;
    let scene = SceneData::open(dir).unwrap();
    Some(render_image(&gpu.device, &gpu.queue, &scene, opts).unwrap())
}

/// The pixels of colour `rgb` within `radius` of `at` (pixel indices).
fn pixels_of(img: &image::RgbaImage, at: DVec2, radius: i64, rgb: [u8; 3]) -> Vec<(i64, i64)> {
    let (cx, cy) = (at.x.round() as i64, at.y.round() as i64);
    let mut v = Vec::new();
    for y in cy - radius..=cy + radius {
        for x in cx - radius..=cx + radius {
            if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
                continue;
            }
            let p = img.get_pixel(x as u32, y as u32).0;
            if p[..3] == rgb {
                v.push((x, y));
            }
        }
    }
    v
}

fn centroid(px: &[(i64, i64)]) -> DVec2 {
    let n = px.len() as f64;
    DVec2::new(
        px.iter().map(|p| p.0 as f64).sum::<f64>() / n,
        px.iter().map(|p| p.1 as f64).sum::<f64>() / n,
    )
}

/// The camera looked through: turned off the world axes, off-centre principal point, unequal
/// focal lengths.
pub(crate) fn main_camera() -> Cam {
    let r = DMat3::from_axis_angle(DVec3::new(0.3, -1.0, 0.2).normalize(), 0.4);
    Cam::at(
        DVec3::new(0.5, -0.2, -1.0),
        r,
        150.0,
        140.0,
        79.3,
        61.7,
        (160, 120),
    )
}

/// A second camera behind the first (its frustum out of the first's view).
pub(crate) fn behind(c: &Cam) -> Cam {
    let forward = c.r.row(2);
    Cam {
        t: -(c.r * (c.centre() - 2.0 * forward)),
        ..*c
    }
}

/// A grid of isolated target pixels (a third of them on integer pixels, the rest between), each
/// at its own depth, with colours unlike the background and each other.
fn targets(cam: &Cam) -> Vec<(DVec2, f64, [u8; 3])> {
    let mut v = Vec::new();
    for j in 0..3 {
        for i in 0..5 {
            let n = (j * 5 + i) as f64;
            let frac = match (i + j) % 3 {
                0 => DVec2::ZERO,
                1 => DVec2::new(0.3, 0.7),
                _ => DVec2::new(0.75, 0.2),
            };
            let p = DVec2::new(14.0 + 30.0 * i as f64, 18.0 + 38.0 * j as f64) + frac;
            let rgb = [200 + i as u8 * 10, 40 + j as u8 * 60, 100 + i as u8 * 5];
            v.push((p, 3.0 + 0.35 * n, rgb));
        }
    }
    assert!(v.iter().all(|t| t.0.x < cam.size.0 as f64 - 4.0));
    v
}

#[test]
fn points_land_on_their_projected_pixels_through_camera_k() {
    let cam = main_camera();
    let t = tempfile::tempdir().unwrap();
    let tg = targets(&cam);
    let points: Vec<Pt> = tg
        .iter()
        .map(|&(p, d, rgb)| (cam.unproject(p, d), rgb, 1.0, 1))
        .collect();
    write_results(t.path(), &points, &[behind(&cam), cam]);
    for size in [3.0f32, 1.0] {
        let opts = RenderOptions {
            view: ViewChoice::Camera(1),
            point_size: size,
            ..Default::default()
        };
        let Some(img) = render(t.path(), &opts) else {
            return;
        };
        assert_eq!(img.dimensions(), cam.size, "the photo's size by default");
        for (&(p, _, rgb), pt) in tg.iter().zip(&points) {
            // Recomputed from the stored (f32) point, as the renderer sees it.
            let x = glam::Vec3::from_array(pt.0.as_vec3().to_array()).as_dvec3();
            let want = cam.project(x);
            assert!((want - p).length() < 1e-4, "{want} vs {p}");
            let px = pixels_of(&img, want, 4, rgb);
            if size == 1.0 {
                // The one pixel whose square [i − 0.5, i + 0.5) holds the projection.
                let own = ((want.x + 0.5).floor() as i64, (want.y + 0.5).floor() as i64);
                assert_eq!(px, vec![own], "point at {want}");
                continue;
            }
            assert_eq!(px.len(), 9, "a 3×3 square at {want}: {px:?}");
            let c = centroid(&px);
            if p.x.fract() == 0.0 && p.y.fract() == 0.0 {
                // A 3-pixel square around an integer pixel (the f32 point within 1e-4 of it) is
                // centred on it exactly: half a pixel off would shift the square by one.
                assert_eq!(c, p, "point at {want} drawn at {c}");
            } else {
                // Off the grid the square snaps to whole pixels, at most half a pixel away.
                assert!(
                    (c - want).abs().max_element() <= 0.5,
                    "point at {want} drawn at {c}"
                );
            }
        }
    }
}

/// The points of a frame drawn through another size keep their place on the photo.
#[test]
fn resized_camera_view_scales_the_photo() {
    let cam = main_camera();
    let t = tempfile::tempdir().unwrap();
    let tg = targets(&cam);
    let points: Vec<Pt> = tg
        .iter()
        .map(|&(p, d, rgb)| (cam.unproject(p, d), rgb, 1.0, 0))
        .collect();
    write_results(t.path(), &points, &[cam]);
    let opts = RenderOptions {
        view: ViewChoice::Camera(0),
        size: Some((480, 360)),
        point_size: 1.0,
        ..Default::default()
    };
    let Some(img) = render(t.path(), &opts) else {
        return;
    };
    assert_eq!(img.dimensions(), (480, 360));
    for &(p, _, rgb) in &tg {
        // Three times the size: pixel edges triple, so centre i maps to 3(i + 0.5) − 0.5 (an
        // integer for an integer i, never a pixel edge for these targets).
        let want = 3.0 * (p + 0.5) - 0.5;
        let own = ((want.x + 0.5).floor() as i64, (want.y + 0.5).floor() as i64);
        assert_eq!(pixels_of(&img, want, 4, rgb), vec![own], "point at {want}");
    }
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let ab = b - a;
    let s = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
    (a + s * ab - p).length()
}

#[test]
fn frustums_are_drawn_where_their_edges_project_in_an_orbit() {
    let t = tempfile::tempdir().unwrap();
    let c0 = main_camera();
    let r1 = DMat3::from_axis_angle(DVec3::Y, -0.6) * c0.r;
    let c1 = Cam::at(
        c0.centre() + DVec3::new(1.5, 0.1, 0.4),
        r1,
        120.0,
        120.0,
        63.5,
        47.5,
        (128, 96),
    );
    let cams = [c0, c1];
    write_results(t.path(), &[], &cams);
    let opts = RenderOptions {
        view: ViewChoice::Orbit {
            azimuth: 35.0,
            elevation: 25.0,
        },
        size: Some((320, 240)),
        ..Default::default()
    };
    let Some(img) = render(t.path(), &opts) else {
        return;
    };
    let scene = SceneData::open(t.path()).unwrap();
    let view = opts.camera(&scene).unwrap();
    let bounds = Bounds::of_scene(&scene);
    // With no points the scene is the two camera centres.
    let mid = 0.5 * (c0.centre() + c1.centre());
    assert!((bounds.centre - mid).length() < 1e-9);
    assert!((bounds.radius - 0.5 * (c1.centre() - c0.centre()).abs().length()).abs() < 1e-9);
    // The orbit looks at the centre: it projects to the picture's centre.
    let centre_px = view.project(bounds.centre).unwrap();
    assert!((centre_px - DVec2::new(159.5, 119.5)).length() < 1e-9);
    // Its viewing direction: 35° right of camera 0's, 25° down.
    let (right, down, fwd) = (c0.r.row(0), c0.r.row(1), c0.r.row(2));
    let (az, el) = (35f64.to_radians(), 25f64.to_radians());
    let dir = el.cos() * (az.cos() * fwd + az.sin() * right) + el.sin() * down;
    assert!((view.rotation.row(2) - dir).length() < 1e-12);

    let depth = davggt::view::style::frustum_depth(bounds.radius);
    let mut segments = Vec::new();
    for (f, c) in cams.iter().enumerate() {
        let (w, h) = (c.size.0 as f64, c.size.1 as f64);
        let corners = [
            (-0.5, -0.5),
            (w - 0.5, -0.5),
            (w - 0.5, h - 0.5),
            (-0.5, h - 0.5),
        ]
        .map(|(u, v)| c.unproject(DVec2::new(u, v), depth));
        let apex = c.centre();
        let mut edges: Vec<(DVec3, DVec3)> = corners.iter().map(|&k| (apex, k)).collect();
        edges.extend((0..4).map(|i| (corners[i], corners[(i + 1) % 4])));
        let rgb = frame_color(f);
        let apex_px = view.project(apex).unwrap();
        assert!(
            !pixels_of(&img, apex_px, 1, rgb).is_empty(),
            "frame {f}'s apex at {apex_px} is not lit"
        );
        for (a, b) in edges {
            let (pa, pb) = (view.project(a).unwrap(), view.project(b).unwrap());
            let m = 0.5 * (pa + pb);
            assert!(
                !pixels_of(&img, m, 1, rgb).is_empty(),
                "frame {f}: no line near the middle {m} of its edge {pa}–{pb}"
            );
            segments.push((pa, pb));
        }
    }
    // Nothing is drawn away from the edges.
    let mut lit = 0;
    for (x, y, p) in img.enumerate_pixels() {
        if p.0 == davggt::view::render::BACKGROUND {
            continue;
        }
        lit += 1;
        let q = DVec2::new(x as f64, y as f64);
        let d = segments
            .iter()
            .map(|&(a, b)| segment_distance(q, a, b))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d <= 1.0,
            "pixel ({x}, {y}) is lit {d:.2} px from every edge"
        );
    }
    assert!(lit > 100, "{lit} pixels lit");
}

/// numpy's `percentile` with linear interpolation, written out here.
pub(crate) fn numpy_percentile(values: &[f32], p: f64) -> f32 {
    let mut v = values.to_vec();
    v.sort_by(f32::total_cmp);
    let pos = p / 100.0 * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    (v[lo] as f64 + (pos - lo as f64) * (v[hi] as f64 - v[lo] as f64)) as f32
}

#[test]
fn confidence_filter_hides_exactly_the_points_below_the_percentile() {
    let cam = main_camera();
    let t = tempfile::tempdir().unwrap();
    let tg = targets(&cam);
    // Distinct confidences in a scrambled order.
    let confs: Vec<f32> = (0..tg.len())
        .map(|i| 1.0 + ((i * 7) % tg.len()) as f32 * 0.37)
        .collect();
    let points: Vec<Pt> = tg
        .iter()
        .zip(&confs)
        .map(|(&(p, d, rgb), &c)| (cam.unproject(p, d), rgb, c, 0))
        .collect();
    write_results(t.path(), &points, &[cam]);
    // 15 points: p = 50 falls on the 8th value exactly (kept), p = 33 between two.
    for p in [50.0, 33.0, 0.0, 100.0] {
        let opts = RenderOptions {
            view: ViewChoice::Camera(0),
            point_size: 3.0,
            style: Style {
                conf_percentile: Some(p),
                ..Default::default()
            },
            ..Default::default()
        };
        let Some(img) = render(t.path(), &opts) else {
            return;
        };
        let thr = numpy_percentile(&confs, p);
        let mut shown = 0;
        for (&(px, _, rgb), &c) in tg.iter().zip(&confs) {
            let drawn = !pixels_of(&img, px, 2, rgb).is_empty();
            assert_eq!(drawn, c >= thr, "p{p}: confidence {c} vs threshold {thr}");
            shown += usize::from(drawn);
        }
        let want = match p {
            50.0 => 8,
            0.0 => 15,
            100.0 => 1,
            _ => confs.iter().filter(|&&c| c >= thr).count(),
        };
        assert_eq!(shown, want, "p{p}");
    }

    // Coloured by confidence: the lowest viridis's first stop, the highest its last.
    let opts = RenderOptions {
        view: ViewChoice::Camera(0),
        point_size: 3.0,
        style: Style {
            color: ColorMode::Confidence,
            ..Default::default()
        },
        ..Default::default()
    };
    let img = render(t.path(), &opts).unwrap();
    let lowest = confs.iter().position(|&c| c == 1.0).unwrap();
    let highest = confs.iter().position(|&c| c == 1.0 + 14.0 * 0.37).unwrap();
    assert_eq!(pixels_of(&img, tg[lowest].0, 1, [68, 1, 84]).len(), 9);
    assert_eq!(pixels_of(&img, tg[highest].0, 1, [253, 231, 37]).len(), 9);
}

fn png(p: &Path) -> image::RgbaImage {
    image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_rgba8()
}

#[test]
fn cli_color_frame_gives_each_frame_its_colour() {
    if common::gpu().is_none() {
        return;
    }
    let cam = main_camera();
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("results");
    let tg = targets(&cam);
    let points: Vec<Pt> = tg
        .iter()
        .enumerate()
        .map(|(i, &(p, d, rgb))| (cam.unproject(p, d), rgb, 1.0, (i % 3) as u32))
        .collect();
    let cams = [cam, behind(&cam), behind(&behind(&cam))];
    write_results(&dir, &points, &cams);
    let out = t.path().join("frames.png");
    let o = davggt(&[
        "render",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--camera",
        "0",
        "--color",
        "frame",
        "--point-size",
        "3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = png(&out);
    assert_eq!(img.dimensions(), cam.size);
    let colours: Vec<[u8; 3]> = (0..3).map(frame_color).collect();
    for a in 0..3 {
        for b in a + 1..3 {
            let d: i32 = (0..3)
                .map(|k| (colours[a][k] as i32 - colours[b][k] as i32).abs())
                .sum();
            assert!(
                d > 60,
                "frames {a} and {b}: {:?} {:?}",
                colours[a],
                colours[b]
            );
        }
    }
    for (i, &(p, ..)) in tg.iter().enumerate() {
        assert_eq!(
            pixels_of(&img, p, 1, colours[i % 3]).len(),
            9,
            "point {i} of frame {}",
            i % 3
        );
    }
}

pub(crate) fn fails_naming(args: &[&str], names: &str) {
    let o = davggt(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
    assert!(
        err.contains(names),
        "{args:?}: {err:?} does not name {names}"
    );
}

#[test]
fn bad_results_folders_are_refused_naming_the_file() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("v.png");
    let o = out.to_str().unwrap();
    let missing = t.path().join("nothing");
    fails_naming(
        &["render", missing.to_str().unwrap(), "--out", o],
        "does not exist",
    );
    let empty = t.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    fails_naming(
        &["render", empty.to_str().unwrap(), "--out", o],
        &empty.join("points.ply").display().to_string(),
    );

    let cam = main_camera();
    let good = t.path().join("good");
    let pts: Vec<Pt> = targets(&cam)
        .iter()
        .map(|&(p, d, rgb)| (cam.unproject(p, d), rgb, 1.0, 0))
        .collect();
    write_results(&good, &pts, &[cam]);
    let ply = std::fs::read(good.join("points.ply")).unwrap();
    let cams = std::fs::read(good.join("cameras.json")).unwrap();
    let variant = |name: &str, ply: &[u8], cams: &[u8]| -> PathBuf {
        let d = t.path().join(name);
        std::fs::create_dir(&d).unwrap();
        std::fs::write(d.join("points.ply"), ply).unwrap();
        std::fs::write(d.join("cameras.json"), cams).unwrap();
        d
    };
    let truncated = variant("truncated", &ply[..ply.len() - 5], &cams);
    let path = truncated.join("points.ply").display().to_string();
    fails_naming(&["render", truncated.to_str().unwrap(), "--out", o], &path);
    fails_naming(
        &["render", truncated.to_str().unwrap(), "--out", o],
        "truncated",
    );
    let bad_json = variant("bad_json", &ply, &cams[..cams.len() / 2]);
    fails_naming(
        &["render", bad_json.to_str().unwrap(), "--out", o],
        &bad_json.join("cameras.json").display().to_string(),
    );
    let no_ply = variant("no_ply", b"not a ply\n", &cams);
    fails_naming(
        &["render", no_ply.to_str().unwrap(), "--out", o],
        "is not a PLY file",
    );
    let g = good.to_str().unwrap();
    fails_naming(
        &["render", g, "--out", o, "--camera", "3"],
        "camera 3 does not exist",
    );
    // A malformed flag is a usage error: clap's exit code 2.
    let o2 = davggt(&["render", g, "--out", o, "--orbit", "12"]);
    assert_eq!(o2.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o2.stderr).contains("is not AZ,EL"));
    assert!(!out.exists(), "nothing is written on an error");
}

/// `reconstruct` with the tiny model writes `preview.png` and names it in `summary.json`;
/// `davggt render` draws the folder at the size asked for, or the photo's through a camera.
#[test]
fn reconstruct_writes_a_preview_and_render_draws_its_folder() {
    let Some((cfg, w)) = tiny() else {
        return;
    };
    if common::gpu().is_none() {
        return;
    }
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("r");
    let samples = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample");
    let o = davggt(&[
        "reconstruct",
        samples.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--weights",
        w.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--size",
        "56",
        "--no-progress",
        "--device",
        "cpu",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["preview"], "preview.png", "{summary}");
    let preview = png(&out.join("preview.png"));
    assert_eq!(preview.dimensions(), (640, 480));
    let lit = preview
        .pixels()
        .filter(|p| p.0 != davggt::view::render::BACKGROUND)
        .count();
    assert!(lit > 1000, "the preview shows {lit} pixels");

    let view = t.path().join("view.png");
    let r = out.to_str().unwrap();
    let v = view.to_str().unwrap();
    let ok = |args: &[&str]| {
        let o = davggt(args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    ok(&[
        "render", r, "--out", v, "--width", "200", "--height", "150", "--orbit", "-40,10",
    ]);
    assert_eq!(png(&view).dimensions(), (200, 150));
    ok(&["render", r, "--out", v, "--camera", "2", "--color", "frame"]);
    let f2 = &json(&out.join("cameras.json"))["frames"][2]["original_size"];
    assert_eq!(
        png(&view).dimensions(),
        (
            f2["width"].as_u64().unwrap() as u32,
            f2["height"].as_u64().unwrap() as u32
        )
    );
}

/// Without a GPU adapter the run still succeeds: `preview` is null and a note says why.
#[test]
fn reconstruct_without_an_adapter_notes_the_missing_preview() {
    let Some((cfg, w)) = tiny() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("r");
    let samples = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample");
    let o = common::davggt_cmd()
        // No adapter has this name: as on a machine with none.
        .env("DAVGGT_ADAPTER", "no-such-adapter")
        .arg("reconstruct")
        .arg(&samples)
        .arg("--config")
        .arg(cfg)
        .arg("--weights")
        .arg(w)
        .arg("--out")
        .arg(&out)
        .args(["--size", "56", "--no-progress", "--device", "cpu"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!out.join("preview.png").exists());
    let summary = json(&out.join("summary.json"));
    assert!(summary["preview"].is_null(), "{summary}");
    let notes = summary["notes"].as_array().unwrap();
    assert!(
        notes.iter().any(|n| n
            .as_str()
            .unwrap()
            .starts_with("preview.png was not drawn: no GPU adapter")),
        "{notes:?}"
    );
    assert!(err.contains("note: preview.png was not drawn"), "{err}");
}
