//! Hostile inputs for every parser, generated and mutated from valid ones (seeded, bounded): the
//! safetensors reader (checkpoints and tensor files), the config, the image decoders, the
//! descriptor and split inputs of the partitioner, and the viewer's results reader
//! (`points.ply`, `cameras.json`). Each must return a value or a clear error: no
//! panic, no allocation beyond what the input's real size allows.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use davggt::model::Config;
use davggt::model::weights::WeightFile;
use davggt::partition::{self, Descriptors, PartitionConfig, Similarity};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common;

/// `bytes` with a few random edits: flipped bytes, overwritten runs, a cut, a duplicated slice.
fn mutate(rng: &mut ChaCha8Rng, bytes: &[u8]) -> Vec<u8> {
    let mut v = bytes.to_vec();
    for _ in 0..rng.random_range(1..4) {
        if v.is_empty() {
            v.push(rng.random());
            continue;
        }
        let i = rng.random_range(0..v.len());
        match rng.random_range(0..5) {
            0 => v[i] ^= 1 << rng.random_range(0..8),
            1 => v[i] = [0, 0xff, b'9', b'"', b'-'][rng.random_range(0..5)],
            2 => v.truncate(i),
            3 => {
                let n = rng.random_range(1..16).min(v.len() - i);
                let piece = v[i..i + n].to_vec();
                v.splice(i..i, piece);
            }
            _ => {
                for b in v.iter_mut().skip(i).take(8) {
                    *b = rng.random();
                }
            }
        }
    }
    v
}

/// Runs `f` on many inputs; a panic fails the test with the seed and input that caused it.
fn no_panic(
    what: &str,
    inputs: impl Iterator<Item = Vec<u8>>,
    f: impl Fn(&[u8]) -> Option<String>,
) {
    for (k, input) in inputs.enumerate() {
        match catch_unwind(AssertUnwindSafe(|| f(&input))) {
            Ok(Some(err)) => assert!(!err.trim().is_empty(), "{what} #{k}: an empty error"),
            Ok(None) => {}
            Err(_) => panic!(
                "{what} #{k} panicked on {} bytes: {:?}…",
                input.len(),
                &input[..input.len().min(64)]
            ),
        }
    }
}

fn cases(seed: u64, n: usize, base: Vec<u8>) -> impl Iterator<Item = Vec<u8>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(move |_| mutate(&mut rng, &base))
}

/// A small valid safetensors file: f32, f16 and u8 tensors and metadata.
fn small_safetensors() -> Vec<u8> {
    let a: Vec<u8> = (0..24u32).flat_map(|i| (i as f32).to_le_bytes()).collect();
    let b: Vec<u8> = (0..6u16).flat_map(|i| i.to_le_bytes()).collect();
    let c: Vec<u8> = (0..12u8).collect();
    fn t(d: safetensors::Dtype, s: Vec<usize>, x: &[u8]) -> safetensors::tensor::TensorView<'_> {
        safetensors::tensor::TensorView::new(d, s, x).unwrap()
    }
    let meta = std::collections::HashMap::from([("k".to_string(), "v".to_string())]);
    safetensors::serialize(
        [
            ("images", t(safetensors::Dtype::F32, vec![1, 2, 3, 4], &a)),
            ("h", t(safetensors::Dtype::F16, vec![6], &b)),
            ("u", t(safetensors::Dtype::U8, vec![1, 3, 2, 2], &c)),
        ],
        Some(meta),
    )
    .unwrap()
}

