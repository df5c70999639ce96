//! Owns opening the camera of `[camera]`: the hal description of the section, the
//! reconnecting camera the engine runs on, and the replay camera of the fake estimator.

use std::time::Duration;

use anyhow::Context;
use dcspose_config::{CameraBackend, Config};
use dcspose_hal::camera::any::{AnyCamera, AnyOpener, CameraSpec, V4lSpec};
use dcspose_hal::camera::reconnect::{Backoff, Reconnecting};
use dcspose_hal::camera::replay::{ReplayCamera, ReplaySettings};
use dcspose_hal::MonotonicClock;

/// The camera the engine runs on.
pub type ReconnectingCamera = Reconnecting<AnyCamera, AnyOpener, MonotonicClock>;

/// The hal description of `[camera]`.
fn camera_spec(config: &Config) -> anyhow::Result<CameraSpec> {
    let cam = &config.camera;
    Ok(match cam.backend {
        CameraBackend::Replay => CameraSpec::Replay {
            path: cam
                .path
                .clone()
                .context("[camera] backend \"replay\" needs path = a recorded BOP scene folder")?,
            settings: ReplaySettings {
                rate_hz: (cam.rate_hz > 0.0).then_some(cam.rate_hz),
                looping: cam.looping,
                fault: None,
            },
        },
        CameraBackend::Openni2 => CameraSpec::OpenNi2 {
            uri: cam.uri.clone(),
        },
        CameraBackend::V4l => CameraSpec::V4l(V4lSpec {
            device: cam
                .device
                .clone()
                .context("[camera] backend \"v4l\" needs device")?,
            depth_device: cam.depth_device.clone(),
            size: cam.size.map(|[w, h]| (w, h)),
            intrinsics: cam.intrinsics,
            depth_scale: cam.depth_scale,
        }),
    })
}

/// The camera of `[camera]`, reopened with back-off when it drops out (grabs fail with a
/// camera fault meanwhile; the daemon keeps serving).
pub fn open_camera(config: &Config) -> anyhow::Result<ReconnectingCamera> {
    let spec = camera_spec(config)?;
    tracing::info!("camera: {spec:?}");
    let backoff = Backoff {
        initial: Duration::from_millis(config.camera.reconnect_initial_ms),
        max: Duration::from_millis(config.camera.reconnect_max_ms),
    };
    AnyCamera::open_reconnecting(spec, backoff).context("opening the camera")
}

/// The replay camera of `[camera]` (the fake estimator's frames).
pub fn open_replay(config: &Config) -> anyhow::Result<ReplayCamera> {
    match camera_spec(config)? {
        CameraSpec::Replay { path, settings } => ReplayCamera::open(&path, settings)
            .with_context(|| format!("camera: replay of {}", path.display())),
        other => anyhow::bail!("--fake-estimator replays recordings only, not {other:?}"),
    }
}
