use super::*;
use crate::test_peer::{Peer, Script};

/// Every await in these tests is bounded.
const BOUND: Duration = Duration::from_secs(5);

async fn bounded<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(BOUND, f)
        .await
        .expect("test step hung")
}

fn open(peer: &Peer) -> (Link, tmpsc::UnboundedReceiver<Event>) {
    Link::open(&peer.path, 115_200).expect("open the pty")
}

#[tokio::test]
async fn streaming_never_exceeds_the_receive_buffer() {
    let peer = Peer::start(Script {
        ack_delay: Duration::from_millis(2),
        ..Script::default()
    });
    let (link, _events) = open(&peer);
    let lines: Vec<String> = (0..40)
        .map(|i| format!("G10 L20 P1 X{i}.123456789 Y{i}.987654321 (padding to make it long)"))
        .collect();
    let replies = bounded(futures_join(&link, &lines)).await;
    assert!(replies
        .iter()
        .all(|r| r.as_ref().is_ok_and(|r| r.outcome.is_ok())));
    let log = peer.log();
    assert_eq!(log.lines, lines, "every line, in order");
    assert!(
        log.max_unanswered <= RX_BUFFER,
        "{} bytes awaited their reply",
        log.max_unanswered
    );
    assert!(
        log.max_unanswered > 64,
        "lines were streamed, not sent one by one"
    );
    assert!(!log.bytes.contains(&b'\r'), "lines end with \\n only");
    assert_eq!(log.bytes.iter().filter(|b| **b == b'\n').count(), 40);
}

async fn futures_join(link: &Link, lines: &[String]) -> Vec<Result<Reply, GrblError>> {
    let mut set = tokio::task::JoinSet::new();
    for (i, l) in lines.iter().enumerate() {
        let (link, l) = (link.clone(), l.clone());
        set.spawn(async move { (i, link.send(&l).await) });
        // Queue in order.
        tokio::task::yield_now().await;
        tokio::time::sleep(Duration::from_micros(200)).await;
    }
    let mut out: Vec<_> = set.join_all().await;
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, r)| r).collect()
}

