//! INRIA 3DGS PLY files: reading (binary little/big endian and ascii) and writing (binary little endian).
//!
//! One `vertex` element with float properties in the order 3DGS and GaussianAvatars write them: `x y z`,
//! `nx ny nz` (zeros), `f_dc_0..2`, `f_rest_*` (channel-major: index = channel·(K−1) + k−1), `opacity` (logit),
//! `scale_0..2` (log), `rot_0..3` (w x y z, unnormalised) and, for GaussianAvatars, `binding_0` (face index). The SH
//! degree follows from the number of `f_rest_*` properties. Values are checked to be finite, and every defect of a
//! file (missing property, truncated body, bad header) is reported with the file name.

use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use anyhow::Result;
use burn::prelude::*;

use super::Gaussians;
use crate::error::input_error;

/// Gaussians in host memory, in the stored parametrisation (what a PLY holds).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GaussianCloud {
    /// N·3 positions.
    pub means: Vec<f32>,
    /// N·4 quaternions w, x, y, z.
    pub quats: Vec<f32>,
    /// N·3 log scales.
    pub log_scales: Vec<f32>,
    /// N logit opacities.
    pub opacities: Vec<f32>,
    /// N·K·3 SH coefficients, coefficient-major.
    pub sh: Vec<f32>,
    /// SH degree (K = (degree+1)²).
    pub sh_degree: u32,
    /// GaussianAvatars face binding, if present.
    pub binding: Option<Vec<i32>>,
}

impl GaussianCloud {
    /// Number of Gaussians.
    pub fn len(&self) -> usize {
        self.opacities.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.opacities.is_empty()
    }

    /// SH coefficients per channel.
    pub fn sh_coeffs(&self) -> usize {
        ((self.sh_degree + 1) * (self.sh_degree + 1)) as usize
    }

    /// Uploads to `device` as renderer tensors.
    pub fn to_gaussians(&self, device: &Device) -> Gaussians {
        let n = self.len();
        let k = self.sh_coeffs();
        Gaussians {
            means: Tensor::from_data(TensorData::new(self.means.clone(), [n, 3]), device),
            quats: Tensor::from_data(TensorData::new(self.quats.clone(), [n, 4]), device),
            log_scales: Tensor::from_data(TensorData::new(self.log_scales.clone(), [n, 3]), device),
            logit_opacities: Tensor::from_data(TensorData::new(self.opacities.clone(), [n]), device),
            sh: Tensor::from_data(TensorData::new(self.sh.clone(), [n, k, 3]), device),
        }
    }

    /// Downloads renderer tensors.
    pub fn from_gaussians(g: &Gaussians) -> Self {
        let read = |t: Tensor<2>| t.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 tensor");
        let k = g.sh.dims()[1];
        let degree = (k as f32).sqrt().round() as u32 - 1;
        Self {
            means: read(g.means.clone()),
            quats: read(g.quats.clone()),
            log_scales: read(g.log_scales.clone()),
            opacities: g
                .logit_opacities
                .clone()
                .into_data()
                .convert::<f32>()
                .try_into_vec::<f32>()
                .expect("f32 tensor"),
            sh: read(g.sh.clone().flatten(1, 2)),
            sh_degree: degree,
            binding: None,
        }
    }

    /// Checks that all arrays agree with `len()`.
    fn check_lengths(&self) -> Result<(), String> {
        let n = self.len();
        let k = self.sh_coeffs();
        let checks = [
            ("means", self.means.len(), n * 3),
            ("quats", self.quats.len(), n * 4),
            ("log_scales", self.log_scales.len(), n * 3),
            ("sh", self.sh.len(), n * k * 3),
        ];
        for (name, got, want) in checks {
            if got != want {
                return Err(format!("{name} has {got} values, expected {want}"));
            }
        }
        if let Some(b) = &self.binding {
            if b.len() != n {
                return Err(format!("binding has {} values, expected {n}", b.len()));
            }
        }
        Ok(())
    }
}

/// The property names of a PLY for SH degree `degree`, with or without a binding, in file order.
pub fn property_names(degree: u32, binding: bool) -> Vec<String> {
    let k = ((degree + 1) * (degree + 1)) as usize;
    let mut names: Vec<String> =
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"].map(String::from).into();
    names.extend((0..3 * (k - 1)).map(|i| format!("f_rest_{i}")));
    names.push("opacity".into());
    names.extend((0..3).map(|i| format!("scale_{i}")));
    names.extend((0..4).map(|i| format!("rot_{i}")));
    if binding {
        names.push("binding_0".into());
    }
    names
}

