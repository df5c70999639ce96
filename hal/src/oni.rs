//! The ONI container writer: turns recorded RGB-D frames into an `.oni` file that
//! OpenNI2's own file player (`libOniFile`) plays, so the OpenNI2 backend can be tested
//! without a camera. Pure Rust, always built.
//!
//! # Format (as OpenNI2 2.2 writes and reads it; see docs/oni.md)
//! Little-endian, packed. A 24-byte file header (`"NI10"`, version 1.0.1.0, the largest
//! frame timestamp, the largest node id), then records. Every record starts with a
//! 28-byte header: magic `"NIR\0"`, record type, node id, `fields_size` (the header
//! itself plus the record's fields), `payload_size`, and the position of the record it
//! "undoes" (the previous record of the same property or stream; 0 for none).
//!
//! Written here, in this order: for node 1 (depth, `"Depth"`), node 2 (colour,
//! `"Image"`) and node 3 (a 1x1 `"IR"` pacing node, see [`PACE_NODE`]): NODE_ADDED (codec `"NONE"`, frame count, min/max timestamp, seek-table
//! position; patched at [`OniWriter::finish`]), the stream properties the player reads
//! (`xnMapOutputMode`, `oniPixelFormat`, `xnFOV`, `xnCropping`, `oniRequiredFrameSize`,
//! ...) and NODE_STATE_READY; then NODE_DATA_BEGIN for each; then one NEW_DATA record per
//! stream and frame (timestamp in microseconds, frame id from 1, raw pixels as payload);
//! at the end the pacing node's one frame, NODE_REMOVED and SEEK_TABLE per node and one
//! END record.

use dcspose_bop::scene::SceneDir;
use dcspose_bop::{images, BopError};
use dcspose_vision::Intrinsics;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// File magic.
pub const FILE_MAGIC: [u8; 4] = *b"NI10";
/// Format version written (major, minor, maintenance, build): the newest the player reads.
pub const FILE_VERSION: (u8, u8, u16, u32) = (1, 0, 1, 0);
/// Size of the file header in bytes.
pub const FILE_HEADER_SIZE: usize = 24;
/// Record magic (`"NIR\0"` little-endian).
pub const RECORD_MAGIC: u32 = 0x0052_494E;
/// Size of a record header in bytes.
pub const RECORD_HEADER_SIZE: usize = 28;
/// Size of one seek-table entry (timestamp u64, configuration id u32, position u64).
pub const SEEK_ENTRY_SIZE: usize = 20;
/// The uncompressed codec id, `"NONE"` as a little-endian u32.
pub const CODEC_NONE: u32 = u32::from_le_bytes(*b"NONE");
/// The largest frame the player's buffer holds (1600 x 1200 x 3 bytes).
pub const MAX_FRAME_BYTES: usize = 1600 * 1200 * 3;

/// Node id of the depth stream.
pub const DEPTH_NODE: u32 = 1;
/// Node id of the colour stream.
pub const COLOR_NODE: u32 = 2;
/// Node id of the pacing stream: a 1x1 IR node with one frame one period after the
/// last, so that the player waits a frame period before it rewinds (otherwise the
/// first frame follows the last at once and overwrites it before a reader gets it).
pub const PACE_NODE: u32 = 3;
/// All nodes written, in order.
pub const NODES: [u32; 3] = [DEPTH_NODE, COLOR_NODE, PACE_NODE];

/// Record types of the ONI format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum RecordType {
    /// An integer property (u64 value).
    IntProperty = 0x03,
    /// A floating-point property (f64 value).
    RealProperty = 0x04,
    /// A property of any bytes.
    GeneralProperty = 0x06,
    /// A node (stream) is gone.
    NodeRemoved = 0x07,
    /// A node's data starts.
    NodeDataBegin = 0x08,
    /// A node's properties are complete.
    NodeStateReady = 0x09,
    /// One frame.
    NewData = 0x0A,
    /// End of the recording.
    End = 0x0B,
    /// A node (stream) is added (the 1.0.1.0 layout, with seek-table position).
    NodeAdded = 0x0D,
    /// A node's seek table.
    SeekTable = 0x0E,
}

