//! The reconstruct pipeline over a fake ChunkModel built from a synthetic scene (known cameras
//! and depth, returned in each chunk's own world at a random per-chunk scale, as VGGT does).

use davggt::geometry::align::{
    Extrinsic, Intrinsic, camera_from_nalgebra, extrinsic_from_row_major, rotation_angle_deg,
};
use davggt::pipeline::synthetic::{SyntheticModel, SyntheticScene};
use davggt::pipeline::{
    AlignMode, ChunkModel, EncodedFrames, Event, PartitionMode, ReconstructOptions, Stage, Summary,
    TokenCache, reconstruct,
};
use davggt::scene::{FramePrediction, Reconstruction};
use nalgebra::Vector3;

/// The library's camera centre, in the alignment's matrices.
fn camera_center(e: &Extrinsic) -> Vector3<f64> {
    let c = camera_from_nalgebra(e, &Intrinsic::identity())
        .unwrap()
        .center();
    Vector3::new(c.x, c.y, c.z)
}

/// The library's unprojection of a row-major `h × w` depth map.
fn unproject_depth_map(
    e: &Extrinsic,
    k: &Intrinsic,
    depth: &[f32],
    h: usize,
    w: usize,
) -> Vec<Vector3<f64>> {
    camera_from_nalgebra(e, k)
        .unwrap()
        .unproject_depth_map(depth, w, h)
        .into_iter()
        .map(|p| Vector3::new(p.x, p.y, p.z))
        .collect()
}

/// Frames' cameras as VGGT's flat `[S, 3, 4]` f32 extrinsics.
fn extrinsics(p: &[FramePrediction]) -> Vec<f32> {
    p.iter().flat_map(|f| f.camera.to_vggt().0).collect()
}

/// Frames' depth maps as one `[S, H, W]` array.
fn depths(p: &[FramePrediction]) -> Vec<f32> {
    p.iter().flat_map(|f| f.depth.iter().copied()).collect()
}

fn depth_confs(p: &[FramePrediction]) -> Vec<f32> {
    p.iter()
        .flat_map(|f| f.depth_conf.iter().copied())
        .collect()
}

/// Frames' point-head maps as one `[S, H, W, 3]` array.
fn world_points(p: &[FramePrediction]) -> Vec<f32> {
    p.iter()
        .flat_map(|f| f.world_points.as_ref().unwrap().iter().flatten().copied())
        .collect()
}

use crate::common;

const H: usize = 5;
const W: usize = 7;

fn model(n: usize, seed: u64) -> SyntheticModel {
    SyntheticModel::new(SyntheticScene::new(n, H, W, seed), seed + 1).unwrap()
}

fn opts(c: usize) -> ReconstructOptions {
    ReconstructOptions {
        chunk_size: c,
        encode_batch: 5,
        ..ReconstructOptions::default()
    }
}

fn run(m: &mut SyntheticModel, o: &ReconstructOptions) -> (Reconstruction, Summary, Vec<Event>) {
    let mut events = Vec::new();
    let (r, s) = reconstruct(m, o, &mut |e| events.push(e.clone())).unwrap();
    (r, s, events)
}

struct Errors {
    rot_deg: f64,
    center: f64,
    depth_rel: f64,
    points: f64,
}

/// Every merged frame against the ground truth expressed in chunk 0's world.
fn errors(m: &SyntheticModel, r: &Reconstruction) -> Errors {
    let g0 = m.chunk_frame(&r.chunking.chunks[0]);
    let (h, w) = (m.scene.h, m.scene.w);
    let hw = h * w;
    let mut e = Errors {
        rot_deg: 0.0,
        center: 0.0,
        depth_rel: 0.0,
        points: 0.0,
    };
    for f in 0..r.frames.len() {
        let truth = g0.transform_extrinsic(&m.scene.extrinsic(f));
        let got = extrinsic_from_row_major(&extrinsics(&r.frames)[f * 12..(f + 1) * 12]);
        let dr = got.fixed_view::<3, 3>(0, 0) * truth.fixed_view::<3, 3>(0, 0).transpose();
        e.rot_deg = e.rot_deg.max(rotation_angle_deg(&dr.into_owned()));
        e.center = e
            .center
            .max((camera_center(&got) - camera_center(&truth)).norm());
        for i in 0..hw {
            let d_true = m.scene.depth[f * hw + i] as f64 * g0.scale;
            let rel = (depths(&r.frames)[f * hw + i] as f64 - d_true).abs() / d_true;
            e.depth_rel = e.depth_rel.max(rel);
        }
        let gt_pts = unproject_depth_map(
            &m.scene.extrinsic(f),
            &m.scene.intrinsic,
            &m.scene.depth[f * hw..(f + 1) * hw],
            h,
            w,
        );
        let pts = r.frames[f].points_from_depth();
        for (i, q) in gt_pts.iter().enumerate() {
            let q = g0.transform_point(q);
            let d =
                ((pts[i].x - q.x).powi(2) + (pts[i].y - q.y).powi(2) + (pts[i].z - q.z).powi(2))
                    .sqrt();
            e.points = e.points.max(d);
        }
    }
    e
}

