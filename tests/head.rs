//! Head-model tests: rest pose, jaw locality, LBS against a hand computation, finite-difference gradients, the
//! procedural mesh's topology, and the FLAME conversion round trip on a synthetic pickle.

use std::path::Path;
use std::process::Command;

use avatarback::head::arrays::non_manifold_edges;
use avatarback::head::lbs::POSE_FEATURES;
use avatarback::head::{procedural, vertices_to_host, HeadModel, HeadParams, ModelArrays, Region};
use burn::prelude::*;
use glam::{Mat3, Vec3};

/// A named head parameter: its leaf and how to replace it in a parameter set.
type Field = (&'static str, Tensor<2>, fn(&mut HeadParams, Tensor<2>));

/// Both CPU backends: flex and burn-ndarray (deprecated upstream, still selectable).
#[allow(deprecated)]
fn cpu_devices() -> [Device; 2] {
    [Device::flex(), Device::ndarray()]
}

fn tensor2(rows: usize, cols: usize, data: Vec<f32>, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(data, [rows, cols]), device)
}

fn host(t: Tensor<3>) -> Vec<[f32; 3]> {
    vertices_to_host(t)
}

/// A 6-vertex, 8-face octahedron with hand-picked blend data: vertex k is regressed to joint k (vertex 5 is
/// shared), every vertex has mixed weights, posedirs are non-zero.
fn tiny_model() -> ModelArrays {
    let v_template =
        vec![[0.0, -0.1, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1], [0.08, 0.0, 0.0], [-0.08, 0.0, 0.0], [0.0, 0.0, -0.1]];
    let faces = vec![[2, 3, 1], [2, 1, 4], [2, 0, 3], [2, 4, 0], [5, 1, 3], [5, 4, 1], [5, 3, 0], [5, 0, 4]];
    let v = 6;
    let mut j_regressor = vec![0.0; 5 * v];
    for k in 0..5 {
        j_regressor[k * v + k] = 0.7;
        j_regressor[k * v + 5] = 0.3;
    }
    let weights = vec![
        1.0, 0.0, 0.0, 0.0, 0.0, //
        0.2, 0.8, 0.0, 0.0, 0.0, //
        0.0, 0.3, 0.7, 0.0, 0.0, //
        0.0, 0.4, 0.0, 0.6, 0.0, //
        0.0, 0.1, 0.0, 0.0, 0.9, //
        0.25, 0.25, 0.2, 0.15, 0.15,
    ];
    let seq =
        |n: usize, scale: f32| (0..n).map(|i| scale * ((i * 7919 % 101) as f32 / 101.0 - 0.5)).collect::<Vec<_>>();
    ModelArrays {
        name: "tiny".into(),
        v_template,
        face_regions: vec![Region::Other; faces.len()],
        faces,
        n_shape: 2,
        n_expr: 3,
        shapedirs: seq(2 * v * 3, 0.02),
        exprdirs: seq(3 * v * 3, 0.015),
        posedirs: seq(POSE_FEATURES * v * 3, 0.01),
        j_regressor,
        weights,
    }
}

fn tiny_params(device: &Device) -> HeadParams {
    let v = 6;
    HeadParams {
        shape: tensor2(1, 2, vec![0.5, -1.0], device),
        expr: tensor2(1, 3, vec![0.3, 0.7, -0.4], device),
        rotation: tensor2(1, 3, vec![0.1, -0.2, 0.05], device),
        neck_pose: tensor2(1, 3, vec![0.2, 0.1, -0.1], device),
        jaw_pose: tensor2(1, 3, vec![0.3, 0.02, 0.0], device),
        eyes_pose: tensor2(1, 6, vec![0.05, 0.1, 0.0, -0.05, 0.1, 0.02], device),
        translation: tensor2(1, 3, vec![0.01, -0.02, 0.03], device),
        static_offset: Tensor::from_data(
            TensorData::new((0..v * 3).map(|i| 0.001 * i as f32).collect::<Vec<f32>>(), [1, v, 3]),
            device,
        ),
    }
}