/// OpenNI2 pixel formats.
const ONI_PIXEL_FORMAT_DEPTH_1_MM: u64 = 100;
const ONI_PIXEL_FORMAT_RGB888: u64 = 200;
const ONI_PIXEL_FORMAT_GRAY16: u64 = 203;
/// OpenNI 1 pixel formats (`xnPixelFormat`) and their `xnSupportedPixelFormats` bits.
const XN_PIXEL_FORMAT_RGB24: u64 = 1;
const XN_PIXEL_FORMAT_GRAYSCALE_16_BIT: u64 = 4;

/// How one node is described: name, OpenNI 1 node type, bytes per pixel, OpenNI 1 and
/// OpenNI2 pixel formats.
struct NodeKind {
    name: &'static str,
    node_type: u32,
    bpp: usize,
    xn_format: u64,
    oni_format: u64,
}

fn node_kind(node: u32) -> NodeKind {
    match node {
        DEPTH_NODE => NodeKind {
            name: "Depth",
            node_type: 2,
            bpp: 2,
            xn_format: XN_PIXEL_FORMAT_GRAYSCALE_16_BIT,
            oni_format: ONI_PIXEL_FORMAT_DEPTH_1_MM,
        },
        COLOR_NODE => NodeKind {
            name: "Image",
            node_type: 3,
            bpp: 3,
            xn_format: XN_PIXEL_FORMAT_RGB24,
            oni_format: ONI_PIXEL_FORMAT_RGB888,
        },
        _ => NodeKind {
            name: "IR",
            node_type: 5,
            bpp: 2,
            xn_format: XN_PIXEL_FORMAT_GRAYSCALE_16_BIT,
            oni_format: ONI_PIXEL_FORMAT_GRAY16,
        },
    }
}

