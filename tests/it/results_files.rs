//! What a results folder is to the programs and people after davggt: file modes from the umask,
//! `transforms.json` paths that survive a move, named sizes, the files `cameras.json` lists, zero
//! padding in the maps, and a clean stderr.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

use crate::common::readers::read_npy;
use crate::common::{davggt_cmd, json, tiny};

fn samples() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample")
}

/// `davggt reconstruct` with the tiny model at 56 px (on the CPU backend unless `extra` names a
/// device), as `cmd` prepares it.
fn tiny_reconstruct(mut cmd: Command, images: &Path, out: &Path, extra: &[&str]) -> Option<Output> {
    let (cfg, w) = tiny()?;
    cmd.arg("reconstruct")
        .arg(images)
        .arg("--config")
        .arg(cfg)
        .arg("--weights")
        .arg(w)
        .arg("--out")
        .arg(out)
        .args(["--size", "56", "--no-progress"])
        .args(extra);
    if !extra.contains(&"--device") {
        cmd.args(["--device", "cpu"]);
    }
    Some(cmd.output().expect("running davggt"))
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "davggt failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The first `n` photos of the sample scene, copied into `dir/photos`.
fn photos(dir: &Path, n: usize) -> PathBuf {
    let p = dir.join("photos");
    std::fs::create_dir_all(&p).unwrap();
    for i in 0..n {
        let name = format!("view_{i}.png");
        std::fs::copy(samples().join(&name), p.join(&name)).unwrap();
    }
    p
}

#[cfg(unix)]
fn modes_under(dir: &Path) -> Vec<(PathBuf, u32, bool)> {
    use std::os::unix::fs::PermissionsExt;
    let mut v = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let e = e.unwrap();
            let m = e.metadata().unwrap();
            v.push((e.path(), m.permissions().mode() & 0o777, m.is_dir()));
            if m.is_dir() {
                stack.push(e.path());
            }
        }
    }
    v
}

#[cfg(unix)]
#[test]
fn output_modes_follow_the_umask() {
    use std::os::unix::process::CommandExt;
    let tmp = tempfile::tempdir().unwrap();
    let images = photos(tmp.path(), 3);
    for (umask, file_mode, dir_mode) in [(0o022, 0o644, 0o755), (0o027, 0o640, 0o750)] {
        let out = tmp.path().join(format!("r{umask:o}"));
        let mut cmd = davggt_cmd();
        // SAFETY: umask is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                libc::umask(umask);
                Ok(())
            });
        }
        let Some(o) = tiny_reconstruct(cmd, &images, &out, &[]) else {
            return;
        };
        ok(&o);
        let mut all = modes_under(&out);
        let own = std::os::unix::fs::PermissionsExt::mode(&out.metadata().unwrap().permissions());
        all.push((out.clone(), own & 0o777, true));
        assert!(all.len() > 10, "{all:?}");
        for (p, mode, is_dir) in all {
            let want = if is_dir { dir_mode } else { file_mode };
            assert_eq!(
                mode,
                want,
                "{} under umask {umask:o}: {mode:o}",
                p.display()
            );
        }
    }
}

#[test]
fn transforms_json_paths_resolve_after_moving_the_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let project = tmp.path().join("project");
    let images = photos(&project, 3);
    let out = project.join("results");
    let Some(o) = tiny_reconstruct(davggt_cmd(), &images, &out, &[]) else {
        return;
    };
    ok(&o);
    let moved = tmp.path().join("moved");
    std::fs::rename(&project, &moved).unwrap();
    let results = moved.join("results");
    let doc = json(&results.join("transforms.json"));
    let frames = doc["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    for (i, f) in frames.iter().enumerate() {
        let rel = f["file_path"].as_str().unwrap();
        assert!(Path::new(rel).is_relative(), "{rel}");
        assert_eq!(rel, format!("../photos/view_{i}.png"));
        let resolved = results.join(rel);
        assert_eq!(
            std::fs::read(&resolved).unwrap(),
            std::fs::read(samples().join(format!("view_{i}.png"))).unwrap(),
            "{}",
            resolved.display()
        );
    }
    assert_eq!(doc["ply_file_path"], "points.ply");
}

#[test]
fn sizes_are_named_and_cameras_json_lists_its_files() {
    let tmp = tempfile::tempdir().unwrap();
    let images = photos(tmp.path(), 3);
    let out = tmp.path().join("r");
    let Some(o) = tiny_reconstruct(davggt_cmd(), &images, &out, &[]) else {
        return;
    };
    ok(&o);
    let summary = json(&out.join("summary.json"));
    let cams = json(&out.join("cameras.json"));
    for (i, f) in cams["frames"].as_array().unwrap().iter().enumerate() {
        let (w, h) = (&f["model_size"]["width"], &f["model_size"]["height"]);
        assert_eq!(summary["image_size"]["width"], *w);
        assert_eq!(summary["image_size"]["height"], *h);
        let (shape, _) = read_npy(&out.join(f["files"]["depth_npy"].as_str().unwrap()));
        assert_eq!(
            shape,
            [h.as_u64().unwrap() as usize, w.as_u64().unwrap() as usize],
            "frame {i}: the maps are [height, width]"
        );
        let img = image::open(out.join(f["files"]["conf_png"].as_str().unwrap())).unwrap();
        assert_eq!(
            (img.width() as u64, img.height() as u64),
            (w.as_u64().unwrap(), h.as_u64().unwrap())
        );
        for key in ["depth_npy", "depth_png", "conf_npy", "conf_png"] {
            let rel = f["files"][key].as_str().unwrap();
            assert!(out.join(rel).is_file(), "frame {i}: {key} = {rel}");
        }
        // The original photos are 224×168 (the sample scene).
        assert_eq!(
            f["original_size"],
            serde_json::json!({"width": 224, "height": 168})
        );
    }
}

