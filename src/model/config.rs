//! Model description: the VGGT-1B defaults and a reader for the fixtures' `config.json`
//! (format `vggt-golden-config/1`, official constructor argument names).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde_json::Value;

/// DINOv2 patch encoder (`aggregator.patch_embed`).
#[derive(Debug, Clone, PartialEq)]
pub struct DinoConfig {
    pub img_size: usize,
    pub patch_size: usize,
    pub embed_dim: usize,
    pub depth: usize,
    pub num_heads: usize,
    pub mlp_ratio: f64,
    pub num_register_tokens: usize,
    pub eps: f32,
}

/// The alternating-attention aggregator proper.
#[derive(Debug, Clone, PartialEq)]
pub struct AggregatorConfig {
    pub embed_dim: usize,
    pub depth: usize,
    pub num_heads: usize,
    pub mlp_ratio: f64,
    pub num_register_tokens: usize,
    pub rope_freq: f32,
    pub qk_norm: bool,
    pub eps: f32,
}

impl AggregatorConfig {
    /// 1 camera token + the registers: where the patch tokens start in each frame.
    pub fn patch_start_idx(&self) -> usize {
        1 + self.num_register_tokens
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    pub dim_in: usize,
    pub trunk_depth: usize,
    pub num_heads: usize,
    pub mlp_ratio: f64,
    pub num_iterations: usize,
}

/// DPT output activation (`vggt/heads/head_act.py`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Exp,
    InvLog,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DptConfig {
    pub dim_in: usize,
    pub patch_size: usize,
    pub output_dim: usize,
    pub features: usize,
    pub out_channels: [usize; 4],
    pub intermediate_layer_idx: [usize; 4],
    /// Hidden width of `output_conv2` (the official `head_features_2`, hard-coded 32).
    pub head_features_2: usize,
    pub activation: Activation,
}

/// The track head (`vggt/heads/track_head.py`): a DPT feature extractor (features only, at
/// `1 / down_ratio` of the image, no position embedding) and `BaseTrackerPredictor` with its
/// `EfficientUpdateFormer`. Field names are the official constructor arguments.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackConfig {
    pub dim_in: usize,
    pub patch_size: usize,
    /// The feature extractor's width, which is also the tracker's `latent_dim`.
    pub features: usize,
    pub out_channels: [usize; 4],
    pub intermediate_layer_idx: [usize; 4],
    pub down_ratio: usize,
    pub iters: usize,
    pub predict_conf: bool,
    /// The tracker's coordinate stride (feature-map pixels per image pixel).
    pub stride: usize,
    pub corr_levels: usize,
    pub corr_radius: usize,
    pub hidden_size: usize,
    /// Blocks of each kind in the update transformer.
    pub depth: usize,
    pub use_spaceatt: bool,
    pub max_scale: f32,
    pub num_heads: usize,
    pub num_virtual_tracks: usize,
    pub mlp_ratio: f64,
}

impl TrackConfig {
    /// `TrackHead(dim_in = 2·1024, patch_size = 14)` with its defaults, as VGGT-1B builds it.
    pub fn vggt_1b() -> TrackConfig {
        TrackConfig {
            dim_in: 2048,
            patch_size: 14,
            features: 128,
            out_channels: [256, 512, 1024, 1024],
            intermediate_layer_idx: [4, 11, 17, 23],
            down_ratio: 2,
            iters: 4,
            predict_conf: true,
            stride: 2,
            corr_levels: 7,
            corr_radius: 4,
            hidden_size: 384,
            depth: 6,
            use_spaceatt: true,
            max_scale: 518.0,
            num_heads: 8,
            num_virtual_tracks: 64,
            mlp_ratio: 4.0,
        }
    }

    /// Width of the update transformer's input: flow embedding (`latent + 4`), correlation
    /// features and track features (`latent` each).
    pub fn transformer_dim(&self) -> usize {
        3 * self.features + 4
    }

    /// Correlation features per track and frame.
    pub fn corr_dim(&self) -> usize {
        self.corr_levels * (2 * self.corr_radius + 1).pow(2)
    }

    pub fn mlp_hidden(&self) -> usize {
        (self.hidden_size as f64 * self.mlp_ratio) as usize
    }

