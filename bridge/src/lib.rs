//! dcspose-bridge: a Modbus/TCP server between dcsposed's local socket and the plant
//! network (docs/modbus.md), so that the daemon keeps no network access.
//!
//! # Layout
//! - [`registers`]: the register map and its state machine (pure): reads, writes, the
//!   command counter's edge, acknowledge, data-ready, heartbeat, state and fault.
//! - [`convert`]: commands to daemon triggers (with the flange registers as `flange`),
//!   daemon results to register slots (the daemon's base pose and grasps).
//! - [`link`]: the [`link::Daemon`] trait and its implementation over the daemon's
//!   socket protocol.
//! - [`server`]: the running bridge: Modbus service, allow-list, link task, heartbeat.
//! - [`config`]: the bridge's TOML config.
//! - [`client`]: the PLC side as code (read, wait, latency bench), for bench and tests.
//! - [`status`]: the read-only status page (HTTP, off unless `[status]` sets `listen`).
//! - [`cli`]: the `dcspose-bridge` command line (serve, bench, unit addresses).

#![forbid(unsafe_code)]

pub mod cli;
pub mod client;
pub mod config;
pub mod convert;
pub mod link;
pub mod registers;
pub mod server;
pub mod status;
