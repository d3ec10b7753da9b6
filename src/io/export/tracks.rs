//! Multi-view tracks from the predicted geometry alone: which pixels of other frames see the same
//! surface point as an exported point, so that COLMAP's bundle adjuster has observations tying
//! the views together.
//!
//! Tracks are stars around a reference point. The exported points are taken in decreasing
//! confidence (ties: selection order); a point not yet in a track becomes the reference of a new
//! one. Its world point is projected into each candidate frame; the nearest pixel there joins the
//! track when
//! - the projection is in front of the camera and that pixel is inside the model image,
//! - the pixel passes the export's point selection (on the photo, valid, confident),
//! - the frame's own depth there agrees with the projected depth within
//!   [`MAX_RELATIVE_DEPTH_DISAGREEMENT`] (an occluded or wrongly predicted surface does not), and
//! - the pixel is in no track yet (COLMAP lets a 2-D point belong to one 3-D point only).
//!
//! Every member is a direct match of the reference, so errors cannot accumulate along a chain of
//! links (as they would merging pairwise links by union–find), and a track holds at most one pixel
//! per frame by construction. Each exported point ends in exactly one track, possibly alone.
//!
//! Cost: O(points × candidate frames), with a dense per-frame table from pixel to point (the same
//! size as a depth map, which the reconstruction already holds). With more than
//! [`MAX_CANDIDATE_FRAMES`] + 1 frames, a frame's candidates are the [`MAX_CANDIDATE_FRAMES`]
//! frames with the nearest cameras (position and viewing direction, see [`candidate_frames`]).

use glam::DVec3;

use super::points::{PointCloud, PointSelection, passes_selection};
use crate::scene::Reconstruction;

/// Largest `|z_j(X) − depth_j(q)| / depth_j(q)` for a link. It must cover the depth change across
/// half a pixel (the nearest pixel q is compared, not the exact projection: on a surface at 60°
/// to the view at 518 px and a 60° field of view that is about 0.2%) and the disagreement of
/// VGGT's per-frame depths about one surface (around 1% where it is confident), yet stay well
/// below the relative depth gap between a surface and the one it occludes.
pub const MAX_RELATIVE_DEPTH_DISAGREEMENT: f64 = 0.02;

/// Frames a point is looked for in, besides its own, when there are more frames than this: bounds
/// the cost for hundreds of frames, where a surface point is seen by few of them anyway.
pub const MAX_CANDIDATE_FRAMES: usize = 16;

/// One observation of a track: a model pixel of a frame, and the exported point it is (`None`
/// for a pixel a `max_points` cap left out of the point cloud, which still observes the track).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Observation {
    pub frame: u32,
    pub pixel: (u32, u32),
    pub point: Option<u32>,
}

/// A track: its reference point's observation first, then one per other frame that sees it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Track {
    pub observations: Vec<Observation>,
}

impl Track {
    /// The exported point the track was started from.
    pub fn reference(&self) -> u32 {
        self.observations[0]
            .point
            .expect("a track starts at an exported point")
    }
}

/// Pixel-table entries that are no point index.
const FREE: u32 = u32::MAX;
const OBSERVED: u32 = u32::MAX - 1;

