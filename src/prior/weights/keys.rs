//! The state-dict key list: every tensor an [`Architecture`] needs, with its shape, under PanoHead's PyTorch names
//! (mapping networks, synthesis blocks, super-resolution blocks, decoder, raw ToRGB).

use super::{Architecture, SynthesisArch};

impl Architecture {
    /// Every tensor of the state dict with its shape, in a stable order.
    pub fn keys(&self) -> Vec<(String, Vec<usize>)> {
        let mut keys = Vec::new();
        let wd = self.w_dim;
        mapping_keys(
            &mut keys,
            "backbone.mapping",
            self.z_dim,
            self.c_dim,
            self.embed_features,
            wd,
            self.mapping_layers,
        );
        synthesis_keys(&mut keys, "backbone.synthesis", &self.backbone, wd);
        if let Some(bcg) = &self.background {
            synthesis_keys(&mut keys, "bcg_synthesis", bcg, wd);
        }
        for (k, b) in self.sr_blocks.iter().enumerate() {
            let p = format!("superresolution.block{k}");
            keys.push((format!("{p}.resample_filter"), vec![4, 4]));
            layer_keys(&mut keys, &format!("{p}.conv0"), b.in_channels, b.out_channels, 3, wd, Some(b.resolution));
            layer_keys(&mut keys, &format!("{p}.conv1"), b.out_channels, b.out_channels, 3, wd, Some(b.resolution));
            torgb_keys(&mut keys, &format!("{p}.torgb"), b.out_channels, 3, wd);
        }
        keys.push(("decoder.net.0.weight".into(), vec![self.decoder_hidden, self.decoder_in]));
        keys.push(("decoder.net.0.bias".into(), vec![self.decoder_hidden]));
        keys.push(("decoder.net.2.weight".into(), vec![self.decoder_out, self.decoder_hidden]));
        keys.push(("decoder.net.2.bias".into(), vec![self.decoder_out]));
        if self.torgb_raw {
            torgb_keys(&mut keys, "torgb", self.decoder_out - 1, 3, wd);
        }
        if let Some((embed, layers, out)) = self.t_mapping {
            mapping_keys(&mut keys, "t_mapping", self.z_dim, self.c_dim, embed, out, layers);
        }
        keys
    }
}

fn mapping_keys(
    keys: &mut Vec<(String, Vec<usize>)>,
    p: &str,
    z_dim: usize,
    c_dim: usize,
    embed: usize,
    w_dim: usize,
    layers: usize,
) {
    if c_dim > 0 {
        keys.push((format!("{p}.embed.weight"), vec![embed, c_dim]));
        keys.push((format!("{p}.embed.bias"), vec![embed]));
    }
    let mut features = z_dim + if c_dim > 0 { embed } else { 0 };
    for i in 0..layers {
        keys.push((format!("{p}.fc{i}.weight"), vec![w_dim, features]));
        keys.push((format!("{p}.fc{i}.bias"), vec![w_dim]));
        features = w_dim;
    }
    keys.push((format!("{p}.w_avg"), vec![w_dim]));
}

fn synthesis_keys(keys: &mut Vec<(String, Vec<usize>)>, p: &str, arch: &SynthesisArch, w_dim: usize) {
    for (i, (&res, &ch)) in arch.resolutions.iter().zip(&arch.channels).enumerate() {
        let b = format!("{p}.b{res}");
        if i == 0 {
            keys.push((format!("{b}.const"), vec![ch, res, res]));
        } else {
            layer_keys(keys, &format!("{b}.conv0"), arch.channels[i - 1], ch, 3, w_dim, Some(res));
        }
        keys.push((format!("{b}.resample_filter"), vec![4, 4]));
        layer_keys(keys, &format!("{b}.conv1"), ch, ch, 3, w_dim, Some(res));
        torgb_keys(keys, &format!("{b}.torgb"), ch, arch.img_channels, w_dim);
    }
}

fn layer_keys(
    keys: &mut Vec<(String, Vec<usize>)>,
    p: &str,
    cin: usize,
    cout: usize,
    k: usize,
    w_dim: usize,
    noise_res: Option<usize>,
) {
    keys.push((format!("{p}.weight"), vec![cout, cin, k, k]));
    keys.push((format!("{p}.bias"), vec![cout]));
    keys.push((format!("{p}.affine.weight"), vec![cin, w_dim]));
    keys.push((format!("{p}.affine.bias"), vec![cin]));
    keys.push((format!("{p}.resample_filter"), vec![4, 4]));
    if let Some(r) = noise_res {
        keys.push((format!("{p}.noise_const"), vec![r, r]));
        keys.push((format!("{p}.noise_strength"), vec![]));
    }
}

fn torgb_keys(keys: &mut Vec<(String, Vec<usize>)>, p: &str, cin: usize, cout: usize, w_dim: usize) {
    keys.push((format!("{p}.weight"), vec![cout, cin, 1, 1]));
    keys.push((format!("{p}.bias"), vec![cout]));
    keys.push((format!("{p}.affine.weight"), vec![cin, w_dim]));
    keys.push((format!("{p}.affine.bias"), vec![cin]));
}
