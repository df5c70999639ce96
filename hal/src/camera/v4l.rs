//! The V4L2 camera (feature `v4l`): colour from a Video4Linux2 capture node in YUYV or
//! MJPEG (converted with [`super::convert`]), and depth from a second node where the
//! device exposes `Z16` (RealSense-style cameras do, on their own node).
//!
//! Limits, by design of V4L2: there are no intrinsics (they come from the spec, else a
//! 60 degree horizontal FOV guess), depth is *not* registered to colour (it is used as
//! delivered, at the same size, or is all zero = invalid when no depth node is given),
//! and colour and depth are paired by taking the next frame of each, not by timestamps.
//! Rows must be unpadded (stride = width x bytes per pixel). Each grab waits up to 2 s
//! per node; `ENODEV` (unplugged) is reported as [`ErrorKind::Disconnected`].

use super::any::V4lSpec;
use super::convert::{mjpeg_to_rgb, yuyv_to_rgb, z16_to_depth, ConvertError};
use super::{Camera, ErrorKind, ErrorType, FrameFormat, RgbdFrame};
use crate::{Clock, MonotonicClock};
use dcspose_vision::Intrinsics;
use std::path::{Path, PathBuf};
use std::time::Duration;
use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

const WAIT: Duration = Duration::from_secs(2);
const ENODEV: i32 = 19;