#[test]
fn padded_pixels_of_the_maps_are_zero_in_pad_mode() {
    let tmp = tempfile::tempdir().unwrap();
    let images = tmp.path().join("photos");
    std::fs::create_dir_all(&images).unwrap();
    // Landscape photos padded to a square model input: rows above and below the photo are padding.
    for i in 0..2 {
        let name = format!("view_{i}.png");
        std::fs::copy(samples().join(&name), images.join(&name)).unwrap();
    }
    let out = tmp.path().join("r");
    let Some(o) = tiny_reconstruct(davggt_cmd(), &images, &out, &["--mode", "pad"]) else {
        return;
    };
    ok(&o);
    let cams = json(&out.join("cameras.json"));
    let mut padded = 0;
    for f in cams["frames"].as_array().unwrap() {
        let r = &f["content_rect_model"];
        let (y0, y1) = (r["y0"].as_f64().unwrap(), r["y1"].as_f64().unwrap());
        let (x0, x1) = (r["x0"].as_f64().unwrap(), r["x1"].as_f64().unwrap());
        for key in ["depth_npy", "conf_npy"] {
            let (shape, v) = read_npy(&out.join(f["files"][key].as_str().unwrap()));
            let (h, w) = (shape[0], shape[1]);
            for y in 0..h {
                for x in 0..w {
                    let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
                    let on_photo = cx >= x0 && cx < x1 && cy >= y0 && cy < y1;
                    let val = v[y * w + x];
                    if on_photo {
                        assert!(val != 0.0, "{key} ({x}, {y}) on the photo is 0");
                    } else {
                        padded += 1;
                        assert_eq!(val, 0.0, "{key} ({x}, {y}) is padding");
                    }
                }
            }
        }
    }
    assert!(padded > 0, "pad mode gave no padding to check");
}

fn has_ansi(s: &str) -> bool {
    s.contains('\u{1b}')
}

#[test]
fn a_normal_run_prints_only_davggt_lines() {
    let tmp = tempfile::tempdir().unwrap();
    let images = photos(tmp.path(), 3);
    let out = tmp.path().join("r");
    let mut cmd = davggt_cmd();
    // As a user's shell has it: no runtime directory, backtraces on.
    cmd.env_remove("XDG_RUNTIME_DIR").env("RUST_BACKTRACE", "1");
    // The GPU route too: its driver is where foreign lines came from.
    let Some(o) = tiny_reconstruct(cmd, &images, &out, &["--device", "gpu"]) else {
        return;
    };
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    for line in stderr.lines().filter(|l| !l.trim().is_empty()) {
        assert!(
            line.starts_with("note: ") || line.starts_with("warning: "),
            "a line that is not davggt's own on stderr: {line:?}\n{stderr}"
        );
    }
    assert!(!has_ansi(&stderr), "{stderr:?}");
}

#[test]
fn errors_print_their_causes_and_a_trace_only_when_asked() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("no-such-folder");
    let run = |trace: bool| {
        let mut cmd = davggt_cmd();
        cmd.env("RUST_BACKTRACE", "1");
        if trace {
            cmd.env("DAVGGT_BACKTRACE", "1");
        }
        cmd.args(["preprocess"]).arg(&missing).output().unwrap()
    };
    let plain = run(false);
    assert!(!plain.status.success());
    let err = String::from_utf8_lossy(&plain.stderr);
    assert!(err.starts_with("error: "), "{err}");
    assert!(err.contains(&missing.display().to_string()), "{err}");
    assert!(!err.to_lowercase().contains("backtrace"), "{err}");
    assert!(!has_ansi(&err), "{err:?}");
    let traced = run(true);
    let err = String::from_utf8_lossy(&traced.stderr);
    assert!(err.contains("stack backtrace:"), "{err}");
    assert_eq!(traced.status.code(), plain.status.code());
}

/// The figures `summary.json` and the text summary give for the model size agree.
#[test]
fn summary_text_names_width_then_height() {
    let tmp = tempfile::tempdir().unwrap();
    let images = photos(tmp.path(), 2);
    let out = tmp.path().join("r");
    let Some(o) = tiny_reconstruct(davggt_cmd(), &images, &out, &[]) else {
        return;
    };
    ok(&o);
    let s: Value = json(&out.join("summary.json"));
    let (w, h) = (&s["image_size"]["width"], &s["image_size"]["height"]);
    assert_ne!(w, h, "a square size would not tell the order");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains(&format!("({w}×{h})")), "{stdout}");
}
