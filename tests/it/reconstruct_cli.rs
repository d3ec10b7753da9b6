//! `davggt reconstruct` end to end: the built binary on the tiny fixture model over the sample
//! photos, and the frame source against the official preprocessing.

use std::path::{Path, PathBuf};
use std::process::Output;

use davggt::io::preprocess::{self, PreprocessMode, PreprocessOptions};
use davggt::pipeline::FrameSource;
use davggt::pipeline::sources::PreprocessedFrames;
use serde_json::Value;

use crate::common::readers::{self, read_npy};
use crate::common::{self, davggt, davggt_cmd, json, tiny, tree};

fn samples() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample")
}

/// `reconstruct` with the tiny model on the CPU backend at 56 px, plus `extra`.
fn tiny_run(images: &Path, out: &Path, extra: &[&str]) -> Option<Output> {
    let (cfg, w) = tiny()?;
    let mut args = vec![
        "reconstruct".to_string(),
        images.display().to_string(),
        "--config".into(),
        cfg.display().to_string(),
        "--weights".into(),
        w.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--size".into(),
        "56".into(),
        "--no-progress".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    Some(davggt(&refs))
}

fn ok(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "davggt failed: {err}");
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn results_dir_complete_ordered_and_reproducible() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    // 8 frames in chunks of 2: K = 4 chunks, three of them aligned to chunk 0.
    let args = [
        "--device",
        "cpu",
        "--chunk-size",
        "2",
        "--seed",
        "7",
        "--json",
    ];
    let Some(out) = tiny_run(&samples(), &a, &args) else {
        return;
    };
    let stdout = ok(&out);
    let summary: Value = serde_json::from_str(&stdout).expect("--json prints the summary");
    assert_eq!(summary["frames"], 8);
    assert_eq!(summary["chunk_count"], 4);
    assert_eq!(summary["single_pass"], false);
    assert_eq!(json(&a.join("summary.json"))["chunk_count"], 4);
    let slots: u64 = summary["chunk_sizes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .sum();
    // Every frame once, plus the anchor repeated in each chunk after the first.
    assert_eq!(slots, 8 + 3);

    for f in [
        "cameras.json",
        "points.ply",
        "scene.glb",
        "transforms.json",
        "sparse/0/cameras.txt",
        "sparse/0/images.txt",
        "sparse/0/points3D.txt",
    ] {
        assert!(a.join(f).is_file(), "{f} missing");
    }
    let inputs = davggt::io::images::discover(&[samples().display().to_string()]).unwrap();
    assert_eq!(inputs.len(), 8);
    let cams = json(&a.join("cameras.json"));
    let frames = cams["frames"].as_array().unwrap();
    assert_eq!(frames.len(), inputs.len());
    for (i, (f, p)) in frames.iter().zip(&inputs).enumerate() {
        assert_eq!(f["index"], i);
        assert_eq!(
            f["source"],
            p.display().to_string(),
            "frame {i} out of order"
        );
        assert!(a.join(format!("depth/{i:04}.npy")).is_file());
        assert!(a.join(format!("depth/{i:04}.png")).is_file());
    }
    let images_txt = std::fs::read_to_string(a.join("sparse/0/images.txt")).unwrap();
    for p in &inputs {
        let name = p.file_name().unwrap().to_string_lossy();
        assert_eq!(
            images_txt.matches(&*name).count(),
            1,
            "{name} in images.txt"
        );
    }

    ok(&tiny_run(&samples(), &b, &args).unwrap());
    let (ta, tb) = (tree(&a), tree(&b));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (k, v) in &ta {
        // The summary holds wall-clock seconds; everything else must repeat byte for byte.
        if k != Path::new("summary.json") {
            assert!(v == &tb[k], "{} differs between two runs", k.display());
        }
    }
}

#[test]
fn partition_none_is_one_pass() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let Some(o) = tiny_run(
        &samples(),
        &out,
        &["--device", "cpu", "--partition", "none", "--json"],
    ) else {
        return;
    };
    let s: Value = serde_json::from_str(&ok(&o)).unwrap();
    assert_eq!(s["single_pass"], true);
    assert_eq!(s["chunk_count"], 1);
    assert_eq!(s["chunk_sizes"][0], 8);
    assert_eq!(
        json(&out.join("cameras.json"))["frames"]
            .as_array()
            .unwrap()
            .len(),
        8
    );
}

