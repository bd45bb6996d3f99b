//! The generator's hand-written CPU ops, each against an independent computation: softplus (the f64 formula,
//! finite differences, wgpu), the im2col columns (a hand-built reference, wgpu) and the convolutions on them
//! through the column product (burn's own convolutions, every gradient; the product's wgpu arm), the FIR
//! resampling (burn's grouped convolutions, wgpu), the decoder MLP and the modulated convolution's epilogue (the
//! composed burn ops, every gradient), the renderer's compositing (the composed merge and march, every gradient,
//! an empty ray and a white background), the fused Adam update (the f64 formulas over three steps), the
//! demodulation coefficients (the composed burn ops, both gradients), and the transposed convolution's overlap-add
//! (a hand-built scatter and gather; the layers' up-sampling convolution on it against burn's transposed one).

use avatarback::prior::im2col::{conv::dense, im2col};
use avatarback::prior::softplus::softplus;
use burn::prelude::*;
use burn::tensor::module::{conv2d, conv_transpose2d};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::TensorData;

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

/// Fixed pseudo-random values in [−1.7, 1.7] (a hash of the index and the seed), so every run tests the same inputs.
fn seeded<const D: usize>(shape: [usize; D], seed: u32, device: &Device) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n as u32)
        .map(|i| {
            let h = (i ^ seed.wrapping_mul(0x9e37_79b9))
                .wrapping_mul(0x85eb_ca6b)
                .rotate_left(13)
                .wrapping_mul(0xc2b2_ae35);
            (h >> 8) as f32 / (1u32 << 24) as f32 * 3.4 - 1.7
        })
        .collect();
    Tensor::<D>::from_data(TensorData::new(v, shape), device)
}

/// Asserts max |got − want| ≤ tol × max(max |want|, 1e-12).
fn assert_close(name: &str, got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len(), "{name}: length");
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
    let err = got.iter().zip(want).map(|(g, w)| (g - w).abs()).fold(0.0f32, f32::max);
    assert!(err <= tol * scale, "{name}: max abs error {err:e} exceeds {tol:e} × {scale:e}");
}

/// Inputs spanning both tails, the kink region and exact zero.
fn softplus_inputs() -> Vec<f32> {
    (-60..=60).map(|i| i as f32 * 0.37).chain([0.0, 1e-6, -1e-6, 30.0, -95.0]).collect()
}

#[test]
fn softplus_and_its_gradient_match_the_f64_formulas() {
    let device = Device::flex().autodiff();
    let xs = softplus_inputs();
    let x = Tensor::<1>::from_data(TensorData::new(xs.clone(), [xs.len()]), &device).require_grad();
    let y = softplus(x.clone());
    let grads = (y.clone() * y.clone()).sum().backward();
    let want: Vec<f32> =
        xs.iter().map(|&v| (v as f64).max(0.0) + (-(v as f64).abs()).exp().ln_1p()).map(|v| v as f32).collect();
    let got = host(y.inner());
    for ((g, w), v) in got.iter().zip(&want).zip(&xs) {
        assert!((g - w).abs() <= 4e-7 * w.abs().max(1e-30), "softplus({v}) = {g}, want {w}");
    }
    // d(Σ y²)/dx = 2 y σ(x).
    let dx = host(x.grad(&grads).unwrap());
    for ((d, w), v) in dx.iter().zip(&want).zip(&xs) {
        let want = 2.0 * *w as f64 / (1.0 + (-(*v as f64)).exp());
        assert!((*d as f64 - want).abs() <= 1e-6 * want.abs().max(1e-30), "d at {v}: {d} vs {want}");
    }
}

