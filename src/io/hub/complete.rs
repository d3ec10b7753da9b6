//! A downloaded or cached checkpoint is whole: its length against the server's and its
//! safetensors header's.

use std::io::Read;
use std::path::Path;

use anyhow::{Context, Result, anyhow, bail};

use super::reference::HubFile;

/// `path` holds the whole file: as many bytes as the server announced (when it did) and as its
/// safetensors header describes (8 + header + the end of the last tensor's data).
pub(super) fn check_complete(path: &Path, file: &HubFile, announced: Option<u64>) -> Result<()> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("reading {}", path.display()))?
        .len();
    // The snapshot entry is a link to the blob holding the bytes: both go.
    let blob = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let remove = if blob == path {
        format!("delete {}", path.display())
    } else {
        format!("delete {} and {}", blob.display(), path.display())
    };
    if let Some(n) = announced
        && n != len
    {
        bail!(
            "{} ({}) is {len} bytes but the server announced {n}: the download is incomplete; \
             {remove} and run again",
            path.display(),
            file.label()
        );
    }
    let described = safetensors_length(path).with_context(|| {
        format!(
            "{} ({}): {remove} and run again",
            path.display(),
            file.label()
        )
    })?;
    if described != len {
        bail!(
            "{} ({}) is {len} bytes but its safetensors header describes {described}: the file is \
             incomplete or damaged; {remove} and run again",
            path.display(),
            file.label()
        );
    }
    Ok(())
}

/// The length a safetensors file must have: 8 + its header's length + the largest end of the
/// tensors' `data_offsets`.
fn safetensors_length(path: &Path) -> Result<u64> {
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    let mut n = [0u8; 8];
    f.read_exact(&mut n)
        .map_err(|_| anyhow!("it is {len} bytes, too short for a safetensors header"))?;
    let n = u64::from_le_bytes(n);
    if n > len - 8 {
        bail!("it is {len} bytes, shorter than its safetensors header of {n} bytes says");
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header)?;
    let header: serde_json::Value = serde_json::from_slice(&header)
        .map_err(|e| anyhow!("it is not a safetensors file (header: {e})"))?;
    let obj = header
        .as_object()
        .ok_or_else(|| anyhow!("it is not a safetensors file (the header is not an object)"))?;
    let mut end = 0u64;
    for (name, v) in obj {
        if name == "__metadata__" {
            continue;
        }
        let e = v
            .get("data_offsets")
            .and_then(|o| o.get(1))
            .and_then(|o| o.as_u64())
            .ok_or_else(|| anyhow!("its safetensors header gives {name} no data_offsets"))?;
        end = end.max(e);
    }
    Ok(8 + n + end)
}
