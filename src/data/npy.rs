//! NumPy `.npy` and `.npz` reading and writing.
//!
//! The tracked FLAME parameters of VHAP/GaussianAvatars datasets are `.npz` archives (`np.savez`, stored or
//! deflated zip members named `<key>.npy`). This module parses the `.npy` header (format versions 1–3) and reads
//! little-endian `f4`/`f8`/`i4`/`i8` (plus `u1`/`b1`) arrays in C order, converting everything to `f32` or `i64`
//! on request; Fortran-order and big-endian arrays are rejected with a clear message. Writing produces version-1
//! `.npy` members in an uncompressed zip, which `numpy.load` reads.

use std::collections::BTreeMap;
use std::io::{Read, Seek, Write};
use std::path::Path;

use anyhow::Context;

use crate::error::input_error;

/// Why a `.npy` array or an `.npz` archive could not be read. Messages are one line without a file name (the
/// caller adds it); the zip and I/O causes are part of the message, not separate sources, so that an error chain
/// prints each only once.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// The file does not start with the `.npy` magic.
    #[error("not a .npy array (bad magic)")]
    BadMagic,
    /// The header ends past the data.
    #[error("truncated .npy header")]
    TruncatedHeader,
    /// A format version other than 1–3.
    #[error("unsupported .npy format version {0}")]
    UnsupportedVersion(u8),
    /// The header is not UTF-8.
    #[error("the .npy header is not text")]
    HeaderNotText,
    /// The header dict lacks a key.
    #[error("the .npy header has no '{0}'")]
    MissingHeaderKey(&'static str),
    /// A multi-dimensional array in Fortran order.
    #[error("Fortran-order arrays are not supported; save with np.ascontiguousarray")]
    FortranOrder,
    /// Fewer data bytes than the shape needs.
    #[error("array data truncated: {got} of {want} bytes")]
    TruncatedData {
        /// The data bytes present.
        got: usize,
        /// The data bytes the shape and dtype need.
        want: usize,
    },
    /// A big-endian dtype.
    #[error("big-endian arrays ({0}) are not supported")]
    BigEndian(String),
    /// A dtype other than the supported ones.
    #[error("unsupported dtype {0} (expected <f4, <f8, <i4, <i8 or |u1)")]
    UnsupportedDtype(String),
    /// A shape entry that is not a number.
    #[error("bad shape entry `{0}` in the .npy header")]
    BadShapeEntry(String),
    /// The archive is not a zip file.
    #[error("not a valid .npz (zip) archive: {0}")]
    NotZip(zip::result::ZipError),
    /// A zip member that cannot be opened.
    #[error("cannot read .npz member {index}: {error}")]
    MemberOpen {
        /// The member's position in the archive.
        index: usize,
        /// The zip error.
        error: zip::result::ZipError,
    },
    /// A zip member that cannot be read.
    #[error("cannot read member `{name}`: {error}")]
    MemberRead {
        /// The member's file name in the archive (`<key>.npy`).
        name: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A member that is not a valid `.npy` array.
    #[error("member `{name}`: {error}")]
    Member {
        /// The member's file name in the archive (`<key>.npy`).
        name: String,
        /// What is wrong with its `.npy` content.
        error: Box<NpyError>,
    },
}

/// The element data of an array.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyData {
    /// `<f4`
    F32(Vec<f32>),
    /// `<f8`
    F64(Vec<f64>),
    /// `<i4`
    I32(Vec<i32>),
    /// `<i8`
    I64(Vec<i64>),
    /// `|u1` or `|b1`
    U8(Vec<u8>),
}

/// An n-dimensional array in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// The shape (empty for a scalar).
    pub shape: Vec<usize>,
    /// The elements, `shape.iter().product()` of them.
    pub data: NpyData,
}

impl NpyArray {
    /// A float32 array.
    pub fn f32(shape: &[usize], data: Vec<f32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        Self { shape: shape.to_vec(), data: NpyData::F32(data) }
    }

