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
    match a.device.open()? {
        Device::Cpu(host) => {
            let r = go(&host, &a, &cfg, &weights, &images, None);
            if let Some(p) = host.profile_report() {
                eprintln!("{p}");
            }
            r
        }
        Device::Gpu(gpu) => {
            let limit = gpu.limits.max_buffer_size;
            let r = go(&gpu, &a, &cfg, &weights, &images, Some(limit));
            if let Some(p) = gpu.profile() {
                eprintln!("{}", p.report());
            }
            r
        }
    }
}

fn go<B: Backend + DeviceMemory>(
    b: &B,
    a: &Args,
    cfg: &Config,
    weights: &Weights,
    images: &tensorfile::HostTensor,
    limit: Option<u64>,
) -> Result<()> {
    let t0 = Instant::now();
    let mut model = Vggt::new(b, cfg, weights)?;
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
    if let Some(out) = &a.dump {
        let tensors = dump_tensors(b, cfg, images, &pred, &host)?;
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