/// Headers whose numbers claim far more than the file holds.
fn lying_headers() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for header in [
        r#"{"w":{"dtype":"F32","shape":[4611686018427387904,4],"data_offsets":[0,16]}}"#,
        r#"{"w":{"dtype":"F32","shape":[4],"data_offsets":[0,18446744073709551615]}}"#,
        r#"{"w":{"dtype":"F32","shape":[2,2],"data_offsets":[16,0]}}"#,
        r#"{"w":{"dtype":"Q9","shape":[4],"data_offsets":[0,16]}}"#,
        r#"{"__metadata__":{"a":1}}"#,
        r#"[]"#,
    ] {
        let mut v = (header.len() as u64).to_le_bytes().to_vec();
        v.extend_from_slice(header.as_bytes());
        v.extend([0u8; 16]);
        out.push(v);
    }
    // A header length of 2⁶³ with an 8-byte file.
    out.push((1u64 << 63).to_le_bytes().to_vec());
    out
}

fn write_tmp(dir: &Path, bytes: &[u8]) -> PathBuf {
    let p = dir.join("input.safetensors");
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn safetensors_readers_survive_hostile_files() {
    let t = tempfile::tempdir().unwrap();
    let mut inputs: Vec<Vec<u8>> = cases(1, 1000, small_safetensors()).collect();
    inputs.extend(lying_headers());
    let mut checkpoints = inputs.clone();
    if let Some((_, w)) = common::tiny() {
        // The real checkpoint, mutated: most edits land in its header or its first tensors.
        let bytes = std::fs::read(w).unwrap();
        let head = bytes.len().min(64 << 10);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..40 {
            let mut v = mutate(&mut rng, &bytes[..head]);
            v.extend_from_slice(&bytes[head..]);
            checkpoints.push(v);
        }
    }
    no_panic("checkpoint", checkpoints.into_iter(), |b| {
        WeightFile::open(&write_tmp(t.path(), b))
            .err()
            .map(|e| format!("{e:#}"))
    });
    no_panic("tensor file", inputs.clone().into_iter(), |b| {
        davggt::io::tensorfile::read(&write_tmp(t.path(), b))
            .err()
            .map(|e| format!("{e:#}"))
    });
    no_panic("images tensor", inputs.into_iter(), |b| {
        davggt::io::tensorfile::read_images(&write_tmp(t.path(), b))
            .err()
            .map(|e| format!("{e:#}"))
    });
}

#[test]
fn the_config_parser_survives_hostile_json() {
    let Some((cfg, _)) = common::tiny() else {
        return;
    };
    let text = std::fs::read(cfg).unwrap();
    let mut inputs: Vec<Vec<u8>> = cases(3, 2000, text.clone()).collect();
    // Well-formed JSON with hostile values in every numeric field.
    let v: serde_json::Value = serde_json::from_slice(&text).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..500 {
        let mut w = v.clone();
        poison(&mut w, &mut rng);
        inputs.push(w.to_string().into_bytes());
    }
    no_panic("config", inputs.into_iter(), |b| {
        let s = String::from_utf8_lossy(b);
        Config::from_json_str(&s)
            .and_then(|c| c.validate().map(|_| c))
            .err()
            .map(|e| format!("{e:#}"))
    });
}

/// Replaces a few numbers and strings of `v` with extremes, negatives, zero or the wrong type.
fn poison(v: &mut serde_json::Value, rng: &mut ChaCha8Rng) {
    use serde_json::Value;
    match v {
        Value::Object(m) => m.values_mut().for_each(|x| poison(x, rng)),
        Value::Array(a) => a.iter_mut().for_each(|x| poison(x, rng)),
        _ if rng.random_bool(0.15) => {
            *v = match rng.random_range(0..6) {
                0 => Value::from(0),
                1 => Value::from(-3),
                2 => Value::from(u64::MAX),
                3 => Value::from(1e300),
                4 => Value::from("x"),
                _ => Value::Null,
            }
        }
        _ => {}
    }
}

#[test]
fn image_decoders_survive_hostile_files() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/sample");
    let png = std::fs::read(dir.join("view_0.png")).unwrap();
    let mut inputs: Vec<Vec<u8>> = cases(5, 1200, png).collect();
    if let Some(f) = common::fixtures("preprocess/images") {
        let jpg = std::fs::read(f.join("room_no_overlap_2.jpg")).unwrap();
        inputs.extend(cases(6, 600, jpg));
    }
    no_panic("image", inputs.into_iter(), |b| {
        davggt::io::images::decode_bytes(b, Path::new("fuzz.png"))
            .err()
            .map(|e| format!("{e:#}"))
    });
}

