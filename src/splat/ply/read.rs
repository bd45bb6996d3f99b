//! Reading a PLY: the vertex body in any of the three storage formats, then the columns 3DGS and GaussianAvatars
//! write, checked to be finite, into a [`GaussianCloud`].

use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use anyhow::Result;

use super::cloud::GaussianCloud;
use super::header::{parse_header, Format, Header};
use crate::error::input_error;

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