#[test]
fn softplus_gradient_matches_finite_differences() {
    let device = Device::flex().autodiff();
    let xs: Vec<f32> = (-20..=20).map(|i| i as f32 * 0.31 + 0.05).collect();
    let x = Tensor::<1>::from_data(TensorData::new(xs.clone(), [xs.len()]), &device).require_grad();
    let dx = host(x.grad(&softplus(x.clone()).sum().backward()).unwrap());
    let cpu = Device::flex();
    let f = |v: f32| host(softplus(Tensor::<1>::from_data(TensorData::new(vec![v], [1]), &cpu)))[0] as f64;
    for (d, &v) in dx.iter().zip(&xs) {
        let h = 1e-2f32;
        let fd = (f(v + h) - f(v - h)) / (2.0 * h as f64);
        assert!((*d as f64 - fd).abs() < 2e-4, "at {v}: {d} vs {fd}");
    }
}

#[test]
fn softplus_on_wgpu_matches_the_cpu_and_propagates_nan() {
    let Some(gpu) = avatarback::device::wgpu_for_tests() else { return };
    let xs = softplus_inputs();
    let grad: Vec<f32> = xs.iter().map(|v| (v * 0.7).cos()).collect();
    let run = |device: &Device| {
        let device = device.clone().autodiff();
        let x = Tensor::<1>::from_data(TensorData::new(xs.clone(), [xs.len()]), &device).require_grad();
        let r = Tensor::<1>::from_data(TensorData::new(grad.clone(), [grad.len()]), &device);
        let y = softplus(x.clone());
        let g = (y.clone() * r).sum().backward();
        (host(y.inner()), host(x.grad(&g).unwrap()))
    };
    let (cy, cg) = run(&Device::flex());
    let (gy, gg) = run(&gpu);
    assert_close("wgpu softplus", &gy, &cy, 1e-6);
    assert_close("wgpu softplus gradient", &gg, &cg, 1e-6);
    let nan = Tensor::<1>::from_data(TensorData::new(vec![f32::NAN, 1.0], [2]), &gpu);
    let out = host(softplus(nan));
    assert!(out[0].is_nan() && out[1].is_finite());
    let nan = Tensor::<1>::from_data(TensorData::new(vec![f32::NAN, 1.0], [2]), &Device::flex());
    assert!(host(softplus(nan))[0].is_nan());
}

#[test]
fn im2col_columns_are_the_zero_inserted_padded_windows() {
    // Hand-built reference: x̃ = x with stride − 1 zeros between samples, padded by pad; column (c, t, o) = x̃ at
    // o + t (row-major taps and positions).
    let device = Device::flex();
    let (n, c, h, w) = (2, 3, 4, 5);
    let xs: Vec<f32> = (0..n * c * h * w).map(|i| i as f32 * 0.25 - 3.0).collect();
    let x = Tensor::<4>::from_data(TensorData::new(xs.clone(), [n, c, h, w]), &device);
    for (k, pad, stride) in [(3usize, 1usize, 1usize), (3, 2, 2), (4, 2, 2), (1, 0, 1), (2, 0, 3)] {
        let dil = |s: usize| (s - 1) * stride + 1;
        let (hh, ww) = (dil(h) + 2 * pad, dil(w) + 2 * pad);
        let (oh, ow) = (hh + 1 - k, ww + 1 - k);
        let padded = |b: usize, ch: usize, y: usize, xx: usize| -> f32 {
            let (y, xx) = (y as i64 - pad as i64, xx as i64 - pad as i64);
            if y < 0 || xx < 0 || y % stride as i64 != 0 || xx % stride as i64 != 0 {
                return 0.0;
            }
            let (iy, ix) = (y as usize / stride, xx as usize / stride);
            if iy >= h || ix >= w {
                0.0
            } else {
                xs[((b * c + ch) * h + iy) * w + ix]
            }
        };
        let mut want = Vec::new();
        for b in 0..n {
            for ch in 0..c {
                for ty in 0..k {
                    for tx in 0..k {
                        for oy in 0..oh {
                            for ox in 0..ow {
                                want.push(padded(b, ch, oy + ty, ox + tx));
                            }
                        }
                    }
                }
            }
        }
        let got = im2col(x.clone(), k, pad, stride);
        assert_eq!(got.dims(), [n, c, k * k, oh * ow], "k {k} pad {pad} stride {stride}");
        assert_eq!(host(got), want, "k {k} pad {pad} stride {stride}");
        if let Some(gpu) = avatarback::device::wgpu_for_tests() {
            let xg = Tensor::<4>::from_data(TensorData::new(xs.clone(), [n, c, h, w]), &gpu);
            assert_eq!(host(im2col(xg, k, pad, stride)), want, "wgpu, k {k} pad {pad} stride {stride}");
        }
    }
}

