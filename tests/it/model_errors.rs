//! Frame-order semantics, odd input sizes, frame-batch invariance and clear errors, on the tiny
//! fixture's model (CPU reference backend, and the GPU backend when one is present).

use std::collections::BTreeMap;
use std::path::PathBuf;

use davggt::io::tensorfile::{self, HostTensor};
use davggt::model::{Config, HostOutputs, Vggt, Weights};
use davggt::ops::Backend;
use davggt::ops::cpu::Cpu;
use davggt::scene::fixture_tensors;

use crate::common;

struct Tiny {
    cfg: Config,
    dir: PathBuf,
    images: HostTensor,
}

fn tiny() -> Option<Tiny> {
    let dir = common::fixtures("vggt-tiny")?;
    let cfg = Config::from_json_file(&dir.join("config.json")).unwrap();
    let images = tensorfile::read_one(&dir.join("expected.safetensors"), "images").unwrap();
    Some(Tiny { cfg, dir, images })
}

fn model<B: Backend>(b: &B, t: &Tiny) -> Vggt<B> {
    Vggt::load(b, &t.cfg, &t.dir.join("weights.safetensors")).unwrap()
}

fn run<B: Backend>(b: &B, m: &Vggt<B>, data: &[f32], shape: &[usize]) -> HostOutputs {
    let x = b.upload(data, shape).unwrap();
    m.forward(b, &x).unwrap().read_back(b).unwrap()
}

/// One of the official outputs, decoded cameras included, by its fixture name.
fn output(p: &HostOutputs, name: &str) -> Vec<f32> {
    fixture_tensors(p)
        .into_iter()
        .find(|(n, _, _)| n == name)
        .unwrap_or_else(|| panic!("no output {name}"))
        .2
}

/// Frames of `[S, 3, H, W]` data in the given order.
fn reorder(data: &[f32], shape: &[usize], order: &[usize]) -> Vec<f32> {
    let per: usize = shape[1..].iter().product();
    order
        .iter()
        .flat_map(|&f| data[f * per..(f + 1) * per].iter().copied())
        .collect()
}

/// Per-frame slices of a tensor whose frame axis is `axis` (leading dims before it are 1).
fn frame(v: &[f32], frames: usize, f: usize) -> &[f32] {
    let per = v.len() / frames;
    &v[f * per..(f + 1) * per]
}

