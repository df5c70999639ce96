//! [`MeshError`]: what is wrong with which mesh file, with the place in it.

/// A mesh that could not be parsed; every variant names the mesh (`name`, usually the
/// file path) and says where in it the problem is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// The data ended early.
    #[error("{name}: truncated: {what}")]
    Truncated {
        /// The mesh.
        name: String,
        /// What was being read and at which byte / element.
        what: String,
    },
    /// A header line (PLY) or a text line (ASCII STL / PLY) is not understood.
    #[error("{name}: line {line}: {message}")]
    BadLine {
        /// The mesh.
        name: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
    /// Counts or structure disagree (e.g. an STL's triangle count and its size).
    #[error("{name}: {message}")]
    Malformed {
        /// The mesh.
        name: String,
        /// What disagrees.
        message: String,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("{name}: vertex {index} has a NaN or infinite coordinate")]
    NonFinite {
        /// The mesh.
        name: String,
        /// Index of the vertex (for STL: 3 x triangle + corner).
        index: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{name}: face {face} refers to vertex {index}, but there are {vertex_count} vertices")]
    FaceIndex {
        /// The mesh.
        name: String,
        /// Index of the face (before fan triangulation).
        face: usize,
        /// The offending index.
        index: i64,
        /// How many vertices the mesh has.
        vertex_count: usize,
    },
    /// The mesh has no triangles.
    #[error("{name}: the mesh has no faces")]
    Empty {
        /// The mesh.
        name: String,
    },
    /// A format or variant this crate does not read.
    #[error("{name}: unsupported format: {what}")]
    Unsupported {
        /// The mesh.
        name: String,
        /// Which format or feature.
        what: String,
    },
}
