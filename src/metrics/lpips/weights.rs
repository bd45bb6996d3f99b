//! Loading LPIPS weights from a safetensors file under the `lpips.LPIPS` state-dict names
//! (`net.slice{s}.{index}.{weight,bias}`, `lin{l}.model.1.weight`, `scaling_layer.{shift,scale}`).
//!
//! The trunk is recognised from the convolution names (AlexNet's `net.slice2.3`, VGG16's `net.slice1.2`, …), then
//! every tensor the network needs is required with its exact shape and finite values. A tensor is float32, or int8
//! with a float32 `NAME.__scale__` of shape \[1\], dequantised as `q as f32 * scale` (one correctly rounded float32
//! product, the rule of the test fixtures). The scaling constants may be flat \[3\] (converted files) or the state
//! dict's \[1, 3, 1, 1\]. The state dict's `lins.*` aliases are ignored; any other tensor is an error, so a file of
//! another network (SqueezeNet LPIPS, a v0.0 file without scaling layer) is rejected rather than misread.

use std::collections::BTreeSet;
use std::path::Path;

use burn::prelude::*;
use safetensors::{Dtype, SafeTensors};
use sha2::{Digest, Sha256};

use super::error::{LpipsError, LpipsErrorKind as Kind};
use super::trunk::{Conv, Layer, Op, TrunkSpec};
use super::{Lpips, LpipsNet};

/// Suffix of the float32 scale that goes with an int8 tensor.
pub const SCALE_SUFFIX: &str = ".__scale__";
/// Prefix of the state dict's aliases of the linear heads, which are skipped.
pub const ALIAS_PREFIX: &str = "lins.";
/// Name of the scaling layer's shift.
pub const SHIFT_KEY: &str = "scaling_layer.shift";
/// Name of the scaling layer's scale.
pub const SCALE_KEY: &str = "scaling_layer.scale";

/// The state-dict name of linear head `l` (0-based).
pub fn lin_key(l: usize) -> String {
    format!("lin{l}.model.1.weight")
}

impl Lpips {
    /// Reads a weights file and builds the network on `device`.
    pub fn load(path: &Path, device: &Device) -> Result<Self, LpipsError> {
        let bytes = std::fs::read(path).map_err(|e| LpipsError::new(path, Kind::Read(e)))?;
        Self::from_bytes(&bytes, path, device)
    }

    /// Builds the network from the bytes of a safetensors file; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path, device: &Device) -> Result<Self, LpipsError> {
        let err = |kind| LpipsError::new(path, kind);
        let st = SafeTensors::deserialize(bytes).map_err(|e| err(Kind::Format(e.to_string())))?;
        let mut file = FileTensors { st: &st, used: BTreeSet::new() };
        let spec = detect(&st).ok_or_else(|| err(Kind::UnknownNet))?;
        let net = spec.net;
        let slices = load_slices(&mut file, spec, device).map_err(err)?;
        let lins = (0..5)
            .zip(spec.tap_channels())
            .map(|(l, c)| file.tensor::<4>(&lin_key(l), &[1, c, 1, 1], net, device))
            .collect::<Result<Vec<_>, _>>()
            .map_err(err)?;
        let shift = file.scaling(SHIFT_KEY, net, device).map_err(err)?;
        let scale = file.scaling(SCALE_KEY, net, device).map_err(err)?;
        file.reject_leftovers(net).map_err(err)?;
        Ok(Lpips {
            net,
            slices,
            lins,
            shift,
            scale,
            min_size: spec.min_size(),
            sha256: sha256_hex(bytes),
            path: path.to_path_buf(),
            device: device.clone(),
        })
    }
}

/// The trunk whose convolutions the file holds more of; `None` when it holds none of either.
fn detect(st: &SafeTensors) -> Option<&'static TrunkSpec> {
    let names: BTreeSet<&str> = st.names().into_iter().collect();
    let score =
        |spec: &TrunkSpec| spec.convs().iter().filter(|(p, _)| names.contains(format!("{p}.weight").as_str())).count();
    let (alex, vgg) = (TrunkSpec::of(LpipsNet::Alex), TrunkSpec::of(LpipsNet::Vgg));
    match (score(alex), score(vgg)) {
        (0, 0) => None,
        (a, v) if a > v => Some(alex),
        _ => Some(vgg),
    }
}

