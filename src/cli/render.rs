//! `davggt render`: a picture of a results folder (points and camera frustums) as a PNG, drawn
//! headless on a GPU adapter (lavapipe will do); and the `preview.png` every `reconstruct`
//! writes.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use davggt::view::{ColorMode, RenderOptions, SceneData, Style, ViewChoice};
use davggt::{Gpu, GpuOptions};

#[derive(clap::Args)]
pub struct Args {
    /// A results folder written by `davggt reconstruct` (its points.ply and cameras.json).
    results: PathBuf,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Picture width in pixels (default: the photo's with --camera, else 960).
    #[arg(long)]
    width: Option<u32>,
    /// Picture height in pixels (default: the photo's with --camera, else 720).
    #[arg(long)]
    height: Option<u32>,
    #[command(flatten)]
    view: ViewArgs,
}

/// What is seen and how: shared by `render` and `view`.
#[derive(clap::Args)]
pub struct ViewArgs {
    /// Look through frame K's camera (its pose and intrinsics, at its photo's size).
    #[arg(long, value_name = "K", conflicts_with = "orbit")]
    pub camera: Option<usize>,
    /// Look at the scene's centre from azimuth AZ and elevation EL in degrees, in the first
    /// camera's frame (0,0: along its view; positive EL from above). Default: 0,30.
    #[arg(long, value_name = "AZ,EL", value_parser = parse_orbit, allow_hyphen_values = true)]
    pub orbit: Option<(f64, f64)>,
    /// Side of each point's square in pixels (1: single pixels).
    #[arg(long, default_value_t = 2.0, value_name = "PX")]
    pub point_size: f32,
    /// Point colours: the photo's, one per frame (as its frustum), or by confidence rank.
    #[arg(long, value_enum, default_value_t = ColorArg::Rgb)]
    pub color: ColorArg,
    /// Leave out the points below this percentile (0–100) of confidence.
    #[arg(long, value_name = "P")]
    pub conf_percentile: Option<f64>,
}

impl ViewArgs {
    /// Checks the numbers given, naming the option that is wrong.
    pub fn check(&self) -> Result<()> {
        if let Some(p) = self.conf_percentile
            && !(0.0..=100.0).contains(&p)
        {
            bail!("--conf-percentile {p} is not within 0–100");
        }
        if !(self.point_size.is_finite() && self.point_size >= 1.0) {
            bail!("--point-size {} is not at least 1 pixel", self.point_size);
        }
        Ok(())
    }

    pub fn choice(&self) -> ViewChoice {
        match (self.camera, self.orbit) {
            (Some(k), _) => ViewChoice::Camera(k),
            (None, Some((azimuth, elevation))) => ViewChoice::Orbit { azimuth, elevation },
            (None, None) => ViewChoice::Preview,
        }
    }