/// What went wrong writing an ONI file.
#[derive(Debug, thiserror::Error)]
pub enum OniError {
    /// Writing or seeking the output failed.
    #[error("{path}: {error}")]
    Io {
        /// The output file (`<stream>` when writing to a caller's stream).
        path: PathBuf,
        /// The I/O error (in the message, not a `source()`, so that `{:#}` prints it once).
        error: std::io::Error,
    },
    /// A frame's buffers do not match the stream size.
    #[error("{path}: frame {frame}: {what} has {got} pixels, expected {want} ({width}x{height})")]
    FrameSize {
        /// The output file.
        path: PathBuf,
        /// The frame index (from 0).
        frame: usize,
        /// `depth` or `colour`.
        what: &'static str,
        /// Pixels given.
        got: usize,
        /// Pixels expected.
        want: usize,
        /// Stream width.
        width: u32,
        /// Stream height.
        height: u32,
    },
    /// The stream description cannot be recorded.
    #[error("{path}: {message}")]
    Spec {
        /// The output file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Reading the scene folder failed.
    #[error(transparent)]
    Scene(#[from] BopError),
    /// The scene has no frames, or frames of different sizes.
    #[error("{path}: {message}")]
    BadScene {
        /// The scene folder or offending file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// What both streams of a recording look like.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OniStreamSpec {
    /// Width in pixels (depth and colour).
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Frames per second (the player paces playback by the frame timestamps).
    pub fps: u32,
    /// Horizontal field of view in radians.
    pub hfov: f64,
    /// Vertical field of view in radians.
    pub vfov: f64,
}

impl OniStreamSpec {
    /// The spec of a camera with intrinsics `k`: `hfov = 2 atan(w / 2 / fx)`, `vfov`
    /// alike. ONI files store no principal point: the OpenNI2 backend assumes the image
    /// centre.
    pub fn from_intrinsics(k: &Intrinsics, fps: u32) -> Self {
        let (w, h) = (f64::from(k.width), f64::from(k.height));
        Self {
            width: k.width,
            height: k.height,
            fps,
            hfov: 2.0 * (w / 2.0 / k.fx).atan(),
            vfov: 2.0 * (h / 2.0 / k.fy).atan(),
        }
    }

    /// Pixels per frame.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// The timestamp (microseconds) of frame `index` (from 0): `index * 1e6 / fps`.
    pub fn timestamp_us(&self, index: u64) -> u64 {
        index * 1_000_000 / u64::from(self.fps.max(1))
    }
}

/// Per-node bookkeeping.
#[derive(Debug, Default)]
struct NodeState {
    added_pos: u64,
    last_data_pos: u64,
    seek: Vec<(u64, u64)>,
}

/// Writes an ONI recording of one depth stream (16-bit mm) and one colour stream
/// (RGB888) to a seekable output.
#[derive(Debug)]
pub struct OniWriter<W: Write + Seek> {
    out: W,
    path: PathBuf,
    spec: OniStreamSpec,
    pos: u64,
    frames: u64,
    max_ts: u64,
    nodes: [NodeState; 3],
}

fn put_string(buf: &mut Vec<u8>, s: &str) {
    buf.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
    buf.extend_from_slice(s.as_bytes());
    buf.push(0);
}

/// One record: header plus fields (`fields_size` counts both) followed by the payload.
fn record_bytes(
    kind: RecordType,
    node: u32,
    undo: u64,
    fields: &[u8],
    payload_len: usize,
) -> Vec<u8> {
    let mut buf = Vec::with_capacity(RECORD_HEADER_SIZE + fields.len());
    buf.extend_from_slice(&RECORD_MAGIC.to_le_bytes());
    buf.extend_from_slice(&(kind as u32).to_le_bytes());
    buf.extend_from_slice(&node.to_le_bytes());
    buf.extend_from_slice(&((RECORD_HEADER_SIZE + fields.len()) as u32).to_le_bytes());
    buf.extend_from_slice(&(payload_len as u32).to_le_bytes());
    buf.extend_from_slice(&undo.to_le_bytes());
    buf.extend_from_slice(fields);
    buf
}

fn node_added_fields(node: u32, frames: u32, max_ts: u64, seek_pos: u64) -> Vec<u8> {
    let kind = node_kind(node);
    let mut f = Vec::new();
    put_string(&mut f, kind.name);
    f.extend_from_slice(&kind.node_type.to_le_bytes());
    f.extend_from_slice(&CODEC_NONE.to_le_bytes());
    f.extend_from_slice(&frames.to_le_bytes());
    f.extend_from_slice(&0u64.to_le_bytes()); // min timestamp
    f.extend_from_slice(&max_ts.to_le_bytes());
    f.extend_from_slice(&seek_pos.to_le_bytes());
    f
}

fn file_header(max_ts: u64, max_node: u32) -> [u8; FILE_HEADER_SIZE] {
    let mut h = [0u8; FILE_HEADER_SIZE];
    h[0..4].copy_from_slice(&FILE_MAGIC);
    h[4] = FILE_VERSION.0;
    h[5] = FILE_VERSION.1;
    h[6..8].copy_from_slice(&FILE_VERSION.2.to_le_bytes());
    h[8..12].copy_from_slice(&FILE_VERSION.3.to_le_bytes());
    h[12..20].copy_from_slice(&max_ts.to_le_bytes());
    h[20..24].copy_from_slice(&max_node.to_le_bytes());
    h
}

impl<W: Write + Seek> OniWriter<W> {
    /// Starts a recording on `out` (named `path` in errors): writes the file header, both
    /// nodes with their properties, and the data-begin records.
    pub fn new(out: W, path: impl Into<PathBuf>, spec: OniStreamSpec) -> Result<Self, OniError> {
        let path = path.into();
        let bad = |message: String| OniError::Spec {
            path: path.clone(),
            message,
        };
        if spec.width == 0 || spec.height == 0 || spec.width > 0xFFFF || spec.height > 0xFFFF {
            return Err(bad(format!(
                "unsupported size {}x{}",
                spec.width, spec.height
            )));
        }
        if spec.pixels() * 3 > MAX_FRAME_BYTES {
            return Err(bad(format!(
                "{}x{} colour frames exceed the player's {MAX_FRAME_BYTES}-byte buffer",
                spec.width, spec.height
            )));
        }
        if spec.fps == 0 {
            return Err(bad("fps must be at least 1".into()));
        }
        let fov_ok = |a: f64| a.is_finite() && a > 0.0 && a < std::f64::consts::PI;
        if !fov_ok(spec.hfov) || !fov_ok(spec.vfov) {
            return Err(bad(format!(
                "field of view {} x {} rad is not in (0, pi)",
                spec.hfov, spec.vfov
            )));
        }
        let mut w = Self {
            out,
            path,
            spec,
            pos: 0,
            frames: 0,
            max_ts: 0,
            nodes: Default::default(),
        };
        w.emit(&file_header(u64::MAX, PACE_NODE), &[])?;
        for node in NODES {
            w.nodes[node as usize - 1].added_pos = w.pos;
            let f = node_added_fields(node, u32::MAX, u64::MAX, 0);
            w.emit(&record_bytes(RecordType::NodeAdded, node, 0, &f, 0), &[])?;
            w.properties(node)?;
            w.emit(
                &record_bytes(RecordType::NodeStateReady, node, 0, &[], 0),
                &[],
            )?;
        }
        for node in NODES {
            let mut f = u32::MAX.to_le_bytes().to_vec();
            f.extend_from_slice(&u64::MAX.to_le_bytes());
            w.emit(
                &record_bytes(RecordType::NodeDataBegin, node, 0, &f, 0),
                &[],
            )?;
        }
        Ok(w)
    }

    /// The stream description.
    pub fn spec(&self) -> &OniStreamSpec {
        &self.spec
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    fn emit(&mut self, bytes: &[u8], payload: &[u8]) -> Result<(), OniError> {
        let io = |error| OniError::Io {
            path: self.path.clone(),
            error,
        };
        self.out.write_all(bytes).map_err(io)?;
        self.out.write_all(payload).map_err(io)?;
        self.pos += (bytes.len() + payload.len()) as u64;
        Ok(())
    }

    fn general(
        &mut self,
        node: u32,
        name: &str,
        data: &[u8],
        kind: RecordType,
    ) -> Result<(), OniError> {
        let mut f = Vec::new();
        put_string(&mut f, name);
        f.extend_from_slice(&(data.len() as u32).to_le_bytes());
        f.extend_from_slice(data);
        self.emit(&record_bytes(kind, node, 0, &f, 0), &[])
    }

    fn int(&mut self, node: u32, name: &str, value: u64) -> Result<(), OniError> {
        self.general(node, name, &value.to_le_bytes(), RecordType::IntProperty)
    }

    /// The properties OpenNI2's recorder writes for a stream, in its order.
    fn properties(&mut self, node: u32) -> Result<(), OniError> {
        let kind = node_kind(node);
        let depth = node == DEPTH_NODE;
        let (width, height) = if node == PACE_NODE {
            (1, 1)
        } else {
            (self.spec.width, self.spec.height)
        };
        let (fps, hfov, vfov) = (self.spec.fps, self.spec.hfov, self.spec.vfov);
        let pixels = width as usize * height as usize;
        let mut device = [0u8; 256];
        device[..7].copy_from_slice(b"dcspose");
        self.general(
            node,
            "oniOriginalDevice",
            &device,
            RecordType::GeneralProperty,
        )?;
        self.int(node, "oniRequiredFrameSize", (pixels * kind.bpp) as u64)?;
        self.int(node, "xnIsGenerating", 1)?;
        if depth {
            self.int(node, "xnDeviceMaxDepth", u64::from(u16::MAX))?;
        }
        let mut mode = Vec::with_capacity(12);
        for v in [width, height, fps] {
            mode.extend_from_slice(&v.to_le_bytes());
        }
        self.int(node, "xnSupportedMapOutputModesCount", 1)?;
        self.general(
            node,
            "xnSupportedMapOutputModes",
            &mode,
            RecordType::GeneralProperty,
        )?;
        self.general(node, "xnMapOutputMode", &mode, RecordType::GeneralProperty)?;
        let (xn_format, oni_format) = (kind.xn_format, kind.oni_format);
        // XnSupportedPixelFormats: one bit per format, RGB24 = bit 0 ... Grayscale16 = bit 3.
        let bits: u32 = 1 << (xn_format - 1);
        self.general(
            node,
            "xnSupportedPixelFormats",
            &bits.to_le_bytes(),
            RecordType::GeneralProperty,
        )?;
        self.int(node, "xnPixelFormat", xn_format)?;
        self.int(node, "oniPixelFormat", oni_format)?;
        let mut fov = hfov.to_le_bytes().to_vec();
        fov.extend_from_slice(&vfov.to_le_bytes());
        self.general(node, "xnFOV", &fov, RecordType::GeneralProperty)?;
        // Cropping: the player drops every frame of a stream without this property.
        self.int(node, "Cropping", 1)?;
        let mut crop = 0u32.to_le_bytes().to_vec(); // XnBool bEnabled = FALSE
        for v in [0u16, 0, width as u16, height as u16] {
            crop.extend_from_slice(&v.to_le_bytes());
        }
        self.general(node, "xnCropping", &crop, RecordType::GeneralProperty)?;
        self.int(node, "Mirror", 1)?;
        self.int(node, "xnMirror", 0)
    }

    fn new_data(&mut self, node: u32, ts: u64, payload: &[u8]) -> Result<(), OniError> {
        let frame_id = self.nodes[node as usize - 1].seek.len() as u32 + 1;
        let mut f = ts.to_le_bytes().to_vec();
        f.extend_from_slice(&frame_id.to_le_bytes());
        let state = &self.nodes[node as usize - 1];
        let rec = record_bytes(
            RecordType::NewData,
            node,
            state.last_data_pos,
            &f,
            payload.len(),
        );
        let at = self.pos;
        self.emit(&rec, payload)?;
        let state = &mut self.nodes[node as usize - 1];
        state.last_data_pos = at;
        state.seek.push((ts, at));
        Ok(())
    }

    /// Appends one frame: depth in millimetres (`0` = no measurement) and colour, both
    /// row-major at the stream size. Frame `i` (from 0) gets timestamp
    /// [`OniStreamSpec::timestamp_us`]`(i)` and frame id `i + 1`.
    pub fn write_frame(&mut self, depth_mm: &[u16], rgb: &[[u8; 3]]) -> Result<(), OniError> {
        let want = self.spec.pixels();
        for (what, got) in [("depth", depth_mm.len()), ("colour", rgb.len())] {
            if got != want {
                return Err(OniError::FrameSize {
                    path: self.path.clone(),
                    frame: self.frames as usize,
                    what,
                    got,
                    want,
                    width: self.spec.width,
                    height: self.spec.height,
                });
            }
        }
        let ts = self.spec.timestamp_us(self.frames);
        let depth: Vec<u8> = depth_mm.iter().flat_map(|d| d.to_le_bytes()).collect();
        self.new_data(DEPTH_NODE, ts, &depth)?;
        let colour: Vec<u8> = rgb.iter().flatten().copied().collect();
        self.new_data(COLOR_NODE, ts, &colour)?;
        self.frames += 1;
        self.max_ts = ts;
        Ok(())
    }

    /// Ends the recording: node-removed and seek-table records, the end record, and the
    /// frame counts, timestamps and seek-table positions patched into the node-added
    /// records and the file header. Returns the output.
    pub fn finish(mut self) -> Result<W, OniError> {
        if self.frames == 0 {
            return Err(OniError::Spec {
                path: self.path.clone(),
                message: "a recording needs at least one frame (the player rejects empty files)"
                    .into(),
            });
        }
        let pace_ts = self.spec.timestamp_us(self.frames);
        self.new_data(PACE_NODE, pace_ts, &[0, 0])?;
        let mut seek_pos = [0u64; 3];
        for node in NODES {
            let i = node as usize - 1;
            let added = self.nodes[i].added_pos;
            self.emit(
                &record_bytes(RecordType::NodeRemoved, node, added, &[], 0),
                &[],
            )?;
            seek_pos[i] = self.pos;
            let mut table = vec![0u8; SEEK_ENTRY_SIZE]; // entry 0: frames count from 1
            for &(ts, at) in &self.nodes[i].seek {
                table.extend_from_slice(&ts.to_le_bytes());
                table.extend_from_slice(&0u32.to_le_bytes()); // configuration id
                table.extend_from_slice(&at.to_le_bytes());
            }
            let rec = record_bytes(RecordType::SeekTable, node, 0, &[], table.len());
            self.emit(&rec, &table)?;
        }
        self.emit(&record_bytes(RecordType::End, 0, 0, &[], 0), &[])?;
        let (frames, max_ts) = (self.frames as u32, self.max_ts);
        let max_ts_of = |node| if node == PACE_NODE { pace_ts } else { max_ts };
        let path = self.path.clone();
        let io = |error| OniError::Io {
            path: path.clone(),
            error,
        };
        for node in NODES {
            let i = node as usize - 1;
            let n = if node == PACE_NODE { 1 } else { frames };
            let f = node_added_fields(node, n, max_ts_of(node), seek_pos[i]);
            let rec = record_bytes(RecordType::NodeAdded, node, 0, &f, 0);
            self.out
                .seek(SeekFrom::Start(self.nodes[i].added_pos))
                .map_err(io)?;
            self.out.write_all(&rec).map_err(io)?;
        }
        self.out.seek(SeekFrom::Start(0)).map_err(io)?;
        self.out
            .write_all(&file_header(pace_ts, PACE_NODE))
            .map_err(io)?;
        self.out.seek(SeekFrom::Start(self.pos)).map_err(io)?;
        self.out.flush().map_err(io)?;
        Ok(self.out)
    }
}

/// What [`record_scene`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordSummary {
    /// Frames written (image-id order).
    pub frames: usize,
    /// The stream description.
    pub spec: OniStreamSpec,
    /// File size in bytes.
    pub bytes: u64,
    /// Depth pixels clamped to 65535 mm.
    pub clamped: u64,
}

/// Converts depth in millimetres to the ONI's 16-bit millimetres: rounded, `0` stays
/// "no measurement", values past 65535 mm are clamped (counted in the return value).
pub fn depth_to_mm16(depth: &[f32], out: &mut Vec<u16>) -> u64 {
    out.clear();
    let mut clamped = 0;
    out.extend(depth.iter().map(|&d| {
        let v = f64::from(d).round();
        if v.is_nan() || v <= 0.0 {
            0
        } else if v > 65535.0 {
            clamped += 1;
            u16::MAX
        } else {
            v as u16
        }
    }));
    clamped
}

/// Records the BOP scene folder `scene` (`scene_camera.json`, `rgb/`, `depth/`) as the
/// ONI file `out` at `fps`, frames in image-id order; the field of view comes from the
/// first image's `cam_K`.
pub fn record_scene(scene: &Path, out: &Path, fps: u32) -> Result<RecordSummary, OniError> {
    let dir = SceneDir::new(scene);
    let cameras = dir.read_camera()?;
    let Some((_, first)) = cameras.iter().next() else {
        return Err(OniError::BadScene {
            path: scene.into(),
            message: "scene_camera.json lists no images".into(),
        });
    };
    let first = first.clone();
    let file = std::fs::File::create(out).map_err(|error| OniError::Io {
        path: out.into(),
        error,
    })?;
    let mut writer: Option<OniWriter<std::io::BufWriter<std::fs::File>>> = None;
    let mut file = Some(std::io::BufWriter::new(file));
    let (mut depth16, mut clamped) = (Vec::new(), 0);
    for (&im_id, cam) in &cameras {
        let rgb_path = dir.rgb_existing(im_id);
        let rgb = images::read_rgb(&rgb_path)?;
        let depth_path = dir.depth(im_id);
        let depth = images::read_depth(&depth_path, cam.depth_scale)?;
        let w = match writer.as_mut() {
            Some(w) => w,
            None => {
                let k = first.intrinsics(rgb.width, rgb.height);
                let spec = OniStreamSpec::from_intrinsics(&k, fps);
                let f = file.take().ok_or_else(|| OniError::BadScene {
                    path: out.into(),
                    message: "output already taken".into(),
                })?;
                writer.insert(OniWriter::new(f, out, spec)?)
            }
        };
        let spec = *w.spec();
        for (path, iw, ih) in [
            (&rgb_path, rgb.width, rgb.height),
            (&depth_path, depth.width, depth.height),
        ] {
            if (iw, ih) != (spec.width, spec.height) {
                return Err(OniError::BadScene {
                    path: path.clone(),
                    message: format!(
                        "image is {iw}x{ih}, expected {}x{} like the first frame",
                        spec.width, spec.height
                    ),
                });
            }
        }
        clamped += depth_to_mm16(&depth.data, &mut depth16);
        w.write_frame(&depth16, &rgb.data)?;
    }
    let Some(w) = writer else {
        return Err(OniError::BadScene {
            path: scene.into(),
            message: "scene has no frames".into(),
        });
    };
    let (frames, spec) = (w.frames() as usize, *w.spec());
    let mut buf = w.finish()?;
    let bytes = buf.stream_position().map_err(|error| OniError::Io {
        path: out.into(),
        error,
    })?;
    Ok(RecordSummary {
        frames,
        spec,
        bytes,
        clamped,
    })
}

#[cfg(test)]
mod tests;
