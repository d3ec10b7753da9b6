//! Shared test helpers: finding `../shared/fixtures`, getting a GPU, running the built binary,
//! reading results back, comparing tensors.

pub mod readers;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use davggt::{Gpu, GpuOptions};
use serde_json::Value;

/// `CI=true` (or `1`): a missing fixture or tool is a failure, not a skip.
pub fn in_ci() -> bool {
    std::env::var("CI")
        .map(|v| v == "true" || v == "1")
        .unwrap_or(false)
}

/// The fixtures directory: `$DAVGGT_FIXTURES`, else `../shared/fixtures` beside the checkout.
/// Missing: a loud skip on a user's clone, a failure under `CI=true`.
pub fn fixtures(sub: &str) -> Option<PathBuf> {
    let base = std::env::var_os("DAVGGT_FIXTURES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures"));
    let p = base.join(sub);
    if p.exists() {
        return Some(p);
    }
    if in_ci() {
        panic!(
            "fixture {} is missing (CI=true requires the fixtures)",
            p.display()
        );
    }
    eprintln!(
        "SKIPPED: fixture {} not found (set DAVGGT_FIXTURES)",
        p.display()
    );
    None
}

/// The tiny fixture model: `(config.json, weights.safetensors)`.
pub fn tiny() -> Option<(PathBuf, PathBuf)> {
    let f = fixtures("vggt-tiny")?;
    Some((f.join("config.json"), f.join("weights.safetensors")))
}

/// The native CPU backend on two threads (a pool of more threads than tasks is also tested).
pub fn host() -> davggt::ops::host::Host {
    davggt::ops::host::Host::new(davggt::ops::host::HostOptions {
        threads: Some(2),
        ..Default::default()
    })
    .unwrap()
}

/// A headless GPU (lavapipe on CI). Missing: a loud skip, or a failure under `CI=true`.
pub fn gpu() -> Option<Gpu> {
    gpu_with(GpuOptions::default())
}

pub fn gpu_with(opts: GpuOptions) -> Option<Gpu> {
    match Gpu::new_headless(opts) {
        Ok(g) => Some(g),
        Err(e) if !in_ci() => {
            eprintln!("SKIPPED: no GPU adapter ({e})");
            None
        }
        Err(e) => panic!("no GPU adapter under CI=true: {e}"),
    }
}

/// The CPU kernel class on the default adapter, profiling, with or without subgroup operations,
/// and whether its subgroups are the 8 lanes the subgroup kernels (linear_rls, conv_rls) need.
pub fn cpu_class_profiled(no_subgroups: bool) -> Option<(Gpu, bool)> {
    let g = gpu_with(GpuOptions {
        force_class: Some(davggt::gpu::AdapterClass::Cpu),
        profile: true,
        no_subgroups,
        ..Default::default()
    })?;
    let eight = g.features.contains(wgpu::Features::SUBGROUP)
        && g.info.subgroup_min_size == 8
        && g.info.subgroup_max_size == 8;
    Some((g, eight))
}

/// The built `davggt` binary, with no weights from the caller's environment, off the network
/// (`HF_HUB_OFFLINE=1`, a Hugging Face cache that does not exist, no token or endpoint of the
/// caller's: a run without `--weights` gets the offline error, never a download) and a runtime
/// directory for the Vulkan loader.
pub fn davggt_cmd() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_davggt"));
    cmd.env_remove("DAVGGT_WEIGHTS")
        .env("HF_HUB_OFFLINE", "1")
        .env(
            "HF_HOME",
            Path::new(env!("CARGO_TARGET_TMPDIR")).join("no-hf-home"),
        )
        .env_remove("HF_TOKEN")
        .env_remove("HF_ENDPOINT")
        .env(
            "XDG_RUNTIME_DIR",
            std::env::var("XDG_RUNTIME_DIR").unwrap_or("/tmp".into()),
        );
    cmd
}

/// `davggt args…`, run to completion.
pub fn davggt(args: &[&str]) -> Output {
    davggt_cmd().args(args).output().expect("running davggt")
}

/// A JSON file, parsed; a missing or malformed file panics with its path.
pub fn json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Every file under `dir`, relative path → bytes.
pub fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(base: &Path, d: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(base).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// The largest `|a − b|` over two equally long slices.
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Worst-case comparison in numpy.allclose form: returns the largest
/// `|a − e| / (atol + rtol·|e|)` (≤ 1 passes) and panics with the location when it exceeds 1.
pub fn assert_close(name: &str, actual: &[f32], expected: &[f32], atol: f32, rtol: f32) -> f64 {
    assert_eq!(
        actual.len(),
        expected.len(),
        "{name}: length {} vs {}",
        actual.len(),
        expected.len()
    );
    let mut worst = 0f64;
    let mut at = 0usize;
    for (i, (&a, &e)) in actual.iter().zip(expected).enumerate() {
        let tol = atol as f64 + rtol as f64 * (e as f64).abs();
        let err = (a as f64 - e as f64).abs();
        let r = if err.is_nan() {
            f64::INFINITY
        } else {
            err / tol
        };
        if r > worst {
            worst = r;
            at = i;
        }
    }
    eprintln!(
        "{name}: worst error {:.3} of tolerance (atol {atol:e}, rtol {rtol:e}) at {at}",
        worst
    );
    assert!(
        worst <= 1.0,
        "{name}: element {at} is {} expected {} ({:.2}× tolerance)",
        actual[at],
        expected[at],
        worst
    );
    worst
}

/// Deterministic pseudo-random values in [-1, 1) (no RNG crate needed in tests).
pub fn rand_vec(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// The names in `dir`, sorted (hidden ones included).
pub fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}
