//! Reading and writing flat safetensors files of named f32 tensors (fixtures, `--dump`,
//! `--input-tensor`, descriptor files). Any stored float dtype is read as f32; [`write_typed`]
//! also writes f64 where the values are f64 (merged cameras).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{Context, Result, bail};
use safetensors::{Dtype, SafeTensors};

/// One tensor read from a file, converted to f32.
#[derive(Debug, Clone)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl HostTensor {
    pub fn numel(&self) -> usize {
        self.data.len()
    }
}

/// Converts one stored tensor to f32 (f32, f16, bf16, f64, i64, i32, u8 are accepted).
pub fn to_f32(name: &str, view: &safetensors::tensor::TensorView<'_>) -> Result<Vec<f32>> {
    let b = view.data();
    Ok(match view.dtype() {
        Dtype::F32 => bytemuck::pod_collect_to_vec::<u8, f32>(b),
        Dtype::F16 => bytemuck::pod_collect_to_vec::<u8, half::f16>(b)
            .into_iter()
            .map(f32::from)
            .collect(),
        Dtype::BF16 => bytemuck::pod_collect_to_vec::<u8, half::bf16>(b)
            .into_iter()
            .map(f32::from)
            .collect(),
        Dtype::F64 => bytemuck::pod_collect_to_vec::<u8, f64>(b)
            .into_iter()
            .map(|v| v as f32)
            .collect(),
        Dtype::I64 => bytemuck::pod_collect_to_vec::<u8, i64>(b)
            .into_iter()
            .map(|v| v as f32)
            .collect(),
        Dtype::I32 => bytemuck::pod_collect_to_vec::<u8, i32>(b)
            .into_iter()
            .map(|v| v as f32)
            .collect(),
        Dtype::U8 => b.iter().map(|&v| v as f32).collect(),
        other => bail!("tensor {name}: unsupported dtype {other:?}"),
    })
}

/// Reads every tensor of a safetensors file as f32, plus the file's metadata.
pub fn read(path: &Path) -> Result<(HashMap<String, HostTensor>, BTreeMap<String, String>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let (_, meta) = SafeTensors::read_metadata(&bytes)
        .with_context(|| format!("{} is not a safetensors file", path.display()))?;
    let st = SafeTensors::deserialize(&bytes)
        .with_context(|| format!("{} is not a safetensors file", path.display()))?;
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        let data = to_f32(&name, &view)?;
        out.insert(
            name.clone(),
            HostTensor {
                shape: view.shape().to_vec(),
                data,
            },
        );
    }
    let metadata = meta
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    Ok((out, metadata))
}

/// Reads one named tensor; the error lists the names the file has.
pub fn read_one(path: &Path, name: &str) -> Result<HostTensor> {
    let (mut all, _) = read(path)?;
    match all.remove(name) {
        Some(t) => Ok(t),
        None => {
            let mut names: Vec<_> = all.keys().cloned().collect();
            names.sort();
            bail!(
                "{} has no tensor named {name:?} (it has: {})",
                path.display(),
                names.join(", ")
            )
        }
    }
}

/// The `images` tensor `[S, 3, H, W]` of an input file as the model takes it, RGB in [0, 1]: u8
/// pixels are divided by 255, floats must already lie in [0, 1] (within 1e-3, the rounding of a
/// float16 file); any other integer type is refused rather than read as 0–255 floats.
pub fn read_images(path: &Path) -> Result<HostTensor> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let st = SafeTensors::deserialize(&bytes)
        .with_context(|| format!("{} is not a safetensors file", path.display()))?;
    let Ok(view) = st.tensor("images") else {
        let mut names: Vec<String> = st.names().into_iter().map(String::from).collect();
        names.sort();
        bail!(
            "{} has no tensor named \"images\" (it has: {})",
            path.display(),
            names.join(", ")
        );
    };
    let shape = view.shape().to_vec();
    let data = match view.dtype() {
        Dtype::U8 => view.data().iter().map(|&v| f32::from(v) / 255.0).collect(),
        Dtype::F32 | Dtype::F16 | Dtype::BF16 | Dtype::F64 => {
            let data = to_f32("images", &view)?;
            if let Some(bad) = data.iter().find(|v| !v.is_finite()) {
                bail!(
                    "{}: images holds a non-finite value ({bad})",
                    path.display()
                );
            }
            let (lo, hi) = data
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
                    (l.min(v), h.max(v))
                });
            if lo < -1e-3 || hi > 1.0 + 1e-3 {
                bail!(
                    "{}: images holds values in [{lo}, {hi}]; VGGT takes RGB in [0, 1] (divide 8-bit pixels by 255, or store them as u8)",
                    path.display()
                );
            }
            data
        }
        other => bail!(
            "{}: images is {other:?}; store 8-bit pixels as u8 (0–255) or RGB as floats in [0, 1]",
            path.display()
        ),
    };
    Ok(HostTensor { shape, data })
}

/// Values of one tensor to write, in the dtype they are stored with.
#[derive(Debug, Clone)]
pub enum TensorData {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

impl TensorData {
    fn len(&self) -> usize {
        match self {
            TensorData::F32(v) => v.len(),
            TensorData::F64(v) => v.len(),
        }
    }
    fn dtype_and_bytes(&self) -> (Dtype, &[u8]) {
        match self {
            TensorData::F32(v) => (Dtype::F32, bytemuck::cast_slice(v)),
            TensorData::F64(v) => (Dtype::F64, bytemuck::cast_slice(v)),
        }
    }
}

/// Writes named tensors of mixed dtypes atomically, as [`write`].
pub fn write_typed(
    path: &Path,
    tensors: &[(String, Vec<usize>, TensorData)],
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let items = tensors.iter().map(|(n, s, d)| {
        let (dtype, bytes) = d.dtype_and_bytes();
        (n.as_str(), s.as_slice(), dtype, bytes, d.len())
    });
    serialize_atomically(path, items, metadata)
}

/// Writes named f32 tensors atomically (temporary file in the same directory, then rename).
pub fn write(
    path: &Path,
    tensors: &[(String, Vec<usize>, Vec<f32>)],
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let items = tensors.iter().map(|(n, s, d)| {
        let bytes: &[u8] = bytemuck::cast_slice(d);
        (n.as_str(), s.as_slice(), Dtype::F32, bytes, d.len())
    });
    serialize_atomically(path, items, metadata)
}

/// `(name, shape, dtype, bytes, values)` per tensor → one safetensors file, written atomically.
fn serialize_atomically<'a>(
    path: &Path,
    items: impl Iterator<Item = (&'a str, &'a [usize], Dtype, &'a [u8], usize)>,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = items
        .map(|(n, s, dtype, bytes, len)| {
            let v = safetensors::tensor::TensorView::new(dtype, s.to_vec(), bytes)
                .with_context(|| format!("tensor {n}: {len} values for shape {s:?}"))?;
            Ok((n.to_string(), v))
        })
        .collect::<Result<_>>()?;
    let meta: HashMap<String, String> = metadata.clone().into_iter().collect();
    let bytes = safetensors::serialize(views, Some(meta))?;
    crate::io::atomic::write_bytes(path, &bytes)
}
