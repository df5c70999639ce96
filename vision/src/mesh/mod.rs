//! Triangle meshes in millimetres: the type, parsing (PLY, STL) and BOP `models_info`.
//!
//! Parsers take bytes and a name for error messages; reading files is the caller's job
//! (see the `dcspose-bop` crate), so this module stays free of I/O.
//!
//! # Layout
//! - [`ply`]: PLY ASCII / binary little- and big-endian, any property types.
//! - [`stl`]: STL binary and ASCII, with vertex welding.
//! - [`info`]: BOP `models_info` numbers (exact diameter, bounding box).
//! - [`primitives`]: analytic boxes, spheres, cylinders.
//! - [`simplify`]: vertex clustering, a coarser copy for rendering at low resolution.
//! - [`error`]: [`MeshError`], naming the mesh and what is wrong with it.
//!
//! [`parse_mesh`] picks the format from the content, [`Units`] scales to millimetres,
//! [`Mesh::compute_normals`] gives area-weighted vertex normals.

pub mod error;
pub mod info;
pub mod ply;
pub mod primitives;
pub mod simplify;
pub mod stl;

pub use error::MeshError;
pub use info::{mesh_info, MeshInfo};

use glam::Vec3;

/// An indexed triangle mesh, vertex coordinates in millimetres.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions (mm).
    pub vertices: Vec<Vec3>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// Optional per-vertex unit normals, as many as `vertices`.
    pub normals: Option<Vec<Vec3>>,
    /// Optional per-vertex colours, as many as `vertices`.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl Mesh {
    /// A mesh of `vertices` and triangle `faces`, without normals or colours.
    pub fn from_faces(vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Self {
        Self {
            vertices,
            faces,
            normals: None,
            colors: None,
        }
    }

    /// Axis-aligned bounds `(min, max)` of the vertices; `None` for an empty mesh.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.vertices.first()?;
        Some(
            self.vertices
                .iter()
                .fold((first, first), |(lo, hi), v| (lo.min(*v), hi.max(*v))),
        )
    }

    /// Multiplies every vertex by `factor` (normals are unchanged for `factor > 0`).
    pub fn scale(&mut self, factor: f32) {
        for v in &mut self.vertices {
            *v *= factor;
        }
    }

    /// Scales the mesh about the origin so that its largest bounding-box side is
    /// `target_mm`, and returns the factor used (1 for an empty or flat-to-a-point mesh).
    ///
    /// For meshes whose units are unknown (the `parts/` data set mixes mm, inch and m).
    pub fn normalise_extent(&mut self, target_mm: f32) -> f32 {
        let Some((lo, hi)) = self.bounds() else {
            return 1.0;
        };
        let extent = (hi - lo).max_element();
        if !(extent > 0.0 && extent.is_finite()) {
            return 1.0;
        }
        let factor = target_mm / extent;
        self.scale(factor);
        factor
    }

    /// Signed volume (mm^3) by the divergence theorem: positive iff a closed mesh's
    /// faces wind outwards.
    pub fn signed_volume(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.vertices[i as usize].as_dvec3());
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    /// Sets [`Mesh::normals`] to area-weighted vertex normals (sum of the adjacent faces'
    /// cross products, normalised); vertices on no face get `+z`.
    pub fn compute_normals(&mut self) {
        let mut acc = vec![Vec3::ZERO; self.vertices.len()];
        for f in &self.faces {
            let [a, b, c] = f.map(|i| self.vertices[i as usize]);
            // |cross| is twice the area, so this weights by area.
            let n = (b - a).cross(c - a);
            for &i in f {
                acc[i as usize] += n;
            }
        }
        self.normals = Some(
            acc.into_iter()
                .map(|n| n.try_normalize().unwrap_or(Vec3::Z))
                .collect(),
        );
    }

    /// Checks that every face index is in range and every vertex is finite, and that
    /// optional attributes have one entry per vertex.
    pub fn validate(&self, name: &str) -> Result<(), MeshError> {
        if let Some(i) = self.vertices.iter().position(|v| !v.is_finite()) {
            return Err(MeshError::NonFinite {
                name: name.into(),
                index: i,
            });
        }
        let n = self.vertices.len();
        for (fi, f) in self.faces.iter().enumerate() {
            if let Some(&bad) = f.iter().find(|&&i| i as usize >= n) {
                return Err(MeshError::FaceIndex {
                    name: name.into(),
                    face: fi,
                    index: bad as i64,
                    vertex_count: n,
                });
            }
        }
        let wrong = |what: &str, len: usize| MeshError::Malformed {
            name: name.into(),
            message: format!("{len} {what} for {n} vertices"),
        };
        match (&self.normals, &self.colors) {
            (Some(v), _) if v.len() != n => Err(wrong("normals", v.len())),
            (_, Some(v)) if v.len() != n => Err(wrong("colours", v.len())),
            _ => Ok(()),
        }
    }
}