#[test]
fn every_frame_once_in_input_order_with_the_anchor_from_chunk_0() {
    let n = 37;
    let mut m = model(n, 3);
    let (r, s, _) = run(&mut m, &opts(8));
    let k = n / 8;
    assert_eq!(s.chunk_count, k);
    assert_eq!(s.chunks, r.chunking.chunks);
    assert_eq!(
        m.calls.len(),
        k,
        "one VGGT pass per chunk, chunk 0 not rerun"
    );
    assert_eq!(m.calls, r.chunking.chunks);
    assert!(!s.single_pass);
    // Anchor first in every chunk; every other frame in exactly one chunk.
    let mut seen = vec![0; n];
    for c in &r.chunking.chunks {
        assert_eq!(c[0], 0);
        for &f in &c[1..] {
            seen[f] += 1;
        }
    }
    assert_eq!(seen[0], 0);
    assert!(seen[1..].iter().all(|&c| c == 1), "{seen:?}");
    assert_eq!(s.frame_slots, n + k - 1);
    // Outputs are indexed by input frame, each from its own chunk.
    assert_eq!(r.frames.len(), n);
    for (ci, c) in r.chunking.chunks.iter().enumerate() {
        for &f in &c[1..] {
            assert_eq!(r.chunking.source_chunk[f], ci);
        }
    }
    assert_eq!(r.chunking.source_chunk[0], 0);
    // The anchor's outputs are chunk 0's prediction for it, bit for bit.
    let mut fresh = model(n, 3);
    let tokens = encode_all(&mut fresh, &r.chunking.chunks[0]);
    let p0 = fresh.run_chunk(&tokens).unwrap();
    let hw = H * W;
    assert_eq!(&extrinsics(&r.frames)[..12], &extrinsics(&p0)[..12]);
    assert_eq!(&depths(&r.frames)[..hw], &depths(&p0)[..hw]);
    assert_eq!(&depth_confs(&r.frames)[..hw], &depth_confs(&p0)[..hw]);
    // Frames of chunk 0 are copied unchanged too.
    for (j, &f) in r.chunking.chunks[0].iter().enumerate() {
        assert_eq!(
            &extrinsics(&r.frames)[f * 12..(f + 1) * 12],
            &extrinsics(&p0)[j * 12..(j + 1) * 12]
        );
    }
    // Encoded once each, in input order.
    let enc: Vec<usize> = m.encoded.concat();
    assert_eq!(enc, (0..n).collect::<Vec<_>>());
}

fn encode_all(m: &mut SyntheticModel, frames: &[usize]) -> EncodedFrames {
    let e = m.encode(frames).unwrap();
    // Through the f16 cache, as the pipeline does.
    let mut c = TokenCache::new(m.frames(), e.patches, e.dim, u64::MAX);
    c.put(frames, &e).unwrap();
    c.gather(frames).unwrap()
}

