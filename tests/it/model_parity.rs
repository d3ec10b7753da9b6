//! Stage-by-stage parity of the VGGT forward pass with the official model on the tiny fixture
//! (`shared/fixtures/vggt-tiny`), on the CPU reference backend and on the GPU backend.

use std::collections::HashMap;

use davggt::io::tensorfile::{self, HostTensor};
use davggt::model::{Config, Taps, Vggt};
use davggt::ops::Backend;
use davggt::ops::cpu::Cpu;
use davggt::partition::descriptors;

use crate::common;

struct Fixture {
    cfg: Config,
    expected: HashMap<String, HostTensor>,
    intermediates: HashMap<String, HostTensor>,
    tol: serde_json::Value,
    dir: std::path::PathBuf,
}

fn fixture() -> Option<Fixture> {
    let dir = common::fixtures("vggt-tiny")?;
    let cfg = Config::from_json_file(&dir.join("config.json")).unwrap();
    let (expected, _) = tensorfile::read(&dir.join("expected.safetensors")).unwrap();
    let (intermediates, _) = tensorfile::read(&dir.join("intermediates.safetensors")).unwrap();
    let tol = common::json(&dir.join("tolerances.json"));
    Some(Fixture {
        cfg,
        expected,
        intermediates,
        tol,
        dir,
    })
}

impl Fixture {
    fn tol(&self, name: &str) -> (f32, f32) {
        let t = &self.tol["files"]["expected"][name];
        (
            t["atol"].as_f64().unwrap() as f32,
            t["rtol"].as_f64().unwrap() as f32,
        )
    }
    /// Intermediates use the tolerance of the output they feed.
    fn tap_tol(&self, name: &str) -> (f32, f32) {
        let consumer = if name.starts_with("dino.") {
            "dino.patch_tokens"
        } else if name.starts_with("aggregator.") {
            "aggregated_tokens.0"
        } else if name.starts_with("camera.") {
            "camera.pose_enc"
        } else if name.starts_with("depth_head.") {
            "depth"
        } else {
            "world_points"
        };
        self.tol(consumer)
    }
}

fn check_all<B: Backend>(b: &B, fx: &Fixture, label: &str) {
    let model = Vggt::load(b, &fx.cfg, &fx.dir.join("weights.safetensors")).unwrap();
    let images = &fx.expected["images"];
    let x = b.upload(&images.data, &images.shape).unwrap();
    let mut taps = Taps::collect();
    let pred = model.forward_taps(b, &x, &mut taps).unwrap();
    let host = pred.read_back(b).unwrap();
    let mut got: Vec<(String, Vec<usize>, Vec<f32>)> = davggt::scene::fixture_tensors(&host);
    let (m, n) = descriptors(b, &pred.patch_tokens).unwrap();
    let g = b.gram(&n).unwrap();
    let desc = [&m, &n, &g].map(|t| (b.shape(t), b.download(t).unwrap()));
    for (name, (shape, data)) in [
        "descriptor.mean_pooled",
        "descriptor.normalized",
        "descriptor.similarity",
    ]
    .into_iter()
    .zip(desc)
    {
        got.push((name.into(), shape, data));
    }
    let mut worst = Vec::new();
    let mut seen = 0;
    for (name, shape, data) in &got {
        let want = &fx.expected[name];
        assert_eq!(shape, &want.shape, "{label} {name}: shape");
        let (atol, rtol) = fx.tol(name);
        let w = common::assert_close(&format!("{label} {name}"), data, &want.data, atol, rtol);
        worst.push((name.clone(), w));
        seen += 1;
    }
    // Every expected output except the inputs was compared.
    assert_eq!(seen, fx.expected.len() - 2, "{label}: outputs compared");
    // Debug taps: stack repeated names (per-iteration camera tensors).
    let mut stacked: HashMap<String, Vec<f32>> = HashMap::new();
    for (name, t) in taps.0.take().unwrap() {
        stacked
            .entry(name)
            .or_default()
            .extend(b.download(&t).unwrap());
    }
    let mut tapped = 0;
    for (name, want) in &fx.intermediates {
        let Some(data) = stacked.get(name) else {
            panic!("{label}: no tap for intermediate {name}");
        };
        let (atol, rtol) = fx.tap_tol(name);
        let w = common::assert_close(&format!("{label} {name}"), data, &want.data, atol, rtol);
        worst.push((name.clone(), w));
        tapped += 1;
    }
    assert_eq!(tapped, fx.intermediates.len());
    worst.sort_by(|a, b| b.1.partial_cmp(&a.1).unwrap());
    eprintln!("{label}: worst fractions of tolerance: {:?}", &worst[..5]);
}