/// Rodrigues by glam (axis-angle → matrix), with FLAME's ε.
fn rot(aa: [f32; 3]) -> Mat3 {
    let v = Vec3::from(aa);
    let angle = (v + Vec3::splat(1e-8)).length();
    Mat3::from_axis_angle(v / angle, angle)
}

/// docs/avatar.md §1.2 written out with glam, one vertex at a time.
fn hand_lbs(
    a: &ModelArrays,
    shape: &[f32],
    expr: &[f32],
    pose: [[f32; 3]; 5],
    offset: &[f32],
    trans: [f32; 3],
) -> Vec<Vec3> {
    let v = a.num_vertices();
    let shaped: Vec<Vec3> = (0..v)
        .map(|i| {
            let mut p = Vec3::from(a.v_template[i]);
            for c in 0..3 {
                let mut d = offset[i * 3 + c];
                for (k, b) in shape.iter().enumerate() {
                    d += b * a.shapedirs[k * v * 3 + i * 3 + c];
                }
                for (k, e) in expr.iter().enumerate() {
                    d += e * a.exprdirs[k * v * 3 + i * 3 + c];
                }
                p[c] += d;
            }
            p
        })
        .collect();
    let joints: Vec<Vec3> = (0..5).map(|k| (0..v).map(|i| shaped[i] * a.j_regressor[k * v + i]).sum()).collect();
    let rots: Vec<Mat3> = pose.iter().map(|p| rot(*p)).collect();
    let mut feature = Vec::new();
    for r in &rots[1..] {
        let m = *r - Mat3::IDENTITY;
        for row in 0..3 {
            for col in 0..3 {
                feature.push(m.col(col)[row]);
            }
        }
    }
    let parents = [usize::MAX, 0, 1, 1, 1];
    let mut g_r = [Mat3::IDENTITY; 5];
    let mut g_t = [Vec3::ZERO; 5];
    for k in 0..5 {
        if k == 0 {
            g_r[0] = rots[0];
            g_t[0] = joints[0];
        } else {
            let p = parents[k];
            g_r[k] = g_r[p] * rots[k];
            g_t[k] = g_r[p] * (joints[k] - joints[p]) + g_t[p];
        }
    }
    (0..v)
        .map(|i| {
            let mut posed = shaped[i];
            for c in 0..3 {
                posed[c] += (0..POSE_FEATURES).map(|f| feature[f] * a.posedirs[f * v * 3 + i * 3 + c]).sum::<f32>();
            }
            let mut out = Vec3::ZERO;
            for k in 0..5 {
                let w = a.weights[i * 5 + k];
                out += w * (g_r[k] * posed + g_t[k] - g_r[k] * joints[k]);
            }
            out + Vec3::from(trans)
        })
        .collect()
}

#[test]
fn identity_pose_returns_the_shaped_template() {
    for device in cpu_devices() {
        identity_pose_returns_the_shaped_template_on(&device);
    }
}

fn identity_pose_returns_the_shaped_template_on(device: &Device) {
    let model = HeadModel::procedural(device);
    let a = model.arrays();
    let v = model.num_vertices();
    let mut params = model.zero_params(1);
    let beta: Vec<f32> = (0..model.n_shape()).map(|k| 0.4 - 0.1 * k as f32).collect();
    let psi: Vec<f32> = (0..model.n_expr()).map(|k| 0.2 + 0.05 * k as f32).collect();
    let offset: Vec<f32> = (0..v * 3).map(|i| 1e-4 * ((i % 7) as f32 - 3.0)).collect();
    params.shape = tensor2(1, beta.len(), beta.clone(), device);
    params.expr = tensor2(1, psi.len(), psi.clone(), device);
    params.static_offset = Tensor::from_data(TensorData::new(offset.clone(), [1, v, 3]), device);
    let got = host(model.forward(&params));
    let zero = [[0.0; 3]; 5];
    let want = hand_lbs(a, &beta, &psi, zero, &offset, [0.0; 3]);
    let err = got.iter().zip(&want).map(|(g, w)| (Vec3::from(*g) - *w).length()).fold(0.0, f32::max);
    assert!(err < 2e-6, "max error {err}");
    // And with no coefficients at all the template comes back.
    let rest = host(model.forward(&model.zero_params(1)));
    let err =
        rest.iter().zip(&a.v_template).map(|(g, w)| (Vec3::from(*g) - Vec3::from(*w)).length()).fold(0.0, f32::max);
    assert!(err < 1e-6, "max error {err}");
}

