//! Datagrams by the batch: many UDP datagrams per system call, on a tokio socket.
//!
//! A fleet's link carries tens of thousands of small datagrams a second. One `recvfrom` or
//! `sendto` per datagram makes the system call, not the work, the bridge's cost; on Linux
//! [`RecvBatch`] reads with one `recvmmsg` and [`SendBatch`] sends with one `sendmmsg`
//! (elsewhere they fall back to a call per datagram, with the same results). Within a
//! send, a run of equal-length datagrams to one destination is one segmented message
//! (UDP GSO): the stack is walked once for the run, and the receiver reads the same
//! datagrams.
//!
//! Neither ever waits: a read takes what is queued now, a send that the socket refuses
//! (a full buffer, an ICMP error left from an absent peer) drops that datagram and counts
//! it, as UDP may. The caller awaits readiness itself (`UdpSocket::readable`, or
//! `poll_recv_ready` across several sockets).

pub mod addr;
pub mod buffers;
mod recv;
mod send;

#[cfg(target_os = "linux")]
pub use recv::run_datagram_len;
pub use recv::{accept_runs, Datagram, RecvBatch, MAX_SLOTS, RUN_SLOT_BYTES, SLOT_BYTES};
pub use send::SendBatch;
