//! Batches over real loopback sockets: what one side sends in a batch, the other reads in
//! a batch, in order, byte for byte, with its source.

use skein_udp::{RecvBatch, SendBatch};
use tokio::net::UdpSocket;

async fn pair() -> (UdpSocket, UdpSocket) {
    let a = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let b = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    (a, b)
}

/// Reads until `want` datagrams have come (bounded: a lost datagram fails the test).
async fn read_all(
    socket: &UdpSocket,
    batch: &mut RecvBatch,
    want: usize,
) -> Vec<(Vec<u8>, std::net::SocketAddr, bool)> {
    let mut got = Vec::new();
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(5);
    while got.len() < want {
        tokio::time::timeout_at(deadline, socket.readable())
            .await
            .expect("datagrams within 5 s")
            .unwrap();
        batch.recv(socket).unwrap();
        got.extend(batch.iter().map(|d| (d.bytes.to_vec(), d.from, d.truncated)));
    }
    got
}

#[tokio::test]
async fn a_sent_batch_is_read_back_in_order() {
    let (tx, rx) = pair().await;
    let to = rx.local_addr().unwrap();
    let mut out = SendBatch::default();
    // More than one sendmmsg chunk and more than one read's slots.
    let sent: Vec<Vec<u8>> = (0..150u32)
        .map(|k| (0..(k % 97 + 1)).map(|b| (b + k) as u8).collect())
        .collect();
    for d in &sent {
        out.push(d, to);
    }
    assert_eq!(out.len(), 150);
    assert_eq!(out.flush(&tx), 0);
    assert!(out.is_empty());
    let mut batch = RecvBatch::new(16);
    let got = read_all(&rx, &mut batch, sent.len()).await;
    assert_eq!(got.len(), sent.len());
    for ((bytes, from, truncated), want) in got.iter().zip(&sent) {
        assert_eq!(bytes, want);
        assert_eq!(*from, tx.local_addr().unwrap());
        assert!(!truncated);
    }
    // Nothing more is queued: a read now takes nothing and does not wait.
    assert_eq!(batch.recv(&rx).unwrap(), 0);
}

/// Runs of equal-length datagrams to one peer leave as segmented messages; the peers read
/// the very datagrams that were queued, one by one, a shorter one closing each run.
#[tokio::test]
async fn segmented_runs_arrive_as_the_datagrams_queued() {
    let (tx, rx) = pair().await;
    let other = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (to, to_other) = (rx.local_addr().unwrap(), other.local_addr().unwrap());
    let mut out = SendBatch::default();
    let mut sent = Vec::new();
    let mut sent_other = Vec::new();
    for k in 0..200u32 {
        // Mostly 53 bytes, every 30th shorter; every 50th to the other peer.
        let len = if k % 30 == 29 { 17 } else { 53 };
        let d: Vec<u8> = (0..len).map(|b| (b as u32 * 7 + k) as u8).collect();
        if k % 50 == 49 {
            out.push(&d, to_other);
            sent_other.push(d);
        } else {
            out.push(&d, to);
            sent.push(d);
        }
    }
    assert_eq!(out.flush(&tx), 0);
    if cfg!(target_os = "linux") {
        assert!(out.segmenting(), "loopback takes segmented messages");
    }
    let mut batch = RecvBatch::new(64);
    let got = read_all(&rx, &mut batch, sent.len()).await;
    let got: Vec<_> = got.into_iter().map(|(bytes, _, _)| bytes).collect();
    assert_eq!(got, sent);
    let got = read_all(&other, &mut batch, sent_other.len()).await;
    let got: Vec<_> = got.into_iter().map(|(bytes, _, _)| bytes).collect();
    assert_eq!(got, sent_other);
    assert_eq!(batch.recv(&rx).unwrap(), 0);
}

/// A socket that takes runs whole reads a segmented run in one slot, and the batch cuts
/// it back into the datagrams queued; datagrams sent alone still read alone.
#[tokio::test]
async fn a_run_read_whole_cuts_back_into_its_datagrams() {
    let (tx, rx) = pair().await;
    let to = rx.local_addr().unwrap();
    let runs = skein_udp::accept_runs(&rx);
    assert_eq!(runs, cfg!(target_os = "linux"));
    let mut out = SendBatch::default();
    let sent: Vec<Vec<u8>> = (0..40u8)
        .map(|k| vec![k; if k == 39 { 11 } else { 200 }])
        .collect();
    for d in &sent {
        out.push(d, to);
    }
    assert_eq!(out.flush(&tx), 0);
    let mut batch = RecvBatch::for_runs(8);
    let got = read_all(&rx, &mut batch, sent.len()).await;
    if runs {
        assert_eq!(batch.iter().count(), sent.len(), "the run in one read");
    }
    tx.send_to(b"", to).await.unwrap();
    tx.send_to(b"alone", to).await.unwrap();
    let after = read_all(&rx, &mut batch, 2).await;
    let got: Vec<_> = got.into_iter().chain(after).collect();
    let bytes: Vec<_> = got.iter().map(|(b, _, _)| b.clone()).collect();
    assert_eq!(&bytes[..sent.len()], &sent[..]);
    assert_eq!(bytes[sent.len()], b"");
    assert_eq!(bytes[sent.len() + 1], b"alone");
    assert!(got
        .iter()
        .all(|(_, from, truncated)| *from == tx.local_addr().unwrap() && !truncated));
}

#[tokio::test]
async fn a_datagram_longer_than_a_slot_is_flagged_not_hidden() {
    let (tx, rx) = pair().await;
    let long = vec![0xFDu8; skein_udp::SLOT_BYTES + 100];
    tx.send_to(&long, rx.local_addr().unwrap()).await.unwrap();
    tx.send_to(b"short", rx.local_addr().unwrap()).await.unwrap();
    let mut batch = RecvBatch::new(4);
    let got = read_all(&rx, &mut batch, 2).await;
    assert_eq!(got[0].0.len(), skein_udp::SLOT_BYTES);
    assert!(got[0].2, "the cut datagram is flagged");
    assert_eq!(got[1].0, b"short");
    assert!(!got[1].2);
}

/// A destination that nobody listens on refuses (or silently loses) its datagrams; the
/// others in the same batch still arrive.
#[tokio::test]
async fn an_absent_peer_does_not_stop_the_batch() {
    let (tx, rx) = pair().await;
    let gone = {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        s.local_addr().unwrap()
    };
    let mut out = SendBatch::default();
    for k in 0..20u8 {
        out.push(
            &[k],
            if k % 2 == 0 {
                gone
            } else {
                rx.local_addr().unwrap()
            },
        );
    }
    let refused = out.flush(&tx);
    assert!(
        refused <= 10,
        "only the absent peer's datagrams may be refused, {refused} were"
    );
    let mut batch = RecvBatch::new(64);
    let got = read_all(&rx, &mut batch, 10).await;
    let bytes: Vec<u8> = got.iter().map(|g| g.0[0]).collect();
    assert_eq!(bytes, (0..20u8).filter(|k| k % 2 == 1).collect::<Vec<_>>());
}
