//! `davggt track`: points of the first photo followed through the others by VGGT's track head,
//! written as `tracks.json`, `tracks.csv` and `tracks.png` in pixels of the original photos.
//!
//! Every check that needs no model (the points, the photos, the output folder, the head's
//! config) runs before the weights are read.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use davggt::io::point_tracks::{self, PointTracks};
use davggt::io::preprocess::{Batch, PreprocessOptions};
use davggt::io::query_points;
use davggt::model::{Config, Taps, TrackConfig, TrackHead, Vggt, Weights};
use davggt::ops::Backend;

use super::args::ModeArg;
use super::device::{Device, DeviceArgs};
use super::model_args::ModelArgs;
use super::track_args::TrackArgs;

/// Points a grid may ask for (64 × 64): beyond that the picture and files stop being readable.
const MAX_GRID: usize = 64;

#[derive(clap::Args)]
pub struct Args {
    /// Image files and/or one directory of images; the first is the frame the points are in.
    #[arg(required = true, num_args = 1..)]
    images: Vec<String>,
    /// Points of the first photo, in its pixels ((0, 0) is the centre of the top-left pixel):
    /// `x,y;x,y;…`, or a file (one `x,y` per line, or JSON `[[x, y], …]`).
    #[arg(long, conflicts_with = "grid")]
    points: Option<String>,
    /// Track an N×N grid over the part of the first photo the model sees.
    #[arg(long)]
    grid: Option<usize>,
    /// Output folder (created): tracks.json, tracks.csv, tracks.png.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    track: TrackArgs,
    #[command(flatten)]
    device: DeviceArgs,
    /// Preprocessing mode (the official `crop` or `pad`).
    #[arg(long, value_enum, default_value_t = ModeArg::Crop)]
    mode: ModeArg,
    /// Model input side (a multiple of 14; 518 officially).
    #[arg(long, default_value_t = 518)]
    size: usize,
    /// Seed of `--random-weights`.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(a: Args) -> Result<()> {
    // Cheap checks first.
    if a.out.is_file() {
        bail!("--out {} is a file; give a folder", a.out.display());
    }
    let given = match (&a.points, a.grid) {
        (Some(p), _) => Some(query_points::from_arg(p)?),
        (None, Some(n)) if (1..=MAX_GRID).contains(&n) => None,
        (None, Some(n)) => bail!("--grid {n}: give 1 to {MAX_GRID} points per side"),
        (None, None) => bail!("give the points to track: --points x,y;x,y;… or --grid N"),
    };
    let cfg = a.model.config()?;
    let tcfg = a.track.config(&cfg)?;
    let pre = PreprocessOptions {
        mode: a.mode.into(),
        size: a.size,
    };
    pre.validate()?;
    let paths = davggt::io::images::discover(&a.images)?;
    let batch = davggt::io::preprocess::load_and_preprocess(&paths, &pre)?;
    let first = &batch.frames[0];
    let photo_points: Vec<[f64; 2]> = match &given {
        Some(p) => p.iter().map(|q| [q[0] as f64, q[1] as f64]).collect(),
        None => {
            let [x0, y0, x1, y1] = first.visible_in_original();
            query_points::grid(a.grid.unwrap_or(1), [x0, y0, x1, y1])
                .into_iter()
                .map(|q| [q[0] as f64, q[1] as f64])
                .collect()
        }
    };
    let queries = model_queries(&batch, &photo_points)?;
    // Last of them: on first use it downloads the weights from the Hub.
    let weights_file = a.model.weights_file()?;
    let weights = a.model.weights(weights_file.as_deref(), a.seed, &cfg)?;
    let tweights = a.track.weights(&tcfg, weights_file.as_deref(), a.seed)?;
    let t0 = Instant::now();
    let out = match a.device.open()? {
        Device::Cpu(host) => go(&host, &cfg, &weights, &tcfg, &tweights, &batch, &queries)?,
        Device::Gpu(gpu) => go(&gpu, &cfg, &weights, &tcfg, &tweights, &batch, &queries)?,
    };
    let secs = t0.elapsed().as_secs_f64();
    let tracks = PointTracks::from_model(&out, &batch.frames);
    let picture = point_tracks::picture(&batch.images, batch.shape, &out);
    let json = serde_json::to_vec_pretty(&tracks.to_json())?;
    let png = davggt::view::png_bytes(&picture)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    for (name, bytes) in [
        ("tracks.json", json.as_slice()),
        ("tracks.csv", tracks.to_csv().as_bytes()),
        ("tracks.png", png.as_slice()),
    ] {
        davggt::io::atomic::write_bytes(&a.out.join(name), bytes)?;
    }
    println!(
        "tracked {} point(s) over {} frame(s) in {secs:.2} s; wrote tracks.json, tracks.csv and tracks.png to {}",
        out.points,
        out.frames,
        a.out.display()
    );
    Ok(())
}

/// The first photo's points in model-input pixels, refused when they are not numbers or fall
/// outside what the model sees of the photo.
fn model_queries(batch: &Batch, photo: &[[f64; 2]]) -> Result<Vec<[f32; 2]>> {
    let first = &batch.frames[0];
    let [w, h] = first.original_size;
    let [vx0, vy0, vx1, vy1] = first.visible_in_original();
    if photo.is_empty() {
        bail!("no points to track: --points lists none");
    }
    for (i, p) in photo.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite()) {
            bail!("point {i} ({}, {}) is not a finite number", p[0], p[1]);
        }
        let inside = |lo: f64, v: f64, hi: f64| v + 0.5 >= lo && v + 0.5 <= hi;
        if !inside(0.0, p[0], w as f64) || !inside(0.0, p[1], h as f64) {
            bail!(
                "point {i} ({}, {}) lies outside the first photo ({}, {w}×{h} pixels)",
                p[0],
                p[1],
                first.path.display()
            );
        }
        if !inside(vx0, p[0], vx1) || !inside(vy0, p[1], vy1) {
            bail!(
                "point {i} ({}, {}) lies in a part of the first photo the model does not see (it sees x {:.1}..{:.1}, y {:.1}..{:.1} after the crop); use --mode pad to keep the whole photo",
                p[0],
                p[1],
                vx0 - 0.5,
                vx1 - 0.5,
                vy0 - 0.5,
                vy1 - 0.5
            );
        }
    }
    let q: Vec<[f32; 2]> = photo
        .iter()
        .map(|&p| point_tracks::photo_to_model(first, p))
        .collect();
    TrackHead::<davggt::ops::cpu::Cpu>::check_queries(&q, batch.shape[2], batch.shape[3])?;
    Ok(q)
}

fn go<B: Backend>(
    b: &B,
    cfg: &Config,
    weights: &Weights,
    tcfg: &TrackConfig,
    tweights: &Weights,
    batch: &Batch,
    queries: &[[f32; 2]],
) -> Result<davggt::model::TrackOutputs> {
    let mut model = Vggt::new(b, cfg, weights)?;
    model.opts.also_keep = tcfg.intermediate_layer_idx.to_vec();
    let head = TrackHead::new(b, tweights, tcfg)?;
    model.check_images(&batch.shape)?;
    let x = b.upload(&batch.images, &batch.shape)?;
    let pred = model.forward(b, &x)?;
    head.forward(
        b,
        &pred,
        cfg.aggregator.patch_start_idx(),
        queries,
        &mut Taps::off(),
    )
}
