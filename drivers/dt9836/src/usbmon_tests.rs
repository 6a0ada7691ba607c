use super::*;
use std::collections::VecDeque;

fn at(secs: u64, micros: u32) -> SystemTime {
    UNIX_EPOCH + Duration::from_secs(secs) + Duration::from_micros(u64::from(micros))
}

fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

fn i32_at(b: &[u8], o: usize) -> i32 {
    i32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

#[test]
fn the_global_header_is_pcap_2_4_usbmon_mmapped() {
    let h = global_header();
    assert_eq!(h[..4], [0xD4, 0xC3, 0xB2, 0xA1]);
    assert_eq!(h[4..8], [2, 0, 4, 0]);
    assert_eq!(u32_at(&h, 16), SNAPLEN);
    assert_eq!(u32_at(&h, 20), 220);
}

#[test]
fn a_control_submit_lays_out_every_field() {
    let setup = [0x40, 0xA0, 0x00, 0xE6, 0, 0, 1, 0];
    let rec = encode(&Event {
        id: 0x1122_3344_5566_7788,
        event: EventType::Submit,
        transfer: TransferType::Control,
        endpoint: 0x00,
        device: 5,
        bus: 3,
        setup: Some(setup),
        time: at(1_700_000_000, 123_456),
        status: STATUS_IN_PROGRESS,
        urb_len: 1,
        data: &[0x01],
    });
    assert_eq!(rec.len(), 16 + 64 + 1);
    // pcap record header.
    assert_eq!(u32_at(&rec, 0), 1_700_000_000);
    assert_eq!(u32_at(&rec, 4), 123_456);
    assert_eq!(u32_at(&rec, 8), 65);
    assert_eq!(u32_at(&rec, 12), 65);
    let h = &rec[16..];
    assert_eq!(h[0..8], 0x1122_3344_5566_7788u64.to_le_bytes());
    assert_eq!((h[8], h[9], h[10], h[11]), (b'S', 2, 0x00, 5));
    assert_eq!(h[12..14], [3, 0]);
    assert_eq!((h[14], h[15]), (0, 0), "setup and data present");
    assert_eq!(h[16..24], 1_700_000_000i64.to_le_bytes());
    assert_eq!(i32_at(h, 24), 123_456);
    assert_eq!(i32_at(h, 28), -115);
    assert_eq!((u32_at(h, 32), u32_at(h, 36)), (1, 1));
    assert_eq!(h[40..48], setup);
    assert_eq!(h[48..64], [0; 16]);
    assert_eq!(h[64], 0x01);
}

#[test]
fn bulk_in_records_flag_their_data_and_direction() {
    let submit = encode(&Event {
        id: 9,
        event: EventType::Submit,
        transfer: TransferType::Bulk,
        endpoint: 0x81,
        device: 2,
        bus: 1,
        setup: None,
        time: at(1, 0),
        status: STATUS_IN_PROGRESS,
        urb_len: 512,
        data: &[],
    });
    let h = &submit[16..];
    assert_eq!((h[8], h[9], h[10]), (b'S', 3, 0x81));
    assert_eq!((h[14], h[15]), (b'-', b'<'));
    assert_eq!((u32_at(h, 32), u32_at(h, 36)), (512, 0));
    assert_eq!(u32_at(h, 56), URB_DIR_IN);

    let complete = encode(&Event {
        event: EventType::Complete,
        status: -32,
        urb_len: 2,
        data: &[0xAB, 0xCD],
        ..Event {
            id: 9,
            event: EventType::Submit,
            transfer: TransferType::Bulk,
            endpoint: 0x81,
            device: 2,
            bus: 1,
            setup: None,
            time: at(1, 0),
            status: 0,
            urb_len: 0,
            data: &[],
        }
    });
    let h = &complete[16..];
    assert_eq!((h[8], h[14], h[15]), (b'C', b'-', 0));
    assert_eq!(i32_at(h, 28), -32);
    assert_eq!(h[64..], [0xAB, 0xCD]);
}

#[test]
fn data_past_the_snaplen_is_cut_but_its_length_kept() {
    let big = vec![7u8; SNAPLEN as usize];
    let rec = encode(&Event {
        id: 1,
        event: EventType::Submit,
        transfer: TransferType::Bulk,
        endpoint: 0x06,
        device: 2,
        bus: 1,
        setup: None,
        time: at(1, 0),
        status: STATUS_IN_PROGRESS,
        urb_len: SNAPLEN,
        data: &big,
    });
    assert_eq!(u32_at(&rec, 8), SNAPLEN, "included length");
    assert_eq!(u32_at(&rec, 12), SNAPLEN + 64, "original length");
    assert_eq!(rec.len(), 16 + SNAPLEN as usize);
    assert_eq!(u32_at(&rec[16..], 32), SNAPLEN);
    assert_eq!(u32_at(&rec[16..], 36), SNAPLEN - 64);
}

/// Answers from a script; records nothing itself.
struct Scripted {
    id: UsbId,
    answers: VecDeque<Result<Vec<u8>, TransportError>>,
}

impl Scripted {
    fn next(&mut self) -> Result<Vec<u8>, TransportError> {
        self.answers
            .pop_front()
            .unwrap_or_else(|| Err(TransportError::Disconnected("script exhausted".into())))
    }
}

#[async_trait]
impl UsbDevice for Scripted {
    fn id(&self) -> &UsbId {
        &self.id
    }
    async fn control_out(
        &mut self,
        _: VendorRequest,
        _: &[u8],
        _: Duration,
    ) -> Result<(), TransportError> {
        self.next().map(|_| ())
    }
    async fn bulk_out(&mut self, _: Endpoint, _: &[u8], _: Duration) -> Result<(), TransportError> {
        self.next().map(|_| ())
    }
    async fn bulk_in(
        &mut self,
        _: Endpoint,
        _: usize,
        _: Duration,
    ) -> Result<Vec<u8>, TransportError> {
        self.next()
    }
    async fn clear_halt(&mut self, _: Endpoint) -> Result<(), TransportError> {
        self.next().map(|_| ())
    }
}

/// (event, endpoint, status, urb_len, data) of every record in a trace file.
fn records(bytes: &[u8]) -> Vec<(u8, u8, i32, u32, Vec<u8>, u64)> {
    assert_eq!(bytes[..24], global_header());
    let mut out = Vec::new();
    let mut o = 24;
    while o < bytes.len() {
        let incl = u32_at(bytes, o + 8) as usize;
        let h = &bytes[o + 16..o + 16 + incl];
        let id = u64::from_le_bytes(h[0..8].try_into().expect("8 bytes"));
        out.push((
            h[8],
            h[10],
            i32_at(h, 28),
            u32_at(h, 32),
            h[64..].to_vec(),
            id,
        ));
        o += 16 + incl;
    }
    out
}

#[tokio::test]
async fn a_traced_device_records_submits_and_completions_failed_ones_too() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("usb.pcap");
    let trace = UsbTrace::create(&path).expect("create");
    let inner = Scripted {
        id: UsbId {
            bus: 1,
            address: 4,
            vendor_id: 0x0867,
            product_id: 0x3698,
            serial: None,
        },
        answers: VecDeque::from([
            Ok(vec![]),
            Ok(vec![0x00, 0x04]),
            Err(TransportError::Timeout {
                what: "reading 0x82".into(),
                timeout: Duration::from_secs(1),
            }),
            Err(TransportError::Stall("0x01".into())),
        ]),
    };
    let mut dev = TracedDevice::new(Box::new(inner), trace.clone());
    let t = Duration::from_secs(5);
    dev.bulk_out(Endpoint::Command, &[20, 0, 0, 0, 0x00, 0x20], t)
        .await
        .expect("write");
    assert_eq!(
        dev.bulk_in(Endpoint::Reply, 2, t).await.expect("read"),
        [0, 4]
    );
    assert!(dev.bulk_in(Endpoint::AdStream, 4096, t).await.is_err());
    assert!(dev.bulk_out(Endpoint::Command, &[21], t).await.is_err());
    trace.finish().expect("finish");

    let recs = records(&std::fs::read(&path).expect("read back"));
    let short: Vec<_> = recs
        .iter()
        .map(|(e, ep, status, len, data, _)| (*e, *ep, *status, *len, data.len()))
        .collect();
    assert_eq!(
        short,
        [
            (b'S', 0x01, -115, 6, 6),
            (b'C', 0x01, 0, 6, 0),
            (b'S', 0x81, -115, 2, 0),
            (b'C', 0x81, 0, 2, 2),
            (b'S', 0x82, -115, 4096, 0),
            (b'C', 0x82, -110, 0, 0),
            (b'S', 0x01, -115, 1, 1),
            (b'C', 0x01, -32, 0, 0),
        ]
    );
    for pair in recs.chunks(2) {
        assert_eq!(
            pair[0].5, pair[1].5,
            "a submit and its completion share an id"
        );
    }
    assert_ne!(recs[0].5, recs[2].5);
    // After finish, records are refused.
    assert!(trace
        .record(&Event {
            id: 1,
            event: EventType::Submit,
            transfer: TransferType::Bulk,
            endpoint: 1,
            device: 1,
            bus: 1,
            setup: None,
            time: SystemTime::now(),
            status: 0,
            urb_len: 0,
            data: &[],
        })
        .is_err());
}

#[test]
fn a_trace_that_cannot_be_created_names_its_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("no-such-folder").join("usb.pcap");
    let e = UsbTrace::create(&path).expect_err("no folder");
    assert_eq!(
        e.to_string(),
        format!(
            "USB trace file {}: cannot be created: its folder does not exist",
            path.display()
        )
    );
}

#[test]
fn statuses_are_the_kernel_errnos() {
    assert_eq!(status_of::<()>(&Ok(())), 0);
    assert_eq!(
        status_of::<()>(&Err(TransportError::Babble("x".into()))),
        -75
    );
    assert_eq!(
        status_of::<()>(&Err(TransportError::Disconnected("x".into()))),
        -19
    );
}
