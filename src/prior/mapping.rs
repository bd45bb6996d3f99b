//! The mapping network z, c → w (StyleGAN2 `MappingNetwork` with PanoHead's camera conditioning) and the camera
//! self-adaptation network `t_mapping` that nudges the camera translation.
//!
//! z and the embedded camera label are each normalised to unit second moment, concatenated and passed through the
//! equalised-lr MLP (lr multiplier 0.01 for the backbone mapping, 1 for `t_mapping`, the last `t_mapping` layer
//! linear); w is broadcast to `num_ws` rows and truncated towards the tracked average, w ← w̄ + ψ(w − w̄), on the first
//! `cutoff` rows.

use burn::prelude::*;

use super::layers::{normalize_2nd_moment, EqLinear, Loader};
use anyhow::Result;

/// A mapping network with an optional camera embedding.
#[derive(Module, Debug)]
pub struct Mapping {
    /// Camera-label embedding c [N, c_dim] → [N, embed_features] (`embed`); absent without conditioning.
    pub embed: Option<EqLinear>,
    /// The MLP layers `fc0`, `fc1`, …
    pub fcs: Vec<EqLinear>,
    /// Tracked average w (w_dim values), the centre of the truncation (buffer).
    pub w_avg: Tensor<1>,
    /// Number of rows w is broadcast to.
    pub num_ws: usize,
}

impl Mapping {
    /// Loads `{prefix}.embed`, `{prefix}.fc0..fc{layers-1}`, `{prefix}.w_avg`.
    pub fn load(
        l: &Loader,
        prefix: &str,
        layers: usize,
        has_embed: bool,
        lr_mul: f32,
        last_linear: bool,
        num_ws: usize,
    ) -> Result<Self> {
        let embed = if has_embed { Some(EqLinear::load(l, &format!("{prefix}.embed"), 1.0, false)?) } else { None };
        let fcs = (0..layers)
            .map(|i| EqLinear::load(l, &format!("{prefix}.fc{i}"), lr_mul, !(last_linear && i + 1 == layers)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { embed, fcs, w_avg: l.tensor(&format!("{prefix}.w_avg"))?, num_ws })
    }

    /// z [N, z_dim], c [N, c_dim] → ws [N, num_ws, w_dim], truncated with `psi` on the first `cutoff` rows (all when
    /// `None`).
    pub fn forward(&self, z: Tensor<2>, c: Tensor<2>, psi: f32, cutoff: Option<usize>) -> Tensor<3> {
        let mut x = normalize_2nd_moment(z);
        if let Some(embed) = &self.embed {
            let y = normalize_2nd_moment(embed.forward(c));
            x = Tensor::cat(vec![x, y], 1);
        }
        for fc in &self.fcs {
            x = fc.forward(x);
        }
        let [n, wd] = x.dims();
        let ws = x.unsqueeze_dim::<3>(1).expand([n, self.num_ws, wd]);
        self.truncate(ws, psi, cutoff)
    }

    /// w ← w̄ + ψ(w − w̄) on rows `..cutoff`.
    pub fn truncate(&self, ws: Tensor<3>, psi: f32, cutoff: Option<usize>) -> Tensor<3> {
        if psi == 1.0 {
            return ws;
        }
        let [n, num_ws, wd] = ws.dims();
        let cut = cutoff.unwrap_or(num_ws).min(num_ws);
        let avg = self.w_avg.clone().reshape([1, 1, wd]);
        let head = ws.clone().narrow(1, 0, cut);
        let head = avg.clone() + (head - avg).mul_scalar(psi);
        if cut == num_ws {
            head
        } else {
            Tensor::cat(vec![head, ws.narrow(1, cut, num_ws - cut)], 1).reshape([n, num_ws, wd])
        }
    }
}

/// Adds δc [N, 3] to entries 3, 7, 11 (the translation column of cam2world) of labels c [N, 25].
pub fn apply_delta_c(c: Tensor<2>, delta: Tensor<2>) -> Tensor<2> {
    let [n, d] = c.dims();
    let device = c.device();
    let mut scatter = vec![0.0f32; 3 * d];
    for (row, col) in [3usize, 7, 11].into_iter().enumerate() {
        scatter[row * d + col] = 1.0;
    }
    let place = Tensor::<2>::from_data(burn::tensor::TensorData::new(scatter, [3, d]), &device);
    let _ = n;
    c + delta.matmul(place)
}
