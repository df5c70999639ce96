//! PLY (Stanford polygon file): ASCII, binary little-endian and binary big-endian.
//!
//! Reads the `vertex` element (`x y z`, optional `nx ny nz`, optional
//! `red green blue [alpha]`, any scalar type) and the `face` element (list property
//! `vertex_indices` or `vertex_index`, any count/index types). Polygons are
//! fan-triangulated; other elements and properties are read past and dropped.
//! [`write_ply`] writes binary little-endian PLY, as the BOP toolkit and trimesh read it.

use super::{Mesh, MeshError};
use glam::Vec3;

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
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
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar {
        name: String,
        ty: Scalar,
    },
    List {
        name: String,
        count: Scalar,
        item: Scalar,
    },
}

impl Property {
    fn name(&self) -> &str {
        match self {
            Property::Scalar { name, .. } | Property::List { name, .. } => name,
        }
    }
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Encoding {
    Ascii,
    BinaryLe,
    BinaryBe,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Byte offset of the body.
    body: usize,
    /// Lines in the header (ASCII body line numbers continue from here).
    lines: usize,
}

fn parse_header(data: &[u8], name: &str) -> Result<Header, MeshError> {
    let bad = |line: usize, message: String| MeshError::BadLine {
        name: name.into(),
        line,
        message,
    };
    let mut pos = 0;
    let mut line_no = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let rest = &data[pos..];
        let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
            return Err(MeshError::Truncated {
                name: name.into(),
                what: format!("header has no `end_header` line (read {line_no} lines)"),
            });
        };
        line_no += 1;
        pos += nl + 1;
        let line = std::str::from_utf8(&rest[..nl])
            .map_err(|_| bad(line_no, "header line is not text".into()))?
            .trim();
        let mut words = line.split_ascii_whitespace();
        let key = words.next().unwrap_or("");
        let args: Vec<&str> = words.collect();
        match key {
            "ply" if line_no == 1 => {}
            _ if line_no == 1 => return Err(bad(1, format!("expected `ply`, found {line:?}"))),
            "" | "comment" | "obj_info" => {}
            "format" => {
                encoding = Some(match args.first().copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::BinaryLe,
                    Some("binary_big_endian") => Encoding::BinaryBe,
                    other => return Err(bad(line_no, format!("unknown PLY format {other:?}"))),
                });
            }
            "element" => {
                let (Some(el), Some(count), 2) = (args.first(), args.get(1), args.len()) else {
                    return Err(bad(
                        line_no,
                        format!("expected `element NAME COUNT`, found {line:?}"),
                    ));
                };
                let count = count.parse().map_err(|_| {
                    bad(line_no, format!("element count {count:?} is not a number"))
                })?;
                elements.push(Element {
                    name: el.to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            "property" => {
                let el = elements
                    .last_mut()
                    .ok_or_else(|| bad(line_no, "property before any element".into()))?;
                let ty = |s: &str| {
                    Scalar::parse(s)
                        .ok_or_else(|| bad(line_no, format!("unknown property type {s:?}")))
                };
                let prop = match args.as_slice() {
                    ["list", count, item, pname] => Property::List {
                        name: pname.to_string(),
                        count: ty(count)?,
                        item: ty(item)?,
                    },
                    [t, pname] => Property::Scalar {
                        name: pname.to_string(),
                        ty: ty(t)?,
                    },
                    _ => return Err(bad(line_no, format!("malformed property line {line:?}"))),
                };
                el.props.push(prop);
            }
            "end_header" => break,
            other => return Err(bad(line_no, format!("unknown header keyword {other:?}"))),
        }
    }
    let encoding =
        encoding.ok_or_else(|| bad(line_no, "no `format` line before `end_header`".into()))?;
    Ok(Header {
        encoding,
        elements,
        body: pos,
        lines: line_no,
    })
}

/// Where values come from: binary bytes or ASCII tokens. Errors are plain strings that
/// the caller wraps with the element being read.
trait Source {
    fn scalar(&mut self, ty: Scalar) -> Result<f64, String>;
    /// Reads past one value without converting it.
    fn skip(&mut self, ty: Scalar) -> Result<(), String> {
        self.scalar(ty).map(|_| ())
    }
}

struct Binary<'a> {
    data: &'a [u8],
    pos: usize,
    big: bool,
}

impl Binary<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let end = self.pos + N;
        let bytes = self
            .data
            .get(self.pos..end)
            .ok_or_else(|| format!("data ends at byte {}", self.data.len()))?;
        self.pos = end;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        if self.big {
            out.reverse();
        }
        Ok(out)
    }
}