#[test]
fn a_jaw_rotation_moves_only_jaw_weighted_vertices() {
    for device in cpu_devices() {
        a_jaw_rotation_moves_only_jaw_weighted_vertices_on(&device);
    }
}

fn a_jaw_rotation_moves_only_jaw_weighted_vertices_on(device: &Device) {
    let model = HeadModel::procedural(device);
    let a = model.arrays();
    let mut params = model.zero_params(1);
    params.jaw_pose = tensor2(1, 3, vec![0.3, 0.0, 0.0], device);
    let posed = host(model.forward(&params));
    let (mut moved_jaw, mut still) = (0, 0);
    for (i, p) in posed.iter().enumerate() {
        let w_jaw = a.weights[i * 5 + 2];
        let d = (Vec3::from(*p) - Vec3::from(a.v_template[i])).length();
        if w_jaw == 0.0 {
            assert!(d < 1e-6, "vertex {i} without jaw weight moved {d}");
            still += 1;
        } else if w_jaw > 0.9 {
            assert!(d > 1e-3, "jaw vertex {i} moved only {d}");
            moved_jaw += 1;
        }
    }
    assert!(moved_jaw > 100 && still > 1000, "{moved_jaw} jaw vertices, {still} fixed");
    // A positive jaw pitch opens the mouth: the jaw-weighted vertices move down, on average by about
    // (their distance to the jaw joint) · sin(0.3), and the mouth band's vertices separate vertically.
    let drop: f32 =
        (0..posed.len()).filter(|&i| a.weights[i * 5 + 2] > 0.9).map(|i| posed[i][1] - a.v_template[i][1]).sum::<f32>()
            / moved_jaw as f32;
    assert!(drop < -5e-3, "the jaw did not open downwards: mean Δy {drop}");
    let band = model.arrays().faces_in(Region::MouthInterior);
    assert!(!band.is_empty());
    let height = |v: &[[f32; 3]]| {
        let ys = band.iter().flat_map(|&f| a.faces[f]).map(|i| v[i as usize][1]);
        let (lo, hi) = ys.fold((f32::MAX, f32::MIN), |(lo, hi), y| (lo.min(y), hi.max(y)));
        hi - lo
    };
    assert!(height(&posed) > height(&a.v_template) + 2e-3, "the mouth band did not open");
}

#[test]
fn lbs_of_a_small_hand_built_model_equals_a_hand_computation() {
    for device in cpu_devices() {
        lbs_of_a_small_hand_built_model_equals_a_hand_computation_on(&device);
    }
}

fn lbs_of_a_small_hand_built_model_equals_a_hand_computation_on(device: &Device) {
    let a = tiny_model();
    let model = HeadModel::from_arrays(a.clone(), device).unwrap();
    let got = host(model.forward(&tiny_params(device)));
    let offset: Vec<f32> = (0..18).map(|i| 0.001 * i as f32).collect();
    let pose = [[0.1, -0.2, 0.05], [0.2, 0.1, -0.1], [0.3, 0.02, 0.0], [0.05, 0.1, 0.0], [-0.05, 0.1, 0.02]];
    let want = hand_lbs(&a, &[0.5, -1.0], &[0.3, 0.7, -0.4], pose, &offset, [0.01, -0.02, 0.03]);
    for (g, w) in got.iter().zip(&want) {
        assert!((Vec3::from(*g) - *w).length() < 1e-6, "{g:?} vs {w}");
    }
    // Batched evaluation agrees with single evaluation.
    let p = tiny_params(device);
    let batch =
        HeadParams { rotation: Tensor::cat(vec![p.rotation.clone(), p.rotation.clone() * 0.0], 0), ..p.clone() };
    let out = model.forward(&batch);
    assert_eq!(out.dims(), [2, 6, 3]);
    let first = host(out.slice(s![0..1, .., ..]));
    assert!(first.iter().zip(&got).all(|(a, b)| (Vec3::from(*a) - Vec3::from(*b)).length() < 1e-6));
}