#[test]
fn sim3_alignment_recovers_the_scene_and_authors_keeps_the_scale_drift() {
    let n = 41;
    let mut m = model(n, 4);
    let (r, s, _) = run(&mut m, &opts(10));
    let e = errors(&m, &r);
    eprintln!(
        "sim3, exact depths: rotation {:.2e}°, centre {:.2e}, depth {:.2e} rel, points {:.2e}",
        e.rot_deg, e.center, e.depth_rel, e.points
    );
    assert!(e.rot_deg < 1e-3 && e.center < 1e-5 && e.depth_rel < 1e-5 && e.points < 1e-5);
    // The chunk scales really differed, so this was not a no-op.
    let scales: Vec<f64> = s.alignment.iter().map(|a| a.scale).collect();
    assert!(scales.iter().any(|s| (s - 1.0).abs() > 0.05), "{scales:?}");
    // Point-head maps are brought into the same world.
    let g0 = m.chunk_frame(&r.chunking.chunks[0]);
    let wp = world_points(&r.frames);
    let f = r.chunking.chunks[1][1];
    let hw = H * W;
    let gt = unproject_depth_map(
        &m.scene.extrinsic(f),
        &m.scene.intrinsic,
        &m.scene.depth[f * hw..(f + 1) * hw],
        H,
        W,
    );
    for (i, q) in gt.iter().enumerate() {
        let q = g0.transform_point(q);
        assert!((wp[3 * i + f * hw * 3] as f64 - q.x).abs() < 1e-4);
    }

    // With 1% depth noise, on larger maps (the fit's precision grows with the anchor's pixels).
    let mut m = SyntheticModel::new(SyntheticScene::new(n, 19, 27, 4), 5).unwrap();
    m.depth_noise = 0.01;
    let (r, _, _) = run(&mut m, &opts(10));
    let e = errors(&m, &r);
    eprintln!(
        "sim3, 1% depth noise: rotation {:.3}°, centre {:.2e}, points {:.2e}",
        e.rot_deg, e.center, e.points
    );
    assert!(e.rot_deg < 0.2 && e.center < 0.01);

    // The authors' mode: every chunk's world is the anchor's camera, so T_k = I and rotations and
    // σ-scaled depths come out right, but camera translations keep each chunk's scale.
    let mut m = model(n, 4);
    let o = ReconstructOptions {
        align: AlignMode::Authors,
        ..opts(10)
    };
    let (r, s, _) = run(&mut m, &o);
    let e = errors(&m, &r);
    eprintln!(
        "authors, exact depths: rotation {:.2e}°, centre {:.2e}, depth {:.2e} rel",
        e.rot_deg, e.center, e.depth_rel
    );
    assert!(e.rot_deg < 1e-3 && e.depth_rel < 1e-5);
    assert!(
        e.center > 0.05,
        "authors' translations should drift in scale"
    );
    assert!(r.frames.iter().all(|f| f.world_points.is_none()));
    assert_eq!(s.align, AlignMode::Authors);
}

#[test]
fn the_same_seed_gives_the_same_bytes() {
    let o = opts(6);
    let (a, sa, _) = run(&mut model(30, 5), &o);
    let (b, sb, _) = run(&mut model(30, 5), &o);
    assert_eq!(a, b);
    assert_eq!(sa.chunk_sizes, sb.chunk_sizes);
    assert_eq!(sa.alignment, sb.alignment);
    let o2 = ReconstructOptions { seed: 7, ..o };
    let (c, _, _) = run(&mut model(30, 5), &o2);
    assert_ne!(
        a.chunking.chunks, c.chunking.chunks,
        "a different seed should give another partition"
    );
}

#[test]
fn a_run_that_does_not_keep_the_similarity_drops_only_that() {
    let n = 30;
    let o = opts(6);
    let (kept, _, _) = run(&mut model(n, 5), &o);
    let sim = kept
        .chunking
        .similarity
        .as_ref()
        .expect("a partitioned run keeps it by default");
    assert_eq!(sim.len(), n * n);
    let dropped_opts = ReconstructOptions {
        keep_similarity: false,
        ..o
    };
    let (mut dropped, _, _) = run(&mut model(n, 5), &dropped_opts);
    assert!(dropped.chunking.similarity.is_none());
    // Everything else (the refinement read it before it went) is the same bytes.
    dropped.chunking.similarity = kept.chunking.similarity.clone();
    assert_eq!(kept, dropped);
}

