//! The discriminator's `state_dict` under PanoHead's names: every tensor an architecture needs with its shape, and
//! the strict check of a weights file against that list (a missing, extra, mis-shaped or non-finite tensor is an
//! [`InputError`](crate::error::InputError) naming the file and the tensor).

use std::collections::HashMap;
use std::path::Path;

use anyhow::Result;

use super::arch::{DiscArchitecture, EPILOGUE_RESOLUTION};
use crate::error::input_error;
use crate::prior::weights::WeightMap;

/// Shape of every `resample_filter` buffer.
const FILTER: [usize; 2] = [4, 4];

impl DiscArchitecture {
    /// Every tensor of the state dict with its shape, in a stable order.
    pub fn keys(&self) -> Vec<(String, Vec<usize>)> {
        let mut keys = vec![("resample_filter".to_string(), FILTER.to_vec())];
        for (i, &res) in self.block_resolutions.iter().enumerate() {
            let (tmp, out) = (self.channels[i], self.channels[i + 1]);
            let b = format!("b{res}");
            if i == 0 {
                conv_keys(&mut keys, &format!("{b}.fromrgb"), self.input_channels(), tmp, 1, true);
            }
            conv_keys(&mut keys, &format!("{b}.conv0"), tmp, tmp, 3, true);
            conv_keys(&mut keys, &format!("{b}.conv1"), tmp, out, 3, true);
            conv_keys(&mut keys, &format!("{b}.skip"), tmp, out, 1, false);
            keys.push((format!("{b}.resample_filter"), FILTER.to_vec()));
        }
        linear_keys(&mut keys, "mapping.embed", self.c_dim, self.cmap_dim);
        for i in 0..self.mapping_layers {
            linear_keys(&mut keys, &format!("mapping.fc{i}"), self.cmap_dim, self.cmap_dim);
        }
        let c4 = self.epilogue_channels();
        conv_keys(&mut keys, "b4.conv", c4 + self.mbstd_channels, c4, 3, true);
        linear_keys(&mut keys, "b4.fc", c4 * EPILOGUE_RESOLUTION * EPILOGUE_RESOLUTION, c4);
        linear_keys(&mut keys, "b4.out", c4, self.cmap_dim);
        keys
    }

    /// Number of learnable values (buffers excluded).
    pub fn num_params(&self) -> usize {
        self.keys().iter().filter(|(n, _)| !is_buffer(n)).map(|(_, s)| s.iter().product::<usize>()).sum()
    }

    /// Checks that `w` holds exactly this architecture's tensors, with their shapes and finite values.
    pub fn validate(&self, w: &WeightMap, path: &Path) -> Result<()> {
        let expected: HashMap<String, Vec<usize>> = self.keys().into_iter().collect();
        for (name, shape) in self.keys() {
            let Some(t) = w.tensors.get(&name) else {
                return Err(input_error(path, format!("missing discriminator tensor {name} (shape {shape:?})")));
            };
            if t.shape != shape {
                return Err(input_error(path, format!("tensor {name} has shape {:?}, expected {shape:?}", t.shape)));
            }
            if t.data.iter().any(|v| !v.is_finite()) {
                return Err(input_error(path, format!("tensor {name} holds non-finite values")));
            }
        }
        if let Some(extra) = w.tensors.keys().find(|k| !expected.contains_key(k.as_str())) {
            return Err(input_error(path, format!("unexpected tensor {extra} (not part of the discriminator)")));
        }
        Ok(())
    }
}

/// Whether a state-dict entry is a buffer (the resampling filters) rather than a parameter.
pub fn is_buffer(name: &str) -> bool {
    name.ends_with("resample_filter")
}

fn conv_keys(keys: &mut Vec<(String, Vec<usize>)>, p: &str, cin: usize, cout: usize, k: usize, bias: bool) {
    keys.push((format!("{p}.weight"), vec![cout, cin, k, k]));
    if bias {
        keys.push((format!("{p}.bias"), vec![cout]));
    }
    keys.push((format!("{p}.resample_filter"), FILTER.to_vec()));
}

fn linear_keys(keys: &mut Vec<(String, Vec<usize>)>, p: &str, fan_in: usize, out: usize) {
    keys.push((format!("{p}.weight"), vec![out, fan_in]));
    keys.push((format!("{p}.bias"), vec![out]));
}
