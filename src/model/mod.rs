//! VGGT model: config, weights by official key names, modules, forward pass.
