//! COLMAP sparse model `sparse/0/{cameras,images,points3D}.{txt,bin}`.
//!
//! One PINHOLE camera per frame (`CAMERA_ID = IMAGE_ID = frame + 1`), at the **original** photo size,
//! its intrinsics carried through the frame's window and moved to COLMAP's pixel convention (centre
//! of the top-left pixel at (0.5, 0.5)). Poses are camera-from-world, quaternion `QW QX QY QZ`
//! (Hamilton, w first, w ≥ 0) and `TX TY TZ`.
//!
//! Observations ([`ColmapTracks`]): by default each 3-D point is a multi-view track
//! ([`super::tracks`]): the exported point it was started from and the pixels of the other frames
//! whose predicted depth agrees with it, so that `colmap bundle_adjuster` has observations tying
//! the views together. Its position is the confidence-weighted mean of the track's exported
//! points, its colour their pixels' mean, and its `ERROR` the mean reprojection error of its
//! observations in original-photo pixels. A point no other frame confirms is left out of the
//! model, as COLMAP's bundle adjuster refuses tracks of one observation; the PLY and GLB keep it,
//! and `points3D` then holds fewer points than `points.ply`. An observation is the original-photo position of its
//! model pixel's centre; every 2-D point of an image belongs to exactly one 3-D point. With
//! [`ColmapTracks::SourceFrame`] each exported point is observed once, by the frame it was
//! unprojected from, and its `ERROR` is that observation's reprojection error (0 up to rounding
//! for depth points, the disagreement between point head and camera for point-head points).
//! Point and 2-D point order follow the exported points' order, so the same input gives the same
//! bytes.

use std::collections::HashSet;
use std::fmt::Write as _;

use anyhow::{Result, bail};
use glam::{DVec2, DVec3};

use super::points::{PointCloud, PointSelection};
use super::tracks::{Observation, Track};
use crate::geometry::camera;
use crate::scene::{FramePrediction, FrameRead, Photo, Reconstruction};

pub const PINHOLE_MODEL_ID: i32 = 1;

#[derive(Clone, Debug, PartialEq)]
pub struct ColmapCamera {
    pub id: u32,
    pub width: u64,
    pub height: u64,
    /// PINHOLE: `fx, fy, cx, cy`.
    pub params: [f64; 4],
}

#[derive(Clone, Debug, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    /// `[qw, qx, qy, qz]`.
    pub qvec: [f64; 4],
    pub tvec: [f64; 3],
    pub camera_id: u32,
    pub name: String,
    /// `(x, y, point3D_id)`; `-1` when unmatched.
    pub points2d: Vec<(f64, f64, i64)>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ColmapPoint {
    pub id: u64,
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
    pub error: f64,
    /// `(image_id, point2D_idx)`.
    pub track: Vec<(u32, u32)>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct ColmapModel {
    pub cameras: Vec<ColmapCamera>,
    pub images: Vec<ColmapImage>,
    pub points: Vec<ColmapPoint>,
}

/// COLMAP's image name: the source's file name (images are looked up under one image folder).
pub fn image_name(source: &str) -> String {
    std::path::Path::new(source)
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| source.to_string())
}

/// One unique COLMAP image name per source: its file name, or, where file names clash (the same
/// name in two folders), its path below the sources' common folder, as COLMAP accepts under one
/// image path (`camA/view_0.png`). Sources given twice get `_2`, `_3`… before the extension.
pub fn image_names(sources: &[&str]) -> Vec<String> {
    let base: Vec<String> = sources.iter().map(|s| image_name(s)).collect();
    let mut count = std::collections::HashMap::new();
    for b in &base {
        *count.entry(b.as_str()).or_insert(0usize) += 1;
    }
    let parts: Vec<Vec<String>> = sources
        .iter()
        .map(|s| {
            std::path::Path::new(s)
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect()
        })
        .collect();
    // Folders every source shares (the file name itself never counts).
    let common = (0..)
        .take_while(|&k| parts.iter().all(|p| p.len() > k + 1 && p[k] == parts[0][k]))
        .count();
    let names: Vec<String> = base
        .iter()
        .zip(&parts)
        .map(|(b, p)| {
            if count[b.as_str()] > 1 {
                p[common..].join("/")
            } else {
                b.clone()
            }
        })
        .collect();
    unique(names)
}

