//! The run's memory from its sizes alone, against the budget it runs under, before a weight is
//! read or a frame decoded: the commands that start a run (`reconstruct`, `plan`) refuse one
//! that cannot fit, naming the estimate, the budget and what to change.

use std::path::PathBuf;

use anyhow::{Result, bail};
use davggt::io::preprocess::{PreprocessOptions, batch_size_from_headers};
use davggt::model::Config;
use davggt::model::memory::{MemoryEstimate, WeightStorage};
use davggt::model::weights::WeightFile;
use davggt::pipeline::ReconstructOptions;
use davggt::scene::ImageSize;

use super::device::{DeviceArgs, DeviceKind, gpu_options};
use super::model_args::ModelArgs;

/// The memory a run is allowed, and where that figure comes from.
pub struct Budget {
    pub bytes: u64,
    pub source: String,
    /// A GPU budget holds the device's share only; the host's memory holds everything.
    pub device_only: bool,
}

/// Estimates the run of `paths` and refuses it when the estimate exceeds the budget (on the
/// GPU `--gpu-memory` / `DAVGGT_GPU_MEMORY` when given; on the CPU backend the memory the
/// system says is available). Returns the estimate's peak, `None` when no image header could
/// be read (decoding then names the file).
pub fn check_run_memory(
    device: &DeviceArgs,
    model: &ModelArgs,
    cfg: &Config,
    opts: &ReconstructOptions,
    pre: &PreprocessOptions,
    paths: &[PathBuf],
) -> Result<Option<u64>> {
    let Some([width, height]) = batch_size_from_headers(paths, pre) else {
        return Ok(None);
    };
    let size = ImageSize { width, height };
    let on_host = device.kind() == DeviceKind::Cpu;
    let storage = weight_storage(device, model, on_host);
    let e = opts.memory_estimate(cfg, paths.len(), size, storage, on_host);
    let budget = if on_host {
        available_memory()
    } else {
        gpu_budget(device)?
    };
    if let Some(b) = budget {
        within_budget(&e, &b, opts.largest_pass(paths.len()), size)?;
    }
    Ok(Some(if on_host { e.total() } else { e.device_peak() }))
}

/// How the chosen backend will hold the weights: 16-bit with `--f16-weights`, and on the CPU
/// also when the checkpoint is (its header tells, read without touching the tensors).
pub fn weight_storage(device: &DeviceArgs, model: &ModelArgs, on_host: bool) -> WeightStorage {
    if on_host {
        let half_checkpoint = model
            .local_weights()
            .and_then(|p| WeightFile::open(&p).ok())
            .is_some_and(|f| {
                let half = f
                    .entries
                    .values()
                    .filter(|e| matches!(e.dtype.as_str(), "F16" | "BF16"))
                    .count();
                2 * half > f.entries.len()
            });
        if half_checkpoint || device.f16_weights {
            WeightStorage::F16Matrices
        } else {
            WeightStorage::F32
        }
    } else if device.f16_weights {
        WeightStorage::F16
    } else {
        WeightStorage::F32
    }
}

fn gpu_budget(device: &DeviceArgs) -> Result<Option<Budget>> {
    let opts = gpu_options(device.gpu_memory.as_deref())?;
    let source = if device.gpu_memory.is_some() {
        "--gpu-memory"
    } else {
        "DAVGGT_GPU_MEMORY"
    };
    Ok(opts.memory_budget.map(|bytes| Budget {
        bytes,
        source: source.to_string(),
        device_only: true,
    }))
}

/// `MemAvailable` of `/proc/meminfo`: what the system can hand out without swapping.
fn available_memory() -> Option<Budget> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    Some(Budget {
        bytes: mem_available(&text)?,
        source: "the memory available (MemAvailable in /proc/meminfo)".into(),
        device_only: false,
    })
}

/// The `MemAvailable:` line of a `/proc/meminfo` text, in bytes.
pub fn mem_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let mut words = line["MemAvailable:".len()..].split_whitespace();
    let value: u64 = words.next()?.parse().ok()?;
    match words.next() {
        Some("kB") => value.checked_mul(1024),
        None => Some(value),
        Some(_) => None,
    }
}

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1 << 20) as f64)
}

/// Refuses an estimate over the budget, naming both and what would bring it down.
pub fn within_budget(
    e: &MemoryEstimate,
    budget: &Budget,
    pass_frames: usize,
    size: ImageSize,
) -> Result<()> {
    let need = if budget.device_only {
        e.device_peak()
    } else {
        e.total()
    };
    if need <= budget.bytes {
        return Ok(());
    }
    let host = if need > e.device_peak() {
        format!(", host-side {} (tokens, frames, results)", mib(e.host))
    } else {
        String::new()
    };
    bail!(
        "this run needs an estimated {need} bytes ({}): weights {}, the largest stage {} \
         ({pass_frames} frame(s) of {}×{} in one pass){host}; more than the budget of {} bytes \
         ({}) from {}. Use fewer frames per chunk (--chunk-size), a smaller --size, or \
         --f16-weights",
        mib(need),
        mib(e.weights),
        mib(e.activations()),
        size.width,
        size.height,
        budget.bytes,
        mib(budget.bytes),
        budget.source
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mem_available_reads_the_kernels_line() {
        let text = "MemTotal:       24000000 kB\nMemFree:  100 kB\nMemAvailable:   23000000 kB\n";
        assert_eq!(mem_available(text), Some(23_000_000 * 1024));
        assert_eq!(mem_available("MemTotal: 5 kB\n"), None);
        assert_eq!(mem_available("MemAvailable: x kB\n"), None);
    }

    #[test]
    fn over_budget_names_both_numbers_and_the_remedies() {
        let e = MemoryEstimate {
            weights: 1000,
            encoder: 10,
            aggregator: 20,
            heads: 300,
            host: 5000,
        };
        let size = ImageSize {
            width: 518,
            height: 392,
        };
        let cpu = Budget {
            bytes: 6000,
            source: "the memory available".into(),
            device_only: false,
        };
        let err = within_budget(&e, &cpu, 4, size).unwrap_err().to_string();
        assert!(
            err.contains("6300 bytes") && err.contains("6000 bytes"),
            "{err}"
        );
        assert!(
            err.contains("--chunk-size") && err.contains("--f16-weights"),
            "{err}"
        );
        // The GPU's budget holds the device side only.
        let gpu = Budget {
            bytes: 1300,
            source: "--gpu-memory".into(),
            device_only: true,
        };
        assert!(within_budget(&e, &gpu, 4, size).is_ok());
        let gpu = Budget { bytes: 1299, ..gpu };
        let err = within_budget(&e, &gpu, 4, size).unwrap_err().to_string();
        assert!(
            err.contains("1300 bytes") && err.contains("1299 bytes"),
            "{err}"
        );
    }
}
