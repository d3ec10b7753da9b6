//! `reconstruct`: token cache, chunk scheduling, alignment, merge.