    /// Checks what the modules need of each other, against the model the head reads.
    pub fn validate(&self, aggregator_depth: usize, patch_size: usize) -> Result<()> {
        let t = self;
        if t.patch_size != patch_size {
            bail!(
                "track head: patch_size {} differs from the model's {patch_size}",
                t.patch_size
            );
        }
        if let Some(&l) = t
            .intermediate_layer_idx
            .iter()
            .find(|&&l| l >= aggregator_depth)
        {
            bail!(
                "track head reads aggregator layer {l} but the aggregator has {aggregator_depth} layers"
            );
        }
        if t.features == 0 || !t.features.is_multiple_of(4) {
            bail!(
                "track head: features {} must be a positive multiple of 4 (the flow embedding splits it in sin/cos pairs per axis)",
                t.features
            );
        }
        if t.hidden_size == 0 || t.num_heads == 0 || !t.hidden_size.is_multiple_of(t.num_heads) {
            bail!(
                "track head: hidden_size {} is not divisible by {} heads",
                t.hidden_size,
                t.num_heads
            );
        }
        if !t.transformer_dim().is_multiple_of(4) {
            bail!("track head: the position embedding needs a transformer width divisible by 4");
        }
        if t.down_ratio == 0 || t.stride == 0 || t.corr_levels == 0 || t.iters == 0 || t.depth == 0
        {
            bail!("track head: down_ratio, stride, corr_levels, iters and depth must be positive");
        }
        if t.use_spaceatt && t.num_virtual_tracks == 0 {
            bail!("track head: space attention needs at least one virtual track");
        }
        if !(t.max_scale.is_finite() && t.max_scale > 0.0) {
            bail!("track head: max_scale must be a positive number");
        }
        Ok(())
    }