#[test]
fn gradients_match_finite_differences_for_every_parameter() {
    for device in cpu_devices() {
        gradients_match_finite_differences_for_every_parameter_on(&device);
    }
}

fn gradients_match_finite_differences_for_every_parameter_on(device: &Device) {
    let a = tiny_model();
    let model = HeadModel::from_arrays(a, device).unwrap();
    let weights: Vec<f32> = (0..18).map(|i| ((i * 37 % 11) as f32 - 5.0) / 5.0).collect();
    let r = Tensor::<3>::from_data(TensorData::new(weights, [1, 6, 3]), device);
    let loss = |p: &HeadParams| (model.forward(p) * r.clone()).sum();

    let base = tiny_params(device);
    let leaf = base.clone().require_grad();
    let grads = loss(&leaf).backward();
    let fields: [Field; 7] = [
        ("shape", leaf.shape.clone(), |p, t| p.shape = t),
        ("expr", leaf.expr.clone(), |p, t| p.expr = t),
        ("rotation", leaf.rotation.clone(), |p, t| p.rotation = t),
        ("neck_pose", leaf.neck_pose.clone(), |p, t| p.neck_pose = t),
        ("jaw_pose", leaf.jaw_pose.clone(), |p, t| p.jaw_pose = t),
        ("eyes_pose", leaf.eyes_pose.clone(), |p, t| p.eyes_pose = t),
        ("translation", leaf.translation.clone(), |p, t| p.translation = t),
    ];
    let eval = |p: &HeadParams| -> f64 { loss(p).into_scalar::<f32>() as f64 };
    let eps = 1e-3f32;
    for (name, tensor, set) in fields {
        let g: Vec<f32> =
            tensor.grad(&grads).unwrap_or_else(|| panic!("no gradient for {name}")).into_data().try_into_vec().unwrap();
        let value: Vec<f32> = tensor.clone().inner().into_data().try_into_vec().unwrap();
        for k in 0..value.len() {
            let bump = |delta: f32| {
                let mut v = value.clone();
                v[k] += delta;
                let mut p = base.clone();
                set(&mut p, tensor2(1, v.len(), v, device));
                eval(&p)
            };
            let fd = (bump(eps) - bump(-eps)) / (2.0 * eps as f64);
            let tol = 2e-3 + 2e-2 * fd.abs();
            assert!((fd - g[k] as f64).abs() < tol, "{name}[{k}]: autodiff {} vs finite difference {fd}", g[k]);
        }
    }
    let g_off = leaf.static_offset.grad(&grads).expect("no gradient for static_offset");
    assert_eq!(g_off.dims(), [1, 6, 3]);
}

#[test]
fn the_procedural_mesh_is_a_closed_manifold_in_the_triangle_range() {
    let a = procedural::build();
    assert_eq!(non_manifold_edges(&a.faces), 0, "every edge must be shared by exactly two faces");
    assert!((5_000..=15_000).contains(&a.num_faces()), "{} triangles", a.num_faces());
    assert!(a.validate().is_ok());
    for k in 0..a.num_vertices() {
        let s: f32 = a.weights[k * 5..k * 5 + 5].iter().sum();
        assert!((s - 1.0).abs() < 1e-5, "weights of vertex {k} sum to {s}");
    }
    for j in 0..5 {
        let s: f32 = a.j_regressor[j * a.num_vertices()..(j + 1) * a.num_vertices()].iter().sum();
        assert!((s - 1.0).abs() < 1e-4, "regressor row {j} sums to {s}");
    }
    // Deterministic.
    assert_eq!(procedural::generate().arrays, a);
}

