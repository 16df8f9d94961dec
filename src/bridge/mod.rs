//! The bridge: the pure fleet core that turns sessions, controllers and the neighbour table
//! into setpoints, and the tokio glue that moves its frames over UDP, TCP and serial.

pub mod alerts;
pub mod clock;
pub mod core;
pub mod noise;
pub mod preflight;
pub mod record;
pub mod security;
pub mod serial;
pub mod service;
pub mod step_log;
pub mod tlog;
pub mod transport;
pub mod view;