fn load_slices(file: &mut FileTensors, spec: &TrunkSpec, device: &Device) -> Result<Vec<Vec<Op>>, Kind> {
    let mut slices = Vec::with_capacity(5);
    let mut convs = spec.convs().into_iter();
    for slice in spec.slices {
        let mut ops = Vec::with_capacity(slice.len());
        for layer in slice {
            ops.push(match *layer {
                Layer::Conv { cin, cout, kernel, stride, pad, .. } => {
                    let (prefix, _) = convs.next().expect("one prefix per convolution");
                    let weight =
                        file.tensor::<4>(&format!("{prefix}.weight"), &[cout, cin, kernel, kernel], spec.net, device)?;
                    let bias = file.tensor::<1>(&format!("{prefix}.bias"), &[cout], spec.net, device)?;
                    Op::Conv(Box::new(Conv { weight, bias, stride, pad }))
                }
                Layer::MaxPool { kernel, stride } => Op::MaxPool { kernel, stride },
            });
        }
        slices.push(ops);
    }
    Ok(slices)
}

/// The file's tensors and which of them the network has taken.
struct FileTensors<'a> {
    st: &'a SafeTensors<'a>,
    used: BTreeSet<String>,
}

impl FileTensors<'_> {
    /// Tensor `key` with exactly the shape `want`, as a rank-`D` tensor on `device`.
    fn tensor<const D: usize>(
        &mut self,
        key: &str,
        want: &[usize],
        net: LpipsNet,
        device: &Device,
    ) -> Result<Tensor<D>, Kind> {
        let (shape, values) = self.values(key, net)?;
        if shape != want {
            return Err(Kind::Shape { key: key.to_string(), got: shape, want: want.to_vec(), net });
        }
        let dims: [usize; D] = want.try_into().expect("shape of rank D");
        Ok(Tensor::from_data(TensorData::new(values, dims), device))
    }

    /// A scaling constant, \[3\] or \[1, 3, 1, 1\], as \[1, 3, 1, 1\].
    fn scaling(&mut self, key: &str, net: LpipsNet, device: &Device) -> Result<Tensor<4>, Kind> {
        let (shape, values) = self.values(key, net)?;
        if shape != [3] && shape != [1, 3, 1, 1] {
            return Err(Kind::Shape { key: key.to_string(), got: shape, want: vec![3], net });
        }
        Ok(Tensor::from_data(TensorData::new(values, [1, 3, 1, 1]), device))
    }

    /// Shape and float32 values of `key` (dequantised when int8), marking it (and its scale) used.
    fn values(&mut self, key: &str, net: LpipsNet) -> Result<(Vec<usize>, Vec<f32>), Kind> {
        let view = self.st.tensor(key).map_err(|_| Kind::Missing { key: key.to_string(), net })?;
        let values: Vec<f32> = match view.dtype() {
            Dtype::F32 => view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
            Dtype::I8 => {
                let scale = self.int8_scale(key)?;
                view.data().iter().map(|&q| (q as i8) as f32 * scale).collect()
            }
            other => return Err(Kind::Dtype { key: key.to_string(), dtype: format!("{other:?}") }),
        };
        if values.iter().any(|v| !v.is_finite()) {
            return Err(Kind::NonFinite { key: key.to_string() });
        }
        self.used.insert(key.to_string());
        Ok((view.shape().to_vec(), values))
    }

    /// The float32 \[1\] scale of the int8 tensor `key`.
    fn int8_scale(&mut self, key: &str) -> Result<f32, Kind> {
        let name = format!("{key}{SCALE_SUFFIX}");
        let missing = || Kind::Scale { key: key.to_string() };
        let view = self.st.tensor(&name).map_err(|_| missing())?;
        if view.dtype() != Dtype::F32 || view.shape() != [1] {
            return Err(missing());
        }
        let b = view.data();
        let scale = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        if !scale.is_finite() {
            return Err(Kind::NonFinite { key: name });
        }
        self.used.insert(name);
        Ok(scale)
    }

    /// An error for the first tensor the network did not take (the `lins.*` aliases excepted).
    fn reject_leftovers(&self, net: LpipsNet) -> Result<(), Kind> {
        let names: BTreeSet<&str> = self.st.names().into_iter().collect();
        match names.into_iter().find(|n| !self.used.contains(*n) && !n.starts_with(ALIAS_PREFIX)) {
            Some(key) => Err(Kind::Unexpected { key: key.to_string(), net }),
            None => Ok(()),
        }
    }
}

/// SHA-256 of `bytes` as lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}