/// `names` with later repeats renamed `stem_2.ext`, `stem_3.ext`…, skipping names in use.
fn unique(names: Vec<String>) -> Vec<String> {
    let mut used: HashSet<String> = HashSet::new();
    let taken: HashSet<String> = names.iter().cloned().collect();
    names
        .into_iter()
        .map(|n| {
            if used.insert(n.clone()) {
                return n;
            }
            let (stem, ext) = match n.rfind('.') {
                Some(i) if i > 0 && !n[i..].contains('/') => (&n[..i], &n[i..]),
                _ => (n.as_str(), ""),
            };
            let mut k = 2;
            loop {
                let c = format!("{stem}_{k}{ext}");
                if !taken.contains(&c) && used.insert(c.clone()) {
                    return c;
                }
                k += 1;
            }
        })
        .collect()
}

/// Names `images.txt` can hold: COLMAP's text readers (C++ and `read_write_model.py`) split its
/// lines on whitespace, so each whitespace character becomes `_` (and a clash that makes gets a
/// suffix). The binary model keeps the names as they are.
pub fn text_names(m: &ColmapModel) -> Vec<String> {
    unique(
        m.images
            .iter()
            .map(|i| i.name.replace(char::is_whitespace, "_"))
            .collect(),
    )
}

/// What the text model names differently from the binary one, for the user to read.
pub fn text_name_notes(m: &ColmapModel) -> Vec<String> {
    m.images
        .iter()
        .zip(text_names(m))
        .filter(|(i, t)| i.name != *t)
        .map(|(i, t)| {
            format!(
                "COLMAP's text model names {:?} as {t:?} (its format splits names on whitespace); images.bin and cameras.json keep the original",
                i.name
            )
        })
        .collect()
}

/// What the model's images observe.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ColmapTracks {
    /// Each point observed by every frame whose predicted depth agrees with it
    /// ([`super::tracks`]): what `colmap bundle_adjuster` needs.
    #[default]
    Geometric,
    /// Each point observed once, by the frame it was unprojected from.
    SourceFrame,
    /// No observations: empty 2-D point lines and empty tracks.
    Omitted,
}

/// The model's cameras and images (without observations), one per frame, and each frame's
/// intrinsics at the original photo size in COLMAP's pixel convention.
pub fn frame_model<F: FrameRead>(
    recon: &Reconstruction<F>,
) -> Result<(ColmapModel, Vec<camera::Intrinsics>)> {
    let mut model = ColmapModel::default();
    let mut intr = Vec::new();
    let sources: Vec<&str> = recon.photos.iter().map(|p| p.source.as_str()).collect();
    let names = image_names(&sources);
    let n = recon.frames.frame_count();
    for (i, (photo, name)) in recon.photos.iter().zip(names).enumerate().take(n) {
        let f = recon.frames.read_frame(i)?;
        if name.is_empty() || name.contains(['\n', '\r', '\0']) {
            bail!(
                "frame {i}: source {:?} cannot be a COLMAP image name",
                photo.source
            );
        }
        let k = photo
            .window
            .intrinsics_to_original(&f.camera.intrinsics)
            .to_edge_convention();
        intr.push(k);
        let id = i as u32 + 1;
        model.cameras.push(ColmapCamera {
            id,
            width: photo.original_size.0 as u64,
            height: photo.original_size.1 as u64,
            params: [k.fx, k.fy, k.cx, k.cy],
        });
        model.images.push(ColmapImage {
            id,
            qvec: camera::rotation_to_quat_wxyz(camera::rotation(&f.camera.extrinsic)),
            tvec: camera::translation(&f.camera.extrinsic).to_array(),
            camera_id: id,
            name,
            points2d: Vec::new(),
        });
    }
    Ok((model, intr))
}