/// What went wrong with a V4L2 device.
#[derive(Debug, thiserror::Error)]
pub enum V4lError {
    /// A device call failed.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The device node.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The device offers no usable format.
    #[error("{path}: {message}")]
    Format {
        /// The device node.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A frame did not convert.
    #[error("{path}: {source}")]
    Convert {
        /// The device node.
        path: PathBuf,
        /// The conversion error.
        #[source]
        source: ConvertError,
    },
}

impl super::Error for V4lError {
    fn kind(&self) -> ErrorKind {
        match self {
            V4lError::Io { source, what, .. } => {
                if source.raw_os_error() == Some(ENODEV) {
                    ErrorKind::Disconnected
                } else if source.kind() == std::io::ErrorKind::TimedOut {
                    ErrorKind::Timeout
                } else if *what == "open" {
                    ErrorKind::NotFound
                } else {
                    ErrorKind::Other
                }
            }
            V4lError::Format { .. } | V4lError::Convert { .. } => ErrorKind::Format,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Colour {
    Yuyv,
    Mjpeg,
}

struct Node {
    path: PathBuf,
    // The stream keeps the device's handle alive (an `Arc` inside), the device too.
    stream: Stream<'static>,
    _device: Device,
}

impl Node {
    fn open(
        path: &Path,
        want: &[FourCC],
        size: Option<(u32, u32)>,
    ) -> Result<(Self, v4l::Format), V4lError> {
        let io = |what| {
            let path = path.to_path_buf();
            move |source| V4lError::Io { path, what, source }
        };
        let device = Device::with_path(path).map_err(io("open"))?;
        let mut fmt = device.format().map_err(io("read format"))?;
        if let Some((w, h)) = size {
            fmt.width = w;
            fmt.height = h;
        }
        let mut chosen = None;
        for &fourcc in want {
            fmt.fourcc = fourcc;
            let got = device.set_format(&fmt).map_err(io("set format"))?;
            if got.fourcc == fourcc {
                chosen = Some(got);
                break;
            }
        }
        let fmt = chosen.ok_or_else(|| V4lError::Format {
            path: path.into(),
            message: format!("device offers none of the formats {want:?}"),
        })?;
        if size.is_some_and(|s| s != (fmt.width, fmt.height)) {
            return Err(V4lError::Format {
                path: path.into(),
                message: format!(
                    "asked for {size:?}, device gives {}x{}",
                    fmt.width, fmt.height
                ),
            });
        }
        let mut stream =
            Stream::with_buffers(&device, Type::VideoCapture, 4).map_err(io("map buffers"))?;
        stream.set_timeout(WAIT);
        Ok((
            Node {
                path: path.into(),
                stream,
                _device: device,
            },
            fmt,
        ))
    }

    fn next(&mut self) -> Result<(&[u8], Duration), V4lError> {
        let path = &self.path;
        let (buf, meta) = self.stream.next().map_err(|source| V4lError::Io {
            path: path.clone(),
            what: "capture",
            source,
        })?;
        let used = (meta.bytesused as usize).min(buf.len());
        let ts = Duration::from_secs(meta.timestamp.sec.max(0) as u64)
            + Duration::from_micros(meta.timestamp.usec.max(0) as u64);
        Ok((&buf[..used], ts))
    }
}

/// An open V4L2 colour (and optional depth) camera.
pub struct V4lCamera<C: Clock = MonotonicClock> {
    colour: Node,
    colour_format: Colour,
    depth: Option<Node>,
    format: FrameFormat,
    clock: C,
    seq: u64,
}

impl<C: Clock> std::fmt::Debug for V4lCamera<C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4lCamera")
            .field("colour", &self.colour.path)
            .field("depth", &self.depth.as_ref().map(|d| &d.path))
            .field("format", &self.format)
            .finish_non_exhaustive()
    }
}

impl V4lCamera<MonotonicClock> {
    /// Opens the camera `spec` describes.
    pub fn open(spec: &V4lSpec) -> Result<Self, V4lError> {
        Self::open_with_clock(spec, MonotonicClock)
    }
}

impl<C: Clock> V4lCamera<C> {
    /// Opens the camera, stamping frames on `clock`.
    pub fn open_with_clock(spec: &V4lSpec, clock: C) -> Result<Self, V4lError> {
        let (yuyv, mjpg) = (FourCC::new(b"YUYV"), FourCC::new(b"MJPG"));
        let (colour, cf) = Node::open(&spec.device, &[yuyv, mjpg], spec.size)?;
        let colour_format = if cf.fourcc == yuyv {
            Colour::Yuyv
        } else {
            Colour::Mjpeg
        };
        if colour_format == Colour::Yuyv && cf.stride != cf.width * 2 {
            return Err(V4lError::Format {
                path: spec.device.clone(),
                message: format!(
                    "YUYV rows are padded (stride {} for width {})",
                    cf.stride, cf.width
                ),
            });
        }
        let (w, h) = (cf.width, cf.height);
        let depth = match &spec.depth_device {
            Some(p) => {
                let (node, df) = Node::open(p, &[FourCC::new(b"Z16 ")], Some((w, h)))?;
                if df.stride != w * 2 {
                    return Err(V4lError::Format {
                        path: p.clone(),
                        message: format!(
                            "Z16 rows are padded (stride {} for width {w})",
                            df.stride
                        ),
                    });
                }
                Some(node)
            }
            None => None,
        };
        let [fx, fy, cx, cy] = spec.intrinsics.unwrap_or_else(|| {
            let f = f64::from(w) / 2.0 / (30f64.to_radians()).tan();
            [f, f, (f64::from(w) - 1.0) / 2.0, (f64::from(h) - 1.0) / 2.0]
        });
        Ok(Self {
            colour,
            colour_format,
            depth,
            format: FrameFormat {
                intrinsics: Intrinsics::new(fx, fy, cx, cy, w, h),
                depth_scale: spec.depth_scale,
            },
            clock,
            seq: 0,
        })
    }
}

impl<C: Clock> ErrorType for V4lCamera<C> {
    type Error = V4lError;
}

impl<C: Clock> Camera for V4lCamera<C> {
    fn format(&self) -> FrameFormat {
        self.format
    }

    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), V4lError> {
        let (w, h) = (self.format.width(), self.format.height());
        frame.ensure_size(w, h);
        let convert = |path: &Path| {
            let path = path.to_path_buf();
            move |source| V4lError::Convert { path, source }
        };
        let path = self.colour.path.clone();
        let colour_format = self.colour_format;
        let (buf, ts) = self.colour.next()?;
        match colour_format {
            Colour::Yuyv => yuyv_to_rgb(buf, w, h, &mut frame.rgb.data),
            Colour::Mjpeg => mjpeg_to_rgb(buf, w, h, &mut frame.rgb.data),
        }
        .map_err(convert(&path))?;
        match &mut self.depth {
            Some(node) => {
                let path = node.path.clone();
                let (buf, _) = node.next()?;
                z16_to_depth(buf, w, h, self.format.depth_scale, &mut frame.depth.data)
                    .map_err(convert(&path))?;
            }
            None => frame.depth.data.fill(0.0),
        }
        frame.seq = self.seq;
        frame.timestamp = self.clock.now();
        frame.source_timestamp = Some(ts);
        frame.intrinsics = self.format.intrinsics;
        frame.depth_scale = self.format.depth_scale;
        self.seq += 1;
        Ok(())
    }
}