/// Writes a binary little-endian PLY. The file is written to a temporary name and renamed, so a crash never
/// leaves a half-written file under `path`.
pub fn write_ply(path: &Path, cloud: &GaussianCloud) -> Result<()> {
    cloud.check_lengths().map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    let names = property_names(cloud.sh_degree, cloud.binding.is_some());
    let mut header = format!("ply\nformat binary_little_endian 1.0\nelement vertex {}\n", cloud.len());
    for name in &names {
        header.push_str(&format!("property float {name}\n"));
    }
    header.push_str("end_header\n");
    let k = cloud.sh_coeffs();
    let mut body = Vec::with_capacity(cloud.len() * names.len() * 4);
    for i in 0..cloud.len() {
        let mut row: Vec<f32> = Vec::with_capacity(names.len());
        row.extend_from_slice(&cloud.means[3 * i..3 * i + 3]);
        row.extend_from_slice(&[0.0; 3]);
        let sh = &cloud.sh[i * k * 3..(i + 1) * k * 3];
        row.extend_from_slice(&sh[0..3]);
        for ch in 0..3 {
            for coeff in 1..k {
                row.push(sh[coeff * 3 + ch]);
            }
        }
        row.push(cloud.opacities[i]);
        row.extend_from_slice(&cloud.log_scales[3 * i..3 * i + 3]);
        row.extend_from_slice(&cloud.quats[4 * i..4 * i + 4]);
        if let Some(b) = &cloud.binding {
            row.push(b[i] as f32);
        }
        for v in row {
            body.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut bytes = header.into_bytes();
    bytes.extend_from_slice(&body);
    crate::files::write_atomically(path, &bytes)
}

/// Storage format of the body.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    BinaryLe,
    BinaryBe,
}

/// A scalar property type.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn decode(self, b: &[u8], le: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let arr: [u8; $n] = b[..$n].try_into().unwrap();
                (if le { <$t>::from_le_bytes(arr) } else { <$t>::from_be_bytes(arr) }) as f64
            }};
        }
        match self {
            Self::I8 => b[0] as i8 as f64,
            Self::U8 => b[0] as f64,
            Self::I16 => get!(i16, 2),
            Self::U16 => get!(u16, 2),
            Self::I32 => get!(i32, 4),
            Self::U32 => get!(u32, 4),
            Self::F32 => get!(f32, 4),
            Self::F64 => get!(f64, 8),
        }
    }
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<(String, Scalar)>,
}

struct Header {
    format: Format,
    elements: Vec<Element>,
}

fn parse_header(path: &Path, reader: &mut impl BufRead) -> Result<Header> {
    let bad = |msg: String| input_error(path, msg);
    let mut line = String::new();
    let mut next_line = |reader: &mut dyn BufRead| -> Result<String> {
        line.clear();
        let n = reader.read_line(&mut line).map_err(|e| input_error(path, format!("cannot read header: {e}")))?;
        if n == 0 {
            return Err(input_error(path, "the PLY header ends before `end_header`"));
        }
        Ok(line.trim_end_matches(['\n', '\r']).to_string())
    };
    if next_line(reader)? != "ply" {
        return Err(bad("not a PLY file (the first line is not `ply`)".into()));
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let l = next_line(reader)?;
        let words: Vec<&str> = l.split_whitespace().collect();
        match words.as_slice() {
            ["end_header"] => break,
            ["format", f, _] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::BinaryLe,
                    "binary_big_endian" => Format::BinaryBe,
                    other => return Err(bad(format!("unknown PLY format `{other}`"))),
                })
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count = count.parse().map_err(|_| bad(format!("bad element count `{count}`")))?;
                elements.push(Element { name: name.to_string(), count, props: Vec::new() });
            }
            ["property", "list", ..] => {
                let el = elements.last().map(|e| e.name.clone()).unwrap_or_default();
                if el == "vertex" {
                    return Err(bad("list properties in the vertex element are not supported".into()));
                }
                return Err(bad(format!("element `{el}` has list properties; only the vertex element is supported")));
            }
            ["property", ty, name] => {
                let ty = Scalar::parse(ty).ok_or_else(|| bad(format!("unknown property type `{ty}` for `{name}`")))?;
                let el = elements.last_mut().ok_or_else(|| bad("a property precedes any element".into()))?;
                el.props.push((name.to_string(), ty));
            }
            _ => return Err(bad(format!("unrecognised header line `{l}`"))),
        }
    }
    let format = format.ok_or_else(|| bad("the header has no `format` line".into()))?;
    Ok(Header { format, elements })
}