    pub fn style(&self) -> Style {
        Style {
            color: self.color.into(),
            conf_percentile: self.conf_percentile,
            hide_frustum: None,
        }
    }
}

/// The picture's size from `--width` and `--height`, either or both missing: one side given, the
/// other keeps the aspect of `default`.
pub fn picture_size(
    width: Option<u32>,
    height: Option<u32>,
    default: (u32, u32),
) -> Result<Option<(u32, u32)>> {
    if width == Some(0) || height == Some(0) {
        bail!("--width and --height must be at least 1");
    }
    let (dw, dh) = default;
    Ok(match (width, height) {
        (None, None) => None,
        (Some(w), Some(h)) => Some((w, h)),
        (Some(w), None) => Some((
            w,
            ((w as f64 * dh as f64 / dw as f64).round() as u32).max(1),
        )),
        (None, Some(h)) => Some((
            ((h as f64 * dw as f64 / dh as f64).round() as u32).max(1),
            h,
        )),
    })
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ColorArg {
    Rgb,
    Frame,
    Confidence,
}

impl From<ColorArg> for ColorMode {
    fn from(c: ColorArg) -> Self {
        match c {
            ColorArg::Rgb => ColorMode::Rgb,
            ColorArg::Frame => ColorMode::Frame,
            ColorArg::Confidence => ColorMode::Confidence,
        }
    }
}

fn parse_orbit(s: &str) -> std::result::Result<(f64, f64), String> {
    let bad = || format!("{s:?} is not AZ,EL in degrees (e.g. 45,30)");
    let (a, e) = s.split_once(',').ok_or_else(bad)?;
    let a: f64 = a.trim().parse().map_err(|_| bad())?;
    let e: f64 = e.trim().parse().map_err(|_| bad())?;
    if !a.is_finite() || !e.is_finite() {
        return Err(bad());
    }
    Ok((a, e))
}

/// The preview's size: small enough to draw in a moment after any run.
pub const PREVIEW_SIZE: (u32, u32) = (640, 480);
/// The preview's file name in the results folder.
pub const PREVIEW_FILE: &str = "preview.png";
/// The most points the preview draws (about seven per pixel of [`PREVIEW_SIZE`]): a larger
/// cloud is thinned evenly, so a scene of thousands of frames previews in bounded memory.
pub const PREVIEW_MAX_POINTS: usize = 1 << 21;

/// A headless GPU for drawing, on the adapter `DAVGGT_ADAPTER` names if any.
fn open_gpu() -> Result<Gpu> {
    Ok(Gpu::new_headless(GpuOptions {
        adapter: super::device::adapter_from_env(),
        ..Default::default()
    })?)
}

pub fn run(a: Args) -> Result<()> {
    if a.out.is_dir() {
        bail!(
            "--out {} is a folder; give a .png file path",
            a.out.display()
        );
    }
    a.view.check()?;
    let scene = SceneData::open(&a.results)?;
    let view = a.view.choice();
    let opts = RenderOptions {
        view,
        size: None,
        point_size: a.view.point_size,
        style: a.view.style(),
    };
    let default = match view {
        ViewChoice::Camera(k) => {
            let c = opts.camera(&scene).map(|_| scene.cameras[k])?;
            (c.width, c.height)
        }
        _ => davggt::view::render::DEFAULT_SIZE,
    };
    let size = picture_size(a.width, a.height, default)?;
    let opts = RenderOptions { size, ..opts };
    let gpu = open_gpu().context("davggt render draws on a GPU adapter")?;
    let t = std::time::Instant::now();
    let picture = davggt::view::render_image(&gpu.device, &gpu.queue, &scene, &opts)?;
    let seconds = t.elapsed().as_secs_f64();
    davggt::io::atomic::write_bytes(&a.out, &davggt::view::png_bytes(&picture)?)?;
    println!(
        "wrote {} ({}×{}, {} point(s), {:.2} s on {})",
        a.out.display(),
        picture.width(),
        picture.height(),
        scene.points.len(),
        seconds,
        gpu.info.name
    );
    Ok(())
}

/// Draws `results/preview.png` (the default view at [`PREVIEW_SIZE`]) on `gpu`, or on a GPU
/// adapter opened for it when the run had none. Returns the file name written.
pub fn write_preview(results: &Path, gpu: Option<&Gpu>) -> Result<&'static str> {
    let opened;
    let gpu = match gpu {
        Some(g) => g,
        None => {
            opened = open_gpu()?;
            &opened
        }
    };
    let scene = SceneData::open_sampled(results, Some(PREVIEW_MAX_POINTS))?;
    let opts = RenderOptions {
        size: Some(PREVIEW_SIZE),
        ..RenderOptions::default()
    };
    let picture = davggt::view::render_image(&gpu.device, &gpu.queue, &scene, &opts)?;
    davggt::io::atomic::write_bytes(
        &results.join(PREVIEW_FILE),
        &davggt::view::png_bytes(&picture)?,
    )?;
    Ok(PREVIEW_FILE)
}
