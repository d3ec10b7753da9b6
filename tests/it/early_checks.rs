//! Every check that needs no model runs before it: each bad input below is refused within
//! seconds, with a message naming what is wrong, and nothing is written.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use davggt::io::images::{MAX_PIXELS, RgbImage};
use davggt::io::preprocess::{PreprocessMode, PreprocessOptions, preprocess_image};

use crate::common::{self, davggt, listing};

fn samples() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("assets/sample")
        .display()
        .to_string()
}

/// Runs `davggt args…` expecting a quick failure whose stderr holds `needle`; returns stderr.
fn refused(args: &[&str], needle: &str) -> String {
    let t = Instant::now();
    let o = davggt(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(
        t.elapsed() < Duration::from_secs(20),
        "{args:?} took {:?} to fail",
        t.elapsed()
    );
    err
}

fn tiny_args(out: &Path, device: &str) -> Option<Vec<String>> {
    let (cfg, w) = common::tiny()?;
    Some(
        [
            "reconstruct",
            &samples(),
            "--config",
            &cfg.display().to_string(),
            "--weights",
            &w.display().to_string(),
            "--out",
            &out.display().to_string(),
            "--device",
            device,
            "--no-progress",
        ]
        .map(String::from)
        .to_vec(),
    )
}

fn with<'a>(base: &'a [String], extra: &[&'a str]) -> Vec<&'a str> {
    base.iter()
        .map(String::as_str)
        .chain(extra.iter().copied())
        .collect()
}

#[test]
fn bad_reconstruct_options_fail_before_the_model_and_write_nothing() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("out");
    let Some(base) = tiny_args(&out, "cpu") else {
        return;
    };
    refused(&with(&base, &["--size", "100002"]), "too large");
    let gpu = tiny_args(&out, "gpu").unwrap();
    refused(&with(&gpu, &["--gpu-memory", "0"]), "allow no GPU memory");
    std::fs::write(t.path().join("a_file"), b"x").unwrap();
    let under_file = t.path().join("a_file/out");
    let Some(base2) = tiny_args(&under_file, "cpu") else {
        return;
    };
    refused(&with(&base2, &[]), "is a file");
    let dump_dir = t.path().display().to_string();
    refused(&with(&base, &["--dump", &dump_dir]), "is a folder");
    assert_eq!(listing(t.path()), vec!["a_file"]);
}

#[test]
fn configs_that_cannot_run_are_refused() {
    let Some((cfg, w)) = common::tiny() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let mut v = common::json(&cfg);
    v["aggregator"]["patch_size"] = 16.into();
    let bad = t.path().join("bad.json");
    std::fs::write(&bad, v.to_string()).unwrap();
    let out = t.path().join("out").display().to_string();
    let (bad_s, w_s) = (bad.display().to_string(), w.display().to_string());
    let args = [
        "reconstruct",
        &samples(),
        "--config",
        &bad_s,
        "--weights",
        &w_s,
        "--out",
        &out,
        "--device",
        "cpu",
    ];
    refused(&args, "aggregator.patch_size 16 differs");
    v.as_object_mut().unwrap().remove("format");
    std::fs::write(&bad, v.to_string()).unwrap();
    let err = refused(&args, "has no \"format\" field");
    assert!(!err.contains("None") && !err.contains("Some("), "{err}");
    assert_eq!(listing(t.path()), vec!["bad.json"]);
}

#[test]
fn a_non_finite_weight_is_named_before_the_model_runs() {
    let Some((cfg, w)) = common::tiny() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(&w).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let (name, start, width) = header
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| k.starts_with("aggregator.frame_blocks"))
        .find_map(|(k, e)| {
            let width = match e["dtype"].as_str()? {
                "F16" | "BF16" => 2,
                "F32" => 4,
                _ => return None,
            };
            Some((k.clone(), e["data_offsets"][0].as_u64()? as usize, width))
        })
        .unwrap();
    let at = 8 + n + start + width; // element 1
    let nan: &[u8] = if width == 2 {
        &[0x00, 0x7e]
    } else {
        &[0, 0, 0xc0, 0x7f]
    };
    bytes[at..at + width].copy_from_slice(nan);
    let broken = t.path().join("broken.safetensors");
    std::fs::write(&broken, &bytes).unwrap();
    let out = t.path().join("out").display().to_string();
    let (c, b) = (cfg.display().to_string(), broken.display().to_string());
    let err = refused(
        &[
            "reconstruct",
            &samples(),
            "--config",
            &c,
            "--weights",
            &b,
            "--out",
            &out,
            "--device",
            "cpu",
        ],
        "non-finite value (element 1)",
    );
    assert!(err.contains(&name), "{err}");
    assert_eq!(listing(t.path()), vec!["broken.safetensors"]);
}

