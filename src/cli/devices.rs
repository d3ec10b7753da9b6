//! `--devices all|I,J,…`: the adapters that run the chunks after the reference chunk at once.
//!
//! Indices are positions in the adapter list `davggt info` prints (wgpu's enumeration over every
//! backend). An index may repeat: the same adapter opened again is another device with its own
//! queue, model upload and budget, which is how a machine with one adapter (lavapipe in CI)
//! runs two workers.

use anyhow::{Result, bail};
use davggt::gpu::{is_software_adapter, list_adapters, numbered_adapter_names};

use super::device::{DeviceArgs, DeviceKind};

#[derive(clap::Args, Clone, Debug)]
pub struct DevicesArgs {
    /// Run the chunks after the reference chunk on several GPU adapters at once, one worker and
    /// one copy of the model per adapter, `--gpu-memory` applying to each: `all` (every hardware
    /// adapter; every adapter where there are only software renderers) or indices into the
    /// adapter list of `davggt info`, e.g. `0,2` (an index may repeat: that adapter opened
    /// again). The first device also runs every other stage. The bytes out are those of one
    /// device.
    #[arg(long, value_name = "all|I,J,…")]
    pub devices: Option<String>,
}

/// One device of `--devices`: an adapter index and its name in words.
#[derive(Clone, Debug)]
pub struct ChosenDevice {
    pub adapter: usize,
    pub name: String,
}

impl DevicesArgs {
    /// The devices asked for, checked against the adapters there are (`None` without
    /// `--devices`). Refused with `--device cpu`: the CPU backend is one device.
    pub fn chosen(&self, device: &DeviceArgs) -> Result<Option<Vec<ChosenDevice>>> {
        let Some(spec) = self.devices.as_deref() else {
            return Ok(None);
        };
        if device.device == DeviceKind::Cpu {
            bail!(
                "--devices picks GPU adapters and does not go with --device cpu (leave \
                 --device out or give --device gpu)"
            );
        }
        let adapters = list_adapters();
        if adapters.is_empty() {
            bail!("--devices {spec}: no GPU adapter found");
        }
        let indices = parse_indices(spec, &adapters)?;
        Ok(Some(
            indices
                .into_iter()
                .enumerate()
                .map(|(k, i)| ChosenDevice {
                    adapter: i,
                    name: format!(
                        "device {k}, adapter {i}: {} ({:?})",
                        adapters[i].name, adapters[i].backend
                    ),
                })
                .collect(),
        ))
    }
}

fn parse_indices(spec: &str, adapters: &[wgpu::AdapterInfo]) -> Result<Vec<usize>> {
    let spec = spec.trim();
    if spec.eq_ignore_ascii_case("all") {
        let hardware: Vec<usize> = (0..adapters.len())
            .filter(|&i| !is_software_adapter(&adapters[i]))
            .collect();
        return Ok(if hardware.is_empty() {
            (0..adapters.len()).collect()
        } else {
            hardware
        });
    }
    let mut out = Vec::new();
    for part in spec.split(',') {
        let Ok(i) = part.trim().parse::<usize>() else {
            bail!("--devices {spec}: {part:?} is not an adapter index (give `all` or e.g. `0,1`)");
        };
        if i >= adapters.len() {
            bail!(
                "--devices {spec}: there is no adapter {i}; the adapters are {}",
                numbered_adapter_names(adapters)
            );
        }
        out.push(i);
    }
    Ok(out)
}