#[test]
fn the_partitioner_survives_hostile_descriptors_and_splits() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for k in 0..400 {
        let n = rng.random_range(0..40usize);
        let d = rng.random_range(0..6usize);
        let len = if rng.random_bool(0.2) {
            rng.random_range(0..n * d + 3)
        } else {
            n * d
        };
        let data: Vec<f32> = (0..len)
            .map(|_| match rng.random_range(0..10) {
                0 => f32::NAN,
                1 => f32::INFINITY,
                2 => 0.0,
                _ => rng.random_range(-1.0..1.0),
            })
            .collect();
        let split = rng.random_bool(0.5).then(|| {
            (0..rng.random_range(0..5))
                .map(|_| {
                    (0..rng.random_range(0..8))
                        .map(|_| rng.random_range(0..n + 3))
                        .collect()
                })
                .collect::<Vec<Vec<usize>>>()
        });
        let cfg = PartitionConfig {
            chunk_size: rng.random_range(0..12),
            iters: rng.random_range(0..3),
            anchor: rng.random_range(0..n + 2),
            initial_split: split,
            ..Default::default()
        };
        let r = catch_unwind(AssertUnwindSafe(|| {
            let sim = Similarity::from_descriptors(Descriptors::new(data, n, d)?);
            partition::partition(&sim, &cfg).map(|_| ())
        }));
        match r {
            Ok(Err(e)) => assert!(!e.to_string().trim().is_empty(), "case {k}: empty error"),
            Ok(Ok(())) => {}
            Err(_) => panic!("case {k} panicked: n {n}, d {d}, len {len}, cfg {cfg:?}"),
        }
    }
}

/// A valid results folder's two files as the library writes them: `points` points of three
/// frames (the PLY writer's layout: `x y z`, colour, `confidence`, `frame`) and three cameras.
fn results_files(points: usize) -> (Vec<u8>, Vec<u8>) {
    use davggt::io::export::{PointCloud, ply};
    let pc = PointCloud {
        xyz: (0..points)
            .map(|i| [i as f64 * 0.1, -(i as f64) * 0.05, 2.0 + i as f64 * 0.01])
            .collect(),
        rgb: (0..points).map(|i| [i as u8, 100, 255 - i as u8]).collect(),
        conf: (0..points).map(|i| 1.0 + i as f32).collect(),
        frame: (0..points).map(|i| (i % 3) as u32).collect(),
        pixel: vec![(0, 0); points],
        threshold: None,
    };
    let frames: Vec<serde_json::Value> = (0..3)
        .map(|i| {
            let r = glam::DMat3::from_rotation_y(0.3 * i as f64);
            serde_json::json!({
                "index": i,
                "extrinsic": (0..3).map(|row| {
                    let rr = r.row(row);
                    vec![rr.x, rr.y, rr.z, 0.1 * i as f64]
                }).collect::<Vec<_>>(),
                "intrinsic_original": [[120.0, 0.0, 80.0], [0.0, 120.0, 60.0], [0.0, 0.0, 1.0]],
                "original_size": {"width": 160, "height": 120},
            })
        })
        .collect();
    let cams =
        serde_json::to_vec_pretty(&serde_json::json!({"generator": "fuzz", "frames": frames}));
    (ply::ply_bytes(&pc, "fuzz"), cams.unwrap())
}

