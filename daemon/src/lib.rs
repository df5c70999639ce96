//! dcspose-daemon: the pose daemon `dcsposed`.
//!
//! # Layout
//! - [`result`]: the result every trigger gets (the wire's types, from `dcspose-protocol`);
//!   [`robot_frame`]: its pose in the robot base frame and its grasps (`[robot]`).
//! - [`machine`]: the pure trigger state machine and busy policy.
//! - [`journal`]: the bounded on-disk results journal and in-memory history; [`owner`]:
//!   the state lock (one daemon per journal).
//! - [`worker`]: the estimator thread (a `hal::Camera`, hal's `FramePool`) and the
//!   [`worker::Estimator`] seam; [`engine`]: the crop-match-pose engine behind it
//!   (`describe`: its line in `status`);
//!   [`fake`]: a fake hal camera and estimator; [`rank`]: detect mode's ranking frame
//!   (camera or robot base).
//! - GPIO: hal's `TriggerInput` / `SignalOutputs` (cdev, or hal's simulator) and hal's
//!   `Pulser` for the ok / ng pulses; the daemon has no line traits of its own.
//! - [`capture`]: failure captures (BOP scene folders) written off the trigger path.
//! - [`controller`]: the task that runs the machine and publishes results.
//! - [`server`]: the PLC socket; its wire types are `dcspose-protocol`'s.
//! - [`notify`]: systemd notification and watchdog; [`priority`]: background threads'
//!   priorities.
//! - [`settings`], [`daemon`]: settings and start/stop; [`cli`]: the binary's entry.
//! - [`check`]: the one validation of a config (`--check-config`, start, `SIGHUP`,
//!   `dcspose validate`).

pub mod capture;
pub mod check;
pub mod cli;
pub mod controller;
pub mod daemon;
mod describe;
pub mod engine;
pub mod fake;
pub mod journal;
pub mod machine;
pub mod notify;
pub mod owner;
pub mod priority;
pub mod rank;
pub mod result;
pub mod robot_frame;
pub mod server;
pub mod settings;
pub mod worker;

pub use cli::main;
