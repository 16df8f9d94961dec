//! `serial:PATH:BAUD`: a UART to an autopilot (a telemetry radio, or a companion computer's
//! serial port), set raw 8N1 at the given baud with termios, then read and written as a
//! byte stream like a TCP client (the transport serves it).

use std::os::unix::fs::OpenOptionsExt;
use std::os::unix::io::AsRawFd;

fn baud_constant(baud: u32) -> Option<libc::speed_t> {
    Some(match baud {
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115200 => libc::B115200,
        230400 => libc::B230400,
        460800 => libc::B460800,
        500000 => libc::B500000,
        921600 => libc::B921600,
        1000000 => libc::B1000000,
        1500000 => libc::B1500000,
        2000000 => libc::B2000000,
        _ => return None,
    })
}

/// Puts the terminal behind `fd` in raw 8N1 mode at `baud`.
fn configure(fd: libc::c_int, baud: u32) -> std::io::Result<()> {
    let speed = baud_constant(baud).ok_or_else(|| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("unsupported baud rate {baud}"),
        )
    })?;
    // SAFETY: `fd` is an open descriptor owned by the caller; termios is plain data that
    // tcgetattr fills before it is read.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(fd, &mut t) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        libc::cfmakeraw(&mut t);
        t.c_cflag |= libc::CLOCAL | libc::CREAD;
        t.c_cflag &= !(libc::CSTOPB | libc::PARENB | libc::CRTSCTS);
        if libc::cfsetispeed(&mut t, speed) != 0 || libc::cfsetospeed(&mut t, speed) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        if libc::tcsetattr(fd, libc::TCSANOW, &t) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// A serial device opened and configured, as one byte stream.
pub type SerialStream = tokio::io::Join<tokio::fs::File, tokio::fs::File>;

/// Opens and configures the device.
pub fn open(path: &str, baud: u32) -> std::io::Result<SerialStream> {
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY)
        .open(path)
        .map_err(|e| std::io::Error::new(e.kind(), format!("{path}: {e}")))?;
    configure(file.as_raw_fd(), baud).map_err(|e| std::io::Error::new(e.kind(), format!("{path}: {e}")))?;
    // Two descriptors: a tokio file runs one operation at a time, so a read that waits
    // for the autopilot would hold back every write on a shared one.
    let writer = tokio::fs::File::from_std(file.try_clone()?);
    let reader = tokio::fs::File::from_std(file);
    Ok(tokio::io::join(reader, writer))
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

    #[test]
    fn frames_cross_a_serial_line_both_ways() {
        let (mut master, path) = pty();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let (tx, mut rx) = mpsc::unbounded_channel();
            serve(0, &path, 57600, tx).unwrap();
            let Some(Input::StreamOpened { tx: to_device, .. }) = rx.recv().await else {
                panic!("the device opens as stream 0");
            };
            // Autopilot → bridge, with junk in front.
            master.write_all(b"\x00\xffjunk").unwrap();
            master.write_all(&heartbeat()).unwrap();
            let got = tokio::time::timeout(std::time::Duration::from_secs(5), async {
                loop {
                    match rx.recv().await {
                        Some(Input::Frame { header, message, .. }) => return (header, message),
                        Some(_) => continue,
                        None => panic!("channel closed"),
                    }
                }
            })
            .await
            .expect("a frame within 5 s");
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
    fn a_missing_device_or_odd_baud_is_a_clear_error() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let (tx, _rx) = mpsc::unbounded_channel();
            let e = serve(0, "/dev/skein-no-such-device", 57600, tx.clone()).unwrap_err();
            assert!(e.to_string().contains("/dev/skein-no-such-device"), "{e}");
            let (_master, path) = pty();
            let e = serve(0, &path, 12345, tx).unwrap_err();
            assert!(e.to_string().contains("12345"), "{e}");
        });
    }
}