/// A PNG holding only a header: signature, IHDR for `w × h` 8-bit grey, no pixels.
fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    fn crc(data: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in data {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    let mut chunk = |kind: &[u8], body: &[u8]| {
        out.extend((body.len() as u32).to_be_bytes());
        let mut c = kind.to_vec();
        c.extend_from_slice(body);
        out.extend_from_slice(&c);
        out.extend(crc(&c).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    // An empty data chunk: decoders read the header up to the first one.
    chunk(b"IDAT", &[]);
    chunk(b"IEND", &[]);
    out
}

#[test]
fn a_huge_image_is_refused_from_its_header() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("huge.png");
    std::fs::write(&p, png_header_only(20_000, 20_000)).unwrap();
    let dump = t.path().join("d.safetensors").display().to_string();
    let err = refused(
        &["preprocess", &p.display().to_string(), "--dump", &dump],
        "huge.png is 20000×20000",
    );
    assert!(err.contains(&MAX_PIXELS.to_string()), "{err}");
    assert_eq!(listing(t.path()), vec!["huge.png"]);
}

#[test]
fn an_elongated_image_gets_advice_that_works() {
    let img = |w: usize, h: usize| RgbImage {
        width: w,
        height: h,
        data: vec![128; w * h * 3],
        exif_orientation: 1,
    };
    let crop = PreprocessOptions::default();
    let pad = PreprocessOptions {
        mode: PreprocessMode::Pad,
        ..crop
    };
    // 2000×20: neither mode gives a patch across at 518; the advice is the size that does.
    for opts in [crop, pad] {
        let e = preprocess_image(&img(2000, 20), Path::new("x.png"), &opts).unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains("--size 714 or more") && !msg.contains("--mode pad"),
            "{msg}"
        );
        let fixed = PreprocessOptions { size: 714, ..opts };
        preprocess_image(&img(2000, 20), Path::new("x.png"), &fixed).unwrap();
    }
}

#[test]
fn input_tensors_are_taken_in_their_own_range() {
    let Some((cfg, w)) = common::tiny() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let shape = vec![1usize, 3, 28, 28];
    let pixels: Vec<u8> = (0..3 * 28 * 28).map(|i| (i * 37 % 256) as u8).collect();
    let floats: Vec<f32> = pixels.iter().map(|&v| v as f32 / 255.0).collect();
    let i32s: Vec<u8> = pixels
        .iter()
        .flat_map(|&v| (v as i32).to_le_bytes())
        .collect();
    let f32_255: Vec<u8> = pixels
        .iter()
        .flat_map(|&v| (v as f32).to_le_bytes())
        .collect();
    let f32_01: Vec<u8> = floats.iter().flat_map(|v| v.to_le_bytes()).collect();
    let write = |name: &str, dtype: safetensors::Dtype, data: &[u8]| -> String {
        let p = t.path().join(name);
        let v = safetensors::tensor::TensorView::new(dtype, shape.clone(), data).unwrap();
        std::fs::write(&p, safetensors::serialize([("images", v)], None).unwrap()).unwrap();
        p.display().to_string()
    };
    let (c, w) = (cfg.display().to_string(), w.display().to_string());
    let run = |input: &str, dump: &str| {
        davggt(&[
            "infer",
            "--config",
            &c,
            "--weights",
            &w,
            "--input-tensor",
            input,
            "--device",
            "cpu",
            "--dump",
            dump,
        ])
    };
    // u8 pixels are divided by 255: the same outputs as the floats in [0, 1].
    let (du8, df) = (
        t.path().join("u8.out").display().to_string(),
        t.path().join("f.out").display().to_string(),
    );
    let o = run(&write("u8.st", safetensors::Dtype::U8, &pixels), &du8);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&write("f.st", safetensors::Dtype::F32, &f32_01), &df);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, _) = davggt::io::tensorfile::read(Path::new(&du8)).unwrap();
    let (b, _) = davggt::io::tensorfile::read(Path::new(&df)).unwrap();
    assert_eq!(a["depth"].data, b["depth"].data);
    // Other integers and floats outside [0, 1] are refused, saying what was found.
    let dump = t.path().join("x.out").display().to_string();
    for (name, dtype, data, why) in [
        ("i32.st", safetensors::Dtype::I32, &i32s, "images is I32"),
        (
            "f255.st",
            safetensors::Dtype::F32,
            &f32_255,
            "values in [0, 255]",
        ),
    ] {
        let input = write(name, dtype, data);
        let args = [
            "infer",
            "--config",
            &c,
            "--weights",
            &w,
            "--input-tensor",
            &input,
            "--dump",
            &dump,
        ];
        refused(&args, why);
    }
    assert!(!Path::new(&dump).exists());
}

#[test]
fn small_usage_mistakes_are_named() {
    let t = tempfile::tempdir().unwrap();
    refused(&["inspect", &t.path().display().to_string()], "is a folder");
    refused(
        &["infer", "--random-weights", "--frames-chunk", "0"],
        "frames-chunk",
    );
}

/// A run whose memory estimate exceeds its budget is refused from the sizes alone: before the
/// weights are read, a frame decoded or the device opened, naming the estimate (the one the
/// library makes for these 8 photos at their model size, 518×392) and the budget.
#[test]
fn a_run_over_its_memory_budget_is_refused_from_the_sizes() {
    let Some((cfg_path, _)) = common::tiny() else {
        return;
    };
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("out");
    let base = tiny_args(&out, "gpu").unwrap();
    let cfg = davggt::model::Config::from_json_file(&cfg_path).unwrap();
    let size = davggt::scene::ImageSize {
        width: 518,
        height: 392,
    };
    let estimate = davggt::pipeline::ReconstructOptions::default()
        .memory_estimate(
            &cfg,
            8,
            size,
            davggt::model::memory::WeightStorage::F32,
            false,
        )
        .device_peak();
    let budget = estimate * 9 / 10;
    let flag = budget.to_string();
    let started = Instant::now();
    let err = refused(&with(&base, &["--gpu-memory", &flag]), "needs an estimated");
    let took = started.elapsed();
    assert!(took < Duration::from_secs(1), "took {took:?}");
    assert!(
        err.contains(&format!("{estimate} bytes")) && err.contains(&format!("{budget} bytes")),
        "{err}"
    );
    assert!(
        err.contains("--gpu-memory") && err.contains("--chunk-size"),
        "{err}"
    );
    assert!(listing(t.path()).is_empty(), "{:?}", listing(t.path()));
    // The same budget from the environment is named as such.
    let o = common::davggt_cmd()
        .args(&base)
        .env("DAVGGT_GPU_MEMORY", &flag)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("DAVGGT_GPU_MEMORY"),
        "{err}"
    );
    assert!(listing(t.path()).is_empty());
}
