//! The body of a PLY: every value of its `vertex` element as f64, row-major, from an ascii or a binary (little or
//! big endian) body, skipping the elements declared before it.

use std::io::{BufRead, Read};
use std::path::Path;

use anyhow::Result;

use super::header::{Element, Format, Header};
use crate::error::input_error;

/// The index and declaration of the `vertex` element.
pub(super) fn vertex_element<'h>(path: &Path, header: &'h Header) -> Result<(usize, &'h Element)> {
    let vi = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| input_error(path, "the PLY has no `vertex` element"))?;
    Ok((vi, &header.elements[vi]))
}

/// Reads every value of the vertex element (row-major, as f64): the vertex count and the values.
pub(super) fn read_vertex_values(path: &Path, header: &Header, reader: &mut impl BufRead) -> Result<(usize, Vec<f64>)> {
    let (vi, vertex) = vertex_element(path, header)?;
    let before = &header.elements[..vi];
    let values = match header.format {
        Format::Ascii => read_ascii(path, before, vertex, reader)?,
        Format::BinaryLe => read_binary(path, before, vertex, reader, true)?,
        Format::BinaryBe => read_binary(path, before, vertex, reader, false)?,
    };
    Ok((vertex.count, values))
}

/// The vertex rows of an ascii body, one line per row (blank lines ignored), after the rows of `before`.
fn read_ascii(path: &Path, before: &[Element], vertex: &Element, reader: &mut impl BufRead) -> Result<Vec<f64>> {
    let stride = vertex.props.len();
    let mut text = String::new();
    reader.read_to_string(&mut text).map_err(|e| input_error(path, format!("cannot read body: {e}")))?;
    let skip: usize = before.iter().map(|e| e.count).sum();
    let mut lines = text.lines().filter(|l| !l.trim().is_empty()).skip(skip);
    let mut values = Vec::with_capacity(vertex.count * stride);
    for row in 0..vertex.count {
        let line = lines
            .next()
            .ok_or_else(|| input_error(path, format!("truncated body: {row} of {} vertices", vertex.count)))?;
        let nums: Vec<&str> = line.split_whitespace().collect();
        if nums.len() != stride {
            return Err(input_error(path, format!("vertex {row} has {} values, expected {stride}", nums.len())));
        }
        for s in nums {
            let v = s.parse::<f64>().map_err(|_| input_error(path, format!("vertex {row}: bad number `{s}`")))?;
            values.push(v);
        }
    }
    Ok(values)
}

/// The vertex rows of a binary body (little endian when `le`), after the rows of `before`.
fn read_binary(
    path: &Path,
    before: &[Element],
    vertex: &Element,
    reader: &mut impl BufRead,
    le: bool,
) -> Result<Vec<f64>> {
    let row_size = |e: &Element| e.props.iter().map(|p| p.1.size()).sum::<usize>();
    let skip: usize = before.iter().map(|e| e.count * row_size(e)).sum();
    let want = skip + vertex.count * row_size(vertex);
    let mut body = Vec::with_capacity(want);
    reader.take(want as u64).read_to_end(&mut body).map_err(|e| input_error(path, format!("cannot read body: {e}")))?;
    if body.len() < want {
        let msg = format!("truncated body: {} bytes for {} vertices, expected {want}", body.len(), vertex.count);
        return Err(input_error(path, msg));
    }
    let mut values = Vec::with_capacity(vertex.count * vertex.props.len());
    let mut pos = skip;
    for _ in 0..vertex.count {
        for (_, ty) in &vertex.props {
            values.push(ty.decode(&body[pos..], le));
            pos += ty.size();
        }
    }
    Ok(values)
}