/// Whether the model can be written one frame at a time ([`frame_observations`]): when every
/// point is observed by its own frame only (or by none) and the track head added no tracks.
pub fn streams<F>(recon: &Reconstruction<F>, tracks: ColmapTracks) -> bool {
    tracks != ColmapTracks::Geometric && recon.point_tracks.is_empty()
}

/// One frame's part of a model that [`streams`]: its image's 2-D points and its 3-D points.
pub struct FrameShare {
    pub frame: usize,
    pub points2d: Vec<(f64, f64, i64)>,
    pub points: Vec<ColmapPoint>,
}

/// Frame `fi`'s share of a model that [`streams`]: its image's 2-D points and its 3-D points,
/// from its exported points `pc` (ids from `first_id` on), exactly as [`build_model`] makes them.
pub fn frame_observations(
    image: &ColmapImage,
    intr: &camera::Intrinsics,
    f: &FramePrediction,
    photo: &Photo,
    pc: &PointCloud,
    first_id: u64,
    tracks: ColmapTracks,
) -> (Vec<(f64, f64, i64)>, Vec<ColmapPoint>) {
    let mut points2d = Vec::new();
    let mut points = Vec::with_capacity(pc.len());
    for j in 0..pc.len() {
        let id = first_id + j as u64;
        let (u, v) = pc.pixel[j];
        let at = photo
            .window
            .model_to_original(DVec2::new(u as f64 + 0.5, v as f64 + 0.5));
        let xyz = DVec3::from_array(pc.xyz[j]);
        let error = match camera::project(intr, &f.camera.extrinsic, xyz) {
            Some((px, _)) => (px - at).length(),
            None => f64::INFINITY,
        };
        let mut track = Vec::new();
        if tracks != ColmapTracks::Omitted {
            track.push((image.id, points2d.len() as u32));
            points2d.push((at.x, at.y, id as i64));
        }
        points.push(ColmapPoint {
            id,
            xyz: xyz.to_array(),
            rgb: pc.rgb[j],
            error: if error.is_finite() { error } else { -1.0 },
            track,
        });
    }
    (points2d, points)
}

/// Builds the model from the points `pc` that `sel` selected.
pub fn build_model(
    recon: &Reconstruction,
    pc: &PointCloud,
    sel: &PointSelection,
    tracks: ColmapTracks,
) -> Result<ColmapModel> {
    let (mut model, intr) = frame_model(recon)?;
    let point_tracks: Vec<Track> = match tracks {
        // COLMAP's bundle adjuster aborts on a point with fewer than two observations, so a
        // point no other frame confirms stays out of this model (the PLY and GLB keep it).
        ColmapTracks::Geometric => super::tracks::geometric_tracks(recon, pc, sel)
            .into_iter()
            .filter(|t| t.observations.len() >= 2)
            .collect(),
        ColmapTracks::SourceFrame | ColmapTracks::Omitted => (0..pc.len() as u32)
            .map(|p| Track {
                observations: vec![Observation {
                    frame: pc.frame[p as usize],
                    pixel: pc.pixel[p as usize],
                    point: Some(p),
                }],
            })
            .collect(),
    };
    for (k, t) in point_tracks.iter().enumerate() {
        let id = k as u64 + 1;
        let xyz = track_xyz(pc, t);
        // Edge-convention original coordinates of each model pixel's centre = COLMAP's.
        let obs: Vec<DVec2> = t
            .observations
            .iter()
            .map(|o| {
                recon.photos[o.frame as usize]
                    .window
                    .model_to_original(DVec2::new(o.pixel.0 as f64 + 0.5, o.pixel.1 as f64 + 0.5))
            })
            .collect();
        let error = t
            .observations
            .iter()
            .zip(&obs)
            .map(|(o, at)| {
                let fi = o.frame as usize;
                match camera::project(&intr[fi], &recon.frames[fi].camera.extrinsic, xyz) {
                    Some((px, _)) => (px - *at).length(),
                    None => f64::INFINITY,
                }
            })
            .sum::<f64>()
            / obs.len() as f64;
        let mut track = Vec::new();
        if tracks != ColmapTracks::Omitted {
            for (o, at) in t.observations.iter().zip(&obs) {
                let img = &mut model.images[o.frame as usize];
                track.push((img.id, img.points2d.len() as u32));
                img.points2d.push((at.x, at.y, id as i64));
            }
        }
        model.points.push(ColmapPoint {
            id,
            xyz: xyz.to_array(),
            rgb: track_rgb(recon, t),
            // COLMAP parses the error as a double; keep it finite for readers that do not.
            error: if error.is_finite() { error } else { -1.0 },
            track,
        });
    }
    if tracks != ColmapTracks::Omitted {
        add_head_tracks(&mut model, recon, pc, sel, &intr);
    }
    Ok(model)
}

