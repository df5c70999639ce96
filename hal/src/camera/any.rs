//! [`AnyCamera`]: enum dispatch over the camera backends built into this binary, and
//! [`CameraSpec`], the backend-neutral description the daemon builds from its config.
//! Backends behind features appear as variants only when their feature is on.

use super::replay::{ReplayCamera, ReplayError, ReplaySettings};
use super::{Camera, Error, ErrorKind, ErrorType, FrameFormat, RgbdFrame};
use std::path::PathBuf;

/// Which camera to open, and how.
#[derive(Clone, Debug)]
pub enum CameraSpec {
    /// A recorded BOP scene folder.
    Replay {
        /// The scene folder (`.../<scene_id:06>/`).
        path: PathBuf,
        /// Pace, loop and fault injection.
        settings: ReplaySettings,
    },
    /// An OpenNI2 device (`uri` `None`: the first one) or an `.oni` file by path.
    OpenNi2 {
        /// Device URI or `.oni` path.
        uri: Option<String>,
    },
    /// A Video4Linux2 colour device, with an optional second node delivering `Z16` depth.
    V4l(V4lSpec),
}

/// How to open a V4L2 camera (see the `v4l` backend's documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct V4lSpec {
    /// The colour device node, e.g. `/dev/video0` (YUYV or MJPEG).
    pub device: PathBuf,
    /// A depth device node delivering `Z16` at the same size, if any (its depth is used
    /// as delivered: V4L2 cannot register it to colour).
    pub depth_device: Option<PathBuf>,
    /// Wanted frame size (the driver may refuse); `None`: the device's current one.
    pub size: Option<(u32, u32)>,
    /// `[fx, fy, cx, cy]` of the colour camera (V4L2 reports no intrinsics); `None`:
    /// a 60 degree horizontal field of view centred on the image.
    pub intrinsics: Option<[f64; 4]>,
    /// Millimetres per `Z16` unit.
    pub depth_scale: f64,
}

/// One of the camera backends.
#[derive(Debug)]
#[non_exhaustive]
pub enum AnyCamera {
    /// A replayed recording.
    Replay(ReplayCamera),
    /// An OpenNI2 device or recording.
    #[cfg(feature = "openni2")]
    OpenNi2(super::openni2::OpenNi2Camera),
    /// A V4L2 device.
    #[cfg(feature = "v4l")]
    V4l(super::v4l::V4lCamera),
}

/// The error of [`AnyCamera`]: the backend's own error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AnyCameraError {
    /// From the replay backend.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// From the OpenNI2 backend.
    #[cfg(feature = "openni2")]
    #[error(transparent)]
    OpenNi2(#[from] super::openni2::OpenNi2Error),
    /// From the V4L2 backend.
    #[cfg(feature = "v4l")]
    #[error(transparent)]
    V4l(#[from] super::v4l::V4lError),
    /// The backend asked for is not built into this binary.
    #[error("camera backend `{0}` is not built in (enable cargo feature `{0}`)")]
    NotBuilt(&'static str),
}

impl Error for AnyCameraError {
    fn kind(&self) -> ErrorKind {
        match self {
            AnyCameraError::Replay(e) => e.kind(),
            #[cfg(feature = "openni2")]
            AnyCameraError::OpenNi2(e) => e.kind(),
            #[cfg(feature = "v4l")]
            AnyCameraError::V4l(e) => e.kind(),
            AnyCameraError::NotBuilt(_) => ErrorKind::NotFound,
        }
    }
}

impl AnyCamera {
    /// Opens the camera `spec` describes.
    pub fn open(spec: &CameraSpec) -> Result<Self, AnyCameraError> {
        match spec {
            CameraSpec::Replay { path, settings } => Ok(AnyCamera::Replay(ReplayCamera::open(
                path,
                settings.clone(),
            )?)),
            #[cfg(feature = "openni2")]
            CameraSpec::OpenNi2 { uri } => Ok(AnyCamera::OpenNi2(
                super::openni2::OpenNi2Camera::open(uri.as_deref())?,
            )),
            #[cfg(not(feature = "openni2"))]
            CameraSpec::OpenNi2 { .. } => Err(AnyCameraError::NotBuilt("openni2")),
            #[cfg(feature = "v4l")]
            CameraSpec::V4l(spec) => Ok(AnyCamera::V4l(super::v4l::V4lCamera::open(spec)?)),
            #[cfg(not(feature = "v4l"))]
            CameraSpec::V4l(_) => Err(AnyCameraError::NotBuilt("v4l")),
        }
    }
}

impl ErrorType for AnyCamera {
    type Error = AnyCameraError;
}

impl Camera for AnyCamera {
    fn format(&self) -> FrameFormat {
        match self {
            AnyCamera::Replay(c) => c.format(),
            #[cfg(feature = "openni2")]
            AnyCamera::OpenNi2(c) => c.format(),
            #[cfg(feature = "v4l")]
            AnyCamera::V4l(c) => c.format(),
        }
    }

    fn grab_into(&mut self, frame: &mut RgbdFrame) -> Result<(), AnyCameraError> {
        match self {
            AnyCamera::Replay(c) => Ok(c.grab_into(frame)?),
            #[cfg(feature = "openni2")]
            AnyCamera::OpenNi2(c) => Ok(c.grab_into(frame)?),
            #[cfg(feature = "v4l")]
            AnyCamera::V4l(c) => Ok(c.grab_into(frame)?),
        }
    }
}