impl Source for Binary<'_> {
    fn scalar(&mut self, ty: Scalar) -> Result<f64, String> {
        Ok(match ty {
            Scalar::I8 => i8::from_le_bytes(self.take()?) as f64,
            Scalar::U8 => u8::from_le_bytes(self.take()?) as f64,
            Scalar::I16 => i16::from_le_bytes(self.take()?) as f64,
            Scalar::U16 => u16::from_le_bytes(self.take()?) as f64,
            Scalar::I32 => i32::from_le_bytes(self.take()?) as f64,
            Scalar::U32 => u32::from_le_bytes(self.take()?) as f64,
            Scalar::F32 => f32::from_le_bytes(self.take()?) as f64,
            Scalar::F64 => f64::from_le_bytes(self.take()?),
        })
    }

    fn skip(&mut self, ty: Scalar) -> Result<(), String> {
        let end = self.pos + ty.size();
        if end > self.data.len() {
            return Err(format!("data ends at byte {}", self.data.len()));
        }
        self.pos = end;
        Ok(())
    }
}

struct Ascii<'a> {
    data: &'a [u8],
    pos: usize,
    line: usize,
}

impl Source for Ascii<'_> {
    fn scalar(&mut self, ty: Scalar) -> Result<f64, String> {
        while let Some(&b) = self.data.get(self.pos) {
            if !b.is_ascii_whitespace() {
                break;
            }
            if b == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while self
            .data
            .get(self.pos)
            .is_some_and(|b| !b.is_ascii_whitespace())
        {
            self.pos += 1;
        }
        if start == self.pos {
            return Err(format!("text ends at line {}", self.line));
        }
        let tok = std::str::from_utf8(&self.data[start..self.pos]).unwrap_or("?");
        let v: f64 = tok
            .parse()
            .map_err(|_| format!("line {}: {tok:?} is not a number", self.line))?;
        if !ty.is_float() && v.fract() != 0.0 {
            return Err(format!("line {}: {tok:?} is not an integer", self.line));
        }
        Ok(v)
    }
}

/// Which vertex properties feed which mesh attribute.
#[derive(Default)]
struct VertexMap {
    pos: [Option<usize>; 3],
    normal: [Option<usize>; 3],
    color: [Option<usize>; 3],
}

/// Parses a PLY file from bytes; `name` appears in every error.
pub fn parse_ply(data: &[u8], name: &str) -> Result<Mesh, MeshError> {
    let header = parse_header(data, name)?;
    let body = &data[header.body..];
    match header.encoding {
        Encoding::Ascii => {
            let mut src = Ascii {
                data: body,
                pos: 0,
                line: header.lines + 1,
            };
            read_body(&header, &mut src, name)
        }
        Encoding::BinaryLe | Encoding::BinaryBe => {
            let mut src = Binary {
                data,
                pos: header.body,
                big: header.encoding == Encoding::BinaryBe,
            };
            read_body(&header, &mut src, name)
        }
    }
}

