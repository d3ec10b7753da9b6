//! The model on the chosen device behind a `ChunkModel`, for the commands that run chunks
//! (`reconstruct`, `plan`, `run-chunk`).

use anyhow::Result;
use davggt::model::{Config, TrackConfig, TrackHead, Vggt, Weights};
use davggt::ops::host::Host;
use davggt::pipeline::{ChunkBackend, ChunkModel, FrameSource, TokensOnly, VggtChunkModel};
use davggt::scene::ImageSize;

use super::device::{Device, DeviceArgs};

/// A track head to run in every chunk, on `queries` of each chunk's first frame.
pub struct TrackerSpec {
    pub cfg: TrackConfig,
    pub weights: Weights,
    pub queries: Vec<[f32; 2]>,
}

/// Opens the device, builds VGGT on it over `source` (with the track head of `tracker` when
/// given) and hands it to `f`; `largest_pass` (the
/// most frames one VGGT pass takes) is refused now if it cannot fit, rather than mid-run.
/// `f` is also told the device in words (another device gives other bits).
pub fn with_chunk_model<R>(
    device: &DeviceArgs,
    cfg: &Config,
    weights: &Weights,
    source: Box<dyn FrameSource>,
    largest_pass: usize,
    tracker: Option<TrackerSpec>,
    f: impl FnOnce(&mut dyn ChunkModel, &str) -> Result<R>,
) -> Result<R> {
    let f16 = if device.f16_weights {
        ", f16 weights"
    } else {
        ""
    };
    Ok(match device.open()? {
        Device::Cpu(host) => {
            let profiled = host.clone();
            let name = format!("cpu{f16}");
            let r = build::<Host, R>(
                host,
                cfg,
                weights,
                source,
                None,
                largest_pass,
                tracker,
                &name,
                f,
            )?;
            if let Some(p) = profiled.profile_report() {
                eprintln!("{p}");
            }
            r
        }
        Device::Gpu(gpu) => {
            let limit = gpu.limits.max_buffer_size;
            let name = format!("gpu: {} ({:?}){f16}", gpu.info.name, gpu.info.backend);
            let profiled = gpu.clone();
            let r = build(
                gpu,
                cfg,
                weights,
                source,
                Some(limit),
                largest_pass,
                tracker,
                &name,
                f,
            )?;
            if let Some(p) = profiled.profile() {
                eprintln!("{}", p.report());
            }
            r
        }
    })
}

#[allow(clippy::too_many_arguments)]
fn build<B: ChunkBackend, R>(
    backend: B,
    cfg: &Config,
    weights: &Weights,
    source: Box<dyn FrameSource>,
    limit: Option<u64>,
    largest_pass: usize,
    tracker: Option<TrackerSpec>,
    name: &str,
    f: impl FnOnce(&mut dyn ChunkModel, &str) -> Result<R>,
) -> Result<R> {
    let model = checked_vggt(&backend, cfg, weights, limit, largest_pass, source.size())?;
    let mut chunk_model = VggtChunkModel::new(backend, model, source)?;
    if let Some(t) = tracker {
        let head = TrackHead::new(&chunk_model.backend, &t.weights, &t.cfg)?;
        chunk_model = chunk_model.with_tracker(head, t.queries)?;
    }
    f(&mut chunk_model, name)
}

/// VGGT on `backend`, its passes of up to `largest_pass` frames of `size` checked to fit.
fn checked_vggt<B: ChunkBackend>(
    backend: &B,
    cfg: &Config,
    weights: &Weights,
    limit: Option<u64>,
    largest_pass: usize,
    size: ImageSize,
) -> Result<Vggt<B>> {
    let mut model = Vggt::new(backend, cfg, weights)?;
    model.opts.max_tensor_bytes = limit;
    model.check_sizes(largest_pass, size.height, size.width)?;
    Ok(model)
}

/// A chunk worker's model: the GPU `device` names (its own budget) with its own upload of the
/// weights, over `frames` frames of `size` it reads from the token cache only.
pub fn open_chunk_worker(
    device: &DeviceArgs,
    cfg: &Config,
    weights: &Weights,
    frames: usize,
    size: ImageSize,
    largest_pass: usize,
) -> Result<Box<dyn ChunkModel>> {
    let gpu = device.gpu()?;
    let limit = gpu.limits.max_buffer_size;
    let model = checked_vggt(&gpu, cfg, weights, Some(limit), largest_pass, size)?;
    Ok(Box::new(VggtChunkModel::new(
        gpu,
        model,
        Box::new(TokensOnly { frames, size }),
    )?))
}