/// The length unit a mesh file is written in; [`Units::to_mm`] is the scale applied at load.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Units {
    /// Millimetres (BOP, T-LESS): no scaling.
    #[default]
    Millimetre,
    /// Centimetres: x10.
    Centimetre,
    /// Metres: x1000.
    Metre,
    /// Inches: x25.4.
    Inch,
}

impl Units {
    /// Millimetres per file unit.
    pub fn to_mm(self) -> f32 {
        match self {
            Units::Millimetre => 1.0,
            Units::Centimetre => 10.0,
            Units::Metre => 1000.0,
            Units::Inch => 25.4,
        }
    }
}

impl std::str::FromStr for Units {
    type Err = String;

    /// Accepts `mm`, `cm`, `m`, `in` / `inch` and the long names.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "mm" | "millimetre" | "millimeter" | "millimetres" | "millimeters" => {
                Ok(Units::Millimetre)
            }
            "cm" | "centimetre" | "centimeter" | "centimetres" | "centimeters" => {
                Ok(Units::Centimetre)
            }
            "m" | "metre" | "meter" | "metres" | "meters" => Ok(Units::Metre),
            "in" | "inch" | "inches" => Ok(Units::Inch),
            other => Err(format!(
                "unknown length unit {other:?} (expected mm, cm, m or in)"
            )),
        }
    }
}

/// The mesh file formats understood by [`parse_mesh`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Stanford PLY (ASCII or binary).
    Ply,
    /// STL (binary or ASCII).
    Stl,
}

impl MeshFormat {
    /// The format a file name's extension names (case-insensitive), if any.
    pub fn from_name(name: &str) -> Option<Self> {
        let ext = name.rsplit_once('.')?.1.to_ascii_lowercase();
        match ext.as_str() {
            "ply" => Some(MeshFormat::Ply),
            "stl" => Some(MeshFormat::Stl),
            _ => None,
        }
    }

    /// The format the bytes look like: `ply` magic, else STL (binary or ASCII) if the
    /// size or the `solid` keyword fits, else `None`.
    pub fn sniff(data: &[u8]) -> Option<Self> {
        if data.starts_with(b"ply") {
            Some(MeshFormat::Ply)
        } else if stl::looks_like_stl(data) {
            Some(MeshFormat::Stl)
        } else {
            None
        }
    }
}