/// The track head's point tracks as more 3-D points, after the others: each at its query's
/// unprojection (the query pixel's own position at the nearest pixel's depth) in the frame it was
/// chosen in, which must pass the point selection there; observed at the head's sub-pixel
/// positions that fall on the photos (not on padding). Points left with fewer than two
/// observations are skipped, as for the geometric tracks.
fn add_head_tracks(
    model: &mut ColmapModel,
    recon: &Reconstruction,
    pc: &PointCloud,
    sel: &PointSelection,
    intr: &[camera::Intrinsics],
) {
    for t in &recon.point_tracks {
        let Some(&(rf, [qx, qy])) = t.observations.first() else {
            continue;
        };
        let ri = rf as usize;
        let Some(f) = recon.frames.get(ri) else {
            continue;
        };
        let (u, v) = (qx.round(), qy.round());
        if u < 0.0 || v < 0.0 || u >= f.width as f32 || v >= f.height as f32 {
            continue;
        }
        let (u, v) = (u as u32, v as u32);
        if !super::points::passes_selection(recon, sel, pc.threshold, ri, u, v) {
            continue;
        }
        let d = f.depth[v as usize * f.width + u as usize] as f64;
        let xyz = f.camera.unproject(qx as f64, qy as f64, d);
        let on_photo: Vec<(usize, DVec2)> = t
            .observations
            .iter()
            .filter_map(|&(fi, [x, y])| {
                let photo = recon.photos.get(fi as usize)?;
                let at = photo
                    .window
                    .model_to_original(DVec2::new(x as f64 + 0.5, y as f64 + 0.5));
                let (w, h) = (photo.original_size.0 as f64, photo.original_size.1 as f64);
                (at.x >= 0.0 && at.y >= 0.0 && at.x <= w && at.y <= h).then_some((fi as usize, at))
            })
            .collect();
        if on_photo.len() < 2 || on_photo[0].0 != ri {
            continue;
        }
        let error = on_photo
            .iter()
            .map(|(fi, at)| {
                match camera::project(&intr[*fi], &recon.frames[*fi].camera.extrinsic, xyz) {
                    Some((px, _)) => (px - *at).length(),
                    None => f64::INFINITY,
                }
            })
            .sum::<f64>()
            / on_photo.len() as f64;
        let id = model.points.len() as u64 + 1;
        let mut track = Vec::with_capacity(on_photo.len());
        for (fi, at) in &on_photo {
            let img = &mut model.images[*fi];
            track.push((img.id, img.points2d.len() as u32));
            img.points2d.push((at.x, at.y, id as i64));
        }
        model.points.push(ColmapPoint {
            id,
            xyz: xyz.to_array(),
            rgb: recon.photos[ri].colors[v as usize * f.width + u as usize],
            error: if error.is_finite() { error } else { -1.0 },
            track,
        });
    }
}