    /// Reads the track head's description (`vggt-track-config/1`: a `track_head` object with the
    /// `TrackHead` arguments, `feature_extractor` and `tracker` objects). Returns the config and
    /// the `base_model` paths it names (config, weights), resolved against the file's folder.
    pub fn from_json_file(path: &Path) -> Result<(TrackConfig, Option<(PathBuf, PathBuf)>)> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let (cfg, base) =
            TrackConfig::from_json_str(&text).with_context(|| format!("in {}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Ok((cfg, base.map(|(c, w)| (dir.join(c), dir.join(w)))))
    }

    pub fn from_json_str(text: &str) -> Result<(TrackConfig, Option<(String, String)>)> {
        let v: Value = serde_json::from_str(text).context("track config is not valid JSON")?;
        match v.get("format").and_then(Value::as_str) {
            Some("vggt-track-config/1") => {}
            Some(other) => bail!("track config format \"{other}\" is not \"vggt-track-config/1\""),
            None => bail!("track config has no \"format\" field; expected \"vggt-track-config/1\""),
        }
        let t = obj(&v, "track_head")?;
        let fe = obj(t, "feature_extractor")?;
        let tr = obj(t, "tracker")?;
        let d = TrackConfig::vggt_1b();
        let opt_uint = |o: &Value, k: &str, default: usize| -> Result<usize> {
            match o.get(k) {
                None => Ok(default),
                Some(x) => x
                    .as_u64()
                    .map(|x| x as usize)
                    .with_context(|| format!("track config: {k} is not a non-negative integer")),
            }
        };
        let opt_f64 = |o: &Value, k: &str, default: f64| -> Result<f64> {
            match o.get(k) {
                None => Ok(default),
                Some(x) => x
                    .as_f64()
                    .with_context(|| format!("track config: {k} is not a number")),
            }
        };
        let opt_bool = |o: &Value, k: &str, default: bool| -> Result<bool> {
            match o.get(k) {
                None => Ok(default),
                Some(x) => x
                    .as_bool()
                    .with_context(|| format!("track config: {k} is not true or false")),
            }
        };
        let four = |o: &Value, k: &str, default: [usize; 4]| -> Result<[usize; 4]> {
            let Some(a) = o.get(k) else {
                return Ok(default);
            };
            let xs: Vec<usize> = a
                .as_array()
                .with_context(|| format!("track config: {k} is not a list"))?
                .iter()
                .map(|x| x.as_u64().map(|x| x as usize))
                .collect::<Option<_>>()
                .with_context(|| format!("track config: {k} must hold integers"))?;
            xs.try_into()
                .map_err(|_| anyhow::anyhow!("track config: {k} must have 4 entries"))
        };
        if !opt_bool(fe, "feature_only", true)? {
            bail!("track config: the feature extractor must be feature_only");
        }
        if opt_bool(fe, "pos_embed", false)? {
            bail!(
                "track config: a feature extractor with pos_embed is not supported (TrackHead builds it without)"
            );
        }
        let features = opt_uint(fe, "features", d.features)?;
        let latent = opt_uint(tr, "latent_dim", features)?;
        if latent != features {
            bail!(
                "track config: tracker.latent_dim {latent} differs from feature_extractor.features {features} (TrackHead ties them)"
            );
        }
        let cfg = TrackConfig {
            dim_in: opt_uint(t, "dim_in", d.dim_in)?,
            patch_size: opt_uint(t, "patch_size", d.patch_size)?,
            features,
            out_channels: four(fe, "out_channels", d.out_channels)?,
            intermediate_layer_idx: four(fe, "intermediate_layer_idx", d.intermediate_layer_idx)?,
            down_ratio: opt_uint(fe, "down_ratio", d.down_ratio)?,
            iters: opt_uint(t, "iters", d.iters)?,
            predict_conf: opt_bool(t, "predict_conf", d.predict_conf)?,
            stride: opt_uint(t, "stride", d.stride)?,
            corr_levels: opt_uint(tr, "corr_levels", d.corr_levels)?,
            corr_radius: opt_uint(tr, "corr_radius", d.corr_radius)?,
            hidden_size: opt_uint(tr, "hidden_size", d.hidden_size)?,
            depth: opt_uint(tr, "depth", d.depth)?,
            use_spaceatt: opt_bool(tr, "use_spaceatt", d.use_spaceatt)?,
            max_scale: opt_f64(tr, "max_scale", d.max_scale as f64)? as f32,
            num_heads: opt_uint(tr, "num_heads", d.num_heads)?,
            num_virtual_tracks: opt_uint(tr, "num_virtual_tracks", d.num_virtual_tracks)?,
            mlp_ratio: opt_f64(tr, "mlp_ratio", d.mlp_ratio)?,
        };
        let base = match v.get("base_model") {
            None | Some(Value::Null) => None,
            Some(b) => {
                let s = |k: &str| -> Result<String> {
                    b.get(k)
                        .and_then(Value::as_str)
                        .map(str::to_string)
                        .with_context(|| format!("track config: base_model.{k} is not a path"))
                };
                Some((s("config")?, s("weights")?))
            }
        };
        Ok((cfg, base))
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub dino: DinoConfig,
    pub aggregator: AggregatorConfig,
    pub camera: CameraConfig,
    pub depth: DptConfig,
    pub point: DptConfig,
    pub track: Option<TrackConfig>,
}

impl Default for Config {
    fn default() -> Self {
        Config::vggt_1b()
    }
}

impl Config {
    /// `VGGT()` with its constructor defaults (img_size 518, patch 14, embed_dim 1024).
    pub fn vggt_1b() -> Config {
        let dpt = |output_dim, activation| DptConfig {
            dim_in: 2048,
            patch_size: 14,
            output_dim,
            features: 256,
            out_channels: [256, 512, 1024, 1024],
            intermediate_layer_idx: [4, 11, 17, 23],
            head_features_2: 32,
            activation,
        };
        Config {
            dino: DinoConfig {
                img_size: 518,
                patch_size: 14,
                embed_dim: 1024,
                depth: 24,
                num_heads: 16,
                mlp_ratio: 4.0,
                num_register_tokens: 4,
                eps: 1e-6,
            },
            aggregator: AggregatorConfig {
                embed_dim: 1024,
                depth: 24,
                num_heads: 16,
                mlp_ratio: 4.0,
                num_register_tokens: 4,
                rope_freq: 100.0,
                qk_norm: true,
                eps: 1e-5,
            },
            camera: CameraConfig {
                dim_in: 2048,
                trunk_depth: 4,
                num_heads: 16,
                mlp_ratio: 4.0,
                num_iterations: 4,
            },
            depth: dpt(2, Activation::Exp),
            point: dpt(4, Activation::InvLog),
            track: Some(TrackConfig::vggt_1b()),
        }
    }

    pub fn patch_size(&self) -> usize {
        self.dino.patch_size
    }

    /// Aggregator layers some head reads: the DPT levels and the last (camera head).
    pub fn layers_needed(&self) -> Vec<usize> {
        let mut v: Vec<usize> = self
            .depth
            .intermediate_layer_idx
            .iter()
            .chain(self.point.intermediate_layer_idx.iter())
            .copied()
            .chain(std::iter::once(self.aggregator.depth - 1))
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    pub fn validate(&self) -> Result<()> {
        let a = &self.aggregator;
        let d = &self.dino;
        if d.embed_dim != a.embed_dim {
            bail!(
                "config: DINO width {} differs from the aggregator width {}",
                d.embed_dim,
                a.embed_dim
            );
        }
        for (what, dim, heads) in [
            ("patch_embed", d.embed_dim, d.num_heads),
            ("aggregator", a.embed_dim, a.num_heads),
            ("camera_head", self.camera.dim_in, self.camera.num_heads),
        ] {
            if heads == 0 || !dim.is_multiple_of(heads) {
                bail!("config: {what} width {dim} is not divisible by {heads} heads");
            }
        }
        if !(a.embed_dim / a.num_heads).is_multiple_of(4) {
            bail!("config: aggregator head_dim must be a multiple of 4 for 2-D RoPE");
        }
        if a.depth == 0
            || d.depth == 0
            || d.patch_size == 0
            || !d.img_size.is_multiple_of(d.patch_size)
        {
            bail!("config: depth and patch size must be positive, img_size a multiple of patch");
        }
        for (name, h) in [("depth_head", &self.depth), ("point_head", &self.point)] {
            if h.patch_size != d.patch_size {
                bail!(
                    "config: {name}.patch_size {} differs from the encoder's {}",
                    h.patch_size,
                    d.patch_size
                );
            }
            if h.dim_in != 2 * a.embed_dim || self.camera.dim_in != 2 * a.embed_dim {
                bail!("config: {name}/camera_head dim_in must be 2 × aggregator embed_dim");
            }
            if let Some(&l) = h.intermediate_layer_idx.iter().find(|&&l| l >= a.depth) {
                bail!(
                    "config: {name} reads layer {l} but the aggregator has {} layers",
                    a.depth
                );
            }
            if !h.features.is_multiple_of(8) || h.output_dim < 2 {
                bail!("config: {name} features must be a multiple of 8 and output_dim ≥ 2");
            }
        }
        Ok(())
    }

    /// Reads `config.json` in the fixtures' `vggt-golden-config/1` format.
    pub fn from_json_file(path: &Path) -> Result<Config> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Config::from_json_str(&text).with_context(|| format!("in {}", path.display()))
    }

    pub fn from_json_str(text: &str) -> Result<Config> {
        let v: Value = serde_json::from_str(text).context("config is not valid JSON")?;
        match v.get("format").and_then(Value::as_str) {
            Some("vggt-golden-config/1") => {}
            Some(other) => bail!("config format \"{other}\" is not \"vggt-golden-config/1\""),
            None => bail!("config has no \"format\" field; expected \"vggt-golden-config/1\""),
        }
        let agg = obj(&v, "aggregator")?;
        let vit = obj(&v, "patch_embed_vit")?;
        let cam = obj(&v, "camera_head")?;
        let eps = v.get("layer_norm_eps");
        let eps_of = |k: &str, default: f32| -> f32 {
            eps.and_then(|e| e.get(k))
                .and_then(Value::as_f64)
                .map_or(default, |x| x as f32)
        };
        let dino = DinoConfig {
            img_size: uint(vit, "img_size")?,
            patch_size: uint(vit, "patch_size")?,
            embed_dim: uint(vit, "embed_dim")?,
            depth: match v.get("dino_num_blocks") {
                Some(n) => n.as_u64().context("dino_num_blocks is not an integer")? as usize,
                None => uint(vit, "depth")?,
            },
            num_heads: uint(vit, "num_heads")?,
            mlp_ratio: float(vit, "mlp_ratio")?,
            num_register_tokens: uint(vit, "num_register_tokens")?,
            eps: vit
                .get("norm_layer_eps")
                .and_then(Value::as_f64)
                .map_or(1e-6, |x| x as f32),
        };
        // The aggregator re-states the patch size; VGGT has one, so a different value is a
        // config that cannot be run, not one to ignore.
        if let Some(p) = agg.get("patch_size") {
            let p = p
                .as_u64()
                .context("aggregator.patch_size is not an integer")? as usize;
            if p != dino.patch_size {
                bail!(
                    "config: aggregator.patch_size {p} differs from patch_embed_vit.patch_size {}; VGGT uses one patch size throughout",
                    dino.patch_size
                );
            }
        }
        let aggregator = AggregatorConfig {
            embed_dim: uint(agg, "embed_dim")?,
            depth: uint(agg, "depth")?,
            num_heads: uint(agg, "num_heads")?,
            mlp_ratio: float(agg, "mlp_ratio")?,
            num_register_tokens: uint(agg, "num_register_tokens")?,
            rope_freq: float(agg, "rope_freq")? as f32,
            qk_norm: agg.get("qk_norm").and_then(Value::as_bool).unwrap_or(true),
            eps: eps_of("aggregator blocks (norm1/norm2)", 1e-5),
        };
        if !aggregator.qk_norm {
            bail!("config: aggregator.qk_norm = false is not supported (VGGT uses it)");
        }
        let iterations = v
            .get("forward")
            .and_then(|f| f.get("camera_head.num_iterations"))
            .and_then(Value::as_u64)
            .unwrap_or(4) as usize;
        let camera = CameraConfig {
            dim_in: uint(cam, "dim_in")?,
            trunk_depth: uint(cam, "trunk_depth")?,
            num_heads: uint(cam, "num_heads")?,
            mlp_ratio: float(cam, "mlp_ratio")?,
            num_iterations: iterations,
        };
        let features_2 = v
            .get("forward")
            .and_then(|f| f.get("dpt_head_features_2"))
            .and_then(Value::as_u64)
            .unwrap_or(32) as usize;
        let depth = dpt(obj(&v, "depth_head")?, features_2, "depth_head")?;
        let point = dpt(obj(&v, "point_head")?, features_2, "point_head")?;
        let track = match v.get("track_head") {
            None | Some(Value::Null) => None,
            Some(t) => Some(TrackConfig {
                dim_in: uint(t, "dim_in").unwrap_or(2 * aggregator.embed_dim),
                features: uint(t, "features").unwrap_or(128),
                out_channels: depth.out_channels,
                intermediate_layer_idx: depth.intermediate_layer_idx,
                patch_size: depth.patch_size,
                ..TrackConfig::vggt_1b()
            }),
        };
        let c = Config {
            dino,
            aggregator,
            camera,
            depth,
            point,
            track,
        };
        c.validate()?;
        Ok(c)
    }
}

fn obj<'a>(v: &'a Value, k: &str) -> Result<&'a Value> {
    v.get(k)
        .filter(|x| x.is_object())
        .with_context(|| format!("config has no object {k:?}"))
}

