//! Content identities of the files a staged run depends on: a SHA-256 over every byte of a
//! photo, and a cheap identity for a checkpoint of several gigabytes that every chunk job would
//! otherwise read whole.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use anyhow::{Context, Result, ensure};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Lowercase hex of a SHA-256 digest.
pub fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of bytes already in memory, as hex.
pub fn sha256_bytes(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// A file's size and the SHA-256 of its content.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileDigest {
    pub bytes: u64,
    pub sha256: String,
}

/// Reads `path` through once.
pub fn file_digest(path: &Path) -> Result<FileDigest> {
    let mut f = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let k = f
            .read(&mut buf)
            .with_context(|| format!("reading {}", path.display()))?;
        if k == 0 {
            break;
        }
        h.update(&buf[..k]);
        bytes += k as u64;
    }
    Ok(FileDigest {
        bytes,
        sha256: hex(&h.finalize()),
    })
}

/// Blocks of the tensor data hashed by [`checkpoint_digest`], evenly spaced, last one included.
const SAMPLED_BLOCKS: u64 = 64;
const BLOCK_BYTES: u64 = 64 << 10;

/// A safetensors checkpoint's size and a SHA-256 over its header (every tensor's name, dtype,
/// shape and offsets) and 64 evenly spaced 64 KiB blocks of its data (4 MiB of a 5 GB file).
/// Two checkpoints of one layout (a fine-tune of the other) share the header, and differ in
/// nearly every block of their data, so they are told apart without reading either whole.
pub fn checkpoint_digest(path: &Path) -> Result<FileDigest> {
    let ctx = || format!("reading the checkpoint {}", path.display());
    let mut f = File::open(path).with_context(ctx)?;
    let bytes = f.metadata().with_context(ctx)?.len();
    let mut len = [0u8; 8];
    f.read_exact(&mut len).with_context(ctx)?;
    let header_len = u64::from_le_bytes(len);
    ensure!(
        header_len <= bytes.saturating_sub(8),
        "{} is not a safetensors file: its header length {header_len} exceeds the file's {bytes} bytes",
        path.display()
    );
    let mut h = Sha256::new();
    h.update(bytes.to_le_bytes());
    h.update(len);
    let mut header = vec![0u8; header_len as usize];
    f.read_exact(&mut header).with_context(ctx)?;
    h.update(&header);
    let data_start = 8 + header_len;
    let data_len = bytes - data_start;
    let mut block = vec![0u8; BLOCK_BYTES.min(data_len) as usize];
    if !block.is_empty() {
        let last = data_len - block.len() as u64;
        for i in 0..SAMPLED_BLOCKS {
            let off = data_start + last * i / (SAMPLED_BLOCKS - 1);
            f.seek(SeekFrom::Start(off)).with_context(ctx)?;
            f.read_exact(&mut block).with_context(ctx)?;
            h.update(&block);
        }
    }
    Ok(FileDigest {
        bytes,
        sha256: hex(&h.finalize()),
    })
}