#[test]
fn fewer_frames_than_two_chunks_fall_back_with_a_note() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let Some(o) = tiny_run(&samples(), &out, &["--device", "cpu", "--chunk-size", "5"]) else {
        return;
    };
    let stdout = ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    // Said once, as it happens (stderr), not again with the figures.
    let note = "note: 8 frames make fewer than two chunks";
    assert_eq!(stderr.matches(note).count(), 1, "{stderr}");
    assert!(!stdout.contains(note), "{stdout}");
    let s = json(&out.join("summary.json"));
    assert_eq!(s["single_pass"], true);
    assert_eq!(s["chunk_count"], 1);
}

#[test]
fn existing_output_dir_is_refused_without_overwrite() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), b"mine").unwrap();
    let Some(o) = tiny_run(&samples(), &out, &["--device", "cpu", "--chunk-size", "4"]) else {
        return;
    };
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--overwrite") && err.contains(&out.display().to_string()),
        "{err}"
    );
    let t = tree(&out);
    assert_eq!(t.len(), 1, "the refused run wrote {:?}", t.keys());
    assert_eq!(t[Path::new("keep.txt")], b"mine");
    // Nothing beside it either (no staging directory left behind).
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);

    ok(&tiny_run(
        &samples(),
        &out,
        &["--device", "cpu", "--chunk-size", "4", "--overwrite"],
    )
    .unwrap());
    assert!(!out.join("keep.txt").exists());
    assert!(out.join("cameras.json").is_file());
}

/// Without weights the default is the Hub's facebook/VGGT-1B; offline (as the tests run) with
/// an empty cache, the run stops before any work with that and the advice.
#[test]
fn no_weights_stops_with_the_advice() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let o = davggt(&[
        "reconstruct",
        &samples().display().to_string(),
        "--out",
        &out.display().to_string(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    for s in [
        "facebook/VGGT-1B",
        "model.safetensors",
        "5.03 GB",
        "CC BY-NC 4.0",
        "--weights",
        "DAVGGT_WEIGHTS",
        "HF_HUB_OFFLINE",
    ] {
        assert!(err.contains(s), "advice lacks {s:?}: {err}");
    }
    assert!(!out.exists());
}

#[test]
fn missing_weights_file_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let missing = tmp.path().join("nowhere/model.safetensors");
    let img = samples().display().to_string();
    let o = davggt(&[
        "reconstruct",
        &img,
        "--weights",
        &missing.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&missing.display().to_string()), "{err}");
    assert!(err.contains("facebook/VGGT-1B"), "{err}");
    // The same through the environment variable.
    let o = davggt_cmd()
        .args(["reconstruct", &img, "--out", &out.display().to_string()])
        .env("DAVGGT_WEIGHTS", &missing)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&missing.display().to_string()), "{err}");
    assert!(!out.exists());
}

/// The GPU path once (lavapipe here): same layout, and the peak GPU bytes are reported.
#[test]
fn gpu_run_reports_peak_bytes() {
    if common::gpu().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let Some(o) = tiny_run(
        &samples(),
        &out,
        &["--device", "gpu", "--chunk-size", "3", "--json"],
    ) else {
        return;
    };
    let s: Value = serde_json::from_str(&ok(&o)).unwrap();
    assert_eq!(s["chunk_count"], 2);
    assert!(s["peak_gpu_bytes"].as_u64().unwrap() > 0, "{s}");
    assert_eq!(
        json(&out.join("cameras.json"))["frames"]
            .as_array()
            .unwrap()
            .len(),
        8
    );
}