/// The im2col convolutions (what the CPU layers run) against burn's own conv2d and conv_transpose2d, forward and
/// every gradient, with padding, several channels, batch 2 and the ×2 zero insertion.
#[test]
fn im2col_convolutions_match_burns_convolutions_with_gradients() {
    let device = Device::flex().autodiff();
    let seed = std::cell::Cell::new(0u32);
    let rand = |s: [usize; 4]| {
        seed.set(seed.get() + 1);
        seeded(s, seed.get(), &device)
    };
    for (k, cin, cout, h, w) in [(3usize, 5usize, 4usize, 7usize, 6usize), (1, 3, 2, 5, 5), (3, 2, 3, 1, 4)] {
        let (x, wt, r) =
            (rand([2, cin, h, w]).require_grad(), rand([cout, cin, k, k]).require_grad(), rand([2, cout, h, w]));
        let ours = dense(x.clone(), wt.clone(), k / 2, 1);
        let theirs = conv2d(x.clone(), wt.clone(), None, ConvOptions::new([1, 1], [k / 2, k / 2], [1, 1], 1));
        assert_close("dense forward", &host(ours.clone()), &host(theirs.clone()), 1e-6);
        let (go, gt) = ((ours * r.clone()).sum().backward(), (theirs * r).sum().backward());
        assert_close("dense d x", &host(x.grad(&go).unwrap()), &host(x.grad(&gt).unwrap()), 1e-6);
        assert_close("dense d weight", &host(wt.grad(&go).unwrap()), &host(wt.grad(&gt).unwrap()), 1e-6);
        // ×2 transposed convolution = the zero-inserted input, padded by k − 1, with the flipped kernel.
        let (oh, ow) = (2 * h + k - 2, 2 * w + k - 2);
        let r = rand([2, cout, oh, ow]);
        let ours = dense(x.clone(), wt.clone().flip([2, 3]), k - 1, 2);
        let theirs = conv_transpose2d(
            x.clone(),
            wt.clone().swap_dims(0, 1),
            None,
            ConvTransposeOptions::new([2, 2], [0, 0], [0, 0], [1, 1], 1),
        );
        assert_eq!(ours.dims(), [2, cout, oh, ow]);
        assert_close("transposed forward", &host(ours.clone()), &host(theirs.clone()), 1e-6);
        let (go, gt) = ((ours * r.clone()).sum().backward(), (theirs * r).sum().backward());
        assert_close("transposed d x", &host(x.grad(&go).unwrap()), &host(x.grad(&gt).unwrap()), 1e-6);
        assert_close("transposed d weight", &host(wt.grad(&go).unwrap()), &host(wt.grad(&gt).unwrap()), 1e-6);
    }
}

/// Forward and gradients of `f` and `g` (the fused op and the composed burn ops) at the same random inputs.
fn fused_matches_composed<F, G>(name: &str, shapes: &[Vec<usize>], fused: F, composed: G, tol: f32)
where
    F: Fn(&[Tensor<2>]) -> Tensor<2>,
    G: Fn(&[Tensor<2>]) -> Tensor<2>,
{
    let device = Device::flex().autodiff();
    let inputs: Vec<Tensor<2>> =
        shapes.iter().enumerate().map(|(i, s)| seeded([s[0], s[1]], i as u32 + 1, &device).require_grad()).collect();
    let (a, b) = (fused(&inputs), composed(&inputs));
    let r = seeded(a.dims(), 99, &device);
    assert_close(&format!("{name} forward"), &host(a.clone().inner()), &host(b.clone().inner()), tol);
    let (ga, gb) = ((a * r.clone()).sum().backward(), (b * r).sum().backward());
    for (i, x) in inputs.iter().enumerate() {
        let (u, v) = (x.grad(&ga), x.grad(&gb));
        match (u, v) {
            (Some(u), Some(v)) => assert_close(&format!("{name} d input {i}"), &host(u), &host(v), tol),
            (None, None) => {}
            _ => panic!("{name}: input {i} has a gradient on one side only"),
        }
    }
}

