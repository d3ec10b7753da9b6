//! The memory estimate made from the sizes alone, against the peaks the backends measure when
//! the tiny model really runs: on the GPU (the allocator's live high-water mark, through
//! `DeviceMemory`) and on the CPU backend (its pool's live high-water mark plus the checkpoint
//! bytes it uses in place from the memory map).

use davggt::model::memory::{MemoryEstimate, WeightStorage};
use davggt::model::weights::{WeightFile, expected_keys, is_ignored_key};
use davggt::model::{Config, Vggt};
use davggt::ops::DeviceMemory;
use davggt::ops::host::Host;
use davggt::pipeline::{
    ChunkBackend, ChunkModel, MemoryFrames, ReconstructOptions, VggtChunkModel,
};
use davggt::scene::ImageSize;

use crate::common;

/// The estimate must lie within this factor of the measured peak, either way.
const LOW: f64 = 0.7;
const HIGH: f64 = 1.5;

/// The sizes of one check: `n` frames of `h × w`, all in one pass.
struct Case {
    n: usize,
    h: usize,
    w: usize,
}

/// Weights dominate (the tiny model's 17.8 M parameters beside a few small frames), then the
/// activations do (the DPT heads at full resolution over a batch of larger frames).
const CASES: [Case; 2] = [
    Case { n: 3, h: 56, w: 70 },
    Case {
        n: 6,
        h: 168,
        w: 224,
    },
];

fn images(c: &Case) -> Vec<Vec<f32>> {
    (0..c.n)
        .map(|i| {
            common::rand_vec(3 * c.h * c.w, 77 + i as u64)
                .iter()
                .map(|v| 0.5 + 0.5 * v)
                .collect()
        })
        .collect()
}

fn options(c: &Case) -> ReconstructOptions {
    ReconstructOptions {
        chunk_size: c.n,
        encode_batch: c.n,
        ..ReconstructOptions::default()
    }
}

/// Runs the encoder on every frame, then one chunk of them, as the pipeline does (each stage
/// its own measurement window, pooled buffers returned between them); returns the largest of
/// the stages' peaks as `measure` reads it.
fn run_stages<B: ChunkBackend + Clone>(
    b: &B,
    c: &Case,
    measure: impl Fn(&B) -> u64,
) -> Option<u64> {
    let (config, weights) = common::tiny()?;
    let cfg = Config::from_json_file(&config).unwrap();
    let model = Vggt::load(b, &cfg, &weights).unwrap();
    let frames = MemoryFrames {
        h: c.h,
        w: c.w,
        images: images(c),
    };
    let mut m = VggtChunkModel::new(b.clone(), model, Box::new(frames)).unwrap();
    let all: Vec<usize> = (0..c.n).collect();
    b.trim();
    b.reset_peak();
    let tokens = m.encode(&all).unwrap();
    let encode = measure(b);
    m.release_device_memory();
    b.reset_peak();
    m.run_chunk(&tokens).unwrap();
    Some(encode.max(measure(b)))
}

fn estimate(c: &Case, storage: WeightStorage) -> Option<MemoryEstimate> {
    let (config, _) = common::tiny()?;
    let cfg = Config::from_json_file(&config).unwrap();
    let size = ImageSize {
        width: c.w,
        height: c.h,
    };
    Some(options(c).memory_estimate(&cfg, c.n, size, storage, false))
}

fn check(what: &str, c: &Case, e: &MemoryEstimate, measured: u64) -> f64 {
    let ratio = e.device_peak() as f64 / measured as f64;
    eprintln!(
        "{what}, {} frame(s) of {}×{}: estimate {} bytes (weights {}, encoder {}, aggregator {}, heads {}), measured {measured}: ratio {ratio:.3}",
        c.n,
        c.w,
        c.h,
        e.device_peak(),
        e.weights,
        e.encoder,
        e.aggregator,
        e.heads
    );
    assert!(
        (LOW..=HIGH).contains(&ratio),
        "{what}: the estimate {} is {ratio:.2}× the measured peak {measured}",
        e.device_peak()
    );
    ratio
}

#[test]
fn estimate_follows_the_gpu_peak() {
    let Some(gpu) = common::gpu() else {
        return;
    };
    for c in &CASES {
        let Some(measured) = run_stages(&gpu, c, |g| g.peak_live_bytes().unwrap()) else {
            return;
        };
        let e = estimate(c, WeightStorage::F32).unwrap();
        check("GPU", c, &e, measured);
    }
}

/// Bytes of the checkpoint's tensors the CPU backend reads in place (not in its pool): 16-bit
/// matrices (an f32 checkpoint would be mapped whole).
fn mapped_bytes(file: &WeightFile, cfg: &Config) -> u64 {
    expected_keys(cfg)
        .iter()
        .filter(|s| !is_ignored_key(&s.name))
        .filter_map(|s| file.entries.get(&s.name))
        .filter(|e| match e.dtype.as_str() {
            "F32" => true,
            "F16" | "BF16" => Host::is_matrix(&e.shape),
            _ => false,
        })
        .map(|e| (e.end - e.start) as u64)
        .sum()
}

#[test]
fn estimate_follows_the_cpu_backend_peak() {
    let Some((config, weights)) = common::tiny() else {
        return;
    };
    let cfg = Config::from_json_file(&config).unwrap();
    let file = WeightFile::open(&weights).unwrap();
    let mapped = mapped_bytes(&file, &cfg);
    assert!(mapped > 0);
    let host = common::host();
    for c in &CASES {
        let pooled = run_stages(&host, c, |h| h.memory().peak_live_bytes).unwrap();
        // The fixture is an f16 checkpoint: the CPU backend keeps its matrices 16-bit.
        let e = estimate(c, WeightStorage::F16Matrices).unwrap();
        check("CPU backend", c, &e, pooled + mapped);
    }
}
