//! `davggt view`: a results folder in a window (points and camera frustums, orbit / pan / zoom,
//! the view through each camera, a live confidence filter). `--screenshot-after` and `--frames`
//! let a script (or a test under Xvfb) check what the window draws and how fast.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Result, bail};
use davggt::view::{RenderOptions, SceneData, ViewChoice};

use super::render::{ViewArgs, picture_size};
use super::view_window::WindowOptions;

#[derive(clap::Args)]
pub struct Args {
    /// A results folder written by `davggt reconstruct` (its points.ply and cameras.json; the
    /// depth maps are never read).
    results: PathBuf,
    /// Window width in pixels (default: 960, or the photo's shape within 1280×960 with
    /// --camera).
    #[arg(long)]
    width: Option<u32>,
    /// Window height in pixels (default: 720, or as for --width).
    #[arg(long)]
    height: Option<u32>,
    #[command(flatten)]
    view: ViewArgs,
    /// After SECONDS, write the next frame's scene (without the controls) to FILE as a PNG.
    #[arg(long, num_args = 2, value_names = ["SECONDS", "FILE"])]
    screenshot_after: Option<Vec<String>>,
    /// Close the window once the screenshot is written.
    #[arg(long, requires = "screenshot_after")]
    exit: bool,
    /// Draw N frames as fast as they come while turning around the scene, print their times
    /// and close.
    #[arg(long, value_name = "N", conflicts_with = "screenshot_after")]
    frames: Option<u32>,
}

/// The largest window a `--camera` view opens without --width or --height.
const MAX_DEFAULT_WINDOW: (u32, u32) = (1280, 960);

fn screenshot(v: &[String]) -> Result<(Duration, PathBuf)> {
    let [seconds, file] = v else {
        bail!("--screenshot-after takes SECONDS and FILE");
    };
    let s: f64 = seconds
        .parse()
        .ok()
        .filter(|s: &f64| s.is_finite() && *s >= 0.0)
        .ok_or_else(|| {
            anyhow::anyhow!("--screenshot-after {seconds:?} is not a number of seconds")
        })?;
    let file = PathBuf::from(file);
    if file.is_dir() {
        bail!(
            "--screenshot-after: {} is a folder; give a .png file path",
            file.display()
        );
    }
    Ok((Duration::from_secs_f64(s), file))
}

pub fn run(a: Args) -> Result<()> {
    a.view.check()?;
    let screenshot = a.screenshot_after.as_deref().map(screenshot).transpose()?;
    if a.frames == Some(0) {
        bail!("--frames must be at least 1");
    }
    let scene = SceneData::open(&a.results)?;
    let view = a.view.choice();
    let default = match view {
        ViewChoice::Camera(k) => {
            // The same refusal of a missing frame as `render`'s.
            let probe = RenderOptions {
                view,
                ..Default::default()
            };
            let c = probe.camera(&scene).map(|_| scene.cameras[k])?;
            let (mw, mh) = MAX_DEFAULT_WINDOW;
            let s = f64::min(
                1.0,
                f64::min(mw as f64 / c.width as f64, mh as f64 / c.height as f64),
            );
            (
                ((c.width as f64 * s).round() as u32).max(1),
                ((c.height as f64 * s).round() as u32).max(1),
            )
        }
        _ => davggt::view::render::DEFAULT_SIZE,
    };
    let size = picture_size(a.width, a.height, default)?.unwrap_or(default);
    super::view_window::run(
        scene,
        WindowOptions {
            view,
            size,
            point_size: a.view.point_size,
            style: a.view.style(),
            screenshot,
            exit_after_screenshot: a.exit,
            timed_frames: a.frames,
            adapter: super::device::adapter_from_env(),
        },
    )
}
