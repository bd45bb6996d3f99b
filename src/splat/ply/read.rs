//! Reading a PLY: the vertex body in any of the three storage formats, then the columns 3DGS, 2DGS and
//! GaussianAvatars write, checked to be finite, into a [`GaussianCloud`] (three scales) or the columns of a surfel
//! cloud (two scales).

use std::io::BufReader;
use std::path::Path;

use anyhow::Result;

use super::body::{read_vertex_values, vertex_element};
use super::cloud::GaussianCloud;
use super::columns::SplatColumns;
use super::header::{parse_header, Header};
use crate::error::input_error;

/// Reads a 3DGS / GaussianAvatars PLY (three scales).
pub fn read_ply(path: &Path) -> Result<GaussianCloud> {
    Ok(GaussianCloud::from_columns(read_splats(path, 3)?))
}

/// The number of `scale_<i>` properties of the file's vertex element: 3 for a 3DGS PLY, 2 for a 2DGS surfel PLY.
/// Reads only the header.
pub fn ply_scale_count(path: &Path) -> Result<usize> {
    let (header, _) = open_ply(path)?;
    let (_, vertex) = vertex_element(path, &header)?;
    Ok(count_scales(vertex.props.iter().map(|p| p.0.as_str())))
}

/// Opens `path` and parses its header, leaving the reader at the start of the body.
fn open_ply(path: &Path) -> Result<(Header, BufReader<std::fs::File>)> {
    let file = std::fs::File::open(path).map_err(|e| input_error(path, format!("cannot open: {e}")))?;
    let mut reader = BufReader::new(file);
    let header = parse_header(path, &mut reader)?;
    Ok((header, reader))
}

/// How many of `names` are `scale_<digits>`.
fn count_scales<'a>(names: impl Iterator<Item = &'a str>) -> usize {
    let is_scale =
        |n: &str| n.strip_prefix("scale_").is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()));
    names.filter(|n| is_scale(n)).count()
}

/// Where each column lives in a vertex row.
struct ColumnIndex {
    degree: u32,
    pos: [usize; 3],
    dc: Vec<usize>,
    rest: Vec<usize>,
    opacity: usize,
    scale: Vec<usize>,
    rot: Vec<usize>,
    binding: Option<usize>,
}

/// The SH degree of a file with `rest_count` `f_rest_*` properties.
fn sh_degree_of(path: &Path, rest_count: usize) -> Result<u32> {
    Ok(match rest_count {
        0 => 0,
        9 => 1,
        24 => 2,
        45 => 3,
        other => return Err(input_error(path, format!("{other} f_rest_* properties; expected 0, 9, 24 or 45"))),
    })
}

/// What a file with `scales` scale properties holds, for error messages.
fn kind_of(scales: usize) -> &'static str {
    match scales {
        2 => "2D surfels",
        3 => "3D Gaussians",
        _ => "splats",
    }
}

/// Finds the columns of a splat PLY with `scales` scale properties among the vertex properties `names`.
fn locate_columns(path: &Path, names: &[&str], scales: usize) -> Result<ColumnIndex> {
    let index = |name: &str| -> Result<usize> {
        names.iter().position(|p| *p == name).ok_or_else(|| input_error(path, format!("missing property `{name}`")))
    };
    let cols = |prefix: &str, count: usize| -> Result<Vec<usize>> {
        (0..count).map(|i| index(&format!("{prefix}{i}"))).collect()
    };
    let found = count_scales(names.iter().copied());
    if found != scales {
        let msg = format!("{found} scale_* properties, expected {scales} ({})", kind_of(scales));
        return Err(input_error(path, msg));
    }
    let rest_count = names.iter().filter(|p| p.starts_with("f_rest_")).count();
    Ok(ColumnIndex {
        degree: sh_degree_of(path, rest_count)?,
        pos: [index("x")?, index("y")?, index("z")?],
        dc: cols("f_dc_", 3)?,
        rest: cols("f_rest_", rest_count)?,
        opacity: index("opacity")?,
        scale: cols("scale_", scales)?,
        rot: cols("rot_", 4)?,
        binding: names.iter().position(|p| *p == "binding_0"),
    })
}

/// Reads a splat PLY with `scales` scale properties into its columns.
pub(crate) fn read_splats(path: &Path, scales: usize) -> Result<SplatColumns> {
    let (header, mut reader) = open_ply(path)?;
    let (_, vertex) = vertex_element(path, &header)?;
    let names: Vec<&str> = vertex.props.iter().map(|p| p.0.as_str()).collect();
    let cols = locate_columns(path, &names, scales)?;
    let (n, values) = read_vertex_values(path, &header, &mut reader)?;
    let k = ((cols.degree + 1) * (cols.degree + 1)) as usize;
    let mut out = SplatColumns {
        means: Vec::with_capacity(n * 3),
        quats: Vec::with_capacity(n * 4),
        log_scales: Vec::with_capacity(n * scales),
        opacities: Vec::with_capacity(n),
        sh: Vec::with_capacity(n * k * 3),
        sh_degree: cols.degree,
        binding: cols.binding.map(|_| Vec::with_capacity(n)),
    };
    for (i, row) in values.chunks_exact(names.len().max(1)).take(n).enumerate() {
        push_vertex(path, &names, row, i, &cols, &mut out)?;
    }
    Ok(out)
}

/// Appends vertex `i` (its values `row`) to `out`, checking every value is finite.
fn push_vertex(
    path: &Path,
    names: &[&str],
    row: &[f64],
    i: usize,
    c: &ColumnIndex,
    out: &mut SplatColumns,
) -> Result<()> {
    let get = |col: usize| -> Result<f32> {
        let v = row[col] as f32;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(input_error(path, format!("non-finite value {v} in property `{}` of vertex {i}", names[col])))
        }
    };
    let k = ((c.degree + 1) * (c.degree + 1)) as usize;
    for &col in &c.pos {
        out.means.push(get(col)?);
    }
    for &col in &c.rot {
        out.quats.push(get(col)?);
    }
    for &col in &c.scale {
        out.log_scales.push(get(col)?);
    }
    out.opacities.push(get(c.opacity)?);
    for &col in &c.dc {
        out.sh.push(get(col)?);
    }
    for coeff in 1..k {
        for ch in 0..3 {
            out.sh.push(get(c.rest[ch * (k - 1) + coeff - 1])?);
        }
    }
    if let (Some(b), Some(list)) = (c.binding, out.binding.as_mut()) {
        let v = get(b)?;
        if v < 0.0 || v.fract() != 0.0 {
            return Err(input_error(path, format!("binding_0 of vertex {i} is {v}, not a face index")));
        }
        list.push(v as i32);
    }
    Ok(())
}