#[test]
fn decoder_mlp_op_matches_the_composed_layers() {
    use avatarback::prior::mlp::decoder_mlp;
    // 2500 samples: more than one row block, with a partial last one.
    let (m, c, h, k) = (2500, 16, 64, 33);
    let gains = [0.25, 1.0, 0.125, 0.5];
    let shapes = [vec![m, c], vec![h, c], vec![1, h], vec![k, h], vec![1, k]];
    let fused = |t: &[Tensor<2>]| {
        let v = |i: usize| t[i].clone().reshape([t[i].dims()[1]]);
        decoder_mlp(t[0].clone(), t[1].clone(), v(2), t[3].clone(), v(4), gains)
    };
    let composed = |t: &[Tensor<2>]| {
        let layer = |x: Tensor<2>, w: &Tensor<2>, b: &Tensor<2>, gw: f32, gb: f32| {
            x.matmul(w.clone().mul_scalar(gw).transpose()) + b.clone().mul_scalar(gb)
        };
        let hidden = softplus(layer(t[0].clone(), &t[1], &t[2], gains[0], gains[1]));
        layer(hidden, &t[3], &t[4], gains[2], gains[3])
    };
    // The bias gradients are sums over 2500 samples in another order: 1e-5 of their size.
    fused_matches_composed("decoder MLP", &shapes, fused, composed, 1e-5);
}

#[test]
fn modconv_epilogue_op_matches_the_composed_ops() {
    use avatarback::prior::epilogue::modconv_epilogue;
    use burn::tensor::activation::leaky_relu;
    let (n, c, h, w) = (2, 3, 5, 4);
    for per_sample in [false, true] {
        let nn = if per_sample { n } else { 1 };
        // Inputs as 2-D tensors: x [N·C, H·W], demod [N, C], noise [Nn, H·W], strength [1, 1], bias [1, C].
        let shapes = [vec![n * c, h * w], vec![n, c], vec![nn, h * w], vec![1, 1], vec![1, c]];
        let fused = |t: &[Tensor<2>]| {
            let noise = t[2].clone().detach().reshape([nn, 1, h, w]);
            let y = modconv_epilogue(
                t[0].clone().reshape([n, c, h, w]),
                t[1].clone(),
                noise,
                t[3].clone().reshape([1]),
                t[4].clone().reshape([c]),
            );
            y.reshape([n * c, h * w])
        };
        let composed = |t: &[Tensor<2>]| {
            let x = t[0].clone().reshape([n, c, h, w]) * t[1].clone().reshape([n, c, 1, 1]);
            let x = x + t[2].clone().detach().reshape([nn, 1, h, w]) * t[3].clone().reshape([1, 1, 1, 1]);
            let x = x + t[4].clone().reshape([1, c, 1, 1]);
            leaky_relu(x, 0.2).mul_scalar(std::f32::consts::SQRT_2).reshape([n * c, h * w])
        };
        // The strength gradient is a sum over every element with cancellation: 1e-5 of its size.
        fused_matches_composed(&format!("epilogue (noise per sample: {per_sample})"), &shapes, fused, composed, 1e-5);
    }
}

