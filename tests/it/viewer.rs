//! `davggt view`: the viewer's library half (the live confidence filter, the navigation, the
//! live drawing against `render_image`) headless on lavapipe, and the window itself under Xvfb,
//! its screenshot against `davggt render` of the same view.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use davggt::view::render::OFFSCREEN_FORMAT;
use davggt::view::{
    ColorMode, LiveScene, Navigator, RenderOptions, SceneData, Style, ViewCamera, ViewChoice,
    render_image,
};
use glam::{DVec2, DVec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{self, davggt, davggt_cmd};
use crate::render::{Pt, behind, fails_naming, main_camera, numpy_percentile, write_results};

/// A cloud in front of the main camera (random pixels at random depths, colours, confidences
/// with ties and a few that are not numbers, two frames), seen by it and a camera behind it.
fn cloud_results(dir: &Path, n: usize, seed: u64) {
    let cam = main_camera();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pts: Vec<Pt> = (0..n)
        .map(|i| {
            let p = DVec2::new(
                rng.random::<f64>() * cam.size.0 as f64 - 0.5,
                rng.random::<f64>() * cam.size.1 as f64 - 0.5,
            );
            let d = 2.0 + 4.0 * rng.random::<f64>();
            let rgb = [rng.random(), rng.random(), rng.random()];
            let conf = match i % 50 {
                0 => f32::NAN,
                // Ties: a tenth of the points share one confidence.
                1..=5 => 1.5,
                _ => 1.0 + 2.0 * rng.random::<f32>(),
            };
            (cam.unproject(p, d), rgb, conf, (i % 2) as u32)
        })
        .collect();
    write_results(dir, &pts, &[cam, behind(&cam)]);
}

/// How many pixels of `want` are drawn (not background), and how many of `got` differ from it.
fn compare(got: &image::RgbaImage, want: &image::RgbaImage) -> (usize, usize) {
    let background = davggt::view::render::BACKGROUND;
    let lit = want.pixels().filter(|p| p.0 != background).count();
    let differ = got
        .pixels()
        .zip(want.pixels())
        .filter(|(a, b)| a != b)
        .count();
    (lit, differ)
}

fn positions(v: impl Iterator<Item = [f32; 3]>) -> Vec<[u32; 3]> {
    let mut v: Vec<[u32; 3]> = v.map(|p| p.map(f32::to_bits)).collect();
    v.sort();
    v
}

/// The live filter draws exactly the points at or above the percentile (computed here as numpy
/// does), whatever the order it holds them in.
#[test]
fn live_filter_draws_exactly_the_points_at_or_above_the_percentile() {
    let Some(gpu) = common::gpu() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    cloud_results(t.path(), 3000, 1);
    let scene = SceneData::open(t.path()).unwrap();
    let conf = scene.points.conf.clone().unwrap();
    let original = scene.points.xyz.clone();
    let mut live = LiveScene::new(&gpu.device, OFFSCREEN_FORMAT, scene, Style::default()).unwrap();
    assert_eq!(
        live.drawn_points(),
        original.len(),
        "no filter: every point"
    );
    for color in [ColorMode::Rgb, ColorMode::Confidence] {
        for p in [0.0, 10.0, 33.3, 50.0, 90.0, 99.9, 100.0] {
            let style = Style {
                color,
                conf_percentile: Some(p),
                hide_frustum: None,
            };
            live.set_style(&gpu.device, style).unwrap();
            let t = numpy_percentile(&conf, p);
            let want = positions(
                original
                    .iter()
                    .zip(&conf)
                    .filter(|(_, c)| **c >= t)
                    .map(|(x, _)| *x),
            );
            let held = &live.scene().points;
            let got = positions(live.drawn().map(|i| held.xyz[i]));
            assert_eq!(got.len(), want.len(), "{color:?} at {p}: how many");
            assert_eq!(got, want, "{color:?} at {p}: which");
            assert!(
                live.drawn().all(|i| held.conf.as_ref().unwrap()[i] >= t),
                "{color:?} at {p}: a point below the threshold"
            );
        }
    }
    // A budget draws the most confident of the points kept, and only as many as it allows.
    live.set_style(
        &gpu.device,
        Style {
            conf_percentile: Some(20.0),
            ..Style::default()
        },
    )
    .unwrap();
    let kept = live.drawn();
    live.set_point_budget(Some(500));
    let drawn = live.drawn();
    assert_eq!(drawn.len(), 500);
    let held = live.scene().points.conf.clone().unwrap();
    let least_drawn = drawn.clone().map(|i| held[i]).fold(f32::INFINITY, f32::min);
    let most_left = (kept.start..drawn.start)
        .map(|i| held[i])
        .fold(f32::NEG_INFINITY, f32::max);
    assert!(
        most_left <= least_drawn,
        "{most_left} left out, {least_drawn} drawn"
    );
    live.set_point_budget(Some(kept.len() + 10));
    assert_eq!(
        live.drawn(),
        kept,
        "a budget above the kept points draws them all"
    );
    live.set_point_budget(None);
    assert_eq!(live.drawn(), kept);

    // A scene whose points carry no confidence cannot be filtered by it.
    let d = tempfile::tempdir().unwrap();
    write_results(d.path(), &[], &[main_camera()]);
    let mut scene = SceneData::open(d.path()).unwrap();
    scene.points.conf = None;
    let mut bare = LiveScene::new(&gpu.device, OFFSCREEN_FORMAT, scene, Style::default()).unwrap();
    let err = bare
        .set_style(
            &gpu.device,
            Style {
                conf_percentile: Some(50.0),
                ..Style::default()
            },
        )
        .unwrap_err();
    assert!(
        format!("{err:#}").contains("no confidence property"),
        "{err:#}"
    );
}

/// A cloud big enough for the bounds to sample it with a stride: the live scene's bounds (and
/// so its frustums' size) are those of the scene as read, not of its confidence order.
#[test]
fn live_bounds_are_those_of_the_scene_as_read() {
    let Some(gpu) = common::gpu() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    cloud_results(t.path(), 450_000, 6);
    let scene = SceneData::open(t.path()).unwrap();
    let want = davggt::view::Bounds::of_scene(&scene).centre;
    let live = LiveScene::new(&gpu.device, OFFSCREEN_FORMAT, scene, Style::default()).unwrap();
    let sorted = davggt::view::Bounds::of_scene(live.scene()).centre;
    assert_ne!(sorted, want, "the sample differs in confidence order");
    assert_eq!(live.centre(), want);
}

/// What the window draws (the live scene seen through the navigator's camera) is what
/// `render_image` draws for the same view, pixel for pixel.
#[test]
fn live_drawing_matches_the_headless_render_of_the_same_view() {
    let Some(gpu) = common::gpu() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    cloud_results(t.path(), 2000, 2);
    let cases = [
        (ViewChoice::Camera(0), (160, 120), ColorMode::Rgb, None, 1.0),
        (
            ViewChoice::Preview,
            (200, 150),
            ColorMode::Frame,
            Some(25.0),
            2.0,
        ),
        (
            ViewChoice::Orbit {
                azimuth: -35.0,
                elevation: 12.0,
            },
            (180, 180),
            ColorMode::Confidence,
            Some(60.0),
            3.0,
        ),
    ];
    for (view, size, color, conf_percentile, point_size) in cases {
        let scene = SceneData::open(t.path()).unwrap();
        let mut style = Style {
            color,
            conf_percentile,
            hide_frustum: None,
        };
        let want = render_image(
            &gpu.device,
            &gpu.queue,
            &scene,
            &RenderOptions {
                view,
                size: Some(size),
                point_size,
                style,
            },
        )
        .unwrap();
        let nav = Navigator::new(&scene, view, size).unwrap();
        style.hide_frustum = nav.through();
        let mut live = LiveScene::new(&gpu.device, OFFSCREEN_FORMAT, scene, style).unwrap();
        live.set_view(&gpu.queue, &nav.camera(size.0, size.1), size, point_size);
        let got = live
            .render_offscreen(&gpu.device, &gpu.queue, size)
            .unwrap();
        let (lit, differ) = compare(&got, &want);
        assert!(lit > 200, "{view:?}: only {lit} pixels drawn");
        assert_eq!(differ, 0, "{view:?}: {differ} of {lit} drawn pixels differ");
    }
}

fn assert_near(a: DVec3, b: DVec3, tol: f64, what: &str) {
    assert!((a - b).length() < tol, "{what}: {a} vs {b}");
}

/// Looking through a camera, turning away, next / previous, panning, zooming and fitting move
/// the view as they say.
#[test]
fn navigation_moves_the_view_as_each_control_says() {
    let t = tempfile::tempdir().unwrap();
    cloud_results(t.path(), 500, 3);
    let scene = SceneData::open(t.path()).unwrap();
    let size = (200, 150);
    let mut nav = Navigator::new(&scene, ViewChoice::Preview, size).unwrap();
    let preview = ViewCamera::preview(&scene, size.0, size.1);
    assert_eq!(nav.camera(size.0, size.1), preview, "starts at the preview");

    // Through camera 1: its pose, its photo fitted into the window without distortion.
    nav.look_through(1).unwrap();
    let cam1 = scene.cameras[1];
    let through = nav.camera(size.0, size.1);
    assert_eq!(through.rotation, cam1.rotation);
    let k = cam1.intrinsic;
    let s = f64::min(200.0 / 160.0, 150.0 / 120.0);
    assert!((through.pinhole.fx - k[0][0] * s).abs() < 1e-9);
    assert!((through.pinhole.fy - k[1][1] * s).abs() < 1e-9);
    // Starting to turn from there: the orbit stands at the camera, looking its way.
    nav.turn(0.0, 0.0);
    assert_eq!(nav.through(), None);
    let orbit = nav.camera(size.0, size.1);
    assert_near(orbit.centre(), cam1.center(), 1e-9, "orbit eye at camera 1");
    assert_near(
        orbit.rotation.row(2),
        cam1.rotation.row(2),
        1e-9,
        "looking its way",
    );

    // Next and previous wrap around the two frames.
    nav.next_camera();
    assert_eq!(nav.through(), Some(0), "next from an orbit: the first");
    nav.next_camera();
    assert_eq!(nav.through(), Some(1));
    nav.next_camera();
    assert_eq!(nav.through(), Some(0), "wraps");
    nav.previous_camera();
    assert_eq!(nav.through(), Some(1), "wraps back");
    assert!(nav.look_through(2).is_err(), "frame 2 does not exist");

    // Turning by a drag: azimuth and elevation by 0.3° a pixel.
    let mut nav = Navigator::new(&scene, ViewChoice::Preview, size).unwrap();
    nav.turn(-100.0, 50.0);
    let turned = ViewCamera::orbit(
        &scene.cameras[0],
        davggt::view::Bounds::of_scene(&scene),
        30.0,
        45.0,
        size.0,
        size.1,
    );
    let c = nav.camera(size.0, size.1);
    assert_near(c.centre(), turned.centre(), 1e-9, "turned eye");
    assert_near(
        c.rotation.row(2),
        turned.rotation.row(2),
        1e-12,
        "turned view",
    );

    // Panning: what is at the target follows the pointer.
    let target = nav.target;
    let before = c.project(target).unwrap();
    nav.pan(17.0, -9.0, size);
    let after = nav.camera(size.0, size.1).project(target).unwrap();
    assert!(
        (after - before - DVec2::new(17.0, -9.0)).length() < 1e-6,
        "{before} → {after}"
    );

    // Zooming scales the distance; fitting brings back the whole scene from the same side.
    let d = nav.distance;
    nav.zoom(0.5);
    assert!((nav.distance - 0.5 * d).abs() < 1e-12 * d);
    nav.fit(size);
    let fitted = nav.camera(size.0, size.1);
    assert_near(
        fitted.centre(),
        turned.centre(),
        1e-9,
        "fit: the turned orbit again",
    );
}

/// Bad folders and options are refused before any window opens, naming what is wrong.
#[test]
fn view_refuses_bad_folders_and_options_naming_them() {
    let t = tempfile::tempdir().unwrap();
    let missing = t.path().join("nothing");
    fails_naming(&["view", missing.to_str().unwrap()], "does not exist");
    let empty = t.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    fails_naming(
        &["view", empty.to_str().unwrap()],
        &empty.join("points.ply").display().to_string(),
    );
    let good = t.path().join("good");
    cloud_results(&good, 50, 4);
    let g = good.to_str().unwrap();
    fails_naming(&["view", g, "--camera", "5"], "camera 5 does not exist");
    fails_naming(
        &["view", g, "--screenshot-after", "soon", "x.png"],
        "is not a number of seconds",
    );
    fails_naming(
        &["view", g, "--conf-percentile", "120"],
        "--conf-percentile",
    );
    fails_naming(&["view", g, "--frames", "0"], "--frames");
    // No display at all: a clear error, not a crash.
    let o = davggt_cmd()
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("WAYLAND_SOCKET")
        .args(["view", g])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("needs a display"), "{err}");
}

