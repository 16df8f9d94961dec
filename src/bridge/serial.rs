//! `serial:PATH:BAUD`: a UART to an autopilot (a telemetry radio, or a companion computer's
//! serial port), set raw 8N1 at the given baud with termios, then read and written as a
//! byte stream like a TCP client.

use std::os::unix::fs::OpenOptionsExt;
use std::os::unix::io::AsRawFd;

use tokio::sync::mpsc;

use super::core::LinkId;
use super::transport::{serve_stream, Input};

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

/// Opens and configures the device, and serves it as stream 0 of `link`.
pub fn open(
    link: LinkId,
    path: &str,
    baud: u32,
    inputs: mpsc::UnboundedSender<Input>,
) -> std::io::Result<()> {
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY)
        .open(path)
        .map_err(|e| std::io::Error::new(e.kind(), format!("{path}: {e}")))?;
    configure(file.as_raw_fd(), baud).map_err(|e| std::io::Error::new(e.kind(), format!("{path}: {e}")))?;
    let file = tokio::fs::File::from_std(file);
    tokio::spawn(serve_stream(link, 0, file, inputs));
    Ok(())
}