fn python_with_numpy() -> Option<&'static str> {
    let ok = Command::new("python3").args(["-c", "import numpy"]).output().map(|o| o.status.success()).unwrap_or(false);
    ok.then_some("python3")
}

/// A synthetic FLAME-like pickle that references chumpy and scipy.sparse (stand-ins installed on the fly when the
/// real packages are missing), written with protocol 2 like the original FLAME files.
const MAKE_PICKLE: &str = r#"
import pickle, sys, types, json
import numpy as np
out, rings_path = sys.argv[1], sys.argv[2]
rng = np.random.default_rng(0)
V, F, K = 40, 60, 7
class Ch(object):
    def __init__(self, x): self.x = x
Ch.__module__ = 'chumpy.ch'
mod = types.ModuleType('chumpy.ch'); mod.Ch = Ch
sys.modules['chumpy'] = types.ModuleType('chumpy'); sys.modules['chumpy.ch'] = mod
try:
    import scipy.sparse as sp
    def sparse(a): return sp.csc_matrix(a)
except ImportError:
    class csc_matrix(object):
        def __init__(self, a):
            a = np.asarray(a); self._shape = a.shape
            cols = [np.nonzero(a[:, j])[0] for j in range(a.shape[1])]
            self.indices = np.concatenate(cols).astype(np.int32)
            self.indptr = np.cumsum([0] + [len(c) for c in cols]).astype(np.int32)
            self.data = np.concatenate([a[c, j] for j, c in enumerate(cols)])
    csc_matrix.__module__ = 'scipy.sparse._csc'
    m = types.ModuleType('scipy.sparse._csc'); m.csc_matrix = csc_matrix
    sys.modules['scipy'] = types.ModuleType('scipy'); sys.modules['scipy.sparse'] = types.ModuleType('scipy.sparse')
    sys.modules['scipy.sparse._csc'] = m
    def sparse(a): return csc_matrix(a)
jreg = np.zeros((5, V)); 
for k in range(5): jreg[k, rng.choice(V, 4, replace=False)] = 0.25
w = rng.random((V, 5)); w /= w.sum(1, keepdims=True)
model = {
    'v_template': rng.normal(size=(V, 3)) * 0.05,
    'f': rng.integers(0, V, size=(F, 3)).astype(np.uint32),
    'shapedirs': Ch(rng.normal(size=(V, 3, K)) * 0.01),
    'posedirs': rng.normal(size=(V, 3, 36)) * 0.001,
    'J_regressor': sparse(jreg),
    'weights': Ch(w),
    'kintree_table': np.array([[4294967295, 0, 1, 1, 1], [0, 1, 2, 3, 4]], dtype=np.int64),
    'bs_style': 'lbs', 'bs_type': 'lrotmin',
}
with open(out, 'wb') as f: pickle.dump(model, f, protocol=2)
np.savez(out + '.expected.npz', v_template=model['v_template'], f=model['f'].astype(np.int64),
         shapedirs=model['shapedirs'].x, posedirs=model['posedirs'], J_regressor=jreg, weights=w)
json.dump({'upper': list(range(0, 15)), 'lower': list(range(20, 35))}, open(rings_path, 'w'))
"#;