/// The FIR op (StyleGAN2's `upfirdn2d`, what the CPU layers run for the blur after every ×2 convolution and the
/// skip images' up-sampling) against burn's grouped convolutions, forward and input gradient, with an asymmetric
/// filter (so a flip in the wrong place shows), batch 2, several channels, up = 1 and 2, 3 and 4 taps.
#[test]
fn fir_op_matches_burns_grouped_convolutions_with_gradients() {
    use avatarback::prior::fir::upfirdn;
    let device = Device::flex().autodiff();
    let (n, c) = (2usize, 3usize);
    for taps in [3usize, 4] {
        let filter: Vec<f32> = (0..taps * taps).map(|i| 0.1 + 0.37 * i as f32 - 0.03 * (i * i) as f32).collect();
        let ft = Tensor::<2>::from_data(TensorData::new(filter.clone(), [taps, taps]), &device);
        // The true convolution with the filter is burn's cross-correlation with the flipped filter, one group per channel.
        let depthwise = |f: Tensor<2>| f.mul_scalar(4.0).reshape([1, 1, taps, taps]).repeat_dim(0, c);
        for (h, w) in [(5usize, 6usize), (1, 4), (9, 9)] {
            let x = seeded([n, c, h, w], (taps * 100 + h) as u32, &device).require_grad();
            for pad in [0usize, 1, 2] {
                let ours = upfirdn(x.clone(), &filter, taps, 4.0, 1, [pad, pad]);
                if (h + 2 * pad) < taps || (w + 2 * pad) < taps {
                    continue;
                }
                let theirs = conv2d(
                    x.clone(),
                    depthwise(ft.clone().flip([0, 1])),
                    None,
                    ConvOptions::new([1, 1], [pad, pad], [1, 1], c),
                );
                assert_eq!(ours.dims(), theirs.dims(), "up 1 taps {taps} pad {pad} shape");
                let r = seeded(ours.dims(), 7, &device);
                assert_close("fir up 1 forward", &host(ours.clone()), &host(theirs.clone()), 1e-6);
                let (go, gt) = ((ours * r.clone()).sum().backward(), (theirs * r).sum().backward());
                assert_close("fir up 1 d x", &host(x.grad(&go).unwrap()), &host(x.grad(&gt).unwrap()), 1e-6);
            }
            // Up-sampling: a transposed convolution with stride 2 and padding 1 pads the zero-inserted input by
            // taps − 2 before and taps − 3 after.
            let ours = upfirdn(x.clone(), &filter, taps, 4.0, 2, [taps - 2, taps - 3]);
            let theirs = conv_transpose2d(
                x.clone(),
                depthwise(ft.clone()),
                None,
                ConvTransposeOptions::new([2, 2], [1, 1], [0, 0], [1, 1], c),
            );
            assert_eq!(ours.dims(), theirs.dims(), "up 2 taps {taps} shape");
            let r = seeded(ours.dims(), 8, &device);
            assert_close("fir up 2 forward", &host(ours.clone()), &host(theirs.clone()), 1e-6);
            let (go, gt) = ((ours * r.clone()).sum().backward(), (theirs * r).sum().backward());
            assert_close("fir up 2 d x", &host(x.grad(&go).unwrap()), &host(x.grad(&gt).unwrap()), 1e-6);
        }
    }
}

/// The FIR op's wgpu arm (the host path) gives the CPU's values.
#[test]
fn fir_op_on_wgpu_matches_the_cpu() {
    use avatarback::prior::fir::upfirdn;
    let Some(gpu) = avatarback::device::wgpu_for_tests() else { return };
    let filter: Vec<f32> =
        [1.0f32, 3.0, 3.0, 1.0].iter().flat_map(|a| [1.0f32, 3.0, 3.0, 1.0].map(|b| a * b / 64.0)).collect();
    let run = |device: &Device| {
        let device = device.clone().autodiff();
        let x = seeded([1, 2, 6, 5], 3, &device).require_grad();
        let y = upfirdn(x.clone(), &filter, 4, 4.0, 2, [2, 1]);
        let g = (y.clone() * seeded(y.dims(), 4, &device)).sum().backward();
        (host(y.inner()), host(x.grad(&g).unwrap()))
    };
    let (cy, cg) = run(&Device::flex());
    let (gy, gg) = run(&gpu);
    assert_close("wgpu fir", &gy, &cy, 1e-6);
    assert_close("wgpu fir gradient", &gg, &cg, 1e-6);
}

