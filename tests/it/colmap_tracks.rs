//! Multi-view tracks in the COLMAP export, on scenes with exact geometry: frames of one plane seen
//! from cameras turning about it (`pipeline::synthetic::synthetic_frame`). Checked with the
//! independent readers of `common::readers` and the written cameras only, and, where Debian's
//! `colmap` is installed, by COLMAP's own model analyser and bundle adjuster.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use davggt::io::export::{self, ColmapTracks, ConfFilter, ExportOptions};
use davggt::scene::{FrameWindow, Reconstruction};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::common::in_ci;
use crate::common::readers::{CModel, read_colmap_bin, read_colmap_text, read_ply};

const FRAMES: usize = 6;
const ORIGINAL: (u32, u32) = (96, 72);
const MODEL: (u32, u32) = (48, 36);

/// Original-photo pixels per model pixel of the test frames.
const ORIGINAL_PER_MODEL: f64 = ORIGINAL.0 as f64 / MODEL.0 as f64;

/// `FRAMES` views of the plane z = 3, 0.1 rad apart, photos twice the model size, with colours
/// that vary over each photo.
pub(crate) fn plane_scene() -> Reconstruction {
    let (frames, photos): (Vec<_>, Vec<_>) = (0..FRAMES)
        .map(|i| {
            let window = FrameWindow::from_resize(ORIGINAL, MODEL, (0, 0), (0, 0));
            let colors = (0..MODEL.0 * MODEL.1)
                .map(|k| [(k % 251) as u8, (k / 7 % 256) as u8, (i * 40) as u8])
                .collect();
            davggt::pipeline::synthetic::synthetic_frame(
                i,
                format!("photos/view_{i}.png"),
                ORIGINAL,
                MODEL,
                window,
                colors,
            )
        })
        .unzip();
    Reconstruction::new(frames, photos)
}

fn export_to(recon: &Reconstruction, opts: &ExportOptions) -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("results");
    export::export_all(recon, &out, opts).unwrap();
    (t, out)
}

/// The text model of a results folder, checked to say what the binary one says.
fn text_equal_to_binary(out: &Path) -> CModel {
    let text = read_colmap_text(&out.join("sparse/0"));
    assert_eq!(
        text,
        read_colmap_bin(&out.join("sparse/0")),
        "text vs binary"
    );
    text
}

fn with_tracks(tracks: ColmapTracks) -> ExportOptions {
    ExportOptions {
        colmap_binary: true,
        colmap_tracks: tracks,
        ..Default::default()
    }
}

fn mean_track_length(m: &CModel) -> f64 {
    m.pts.iter().map(|p| p.track.len()).sum::<usize>() as f64 / m.pts.len() as f64
}

/// The reprojection of point `xyz` by image `img` with the written camera, in original pixels.
fn project(m: &CModel, img: u32, xyz: [f64; 3]) -> (f64, f64) {
    let im = &m.imgs[img as usize - 1];
    let cam = &m.cams[im.cam as usize - 1];
    let r = UnitQuaternion::from_quaternion(Quaternion::new(im.q[0], im.q[1], im.q[2], im.q[3]));
    let xc = r * Vector3::from(xyz) + Vector3::from(im.t);
    assert!(xc.z > 0.0, "point behind image {img}");
    (
        cam.params[0] * xc.x / xc.z + cam.params[2],
        cam.params[1] * xc.y / xc.z + cam.params[3],
    )
}

/// The model's bookkeeping: each track names distinct images, each (image, 2-D point) is in one
/// track and points back at it, and every 2-D point is in a track. Returns the worst and the mean
/// reprojection error of the observations, in original pixels, after checking each point's
/// `ERROR` against the mean of its own.
fn check_model(m: &CModel) -> (f64, f64) {
    let mut used = HashSet::new();
    let (mut worst, mut sum, mut count) = (0.0f64, 0.0, 0usize);
    for p in &m.pts {
        assert!(!p.track.is_empty());
        let images: HashSet<u32> = p.track.iter().map(|t| t.0).collect();
        assert_eq!(
            images.len(),
            p.track.len(),
            "point {} repeats an image",
            p.id
        );
        let mut own = 0.0;
        for &(img, idx) in &p.track {
            assert!(
                used.insert((img, idx)),
                "2-D point {img}/{idx} is in two tracks"
            );
            let (x, y, pid) = m.imgs[img as usize - 1].pts[idx as usize];
            assert_eq!(
                pid, p.id as i64,
                "2-D point {img}/{idx} names another point"
            );
            let (px, py) = project(m, img, p.xyz);
            let e = (px - x).hypot(py - y);
            worst = worst.max(e);
            own += e;
            sum += e;
            count += 1;
        }
        let own = own / p.track.len() as f64;
        assert!(own.is_finite());
        assert!(
            (p.err - own).abs() <= 1e-9 * (1.0 + own),
            "point {}: ERROR {} but its observations reproject at {own} on average",
            p.id,
            p.err
        );
    }
    let listed: usize = m.imgs.iter().map(|i| i.pts.len()).sum();
    assert_eq!(listed, used.len(), "a 2-D point is in no track");
    (worst, sum / count as f64)
}