#[test]
fn flame_conversion_round_trips_on_a_synthetic_pickle() {
    let Some(python) = python_with_numpy() else {
        eprintln!("skipping: python3 with numpy is not available (pip install numpy)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let pkl = dir.path().join("synthetic_flame.pkl");
    let rings = dir.path().join("rings.json");
    let run = |args: &[&str]| {
        let out = Command::new(python).args(args).output().expect("python3 runs");
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    run(&["-c", MAKE_PICKLE, pkl.to_str().unwrap(), rings.to_str().unwrap()]);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/convert_flame.py");
    let plain = dir.path().join("flame.safetensors");
    let teeth = dir.path().join("flame_teeth.safetensors");
    let python_env_without_chumpy = |dst: &Path, extra: &[&str]| {
        let mut args = vec![script.to_str().unwrap(), pkl.to_str().unwrap(), dst.to_str().unwrap(), "--n-shape", "4"];
        args.extend_from_slice(extra);
        run(&args);
    };
    python_env_without_chumpy(&plain, &[]);
    python_env_without_chumpy(&teeth, &["--lip-rings", rings.to_str().unwrap()]);

    let expected = avatarback::data::npy::read_npz(&dir.path().join("synthetic_flame.pkl.expected.npz")).unwrap();
    let device = Device::flex();
    let model = HeadModel::load_flame(&plain, &device).unwrap();
    let a = model.arrays();
    assert_eq!((a.num_vertices(), a.num_faces(), a.n_shape, a.n_expr), (40, 60, 4, 3));
    let close = |x: &[f32], y: &[f32]| x.len() == y.len() && x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-6);
    let flat: Vec<f32> = a.v_template.iter().flatten().copied().collect();
    assert!(close(&flat, &expected["v_template"].to_f32()));
    let faces: Vec<i64> = a.faces.iter().flatten().map(|&i| i as i64).collect();
    assert_eq!(faces, expected["f"].to_i64());
    assert!(close(&a.j_regressor, &expected["J_regressor"].to_f32()));
    assert!(close(&a.weights, &expected["weights"].to_f32()));
    // shapedirs [V,3,K] → component-major shape/expr parts.
    let sd = expected["shapedirs"].to_f32();
    let (v, k) = (40, 7);
    for comp in 0..k {
        for i in 0..v * 3 {
            let want = sd[i * k + comp];
            let got = if comp < 4 { a.shapedirs[comp * v * 3 + i] } else { a.exprdirs[(comp - 4) * v * 3 + i] };
            assert!((got - want).abs() < 1e-6);
        }
    }
    let pd = expected["posedirs"].to_f32();
    for f in 0..36 {
        for i in 0..v * 3 {
            assert!((a.posedirs[f * v * 3 + i] - pd[i * 36 + f]).abs() < 1e-6);
        }
    }
    // With the lip rings the teeth are added: +120 vertices, +168 faces, skinned to neck/jaw.
    let with_teeth = HeadModel::load_flame(&teeth, &device).unwrap();
    let t = with_teeth.arrays();
    assert_eq!((t.num_vertices(), t.num_faces()), (40 + 120, 60 + 168));
    assert_eq!(t.face_regions.iter().filter(|r| **r == Region::Teeth).count(), 168);
    assert_eq!(t.weights[40 * 5 + 1], 1.0); // upper root → neck
    assert_eq!(t.weights[(40 + 15) * 5 + 2], 1.0); // lower root → jaw
    let posed = with_teeth.forward(&with_teeth.zero_params(1));
    assert_eq!(posed.dims(), [1, 160, 3]);
}

#[test]
fn a_broken_flame_file_names_the_file_and_the_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let device = Device::flex();
    let garbage = dir.path().join("not_flame.safetensors");
    std::fs::write(&garbage, b"hello").unwrap();
    let err = HeadModel::load_flame(&garbage, &device).unwrap_err();
    assert!(format!("{err:#}").contains("not_flame.safetensors"), "{err:#}");
    assert_eq!(avatarback::error::exit_code(&err), 2);
    // A valid safetensors file without `weights`.
    let data = vec![0u8; 4 * 3];
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1, 3], &data).unwrap();
    let bytes = safetensors::serialize([("v_template", view)], None).unwrap();
    let partial = dir.path().join("partial.safetensors");
    std::fs::write(&partial, bytes).unwrap();
    let msg = format!("{:#}", HeadModel::load_flame(&partial, &device).unwrap_err());
    assert!(msg.contains("partial.safetensors") && msg.contains("`f`"), "{msg}");
}
