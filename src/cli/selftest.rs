//! `davggt selftest`: the tiny VGGT fixture (random weights stored as f16, outputs of the
//! official PyTorch code) on the chosen device, every output compared with the fixture's
//! tolerances. It answers "does davggt compute VGGT right on this adapter?" on a machine with
//! nothing but the binary and the fixture folder (the device check runs it on each GPU).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use davggt::io::tensorfile;
use davggt::model::{Config, Vggt, Weights};
use davggt::ops::Backend;

use super::device::{Device, DeviceArgs};

#[derive(clap::Args)]
pub struct Args {
    /// The fixture folder (config.json, weights.safetensors, expected.safetensors,
    /// tolerances.json). Default: `$DAVGGT_FIXTURES/vggt-tiny`.
    #[arg(long)]
    fixture: Option<PathBuf>,
    #[command(flatten)]
    device: DeviceArgs,
}

pub fn run(a: Args) -> Result<()> {
    let dir = match (&a.fixture, std::env::var_os("DAVGGT_FIXTURES")) {
        (Some(d), _) => d.clone(),
        (None, Some(base)) => PathBuf::from(base).join("vggt-tiny"),
        (None, None) => bail!("give --fixture DIR (the vggt-tiny fixture) or set DAVGGT_FIXTURES"),
    };
    let need = |f: &str| -> Result<PathBuf> {
        let p = dir.join(f);
        anyhow::ensure!(p.is_file(), "fixture file {} is missing", p.display());
        Ok(p)
    };
    let cfg = Config::from_json_file(&need("config.json")?)?;
    let weights = Weights::open(&need("weights.safetensors")?, &cfg)?;
    let (expected, _) = tensorfile::read(&need("expected.safetensors")?)?;
    let tolerances: serde_json::Value = serde_json::from_slice(
        &std::fs::read(need("tolerances.json")?).context("reading tolerances.json")?,
    )
    .context("parsing tolerances.json")?;
    let images = expected
        .get("images")
        .context("expected.safetensors has no `images`")?;
    let failures = match a.device.open()? {
        Device::Cpu(host) => check(&host, &cfg, &weights, images, &expected, &tolerances)?,
        Device::Gpu(gpu) => check(&gpu, &cfg, &weights, images, &expected, &tolerances)?,
    };
    if failures > 0 {
        bail!("{failures} output(s) outside the fixture's tolerances");
    }
    println!("all outputs within the fixture's tolerances");
    Ok(())
}

/// Runs the fixture and prints one line per output; returns how many are out of tolerance.
fn check<B: Backend>(
    b: &B,
    cfg: &Config,
    weights: &Weights,
    images: &tensorfile::HostTensor,
    expected: &std::collections::HashMap<String, tensorfile::HostTensor>,
    tolerances: &serde_json::Value,
) -> Result<usize> {
    let model = Vggt::new(b, cfg, weights)?;
    model.check_images(&images.shape)?;
    let x = b.upload(&images.data, &images.shape)?;
    let pred = model.forward(b, &x)?;
    let host = pred.read_back(b)?;
    let outputs = super::infer::dump_tensors(b, cfg, images, &pred, &host)?;
    println!("backend: {}", b.name());
    println!(
        "  {:<26} {:>12} {:>10} {:>8}  result",
        "output", "max |diff|", "atol", "rtol"
    );
    let mut failures = 0;
    let mut compared = 0;
    for (name, shape, data) in &outputs {
        let Some(want) = expected.get(name) else {
            continue;
        };
        let tol = &tolerances["files"]["expected"][name.as_str()];
        let (Some(atol), Some(rtol)) = (tol["atol"].as_f64(), tol["rtol"].as_f64()) else {
            continue;
        };
        compared += 1;
        if *shape != want.shape {
            println!(
                "  {name:<26} shape {shape:?}, the fixture's {:?}  FAIL",
                want.shape
            );
            failures += 1;
            continue;
        }
        // numpy.allclose: |got − want| ≤ atol + rtol·|want|, NaN never close.
        let mut max_diff = 0f64;
        let mut ok = true;
        for (&g, &w) in data.iter().zip(&want.data) {
            let d = (g as f64 - w as f64).abs();
            if d.is_nan() || d > atol + rtol * (w as f64).abs() {
                ok = false;
            }
            if d.is_nan() || d > max_diff {
                max_diff = if d.is_nan() { f64::INFINITY } else { d };
            }
        }
        failures += usize::from(!ok);
        println!(
            "  {name:<26} {max_diff:>12.3e} {atol:>10.1e} {rtol:>8.0e}  {}",
            if ok { "ok" } else { "FAIL" }
        );
    }
    anyhow::ensure!(
        compared > 0,
        "no output of the model matched a tensor with a tolerance in the fixture"
    );
    Ok(failures)
}
