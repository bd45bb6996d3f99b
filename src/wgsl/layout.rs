//! Test support: the layout of a WGSL `struct` read from a shader source, and the check that a [`WgslUniform`]
//! mirrors it (same field names and types in the same order, same size).
//!
//! The parser knows what our shaders use: `//` comments, scalar fields (`f32`, `u32`, `i32`, 4 bytes) and vector
//! fields (`vec2<T>` 8 bytes aligned to 8, `vec3<T>` 12 bytes aligned to 16, `vec4<T>` 16 bytes aligned to 16), with
//! WGSL's rule that a struct's size is rounded up to its largest alignment.

use super::WgslUniform;

/// (name, type) of each field of `struct name` in `source`; `None` when the struct is not declared there.
pub(crate) fn struct_fields(source: &str, name: &str) -> Option<Vec<(String, String)>> {
    let code: String = source.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n");
    let declares = |i: usize| {
        let before_ok = !code[..i].ends_with(|c: char| c.is_alphanumeric() || c == '_');
        let rest = code[i + "struct".len()..].trim_start();
        before_ok && rest.strip_prefix(name).is_some_and(|r| r.trim_start().starts_with('{'))
    };
    let start = code.match_indices("struct").map(|(i, _)| i).find(|&i| declares(i))?;
    let open = start + code[start..].find('{')?;
    let close = open + code[open..].find('}')?;
    Some(split_top_level(&code[open + 1..close]).into_iter().filter_map(parse_field).collect())
}

/// Splits a struct body at the commas outside `<…>` (so `array<f32, 4>` stays one field).
fn split_top_level(body: &str) -> Vec<&str> {
    let (mut depth, mut from, mut parts) = (0i32, 0usize, Vec::new());
    for (i, ch) in body.char_indices() {
        match ch {
            '<' => depth += 1,
            '>' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(&body[from..i]);
                from = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&body[from..]);
    parts
}

/// `name: type` (attributes such as `@align(16)` are not supported and fail the parse).
fn parse_field(text: &str) -> Option<(String, String)> {
    let text = text.trim();
    if text.is_empty() {
        return None;
    }
    let (name, ty) = text.split_once(':').unwrap_or_else(|| panic!("not a WGSL struct field: `{text}`"));
    assert!(!name.contains('@'), "field attributes are not supported: `{text}`");
    Some((name.trim().to_string(), ty.split_whitespace().collect::<String>()))
}

/// Size and alignment in bytes of a WGSL field type.
fn size_and_align(ty: &str) -> (usize, usize) {
    match ty {
        "f32" | "u32" | "i32" => (4, 4),
        _ if ty.starts_with("vec2<") => (8, 8),
        _ if ty.starts_with("vec3<") => (12, 16),
        _ if ty.starts_with("vec4<") => (16, 16),
        other => panic!("unsupported WGSL field type `{other}`"),
    }
}

/// The size of a WGSL struct with these fields: each field at the next multiple of its alignment, the total
/// rounded up to the largest alignment.
pub(crate) fn struct_size(fields: &[(String, String)]) -> usize {
    let (mut offset, mut align) = (0usize, 1usize);
    for (_, ty) in fields {
        let (s, a) = size_and_align(ty);
        offset = offset.next_multiple_of(a) + s;
        align = align.max(a);
    }
    offset.next_multiple_of(align)
}

/// Panics unless `T` mirrors `struct T::NAME` of the WGSL file at `path`: the same field names and types in the
/// same order, and `size_of::<T>()` equal to the WGSL struct's size.
pub(crate) fn assert_mirrors_wgsl<T: WgslUniform>(path: &str) {
    let source = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {path}: {e}"));
    let wgsl = struct_fields(&source, T::NAME).unwrap_or_else(|| panic!("{path} declares no `struct {}`", T::NAME));
    let rust: Vec<(String, String)> = T::FIELDS.iter().map(|(n, t)| (n.to_string(), t.to_string())).collect();
    assert_eq!(rust, wgsl, "fields of {} differ between Rust and {path}", T::NAME);
    assert_eq!(std::mem::size_of::<T>(), struct_size(&wgsl), "size of {} differs between Rust and {path}", T::NAME);
}

#[cfg(test)]
mod tests {
    use super::*;

    const SOURCE: &str = "
        // A comment with struct Fake { x: f32 } in it.
        struct Other { a: u32 }
        struct Mixed {
            a: f32, // first
            b: vec3<f32>,
            c: u32,
            d: vec2<f32>,
        }
    ";

    #[test]
    fn fields_are_read_in_order_and_comments_are_skipped() {
        let f = struct_fields(SOURCE, "Mixed").unwrap();
        let names: Vec<&str> = f.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["a", "b", "c", "d"]);
        assert_eq!(f[1].1, "vec3<f32>");
        assert!(struct_fields(SOURCE, "Fake").is_none());
        assert_eq!(struct_fields(SOURCE, "Other").unwrap(), vec![("a".to_string(), "u32".to_string())]);
    }

    #[test]
    fn sizes_honour_vector_alignment() {
        // a @0, b @16 (vec3 aligns to 16), c @28, d @32 (vec2 aligns to 8) → 40, rounded up to 16 → 48.
        assert_eq!(struct_size(&struct_fields(SOURCE, "Mixed").unwrap()), 48);
        let scalars: Vec<(String, String)> = (0..5).map(|i| (format!("f{i}"), "u32".to_string())).collect();
        assert_eq!(struct_size(&scalars), 20);
    }
}