/// PLY headers (over the valid body) whose claims are false: vertex counts past the data, far
/// past any memory, negative or not numbers, elements before the vertices that claim the whole
/// file, properties of other types, lists, other formats.
fn lying_ply_headers(ply: &[u8]) -> Vec<Vec<u8>> {
    let end = b"end_header\n";
    let at = ply.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    let (header, body) = (std::str::from_utf8(&ply[..at]).unwrap(), &ply[at..]);
    let count = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .unwrap()
        .to_string();
    let vertex = format!("element vertex {count}");
    let mut edits: Vec<String> = [
        "element vertex 0".to_string(),
        format!("element vertex {}", count.parse::<u64>().unwrap() + 1),
        "element vertex 1000000000000".into(),
        format!("element vertex {}", u64::MAX),
        format!("element vertex {}", u128::MAX),
        "element vertex -1".into(),
        "element vertex 1e6".into(),
        "element vertex".into(),
        format!("element face {}\nproperty uchar a\n{vertex}", u64::MAX / 2),
        format!("element face 3\nproperty float a\n{vertex}"),
    ]
    .into_iter()
    .map(|e| header.replace(&vertex, &e))
    .collect();
    for (from, to) in [
        ("property float x", "property double x"),
        ("property float x", "property list uchar int x"),
        ("property float x", "property quad x"),
        ("property float x", ""),
        ("property float x", "property float x\nproperty float x"),
        ("property float confidence", "property double confidence"),
        ("property uint frame", "property float frame"),
        ("property uint frame", "property char frame"),
        ("binary_little_endian", "ascii"),
        ("binary_little_endian 1.0", "binary_little_endian"),
        ("format", "formt"),
        ("end_header", "end_headr"),
    ] {
        edits.push(header.replacen(from, to, 1));
    }
    edits
        .into_iter()
        .map(|h| [h.as_bytes(), body].concat())
        .collect()
}

/// The valid body with non-finite values in every float column and out-of-range frames.
fn poisoned_ply_bodies(ply: &[u8], rng: &mut ChaCha8Rng) -> Vec<Vec<u8>> {
    let end = b"end_header\n";
    let at = ply.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    let header = std::str::from_utf8(&ply[..at]).unwrap();
    // Byte offsets of each property within a record, from the header the writer made.
    let mut offsets = Vec::new();
    let mut stride = 0;
    for l in header.lines() {
        if let Some(p) = l.strip_prefix("property ") {
            let (ty, name) = p.split_once(' ').unwrap();
            let size = match ty {
                "float" | "uint" | "int" => 4,
                "double" => 8,
                _ => 1,
            };
            offsets.push((name.to_string(), ty.to_string(), stride));
            stride += size;
        }
    }
    let records = (ply.len() - at) / stride;
    let mut out = Vec::new();
    for _ in 0..300 {
        let mut v = ply.to_vec();
        for _ in 0..rng.random_range(1..6) {
            let (_, ty, off) = &offsets[rng.random_range(0..offsets.len())];
            let at = at + rng.random_range(0..records) * stride + off;
            let bytes: Vec<u8> = match ty.as_str() {
                "float" => [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -0.0]
                    [rng.random_range(0..5)]
                .to_le_bytes()
                .to_vec(),
                "uint" => [u32::MAX, 3, 1 << 31][rng.random_range(0..3)]
                    .to_le_bytes()
                    .to_vec(),
                _ => vec![rng.random()],
            };
            v[at..at + bytes.len()].copy_from_slice(&bytes);
        }
        out.push(v);
    }
    out
}

/// Removes a field somewhere in `v`, or changes a value's type.
fn break_structure(v: &mut serde_json::Value, rng: &mut ChaCha8Rng) {
    use serde_json::Value;
    match v {
        Value::Object(m) if !m.is_empty() && rng.random_bool(0.2) => {
            let k = m.keys().nth(rng.random_range(0..m.len())).unwrap().clone();
            m.remove(&k);
        }
        Value::Object(m) => m.values_mut().for_each(|x| break_structure(x, rng)),
        Value::Array(a) if !a.is_empty() && rng.random_bool(0.1) => {
            a.truncate(rng.random_range(0..a.len()));
        }
        Value::Array(a) => a.iter_mut().for_each(|x| break_structure(x, rng)),
        _ if rng.random_bool(0.1) => *v = Value::from(vec![1, 2]),
        _ => {}
    }
}