#[test]
fn too_few_frames_fall_back_to_one_pass_and_say_so() {
    // K = max(1, ⌊11/8⌋) = 1.
    let mut m = model(11, 6);
    let (r, s, events) = run(&mut m, &opts(8));
    assert!(s.single_pass);
    assert_eq!(s.chunk_count, 1);
    assert_eq!(m.calls, vec![(0..11).collect::<Vec<_>>()]);
    assert!(
        s.notes.iter().any(|n| n.contains("one VGGT pass")),
        "{:?}",
        s.notes
    );
    assert!(events.iter().any(|e| matches!(e, Event::Note(_))));
    assert!(r.chunking.alignment.is_empty());
}

#[test]
fn partition_none_is_one_direct_pass_over_all_frames() {
    let n = 30;
    let mut m = model(n, 7);
    let o = ReconstructOptions {
        partition: PartitionMode::None,
        ..opts(8)
    };
    let (r, s, _) = run(&mut m, &o);
    assert!(s.single_pass && s.notes.is_empty());
    assert_eq!(m.calls, vec![(0..n).collect::<Vec<_>>()]);
    // Equal to calling the model directly on all frames in input order.
    let mut fresh = model(n, 7);
    let all: Vec<usize> = (0..n).collect();
    let tokens = encode_all(&mut fresh, &all);
    let p: Vec<FramePrediction> = fresh.run_chunk(&tokens).unwrap();
    // Cameras, depth, confidence and point maps, bit for bit.
    assert_eq!(r.frames, p);
}

#[test]
fn the_token_cache_spills_past_its_budget_without_changing_results() {
    let o = opts(6);
    let (a, sa, _) = run(&mut model(25, 8), &o);
    assert_eq!(sa.token_cache.frames_spilled, 0);
    let per_frame = (4 * 12 * 2) as u64;
    let small = ReconstructOptions {
        token_budget_bytes: 7 * per_frame,
        ..o
    };
    let (b, sb, _) = run(&mut model(25, 8), &small);
    assert_eq!(sb.token_cache.frames_spilled, 18);
    assert_eq!(sb.token_cache.bytes_in_memory, 7 * per_frame);
    assert_eq!(a, b);
}

#[test]
fn token_cache_round_trips_f16_in_memory_and_on_disk() {
    let batch = EncodedFrames {
        frames: 3,
        patches: 2,
        dim: 3,
        tokens: (0..18).map(|i| i as f32 * 0.1 - 0.7).collect(),
    };
    for budget in [u64::MAX, 12, 0] {
        let mut c = TokenCache::new(5, 2, 3, budget);
        c.put(&[4, 0, 2], &batch).unwrap();
        let g = c.gather(&[2, 4]).unwrap();
        for (j, src) in [2usize, 0].iter().enumerate() {
            for k in 0..6 {
                let want = half::f16::from_f32(batch.tokens[src * 6 + k]).to_f32();
                assert_eq!(g.tokens[j * 6 + k], want);
            }
        }
        assert!(c.gather(&[1]).is_err(), "frame 1 was never encoded");
        assert!(c.gather(&[5]).is_err());
        assert!(
            c.put(
                &[4],
                &EncodedFrames {
                    frames: 1,
                    patches: 2,
                    dim: 3,
                    tokens: vec![0.0; 6]
                }
            )
            .is_err()
        );
    }
    let mut c = TokenCache::new(2, 2, 3, u64::MAX);
    assert!(c.put(&[0], &batch).is_err(), "shape mismatch");
}

#[test]
fn progress_events_and_the_json_summary() {
    let (_, s, events) = run(&mut model(26, 9), &opts(6));
    let started: Vec<Stage> = events
        .iter()
        .filter_map(|e| match e {
            Event::Started { stage, .. } => Some(*stage),
            _ => None,
        })
        .collect();
    assert_eq!(
        started,
        [
            Stage::Encode,
            Stage::Partition,
            Stage::ReferenceChunk,
            Stage::Refine,
            Stage::Chunks,
            Stage::Merge
        ]
    );
    let last = |st: Stage| {
        events
            .iter()
            .filter_map(|e| match e {
                Event::Advanced { stage, done } if *stage == st => Some(*done),
                _ => None,
            })
            .next_back()
    };
    assert_eq!(last(Stage::Encode), Some(26));
    assert_eq!(last(Stage::Chunks), Some(4));
    let finished = events
        .iter()
        .filter(|e| matches!(e, Event::Finished { .. }))
        .count();
    assert_eq!(finished, 6);
    let v: serde_json::Value = serde_json::from_str(&s.to_json()).unwrap();
    assert_eq!(v["frames"], 26);
    assert_eq!(v["chunk_count"], 4);
    assert_eq!(v["chunks"].as_array().unwrap().len(), 4);
    assert_eq!(v["initial_chunks"].as_array().unwrap().len(), 4);
    assert_eq!(v["partition"], "da");
    assert_eq!(v["align"], "sim3");
    assert!(v["seconds"]["encode"].is_number());
    assert!(v["peak_gpu_bytes"].is_number());
    assert_eq!(v["alignment"].as_array().unwrap().len(), 3);
    assert!(s.to_text().contains("26 frames"));
}