#[test]
fn geometric_tracks_link_overlapping_views_and_reproject() {
    let recon = plane_scene();
    for filter in [ConfFilter::None, ConfFilter::Percentile(50.0)] {
        let opts = ExportOptions {
            conf_filter: filter,
            ..with_tracks(ColmapTracks::Geometric)
        };
        let (_t, out) = export_to(&recon, &opts);
        let text = text_equal_to_binary(&out);
        let (worst, mean) = check_model(&text);
        let mean_len = mean_track_length(&text);
        eprintln!(
            "{filter:?}: {} points, mean track length {mean_len:.3}, reprojection worst {worst:.3} px, mean {mean:.3} px",
            text.pts.len()
        );
        // The nearest pixel is within half a model pixel per axis of a projection; a track's
        // mean point sits among its members' points.
        assert!(
            worst <= 1.5 * ORIGINAL_PER_MODEL,
            "worst reprojection {worst} px"
        );
        assert!(
            mean <= 0.5 * ORIGINAL_PER_MODEL,
            "mean reprojection {mean} px"
        );
        assert!(mean_len > 2.0, "mean track length {mean_len}");
        // Every pair of neighbouring views (they overlap by far the most of their images) shares
        // tracks.
        for i in 1..FRAMES as u32 {
            let shared = text
                .pts
                .iter()
                .filter(|p| {
                    let imgs: Vec<u32> = p.track.iter().map(|t| t.0).collect();
                    imgs.contains(&i) && imgs.contains(&(i + 1))
                })
                .count();
            assert!(
                shared * 4 > text.imgs[i as usize].pts.len(),
                "images {i} and {} share {shared} tracks",
                i + 1
            );
        }
        // Without a cap every observation is an exported point, each in one track, and only
        // points seen twice or more are in the model (COLMAP's bundle adjuster needs that).
        let ply = read_ply(&out.join("points.ply"));
        let observations: usize = text.pts.iter().map(|p| p.track.len()).sum();
        assert!(observations <= ply.len() && observations * 10 > ply.len() * 9);
        assert!(text.pts.iter().all(|p| p.track.len() >= 2));
        assert!(text.pts.len() < ply.len());
    }
}

#[test]
fn geometric_tracks_with_a_point_cap_still_observe_left_out_pixels() {
    let recon = plane_scene();
    let opts = ExportOptions {
        max_points: Some(500),
        ..with_tracks(ColmapTracks::Geometric)
    };
    let (_t, out) = export_to(&recon, &opts);
    let text = read_colmap_text(&out.join("sparse/0"));
    assert_eq!(text, read_colmap_bin(&out.join("sparse/0")));
    let (worst, _) = check_model(&text);
    assert!(
        worst <= 1.5 * ORIGINAL_PER_MODEL,
        "worst reprojection {worst} px"
    );
    let ply = read_ply(&out.join("points.ply"));
    assert!(text.pts.len() <= ply.len());
    let mean_len = mean_track_length(&text);
    eprintln!(
        "cap 500: {} points, mean track length {mean_len:.3}",
        text.pts.len()
    );
    assert!(mean_len > 2.0, "mean track length {mean_len}");
}

#[test]
fn source_frame_option_observes_each_point_once() {
    let recon = plane_scene();
    let (_t, out) = export_to(&recon, &with_tracks(ColmapTracks::SourceFrame));
    let text = read_colmap_text(&out.join("sparse/0"));
    assert_eq!(text, read_colmap_bin(&out.join("sparse/0")));
    check_model(&text);
    assert_eq!(mean_track_length(&text), 1.0);
    assert_eq!(text.pts.len(), read_ply(&out.join("points.ply")).len());
}

#[test]
fn a_frame_whose_depth_disagrees_gets_no_links() {
    let mut recon = plane_scene();
    const WRONG: usize = 3;
    for d in &mut recon.frames[WRONG].depth {
        *d *= 1.1;
    }
    let (_t, out) = export_to(&recon, &with_tracks(ColmapTracks::Geometric));
    let text = read_colmap_text(&out.join("sparse/0"));
    check_model(&text);
    // Its points are confirmed by no other frame, so the model has none of them.
    let wrong_id = WRONG as u32 + 1;
    assert!(
        text.imgs[WRONG].pts.is_empty(),
        "the perturbed frame observes points"
    );
    assert!(
        text.pts
            .iter()
            .all(|p| p.track.iter().all(|t| t.0 != wrong_id)),
        "a track links the perturbed frame"
    );
    // The same export without the perturbation links that frame.
    let (_u, clean) = export_to(&plane_scene(), &with_tracks(ColmapTracks::Geometric));
    assert!(
        !read_colmap_text(&clean.join("sparse/0")).imgs[WRONG]
            .pts
            .is_empty()
    );
    // The others still link among themselves.
    let others: Vec<_> = text
        .pts
        .iter()
        .filter(|p| p.track.iter().all(|t| t.0 != wrong_id))
        .collect();
    let mean = others.iter().map(|p| p.track.len()).sum::<usize>() as f64 / others.len() as f64;
    assert!(
        mean > 1.5,
        "mean track length among the other frames {mean}"
    );
}

