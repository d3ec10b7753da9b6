//! Track-head tracks of every chunk joined into point tracks over the whole input.
//!
//! Every chunk starts with the primary anchor frame, and the track head's queries are the same
//! grid of that frame in every chunk, so query `i` of every chunk is the same pixel of the same
//! photo: its observations in all chunks belong to one point. A frame in several chunks (the
//! extra anchors) keeps the observation of the first chunk that sees it.

use crate::scene::{ImageSize, PointTrack};

use super::chunk_model::ChunkTracks;

/// Which track-head observations are kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackFilter {
    /// Least visibility probability of an observation.
    pub min_vis: f32,
    /// Least confidence probability (ignored by a head that predicts none).
    pub min_conf: f32,
}

impl Default for TrackFilter {
    /// Even odds: an observation the head deems more likely visible and on target than not.
    fn default() -> Self {
        TrackFilter {
            min_vis: 0.5,
            min_conf: 0.5,
        }
    }
}

/// An `n × n` grid of query points at the centres of even cells of a `size` frame (model
/// pixels, pixel centres at integers), row by row.
pub fn grid_queries(size: ImageSize, n: usize) -> Vec<[f32; 2]> {
    let (w, h) = (size.width as f64, size.height as f64);
    let mut out = Vec::with_capacity(n * n);
    for r in 0..n {
        for c in 0..n {
            out.push([
                (w * (c as f64 + 0.5) / n as f64 - 0.5) as f32,
                (h * (r as f64 + 0.5) / n as f64 - 0.5) as f32,
            ]);
        }
    }
    out
}

/// The point tracks of the chunks as run (`chunks`, each starting with the same anchor), from
/// the tracks `found` for them: observations passing `filter`, one per frame, the query first;
/// points seen in fewer than two frames are dropped. A chunk without tracks contributes nothing.
pub fn join_chunk_tracks(
    chunks: &[Vec<usize>],
    found: &[ChunkTracks],
    filter: TrackFilter,
) -> Vec<PointTrack> {
    let runs: Vec<&ChunkTracks> = chunks
        .iter()
        .filter_map(|c| found.iter().rev().find(|t| &t.frames == c))
        .collect();
    let Some(first) = runs.first() else {
        return Vec::new();
    };
    let n = first.tracks.points;
    let mut out = Vec::new();
    for i in 0..n {
        let t0 = &first.tracks;
        let anchor = first.frames[0] as u32;
        let mut obs = vec![(anchor, [t0.track[i * 2], t0.track[i * 2 + 1]])];
        for run in &runs {
            let t = &run.tracks;
            if t.points != n {
                continue;
            }
            for (j, &f) in run.frames.iter().enumerate().skip(1) {
                let k = j * n + i;
                let conf_ok = t.conf.as_ref().is_none_or(|c| c[k] >= filter.min_conf);
                if t.vis[k] >= filter.min_vis && conf_ok && !obs.iter().any(|(g, _)| *g == f as u32)
                {
                    obs.push((f as u32, [t.track[k * 2], t.track[k * 2 + 1]]));
                }
            }
        }
        if obs.len() >= 2 {
            out.push(PointTrack { observations: obs });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::TrackOutputs;

    /// Tracks of `n` points over `frames`: point i at (i, 10·frame), vis/conf from `p`.
    fn chunk(frames: &[usize], n: usize, p: impl Fn(usize, usize) -> f32) -> ChunkTracks {
        let s = frames.len();
        let mut track = Vec::new();
        let mut vis = Vec::new();
        for (j, &f) in frames.iter().enumerate() {
            for i in 0..n {
                track.extend([i as f32, 10.0 * f as f32]);
                vis.push(p(j, i));
            }
        }
        ChunkTracks {
            frames: frames.to_vec(),
            tracks: TrackOutputs {
                frames: s,
                points: n,
                track_iters: track.clone(),
                track,
                iterations: 1,
                conf: Some(vis.clone()),
                vis,
            },
        }
    }

    #[test]
    fn chunks_sharing_the_anchor_join_per_query_and_filter_observations() {
        let chunks = vec![vec![3, 0, 1], vec![3, 2, 1]];
        let found = vec![
            // A stale first run of chunk 0 with other frames is ignored.
            chunk(&[3, 4], 2, |_, _| 1.0),
            chunk(
                &[3, 0, 1],
                2,
                |j, i| if j == 2 && i == 1 { 0.2 } else { 0.9 },
            ),
            chunk(&[3, 2, 1], 2, |_, i| if i == 0 { 0.9 } else { 0.1 }),
        ];
        let t = join_chunk_tracks(&chunks, &found, TrackFilter::default());
        assert_eq!(t.len(), 2);
        // Point 0: the anchor, frames 0 and 1 from chunk 0, frame 2 from chunk 1 (frame 1 again
        // is not repeated).
        let frames: Vec<u32> = t[0].observations.iter().map(|o| o.0).collect();
        assert_eq!(frames, vec![3, 0, 1, 2]);
        assert_eq!(t[0].observations[3].1, [0.0, 20.0]);
        // Point 1: frame 1 fails in chunk 0 and every frame fails in chunk 1.
        let frames: Vec<u32> = t[1].observations.iter().map(|o| o.0).collect();
        assert_eq!(frames, vec![3, 0]);
        // Nothing passes: no tracks.
        let none = join_chunk_tracks(
            &chunks,
            &found[1..],
            TrackFilter {
                min_vis: 0.95,
                min_conf: 0.0,
            },
        );
        assert!(none.is_empty());
        assert!(join_chunk_tracks(&chunks, &[], TrackFilter::default()).is_empty());
    }

    #[test]
    fn a_grid_of_queries_covers_the_frame() {
        let g = grid_queries(
            ImageSize {
                width: 8,
                height: 4,
            },
            2,
        );
        assert_eq!(g, vec![[1.5, 0.5], [5.5, 0.5], [1.5, 2.5], [5.5, 2.5]]);
    }
}