/// The confidence-weighted mean of the track's exported points: with depths that disagree by up
/// to the link threshold, the mean is nearer the surface than any one of them, a better start for
/// bundle adjustment. A lone point keeps its position exactly.
fn track_xyz(pc: &PointCloud, t: &Track) -> DVec3 {
    let members: Vec<usize> = t
        .observations
        .iter()
        .filter_map(|o| o.point.map(|p| p as usize))
        .collect();
    if let [p] = members[..] {
        return DVec3::from_array(pc.xyz[p]);
    }
    let (mut sum, mut weight) = (DVec3::ZERO, 0.0);
    for p in members {
        let w = pc.conf[p] as f64;
        sum += w * DVec3::from_array(pc.xyz[p]);
        weight += w;
    }
    sum / weight
}

/// The mean colour of the track's pixels, rounded.
fn track_rgb(recon: &Reconstruction, t: &Track) -> [u8; 3] {
    let mut sum = [0u32; 3];
    for o in &t.observations {
        let f = &recon.frames[o.frame as usize];
        let c = recon.photos[o.frame as usize].colors
            [o.pixel.1 as usize * f.width + o.pixel.0 as usize];
        for k in 0..3 {
            sum[k] += c[k] as u32;
        }
    }
    let n = t.observations.len() as u32;
    sum.map(|s| ((s + n / 2) / n) as u8)
}

pub fn cameras_txt(m: &ColmapModel) -> String {
    let mut s = String::from(
        "# Camera list with one line of data per camera:\n\
         #   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
    );
    let _ = writeln!(s, "# Number of cameras: {}", m.cameras.len());
    for c in &m.cameras {
        let [fx, fy, cx, cy] = c.params;
        let _ = writeln!(
            s,
            "{} PINHOLE {} {} {fx} {fy} {cx} {cy}",
            c.id, c.width, c.height
        );
    }
    s
}

/// Mean of `total` over `count`, 0 when there are none (the text headers' means).
fn mean_of(total: usize, count: usize) -> f64 {
    if count == 0 {
        0.0
    } else {
        total as f64 / count as f64
    }
}

/// The comment lines `images.txt` starts with.
pub fn images_txt_header(images: usize, points2d: usize) -> String {
    let mut s = String::from(
        "# Image list with two lines of data per image:\n\
         #   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
         #   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    let _ = writeln!(
        s,
        "# Number of images: {}, mean observations per image: {}",
        images,
        mean_of(points2d, images)
    );
    s
}

/// One image's two lines of `images.txt`, named `name` (see [`text_names`]).
pub fn image_txt(im: &ColmapImage, name: &str, points2d: &[(f64, f64, i64)], s: &mut String) {
    let [qw, qx, qy, qz] = im.qvec;
    let [tx, ty, tz] = im.tvec;
    let _ = writeln!(
        s,
        "{} {qw} {qx} {qy} {qz} {tx} {ty} {tz} {} {name}",
        im.id, im.camera_id
    );
    let line: Vec<String> = points2d
        .iter()
        .map(|(x, y, id)| format!("{x} {y} {id}"))
        .collect();
    s.push_str(&line.join(" "));
    s.push('\n');
}

pub fn images_txt(m: &ColmapModel) -> String {
    let total = m.images.iter().map(|i| i.points2d.len()).sum::<usize>();
    let mut s = images_txt_header(m.images.len(), total);
    for (im, name) in m.images.iter().zip(text_names(m)) {
        image_txt(im, &name, &im.points2d, &mut s);
    }
    s
}

/// The comment lines `points3D.txt` starts with.
pub fn points3d_txt_header(points: usize, track_elements: usize) -> String {
    let mut s = String::from(
        "# 3D point list with one line of data per point:\n\
         #   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
    );
    let _ = writeln!(
        s,
        "# Number of points: {}, mean track length: {}",
        points,
        mean_of(track_elements, points)
    );
    s
}