/// Opens a results folder holding `ply` and `cams` (one of them hostile), and draws what it
/// reads the way `render` does (bounds, the preview's view, each camera's view, the points
/// and frustums): an error must name the hostile file; a success must hold no more points than
/// the file's bytes can (a lying count allocated nothing it claimed).
fn open_results(dir: &Path, ply: &[u8], cams: &[u8], hostile: &str) -> Option<String> {
    use davggt::view::{Bounds, Drawing, SceneData, Style, ViewCamera};
    std::fs::write(dir.join("points.ply"), ply).unwrap();
    std::fs::write(dir.join("cameras.json"), cams).unwrap();
    match SceneData::open(dir) {
        Err(e) => {
            let msg = format!("{e:#}");
            assert!(
                msg.contains(&dir.join(hostile).display().to_string()),
                "an error not naming {hostile}: {msg}"
            );
            Some(msg)
        }
        Ok(scene) => {
            assert!(
                scene.points.len() * 3 <= ply.len(),
                "{} points",
                scene.points.len()
            );
            let bounds = Bounds::of_scene(&scene);
            let _ = ViewCamera::preview(&scene, 64, 48);
            for c in &scene.cameras {
                let _ = ViewCamera::through(c, 64, 48);
            }
            let depth = davggt::view::style::frustum_depth(bounds.radius);
            let _ = Drawing::build(&scene, &Style::default(), depth);
            None
        }
    }
}

#[test]
fn the_results_reader_survives_hostile_folders() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path();
    let (ply, cams) = results_files(40);
    assert!(open_results(dir, &ply, &cams, "points.ply").is_none());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut plys: Vec<Vec<u8>> = cases(8, 2500, ply.clone()).collect();
    plys.extend(lying_ply_headers(&ply));
    plys.extend(poisoned_ply_bodies(&ply, &mut rng));
    // Cut at every kind of place: inside the header, at its end, mid-record, one byte short.
    plys.extend((0..ply.len()).step_by(7).map(|n| ply[..n].to_vec()));
    plys.push(ply[..ply.len() - 1].to_vec());
    let errors = std::cell::Cell::new(0);
    no_panic("points.ply", plys.into_iter(), |b| {
        let r = open_results(dir, b, &cams, "points.ply");
        errors.set(errors.get() + usize::from(r.is_some()));
        r
    });
    eprintln!("points.ply: {} refusals", errors.get());
    // Most hostile files are refused (a flipped colour byte is still a valid cloud).
    assert!(errors.get() > 1500, "{} refusals", errors.get());

    let mut jsons: Vec<Vec<u8>> = cases(9, 1500, cams.clone()).collect();
    let v: serde_json::Value = serde_json::from_slice(&cams).unwrap();
    for _ in 0..800 {
        let mut w = v.clone();
        if rng.random_bool(0.5) {
            poison(&mut w, &mut rng);
        } else {
            break_structure(&mut w, &mut rng);
        }
        jsons.push(w.to_string().into_bytes());
    }
    // Non-finite numbers as other writers spell them, and an empty list.
    let text = String::from_utf8(cams.clone()).unwrap();
    for bad in ["NaN", "Infinity", "-Infinity", "1e999", "null", "\"120\""] {
        jsons.push(text.replacen("120.0", bad, 1).into_bytes());
    }
    jsons.push(br#"{"frames": []}"#.to_vec());
    jsons.push(br#"{"frames": {}}"#.to_vec());
    no_panic("cameras.json", jsons.into_iter(), |b| {
        open_results(dir, &ply, b, "cameras.json")
    });
}