#[test]
fn peak_device_bytes_follow_the_chunk_not_n() {
    // N = 2c and N = 8c: chunks of c (+ the anchor) either way.
    let (_, a, _) = run(&mut model(16, 10), &opts(8));
    let (_, b, _) = run(&mut model(64, 10), &opts(8));
    assert_eq!(a.chunk_count, 2);
    assert_eq!(b.chunk_count, 8);
    assert_eq!(a.peak_gpu_bytes, b.peak_gpu_bytes);
    let none = ReconstructOptions {
        partition: PartitionMode::None,
        ..opts(8)
    };
    let (_, c, _) = run(&mut model(64, 10), &none);
    assert!(c.peak_gpu_bytes.unwrap() > 6 * b.peak_gpu_bytes.unwrap());
}

#[test]
fn several_anchors_sit_in_every_chunk_and_come_from_chunk_0() {
    let n = 40;
    let mut m = model(n, 11);
    let o = ReconstructOptions {
        anchors: 3,
        ..opts(9)
    };
    let (r, s, _) = run(&mut m, &o);
    assert_eq!(s.anchors.len(), 3);
    assert_eq!(s.anchors[0], 0);
    for c in &r.chunking.chunks {
        assert_eq!(&c[..3], &s.anchors[..]);
    }
    for &a in &s.anchors {
        assert_eq!(r.chunking.source_chunk[a], 0);
    }
    let mut seen = vec![0; n];
    for c in &r.chunking.chunks {
        for &f in &c[3..] {
            seen[f] += 1;
        }
    }
    for (f, &count) in seen.iter().enumerate() {
        assert_eq!(count, usize::from(!s.anchors.contains(&f)), "frame {f}");
    }
    let e = errors(&m, &r);
    assert!(e.rot_deg < 1e-3 && e.center < 1e-5 && e.depth_rel < 1e-5);
    assert!(
        r.chunking
            .alignment
            .iter()
            .all(|a| a.correspondences == 3 * H * W)
    );
    // The authors' alignment is single-anchor, as released.
    let o = ReconstructOptions {
        align: AlignMode::Authors,
        ..o
    };
    let err = reconstruct(&mut model(n, 11), &o, &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("single-anchor"), "{err}");
}

/// A model whose chunk outputs are truncated: the pipeline must refuse, not panic.
struct Broken(SyntheticModel);

