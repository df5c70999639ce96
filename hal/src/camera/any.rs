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
    /// A Video4Linux2 device.
    V4l {
        /// The device node, e.g. `/dev/video0`.
        device: PathBuf,
        /// Wanted frame size (the driver may pick the nearest); `None`: its current one.
        size: Option<(u32, u32)>,
    },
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
            CameraSpec::V4l { device, size } => {
                Ok(AnyCamera::V4l(super::v4l::V4lCamera::open(device, *size)?))
            }
            #[cfg(not(feature = "v4l"))]
            CameraSpec::V4l { .. } => Err(AnyCameraError::NotBuilt("v4l")),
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