fn uint(v: &Value, k: &str) -> Result<usize> {
    v.get(k)
        .and_then(Value::as_u64)
        .map(|x| x as usize)
        .with_context(|| format!("config field {k:?} is missing or not a non-negative integer"))
}

fn float(v: &Value, k: &str) -> Result<f64> {
    v.get(k)
        .and_then(Value::as_f64)
        .with_context(|| format!("config field {k:?} is missing or not a number"))
}

fn dpt(v: &Value, head_features_2: usize, name: &str) -> Result<DptConfig> {
    let four = |k: &str| -> Result<[usize; 4]> {
        let a = v
            .get(k)
            .and_then(Value::as_array)
            .with_context(|| format!("{name}.{k} is missing"))?;
        let xs: Vec<usize> = a
            .iter()
            .map(|x| x.as_u64().map(|x| x as usize))
            .collect::<Option<_>>()
            .with_context(|| format!("{name}.{k} must hold integers"))?;
        xs.try_into()
            .map_err(|_| anyhow::anyhow!("{name}.{k} must have 4 entries"))
    };
    let activation = match v.get("activation").and_then(Value::as_str) {
        Some("exp") => Activation::Exp,
        Some("inv_log") => Activation::InvLog,
        other => bail!("{name}.activation {other:?} is not supported (exp, inv_log)"),
    };
    match v.get("conf_activation").and_then(Value::as_str) {
        Some("expp1") | None => {}
        other => bail!("{name}.conf_activation {other:?} is not supported (expp1)"),
    }
    for (k, want) in [("pos_embed", true), ("feature_only", false)] {
        if let Some(b) = v.get(k).and_then(Value::as_bool)
            && b != want
        {
            bail!("{name}.{k} = {b} is not supported");
        }
    }
    if v.get("down_ratio").and_then(Value::as_u64).unwrap_or(1) != 1 {
        bail!("{name}.down_ratio other than 1 is not supported");
    }
    Ok(DptConfig {
        dim_in: uint(v, "dim_in")?,
        patch_size: uint(v, "patch_size")?,
        output_dim: uint(v, "output_dim")?,
        features: uint(v, "features")?,
        out_channels: four("out_channels")?,
        intermediate_layer_idx: four("intermediate_layer_idx")?,
        head_features_2,
        activation,
    })
}