/// A private X server for one test, stopped when dropped.
struct Xvfb {
    child: Child,
    display: String,
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts Xvfb on a display number no other server holds. `None` (a loud skip) when Xvfb is not
/// installed; under `CI=true` that fails instead (`.ci/run` installs it).
fn start_xvfb() -> Option<Xvfb> {
    let found = Command::new("Xvfb")
        .arg("-help")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok();
    if !found {
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("Xvfb is not installed under CI=true (Debian's xvfb package)");
        }
        eprintln!("SKIPPED: Xvfb is not installed (apt-get install xvfb), no window test");
        return None;
    }
    let base = 300 + std::process::id() % 500;
    for n in base..base + 50 {
        let socket = PathBuf::from(format!("/tmp/.X11-unix/X{n}"));
        let lock = PathBuf::from(format!("/tmp/.X{n}-lock"));
        if socket.exists() || lock.exists() {
            continue;
        }
        let display = format!(":{n}");
        let child = Command::new("Xvfb")
            .args([&display, "-screen", "0", "640x480x24", "-nolisten", "tcp"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("starting Xvfb");
        let mut x = Xvfb { child, display };
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(10) {
            if socket.exists() {
                return Some(x);
            }
            if let Ok(Some(_)) = x.child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        drop(x);
    }
    panic!("Xvfb did not start on any display from :{base}");
}

/// Runs `cmd` to completion within `limit`, killing it past that.
fn run_within(mut cmd: Command, limit: Duration) -> std::process::Output {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting davggt view");
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!(
                "davggt view ran past {limit:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn png(p: &Path) -> image::RgbaImage {
    image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_rgba8()
}

/// The window under Xvfb: `--screenshot-after … --exit` writes what its surface shows (the
/// scene, read back before the controls are drawn over it), and that is `davggt render` of the
/// same view and size. Tolerance: at most 0.5% of the pixels may differ. Where two points' squares
/// meet at the same depth (as rounded), the first drawn keeps the pixel, and the window draws in
/// confidence order, `render` in the file's: on a dense 50,000-point cloud 0.02% of the pixels
/// differ so, and none once the file itself is in confidence order. Here none are expected; the
/// count seen is printed.
#[test]
fn window_screenshot_matches_the_headless_render_under_xvfb() {
    if common::gpu().is_none() {
        return;
    }
    let Some(x) = start_xvfb() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let results = t.path().join("results");
    cloud_results(&results, 3000, 5);
    let r = results.to_str().unwrap();
    let views: [&[&str]; 2] = [
        &[
            "--orbit",
            "25,20",
            "--color",
            "frame",
            "--conf-percentile",
            "30",
        ],
        &["--camera", "0", "--point-size", "1"],
    ];
    for (i, view) in views.iter().enumerate() {
        let shot = t.path().join(format!("shot{i}.png"));
        let want = t.path().join(format!("render{i}.png"));
        let mut cmd = davggt_cmd();
        cmd.env("DISPLAY", &x.display)
            .env_remove("WAYLAND_DISPLAY")
            .args(["view", r, "--width", "160", "--height", "120"])
            .args(*view)
            .args([
                "--screenshot-after",
                "0.3",
                shot.to_str().unwrap(),
                "--exit",
            ]);
        let o = run_within(cmd, Duration::from_secs(120));
        assert!(
            o.status.success(),
            "davggt view {view:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let out = davggt(
            &[
                &["render", r, "--out", want.to_str().unwrap()][..],
                &["--width", "160", "--height", "120"],
                view,
            ]
            .concat(),
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let (got, want) = (png(&shot), png(&want));
        assert_eq!(got.dimensions(), want.dimensions(), "{view:?}: size");
        let (lit, differ) = compare(&got, &want);
        assert!(lit > 1000, "{view:?}: only {lit} pixels drawn");
        eprintln!("{view:?}: {differ} of {} pixels differ", got.len() / 4);
        assert!(
            differ * 200 <= (got.width() * got.height()) as usize,
            "{view:?}: {differ} pixels differ from the headless render"
        );
    }
}
