//! `serial:PATH:BAUD`: a UART to an autopilot (a telemetry radio, or a companion computer's
//! serial port). `serialport` (through `tokio-serial`) opens it exclusively and sets it raw
//! 8N1 at the baud, any rate the driver takes (Linux sets non-standard rates too); it is
//! then read and written without blocking through tokio's reactor, as one byte stream like
//! a TCP client (the transport serves it).

use tokio_serial::{DataBits, FlowControl, Parity, SerialPortBuilderExt, StopBits};

/// A serial device opened and configured, as one byte stream.
pub type SerialStream = tokio_serial::SerialStream;

/// Opens and configures the device. Needs a tokio runtime (the port registers with its
/// reactor).
pub fn open(path: &str, baud: u32) -> std::io::Result<SerialStream> {
    tokio_serial::new(path, baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .open_native_async()
        .map_err(|e| std::io::Error::other(format!("{path} at {baud} baud: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::core::LinkId;
    use crate::bridge::transport::{serve_stream, Input};
    use tokio::sync::mpsc;

    /// Opens the device and serves it as stream 0 of `link`, as the transport does.
    fn serve(
        link: LinkId,
        path: &str,
        baud: u32,
        inputs: mpsc::UnboundedSender<Input>,
    ) -> std::io::Result<()> {
        let stream = open(path, baud)?;
        tokio::spawn(serve_stream(link, 0, stream, inputs));
        Ok(())
    }
    use mavlink::dialects::common::{
        MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
    };
    use mavlink::MavHeader;
    use skein_protocol::codec::{encode, DecodeStats, StreamDecoder};
    use std::io::{Read, Write};
    use std::os::fd::FromRawFd;

    /// A pseudo-terminal pair: the "autopilot" end (master) and the device path of the
    /// other end, which the bridge opens as `serial:PATH:BAUD`.
    fn pty() -> (std::fs::File, String) {
        let (mut master, mut slave) = (0, 0);
        // SAFETY: out-pointers to two c_ints; null name, termios and winsize are allowed.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty");
        // SAFETY: `slave` is an open descriptor; ttyname returns a C string or null.
        let name = unsafe { std::ffi::CStr::from_ptr(libc::ttyname(slave)) }
            .to_string_lossy()
            .into_owned();
        // The bridge opens its own descriptor by path; this one may close.
        // SAFETY: both descriptors were just returned by openpty and are owned here.
        unsafe { libc::close(slave) };
        (unsafe { std::fs::File::from_raw_fd(master) }, name)
    }

    fn heartbeat() -> Vec<u8> {
        encode(
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: MavType::MAV_TYPE_FIXED_WING,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }),
        )
    }

    /// The current-thread runtime each test runs on.
    fn runtime() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
    }

    /// The next frame the transport hands up, within 5 s.
    async fn next_frame(rx: &mut mpsc::UnboundedReceiver<Input>) -> (MavHeader, MavMessage) {
        tokio::time::timeout(std::time::Duration::from_secs(5), async {
            loop {
                match rx.recv().await {
                    Some(Input::Frame { header, message, .. }) => return (header, message),
                    Some(_) => continue,
                    None => panic!("channel closed"),
                }
            }
        })
        .await
        .expect("a frame within 5 s")
    }

    #[test]
    fn frames_cross_a_serial_line_both_ways() {
        let (mut master, path) = pty();
        let rt = runtime();
        rt.block_on(async {
            let (tx, mut rx) = mpsc::unbounded_channel();
            serve(0, &path, 57600, tx).unwrap();
            let Some(Input::StreamOpened { tx: to_device, .. }) = rx.recv().await else {
                panic!("the device opens as stream 0");
            };
            // Autopilot → bridge, with junk in front.
            master.write_all(b"\x00\xffjunk").unwrap();
            master.write_all(&heartbeat()).unwrap();
            let got = next_frame(&mut rx).await;
            assert_eq!(got.0.system_id, 1);
            assert!(matches!(got.1, MavMessage::HEARTBEAT(_)));
            // Bridge → autopilot.
            to_device.send(heartbeat()).unwrap();
            let mut decoder = StreamDecoder::default();
            let mut stats = DecodeStats::default();
            let mut buf = [0u8; 256];
            let frames = tokio::task::spawn_blocking(move || {
                let n = master.read(&mut buf).unwrap();
                decoder.push(&buf[..n], &mut stats).len()
            })
            .await
            .unwrap();
            assert_eq!(frames, 1);
        });
    }

    #[test]
    fn a_missing_device_is_a_clear_error() {
        let rt = runtime();
        rt.block_on(async {
            let (tx, _rx) = mpsc::unbounded_channel();
            let e = serve(0, "/dev/skein-no-such-device", 57600, tx).unwrap_err();
            assert!(e.to_string().contains("/dev/skein-no-such-device"), "{e}");
            assert!(e.to_string().contains("57600"), "{e}");
        });
    }

    #[test]
    fn a_non_standard_baud_opens_where_the_driver_takes_it() {
        // 250 000 baud (some telemetry radios): termios has no constant for it, serialport
        // sets it through termios2 on Linux; the line then carries frames as at 57 600.
        let (mut master, path) = pty();
        let rt = runtime();
        rt.block_on(async {
            let (tx, mut rx) = mpsc::unbounded_channel();
            serve(0, &path, 250_000, tx).unwrap();
            assert!(matches!(rx.recv().await, Some(Input::StreamOpened { .. })));
            master.write_all(&heartbeat()).unwrap();
            let (_, message) = next_frame(&mut rx).await;
            assert!(matches!(message, MavMessage::HEARTBEAT(_)));
        });
    }
}