impl ChunkModel for Broken {
    fn frames(&self) -> usize {
        self.0.frames()
    }
    fn image_size(&self) -> davggt::scene::ImageSize {
        self.0.image_size()
    }
    fn encode(&mut self, frames: &[usize]) -> anyhow::Result<EncodedFrames> {
        self.0.encode(frames)
    }
    fn run_chunk(&mut self, t: &EncodedFrames) -> anyhow::Result<Vec<FramePrediction>> {
        let mut p = self.0.run_chunk(t)?;
        p[0].depth.pop();
        Ok(p)
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let bad_anchor = ReconstructOptions {
        anchor: 30,
        ..opts(8)
    };
    let e = reconstruct(&mut model(20, 12), &bad_anchor, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("out of range"), "{e}");
    let zero = ReconstructOptions {
        chunk_size: 0,
        ..opts(8)
    };
    assert!(reconstruct(&mut model(20, 12), &zero, &mut |_| {}).is_err());
    let e = reconstruct(&mut Broken(model(20, 12)), &opts(8), &mut |_| {}).unwrap_err();
    assert!(format!("{e:#}").contains("depth has"), "{e:#}");
    let mut empty = SyntheticModel::new(SyntheticScene::new(0, H, W, 1), 1).unwrap();
    assert!(reconstruct(&mut empty, &opts(8), &mut |_| {}).is_err());
}

// ---- The tiny fixture VGGT behind the real adapter -------------------------------------------

use davggt::model::{Config, Vggt};
use davggt::ops::Backend;
use davggt::ops::cpu::Cpu;
use davggt::pipeline::TokenDtype;
use davggt::pipeline::{ChunkBackend, MemoryFrames, VggtChunkModel};

const TH: usize = 28;
const TW: usize = 42;

fn tiny_images(n: usize, seed: u64) -> Vec<Vec<f32>> {
    tiny_images_sized(n, seed, TH, TW)
}

fn tiny_images_sized(n: usize, seed: u64, h: usize, w: usize) -> Vec<Vec<f32>> {
    (0..n)
        .map(|i| {
            common::rand_vec(3 * h * w, seed * 1000 + i as u64)
                .iter()
                .map(|v| 0.5 + 0.5 * v)
                .collect()
        })
        .collect()
}

fn tiny_model<B: ChunkBackend>(b: B, images: Vec<Vec<f32>>) -> Option<VggtChunkModel<B>> {
    tiny_model_sized(b, images, TH, TW)
}

fn tiny_model_sized<B: ChunkBackend>(
    b: B,
    images: Vec<Vec<f32>>,
    h: usize,
    w: usize,
) -> Option<VggtChunkModel<B>> {
    let (config, weights) = common::tiny()?;
    let cfg = Config::from_json_file(&config).unwrap();
    let model = Vggt::load(&b, &cfg, &weights).unwrap();
    let frames = MemoryFrames { h, w, images };
    Some(VggtChunkModel::new(b, model, Box::new(frames)).unwrap())
}

/// A direct VGGT call on the given images, read back.
fn direct(m: &VggtChunkModel<Cpu>, images: &[Vec<f32>]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let b = &m.backend;
    let x = b
        .upload(&images.concat(), &[images.len(), 3, TH, TW])
        .unwrap();
    let p = m.model.forward(b, &x).unwrap();
    let frames = davggt::scene::frame_predictions(&p.read_back(b).unwrap()).unwrap();
    (extrinsics(&frames), depths(&frames), world_points(&frames))
}

#[test]
fn tiny_vggt_partition_none_equals_a_direct_call() {
    let images = tiny_images(5, 1);
    let Some(mut m) = tiny_model(Cpu, images.clone()) else {
        return;
    };
    let (e, d, wp) = direct(&m, &images);
    let o = ReconstructOptions {
        partition: PartitionMode::None,
        token_dtype: TokenDtype::F32,
        ..opts(50)
    };
    let (r, s) = reconstruct(&mut m, &o, &mut |_| {}).unwrap();
    assert!(s.single_pass);
    assert_eq!(extrinsics(&r.frames), e);
    assert_eq!(depths(&r.frames), d);
    assert_eq!(world_points(&r.frames), wp);
    // The default f16 token cache: close, not equal.
    let o = ReconstructOptions {
        token_dtype: TokenDtype::F16,
        ..o
    };
    let (r, _) = reconstruct(&mut m, &o, &mut |_| {}).unwrap();
    let (de, dd) = (
        common::max_abs_diff(&extrinsics(&r.frames), &e),
        common::max_abs_diff(&depths(&r.frames), &d),
    );
    eprintln!("f16 token cache vs direct call: extrinsic {de:.2e}, depth {dd:.2e} max abs");
    assert!(de > 0.0 || dd > 0.0, "f16 rounding should show");
    assert!(de < 1e-2 && dd < 5e-2, "extrinsic {de}, depth {dd}");
}

#[test]
fn tiny_vggt_over_three_chunks() {
    let n = 13;
    let images = tiny_images(n, 2);
    let Some(mut m) = tiny_model(Cpu, images.clone()) else {
        return;
    };
    let o = ReconstructOptions {
        token_dtype: TokenDtype::F32,
        ..opts(4)
    };
    let (r, s) = reconstruct(&mut m, &o, &mut |_| {}).unwrap();
    assert_eq!(s.chunk_count, 3);
    assert_eq!(r.frames.len(), n);
    let mut seen = vec![0; n];
    for c in &r.chunking.chunks {
        assert_eq!(c[0], 0);
        for &f in &c[1..] {
            seen[f] += 1;
        }
    }
    assert!(seen[1..].iter().all(|&c| c == 1), "{seen:?}");
    // Chunk 0's frames, the anchor first, are a direct VGGT call on those frames in that order.
    let c0: Vec<Vec<f32>> = r.chunking.chunks[0]
        .iter()
        .map(|&f| images[f].clone())
        .collect();
    let (e, d, _) = direct(&m, &c0);
    let hw = TH * TW;
    for (j, &f) in r.chunking.chunks[0].iter().enumerate() {
        assert_eq!(
            &extrinsics(&r.frames)[f * 12..(f + 1) * 12],
            &e[j * 12..(j + 1) * 12]
        );
        assert_eq!(
            &depths(&r.frames)[f * hw..(f + 1) * hw],
            &d[j * hw..(j + 1) * hw]
        );
    }
    assert_eq!(s.alignment.len(), 2);
    assert!(
        s.alignment
            .iter()
            .all(|a| a.scale.is_finite() && a.scale > 0.0)
    );
    // Same seed, same bytes.
    let (r2, _) = reconstruct(&mut m, &o, &mut |_| {}).unwrap();
    assert_eq!(r, r2);
}

#[test]
fn tiny_vggt_peak_gpu_bytes_do_not_grow_with_n() {
    let Some(gpu) = common::gpu() else {
        return;
    };
    // Small frames and chunks keep lavapipe's time down; the claim is about shape, not size.
    let (c, h, w) = (2, 14, 28);
    let mut peaks = Vec::new();
    for n in [2 * c, 8 * c] {
        let Some(mut m) = tiny_model_sized(gpu.clone(), tiny_images_sized(n, 3, h, w), h, w) else {
            return;
        };
        let o = ReconstructOptions {
            encode_batch: 3,
            ..opts(c)
        };
        let (_, s) = reconstruct(&mut m, &o, &mut |_| {}).unwrap();
        eprintln!(
            "tiny VGGT on the GPU, N = {n}, c = {c}: {} chunks {:?}, peak {} bytes {:?}, {:.2} s",
            s.chunk_count,
            s.chunk_sizes,
            s.peak_gpu_bytes.unwrap(),
            s.stage_peak_gpu_bytes,
            s.total_seconds
        );
        let chunk_peak =
            s.stage_peak_gpu_bytes["chunks"].max(s.stage_peak_gpu_bytes["reference_chunk"]);
        peaks.push((s.peak_gpu_bytes.unwrap(), chunk_peak));
    }
    // The whole run's peak (weights + the largest chunk) and that of the chunk runs alone.
    assert_eq!(peaks[0], peaks[1]);
}

#[test]
fn every_partition_method_covers_each_frame_once_and_bars_take_the_events() {
    for mode in [
        PartitionMode::Da,
        PartitionMode::Random,
        PartitionMode::Sequential,
        PartitionMode::Strided,
        PartitionMode::Kmeans,
    ] {
        let n = 23;
        let mut m = model(n, 13);
        let o = ReconstructOptions {
            partition: mode,
            ..opts(5)
        };
        // Every stage that starts finishes, in order, whatever the partition.
        let mut open = Vec::new();
        let (r, s) = reconstruct(&mut m, &o, &mut |e| match e {
            Event::Started { stage, .. } => open.push(*stage),
            Event::Finished { stage, .. } => assert_eq!(open.pop(), Some(*stage)),
            _ => {}
        })
        .unwrap();
        assert!(open.is_empty(), "{mode:?}: {open:?} never finished");
        assert_eq!(s.chunk_count, 4, "{mode:?}");
        let mut seen = vec![0; n];
        for c in &r.chunking.chunks {
            assert_eq!(c[0], 0);
            for &f in &c[1..] {
                seen[f] += 1;
            }
        }
        assert!(seen[1..].iter().all(|&c| c == 1), "{mode:?}: {seen:?}");
        let e = errors(&m, &r);
        assert!(e.rot_deg < 1e-3 && e.center < 1e-5, "{mode:?}");
    }
}