#[test]
fn geometric_export_is_deterministic() {
    let recon = plane_scene();
    let opts = with_tracks(ColmapTracks::Geometric);
    let (_a, a) = export_to(&recon, &opts);
    let (_b, b) = export_to(&recon, &opts);
    for f in ["images.txt", "points3D.txt", "images.bin", "points3D.bin"] {
        let p = Path::new("sparse/0").join(f);
        assert_eq!(
            std::fs::read(a.join(&p)).unwrap(),
            std::fs::read(b.join(&p)).unwrap(),
            "{f}"
        );
    }
}

/// Many frames take the bounded candidate search: still tracks, still consistent.
#[test]
fn many_frames_use_nearest_candidate_frames() {
    let n = export::tracks::MAX_CANDIDATE_FRAMES + 8;
    let (frames, photos): (Vec<_>, Vec<_>) = (0..n)
        .map(|i| {
            davggt::pipeline::synthetic::synthetic_frame(
                i % 12,
                format!("v{i}.png"),
                (16, 12),
                (16, 12),
                FrameWindow::IDENTITY,
                vec![],
            )
        })
        .unzip();
    let recon = Reconstruction::new(frames, photos);
    let candidates = export::tracks::candidate_frames(&recon);
    for (i, c) in candidates.iter().enumerate() {
        assert_eq!(c.len(), export::tracks::MAX_CANDIDATE_FRAMES);
        assert!(!c.contains(&i));
        // The same camera (frames i and i ± 12 are one view) is the nearest candidate.
        assert_eq!(c[0] % 12, i % 12, "frame {i}: candidates {c:?}");
    }
    let (_t, out) = export_to(&recon, &with_tracks(ColmapTracks::Geometric));
    let text = read_colmap_text(&out.join("sparse/0"));
    let (worst, _) = check_model(&text);
    assert!(worst <= 1.5, "worst reprojection {worst} px");
    assert!(mean_track_length(&text) > 2.0);
}

// ---------------------------------------------------------------------------------------------
// COLMAP itself
// ---------------------------------------------------------------------------------------------

/// `colmap` on PATH. Missing: a loud skip, or a failure under `CI=true`.
fn colmap() -> Option<PathBuf> {
    let found = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join("colmap"))
            .find(|p| p.is_file())
    });
    match found {
        Some(p) => Some(p),
        None if in_ci() => panic!("colmap is not on PATH (CI=true requires it)"),
        None => {
            eprintln!("SKIPPED: colmap not on PATH (Debian: apt-get install colmap)");
            None
        }
    }
}

/// `colmap args…`; panics with its output when it fails. Debian's COLMAP 3.8 runs these commands
/// with no display at all; `QT_QPA_PLATFORM=offscreen` only keeps a build that starts Qt anyway
/// from looking for one.
fn run_colmap(colmap: &Path, args: &[&str]) -> String {
    let out = Command::new(colmap)
        .args(args)
        .env("QT_QPA_PLATFORM", "offscreen")
        .output()
        .expect("running colmap");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "colmap {args:?} failed: {text}");
    text
}