/// The column product's wgpu arm (the host path) gives the CPU's values and gradients, batch 2.
#[test]
fn column_product_on_wgpu_matches_the_cpu() {
    use avatarback::prior::colprod::column_product;
    let Some(gpu) = avatarback::device::wgpu_for_tests() else { return };
    let run = |device: &Device| {
        let device = device.clone().autodiff();
        let m = seeded([3, 5], 11, &device).require_grad();
        let c = seeded([2, 5, 7], 12, &device).require_grad();
        let y = column_product(m.clone(), c.clone());
        let g = (y.clone() * seeded([2, 3, 7], 13, &device)).sum().backward();
        (host(y.inner()), host(m.grad(&g).unwrap()), host(c.grad(&g).unwrap()))
    };
    let (cy, cm, cc) = run(&Device::flex());
    let (gy, gm, gc) = run(&gpu);
    assert_close("wgpu column product", &gy, &cy, 1e-6);
    assert_close("wgpu column product d matrix", &gm, &cm, 1e-6);
    assert_close("wgpu column product d columns", &gc, &cc, 1e-6);
}

#[test]
fn fused_adam_updates_match_the_f64_formulas_over_three_steps() {
    use avatarback::prior::optim::Adam;
    // More than two parallel blocks of the host kernel, plus an odd tail.
    let n = 70_001;
    let device = Device::flex().autodiff();
    let x0 = host(seeded([n], 41, &device));
    let c = host(seeded([n], 42, &device));
    let c_t = Tensor::<1>::from_data(TensorData::new(c.clone(), [n]), &device);
    let mut w = Tensor::<1>::from_data(TensorData::new(x0.clone(), [n]), &device).require_grad();
    let mut adam = Adam::new();
    let lr = 0.01;
    // loss = Σ c·w + ½ Σ w², so the gradient c + w changes every step.
    let (mut x, mut m, mut v) = (x0.iter().map(|&a| a as f64).collect::<Vec<_>>(), vec![0.0f64; n], vec![0.0f64; n]);
    // The decays as the f32 optimiser holds them (1 − 0.999 in f32 is 0.00099998713).
    let (b1, b2) = (0.9f32 as f64, 0.999f32 as f64);
    let (t1, t2) = ((1.0 - 0.9f32) as f64, (1.0 - 0.999f32) as f64);
    for t in 1..=3 {
        let loss = (w.clone() * c_t.clone()).sum() + (w.clone() * w.clone()).sum().mul_scalar(0.5);
        let grads = loss.backward();
        adam.begin_step();
        w = adam.step_tensor("w", w.clone(), &grads, lr);
        for i in 0..n {
            let g = c[i] as f64 + x[i];
            m[i] = b1 * m[i] + t1 * g;
            v[i] = b2 * v[i] + t2 * g * g;
            let (c1, c2) = ((1.0 - 0.9f32.powi(t)) as f64, (1.0 - 0.999f32.powi(t)) as f64);
            let update = (m[i] / c1) / ((v[i] / c2).sqrt() + 1e-8);
            x[i] -= lr as f64 * update;
        }
    }
    let f32s = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<_>>();
    assert_close("parameter", &host(w), &f32s(&x), 1e-5);
    let state = adam.export();
    let (m_got, v_got) = &state.moments["w"];
    assert_close("first moment", m_got, &f32s(&m), 1e-5);
    assert_close("second moment", v_got, &f32s(&v), 1e-5);
}