fn check_permutation<B: Backend>(b: &B, t: &Tiny, label: &str) {
    let m = model(b, t);
    let sh = &t.images.shape;
    let base = run(b, &m, &t.images.data, sh);
    let swapped = run(b, &m, &reorder(&t.images.data, sh, &[0, 2, 1]), sh);
    let s = 3;
    let map = [0usize, 2, 1];
    let mut worst = 0f32;
    let pose_list = |p: &HostOutputs, it: usize, f: usize| -> Vec<f32> {
        p.pose_enc_list[(it * s + f) * 9..(it * s + f) * 9 + 9].to_vec()
    };
    for (f, &g) in map.iter().enumerate() {
        let pairs: Vec<(&str, Vec<f32>, Vec<f32>)> = vec![
            (
                "depth",
                frame(&swapped.depth, s, f).to_vec(),
                frame(&base.depth, s, g).to_vec(),
            ),
            (
                "world_points",
                frame(&swapped.world_points, s, f).to_vec(),
                frame(&base.world_points, s, g).to_vec(),
            ),
            (
                "world_points_conf",
                frame(&swapped.world_points_conf, s, f).to_vec(),
                frame(&base.world_points_conf, s, g).to_vec(),
            ),
            (
                "extrinsic",
                frame(&output(&swapped, "camera.extrinsic"), s, f).to_vec(),
                frame(&output(&base, "camera.extrinsic"), s, g).to_vec(),
            ),
            (
                "world_points_from_depth",
                frame(&output(&swapped, "world_points_from_depth"), s, f).to_vec(),
                frame(&output(&base, "world_points_from_depth"), s, g).to_vec(),
            ),
            (
                "pose_enc_list[0]",
                pose_list(&swapped, 0, f),
                pose_list(&base, 0, g),
            ),
        ];
        for (name, a, e) in pairs {
            worst = worst.max(common::max_abs_diff(&a, &e));
            common::assert_close(
                &format!("{label} swap {name} frame {f}"),
                &a,
                &e,
                2e-4,
                1e-5,
            );
        }
        for ((i, _, a), (_, _, e)) in swapped.aggregated.iter().zip(&base.aggregated) {
            common::assert_close(
                &format!("{label} swap aggregated_tokens.{i} frame {f}"),
                frame(a, s, f),
                frame(e, s, g),
                1e-4,
                1e-5,
            );
        }
    }
    eprintln!("{label}: swapping frames 1 and 2 permutes outputs (max |Δ| {worst:e})");
    // A different reference frame changes the world frame: frame 2 first.
    let moved = run(b, &m, &reorder(&t.images.data, sh, &[2, 0, 1]), sh);
    let d = common::max_abs_diff(
        frame(&moved.world_points, s, 0),
        frame(&base.world_points, s, 2),
    );
    let e = common::max_abs_diff(
        frame(&output(&moved, "camera.extrinsic"), s, 1),
        frame(&output(&base, "camera.extrinsic"), s, 0),
    );
    eprintln!(
        "{label}: moving frame 2 to position 0 changes world points by {d}, extrinsics by {e}"
    );
    assert!(
        d > 1e-2 && e > 1e-2,
        "{label}: reference frame change had no effect"
    );
}

#[test]
fn permutation_of_frames_1_and_2_permutes_outputs_cpu() {
    let Some(t) = tiny() else { return };
    check_permutation(&Cpu, &t, "cpu");
}

#[test]
fn permutation_of_frames_1_and_2_permutes_outputs_host() {
    let Some(t) = tiny() else { return };
    check_permutation(&common::host(), &t, "host");
}

#[test]
fn permutation_of_frames_1_and_2_permutes_outputs_gpu() {
    let Some(t) = tiny() else { return };
    let Some(g) = common::gpu() else { return };
    check_permutation(&g, &t, "gpu");
}

/// Portrait input and an odd patch-grid width (the DPT's stride-2 ⌈·/2⌉ path); frame batching
/// must not change results. `other` (the GPU) is compared with the CPU reference when given.
/// `cpu_ref`: compare with the reference backend too; `exact`: frames batched differently
/// (DINO and DPT chunks of one frame) must give the same bits, not only close values.
fn check_odd_sizes<B: Backend>(b: &B, t: &Tiny, label: &str, cpu_ref: bool, exact: bool) {
    let mut m = model(b, t);
    let cpu_model = cpu_ref.then(|| model(&Cpu, t));
    for (h, w) in [(112usize, 84usize), (70, 98)] {
        let s = 2;
        let data = common::rand_vec(s * 3 * h * w, (h * w) as u64)
            .into_iter()
            .map(|v| 0.5 + 0.5 * v)
            .collect::<Vec<_>>();
        let shape = [s, 3, h, w];
        m.opts.dino_chunk = 8;
        m.opts.dpt_chunk = 8;
        let all = run(b, &m, &data, &shape);
        assert_eq!(all.depth.len(), s * h * w);
        assert_eq!(all.world_points.len(), s * h * w * 3);
        assert!(
            all.depth
                .iter()
                .chain(&all.world_points)
                .all(|v| v.is_finite()),
            "{label} {h}x{w}: non-finite output"
        );
        m.opts.dino_chunk = 1;
        m.opts.dpt_chunk = 1;
        let chunked = run(b, &m, &data, &shape);
        for (name, a, e) in [
            ("patch_tokens", &chunked.patch_tokens, &all.patch_tokens),
            ("depth", &chunked.depth, &all.depth),
            ("depth_conf", &chunked.depth_conf, &all.depth_conf),
            ("world_points", &chunked.world_points, &all.world_points),
            ("pose_enc_list", &chunked.pose_enc_list, &all.pose_enc_list),
        ] {
            let what = format!("{label} {h}x{w} chunked {name}");
            if exact {
                assert!(a == e, "{what}: not the same bits as one batch");
            } else {
                common::assert_close(&what, a, e, 1e-5, 1e-6);
            }
        }
        if let Some(cm) = &cpu_model {
            let r = run(&Cpu, cm, &data, &shape);
            for (name, a, e, atol) in [
                ("patch_tokens", &all.patch_tokens, &r.patch_tokens, 1e-4),
                ("pose_enc_list", &all.pose_enc_list, &r.pose_enc_list, 5e-5),
                ("depth", &all.depth, &r.depth, 5e-4),
                ("depth_conf", &all.depth_conf, &r.depth_conf, 1e-4),
                ("world_points", &all.world_points, &r.world_points, 2e-3),
                (
                    "world_points_conf",
                    &all.world_points_conf,
                    &r.world_points_conf,
                    2e-4,
                ),
            ] {
                common::assert_close(&format!("{label} vs cpu {h}x{w} {name}"), a, e, atol, 1e-5);
            }
        }
    }
}

