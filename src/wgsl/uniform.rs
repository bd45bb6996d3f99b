//! Parameter structs of the passes: `#[repr(C)]` Pod mirrors of WGSL `struct`s, uploaded as one small buffer.
//!
//! [`wgsl_uniform!`] declares the Rust struct and records its field names and types, so that a test can compare
//! them with the WGSL declaration (see `layout`); only 4-byte scalar fields (`f32`, `u32`, `i32`) are allowed, which
//! keeps the Rust and WGSL layouts identical without padding rules.

/// A `#[repr(C)]` Pod struct that mirrors the WGSL `struct` of the same name.
pub trait WgslUniform: bytemuck::Pod {
    /// The name of the struct, in Rust and in WGSL.
    const NAME: &'static str;
    /// (name, type) of each field, in declaration order.
    const FIELDS: &'static [(&'static str, &'static str)];
}

/// Declares a parameter struct that mirrors a WGSL `struct` field for field: `#[repr(C)]`, Pod, with every field a
/// 4-byte scalar, and implements [`WgslUniform`] for it.
macro_rules! wgsl_uniform {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $($(#[$field_meta:meta])* pub $field:ident: $ty:ident,)+
        }
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, PartialEq, ::bytemuck::Pod, ::bytemuck::Zeroable)]
        pub struct $name {
            $($(#[$field_meta])* pub $field: $ty,)+
        }

        impl $crate::wgsl::WgslUniform for $name {
            const NAME: &'static str = stringify!($name);
            const FIELDS: &'static [(&'static str, &'static str)] = &[$((stringify!($field), stringify!($ty)),)+];
        }
    };
}

pub(crate) use wgsl_uniform;
