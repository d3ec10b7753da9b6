//! Analytic FLOP counts per stage (2 per multiply-add), for `davggt bench model`.

use super::config::{Config, DptConfig, TrackConfig};

fn block(tokens: f64, seq: f64, c: f64, hidden: f64) -> f64 {
    // qkv, proj, fc1, fc2 + q·kᵀ and attn·v over sequences of length `seq`.
    2.0 * tokens * (3.0 * c * c + c * c + 2.0 * c * hidden) + 4.0 * tokens * seq * c
}

pub fn encoder(cfg: &Config, s: usize, h: usize, w: usize) -> f64 {
    let d = &cfg.dino;
    let np = ((h / d.patch_size) * (w / d.patch_size)) as f64;
    let l = np + 1.0 + d.num_register_tokens as f64;
    let c = d.embed_dim as f64;
    let conv = 2.0 * np * c * (3 * d.patch_size * d.patch_size) as f64;
    s as f64 * (conv + d.depth as f64 * block(l, l, c, c * d.mlp_ratio))
}

pub fn aggregator(cfg: &Config, s: usize, h: usize, w: usize) -> f64 {
    let a = &cfg.aggregator;
    let p = cfg.patch_size();
    let l = ((h / p) * (w / p) + a.patch_start_idx()) as f64;
    let c = a.embed_dim as f64;
    let hid = c * a.mlp_ratio;
    let sf = s as f64;
    a.depth as f64 * (sf * block(l, l, c, hid) + block(sf * l, sf * l, c, hid))
}

pub fn camera(cfg: &Config, s: usize) -> f64 {
    let k = &cfg.camera;
    let d = k.dim_in as f64;
    let sf = s as f64;
    let per_iter = 2.0 * sf * (9.0 * d + 3.0 * d * d + d * d / 2.0 + 9.0 * d / 2.0)
        + k.trunk_depth as f64 * block(sf, sf, d, d * k.mlp_ratio);
    k.num_iterations as f64 * per_iter
}

/// A DPT up to its fused map at 8× the patch grid (projections, resizes, layer_rn, RefineNets),
/// per frame; returns (FLOPs, the fused map's area).
fn dpt_trunk(
    dim_in: usize,
    patch: usize,
    oc: [usize; 4],
    f: usize,
    h: usize,
    w: usize,
) -> (f64, f64) {
    let (ph, pw) = ((h / patch) as f64, (w / patch) as f64);
    let np = ph * pw;
    let oc = oc.map(|x| x as f64);
    let f = f as f64;
    let mut fl = 0.0;
    for c in oc {
        fl += 2.0 * np * dim_in as f64 * c;
    }
    fl += 2.0 * np * 16.0 * oc[0] * oc[0] + 2.0 * np * 4.0 * oc[1] * oc[1];
    fl += 2.0 * (np / 4.0) * oc[3] * oc[3] * 9.0;
    let areas = [16.0 * np, 4.0 * np, np, np / 4.0];
    for (a, c) in areas.iter().zip(oc) {
        fl += 2.0 * a * c * f * 9.0;
    }
    // Fusion: RCUs (2 convs each) and the 1×1 out_conv at the upsampled size.
    let rcus = [
        (areas[3], 1.0),
        (areas[2], 2.0),
        (areas[1], 2.0),
        (areas[0], 2.0),
    ];
    for (a, n) in rcus {
        fl += n * 2.0 * 2.0 * a * f * f * 9.0;
    }
    for a in [areas[2], areas[1], areas[0], 4.0 * areas[0]] {
        fl += 2.0 * a * f * f;
    }
    (fl, 4.0 * areas[0])
}

pub fn dpt(cfg: &DptConfig, s: usize, h: usize, w: usize) -> f64 {
    let (mut fl, a1) = dpt_trunk(
        cfg.dim_in,
        cfg.patch_size,
        cfg.out_channels,
        cfg.features,
        h,
        w,
    );
    let f = cfg.features as f64;
    fl += 2.0 * a1 * f * (f / 2.0) * 9.0;
    let hw = (h * w) as f64;
    let f2 = cfg.head_features_2 as f64;
    fl += 2.0 * hw * (f / 2.0) * f2 * 9.0 + 2.0 * hw * f2 * cfg.output_dim as f64;
    s as f64 * fl
}

/// The track head's feature extractor (a DPT whose `output_conv1` keeps the width, no
/// `output_conv2`).
pub fn track_features(t: &TrackConfig, s: usize, h: usize, w: usize) -> f64 {
    let (fl, a1) = dpt_trunk(t.dim_in, t.patch_size, t.out_channels, t.features, h, w);
    let f = t.features as f64;
    s as f64 * (fl + 2.0 * a1 * f * f * 9.0)
}

/// The tracker for `n` queries over `s` frames on `hh × ww` feature maps: correlation windows
/// (4 bilinear taps per channel), the correlation MLP, the update transformer (time blocks over
/// the frames of every real and virtual track, the space blocks' cross- and self-attention),
/// and the feature update, times the iterations.
pub fn tracker(t: &TrackConfig, s: usize, n: usize) -> f64 {
    let (sf, nf) = (s as f64, n as f64);
    let lat = t.features as f64;
    let hid = t.hidden_size as f64;
    let mlp = t.mlp_hidden() as f64;
    let v = if t.use_spaceatt {
        t.num_virtual_tracks as f64
    } else {
        0.0
    };
    let win = ((2 * t.corr_radius + 1) * (2 * t.corr_radius + 1)) as f64;
    let rows = nf * sf;
    let corr = t.corr_levels as f64 * rows * win * lat * 4.0 * 2.0;
    let corr_mlp = 2.0 * rows * (t.corr_dim() as f64 * hid + hid * lat);
    let io = 2.0 * rows * (t.transformer_dim() as f64 * hid + hid * (lat + 2.0) + lat * lat);
    let time = t.depth as f64 * block((nf + v) * sf, sf, hid, mlp);
    // Cross block: q from `a` tokens, k/v from `b` tokens, attention, out_proj, MLP on `a`.
    let cross = |a: f64, b: f64| {
        2.0 * a * hid * hid
            + 4.0 * b * hid * hid
            + 4.0 * a * (b / sf) * hid
            + 2.0 * a * hid * hid
            + 4.0 * a * hid * mlp
    };
    let space = if t.use_spaceatt {
        t.depth as f64 * (cross(v * sf, rows) + block(v * sf, v, hid, mlp) + cross(rows, v * sf))
    } else {
        0.0
    };
    t.iters as f64 * (corr + corr_mlp + io + time + space)
}
