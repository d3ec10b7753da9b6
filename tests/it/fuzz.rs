//! Hostile inputs for every parser, generated and mutated from valid ones (seeded, bounded): the
//! safetensors reader (checkpoints and tensor files), the config, the image decoders, and the
//! descriptor and split inputs of the partitioner. Each must return a value or a clear error: no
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
