//! VGGT model: config, weights by official key names, modules, forward pass.
//!
//! Plain structs per official module, written once over [`crate::ops::Backend`]: the CPU
//! reference backend checks them against the fixtures, the GPU backend runs them.

pub mod aggregator;
pub mod camera;
pub mod config;
pub mod dino;
pub mod dpt;
pub mod flops;
pub mod layers;
pub mod memory;
pub mod track;
pub mod vggt;
pub mod weights;

pub use config::{Config, TrackConfig};
pub use track::{TrackHead, TrackOutputs};
pub use vggt::{HostOutputs, Predictions, Vggt, VggtOptions};
pub use weights::Weights;

/// Optional debug taps: named intermediate tensors collected during a forward pass (a name
/// put once per camera iteration appears once per iteration, in order).
pub struct Taps<T>(pub Option<Vec<(String, T)>>);

impl<T: Clone> Taps<T> {
    pub fn off() -> Self {
        Taps(None)
    }
    pub fn collect() -> Self {
        Taps(Some(Vec::new()))
    }
    pub fn on(&self) -> bool {
        self.0.is_some()
    }
    pub fn put(&mut self, name: impl Into<String>, t: &T) {
        if let Some(v) = &mut self.0 {
            v.push((name.into(), t.clone()));
        }
    }
}