/// Reads every value of the vertex element (row-major, as f64), skipping elements before it.
fn read_vertex_values(path: &Path, header: &Header, reader: &mut impl BufRead) -> Result<(usize, Vec<f64>)> {
    let vi = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| input_error(path, "the PLY has no `vertex` element"))?;
    let vertex = &header.elements[vi];
    let stride = vertex.props.len();
    let mut values = Vec::with_capacity(vertex.count * stride);
    match header.format {
        Format::Ascii => {
            let mut text = String::new();
            reader.read_to_string(&mut text).map_err(|e| input_error(path, format!("cannot read body: {e}")))?;
            let mut lines = text.lines().filter(|l| !l.trim().is_empty());
            for el in &header.elements[..vi] {
                for _ in 0..el.count {
                    lines.next();
                }
            }
            for row in 0..vertex.count {
                let line = lines
                    .next()
                    .ok_or_else(|| input_error(path, format!("truncated body: {row} of {} vertices", vertex.count)))?;
                let nums: Vec<&str> = line.split_whitespace().collect();
                if nums.len() != stride {
                    return Err(input_error(
                        path,
                        format!("vertex {row} has {} values, expected {stride}", nums.len()),
                    ));
                }
                for s in nums {
                    values.push(
                        s.parse::<f64>().map_err(|_| input_error(path, format!("vertex {row}: bad number `{s}`")))?,
                    );
                }
            }
        }
        Format::BinaryLe | Format::BinaryBe => {
            let le = header.format == Format::BinaryLe;
            let mut skip = 0usize;
            for el in &header.elements[..vi] {
                skip += el.count * el.props.iter().map(|p| p.1.size()).sum::<usize>();
            }
            let row_bytes: usize = vertex.props.iter().map(|p| p.1.size()).sum();
            let want = skip + vertex.count * row_bytes;
            let mut body = Vec::with_capacity(want);
            reader
                .take(want as u64)
                .read_to_end(&mut body)
                .map_err(|e| input_error(path, format!("cannot read body: {e}")))?;
            if body.len() < want {
                return Err(input_error(
                    path,
                    format!("truncated body: {} bytes for {} vertices, expected {want}", body.len(), vertex.count),
                ));
            }
            let mut pos = skip;
            for _ in 0..vertex.count {
                for (_, ty) in &vertex.props {
                    values.push(ty.decode(&body[pos..], le));
                    pos += ty.size();
                }
            }
        }
    }
    Ok((vertex.count, values))
}

/// Reads a 3DGS / GaussianAvatars PLY.
pub fn read_ply(path: &Path) -> Result<GaussianCloud> {
    let file = std::fs::File::open(path).map_err(|e| input_error(path, format!("cannot open: {e}")))?;
    let mut reader = BufReader::new(file);
    let header = parse_header(path, &mut reader)?;
    let (n, values) = read_vertex_values(path, &header, &mut reader)?;
    let vertex = header.elements.iter().find(|e| e.name == "vertex").expect("checked above");
    let names: Vec<&str> = vertex.props.iter().map(|p| p.0.as_str()).collect();
    let stride = names.len();
    let index = |name: &str| -> Result<usize> {
        names.iter().position(|p| *p == name).ok_or_else(|| input_error(path, format!("missing property `{name}`")))
    };
    let rest_count = names.iter().filter(|p| p.starts_with("f_rest_")).count();
    let degree = match rest_count {
        0 => 0,
        9 => 1,
        24 => 2,
        45 => 3,
        other => return Err(input_error(path, format!("{other} f_rest_* properties; expected 0, 9, 24 or 45"))),
    };
    let k = ((degree + 1) * (degree + 1)) as usize;
    let cols = |prefix: &str, count: usize| -> Result<Vec<usize>> {
        (0..count).map(|i| index(&format!("{prefix}{i}"))).collect()
    };
    let pos = [index("x")?, index("y")?, index("z")?];
    let dc = cols("f_dc_", 3)?;
    let rest = cols("f_rest_", rest_count)?;
    let opacity = index("opacity")?;
    let scale = cols("scale_", 3)?;
    let rot = cols("rot_", 4)?;
    let binding = names.iter().position(|p| *p == "binding_0");
    let mut cloud = GaussianCloud {
        means: Vec::with_capacity(n * 3),
        quats: Vec::with_capacity(n * 4),
        log_scales: Vec::with_capacity(n * 3),
        opacities: Vec::with_capacity(n),
        sh: Vec::with_capacity(n * k * 3),
        sh_degree: degree,
        binding: binding.map(|_| Vec::with_capacity(n)),
    };
    for i in 0..n {
        let row = &values[i * stride..(i + 1) * stride];
        let get = |c: usize| -> Result<f32> {
            let v = row[c] as f32;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(input_error(path, format!("non-finite value {v} in property `{}` of vertex {i}", names[c])))
            }
        };
        for &c in &pos {
            cloud.means.push(get(c)?);
        }
        for &c in &rot {
            cloud.quats.push(get(c)?);
        }
        for &c in &scale {
            cloud.log_scales.push(get(c)?);
        }
        cloud.opacities.push(get(opacity)?);
        for ch in 0..3 {
            cloud.sh.push(get(dc[ch])?);
        }
        for coeff in 1..k {
            for ch in 0..3 {
                cloud.sh.push(get(rest[ch * (k - 1) + coeff - 1])?);
            }
        }
        if let (Some(b), Some(list)) = (binding, cloud.binding.as_mut()) {
            let v = get(b)?;
            if v < 0.0 || v.fract() != 0.0 {
                return Err(input_error(path, format!("binding_0 of vertex {i} is {v}, not a face index")));
            }
            list.push(v as i32);
        }
    }
    Ok(cloud)
}

#[cfg(test)]
mod tests {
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
}
