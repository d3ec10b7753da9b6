//! Chunks on several devices in one process: the synthetic model with workers that run at other
//! paces or fail, and `reconstruct --devices` with the tiny model on one lavapipe adapter opened
//! twice, against a one-device run byte for byte.

use std::path::Path;
use std::time::Duration;

use anyhow::{Result, bail};
use davggt::partition::{Descriptors, Similarity};
use davggt::pipeline::synthetic::{SyntheticModel, SyntheticScene};
use davggt::pipeline::{
    ChunkDevices, ChunkModel, ChunkWorker, EncodedFrames, ReconstructOptions, Summary, reconstruct,
    reconstruct_on,
};
use davggt::scene::{FramePrediction, ImageSize, Reconstruction};
use serde_json::Value;

use crate::common::{self, davggt, json, tree};
use crate::stages::{SETTINGS, model, ok, samples};

const FRAMES: usize = 40;

fn synthetic() -> SyntheticModel {
    SyntheticModel::new(SyntheticScene::new(FRAMES, 5, 7, 3), 4).unwrap()
}

/// 40 frames in chunks of 5: eight chunks, seven of them after the reference chunk.
fn opts() -> ReconstructOptions {
    ReconstructOptions {
        chunk_size: 5,
        encode_batch: 8,
        ..ReconstructOptions::default()
    }
}

/// The synthetic model, sleeping `delay` before every chunk and failing them all when `fails`.
struct Paced {
    inner: SyntheticModel,
    delay: Duration,
    fails: bool,
}

impl Paced {
    fn new(delay_ms: u64, fails: bool) -> Paced {
        Paced {
            inner: synthetic(),
            delay: Duration::from_millis(delay_ms),
            fails,
        }
    }
}

impl ChunkModel for Paced {
    fn frames(&self) -> usize {
        self.inner.frames()
    }
    fn image_size(&self) -> ImageSize {
        self.inner.image_size()
    }
    fn encode(&mut self, frames: &[usize]) -> Result<EncodedFrames> {
        self.inner.encode(frames)
    }
    fn run_chunk(&mut self, tokens: &EncodedFrames) -> Result<Vec<FramePrediction>> {
        std::thread::sleep(self.delay);
        if self.fails {
            bail!("the device was lost");
        }
        self.inner.run_chunk(tokens)
    }
    fn similarity(&mut self, d: Descriptors) -> Result<Similarity> {
        self.inner.similarity(d)
    }
    fn peak_gpu_bytes(&self) -> Option<u64> {
        self.inner.peak_gpu_bytes()
    }
    fn reset_peak_gpu_bytes(&mut self) {
        self.inner.reset_peak_gpu_bytes()
    }
}

fn worker(name: &str, delay_ms: u64, fails: bool) -> ChunkWorker<'static> {
    ChunkWorker {
        name: name.into(),
        open: Box::new(move || Ok(Box::new(Paced::new(delay_ms, fails)) as Box<dyn ChunkModel>)),
    }
}

fn on_devices(main: &mut Paced, others: Vec<ChunkWorker>) -> Result<(Reconstruction, Summary)> {
    let devices = ChunkDevices {
        main: "main".into(),
        others,
    };
    reconstruct_on(main, Some(devices), &opts(), &mut |_| {})
}

#[test]
fn chunks_on_devices_of_any_pace_merge_as_on_one() {
    let (alone, alone_summary) = reconstruct(&mut synthetic(), &opts(), &mut |_| {}).unwrap();
    assert_eq!(alone_summary.chunk_count, 8);
    assert!(alone_summary.devices.is_empty());
    // A slow worker's chunk arrives after later chunks from the others: the results must still
    // be aligned in chunk order.
    for (main_ms, paces) in [(0, vec![40, 0]), (15, vec![0, 5]), (0, vec![0])] {
        let mut main = Paced::new(main_ms, false);
        let others = paces
            .iter()
            .enumerate()
            .map(|(i, &ms)| worker(&format!("worker {i}"), ms, false))
            .collect();
        let (recon, summary) = on_devices(&mut main, others).unwrap();
        assert!(
            recon == alone,
            "paces {main_ms} ms and {paces:?} ms merged otherwise"
        );
        assert_eq!(summary.alignment, alone_summary.alignment);
        assert_eq!(summary.devices.len(), paces.len() + 1);
        assert_eq!(summary.devices[0].name, "main");
        let mut ran: Vec<usize> = summary
            .devices
            .iter()
            .flat_map(|d| d.chunks.clone())
            .collect();
        ran.sort();
        assert_eq!(ran, (1..8).collect::<Vec<_>>(), "every chunk once");
        let peaks: Vec<u64> = summary
            .devices
            .iter()
            .filter(|d| !d.chunks.is_empty())
            .map(|d| d.peak_gpu_bytes.expect("the synthetic model counts bytes"))
            .collect();
        assert!(peaks.iter().all(|&p| p > 0));
        assert_eq!(
            summary.stage_peak_gpu_bytes["chunks"],
            *peaks.iter().max().unwrap(),
            "the chunk stage's peak is the largest device's"
        );
    }
}

