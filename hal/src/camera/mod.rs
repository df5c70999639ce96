//! The camera interface: one trait for a synchronised, registered RGB-D source, the frame
//! it fills, the error kinds every backend maps to, and a fixed-size frame pool.
//!
//! # Contract
//! - [`Camera::format`] says, once the camera is open, what every frame will look like
//!   (size, intrinsics, depth scale). Allocate frames for it at start-up with
//!   [`RgbdFrame::for_format`] or a [`FramePool`].
//! - [`Camera::grab_into`] fills a caller-owned [`RgbdFrame`]. When the frame already has
//!   the camera's size (it came from the pool), grabbing allocates nothing; a frame of
//!   another size is resized first (allocating once).
//! - Depth is registered to colour (pixel `(u, v)` of `depth` is pixel `(u, v)` of `rgb`)
//!   and given in millimetres, `0.0` meaning "no measurement".
//! - Errors say what went wrong through [`Error::kind`]; a caller reacts to the kind
//!   (reconnect on [`ErrorKind::Disconnected`], stop on [`ErrorKind::EndOfStream`]) and
//!   prints the error itself for people.
//!
//! # Backends
//! - [`replay`]: a recorded BOP scene folder (always built; the tests' camera).
//! - [`reconnect`]: a wrapper that reopens a camera after it disconnects, with back-off.
//! - `openni2` (feature `openni2`): OpenNI2 devices and `.oni` recordings.
//! - `v4l` (feature `v4l`): Video4Linux2 colour (and Z16 depth where exposed); the pure
//!   pixel conversions it uses are in [`convert`].
//! - [`any`]: [`AnyCamera`], the enum the daemon holds, dispatching to one of them.

pub mod any;
pub mod convert;
#[cfg(feature = "openni2")]
pub mod openni2;
mod pool;
pub mod reconnect;
pub mod replay;
#[cfg(feature = "v4l")]
pub mod v4l;

pub use any::{AnyCamera, AnyCameraError, CameraSpec, V4lSpec};
pub use pool::{FramePool, PooledFrame};

use dcspose_vision::{DepthImage, Intrinsics, RgbImage};
use std::time::Duration;

/// What a camera error means to the caller, whatever the backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device went away (unplugged, driver reset, stopped delivering); reopening may help.
    Disconnected,
    /// No frame arrived in time; the device is still there.
    Timeout,
    /// The device or file delivered something of the wrong shape or encoding.
    Format,
    /// A recording has no more frames (replay without looping).
    EndOfStream,
    /// Opening failed because the device or file does not exist or cannot be accessed.
    NotFound,
    /// Anything else.
    Other,
}

impl std::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ErrorKind::Disconnected => "camera disconnected",
            ErrorKind::Timeout => "camera timed out",
            ErrorKind::Format => "camera frame format error",
            ErrorKind::EndOfStream => "end of recording",
            ErrorKind::NotFound => "camera not found",
            ErrorKind::Other => "camera error",
        })
    }
}

/// A camera error: any error type that can say which [`ErrorKind`] it is.
pub trait Error: std::error::Error + Send + Sync + 'static {
    /// The kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for std::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// The error type of a camera (embedded-hal's `ErrorType` pattern).
pub trait ErrorType {
    /// The backend's error.
    type Error: Error;
}

impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}

/// What every frame of an open camera looks like.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameFormat {
    /// Image size and pinhole parameters of the (registered) colour camera.
    pub intrinsics: Intrinsics,
    /// Millimetres per raw depth unit of the source (already applied to [`RgbdFrame::depth`]).
    pub depth_scale: f64,
}

impl FrameFormat {
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.intrinsics.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.intrinsics.height
    }
}

/// One synchronised, registered RGB-D frame in a caller-owned buffer.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdFrame {
    /// Frame sequence number as the backend counts frames delivered (starts at 0, never
    /// repeats while the camera object lives).
    pub seq: u64,
    /// When the frame was grabbed, on the camera's [`crate::Clock`].
    pub timestamp: Duration,
    /// The source's own timestamp (device clock, recording time) if it has one.
    pub source_timestamp: Option<Duration>,
    /// Intrinsics of this frame (per frame: a replayed scene may change K between images).
    pub intrinsics: Intrinsics,
    /// Millimetres per raw depth unit of the source.
    pub depth_scale: f64,
    /// Colour.
    pub rgb: RgbImage,
    /// Depth in millimetres, registered to `rgb`; `0.0` = no measurement.
    pub depth: DepthImage,
}

impl RgbdFrame {
    /// A zeroed frame with buffers for `format` (allocates; do it at start-up).
    pub fn for_format(format: &FrameFormat) -> Self {
        let (w, h) = (format.width(), format.height());
        Self {
            seq: 0,
            timestamp: Duration::ZERO,
            source_timestamp: None,
            intrinsics: format.intrinsics,
            depth_scale: format.depth_scale,
            rgb: RgbImage::new(w, h),
            depth: DepthImage::new(w, h),
        }
    }

    /// Makes both buffers `width x height`, reusing their memory when it is big enough
    /// (no allocation when the frame already has that size).
    pub fn ensure_size(&mut self, width: u32, height: u32) {
        let n = width as usize * height as usize;
        for (w, h) in [
            (&mut self.rgb.width, &mut self.rgb.height),
            (&mut self.depth.width, &mut self.depth.height),
        ] {
            *w = width;
            *h = height;
        }
        self.rgb.data.resize(n, [0; 3]);
        self.depth.data.resize(n, 0.0);
    }
}

/// A synchronised, registered RGB-D source.
pub trait Camera: ErrorType {
    /// What frames look like (valid once the camera is open).
    fn format(&self) -> FrameFormat;

    /// Waits for the next frame and writes it into `frame` (see the module contract).
    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), Self::Error>;
}

impl<T: Camera + ?Sized> Camera for &mut T {
    fn format(&self) -> FrameFormat {
        T::format(self)
    }

    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), Self::Error> {
        T::grab_into(self, frame)
    }
}
