//! `--host-memory`: the one host budget of a run, shared by the token cache and the merged
//! per-frame predictions, past which both spill to disk.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use davggt::io::preprocess::{PreprocessOptions, batch_size_from_headers};
use davggt::model::Config;
use davggt::pipeline::ReconstructOptions;
use davggt::pipeline::options::DEFAULT_HOST_BUDGET_BYTES;
use davggt::scene::ImageSize;

#[derive(clap::Args, Clone)]
pub struct HostMemoryArgs {
    /// Host memory for the token cache and the merged frames (e.g. `8G`, `512M`, `2GiB`, bytes;
    /// default 8 GiB): one chunk's working set first, the rest shared between the two in
    /// proportion to what each would hold; past it they spill to disk (beside the results, or
    /// into the work folder for `merge`). A budget below one chunk's working set is refused.
    #[arg(long, value_name = "SIZE")]
    pub host_memory: Option<String>,
}

impl HostMemoryArgs {
    /// The budget asked for, `None` without the flag.
    pub fn bytes(&self) -> Result<Option<u64>> {
        let Some(v) = &self.host_memory else {
            return Ok(None);
        };
        let b = davggt::gpu::parse_bytes(v).map_err(|e| anyhow::anyhow!("--host-memory: {e}"))?;
        if b == 0 {
            bail!("--host-memory 0 would allow no host memory at all");
        }
        Ok(Some(b))
    }

    /// Splits the budget over `opts` for a run of `n` frames of `size`. Without the flag the
    /// default budget applies, raised to one chunk's working set where that is more, so a run
    /// that never asked for a budget is never refused for it.
    pub fn apply_for_size(
        &self,
        opts: &mut ReconstructOptions,
        cfg: &Config,
        n: usize,
        size: ImageSize,
    ) -> Result<()> {
        let budget = match self.bytes()? {
            Some(b) => b,
            None => DEFAULT_HOST_BUDGET_BYTES.max(opts.host_working_set(cfg, n, size)),
        };
        opts.split_host_budget(budget, cfg, n, size)
            .map_err(|e| anyhow::anyhow!("--host-memory: {e:#}"))
    }

    /// The merged frames' share of the budget for a merge of `n` frames of `size`, which holds
    /// no token cache: all of it but one chunk's working set.
    pub fn frame_budget_for_merge(
        &self,
        opts: &ReconstructOptions,
        n: usize,
        size: ImageSize,
    ) -> Result<u64> {
        let ws = opts.merge_working_set(n, size);
        let budget = match self.bytes()? {
            Some(b) => b,
            None => DEFAULT_HOST_BUDGET_BYTES.max(ws),
        };
        if budget < ws {
            bail!(
                "--host-memory: a host budget of {budget} bytes cannot hold one chunk's working set of {ws} bytes \
                 (the predictions of {} frame(s) of {}×{}, and the reference chunk's); allow at least {ws} bytes",
                opts.largest_pass(n),
                size.width,
                size.height
            );
        }
        Ok(budget - ws)
    }

    /// [`Self::apply_for_size`] at the size the photos' headers give (nothing to split when no
    /// header could be read: decoding names the file).
    pub fn apply(
        &self,
        opts: &mut ReconstructOptions,
        cfg: &Config,
        pre: &PreprocessOptions,
        paths: &[PathBuf],
    ) -> Result<()> {
        self.bytes()?;
        match batch_size_from_headers(paths, pre) {
            Some([width, height]) => {
                self.apply_for_size(opts, cfg, paths.len(), ImageSize { width, height })
            }
            None => Ok(()),
        }
    }
}

/// The folder a results folder's spill file goes in: the nearest existing folder above `out`,
/// on the results' own file system (the system's temporary folder may be memory).
pub fn spill_dir_for(out: &Path) -> PathBuf {
    let abs = std::path::absolute(out).unwrap_or_else(|_| out.to_path_buf());
    let mut anc = abs.parent();
    while let Some(p) = anc {
        if p.is_dir() {
            return p.to_path_buf();
        }
        anc = p.parent();
    }
    PathBuf::from(".")
}
