//! The real VGGT model behind [`super::ChunkModel`] (adapter, filled below).
