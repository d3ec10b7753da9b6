//! The official `load_and_preprocess_images` (crop / pad), with a Pillow-exact bicubic resampler.
