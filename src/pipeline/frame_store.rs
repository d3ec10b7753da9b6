//! The merged per-frame predictions: in memory up to a byte budget, past it in an anonymous file
//! of a chosen folder (unlinked at once, so nothing is left behind however the run ends), read
//! back one frame at a time, bit for bit.

use std::borrow::Cow;
use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::PathBuf;

use anyhow::{Context, Result, bail, ensure};

use crate::scene::{Camera, FramePrediction, FrameRead, Intrinsics};

enum Slot {
    Empty,
    Memory(Box<FramePrediction>),
    /// Byte offset and length in the spill file.
    Spilled(u64, u64),
}

/// Where the frames live and how much of each.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FrameStoreStats {
    pub frames: usize,
    pub bytes_in_memory: u64,
    pub bytes_spilled: u64,
    pub frames_spilled: usize,
}

pub struct FrameStore {
    budget_bytes: u64,
    spill_dir: Option<PathBuf>,
    slots: Vec<Slot>,
    spill: Option<File>,
    spill_len: u64,
    stats: FrameStoreStats,
}

/// Host bytes one frame of `pixels` holds: depth and its confidence, and with the point head
/// its points and theirs, all f32.
pub fn frame_bytes(pixels: usize, with_points: bool) -> u64 {
    let per_pixel = if with_points { 4 + 4 + 12 + 4 } else { 4 + 4 };
    (pixels * per_pixel) as u64
}

impl FrameStore {
    /// A store for `frames` frames keeping at most `budget_bytes` of them in memory (`u64::MAX`:
    /// never spill; 0: spill every frame) and the rest in a file of `spill_dir` (the system's
    /// temporary folder when `None`).
    pub fn new(frames: usize, budget_bytes: u64, spill_dir: Option<PathBuf>) -> FrameStore {
        FrameStore {
            budget_bytes,
            spill_dir,
            slots: (0..frames).map(|_| Slot::Empty).collect(),
            spill: None,
            spill_len: 0,
            stats: FrameStoreStats::default(),
        }
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    pub fn stats(&self) -> FrameStoreStats {
        self.stats
    }

    /// Whether frame `f` has been put.
    pub fn contains(&self, f: usize) -> bool {
        !matches!(self.slots.get(f), None | Some(Slot::Empty))
    }

    /// Stores frame `f`, once.
    pub fn put(&mut self, f: usize, p: FramePrediction) -> Result<()> {
        let n = self.slots.len();
        ensure!(f < n, "frame {f} is out of range for {n} frames");
        ensure!(!self.contains(f), "frame {f} was stored twice");
        let bytes = frame_bytes(p.pixels(), p.world_points.is_some());
        if self.stats.bytes_in_memory + bytes <= self.budget_bytes {
            self.stats.bytes_in_memory += bytes;
            self.slots[f] = Slot::Memory(Box::new(p));
        } else {
            let raw = encode(&p);
            let file = match &mut self.spill {
                Some(file) => file,
                None => {
                    let file = match &self.spill_dir {
                        Some(d) => tempfile::tempfile_in(d).with_context(|| {
                            format!("creating the frame spill file in {}", d.display())
                        })?,
                        None => tempfile::tempfile().context("creating the frame spill file")?,
                    };
                    self.spill.insert(file)
                }
            };
            file.write_all_at(&raw, self.spill_len)
                .context("writing the frame spill file")?;
            self.slots[f] = Slot::Spilled(self.spill_len, raw.len() as u64);
            self.spill_len += raw.len() as u64;
            self.stats.bytes_spilled += raw.len() as u64;
            self.stats.frames_spilled += 1;
        }
        self.stats.frames += 1;
        Ok(())
    }

    /// The first frame that was never put, if any.
    pub fn first_missing(&self) -> Option<usize> {
        self.slots.iter().position(|s| matches!(s, Slot::Empty))
    }
}

impl FrameRead for FrameStore {
    fn frame_count(&self) -> usize {
        self.slots.len()
    }

    fn read_frame(&self, i: usize) -> Result<Cow<'_, FramePrediction>> {
        match self.slots.get(i) {
            Some(Slot::Memory(p)) => Ok(Cow::Borrowed(&**p)),
            Some(&Slot::Spilled(offset, len)) => {
                let file = self.spill.as_ref().expect("spilled frames have a file");
                let mut raw = vec![0u8; len as usize];
                file.read_exact_at(&mut raw, offset)
                    .with_context(|| format!("reading frame {i} back from the spill file"))?;
                Ok(Cow::Owned(
                    decode(&raw).with_context(|| format!("frame {i} of the spill file"))?,
                ))
            }
            Some(Slot::Empty) => bail!("frame {i} was never stored"),
            None => bail!("frame {i} is out of range for {} frames", self.slots.len()),
        }
    }
}

/// Little-endian: width, height (u64), the extrinsic (12 f64), fx fy cx cy (f64), a flag for the
/// point maps, then depth, confidence and, flagged, points and their confidence (f32).
fn encode(p: &FramePrediction) -> Vec<u8> {
    let mut b = Vec::with_capacity(
        8 * 2 + 8 * 16 + 1 + frame_bytes(p.pixels(), p.world_points.is_some()) as usize,
    );
    b.extend_from_slice(&(p.width as u64).to_le_bytes());
    b.extend_from_slice(&(p.height as u64).to_le_bytes());
    for v in p.camera.extrinsic.iter().flatten() {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let k = &p.camera.intrinsics;
    for v in [k.fx, k.fy, k.cx, k.cy] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let points = p.world_points.as_ref().zip(p.world_points_conf.as_ref());
    b.push(u8::from(points.is_some()));
    let f32s = |b: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| b.extend(x.to_le_bytes()));
    f32s(&mut b, &p.depth);
    f32s(&mut b, &p.depth_conf);
    if let Some((w, c)) = points {
        w.iter().for_each(|q| f32s(&mut b, q));
        f32s(&mut b, c);
    }
    b
}

fn decode(raw: &[u8]) -> Result<FramePrediction> {
    let mut at = 0usize;
    let mut take = |n: usize| -> Result<&[u8]> {
        ensure!(at + n <= raw.len(), "the record is cut short");
        at += n;
        Ok(&raw[at - n..at])
    };
    let u64_at = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    let width = u64_at(take(8)?) as usize;
    let height = u64_at(take(8)?) as usize;
    let mut f64s = [0f64; 16];
    for v in &mut f64s {
        *v = f64::from_bits(u64_at(take(8)?));
    }
    let has_points = take(1)?[0] == 1;
    let hw = width * height;
    let read_f32 = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let depth = read_f32(take(hw * 4)?);
    let depth_conf = read_f32(take(hw * 4)?);
    let (world_points, world_points_conf) = if has_points {
        let w = read_f32(take(hw * 12)?);
        let c = read_f32(take(hw * 4)?);
        (
            Some(w.chunks_exact(3).map(|q| [q[0], q[1], q[2]]).collect()),
            Some(c),
        )
    } else {
        (None, None)
    };
    ensure!(at == raw.len(), "the record has trailing bytes");
    let mut extrinsic = [[0f64; 4]; 3];
    for (r, row) in extrinsic.iter_mut().enumerate() {
        row.copy_from_slice(&f64s[r * 4..r * 4 + 4]);
    }
    Ok(FramePrediction {
        width,
        height,
        camera: Camera {
            extrinsic,
            intrinsics: Intrinsics {
                fx: f64s[12],
                fy: f64s[13],
                cx: f64s[14],
                cy: f64s[15],
            },
        },
        depth,
        depth_conf,
        world_points,
        world_points_conf,
    })
}
