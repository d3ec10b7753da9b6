//! `davggt infer`: VGGT on a batch of frames, optionally dumping every output tensor.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use davggt::io::tensorfile;
use davggt::model::memory::{self, PassSizes};
use davggt::model::{Config, Vggt, Weights};
use davggt::ops::{Backend, DeviceMemory};
use davggt::partition::descriptors;

use super::device::{Device, DeviceArgs};
use super::model_args::ModelArgs;
use super::track_args::TrackArgs;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    model: ModelArgs,
    /// Image files or one directory of images (official preprocessing).
    #[arg(long, num_args = 1.., conflicts_with = "input_tensor")]
    images: Vec<PathBuf>,
    /// A safetensors file holding `images` [S, 3, H, W] in [0, 1].
    #[arg(long)]
    input_tensor: Option<PathBuf>,
    /// Write every output under the fixture's names (f32 safetensors).
    #[arg(long)]
    dump: Option<PathBuf>,
    /// Dump every aggregator layer, not only those the heads read.
    #[arg(long)]
    dump_all_layers: bool,
    /// Seed of `--random-weights`.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    device: DeviceArgs,
    #[command(flatten)]
    track: TrackArgs,
    /// Run the track head on these points of frame 0, in model-input pixels: `x,y;x,y;…` or a
    /// file (one `x,y` per line, or JSON `[[x, y], …]`). Without it, a track option takes the
    /// points from the `query_points` [N, 2] tensor of `--input-tensor`.
    #[arg(long)]
    query_points: Option<String>,
    /// Frames per DINO / DPT batch (at least 1).
    #[arg(long, default_value_t = 8, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    frames_chunk: usize,
}

pub fn run(a: Args) -> Result<()> {
    let cfg = a.model.config()?;
    let file = a.model.weights_file()?;
    let weights = a.model.weights(file.as_deref(), a.seed, &cfg)?;
    let images = if let Some(t) = &a.input_tensor {
        tensorfile::read_images(t)?
    } else if !a.images.is_empty() {
        // The same loader `preprocess` and `reconstruct` use: the official crop mode at 518.
        let inputs: Vec<String> = a.images.iter().map(|p| p.display().to_string()).collect();
        let paths = davggt::io::images::discover(&inputs)?;
        let batch = davggt::io::preprocess::load_and_preprocess(
            &paths,
            &davggt::io::preprocess::PreprocessOptions::default(),
        )?;
        tensorfile::HostTensor {
            shape: batch.shape.to_vec(),
            data: batch.images,
        }
    } else {
        bail!("give --images DIR|FILES… or --input-tensor T.safetensors");
    };
    let tracking = a.track.given() || a.query_points.is_some();
    let track = if tracking {
        let t = a.track.config(&cfg)?;
        let queries = match (&a.query_points, &a.input_tensor) {
            (Some(q), _) => davggt::io::query_points::from_arg(q)?,
            (None, Some(path)) => {
                let q = tensorfile::read_one(path, "query_points").with_context(|| {
                    "the track head needs query points: give --query-points or a query_points tensor"
                })?;
                if q.shape.len() != 2 || q.shape[1] != 2 {
                    bail!(
                        "{}: query_points must be [N, 2] (pixel x, y); got {:?}",
                        path.display(),
                        q.shape
                    );
                }
                q.data.chunks_exact(2).map(|p| [p[0], p[1]]).collect()
            }
            (None, None) => bail!("the track head needs query points: give --query-points"),
        };
        davggt::model::TrackHead::<davggt::ops::cpu::Cpu>::check_queries(
            &queries,
            images.shape[2],
            images.shape[3],
        )?;
        let w = a.track.weights(&t, file.as_deref(), a.seed)?;
        Some(Tracking {
            cfg: t,
            weights: w,
            queries,
        })
    } else {
        None
    };
    match a.device.open()? {
        Device::Cpu(host) => {
            let r = go(&host, &a, &cfg, &weights, &images, track.as_ref(), None);
            if let Some(p) = host.profile_report() {
                eprintln!("{p}");
            }
            r
        }
        Device::Gpu(gpu) => {
            let limit = gpu.limits.max_buffer_size;
            let r = go(
                &gpu,
                &a,
                &cfg,
                &weights,
                &images,
                track.as_ref(),
                Some(limit),
            );
            if let Some(p) = gpu.profile() {
                eprintln!("{}", p.report());
            }
            r
        }
    }
}

/// The track head to run after the model, and where.
struct Tracking {
    cfg: davggt::model::TrackConfig,
    weights: Weights,
    queries: Vec<[f32; 2]>,
}

