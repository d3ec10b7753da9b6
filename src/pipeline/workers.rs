//! The chunks after the reference chunk on several devices at once: the process's own model and
//! one worker thread per further device, each with its own model upload and memory budget.
//!
//! Workers claim chunk indices in increasing order from one counter and send each result back
//! with its index; the caller's thread runs chunks on its own model while it waits and hands the
//! results on strictly by chunk index, so the alignment and the merge see exactly the sequence
//! one device gives, whichever device ran which chunk and in what order they finished.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use anyhow::{Context, Result, anyhow};
use serde::{Deserialize, Serialize};

use super::cache::TokenCache;
use super::chunk_model::ChunkModel;
use super::chunk_model::run_chunk;
use super::vggt_chunk_model::FrameSource;
use crate::scene::{FramePrediction, ImageSize};

/// Opens a device and the model on it; called once, inside the worker thread that uses it (a
/// device handle and its model need not move between threads).
pub type OpenModel<'a> = Box<dyn FnOnce() -> Result<Box<dyn ChunkModel>> + Send + 'a>;

/// One more device to run chunks on.
pub struct ChunkWorker<'a> {
    /// The device in words, for the summary and for errors.
    pub name: String,
    pub open: OpenModel<'a>,
}

/// The devices that run the chunks after the reference chunk: the process's model (named
/// `main`) and the `others`.
pub struct ChunkDevices<'a> {
    pub main: String,
    pub others: Vec<ChunkWorker<'a>>,
}

/// What one device did in the chunk stage.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DeviceReport {
    pub name: String,
    /// The chunk indices it ran, in increasing order.
    pub chunks: Vec<usize>,
    /// Its device high-water mark over the chunk stage (a worker's includes its weights).
    pub peak_gpu_bytes: Option<u64>,
    pub peak_live_gpu_bytes: Option<u64>,
}

/// The frame source of a worker's model: a worker runs from the token cache and never loads an
/// image, so it knows only the frames' size.
pub struct TokensOnly {
    pub frames: usize,
    pub size: ImageSize,
}

impl FrameSource for TokensOnly {
    fn len(&self) -> usize {
        self.frames
    }
    fn size(&self) -> ImageSize {
        self.size
    }
    fn load(&self, frame: usize) -> Result<Vec<f32>> {
        Err(anyhow!(
            "frame {frame}: a chunk worker runs from cached tokens and has no images"
        ))
    }
}

/// The next chunk index to claim, shared by every device; `stop` ends the claiming after a
/// failure.
struct Claims<'c> {
    next: AtomicUsize,
    stop: AtomicBool,
    chunks: &'c [Vec<usize>],
}

impl Claims<'_> {
    fn claim(&self) -> Option<usize> {
        if self.stop.load(Ordering::SeqCst) {
            return None;
        }
        let j = self.next.fetch_add(1, Ordering::SeqCst);
        (j < self.chunks.len()).then_some(j)
    }
}

enum Message {
    Chunk(usize, Result<Vec<FramePrediction>>),
    /// A worker's device or model failed to open (the error in words; the worker returns it).
    Failed(String),
}

/// The chunk results in index order (1, 2, …), as a `ChunkSource` hands them to the alignment.
pub struct Ordered<'c, 'm> {
    main: &'m mut dyn ChunkModel,
    cache: &'c TokenCache,
    claims: &'c Claims<'c>,
    results: mpsc::Receiver<Message>,
    pending: BTreeMap<usize, Result<Vec<FramePrediction>>>,
    ran_here: Vec<usize>,
}