#[test]
fn a_device_that_fails_is_named() {
    let no_open = ChunkWorker {
        name: "adapter 9".into(),
        open: Box::new(|| bail!("no such adapter")),
    };
    // The main device is slow, so the others surely claim chunks before it is done.
    let e = on_devices(&mut Paced::new(30, false), vec![no_open]).unwrap_err();
    let msg = format!("{e:#}");
    assert!(
        msg.contains("opening adapter 9") && msg.contains("no such adapter"),
        "{msg}"
    );
    let lost = worker("adapter 5", 0, true);
    let e = on_devices(&mut Paced::new(30, false), vec![lost]).unwrap_err();
    let msg = format!("{e:#}");
    assert!(
        msg.contains("on adapter 5") && msg.contains("the device was lost"),
        "{msg}"
    );
}

/// `reconstruct` of the sample photos with the tiny model at 56 px on the GPU, plus `extra`.
fn gpu_run(out: &Path, model: &[String], extra: &[&str]) -> std::process::Output {
    let (s, o) = (samples().display().to_string(), out.display().to_string());
    let mut args = vec!["reconstruct", &s, "--out", &o, "--no-progress"];
    args.extend(
        SETTINGS
            .iter()
            .copied()
            .filter(|a| !["--device", "cpu"].contains(a)),
    );
    args.extend(model.iter().map(String::as_str));
    args.extend_from_slice(extra);
    davggt(&args)
}

fn refused(o: &std::process::Output) -> String {
    assert!(!o.status.success(), "davggt should have refused");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The summary without its wall-clock figures and what each device did.
fn comparable(mut v: Value) -> Value {
    let o = v.as_object_mut().unwrap();
    for k in ["seconds", "total_seconds", "devices"] {
        o.remove(k);
    }
    v
}

#[test]
fn two_devices_write_one_devices_bytes() {
    let Some(model) = model() else { return };
    if common::gpu().is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (one, two) = (tmp.path().join("one"), tmp.path().join("two"));
    ok(&gpu_run(&one, &model, &["--device", "gpu"]));
    let alone = json(&one.join("summary.json"));
    // A tenth over what one device needs: enough for each device on its own budget, not for
    // two uploads of the weights (about the refinement's peak) on a shared one.
    let budget = alone["peak_live_gpu_bytes"].as_u64().unwrap() * 11 / 10;
    let weights = alone["stage_peak_gpu_bytes"]["refine"].as_u64().unwrap();
    assert!(2 * weights > budget, "the budget would hold two devices");
    let budget = budget.to_string();
    // Adapter 0 twice: two devices on a machine with one adapter.
    let text = ok(&gpu_run(
        &two,
        &model,
        &["--devices", "0,0", "--gpu-memory", &budget],
    ));
    let (a, b) = (tree(&one), tree(&two));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    let summary = Path::new("summary.json");
    for (k, v) in &a {
        if k != summary {
            assert!(v == &b[k], "{} differs", k.display());
        }
    }
    let (sa, sb) = (json(&one.join(summary)), json(&two.join(summary)));
    assert_eq!(comparable(sa.clone()), comparable(sb.clone()));
    assert!(sa.get("devices").is_none());
    let devices = sb["devices"].as_array().unwrap();
    assert_eq!(devices.len(), 2);
    let mut ran: Vec<u64> = devices
        .iter()
        .flat_map(|d| d["chunks"].as_array().unwrap().clone())
        .map(|c| c.as_u64().unwrap())
        .collect();
    ran.sort();
    assert_eq!(ran, [1, 2, 3]);
    for d in devices {
        assert!(d["name"].as_str().unwrap().contains("adapter 0"), "{d}");
        if !d["chunks"].as_array().unwrap().is_empty() {
            assert!(d["peak_gpu_bytes"].as_u64().unwrap() > 0, "{d}");
        }
    }
    assert!(text.contains("device 1, adapter 0"), "{text}");
}

#[test]
fn bad_indices_and_the_cpu_are_refused_by_name() {
    let Some(model) = model() else { return };
    let adapters = davggt::gpu::list_adapters();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    if !adapters.is_empty() {
        let bad = adapters.len().to_string();
        let err = refused(&gpu_run(&out, &model, &["--devices", &format!("0,{bad}")]));
        assert!(err.contains(&format!("no adapter {bad}")), "{err}");
        assert!(
            err.contains(&format!("0: {}", adapters[0].name)),
            "the adapters there are: {err}"
        );
        let err = refused(&gpu_run(&out, &model, &["--devices", "0,x"]));
        assert!(err.contains("\"x\" is not an adapter index"), "{err}");
    }
    let err = refused(&gpu_run(
        &out,
        &model,
        &["--device", "cpu", "--devices", "0"],
    ));
    assert!(
        err.contains("--devices") && err.contains("--device cpu"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
}