fn read_body(header: &Header, src: &mut dyn Source, name: &str) -> Result<Mesh, MeshError> {
    let mut mesh = Mesh::default();
    let mut saw_vertex = false;
    let mut saw_face = false;
    // Raw faces (indices validated once all elements are read) with their source face.
    let mut faces: Vec<([u32; 3], usize)> = Vec::new();
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    // Caps on pre-allocation, so that a lying header cannot exhaust memory.
    let cap = |n: usize| n.min(1 << 20);
    for el in &header.elements {
        let trunc = |i: usize, e: String| MeshError::Truncated {
            name: name.into(),
            what: format!("element `{}` {} of {}: {e}", el.name, i, el.count),
        };
        let is_vertex = el.name == "vertex" && !saw_vertex;
        let is_face = el.name == "face" && !saw_face;
        if is_vertex {
            saw_vertex = true;
            let mut map = VertexMap::default();
            for (pi, p) in el.props.iter().enumerate() {
                let Property::Scalar { .. } = p else { continue };
                let slot = match p.name() {
                    "x" => &mut map.pos[0],
                    "y" => &mut map.pos[1],
                    "z" => &mut map.pos[2],
                    "nx" => &mut map.normal[0],
                    "ny" => &mut map.normal[1],
                    "nz" => &mut map.normal[2],
                    "red" | "r" | "diffuse_red" => &mut map.color[0],
                    "green" | "g" | "diffuse_green" => &mut map.color[1],
                    "blue" | "b" | "diffuse_blue" => &mut map.color[2],
                    _ => continue,
                };
                *slot = Some(pi);
            }
            if map.pos.iter().any(Option::is_none) {
                return Err(MeshError::Malformed {
                    name: name.into(),
                    message: "element `vertex` lacks scalar x, y or z properties".into(),
                });
            }
            let has_n = map.normal.iter().all(Option::is_some);
            let has_c = map.color.iter().all(Option::is_some);
            mesh.vertices.reserve(cap(el.count));
            let mut vals = vec![0.0f64; el.props.len()];
            for i in 0..el.count {
                for (pi, p) in el.props.iter().enumerate() {
                    match p {
                        Property::Scalar { ty, .. } => {
                            vals[pi] = src.scalar(*ty).map_err(|e| trunc(i, e))?;
                        }
                        Property::List { count, item, .. } => {
                            skip_list(src, *count, *item).map_err(|e| trunc(i, e))?;
                        }
                    }
                }
                let get = |slot: [Option<usize>; 3]| {
                    Vec3::from_array(slot.map(|s| s.map_or(0.0, |k| vals[k] as f32)))
                };
                let v = get(map.pos);
                if !v.is_finite() {
                    return Err(MeshError::NonFinite {
                        name: name.into(),
                        index: i,
                    });
                }
                mesh.vertices.push(v);
                if has_n {
                    normals.push(get(map.normal));
                }
                if has_c {
                    colors.push(map.color.map(|s| {
                        let k = s.unwrap_or(0);
                        let c = vals[k];
                        let c = match &el.props[k] {
                            Property::Scalar { ty, .. } if ty.is_float() => c * 255.0,
                            _ => c,
                        };
                        c.round().clamp(0.0, 255.0) as u8
                    }));
                }
            }
            if has_n {
                mesh.normals = Some(std::mem::take(&mut normals));
            }
            if has_c {
                mesh.colors = Some(std::mem::take(&mut colors));
            }
        } else if is_face {
            saw_face = true;
            let list = el.props.iter().position(|p| {
                matches!(p, Property::List { .. })
                    && matches!(p.name(), "vertex_indices" | "vertex_index")
            });
            let Some(list) = list else {
                return Err(MeshError::Malformed {
                    name: name.into(),
                    message:
                        "element `face` has no list property `vertex_indices` or `vertex_index`"
                            .into(),
                });
            };
            faces.reserve(cap(el.count));
            let mut poly: Vec<i64> = Vec::new();
            for i in 0..el.count {
                for (pi, p) in el.props.iter().enumerate() {
                    match p {
                        Property::Scalar { ty, .. } => src.skip(*ty).map_err(|e| trunc(i, e))?,
                        Property::List { count, item, .. } if pi == list => {
                            let n = list_len(src, *count).map_err(|e| trunc(i, e))?;
                            poly.clear();
                            for _ in 0..n {
                                let v = src.scalar(*item).map_err(|e| trunc(i, e))?;
                                poly.push(v as i64);
                            }
                            if let Some(&bad) = poly.iter().find(|&&v| v < 0 || v > u32::MAX as i64)
                            {
                                return Err(MeshError::FaceIndex {
                                    name: name.into(),
                                    face: i,
                                    index: bad,
                                    vertex_count: mesh.vertices.len(),
                                });
                            }
                            for k in 1..poly.len().saturating_sub(1) {
                                let tri = [poly[0], poly[k], poly[k + 1]].map(|v| v as u32);
                                faces.push((tri, i));
                            }
                        }
                        Property::List { count, item, .. } => {
                            skip_list(src, *count, *item).map_err(|e| trunc(i, e))?;
                        }
                    }
                }
            }
        } else {
            for i in 0..el.count {
                for p in &el.props {
                    match p {
                        Property::Scalar { ty, .. } => src.skip(*ty).map_err(|e| trunc(i, e))?,
                        Property::List { count, item, .. } => {
                            skip_list(src, *count, *item).map_err(|e| trunc(i, e))?;
                        }
                    }
                }
            }
        }
    }
    if !saw_vertex {
        return Err(MeshError::Malformed {
            name: name.into(),
            message: "no `vertex` element".into(),
        });
    }
    let n = mesh.vertices.len();
    if let Some((tri, face)) = faces
        .iter()
        .find(|(t, _)| t.iter().any(|&v| v as usize >= n))
    {
        let bad = tri.iter().copied().find(|&v| v as usize >= n).unwrap_or(0);
        return Err(MeshError::FaceIndex {
            name: name.into(),
            face: *face,
            index: bad as i64,
            vertex_count: n,
        });
    }
    mesh.faces = faces.into_iter().map(|(t, _)| t).collect();
    if mesh.faces.is_empty() {
        return Err(MeshError::Empty { name: name.into() });
    }
    Ok(mesh)
}

fn list_len(src: &mut dyn Source, count: Scalar) -> Result<usize, String> {
    let n = src.scalar(count)?;
    if !(0.0..=1e9).contains(&n) {
        return Err(format!("list length {n} is not a valid count"));
    }
    Ok(n as usize)
}

fn skip_list(src: &mut dyn Source, count: Scalar, item: Scalar) -> Result<(), String> {
    let n = list_len(src, count)?;
    for _ in 0..n {
        src.skip(item)?;
    }
    Ok(())
}

