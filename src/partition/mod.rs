//! DA-VGGT partitioning: descriptors, dissimilarity, balanced swap search, refinement.
