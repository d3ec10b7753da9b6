//! One launcher module per kernel family; each family's WGSL lives in `shaders/<family>.wgsl`.

pub mod attention;
pub mod conv;
pub mod elementwise;
pub mod layout;
pub mod matmul;
pub mod norm;
pub mod reduce;
pub mod resize;
pub mod tracking;