impl Ordered<'_, '_> {
    /// Chunk `ci`'s predictions: from a worker, or run here while none has arrived.
    pub fn get(&mut self, ci: usize) -> Result<Vec<FramePrediction>> {
        loop {
            if let Some(r) = self.pending.remove(&ci) {
                return r;
            }
            if let Some(j) = self.claims.claim() {
                let p = run_chunk(
                    self.main,
                    &self.cache.gather(&self.claims.chunks[j])?,
                    &self.claims.chunks[j],
                );
                self.ran_here.push(j);
                self.pending.insert(j, p);
                continue;
            }
            match self.results.recv() {
                Ok(Message::Chunk(j, p)) => {
                    self.pending.insert(j, p);
                }
                Ok(Message::Failed(e)) => return Err(anyhow!(e)),
                Err(_) => {
                    return Err(anyhow!(
                        "chunk {ci} was claimed by a device worker that stopped without a result"
                    ));
                }
            }
        }
    }
}

/// Runs `consume` over an [`Ordered`] source of chunks 1..K−1 with `devices.others` working
/// beside the caller's `main` model, and returns what it gave and what each device did (the
/// main device first). A failure on any device stops the others claiming and is returned.
pub fn with_devices<R>(
    main: &mut dyn ChunkModel,
    devices: ChunkDevices,
    cache: &TokenCache,
    chunks: &[Vec<usize>],
    consume: impl FnOnce(&mut Ordered) -> Result<R>,
) -> Result<(R, Vec<DeviceReport>)> {
    let claims = Claims {
        next: AtomicUsize::new(1),
        stop: AtomicBool::new(false),
        chunks,
    };
    let (tx, rx) = mpsc::channel();
    std::thread::scope(|s| {
        let handles: Vec<_> = devices
            .others
            .into_iter()
            .map(|w| {
                let (tx, claims) = (tx.clone(), &claims);
                s.spawn(move || work(w, claims, cache, tx))
            })
            .collect();
        drop(tx);
        let mut ordered = Ordered {
            main,
            cache,
            claims: &claims,
            results: rx,
            pending: BTreeMap::new(),
            ran_here: Vec::new(),
        };
        let out = consume(&mut ordered);
        // Whatever happened, nothing more is claimed; workers finish the chunk they hold.
        claims.stop.store(true, Ordering::SeqCst);
        let mut reports = vec![DeviceReport {
            name: devices.main,
            chunks: std::mem::take(&mut ordered.ran_here),
            peak_gpu_bytes: ordered.main.peak_gpu_bytes(),
            peak_live_gpu_bytes: ordered.main.peak_live_gpu_bytes(),
        }];
        drop(ordered);
        let mut failed = None;
        for h in handles {
            match h.join() {
                Ok(Ok(r)) => reports.push(r),
                Ok(Err(e)) => failed = failed.or(Some(e)),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        // A device that never opened is an error even when the others ran every chunk.
        let out = out?;
        match failed {
            Some(e) => Err(e),
            None => Ok((out, reports)),
        }
    })
}

/// A worker: opens its model, then claims and runs chunks until none is left.
fn work(
    w: ChunkWorker,
    claims: &Claims,
    cache: &TokenCache,
    tx: mpsc::Sender<Message>,
) -> Result<DeviceReport> {
    let mut report = DeviceReport {
        name: w.name.clone(),
        ..Default::default()
    };
    let mut model = match (w.open)().with_context(|| format!("opening {}", w.name)) {
        Ok(m) => m,
        Err(e) => {
            claims.stop.store(true, Ordering::SeqCst);
            let _ = tx.send(Message::Failed(format!("{e:#}")));
            return Err(e);
        }
    };
    while let Some(j) = claims.claim() {
        let frames = &claims.chunks[j];
        let p = cache
            .gather(frames)
            .and_then(|t| run_chunk(model.as_mut(), &t, frames))
            .with_context(|| format!("on {}", w.name));
        let failed = p.is_err();
        report.chunks.push(j);
        if failed {
            claims.stop.store(true, Ordering::SeqCst);
        }
        if tx.send(Message::Chunk(j, p)).is_err() || failed {
            break;
        }
    }
    report.peak_gpu_bytes = model.peak_gpu_bytes();
    report.peak_live_gpu_bytes = model.peak_live_gpu_bytes();
    Ok(report)
}
