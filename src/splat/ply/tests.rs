//! Round trips, the ascii reader and the error messages of defective files.

use super::*;

fn sample(n: usize, degree: u32, binding: bool) -> GaussianCloud {
    let k = ((degree + 1) * (degree + 1)) as usize;
    let f = |i: usize| ((i as f32) * 0.37).sin();
    GaussianCloud {
        means: (0..n * 3).map(f).collect(),
        quats: (0..n * 4).map(|i| f(i + 7)).collect(),
        log_scales: (0..n * 3).map(|i| f(i + 3) - 4.0).collect(),
        opacities: (0..n).map(|i| f(i + 11)).collect(),
        sh: (0..n * k * 3).map(|i| f(i + 13) * 0.1).collect(),
        sh_degree: degree,
        binding: binding.then(|| (0..n as i32).map(|i| i * 3).collect()),
    }
}

#[test]
fn binary_round_trip_is_bit_exact() {
    let dir = tempfile::tempdir().unwrap();
    for (degree, binding) in [(0, false), (1, true), (3, false), (3, true)] {
        let cloud = sample(17, degree, binding);
        let path = dir.path().join(format!("c{degree}{binding}.ply"));
        write_ply(&path, &cloud).unwrap();
        let back = read_ply(&path).unwrap();
        assert_eq!(back, cloud);
    }
}

#[test]
fn ascii_ply_reads_with_channel_major_rest() {
    let dir = tempfile::tempdir().unwrap();
    let names = property_names(1, false);
    let mut text = String::from("ply\nformat ascii 1.0\nelement vertex 1\n");
    for n in &names {
        text.push_str(&format!("property float {n}\n"));
    }
    text.push_str("end_header\n");
    let vals: Vec<String> = (0..names.len()).map(|i| i.to_string()).collect();
    text.push_str(&vals.join(" "));
    text.push('\n');
    let path = dir.path().join("a.ply");
    std::fs::write(&path, text).unwrap();
    let c = read_ply(&path).unwrap();
    assert_eq!(c.sh_degree, 1);
    // f_dc at 6,7,8; f_rest_0..8 at 9..17: red bases 1..3 = 9,10,11; green 12,13,14; blue 15,16,17.
    assert_eq!(c.sh, vec![6.0, 7.0, 8.0, 9.0, 12.0, 15.0, 10.0, 13.0, 16.0, 11.0, 14.0, 17.0]);
    assert_eq!(c.quats, vec![22.0, 23.0, 24.0, 25.0]);
}

#[test]
fn defects_are_reported_with_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.ply");
    write_ply(&path, &sample(4, 3, false)).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let truncated = dir.path().join("truncated.ply");
    std::fs::write(&truncated, &bytes[..bytes.len() - 10]).unwrap();
    let e = read_ply(&truncated).unwrap_err().to_string();
    assert!(e.contains("truncated.ply") && e.contains("truncated body"), "{e}");

    let header_end = bytes.windows(10).position(|w| w == b"end_header").unwrap();
    let text = String::from_utf8_lossy(&bytes[..header_end]).to_string();
    assert!(text.contains("property float opacity"));
    let renamed = dir.path().join("renamed.ply");
    let mut changed = bytes.clone();
    let at = bytes.windows(14).position(|w| w == b"float opacity\n").unwrap();
    changed[at + 6..at + 13].copy_from_slice(b"opacitx");
    std::fs::write(&renamed, &changed).unwrap();
    let e = read_ply(&renamed).unwrap_err().to_string();
    assert!(e.contains("missing property `opacity`"), "{e}");

    let mut nan = sample(2, 0, false);
    nan.means[4] = f32::NAN;
    let nan_path = dir.path().join("nan.ply");
    write_ply(&nan_path, &nan).unwrap();
    let e = read_ply(&nan_path).unwrap_err().to_string();
    assert!(e.contains("non-finite") && e.contains("`y`") && e.contains("vertex 1"), "{e}");

    let e = read_ply(&dir.path().join("missing.ply")).unwrap_err().to_string();
    assert!(e.contains("missing.ply") && e.contains("cannot open"), "{e}");
}

#[test]
fn two_scale_ascii_ply_reads_as_surfel_columns() {
    let dir = tempfile::tempdir().unwrap();
    let names = header::splat_property_names(0, 2, true);
    let mut text = String::from("ply\nformat ascii 1.0\nelement vertex 1\n");
    for n in &names {
        text.push_str(&format!("property float {n}\n"));
    }
    text.push_str("end_header\n");
    let vals: Vec<String> = (0..names.len()).map(|i| i.to_string()).collect();
    text.push_str(&vals.join(" "));
    text.push('\n');
    let path = dir.path().join("surfel.ply");
    std::fs::write(&path, text).unwrap();
    assert_eq!(ply_scale_count(&path).unwrap(), 2);
    // x y z (0..2), normals (3..5), f_dc (6..8), opacity 9, scale_0/1 10, 11, rot 12..15, binding 16.
    let c = read_splats(&path, 2).unwrap();
    assert_eq!((c.opacities, c.log_scales, c.quats), (vec![9.0], vec![10.0, 11.0], vec![12.0, 13.0, 14.0, 15.0]));
    assert_eq!(c.binding, Some(vec![16]));
    let e = read_ply(&path).unwrap_err().to_string();
    assert!(e.contains("surfel.ply") && e.contains("2 scale_* properties, expected 3 (3D Gaussians)"), "{e}");
}
