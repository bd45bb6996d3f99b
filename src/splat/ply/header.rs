//! The PLY header: the property names we write, the storage formats and scalar types we read, and the parser of
//! the header lines up to `end_header`.

use std::io::BufRead;
use std::path::Path;

use anyhow::Result;

use crate::error::input_error;

/// The property names of a 3DGS PLY for SH degree `degree`, with or without a binding, in file order.
pub fn property_names(degree: u32, binding: bool) -> Vec<String> {
    splat_property_names(degree, 3, binding)
}

/// The property names of a splat PLY with `scales` scale properties (3 for 3DGS, 2 for 2DGS surfels), in file
/// order.
pub(crate) fn splat_property_names(degree: u32, scales: usize, binding: bool) -> Vec<String> {
    let k = ((degree + 1) * (degree + 1)) as usize;
    let mut names: Vec<String> =
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"].map(String::from).into();
    names.extend((0..3 * (k - 1)).map(|i| format!("f_rest_{i}")));
    names.push("opacity".into());
    names.extend((0..scales).map(|i| format!("scale_{i}")));
    names.extend((0..4).map(|i| format!("rot_{i}")));
    if binding {
        names.push("binding_0".into());
    }
    names
}

/// Storage format of the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Format {
    Ascii,
    BinaryLe,
    BinaryBe,
}

/// A scalar property type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Scalar {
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
    /// The type named `s` in a `property` line.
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

    /// Bytes per value in a binary body.
    pub(super) fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// The value at the start of `b`, little endian when `le`.
    pub(super) fn decode(self, b: &[u8], le: bool) -> f64 {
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

/// One `element` of the header: its name, row count and scalar properties.
#[derive(Debug)]
pub(super) struct Element {
    pub(super) name: String,
    pub(super) count: usize,
    pub(super) props: Vec<(String, Scalar)>,
}

/// What the header declares.
pub(super) struct Header {
    pub(super) format: Format,
    pub(super) elements: Vec<Element>,
}

/// Parses the header up to `end_header`, leaving `reader` at the start of the body.
pub(super) fn parse_header(path: &Path, reader: &mut impl BufRead) -> Result<Header> {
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
                });
            }
            ["comment" | "obj_info", ..] | [] => {}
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