/// The number after `label` in a COLMAP report (units such as `px` or `[px]` dropped).
fn report_value(report: &str, label: &str) -> f64 {
    report
        .lines()
        .find_map(|l| {
            let (_, v) = l.split_once(label)?;
            v.trim()
                .trim_end_matches("[px]")
                .trim_end_matches("px")
                .trim()
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no {label:?} in: {report}"))
}

/// The value of `model_analyzer`'s "Mean track length" line.
fn analysed_mean_track_length(report: &str) -> f64 {
    report_value(report, "Mean track length:")
}

#[test]
fn colmap_analyses_and_bundle_adjusts_the_exported_tracks() {
    let Some(colmap) = colmap() else {
        return;
    };
    let recon = plane_scene();
    for (name, binary) in [("text", false), ("binary", true)] {
        let opts = ExportOptions {
            colmap_text: !binary,
            colmap_binary: binary,
            ..Default::default()
        };
        let (t, out) = export_to(&recon, &opts);
        let sparse = out.join("sparse/0");
        let report = run_colmap(
            &colmap,
            &["model_analyzer", "--path", sparse.to_str().unwrap()],
        );
        let mean = analysed_mean_track_length(&report);
        eprintln!("{name} model, COLMAP's analysis:\n{report}");
        assert!(mean > 1.5, "COLMAP reads a mean track length of {mean}");
        let error = report_value(&report, "Mean reprojection error:");
        assert!(
            error < 0.5 * ORIGINAL_PER_MODEL,
            "COLMAP's reprojection error {error} px"
        );
        let adjusted = t.path().join("adjusted");
        std::fs::create_dir(&adjusted).unwrap();
        let ba = run_colmap(
            &colmap,
            &[
                "bundle_adjuster",
                "--input_path",
                sparse.to_str().unwrap(),
                "--output_path",
                adjusted.to_str().unwrap(),
            ],
        );
        let report = &ba[ba.find("Bundle adjustment report").unwrap_or(0)..];
        eprintln!("{name} model, bundle adjustment:\n{report}");
        // With exact geometry only the rounding of projections to pixel centres is left: COLMAP,
        // reading the cameras in its own conventions, must find the tracks consistent.
        let initial = report_value(report, "Initial cost :");
        assert!(
            initial < 0.5 * ORIGINAL_PER_MODEL,
            "COLMAP's initial cost {initial} px"
        );
        let after = run_colmap(
            &colmap,
            &["model_analyzer", "--path", adjusted.to_str().unwrap()],
        );
        assert!(analysed_mean_track_length(&after) > 1.5, "{after}");
    }
}

/// Track-head tracks become extra 3-D points: each at its query's unprojection in the frame it
/// was chosen in, observed at its sub-pixel positions (here the exact projections of that point,
/// plus one observation on padding-free ground outside every photo, which is dropped); a point
/// whose query fails the point selection, or that keeps one observation, is left out.
#[test]
fn head_tracks_become_points_observed_at_their_subpixel_positions() {
    let mut recon = plane_scene();
    // Every pixel with a positive depth passes the selection, but one made invalid.
    let opts = ExportOptions {
        conf_filter: ConfFilter::None,
        ..with_tracks(ColmapTracks::Geometric)
    };
    let w0 = recon.frames[0].width;
    recon.frames[0].depth[30 * w0 + 40] = -1.0;
    let base = {
        let (_t, out) = export_to(&recon, &opts);
        read_colmap_text(&out.join("sparse/0"))
    };
    // Queries of frame 0 at sub-pixel positions, followed into every frame by projection.
    let queries = [[10.3f32, 7.6], [20.5, 18.25], [33.9, 25.1]];
    let mut want_xyz = Vec::new();
    for q in queries {
        let f0 = &recon.frames[0];
        let (u, v) = (q[0].round() as usize, q[1].round() as usize);
        let d = f0.depth[v * f0.width + u] as f64;
        let x = f0.camera.unproject(q[0] as f64, q[1] as f64, d);
        want_xyz.push(x);
        let mut obs = vec![(0u32, q)];
        for (j, f) in recon.frames.iter().enumerate().skip(1) {
            if let Some((p, _)) = f.camera.project(x) {
                obs.push((j as u32, [p.x as f32, p.y as f32]));
            }
        }
        // Far outside every photo: not an observation.
        obs.push((FRAMES as u32 - 1, [-500.0, 3.0]));
        obs.dedup_by_key(|o| o.0);
        recon
            .point_tracks
            .push(davggt::scene::PointTrack { observations: obs });
    }
    // A query on the invalid pixel, one outside the model image, and a track seen once.
    recon.point_tracks.push(davggt::scene::PointTrack {
        observations: vec![(0, [40.2, 29.9]), (1, [40.0, 30.0])],
    });
    recon.point_tracks.push(davggt::scene::PointTrack {
        observations: vec![(0, [-7.0, 3.0]), (1, [4.0, 4.0])],
    });
    recon.point_tracks.push(davggt::scene::PointTrack {
        observations: vec![(0, [5.0, 5.0])],
    });
    let (_t, out) = export_to(&recon, &opts);
    let text = text_equal_to_binary(&out);
    let (_, _) = check_model(&text);
    assert_eq!(text.pts.len(), base.pts.len() + queries.len());
    for (p, x) in text.pts[base.pts.len()..].iter().zip(&want_xyz) {
        for k in 0..3 {
            assert!((p.xyz[k] - x[k]).abs() < 1e-9, "{:?} vs {x:?}", p.xyz);
        }
        // Every frame sees the plane point; the far-off observation was dropped.
        assert_eq!(p.track.len(), FRAMES, "{:?}", p.track);
        // Observed at the exact projections: what is left is the f32 rounding of positions.
        assert!(p.err < 1e-3, "ERROR {}", p.err);
    }
}
