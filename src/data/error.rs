//! Errors in the content of a dataset folder: paths that leave it, frames whose camera cannot be built, and FLAME
//! parameter archives with missing or mis-shaped keys. Messages are one line without a file name; the dataset
//! reader wraps them with the transforms or parameter file through [`crate::error::input_error`].

/// A problem with one entry of a transforms file or one parameter archive.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DatasetError {
    /// A dataset path that is absolute.
    #[error("path `{0}` is absolute; dataset paths must be relative")]
    AbsolutePath(String),
    /// A dataset path that leads out of the dataset folder.
    #[error("path `{0}` escapes the dataset folder")]
    EscapingPath(String),
    /// A camera-to-world matrix with NaN or infinite values.
    #[error("transform_matrix contains NaN or infinite values")]
    NonFiniteTransform,
    /// A camera-to-world matrix that cannot be inverted.
    #[error("transform_matrix is not invertible")]
    SingularTransform,
    /// Neither the frame nor the file gives the image width (`w`) or height (`h`).
    #[error("the frame has no `{0}`")]
    MissingImageSize(&'static str),
    /// A zero image width or height.
    #[error("image size {width}x{height} is empty")]
    EmptyImage {
        /// The image width in pixels.
        width: u32,
        /// The image height in pixels.
        height: u32,
    },
    /// Neither a focal length nor a field of view.
    #[error("the frame has neither `fl_x` nor `camera_angle_x`")]
    MissingFocalLength,
    /// Non-finite or non-positive intrinsics.
    #[error("invalid intrinsics fx={fx} fy={fy} cx={cx} cy={cy}")]
    InvalidIntrinsics {
        /// The horizontal focal length (pixels).
        fx: f32,
        /// The vertical focal length (pixels).
        fy: f32,
        /// The principal point x (pixels).
        cx: f32,
        /// The principal point y (pixels).
        cy: f32,
    },
    /// A parameter archive without a required key.
    #[error("key `{0}` is missing")]
    MissingKey(String),
    /// A parameter with the wrong number of values.
    #[error("key `{key}` has shape {shape:?}, expected {n} values (shape (1,{n}))")]
    KeyLength {
        /// The archive key.
        key: String,
        /// The array's shape as stored.
        shape: Vec<usize>,
        /// The number of values expected.
        n: usize,
    },
    /// A vertex offset that is not (1, V, 3).
    #[error("key `{key}` has shape {shape:?}, expected (1, V, 3)")]
    OffsetShape {
        /// The archive key.
        key: String,
        /// The array's shape as stored.
        shape: Vec<usize>,
    },
    /// Parameters with NaN or infinite values.
    #[error("the parameters contain NaN or infinite values")]
    NonFiniteParameters,
}