/// A merge plan of `rays` rays with `sc` evenly spaced coarse and `sf` scattered fine depths each.
fn ray_plan(
    rays: usize,
    sc: usize,
    sf: usize,
    channels: usize,
    white_back: bool,
) -> avatarback::prior::composite::RayPlan {
    let (mut order, mut depths) = (Vec::new(), Vec::new());
    for ray in 0..rays {
        let coarse = (0..sc).map(|j| 2.25 + 1.05 * j as f32 / (sc - 1) as f32);
        let fine = (0..sf).map(|j| 2.3 + ((ray * 7 + j * 13) % 29) as f32 * 0.034);
        let mut all: Vec<(f32, u32)> = coarse.chain(fine).zip(0u32..).collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0));
        depths.extend(all.iter().map(|p| p.0));
        order.extend(all.iter().map(|p| p.1));
    }
    let range = depths.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &t| (a.min(t), b.max(t)));
    avatarback::prior::composite::RayPlan { rays, coarse: sc, fine: sf, channels, order, depths, range, white_back }
}

#[test]
fn composite_op_matches_the_composed_merge_and_march_with_gradients() {
    use avatarback::prior::composite::{composed, composite_fused};
    // 2 cameras × 37 rays: more than one parallel task of rays, with a partial last one.
    let (n, r, sc, sf, c) = (2, 37, 6, 5, 4);
    let rays = n * r;
    let device = Device::flex().autodiff();
    // Ray 3 is cropped everywhere (density −1000): an empty ray, whose depth is the far end of the range.
    let offset = |s: usize| {
        let v: Vec<f32> = (0..rays * s).map(|i| if i / s == 3 { -1e3 } else { 0.0 }).collect();
        Tensor::<2>::from_data(TensorData::new(v, [rays * s, 1]), &device)
    };
    let (off_c, off_f) = (offset(sc), offset(sf));
    for white_back in [false, true] {
        let plan = ray_plan(rays, sc, sf, c, white_back);
        let split = |t: &[Tensor<2>]| {
            let colors = [t[0].clone().reshape([n, r * sc, c]), t[1].clone().reshape([n, r * sf, c])];
            // Densities from −10 to 10, so some intervals are opaque and some empty.
            let sigma = |x: &Tensor<2>, off: &Tensor<2>, s: usize| {
                (x.clone().mul_scalar(6.0) + off.clone()).reshape([n, r * s, 1])
            };
            (colors, [sigma(&t[2], &off_c, sc), sigma(&t[3], &off_f, sf)])
        };
        let join = |(rgb, depth, opacity): (Tensor<3>, Tensor<3>, Tensor<3>)| {
            Tensor::cat(vec![rgb, depth, opacity], 2).reshape([rays, c + 2])
        };
        let fused = |t: &[Tensor<2>]| {
            let (colors, sigma) = split(t);
            join(composite_fused(colors, sigma, plan.clone(), n))
        };
        let reference = |t: &[Tensor<2>]| {
            let (colors, sigma) = split(t);
            join(composed::composite(colors, sigma, &plan, n))
        };
        let shapes = [vec![rays * sc, c], vec![rays * sf, c], vec![rays * sc, 1], vec![rays * sf, 1]];
        fused_matches_composed(&format!("composite, white_back {white_back}"), &shapes, fused, reference, 2e-5);
    }
}

/// The demodulation op (what the CPU layers run) against the composed burn ops, forward and both gradients, with
/// batch 2, 3 × 3 and 1 × 1 kernels.
#[test]
fn demodulation_op_matches_the_composed_ops() {
    use avatarback::prior::demod::demodulation;
    use avatarback::prior::layers::composed_demodulation;
    for (n, cin, cout, k) in [(2usize, 5usize, 4usize, 3usize), (1, 7, 3, 1)] {
        let shapes = [vec![n, cin], vec![cout, cin * k * k]];
        let fused = |t: &[Tensor<2>]| demodulation(t[0].clone(), t[1].clone().reshape([cout, cin, k, k]));
        let composed = |t: &[Tensor<2>]| composed_demodulation(&t[1].clone().reshape([cout, cin, k, k]), &t[0]);
        fused_matches_composed(&format!("demodulation {n}×{cin}→{cout}, k {k}"), &shapes, fused, composed, 1e-5);
    }
}

