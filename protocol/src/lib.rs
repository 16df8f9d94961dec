//! Skein's MAVLink knowledge, in one place for the bridge and the SITL alike.
//!
//! - [`connection`]: connection strings (`udpin:`, `udpout:`, `tcpin:`, `tcpout:`,
//!   `serial:`), for the bridge and the SITL alike;
//! - [`codec`]: MAVLink 2 frames ↔ decoded messages, per datagram and per byte stream;
//! - [`crc`]: the frame checksum;
//! - [`mode`]: flight modes and how PX4 and ArduPlane encode them in HEARTBEAT and in
//!   MAV_CMD_DO_SET_MODE;
//! - [`setpoint`]: SET_ATTITUDE_TARGET on the wire;
//! - [`command`]: the COMMAND_LONG helpers (message intervals, requests, mode changes);
//! - [`signing`]: MAVLink 2 signing and its acceptance policy, on raw frames.
//!
//! It is pure: no sockets, no clocks. Both sides of every encoding live here, so a test
//! can check one against the other.

pub mod codec;
pub mod command;
pub mod connection;
pub mod crc;
pub mod mode;
pub mod setpoint;
pub mod signing;