/// The tracks of every point of `pc` (selected from `recon` with `sel`), ordered by their
/// reference point's index. Deterministic: the same input gives the same tracks.
pub fn geometric_tracks(
    recon: &Reconstruction,
    pc: &PointCloud,
    sel: &PointSelection,
) -> Vec<Track> {
    assert!(
        pc.len() < OBSERVED as usize,
        "too many points for the pixel tables"
    );
    // table[frame][v·w + u]: the point at that pixel, FREE, or OBSERVED once a pixel that is no
    // point joined a track.
    let mut table: Vec<Vec<u32>> = recon
        .frames
        .iter()
        .map(|f| vec![FREE; f.pixels()])
        .collect();
    for p in 0..pc.len() {
        let (u, v) = pc.pixel[p];
        let f = &recon.frames[pc.frame[p] as usize];
        table[pc.frame[p] as usize][v as usize * f.width + u as usize] = p as u32;
    }
    let candidates = candidate_frames(recon);
    let mut order: Vec<u32> = (0..pc.len() as u32).collect();
    order.sort_by(|&a, &b| {
        pc.conf[b as usize]
            .total_cmp(&pc.conf[a as usize])
            .then(a.cmp(&b))
    });
    let mut in_track = vec![false; pc.len()];
    let mut tracks = Vec::new();
    for p in order {
        if std::mem::replace(&mut in_track[p as usize], true) {
            continue;
        }
        let fi = pc.frame[p as usize];
        let x = DVec3::from_array(pc.xyz[p as usize]);
        let mut observations = vec![Observation {
            frame: fi,
            pixel: pc.pixel[p as usize],
            point: Some(p),
        }];
        for &j in &candidates[fi as usize] {
            let Some((u, v)) = agreeing_pixel(recon, j, x) else {
                continue;
            };
            let f = &recon.frames[j];
            let slot = &mut table[j][v as usize * f.width + u as usize];
            let point = match *slot {
                OBSERVED => continue,
                FREE if passes_selection(recon, sel, pc.threshold, j, u, v) => {
                    *slot = OBSERVED;
                    None
                }
                FREE => continue,
                q if in_track[q as usize] => continue,
                q => {
                    in_track[q as usize] = true;
                    Some(q)
                }
            };
            observations.push(Observation {
                frame: j as u32,
                pixel: (u, v),
                point,
            });
        }
        tracks.push(Track { observations });
    }
    tracks.sort_by_key(Track::reference);
    tracks
}

/// The pixel of frame `j` nearest to the projection of world point `x`, when it is inside the
/// image, in front of the camera, and its depth agrees with the projection's.
fn agreeing_pixel(recon: &Reconstruction, j: usize, x: DVec3) -> Option<(u32, u32)> {
    let f = &recon.frames[j];
    let (px, z) = f.camera.project(x)?;
    // Model intrinsics put pixel centres at integer coordinates.
    let (u, v) = (px.x.round(), px.y.round());
    if !(u >= 0.0 && v >= 0.0 && u < f.width as f64 && v < f.height as f64) {
        return None;
    }
    let (u, v) = (u as u32, v as u32);
    let d = f.depth[v as usize * f.width + u as usize] as f64;
    let agrees = d > 0.0 && (z - d).abs() <= MAX_RELATIVE_DEPTH_DISAGREEMENT * d;
    agrees.then_some((u, v))
}

/// For each frame, the frames its points are looked for in, nearest first: all others when there
/// are at most [`MAX_CANDIDATE_FRAMES`], else the [`MAX_CANDIDATE_FRAMES`] with the smallest
/// `‖c_i − c_j‖ / spread + (1 − cos θ_ij)`, camera centres `c`, `spread` the mean distance of the
/// centres to their centroid, `θ_ij` the angle between the optical axes: cameras close by and
/// looking the same way see the same surfaces, and the direction term still ranks cameras that
/// only turn on the spot. Ties go to the lower frame index.
pub fn candidate_frames(recon: &Reconstruction) -> Vec<Vec<usize>> {
    let n = recon.frames.len();
    if n <= MAX_CANDIDATE_FRAMES + 1 {
        return (0..n)
            .map(|i| (0..n).filter(|&j| j != i).collect())
            .collect();
    }
    let centres: Vec<DVec3> = recon.frames.iter().map(|f| f.camera.center()).collect();
    // The optical axis in the world: the third row of the camera-from-world rotation.
    let axes: Vec<DVec3> = recon
        .frames
        .iter()
        .map(|f| {
            let r = f.camera.extrinsic[2];
            DVec3::new(r[0], r[1], r[2]).normalize_or_zero()
        })
        .collect();
    let centroid = centres.iter().copied().sum::<DVec3>() / n as f64;
    let spread = centres.iter().map(|c| c.distance(centroid)).sum::<f64>() / n as f64;
    let spread = if spread > 0.0 { spread } else { 1.0 };
    (0..n)
        .map(|i| {
            let mut others: Vec<(f64, usize)> = (0..n)
                .filter(|&j| j != i)
                .map(|j| {
                    let score =
                        centres[i].distance(centres[j]) / spread + (1.0 - axes[i].dot(axes[j]));
                    (score, j)
                })
                .collect();
            others.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            others
                .into_iter()
                .take(MAX_CANDIDATE_FRAMES)
                .map(|(_, j)| j)
                .collect()
        })
        .collect()
}
