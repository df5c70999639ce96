//! dcspose-hal: the hardware the daemon talks to, behind small traits.
//!
//! # Layout
//! - [`camera`]: the [`Camera`] trait for a synchronised, registered RGB-D source,
//!   [`RgbdFrame`], [`FramePool`], and the backends: replay of a BOP scene folder,
//!   a reconnecting wrapper, OpenNI2 (feature `openni2`), V4L2 (feature `v4l`).
//! - [`gpio`]: the [`TriggerInput`] and [`SignalOutputs`] traits, the simulated backend,
//!   software debounce, timed pulses, and the GPIO character device (feature `gpio-cdev`).
//! - [`oni`]: a writer of OpenNI2 `.oni` recordings (to test the OpenNI2 backend).
//! - [`clock`]: the monotonic [`Clock`] the backends stamp and pace with, and a
//!   [`ManualClock`] for tests.
//!
//! Every trait follows embedded-hal's shape: an `ErrorType` with an associated error
//! whose `kind()` maps to a backend-neutral `ErrorKind`, blanket impls for `&mut T`, and
//! one newtype per backend. The default build needs nothing but Rust; hardware backends
//! sit behind cargo features. See docs/hal.md.
#![deny(unsafe_code)]

pub mod camera;
pub mod clock;
pub mod gpio;
pub mod oni;

pub use camera::{Camera, FrameFormat, FramePool, PooledFrame, RgbdFrame};
pub use clock::{Clock, ManualClock, MonotonicClock};
pub use gpio::{EdgeEvent, Signal, SignalOutputs, TriggerInput};