/// A portrait among landscapes: the frame source pads exactly as `load_and_preprocess`.
#[test]
fn frame_source_matches_official_batch_padding() {
    let tmp = tempfile::tempdir().unwrap();
    let mut paths = Vec::new();
    for (i, name) in ["view_0.png", "view_1.png", "view_2.png"]
        .iter()
        .enumerate()
    {
        let img = image::open(samples().join(name)).unwrap().to_rgb8();
        // Frame 1 becomes a 97×168 portrait, frame 2 a 224×61 strip: three shapes in one batch.
        let img = match i {
            1 => image::imageops::crop_imm(&img, 20, 0, 97, 168).to_image(),
            2 => image::imageops::crop_imm(&img, 0, 50, 224, 61).to_image(),
            _ => img,
        };
        let p = tmp.path().join(format!("f{i}.png"));
        img.save(&p).unwrap();
        paths.push(p);
    }
    for mode in [PreprocessMode::Crop, PreprocessMode::Pad] {
        let opts = PreprocessOptions { mode, size: 70 };
        let batch = preprocess::load_and_preprocess(&paths, &opts).unwrap();
        let src = PreprocessedFrames::load(&paths, &opts).unwrap();
        let [s, _, h, w] = batch.shape;
        assert_eq!(src.len(), s);
        assert_eq!(
            src.size(),
            davggt::scene::ImageSize {
                width: w,
                height: h
            }
        );
        assert_eq!(src.infos(), &batch.frames[..]);
        let plane = 3 * h * w;
        for i in 0..s {
            let mine = src.load(i).unwrap();
            assert!(
                mine == batch.images[i * plane..(i + 1) * plane],
                "{mode} frame {i}"
            );
            let colors = src.colors(i);
            assert_eq!(colors.len(), h * w);
            for (o, c) in colors.iter().enumerate() {
                for (ch, &v) in c.iter().enumerate() {
                    assert_eq!(f32::from(v) / 255.0, mine[ch * h * w + o]);
                }
            }
            // The exported photo's window is the official batch's (padding included), and it maps
            // every corner as resize, crop and placement do.
            let info = &batch.frames[i];
            let win = src.photo(i).unwrap().window;
            assert_eq!(win, info.window(), "{mode} frame {i}");
            let [ow, oh] = info.original_size;
            let [rw, rh] = info.resized_size;
            for (x, y) in [
                (0.0, 0.0),
                (ow as f64, 0.0),
                (0.0, oh as f64),
                (ow as f64, oh as f64),
            ] {
                let m = [
                    x * rw as f64 / ow as f64 - info.crop[0] as f64 + info.placement[0] as f64,
                    y * rh as f64 / oh as f64 - info.crop[1] as f64 + info.placement[1] as f64,
                ];
                let q = win.original_to_model(glam::DVec2::new(x, y));
                assert!(
                    (q.x - m[0]).abs() < 1e-9 && (q.y - m[1]).abs() < 1e-9,
                    "{mode} {i}"
                );
            }
        }
        // The mixed shapes really were padded.
        assert!(batch.frames.iter().any(|f| f.placement != [0, 0]), "{mode}");
    }
    assert!(src_out_of_range(&paths));
}

fn src_out_of_range(paths: &[PathBuf]) -> bool {
    let src = PreprocessedFrames::load(
        paths,
        &PreprocessOptions {
            mode: PreprocessMode::Crop,
            size: 56,
        },
    )
    .unwrap();
    src.load(src.len()).is_err()
}

/// `--gpu-memory` stands in for a smaller device: the single pass (86.9 MB peak here) stops
/// with the budget named and writes nothing; chunks of 2 (81.3 MB) fit the same budget. The
/// budget sits above the single pass's estimate (84.2 MB), so this is the device's own refusal
/// mid-run; the refusal from the estimate is `early_checks`'.
#[test]
fn gpu_memory_budget_stops_one_pass_but_not_chunks() {
    if common::gpu().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("none");
    let budget = ["--device", "gpu", "--gpu-memory", "85.5MB"];
    let Some(o) = tiny_run(
        &samples(),
        &out,
        &[&budget[..], &["--partition", "none"]].concat(),
    ) else {
        return;
    };
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("out of GPU memory") && err.contains("85500000"),
        "{err}"
    );
    assert!(!out.exists(), "a failed run left {}", out.display());

    let out = tmp.path().join("da");
    let o = tiny_run(
        &samples(),
        &out,
        &[&budget[..], &["--chunk-size", "2", "--json"]].concat(),
    )
    .unwrap();
    let s: Value = serde_json::from_str(&ok(&o)).unwrap();
    let (peak, live) = (
        s["peak_gpu_bytes"].as_u64().unwrap(),
        s["peak_live_gpu_bytes"].as_u64().unwrap(),
    );
    assert!(peak <= 85_500_000 && live > 0 && live <= peak, "{s}");
    assert!(out.join("cameras.json").exists());
}

