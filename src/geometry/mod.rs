//! Host geometry: pose encodings, cameras, unprojection, SE(3)/Sim(3) alignment.

pub mod align;
pub mod camera;
pub mod pose;
