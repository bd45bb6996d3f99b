//! Validation of a weights file: exactly the tensors an architecture needs, each with its shape and finite values,
//! and an architecture whose parts fit together (planes, decoder, background and super-resolution channels).

use std::collections::HashMap;
use std::path::Path;

use anyhow::Result;

use super::{Architecture, WeightMap};
use crate::error::input_error;

impl WeightMap {
    /// Checks the file holds exactly `expected` (name, shape) tensors; a PyTorch scalar `[]` matches `[1]`.
    pub fn validate(&self, expected: &[(String, Vec<usize>)], path: &Path) -> Result<()> {
        let mut wanted: HashMap<&str, &[usize]> = HashMap::new();
        for (name, shape) in expected {
            wanted.insert(name.as_str(), shape.as_slice());
            match self.tensors.get(name) {
                None => return Err(input_error(path, format!("missing tensor {name} (expected shape {shape:?})"))),
                Some(t) if !same_shape(&t.shape, shape) => {
                    return Err(input_error(path, format!("tensor {name} has shape {:?}, expected {shape:?}", t.shape)))
                }
                Some(t) if t.data.iter().any(|v| !v.is_finite()) => {
                    return Err(input_error(path, format!("tensor {name} holds non-finite values")))
                }
                _ => {}
            }
        }
        if let Some(extra) = self.tensors.keys().find(|k| !wanted.contains_key(k.as_str())) {
            return Err(input_error(path, format!("unexpected tensor {extra} (not part of the generator)")));
        }
        Ok(())
    }
}

impl Architecture {
    /// Checks that the parts fit together (the shapes of single tensors are checked by [`WeightMap::validate`]).
    pub fn check(&self, path: &Path) -> Result<()> {
        let fail = |msg: String| Err(input_error(path, msg));
        if self.z_dim == 0 || self.w_dim == 0 || self.decoder_in == 0 || self.decoder_out < 2 {
            return fail(format!(
                "degenerate sizes: z_dim {}, w_dim {}, decoder {} -> {}",
                self.z_dim, self.w_dim, self.decoder_in, self.decoder_out
            ));
        }
        if !self.backbone.img_channels.is_multiple_of(3 * self.decoder_in) {
            return fail(format!(
                "backbone output channels {} are not 3 planes x {} decoder features x depth",
                self.backbone.img_channels, self.decoder_in
            ));
        }
        let features = self.decoder_out - 1;
        if let Some(bcg) = &self.background {
            if bcg.img_channels != features {
                return fail(format!("bcg_synthesis has {} channels, the decoder {features}", bcg.img_channels));
            }
        }
        if self.sr_blocks[0].in_channels != features {
            return fail(format!(
                "superresolution.block0 takes {} channels, the decoder gives {features}",
                self.sr_blocks[0].in_channels
            ));
        }
        if let Some(k) = self.sr_blocks.windows(2).position(|w| w[1].in_channels != w[0].out_channels) {
            return fail(format!(
                "superresolution.block{} does not take block{k}'s {} channels",
                k + 1,
                self.sr_blocks[k].out_channels
            ));
        }
        Ok(())
    }
}

fn same_shape(got: &[usize], want: &[usize]) -> bool {
    let squeeze = |s: &[usize]| -> Vec<usize> {
        if s.is_empty() {
            vec![1]
        } else {
            s.to_vec()
        }
    };
    squeeze(got) == squeeze(want)
}