#[test]
fn tiny_fixture_cpu_every_output_and_intermediate() {
    let Some(fx) = fixture() else { return };
    check_all(&Cpu, &fx, "cpu");
}

/// The native CPU backend reads the fixture's f16 checkpoint in place (widened per block).
#[test]
fn tiny_fixture_host_every_output_and_intermediate() {
    let Some(fx) = fixture() else { return };
    let h = common::host();
    let m = Vggt::load(&h, &fx.cfg, &fx.dir.join("weights.safetensors")).unwrap();
    assert_eq!(
        m.aggregator.frame_blocks[0].qkv.weight.storage_kind(),
        "f16 (mapped)"
    );
    drop(m);
    check_all(&h, &fx, "host");
}

/// The same checkpoint rewritten as f32 (exactly the f16 values): used in place from the map.
#[test]
fn tiny_fixture_host_f32_checkpoint_in_place() {
    let Some(fx) = fixture() else { return };
    let (tensors, _) = tensorfile::read(&fx.dir.join("weights.safetensors")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // Named as in the fixture so `check_all` loads it from `fx.dir`.
    let path = dir.path().join("weights.safetensors");
    let list: Vec<(String, Vec<usize>, Vec<f32>)> = tensors
        .into_iter()
        .map(|(k, t)| (k, t.shape, t.data))
        .collect();
    tensorfile::write(&path, &list, &Default::default()).unwrap();
    let mut fx = fx;
    let h = common::host();
    let m = Vggt::load(&h, &fx.cfg, &path).unwrap();
    assert_eq!(
        m.aggregator.frame_blocks[0].qkv.weight.storage_kind(),
        "f32 (mapped)"
    );
    drop(m);
    fx.dir = dir.path().to_path_buf();
    check_all(&h, &fx, "host-f32");
}

/// A bf16 checkpoint (the fixture's weights rounded to bf16) stays bf16 in memory on the CPU
/// backend and gives the reference's results on the same rounded values. The fixture's
/// expected values do not apply (bf16 moves the weights), so the reference is the judge, at
/// the fixture's tolerances.
#[test]
fn tiny_fixture_host_bf16_checkpoint_matches_the_reference() {
    use safetensors::{Dtype, tensor::TensorView};
    let Some(fx) = fixture() else { return };
    let (tensors, _) = tensorfile::read(&fx.dir.join("weights.safetensors")).unwrap();
    let bits: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(k, t)| {
            let b = t
                .data
                .iter()
                .flat_map(|v| half::bf16::from_f32(*v).to_le_bytes())
                .collect();
            (k, t.shape, b)
        })
        .collect();
    let views: Vec<(&str, TensorView)> = bits
        .iter()
        .map(|(k, s, b)| {
            (
                k.as_str(),
                TensorView::new(Dtype::BF16, s.clone(), b).unwrap(),
            )
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("weights-bf16.safetensors");
    std::fs::write(&path, safetensors::serialize(views, None).unwrap()).unwrap();
    let h = common::host();
    let hm = Vggt::load(&h, &fx.cfg, &path).unwrap();
    assert_eq!(
        hm.aggregator.frame_blocks[0].qkv.weight.storage_kind(),
        "bf16 (mapped)"
    );
    let cm = Vggt::load(&Cpu, &fx.cfg, &path).unwrap();
    let images = &fx.expected["images"];
    let run = |name: &str| -> Vec<(String, Vec<usize>, Vec<f32>)> {
        if name == "host" {
            let x = h.upload(&images.data, &images.shape).unwrap();
            davggt::scene::fixture_tensors(&hm.forward(&h, &x).unwrap().read_back(&h).unwrap())
        } else {
            let x = Cpu.upload(&images.data, &images.shape).unwrap();
            davggt::scene::fixture_tensors(&cm.forward(&Cpu, &x).unwrap().read_back(&Cpu).unwrap())
        }
    };
    let (got, want) = (run("host"), run("cpu"));
    assert_eq!(got.len(), want.len());
    for ((name, shape, a), (_, shape_e, e)) in got.iter().zip(&want) {
        assert_eq!(shape, shape_e, "{name}");
        let (atol, rtol) = fx.tol(name);
        common::assert_close(&format!("host-bf16 {name}"), a, e, atol, rtol);
    }
}

#[test]
fn tiny_fixture_gpu_every_output_and_intermediate() {
    let Some(fx) = fixture() else { return };
    let Some(gpu) = common::gpu() else { return };
    check_all(&gpu, &fx, "gpu");
}

/// `davggt infer --cpu --input-tensor … --dump …` end to end: every tensor of the fixture's
/// `expected.safetensors`, same names and shapes, within tolerance.
/// The GPU class's kernels (register-tiled Linear, workgroup-tiled attention and convolutions)
/// forced on whatever adapter there is: the kernels a real GPU runs, at the fixture's tolerances.
#[test]
fn tiny_fixture_gpu_class_kernels_every_output_and_intermediate() {
    let Some(fx) = fixture() else { return };
    let Some(gpu) = common::gpu_with(davggt::GpuOptions {
        force_class: Some(davggt::gpu::AdapterClass::Gpu),
        ..Default::default()
    }) else {
        return;
    };
    check_all(&gpu, &fx, "gpu class");
}

#[test]
fn infer_cli_dump_matches_the_fixture() {
    let Some(fx) = fixture() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("dump.safetensors");
    let status = common::davggt_cmd()
        .args(["infer", "--device", "cpu", "--weights"])
        .arg(fx.dir.join("weights.safetensors"))
        .arg("--config")
        .arg(fx.dir.join("config.json"))
        .arg("--input-tensor")
        .arg(fx.dir.join("expected.safetensors"))
        .arg("--dump")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let (dump, _) = tensorfile::read(&out).unwrap();
    let mut names: Vec<_> = dump.keys().cloned().collect();
    names.sort();
    let mut want: Vec<_> = fx.expected.keys().cloned().collect();
    want.sort();
    assert_eq!(names, want);
    for (name, e) in &fx.expected {
        let d = &dump[name];
        assert_eq!(d.shape, e.shape, "{name}");
        let (atol, rtol) = if name == "images" || name == "patch_start_idx" {
            (0.0, 0.0)
        } else {
            fx.tol(name)
        };
        common::assert_close(&format!("cli {name}"), &d.data, &e.data, atol, rtol);
    }
}

/// Weights kept in f16 on the GPU: the fixture's weights are f16 values, so storing them as f16
/// loses nothing and the same tolerances hold.
#[test]
fn tiny_fixture_gpu_f16_weights() {
    let Some(fx) = fixture() else { return };
    let Some(gpu) = common::gpu() else { return };
    if !gpu.set_weights_f16(true) {
        eprintln!("SKIPPED: no shader-f16 on this adapter");
        return;
    }
    let m = Vggt::load(&gpu, &fx.cfg, &fx.dir.join("weights.safetensors")).unwrap();
    assert_eq!(
        m.aggregator.frame_blocks[0].qkv.weight.dtype(),
        davggt::gpu::DType::F16
    );
    assert_eq!(m.depth.layer_rn[0].weight.dtype(), davggt::gpu::DType::F16);
    drop(m);
    check_all(&gpu, &fx, "gpu-f16");
}

/// `davggt selftest` passes on the fixture as it is and fails, naming the output, when one
/// expected tensor is moved past its tolerance.
#[test]
fn selftest_command_passes_and_catches_a_wrong_output() {
    let Some(f) = fixture() else { return };
    let out = common::davggt(&[
        "selftest",
        "--device",
        "cpu",
        "--fixture",
        f.dir.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("all outputs within"), "{stdout}");
    for name in [
        "depth",
        "camera.pose_enc",
        "world_points",
        "descriptor.similarity",
    ] {
        assert!(
            stdout
                .lines()
                .any(|l| l.trim_start().starts_with(name) && l.ends_with("ok")),
            "{name} not compared: {stdout}"
        );
    }
    // A copy of the fixture whose expected depth is off by 10× its tolerance at one pixel.
    let dir = tempfile::tempdir().unwrap();
    for file in ["config.json", "weights.safetensors", "tolerances.json"] {
        std::fs::copy(f.dir.join(file), dir.path().join(file)).unwrap();
    }
    let (atol, _) = f.tol("depth");
    let mut tensors: Vec<(String, Vec<usize>, Vec<f32>)> = f
        .expected
        .iter()
        .map(|(k, t)| (k.clone(), t.shape.clone(), t.data.clone()))
        .collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let depth = tensors.iter_mut().find(|t| t.0 == "depth").unwrap();
    depth.2[7] += 10.0 * atol;
    tensorfile::write(
        &dir.path().join("expected.safetensors"),
        &tensors,
        &Default::default(),
    )
    .unwrap();
    let out = common::davggt(&[
        "selftest",
        "--device",
        "cpu",
        "--fixture",
        dir.path().to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}");
    assert!(
        stdout
            .lines()
            .any(|l| l.trim_start().starts_with("depth ") && l.ends_with("FAIL")),
        "{stdout}"
    );
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("1 output(s) outside"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
