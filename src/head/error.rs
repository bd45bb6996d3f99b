//! Errors of the head model: model arrays that do not fit together, parameter sets that do not fit the model, and
//! teeth or region data that do not fit the mesh. Messages are one line without a file name; the callers that read
//! a file (the FLAME loader) wrap them with it through [`crate::error::input_error`].

/// A problem with head model arrays or the parameters given to a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HeadError {
    /// The model has no vertices or no faces.
    #[error("the model has no vertices or no faces")]
    Empty,
    /// A per-vertex or per-face array has the wrong number of values.
    #[error("{name} has {got} values, expected {want}")]
    ArrayLength {
        /// The array's name as in the model file (`shapedirs`, `J_regressor`, …).
        name: &'static str,
        /// The number of values it has.
        got: usize,
        /// The number of values V and F call for.
        want: usize,
    },
    /// A triangle refers to a vertex past the end.
    #[error("face {face:?} indexes past the {vertices} vertices")]
    FaceIndex {
        /// The triangle's vertex indices.
        face: [u32; 3],
        /// The model's vertex count V.
        vertices: usize,
    },
    /// The arrays hold NaN or infinite values.
    #[error("the model arrays contain NaN or infinite values")]
    NonFinite,
    /// No parameter sets were given to batch.
    #[error("no parameter sets to batch")]
    NoParameterSets,
    /// A static offset whose vertex count is not the model's.
    #[error("static_offset has {got} vertices but the head model has {want}")]
    StaticOffsetVertices {
        /// The offset's vertex count (values / 3).
        got: usize,
        /// The model's vertex count.
        want: usize,
    },
    /// A lip-ring vertex of the teeth is past the end.
    #[error("lip ring vertex {index} is past the {vertices} vertices")]
    LipRingVertex {
        /// The offending lip-ring vertex index.
        index: u32,
        /// The vertex count of the mesh before the teeth are added.
        vertices: usize,
    },
    /// The region labels do not have one entry per face.
    #[error("face_region has {labels} entries for {faces} faces")]
    RegionLabelCount {
        /// The number of region labels.
        labels: usize,
        /// The number of faces.
        faces: usize,
    },
    /// A region label that is no index into [`crate::head::Region::ALL`].
    #[error("face_region code {0} is unknown")]
    UnknownRegionCode(i64),
}