    /// An int64 array.
    pub fn i64(shape: &[usize], data: Vec<i64>) -> Self {
        Self { shape: shape.to_vec(), data: NpyData::I64(data) }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Whether the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The elements converted to f32.
    pub fn to_f32(&self) -> Vec<f32> {
        match &self.data {
            NpyData::F32(v) => v.clone(),
            NpyData::F64(v) => v.iter().map(|&x| x as f32).collect(),
            NpyData::I32(v) => v.iter().map(|&x| x as f32).collect(),
            NpyData::I64(v) => v.iter().map(|&x| x as f32).collect(),
            NpyData::U8(v) => v.iter().map(|&x| x as f32).collect(),
        }
    }

    /// The elements converted to i64 (floats are truncated).
    pub fn to_i64(&self) -> Vec<i64> {
        match &self.data {
            NpyData::F32(v) => v.iter().map(|&x| x as i64).collect(),
            NpyData::F64(v) => v.iter().map(|&x| x as i64).collect(),
            NpyData::I32(v) => v.iter().map(|&x| x as i64).collect(),
            NpyData::I64(v) => v.clone(),
            NpyData::U8(v) => v.iter().map(|&x| x as i64).collect(),
        }
    }

    fn descr(&self) -> &'static str {
        match self.data {
            NpyData::F32(_) => "<f4",
            NpyData::F64(_) => "<f8",
            NpyData::I32(_) => "<i4",
            NpyData::I64(_) => "<i8",
            NpyData::U8(_) => "|u1",
        }
    }

    fn data_bytes(&self) -> Vec<u8> {
        match &self.data {
            NpyData::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            NpyData::F64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            NpyData::I32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            NpyData::I64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            NpyData::U8(v) => v.clone(),
        }
    }
}

/// Parses a whole `.npy` file image. Errors are one-line descriptions (the caller adds the file name).
pub fn parse_npy(bytes: &[u8]) -> Result<NpyArray, NpyError> {
    const MAGIC: &[u8] = b"\x93NUMPY";
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(NpyError::BadMagic);
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(NpyError::TruncatedHeader);
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(NpyError::UnsupportedVersion(v)),
    };
    let header_end = start + header_len;
    let header = bytes.get(start..header_end).ok_or(NpyError::TruncatedHeader)?;
    let header = std::str::from_utf8(header).map_err(|_| NpyError::HeaderNotText)?;
    let descr = header_value(header, "descr").ok_or(NpyError::MissingHeaderKey("descr"))?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let fortran = header_value(header, "fortran_order").ok_or(NpyError::MissingHeaderKey("fortran_order"))?;
    let shape = parse_shape(header_value(header, "shape").ok_or(NpyError::MissingHeaderKey("shape"))?)?;
    let count: usize = shape.iter().product();
    if fortran.starts_with("True") && shape.iter().filter(|&&d| d > 1).count() > 1 {
        return Err(NpyError::FortranOrder);
    }
    let body = &bytes[header_end..];
    let need = |size: usize| -> Result<&[u8], NpyError> {
        body.get(..count * size).ok_or(NpyError::TruncatedData { got: body.len(), want: count * size })
    };
    let data = match descr {
        "<f4" => NpyData::F32(need(4)?.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()),
        "<f8" => NpyData::F64(need(8)?.chunks_exact(8).map(|b| f64::from_le_bytes(to8(b))).collect()),
        "<i4" => NpyData::I32(need(4)?.chunks_exact(4).map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()),
        "<i8" => NpyData::I64(need(8)?.chunks_exact(8).map(|b| i64::from_le_bytes(to8(b))).collect()),
        "|u1" | "|b1" | "<u1" => NpyData::U8(need(1)?.to_vec()),
        d if d.starts_with('>') => return Err(NpyError::BigEndian(d.to_string())),
        d => return Err(NpyError::UnsupportedDtype(d.to_string())),
    };
    Ok(NpyArray { shape, data })
}

fn to8(b: &[u8]) -> [u8; 8] {
    [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]
}

/// The raw text of `'key': value` in a .npy header dict (value up to the next top-level comma).
fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pos = header.find(&format!("'{key}'")).or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = header[pos + key.len() + 2..].trim_start();
    let rest = rest.strip_prefix(':')?.trim_start();
    if rest.starts_with('(') {
        let end = rest.find(')')?;
        return Some(&rest[..=end]);
    }
    let end = rest.find([',', '}']).unwrap_or(rest.len());
    Some(rest[..end].trim())
}

fn parse_shape(text: &str) -> Result<Vec<usize>, NpyError> {
    let inner = text.trim().trim_start_matches('(').trim_end_matches(')');
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| NpyError::BadShapeEntry(s.to_string())))
        .collect()
}

