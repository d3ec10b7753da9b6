#!/usr/bin/env python3
"""Times the official VGGT model code on this CPU, per stage, as `davggt bench model --device cpu`
reports ours: float32, random weights, one 518x392 frame (W x H), torch's thread count set to
the cores davggt uses.

Usage: official-cpu-bench.py VGGT_CHECKOUT [RUNS] [THREADS]
  VGGT_CHECKOUT  a checkout of facebookresearch/vggt (the folder holding `vggt/`)
  RUNS           timed runs after building the model (default 3; the first pays first touches)
  THREADS        torch.set_num_threads (default: every core)

Needs torch, numpy, einops, pillow, safetensors and huggingface_hub (`pip install torch ...`;
PyPI's torch wheel runs on the CPU without its CUDA packages). The encoder is timed as the
aggregator's `patch_embed` (the DINOv2 ViT-L), the aggregator as the rest of its forward, then
each head on the aggregated tokens, the track head left out.
"""
import os
import resource
import sys
import time


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    sys.path.insert(0, sys.argv[1])
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    threads = int(sys.argv[3]) if len(sys.argv) > 3 else os.cpu_count()

    import torch
    from vggt.models.vggt import VGGT

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    t = time.time()
    try:
        model = VGGT(enable_track=False).eval()
    except TypeError:  # older checkouts have no enable_* flags
        model = VGGT().eval()
    print(f"torch {torch.__version__}, {threads} threads; built in {time.time() - t:.1f} s",
          flush=True)
    images = torch.rand(1, 1, 3, 392, 518)
    agg = model.aggregator
    times = {}
    encoder = agg.patch_embed.forward

    def timed_encoder(*a, **k):
        t0 = time.perf_counter()
        r = encoder(*a, **k)
        times["encoder"] = time.perf_counter() - t0
        return r

    agg.patch_embed.forward = timed_encoder

    def stage(name, f):
        t0 = time.perf_counter()
        r = f()
        times[name] = time.perf_counter() - t0
        return r

    for i in range(runs):
        with torch.no_grad():
            tokens, start = stage("aggregator", lambda: agg(images))
            times["aggregator"] -= times["encoder"]
            stage("camera", lambda: model.camera_head(tokens))
            stage("depth", lambda: model.depth_head(tokens, images=images, patch_start_idx=start))
            stage("point", lambda: model.point_head(tokens, images=images, patch_start_idx=start))
        order = ["encoder", "aggregator", "camera", "depth", "point"]
        print(f"run {i}: total {sum(times.values()):.2f} s  "
              + "  ".join(f"{k} {times[k]:.2f}" for k in order), flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 / 1024
    print(f"peak RSS {peak:.2f} GiB")


if __name__ == "__main__":
    main()