/// Parses a PLY or STL mesh from bytes, choosing the format by content (then by the
/// extension of `name`), and scales it from `units` to millimetres.
///
/// `name` (usually the file path) appears in every error.
pub fn parse_mesh(data: &[u8], name: &str, units: Units) -> Result<Mesh, MeshError> {
    let format = MeshFormat::sniff(data)
        .or_else(|| MeshFormat::from_name(name))
        .ok_or_else(|| MeshError::Unsupported {
            name: name.into(),
            what: "neither PLY (no `ply` magic) nor STL (not `solid ...` text, size not 84 + 50 n)"
                .into(),
        })?;
    let mut mesh = match format {
        MeshFormat::Ply => ply::parse_ply(data, name)?,
        MeshFormat::Stl => stl::parse_stl(data, name)?,
    };
    if units != Units::Millimetre {
        mesh.scale(units.to_mm());
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_parse_and_scale() {
        assert_eq!("in".parse::<Units>().unwrap().to_mm(), 25.4);
        assert_eq!("Metre".parse::<Units>().unwrap(), Units::Metre);
        assert!("furlong".parse::<Units>().unwrap_err().contains("furlong"));
    }

    #[test]
    fn normalise_and_normals() {
        let mut m = primitives::cuboid(Vec3::new(1.0, 2.0, 4.0));
        let f = m.normalise_extent(100.0);
        assert_eq!(f, 25.0);
        let (lo, hi) = m.bounds().unwrap();
        assert!(((hi - lo) - Vec3::new(25.0, 50.0, 100.0)).length() < 1e-4);
        m.compute_normals();
        // A cube corner's area-weighted normal points diagonally outwards.
        for (v, n) in m.vertices.iter().zip(m.normals.as_ref().unwrap()) {
            assert!(v.dot(*n) > 0.0);
            assert!((n.length() - 1.0).abs() < 1e-5);
        }
        let mut s = primitives::uv_sphere(10.0, 32, 64);
        let exact = s.normals.clone().unwrap();
        s.compute_normals();
        for (a, b) in exact.iter().zip(s.normals.as_ref().unwrap()) {
            assert!(a.dot(*b) > 0.995, "{a} vs {b}");
        }
    }

    #[test]
    fn unknown_content_is_unsupported() {
        let err = parse_mesh(b"hello", "x.obj", Units::Millimetre).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.starts_with("x.obj:") && msg.contains("unsupported"),
            "{msg}"
        );
    }

    /// Valid files of every flavour, for the no-panic test.
    fn samples() -> Vec<(&'static str, Vec<u8>)> {
        let mut m = primitives::uv_sphere(5.0, 4, 6);
        m.colors = Some(vec![[9, 8, 7]; m.vertices.len()]);
        let ply_bin = ply::write_ply(&m);
        let mut ascii = String::from("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n");
        ascii += "property float y\nproperty float z\nelement face 2\n";
        ascii += "property list uchar int vertex_indices\nend_header\n";
        ascii += "0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n";
        let stl_bin = stl::write_stl_binary(&primitives::cuboid(Vec3::ONE), "solid x");
        let mut stl_txt = String::from("solid s\n");
        for t in 0..3 {
            stl_txt += &format!(
                "facet normal 0 0 1\nouter loop\nvertex 0 0 {t}\nvertex 1 0 {t}\nvertex 0 1 {t}\nendloop\nendfacet\n"
            );
        }
        stl_txt += "endsolid s\n";
        vec![
            ("a.ply", ply_bin),
            ("b.ply", ascii.into_bytes()),
            ("c.stl", stl_bin),
            ("d.stl", stl_txt.into_bytes()),
        ]
    }

    #[test]
    fn truncated_and_corrupted_inputs_never_panic() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for (name, data) in samples() {
            assert!(parse_mesh(&data, name, Units::Millimetre).is_ok(), "{name}");
            let mut errs = 0;
            for len in 0..data.len() {
                if parse_mesh(&data[..len], name, Units::Millimetre).is_err() {
                    errs += 1;
                }
            }
            // Most truncations must be reported (a few ASCII cuts are still valid files).
            assert!(
                errs * 10 > data.len() * 8,
                "{name}: only {errs} of {} cuts failed",
                data.len()
            );
            for _ in 0..2000 {
                let mut d = data.clone();
                for _ in 0..rng.random_range(1..4) {
                    let i = rng.random_range(0..d.len());
                    d[i] = rng.random();
                }
                let _ = parse_mesh(&d, name, Units::Millimetre);
            }
        }
    }
}