/// The overlap-add against a hand-built scatter in f64, and its backward against the hand-built gather (the
/// adjoint): tap (ty, tx) of sample (iy, ix) lands at (iy·s + ty, ix·s + tx).
#[test]
fn overlap_add_is_the_strided_scatter_of_the_taps_and_its_backward_the_gather() {
    use avatarback::prior::overlap_add::overlap_add;
    let device = Device::flex().autodiff();
    for (n, c, h, w, k, s) in [(2usize, 3usize, 4usize, 5usize, 3usize, 2usize), (1, 2, 1, 3, 4, 2), (1, 1, 3, 2, 2, 3)]
    {
        let taps = seeded([n, c, k * k, h * w], (h * 10 + k) as u32, &device).require_grad();
        let (oh, ow) = ((h - 1) * s + k, (w - 1) * s + k);
        let t = host(taps.clone().inner());
        let mut want = vec![0.0f64; n * c * oh * ow];
        for p in 0..n * c {
            for ty in 0..k {
                for tx in 0..k {
                    for iy in 0..h {
                        for ix in 0..w {
                            want[(p * oh + iy * s + ty) * ow + ix * s + tx] +=
                                t[((p * k * k + ty * k + tx) * h + iy) * w + ix] as f64;
                        }
                    }
                }
            }
        }
        let out = overlap_add(taps.clone(), [h, w], k, s);
        assert_eq!(out.dims(), [n, c, oh, ow]);
        let want: Vec<f32> = want.iter().map(|v| *v as f32).collect();
        assert_close("overlap-add forward", &host(out.clone().inner()), &want, 1e-6);
        let r = seeded([n, c, oh, ow], 7, &device);
        let rv = host(r.clone());
        let grads = (out * r).sum().backward();
        let mut gather = vec![0.0f32; n * c * k * k * h * w];
        for p in 0..n * c {
            for ty in 0..k {
                for tx in 0..k {
                    for iy in 0..h {
                        for ix in 0..w {
                            gather[((p * k * k + ty * k + tx) * h + iy) * w + ix] =
                                rv[(p * oh + iy * s + ty) * ow + ix * s + tx];
                        }
                    }
                }
            }
        }
        assert_eq!(host(taps.grad(&grads).unwrap()), gather, "overlap-add backward, k {k} stride {s}");
    }
}

/// The CPU layers' ×2 up-sampling convolution (one matrix product of the weights with the input, then the
/// overlap-add and the FIR) against burn's transposed convolution and the same FIR, forward and the input's and
/// weight's gradients, with batch 2 and several channels.
#[test]
fn up_sampling_convolution_by_taps_matches_burns_transposed_convolution_with_gradients() {
    use avatarback::prior::layers::{conv_up2, conv_up2_chunked};
    let device = Device::flex().autodiff();
    let f = Tensor::<2>::from_floats([[1.0, 3.0, 3.0, 1.0]], &device);
    let filter = f.clone().transpose().matmul(f).div_scalar(64.0);
    for (cin, cout, h, w) in [(5usize, 4usize, 6usize, 7usize), (3, 2, 1, 4)] {
        let x = seeded([2, cin, h, w], 31 + h as u32, &device).require_grad();
        let wt = seeded([cout, cin, 3, 3], 41 + h as u32, &device).require_grad();
        let ours = conv_up2(x.clone(), wt.clone(), &filter);
        let theirs = conv_up2_chunked(x.clone(), wt.clone(), &filter, usize::MAX);
        assert_eq!(ours.dims(), [2, cout, 2 * h, 2 * w]);
        assert_close("up-sampling forward", &host(ours.clone().inner()), &host(theirs.clone().inner()), 1e-6);
        let r = seeded([2, cout, 2 * h, 2 * w], 5, &device);
        let (go, gt) = ((ours * r.clone()).sum().backward(), (theirs * r).sum().backward());
        assert_close("up-sampling d x", &host(x.grad(&go).unwrap()), &host(x.grad(&gt).unwrap()), 1e-6);
        assert_close("up-sampling d weight", &host(wt.grad(&go).unwrap()), &host(wt.grad(&gt).unwrap()), 1e-6);
    }
}