#[test]
fn odd_sizes_and_frame_batching_cpu() {
    let Some(t) = tiny() else { return };
    check_odd_sizes(&Cpu, &t, "cpu", false, false);
}

#[test]
fn odd_sizes_and_frame_batching_host_matches_cpu() {
    let Some(t) = tiny() else { return };
    check_odd_sizes(&common::host(), &t, "host", true, true);
}

#[test]
fn odd_sizes_and_frame_batching_host_f32_matches_cpu() {
    let Some(t) = tiny() else { return };
    let host = davggt::ops::host::Host::new(davggt::ops::host::HostOptions {
        threads: Some(2),
        matmul: davggt::ops::host::MatmulPrecision::F32,
        ..Default::default()
    })
    .unwrap();
    check_odd_sizes(&host, &t, "host f32", true, true);
}

#[test]
fn odd_sizes_and_frame_batching_gpu_matches_cpu() {
    let Some(t) = tiny() else { return };
    let Some(g) = common::gpu() else { return };
    check_odd_sizes(&g, &t, "gpu", true, false);
}

/// `forward_from_tokens` with cached DINO tokens equals the full forward.
#[test]
fn forward_from_cached_tokens_equals_forward() {
    let Some(t) = tiny() else { return };
    let m = model(&Cpu, &t);
    let x = Cpu.upload(&t.images.data, &t.images.shape).unwrap();
    let full = m.forward(&Cpu, &x).unwrap().read_back(&Cpu).unwrap();
    let tokens = m.encode_frames(&Cpu, &x).unwrap();
    let (h, w) = (t.images.shape[2], t.images.shape[3]);
    let again = m
        .forward_from_tokens(&Cpu, &tokens, h, w)
        .unwrap()
        .read_back(&Cpu)
        .unwrap();
    assert_eq!(full.depth, again.depth);
    assert_eq!(full.pose_enc_list, again.pose_enc_list);
}