fn go<B: Backend + DeviceMemory>(
    b: &B,
    a: &Args,
    cfg: &Config,
    weights: &Weights,
    images: &tensorfile::HostTensor,
    track: Option<&Tracking>,
    limit: Option<u64>,
) -> Result<()> {
    let t0 = Instant::now();
    let mut model = Vggt::new(b, cfg, weights)?;
    let head = track
        .map(|t| {
            model.opts.also_keep = t.cfg.intermediate_layer_idx.to_vec();
            davggt::model::TrackHead::new(b, &t.weights, &t.cfg)
        })
        .transpose()?;
    model.opts.keep_all_layers = a.dump_all_layers;
    model.opts.dino_chunk = a.frames_chunk;
    model.opts.dpt_chunk = a.frames_chunk;
    model.opts.max_tensor_bytes = limit;
    let (s, h, w) = model.check_images(&images.shape)?;
    eprintln!(
        "model ready on {} in {:.2} s",
        b.name(),
        t0.elapsed().as_secs_f64()
    );
    let t1 = Instant::now();
    let x = b.upload(&images.data, &images.shape)?;
    let pred = model.forward(b, &x)?;
    let host = pred.read_back(b)?;
    eprintln!(
        "{s} frame(s) of {h}×{w}: forward in {:.2} s",
        t1.elapsed().as_secs_f64()
    );
    let sizes = PassSizes {
        chunk_frames: s,
        encode_frames: s,
        dino_chunk: a.frames_chunk,
        dpt_chunk: a.frames_chunk,
        height: h,
        width: w,
    };
    let on_host = b.peak_live_bytes().is_none();
    let storage = super::memory_check::weight_storage(&a.device, &a.model, on_host);
    let estimate = memory::estimate(cfg, &sizes, storage).device_peak();
    let mib = |v: u64| v as f64 / (1 << 20) as f64;
    match b.peak_live_bytes() {
        Some(peak) => eprintln!(
            "peak GPU memory: {:.1} MiB in live tensors; estimated {:.1} MiB",
            mib(peak),
            mib(estimate)
        ),
        None => eprintln!("estimated peak memory: {:.1} MiB", mib(estimate)),
    }
    for f in 0..s {
        let p = &host.pose_enc()[f * 9..f * 9 + 9];
        println!(
            "frame {f}: t = [{:.4}, {:.4}, {:.4}] quat(xyzw) = [{:.4}, {:.4}, {:.4}, {:.4}] fov_h = {:.4} fov_w = {:.4}",
            p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
        );
    }
    let mut tracked = Vec::new();
    if let (Some(head), Some(t)) = (&head, track) {
        let t2 = Instant::now();
        let mut taps = if a.dump.is_some() {
            davggt::model::Taps::collect()
        } else {
            davggt::model::Taps::off()
        };
        let out = head.forward(
            b,
            &pred,
            cfg.aggregator.patch_start_idx(),
            &t.queries,
            &mut taps,
        )?;
        eprintln!(
            "track head: {} point(s) over {s} frame(s), {} iteration(s), in {:.2} s",
            out.points,
            out.iterations,
            t2.elapsed().as_secs_f64()
        );
        tracked = track_tensors(b, &t.queries, &out, taps)?;
    }
    if let Some(out) = &a.dump {
        let mut tensors = dump_tensors(b, cfg, images, &pred, &host)?;
        tensors.extend(tracked);
        let mut meta = BTreeMap::new();
        meta.insert("generator".into(), "davggt infer".into());
        meta.insert("backend".into(), b.name());
        tensorfile::write(out, &tensors, &meta)
            .with_context(|| format!("writing {}", out.display()))?;
        eprintln!("wrote {} tensors to {}", tensors.len(), out.display());
    }
    Ok(())
}

/// A tensor as the dump writes it: name, shape, values.
pub type NamedTensor = (String, Vec<usize>, Vec<f32>);

/// Every output under the fixture's (official) names: the input, the patch start, the decoded
/// predictions and the DA-VGGT descriptors. `selftest` compares the same list.
pub fn dump_tensors<B: Backend>(
    b: &B,
    cfg: &Config,
    images: &tensorfile::HostTensor,
    pred: &davggt::model::Predictions<B::T>,
    host: &davggt::model::HostOutputs,
) -> Result<Vec<NamedTensor>> {
    let mut tensors = vec![(
        "images".to_string(),
        images.shape.clone(),
        images.data.clone(),
    )];
    tensors.push((
        "patch_start_idx".to_string(),
        vec![1],
        vec![cfg.aggregator.patch_start_idx() as f32],
    ));
    tensors.extend(davggt::scene::fixture_tensors(host));
    for (name, shape, data) in descriptor_tensors(b, &pred.patch_tokens)? {
        tensors.push((name.to_string(), shape, data));
    }
    Ok(tensors)
}

/// The track head's outputs and first-iteration taps under the official fixture's names and
/// shapes (batch axes of 1 where the official tensors have them).
fn track_tensors<B: Backend>(
    b: &B,
    queries: &[[f32; 2]],
    out: &davggt::model::TrackOutputs,
    taps: davggt::model::Taps<B::T>,
) -> Result<Vec<NamedTensor>> {
    let (s, n) = (out.frames, out.points);
    let mut v = vec![
        ("query_points".to_string(), vec![n, 2], queries.concat()),
        ("track".to_string(), vec![s, n, 2], out.track.clone()),
        (
            "track_iters".to_string(),
            vec![out.iterations, s, n, 2],
            out.track_iters.clone(),
        ),
        ("vis".to_string(), vec![s, n], out.vis.clone()),
    ];
    if let Some(c) = &out.conf {
        v.push(("conf".to_string(), vec![s, n], c.clone()));
    }
    for (name, t) in taps.0.unwrap_or_default() {
        let mut shape = b.shape(&t);
        if matches!(
            name.as_str(),
            "track.feature_maps" | "track.iter0.transformer_input" | "track.iter0.delta"
        ) {
            shape.insert(0, 1);
        }
        v.push((name, shape, b.download(&t)?));
    }
    Ok(v)
}

type Named = (&'static str, Vec<usize>, Vec<f32>);

/// The DA-VGGT descriptors (mean-pooled, normalised, similarity) on the backend.
fn descriptor_tensors<B: Backend>(b: &B, tokens: &B::T) -> Result<Vec<Named>> {
    let names = [
        "descriptor.mean_pooled",
        "descriptor.normalized",
        "descriptor.similarity",
    ];
    let (m, n) = descriptors(b, tokens)?;
    let g = b.gram(&n)?;
    let mut out = Vec::new();
    for (name, t) in names.into_iter().zip([&m, &n, &g]) {
        out.push((name, b.shape(t), b.download(t)?));
    }
    Ok(out)
}
