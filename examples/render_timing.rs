//! Times `davggt::view::render_image` on a synthetic cloud (default 1 million points, 10
//! cameras) at 960×720, for the figures in the README. Run:
//! `cargo run --example render_timing -- [POINTS]`.

use std::time::Instant;

use davggt::view::scene_data::{FrameCamera, Points};
use davggt::view::{ColorMode, RenderOptions, SceneData, Style, ViewChoice, render_image};
use glam::{DMat3, DVec3};

fn main() -> anyhow::Result<()> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(1_000_000);
    // A deterministic blob in front of the cameras (no RNG crate needed).
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let mut points = Points::default();
    let (mut conf, mut frame) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for i in 0..n {
        points.xyz.push([2.0 * next(), next(), 6.0 + next()]);
        let c = (next() * 127.0 + 128.0) as u8;
        points.rgb.push([c, 255 - c, 128]);
        conf.push(1.0 + 5.0 * (next() + 1.0));
        frame.push((i % 10) as u32);
    }
    points.conf = Some(conf);
    points.frame = Some(frame);
    let cameras = (0..10)
        .map(|i| FrameCamera {
            rotation: DMat3::IDENTITY,
            translation: DVec3::new(1.5 - 0.3 * i as f64, 0.0, 0.0),
            intrinsic: [[500.0, 0.0, 479.5], [0.0, 500.0, 359.5], [0.0, 0.0, 1.0]],
            width: 960,
            height: 720,
        })
        .collect();
    let scene = SceneData {
        dir: "synthetic".into(),
        points,
        cameras,
    };
    let gpu = davggt::Gpu::new_headless(Default::default())?;
    println!("{n} points at 960×720 on {}", gpu.info.name);
    for (label, view, point_size, color) in [
        (
            "preview, 2 px squares, rgb",
            ViewChoice::Preview,
            2.0,
            ColorMode::Rgb,
        ),
        (
            "preview, 1 px points, rgb",
            ViewChoice::Preview,
            1.0,
            ColorMode::Rgb,
        ),
        (
            "camera 0, 2 px squares, confidence",
            ViewChoice::Camera(0),
            2.0,
            ColorMode::Confidence,
        ),
    ] {
        let opts = RenderOptions {
            view,
            size: Some((960, 720)),
            point_size,
            style: Style {
                color,
                ..Default::default()
            },
        };
        let mut times = Vec::new();
        for _ in 0..3 {
            let t = Instant::now();
            render_image(&gpu.device, &gpu.queue, &scene, &opts)?;
            times.push(t.elapsed().as_secs_f64());
        }
        let best = times.iter().copied().fold(f64::INFINITY, f64::min);
        println!("{label}: best of 3 {best:.3} s (all: {times:.3?})");
    }
    Ok(())
}