fn err_text<T>(r: anyhow::Result<T>) -> String {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn bad_input_shapes_give_clear_errors() {
    let Some(t) = tiny() else { return };
    let m = model(&Cpu, &t);
    let run_shape = |shape: &[usize]| {
        let n: usize = shape.iter().product();
        let x = Cpu.upload(&vec![0.5; n], shape).unwrap();
        err_text(m.forward(&Cpu, &x))
    };
    let e = run_shape(&[1, 3, 84, 100]);
    assert!(e.contains("multiple of the patch size 14"), "{e}");
    let e = run_shape(&[2, 3, 85, 112]);
    assert!(e.contains("85×112"), "{e}");
    let e = run_shape(&[0, 3, 84, 112]);
    assert!(e.contains("no frames"), "{e}");
    let e = run_shape(&[1, 4, 84, 112]);
    assert!(e.contains("[S, 3, H, W]"), "{e}");
    let tokens = Cpu.upload(&[0.0; 10 * 384], &[1, 10, 384]).unwrap();
    let e = err_text(m.forward_from_tokens(&Cpu, &tokens, 84, 112));
    assert!(e.contains("patch grid"), "{e}");
}

#[test]
fn too_large_input_is_refused_before_any_work() {
    let Some(t) = tiny() else { return };
    let mut m = model(&Cpu, &t);
    // A device that allows 4 MiB per buffer: the tiny model's global attention on 3 frames
    // fits, 64 frames do not.
    m.opts.max_tensor_bytes = Some(4 << 20);
    assert!(m.check_images(&[3, 3, 84, 112]).is_ok());
    let e = err_text(m.check_images(&[64, 3, 84, 112]));
    assert!(e.contains("more than the device allows"), "{e}");
    assert!(e.contains("4194304 bytes"), "{e}");
}

#[test]
fn checkpoint_with_missing_and_misshaped_tensors_lists_them_all() {
    let Some(t) = tiny() else { return };
    let (mut all, _) = tensorfile::read(&t.dir.join("weights.safetensors")).unwrap();
    all.remove("camera_head.embed_pose.bias").unwrap();
    all.remove("depth_head.scratch.refinenet2.out_conv.weight")
        .unwrap();
    let q = all
        .get_mut("aggregator.frame_blocks.1.attn.qkv.weight")
        .unwrap();
    q.shape = vec![1152, 383];
    q.data.truncate(1152 * 383);
    all.insert(
        "aggregator.not_a_key".into(),
        HostTensor {
            shape: vec![2],
            data: vec![0.0; 2],
        },
    );
    // Track-head keys are accepted and ignored.
    all.insert(
        "track_head.tracker.fmap_norm.weight".into(),
        HostTensor {
            shape: vec![128],
            data: vec![1.0; 128],
        },
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.safetensors");
    let list: Vec<(String, Vec<usize>, Vec<f32>)> =
        all.into_iter().map(|(n, t)| (n, t.shape, t.data)).collect();
    tensorfile::write(&path, &list, &BTreeMap::new()).unwrap();
    let e = err_text(Weights::open(&path, &t.cfg));
    for needle in [
        "2 missing key(s)",
        "camera_head.embed_pose.bias",
        "depth_head.scratch.refinenet2.out_conv.weight",
        "1 unexpected key(s)",
        "aggregator.not_a_key",
        "1 shape mismatch(es)",
        "aggregator.frame_blocks.1.attn.qkv.weight: file has [1152, 383], expected [1152, 384]",
    ] {
        assert!(e.contains(needle), "missing {needle:?} in:\n{e}");
    }
    assert!(!e.contains("track_head"), "{e}");
    // The model constructor fails the same way, before uploading anything.
    let e2 = err_text(Vggt::load(&Cpu, &t.cfg, &path));
    assert!(e2.contains("2 missing key(s)"), "{e2}");
    let e3 = err_text(Weights::open(
        &dir.path().join("absent.safetensors"),
        &t.cfg,
    ));
    assert!(e3.contains("absent.safetensors"), "{e3}");
}

/// Only the layers the heads read are kept; `keep_all_layers` keeps every one, identical.
#[test]
fn only_needed_aggregator_layers_are_kept() {
    let Some(mut t) = tiny() else { return };
    t.cfg.depth.intermediate_layer_idx = [0, 1, 1, 3];
    t.cfg.point.intermediate_layer_idx = [0, 0, 1, 3];
    let mut m = model(&Cpu, &t);
    let x = Cpu.upload(&t.images.data, &t.images.shape).unwrap();
    let some = m.forward(&Cpu, &x).unwrap();
    let kept: Vec<usize> = some.aggregated.iter().map(|(i, _)| *i).collect();
    assert_eq!(kept, vec![0, 1, 3]);
    m.opts.keep_all_layers = true;
    let all = m.forward(&Cpu, &x).unwrap();
    let kept: Vec<usize> = all.aggregated.iter().map(|(i, _)| *i).collect();
    assert_eq!(kept, vec![0, 1, 2, 3]);
    for (i, t) in &some.aggregated {
        let same = &all.aggregated.iter().find(|(j, _)| j == i).unwrap().1;
        assert_eq!(t.data, same.data, "layer {i}");
    }
    assert_eq!(some.depth.data, all.depth.data);
}

/// A full-size VGGT-1B layout (all 1797 tensors, f32, as a sparse file: only the header is
/// read) is accepted key by key, and `davggt inspect` says so.
#[test]
fn full_size_layout_is_accepted_and_inspected() {
    use davggt::model::weights::{WeightFile, compare, expected_keys};
    let specs = expected_keys(&Config::vggt_1b());
    let mut header = serde_json::Map::new();
    let mut off = 0usize;
    for s in &specs {
        let n = s.numel() * 4;
        header.insert(
            s.name.clone(),
            serde_json::json!({"dtype": "F32", "shape": s.shape, "data_offsets": [off, off + n]}),
        );
        off += n;
    }
    let mut text = serde_json::Value::Object(header).to_string();
    while !(text.len() + 8).is_multiple_of(8) {
        text.push(' ');
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vggt-1b-layout.safetensors");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&path).unwrap();
        f.write_all(&(text.len() as u64).to_le_bytes()).unwrap();
        f.write_all(text.as_bytes()).unwrap();
        f.set_len((8 + text.len() + off) as u64).unwrap();
    }
    let file = WeightFile::open(&path).unwrap();
    assert_eq!(file.entries.len(), 1797);
    let m = compare(&file, &specs);
    assert!(m.is_empty(), "{m}");
    let out = common::davggt_cmd()
        .arg("inspect")
        .arg(&path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("tensors:     1797"), "{stdout}");
    assert!(stdout.contains("parameters:  1256537516"), "{stdout}");
    assert!(stdout.contains("track_head"), "{stdout}");
    assert!(stdout.contains("matches VGGT-1B: yes"), "{stdout}");
    // The tiny checkpoint is not VGGT-1B, and inspect lists why.
    let Some(t) = tiny() else { return };
    let out = common::davggt_cmd()
        .arg("inspect")
        .arg(t.dir.join("weights.safetensors"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("matches VGGT-1B: no"), "{stdout}");
    assert!(stdout.contains("shape mismatch(es)"), "{stdout}");
}

/// A seeded random model (the benchmark model) predicts usable cameras: positive fields of view,
/// hence finite intrinsics, so its results can be exported. Zero-mean pose weights alone would give
/// FoV ≤ 0 after the ReLU for about half the seeds.
#[test]
fn random_weights_predict_finite_cameras() {
    let Some(t) = tiny() else { return };
    for seed in 0..4 {
        let m = Vggt::random(&Cpu, &t.cfg, seed).unwrap();
        let p = run(&Cpu, &m, &t.images.data, &t.images.shape);
        let named = fixture_tensors(&p);
        let intr = &named
            .iter()
            .find(|(n, _, _)| n == "camera.intrinsic")
            .unwrap()
            .2;
        assert!(intr.iter().all(|v| v.is_finite()), "seed {seed}: {intr:?}");
        let pe = p.pose_enc();
        for f in pe.chunks(9) {
            assert!(f[7] > 0.3 && f[8] > 0.3, "seed {seed}: fov {f:?}");
        }
    }
}