/// Serialises an array as a version-1 `.npy` file image.
pub fn write_npy(array: &NpyArray) -> Vec<u8> {
    let shape = match array.shape.len() {
        0 => "()".to_string(),
        1 => format!("({},)", array.shape[0]),
        _ => format!("({})", array.shape.iter().map(std::string::ToString::to_string).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{}', 'fortran_order': False, 'shape': {shape}, }}", array.descr());
    // Pad so that magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + array.len() * 8);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend(array.data_bytes());
    out
}

/// The arrays of an `.npz` archive by key (member name without `.npy`).
pub type Npz = BTreeMap<String, NpyArray>;

/// Reads an `.npz` file; errors name the file and, where relevant, the member.
pub fn read_npz(path: &Path) -> anyhow::Result<Npz> {
    let file = std::fs::File::open(path).map_err(|e| input_error(path, format!("cannot open: {e}")))?;
    read_npz_from(std::io::BufReader::new(file)).map_err(|e| input_error(path, e.to_string()))
}

/// Reads an `.npz` archive from any seekable reader.
pub fn read_npz_from<R: Read + Seek>(reader: R) -> Result<Npz, NpyError> {
    let mut zip = zip::ZipArchive::new(reader).map_err(NpyError::NotZip)?;
    let mut out = Npz::new();
    for i in 0..zip.len() {
        let mut member = zip.by_index(i).map_err(|error| NpyError::MemberOpen { index: i, error })?;
        let name = member.name().to_string();
        let Some(key) = name.strip_suffix(".npy") else { continue };
        let mut bytes = Vec::with_capacity(member.size() as usize);
        member.read_to_end(&mut bytes).map_err(|error| NpyError::MemberRead { name: name.clone(), error })?;
        let array = parse_npy(&bytes).map_err(|e| NpyError::Member { name: name.clone(), error: Box::new(e) })?;
        out.insert(key.to_string(), array);
    }
    Ok(out)
}

/// Writes an `.npz` archive (uncompressed members, like `np.savez`), built in memory and written atomically.
pub fn write_npz(path: &Path, arrays: &Npz) -> anyhow::Result<()> {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for (key, array) in arrays {
        zip.start_file(format!("{key}.npy"), options).with_context(|| format!("writing {}", path.display()))?;
        zip.write_all(&write_npy(array)).with_context(|| format!("writing {}", path.display()))?;
    }
    let bytes = zip.finish().with_context(|| format!("writing {}", path.display()))?.into_inner();
    crate::files::write_atomically(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trips_every_written_dtype() {
        for a in [
            NpyArray::f32(&[2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, -6.5]),
            NpyArray::f32(&[4], vec![0.0, 1.0, 2.0, 3.0]),
            NpyArray::i64(&[2], vec![-3, 7]),
            NpyArray { shape: vec![], data: NpyData::F64(vec![2.5]) },
        ] {
            let bytes = write_npy(&a);
            assert_eq!((bytes.len() - a.data_bytes().len()) % 64, 0);
            assert_eq!(parse_npy(&bytes).unwrap(), a);
        }
    }

    #[test]
    fn malformed_npy_is_rejected_with_a_reason() {
        assert!(parse_npy(b"hello").unwrap_err().to_string().contains("magic"));
        let mut bytes = write_npy(&NpyArray::f32(&[3], vec![1.0, 2.0, 3.0]));
        bytes.truncate(bytes.len() - 2);
        assert!(parse_npy(&bytes).unwrap_err().to_string().contains("truncated"));
        let mut be = write_npy(&NpyArray::f32(&[1], vec![1.0]));
        let at = be.windows(3).position(|w| w == b"<f4").unwrap();
        be[at] = b'>';
        assert!(parse_npy(&be).unwrap_err().to_string().contains("big-endian"));
    }

    #[test]
    fn npz_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.npz");
        let mut arrays = Npz::new();
        arrays.insert("expr".into(), NpyArray::f32(&[1, 4], vec![0.1, 0.2, 0.3, 0.4]));
        arrays.insert("shape".into(), NpyArray::f32(&[3], vec![1.0, 2.0, 3.0]));
        write_npz(&path, &arrays).unwrap();
        assert_eq!(read_npz(&path).unwrap(), arrays);
    }
}