fn matrix_values(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter())
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

/// The native CPU backend and the WGSL kernels (lavapipe here) give the same results through
/// the whole pipeline, alignment of three chunks included, within the fixture's tolerances for
/// each output. The partition is `sequential` so the chunks cannot differ between the two.
#[test]
fn cpu_backend_exports_match_the_gpu_route() {
    if common::gpu().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (cpu, gpu) = (tmp.path().join("cpu"), tmp.path().join("gpu"));
    let common_args = ["--partition", "sequential", "--chunk-size", "3"];
    let Some(o) = tiny_run(
        &samples(),
        &cpu,
        &[&common_args[..], &["--device", "cpu"]].concat(),
    ) else {
        return;
    };
    ok(&o);
    ok(&tiny_run(
        &samples(),
        &gpu,
        &[&common_args[..], &["--device", "gpu"]].concat(),
    )
    .unwrap());
    let (cc, gc) = (
        json(&cpu.join("cameras.json")),
        json(&gpu.join("cameras.json")),
    );
    let (cf, gf) = (
        cc["frames"].as_array().unwrap(),
        gc["frames"].as_array().unwrap(),
    );
    assert_eq!(cf.len(), 8);
    assert_eq!(cf.len(), gf.len());
    for (i, (c, g)) in cf.iter().zip(gf).enumerate() {
        for (key, atol) in [("extrinsic", 1e-4), ("intrinsic_model", 5e-3)] {
            common::assert_close(
                &format!("frame {i} {key}"),
                &matrix_values(&c[key]),
                &matrix_values(&g[key]),
                atol,
                1e-5,
            );
        }
        for (dir, atol) in [("depth", 5e-4), ("conf", 1e-4)] {
            let name = format!("{dir}/{i:04}.npy");
            common::assert_close(
                &name,
                &read_npy(&cpu.join(&name)).1,
                &read_npy(&gpu.join(&name)).1,
                atol,
                1e-5,
            );
        }
    }
}

/// Photo names one export format cannot hold never fail the run: a space in a name, and the same
/// file name in two folders.
#[test]
fn awkward_photo_names_are_exported_with_a_note() {
    let tmp = tempfile::tempdir().unwrap();
    let photos = tmp.path().join("photos");
    for (i, rel) in [
        "camA/IMG 0001.png",
        "camB/IMG 0001.png",
        "camB/view_2.png",
        "camB/view_3.png",
    ]
    .iter()
    .enumerate()
    {
        let dst = photos.join(rel);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::fs::copy(samples().join(format!("view_{i}.png")), dst).unwrap();
    }
    let out = tmp.path().join("out");
    let Some(o) = tiny_run(
        &photos.join("*").join("*.png"),
        &out,
        &[
            "--device",
            "cpu",
            "--partition",
            "none",
            "--colmap-binary",
            "--colmap-tracks",
            "none",
        ],
    ) else {
        return;
    };
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("note: COLMAP's text model names"), "{err}");
    let text = readers::read_colmap_text(&out.join("sparse/0"));
    let bin = readers::read_colmap_bin(&out.join("sparse/0"));
    // `--colmap-tracks none`: every point observed once.
    assert!(!bin.pts.is_empty() && bin.pts.iter().all(|p| p.track.len() == 1));
    let names = |m: &readers::CModel| m.imgs.iter().map(|i| i.name.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(&bin)[..2],
        [
            "camA/IMG 0001.png".to_string(),
            "camB/IMG 0001.png".to_string()
        ]
    );
    assert_eq!(
        names(&text)[..2],
        [
            "camA/IMG_0001.png".to_string(),
            "camB/IMG_0001.png".to_string()
        ]
    );
    let summary = json(&out.join("summary.json"));
    assert!(summary["notes"].as_array().unwrap().len() >= 2, "{summary}");
}