/// One point's line of `points3D.txt`.
pub fn point_txt(p: &ColmapPoint, s: &mut String) {
    let [x, y, z] = p.xyz;
    let [r, g, b] = p.rgb;
    let _ = write!(s, "{} {x} {y} {z} {r} {g} {b} {}", p.id, p.error);
    for (img, idx) in &p.track {
        let _ = write!(s, " {img} {idx}");
    }
    s.push('\n');
}

pub fn points3d_txt(m: &ColmapModel) -> String {
    let total = m.points.iter().map(|p| p.track.len()).sum::<usize>();
    let mut s = points3d_txt_header(m.points.len(), total);
    for p in &m.points {
        point_txt(p, &mut s);
    }
    s
}

/// `cameras.bin`: u64 count; per camera i32 id, i32 model, u64 width, u64 height, f64 params.
pub fn cameras_bin(m: &ColmapModel) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&(m.cameras.len() as u64).to_le_bytes());
    for c in &m.cameras {
        b.extend_from_slice(&(c.id as i32).to_le_bytes());
        b.extend_from_slice(&PINHOLE_MODEL_ID.to_le_bytes());
        b.extend_from_slice(&c.width.to_le_bytes());
        b.extend_from_slice(&c.height.to_le_bytes());
        for p in c.params {
            b.extend_from_slice(&p.to_le_bytes());
        }
    }
    b
}

/// One image of `images.bin`: i32 id, f64 q[4], f64 t[3], i32 camera id, name + NUL, u64 point
/// count, then per point f64 x, f64 y, i64 point3D id.
pub fn image_bin(im: &ColmapImage, points2d: &[(f64, f64, i64)], b: &mut Vec<u8>) {
    b.extend_from_slice(&(im.id as i32).to_le_bytes());
    for q in im.qvec {
        b.extend_from_slice(&q.to_le_bytes());
    }
    for t in im.tvec {
        b.extend_from_slice(&t.to_le_bytes());
    }
    b.extend_from_slice(&(im.camera_id as i32).to_le_bytes());
    b.extend_from_slice(im.name.as_bytes());
    b.push(0);
    b.extend_from_slice(&(points2d.len() as u64).to_le_bytes());
    for (x, y, id) in points2d {
        b.extend_from_slice(&x.to_le_bytes());
        b.extend_from_slice(&y.to_le_bytes());
        b.extend_from_slice(&id.to_le_bytes());
    }
}

/// `images.bin`: u64 count, then each image ([`image_bin`]).
pub fn images_bin(m: &ColmapModel) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&(m.images.len() as u64).to_le_bytes());
    for im in &m.images {
        image_bin(im, &im.points2d, &mut b);
    }
    b
}

/// One point of `points3D.bin`: u64 id, f64 xyz, u8 rgb, f64 error, u64 track length, then per
/// element i32 image id, i32 point2D index.
pub fn point_bin(p: &ColmapPoint, b: &mut Vec<u8>) {
    b.extend_from_slice(&p.id.to_le_bytes());
    for x in p.xyz {
        b.extend_from_slice(&x.to_le_bytes());
    }
    b.extend_from_slice(&p.rgb);
    b.extend_from_slice(&p.error.to_le_bytes());
    b.extend_from_slice(&(p.track.len() as u64).to_le_bytes());
    for (img, idx) in &p.track {
        b.extend_from_slice(&(*img as i32).to_le_bytes());
        b.extend_from_slice(&(*idx as i32).to_le_bytes());
    }
}

/// `points3D.bin`: u64 count, then each point ([`point_bin`]).
pub fn points3d_bin(m: &ColmapModel) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&(m.points.len() as u64).to_le_bytes());
    for p in &m.points {
        point_bin(p, &mut b);
    }
    b
}