#[tokio::test]
async fn realtime_bytes_bypass_the_queue() {
    let peer = Peer::start(Script {
        ack_delay: Duration::from_millis(40),
        ..Script::default()
    });
    let (link, mut events) = open(&peer);
    let lines: Vec<String> = (0..6)
        .map(|i| format!("G4 P0.0{i} (forty bytes of a line here)"))
        .collect();
    let mut set = tokio::task::JoinSet::new();
    for l in lines.clone() {
        let link = link.clone();
        set.spawn(async move { link.send(&l).await });
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    tokio::time::sleep(Duration::from_millis(20)).await;
    link.realtime(realtime::STATUS).expect("send ?");
    let ev = bounded(events.recv()).await;
    assert!(
        matches!(ev, Some(Event::Report(_, Report::Status(_)))),
        "{ev:?}"
    );
    let log = peer.log();
    assert_eq!(
        log.status_queries_after_lines,
        vec![3],
        "`?` went out while lines waited for buffer room"
    );
    for r in bounded(set.join_all()).await {
        assert!(r.is_ok());
    }
}

#[tokio::test]
async fn status_reports_between_oks_are_not_replies() {
    let peer = Peer::start(Script {
        ack_delay: Duration::from_millis(30),
        ..Script::default()
    });
    let (link, mut events) = open(&peer);
    let send = link.send("$$");
    tokio::pin!(send);
    tokio::time::sleep(Duration::from_millis(5)).await;
    link.realtime(realtime::STATUS).expect("send ?");
    let ev = bounded(events.recv()).await;
    assert!(
        matches!(ev, Some(Event::Report(_, Report::Status(_)))),
        "{ev:?}"
    );
    let r = bounded(send).await.expect("reply");
    assert_eq!(r.outcome, Ok(()));
    assert_eq!(r.lines.len(), 12, "the settings come with the ok");
}

#[tokio::test]
async fn error_replies_carry_the_code() {
    let peer = Peer::start(Script {
        errors: vec![("G5".into(), 20)],
        ..Script::default()
    });
    let (link, _events) = open(&peer);
    let r = bounded(link.send("G5 X1")).await.expect("reply");
    assert_eq!(r.outcome, Err(20));
    let r = bounded(link.send("G4 P0")).await.expect("reply");
    assert_eq!(r.outcome, Ok(()), "the next line gets its own reply");
}

#[tokio::test]
async fn bad_lines_are_refused_before_sending() {
    let peer = Peer::start(Script::default());
    let (link, _events) = open(&peer);
    let long = "G1".repeat(64);
    for l in [long.as_str(), "G1 X1?", "G1 X1!", "G1\rX1", "G1 ~", "G1\nX"] {
        let e = bounded(link.send(l)).await.expect_err(l);
        assert!(matches!(e, GrblError::BadLine { .. }), "{e}");
    }
    assert!(check_line(&"X".repeat(RX_BUFFER - 1)).is_ok());
    assert!(check_line(&"X".repeat(RX_BUFFER)).is_err());
    assert!(peer.log().lines.is_empty());
}

#[tokio::test]
async fn a_soft_reset_fails_pending_lines_and_restarts_the_count() {
    let peer = Peer::start(Script {
        no_reply_to: Some("G4".into()),
        ..Script::default()
    });
    let (link, mut events) = open(&peer);
    let l2 = link.clone();
    let pending = tokio::spawn(async move { l2.send("G4 P10").await });
    tokio::time::sleep(Duration::from_millis(20)).await;
    link.realtime(realtime::RESET).expect("reset");
    let r = bounded(pending).await.expect("join");
    assert!(matches!(r, Err(GrblError::Flushed { .. })), "{r:?}");
    loop {
        match bounded(events.recv()).await {
            Some(Event::Report(_, Report::Banner(v))) => {
                assert_eq!(v, "1.1h");
                break;
            }
            Some(_) => {}
            None => panic!("link closed"),
        }
    }
    // The count restarted: a full-buffer line goes through.
    let full = format!("G10 L20 P1 X1 {}", "Y".repeat(RX_BUFFER - 16));
    let r = bounded(link.send(&full)).await.expect("reply");
    assert_eq!(r.outcome, Ok(()));
}

#[tokio::test]
async fn a_hang_up_closes_the_link_as_disconnected() {
    let peer = Peer::start(Script {
        no_reply_to: Some("G4".into()),
        ..Script::default()
    });
    let (link, mut events) = open(&peer);
    let l2 = link.clone();
    let pending = tokio::spawn(async move { l2.send("G4 P10").await });
    tokio::time::sleep(Duration::from_millis(20)).await;
    peer.hang_up();
    let r = bounded(pending).await.expect("join");
    assert!(matches!(r, Err(GrblError::Disconnected { .. })), "{r:?}");
    loop {
        match bounded(events.recv()).await {
            Some(Event::Closed(e)) => {
                assert_eq!(
                    vinescan_drivers::DriverError::kind(&e),
                    vinescan_drivers::ErrorKind::Disconnected
                );
                break;
            }
            Some(_) => {}
            None => panic!("no Closed event"),
        }
    }
    let e = bounded(link.send("G4 P0")).await.expect_err("closed");
    assert!(matches!(e, GrblError::Disconnected { .. }), "{e}");
}

#[test]
fn opening_a_missing_port_says_so() {
    let e = Link::open("/dev/does-not-exist-grbl", 115_200).expect_err("no port");
    assert_eq!(
        e.to_string(),
        "serial port /dev/does-not-exist-grbl: not found"
    );
    assert_eq!(
        vinescan_drivers::DriverError::kind(&e),
        vinescan_drivers::ErrorKind::Disconnected
    );
}