/// Encodes `mesh` as binary little-endian PLY: float `x y z`, float `nx ny nz` when the
/// mesh has normals, uchar `red green blue` when it has colours, and faces as
/// `list uchar int vertex_indices`.
pub fn write_ply(mesh: &Mesh) -> Vec<u8> {
    let mut header = String::from("ply\nformat binary_little_endian 1.0\ncomment dcspose\n");
    header += &format!("element vertex {}\n", mesh.vertices.len());
    header += "property float x\nproperty float y\nproperty float z\n";
    if mesh.normals.is_some() {
        header += "property float nx\nproperty float ny\nproperty float nz\n";
    }
    if mesh.colors.is_some() {
        header += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    }
    header += &format!("element face {}\n", mesh.faces.len());
    header += "property list uchar int vertex_indices\nend_header\n";
    let mut out = header.into_bytes();
    out.reserve(mesh.vertices.len() * 27 + mesh.faces.len() * 13);
    for (i, v) in mesh.vertices.iter().enumerate() {
        for c in v.to_array() {
            out.extend_from_slice(&c.to_le_bytes());
        }
        if let Some(n) = mesh.normals.as_ref().and_then(|n| n.get(i)) {
            for c in n.to_array() {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        if let Some(c) = mesh.colors.as_ref().and_then(|c| c.get(i)) {
            out.extend_from_slice(c);
        }
    }
    for f in &mesh.faces {
        out.push(3);
        for &i in f {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASCII_QUAD: &str = "ply\nformat ascii 1.0\ncomment a unit square and a tag\n\
        element vertex 4\nproperty double x\nproperty double y\nproperty float z\n\
        property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n\
        element face 1\nproperty list uchar uint vertex_index\nproperty int flags\n\
        element tag 1\nproperty list int short stuff\nend_header\n\
        0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n1 1 0 0 0 255 255\n0 1 0 1 2 3 4\n\
        4 0 1 2 3 7\n3 1 2 3\n";

    #[test]
    fn ascii_quad_with_colours_and_extra_element() {
        let m = parse_ply(ASCII_QUAD.as_bytes(), "quad.ply").unwrap();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(m.colors.as_ref().unwrap()[1], [0, 255, 0]);
        assert!(m.normals.is_none());
    }

    #[test]
    fn binary_round_trip_and_big_endian() {
        let mut m = super::super::primitives::uv_sphere(7.0, 6, 9);
        m.colors = Some((0..m.vertices.len()).map(|i| [i as u8, 2, 3]).collect());
        let bytes = write_ply(&m);
        let back = parse_ply(&bytes, "rt.ply").unwrap();
        assert_eq!(back, m);

        // The same data in big-endian, with short indices and a uint count.
        let mut be = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\n\
            property float32 x\nproperty float32 y\nproperty float32 z\n\
            element face 1\nproperty list uint8 int16 vertex_indices\nend_header\n"
            .to_vec();
        for v in [[0.0f32, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, -1.5]] {
            for c in v {
                be.extend_from_slice(&c.to_be_bytes());
            }
        }
        be.push(3);
        for i in [0i16, 1, 2] {
            be.extend_from_slice(&i.to_be_bytes());
        }
        let t = parse_ply(&be, "be.ply").unwrap();
        assert_eq!(t.vertices[2], Vec3::new(0.0, 3.0, -1.5));
        assert_eq!(t.faces, vec![[0, 1, 2]]);
    }

    #[test]
    fn errors_name_the_file_and_the_problem() {
        let msg = |s: &str| parse_ply(s.as_bytes(), "bad.ply").unwrap_err().to_string();
        let e = msg(&ASCII_QUAD.replace("4 0 1 2 3 7", "4 0 1 2 9 7"));
        assert!(
            e.contains("bad.ply") && e.contains("face 0") && e.contains("vertex 9"),
            "{e}"
        );
        let e = msg(&ASCII_QUAD.replace("property double y", "property doubel y"));
        assert!(e.contains("line 6") && e.contains("doubel"), "{e}");
        let e = msg(&ASCII_QUAD[..ASCII_QUAD.len() - 13]);
        assert!(
            e.contains("truncated") && e.contains("element `face`"),
            "{e}"
        );
        let e = msg(&ASCII_QUAD.replace("1 1 0 0 0 255 255", "1 nan 0 0 0 255 255"));
        assert!(e.contains("vertex 2") && e.contains("NaN"), "{e}");
        let e = msg(&ASCII_QUAD.replace("ascii", "utf8"));
        assert!(e.contains("line 2") && e.contains("utf8"), "{e}");
        let e = msg("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n");
        assert!(e.contains("end_header"), "{e}");
    }
}
