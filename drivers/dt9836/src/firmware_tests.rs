use super::*;
use crate::eeprom::PRODUCT_ID_BOOT;
use crate::transport::Endpoint;
use async_trait::async_trait;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use vinescan_drivers::{DriverError, ErrorKind};

/// One control request as the fake saw it.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Call {
    request: u8,
    value: u16,
    index: u16,
    data: Vec<u8>,
}

/// A scripted device: records every control request, fails the `fail_at`-th (0-based)
/// with the given error. Bulk transfers are not part of a download and fail the test.
struct FakeDevice {
    id: UsbId,
    calls: Arc<Mutex<Vec<Call>>>,
    fail_at: Option<(usize, TransportError)>,
}

#[async_trait]
impl UsbDevice for FakeDevice {
    fn id(&self) -> &UsbId {
        &self.id
    }
    async fn control_out(
        &mut self,
        request: VendorRequest,
        data: &[u8],
        timeout: Duration,
    ) -> Result<(), TransportError> {
        assert_eq!(timeout, REQUEST_TIMEOUT);
        let mut calls = self.calls.lock().expect("calls lock");
        calls.push(Call {
            request: request.request,
            value: request.value,
            index: request.index,
            data: data.to_vec(),
        });
        match &self.fail_at {
            Some((n, e)) if *n + 1 == calls.len() => Err(e.clone()),
            _ => Ok(()),
        }
    }
    async fn bulk_out(&mut self, _: Endpoint, _: &[u8], _: Duration) -> Result<(), TransportError> {
        panic!("a download makes no bulk transfer")
    }
    async fn bulk_in(
        &mut self,
        _: Endpoint,
        _: usize,
        _: Duration,
    ) -> Result<Vec<u8>, TransportError> {
        panic!("a download makes no bulk transfer")
    }
    async fn clear_halt(&mut self, _: Endpoint) -> Result<(), TransportError> {
        panic!("a download clears no halt")
    }
}

fn board(product_id: u16, address: u8, serial: Option<&str>) -> UsbId {
    UsbId {
        bus: 1,
        address,
        vendor_id: VENDOR_ID,
        product_id,
        serial: serial.map(str::to_owned),
    }
}

fn fake(fail_at: Option<(usize, TransportError)>) -> (FakeDevice, Arc<Mutex<Vec<Call>>>) {
    let calls = Arc::new(Mutex::new(Vec::new()));
    let dev = FakeDevice {
        id: board(PRODUCT_ID_BOOT, 5, None),
        calls: calls.clone(),
        fail_at,
    };
    (dev, calls)
}

fn seg(address: u16, len: usize, fill: u8) -> Segment {
    Segment {
        address,
        data: vec![fill; len],
    }
}

fn hold() -> Call {
    Call {
        request: 0xA0,
        value: 0xE600,
        index: 0,
        data: vec![1],
    }
}

fn release() -> Call {
    Call {
        request: 0xA0,
        value: 0xE600,
        index: 0,
        data: vec![0],
    }
}

/// (request, address, length) of the writes, CPUCS writes as ("hold"/"release").
fn summary(calls: &[Call]) -> Vec<String> {
    calls
        .iter()
        .map(|c| {
            if c == &hold() {
                "hold".to_owned()
            } else if c == &release() {
                "release".to_owned()
            } else {
                format!("{:02X}@{:04X}+{}", c.request, c.value, c.data.len())
            }
        })
        .collect()
}

fn images() -> Images {
    Images {
        // 2500 bytes: three chunks of 1024, 1024, 452.
        loader: vec![seg(0x0000, 2500, 0x11), seg(0x3000, 16, 0x12)],
        firmware: vec![
            seg(0x0000, 100, 0x21),
            // Crosses the end of program RAM: 16 bytes on-chip, 16 external.
            seg(0x3FF0, 32, 0x22),
            seg(0x8000, 1500, 0x23),
            // Crosses into scratch RAM: 0x10 external, 0x10 on-chip.
            seg(0xDFF0, 32, 0x24),
        ],
    }
}

#[tokio::test]
async fn download_holds_loads_releases_in_order_and_chunks() {
    let (mut dev, calls) = fake(None);
    download(&mut dev, &images()).await.expect("download");
    let calls = calls.lock().expect("calls lock").clone();
    assert_eq!(
        summary(&calls),
        [
            "hold",
            "A0@0000+1024",
            "A0@0400+1024",
            "A0@0800+452",
            "A0@3000+16",
            "release",
            "A3@4000+16",
            "A3@8000+1024",
            "A3@8400+476",
            "A3@DFF0+16",
            "hold",
            "A0@0000+100",
            "A0@3FF0+16",
            "A0@E000+16",
            "release",
        ]
    );
    assert!(calls
        .iter()
        .all(|c| c.index == 0 && c.data.len() <= CHUNK_LEN));
    // The bytes go where they belong: the split keeps each half's content.
    assert_eq!(calls[6].data, vec![0x22; 16]);
    assert_eq!(calls[13].data, vec![0x24; 16]);
    let written: usize = calls
        .iter()
        .filter(|c| c.value != CPUCS)
        .map(|c| c.data.len())
        .sum();
    assert_eq!(written, 2500 + 16 + 100 + 32 + 1500 + 32);
}

#[tokio::test]
async fn a_firmware_without_external_ram_still_runs_the_loader() {
    let (mut dev, calls) = fake(None);
    let images = Images {
        loader: vec![seg(0x0000, 10, 1)],
        firmware: vec![seg(0x0000, 10, 2)],
    };
    download(&mut dev, &images).await.expect("download");
    assert_eq!(
        summary(&calls.lock().expect("calls lock")),
        [
            "hold",
            "A0@0000+10",
            "release",
            "hold",
            "A0@0000+10",
            "release"
        ]
    );
}

#[tokio::test]
async fn the_final_release_may_disconnect() {
    // 6 requests with the small images: the 6th (index 5) is the final release.
    let images = Images {
        loader: vec![seg(0x0000, 10, 1)],
        firmware: vec![seg(0x0000, 10, 2)],
    };
    let (mut dev, _) = fake(Some((5, TransportError::Disconnected("x".into()))));
    download(&mut dev, &images)
        .await
        .expect("re-enumerating is success");
    let (mut dev, _) = fake(Some((5, TransportError::Stall("x".into()))));
    let e = download(&mut dev, &images)
        .await
        .expect_err("a stall is not");
    assert!(
        e.to_string()
            .starts_with("firmware download, starting the firmware: "),
        "{e}"
    );
}

#[tokio::test]
async fn a_refused_write_names_its_step_and_address_and_stops() {
    let stall = TransportError::Stall("vendor request 0xA3 at 0x8400".into());
    // Index 8: the second external write (0x8400).
    let (mut dev, calls) = fake(Some((8, stall)));
    let e = download(&mut dev, &images()).await.expect_err("stall");
    assert_eq!(e.kind(), ErrorKind::Protocol);
    assert_eq!(
        e.to_string(),
        "firmware download, writing the firmware's external RAM through the loader at \
         0x8400: vendor request 0xA3 at 0x8400: the endpoint stalled"
    );
    assert_eq!(
        calls.lock().expect("calls lock").len(),
        9,
        "nothing after the failure"
    );

    let (mut dev, _) = fake(Some((0, TransportError::Disconnected("x".into()))));
    let e = download(&mut dev, &images()).await.expect_err("gone");
    assert_eq!(e.kind(), ErrorKind::Disconnected);
    assert!(
        e.to_string().contains("holding the CPU for the loader"),
        "{e}"
    );
}

#[test]
fn split_keeps_every_byte_once() {
    let segs = vec![seg(0x3F00, 0xA200, 7)]; // 0x3F00..0xE100
    let (inside, outside) = split_on_chip(&segs);
    let ranges = |v: &[Segment]| v.iter().map(|s| (s.address, s.end())).collect::<Vec<_>>();
    assert_eq!(ranges(&inside), [(0x3F00, 0x4000), (0xE000, 0xE100)]);
    assert_eq!(ranges(&outside), [(0x4000, 0xE000)]);
    // The top of the address space is external.
    let (inside, outside) = split_on_chip(&[seg(0xFFF0, 16, 1)]);
    assert!(inside.is_empty());
    assert_eq!(ranges(&outside), [(0xFFF0, 0x10000)]);
}

/// An Intel HEX data record.
fn record(address: u16, data: &[u8]) -> String {
    let mut bytes = vec![data.len() as u8, (address >> 8) as u8, address as u8, 0];
    bytes.extend_from_slice(data);
    let sum = bytes.iter().fold(0u8, |s, b| s.wrapping_add(*b));
    bytes.push(sum.wrapping_neg());
    let hex: String = bytes.iter().map(|b| format!("{b:02X}")).collect();
    format!(":{hex}\n")
}

#[test]
fn files_load_with_their_ranges_and_missing_ones_are_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let loader = dir.path().join("loader.hex");
    let fw = dir.path().join("dt9836.fw");
    std::fs::write(&loader, record(0x0000, &[1, 2, 3]) + ":00000001FF\n").expect("write");
    std::fs::write(
        &fw,
        record(0x0000, &[4]) + &record(0x9000, &[5, 6]) + ":00000001FF\n",
    )
    .expect("write");
    let images = Images::load(&loader, &fw).expect("load");
    assert_eq!(
        images.loader,
        [Segment {
            address: 0,
            data: vec![1, 2, 3]
        }]
    );
    assert_eq!(images.firmware.len(), 2);

    // The loader may only use internal RAM.
    let e = Images::load(&fw, &fw).expect_err("external loader");
    assert!(matches!(e, Dt9836Error::Hex(_)), "{e}");
    assert!(e.to_string().contains("fall outside the allowed"), "{e}");

    let missing = dir.path().join("nope.fw");
    let e = Images::load(&loader, &missing).expect_err("missing");
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    let text = e.to_string();
    assert!(
        text.starts_with(&format!(
            "firmware file {}: no such file",
            missing.display()
        )),
        "{text}"
    );

    let e = load_hex(dir.path(), hex::FX2_ADDRESS_SPACE).expect_err("a directory");
    assert!(
        e.to_string().contains(&dir.path().display().to_string()),
        "{e}"
    );

    let binary = dir.path().join("binary.fw");
    std::fs::write(&binary, [0xFF, 0xFE, 0x00, 0xC3]).expect("write");
    let e = load_hex(&binary, hex::FX2_ADDRESS_SPACE).expect_err("binary");
    assert!(e.to_string().contains("not a text file"), "{e}");
}

/// A bus whose `find` answers from a script (the last answer repeats) and whose `open`
/// hands out a [`FakeDevice`] sharing one call log.
struct FakeBus {
    answers: Mutex<VecDeque<Vec<UsbId>>>,
    finds: Mutex<usize>,
    calls: Arc<Mutex<Vec<Call>>>,
}

impl FakeBus {
    fn new(answers: Vec<Vec<UsbId>>) -> FakeBus {
        FakeBus {
            answers: Mutex::new(answers.into()),
            finds: Mutex::new(0),
            calls: Arc::new(Mutex::new(Vec::new())),
        }
    }
}

#[async_trait]
impl UsbBus for FakeBus {
    async fn find(&self, vendor_id: u16) -> Result<Vec<UsbId>, TransportError> {
        assert_eq!(vendor_id, VENDOR_ID);
        *self.finds.lock().expect("finds lock") += 1;
        let mut answers = self.answers.lock().expect("answers lock");
        if answers.len() > 1 {
            Ok(answers.pop_front().unwrap_or_default())
        } else {
            Ok(answers.front().cloned().unwrap_or_default())
        }
    }
    async fn open(&self, id: &UsbId) -> Result<Box<dyn UsbDevice>, TransportError> {
        Ok(Box::new(FakeDevice {
            id: id.clone(),
            calls: self.calls.clone(),
            fail_at: None,
        }))
    }
}

#[tokio::test(start_paused = true)]
async fn the_wait_skips_other_boards_and_matches_the_serial() {
    let other_running = board(PRODUCT_ID_RUNNING, 3, Some("B"));
    let bus = FakeBus::new(vec![
        vec![board(PRODUCT_ID_BOOT, 5, Some("A")), other_running.clone()],
        vec![other_running.clone()],
        vec![
            other_running.clone(),
            board(PRODUCT_ID_RUNNING, 6, Some("C")),
        ],
        vec![
            other_running.clone(),
            board(PRODUCT_ID_RUNNING, 7, Some("A")),
        ],
    ]);
    let found = wait_for_board(&bus, Some("A"), &[], Duration::from_secs(5))
        .await
        .expect("board A");
    assert_eq!(found.address, 7);
    assert_eq!(*bus.finds.lock().expect("finds lock"), 4);

    // Serial unknown: the board that was already running does not count.
    let bus = FakeBus::new(vec![
        vec![other_running.clone()],
        vec![other_running.clone(), board(PRODUCT_ID_RUNNING, 9, None)],
    ]);
    let found = wait_for_board(&bus, None, &[other_running], Duration::from_secs(5))
        .await
        .expect("new board");
    assert_eq!(found.address, 9);
}

#[tokio::test(start_paused = true)]
async fn the_wait_gives_up_at_its_deadline() {
    let bus = FakeBus::new(vec![vec![board(PRODUCT_ID_BOOT, 5, None)]]);
    let start = tokio::time::Instant::now();
    let e = wait_for_board(&bus, Some("1234"), &[], Duration::from_secs(3))
        .await
        .expect_err("never comes");
    assert_eq!(start.elapsed(), Duration::from_secs(3));
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert_eq!(
        e.to_string(),
        "no DT9836 running its firmware (product id 0x3698, serial 1234) appeared within 3s \
         after the download: is the firmware file the DT9836's?"
    );
    // One look at the start, one per 100 ms, one at the deadline.
    assert_eq!(*bus.finds.lock().expect("finds lock"), 31);
}

#[tokio::test(start_paused = true)]
async fn load_board_downloads_then_finds_the_new_device() {
    let boot = board(PRODUCT_ID_BOOT, 5, Some("S1"));
    let bus = FakeBus::new(vec![
        vec![boot.clone()],
        vec![],
        vec![board(PRODUCT_ID_RUNNING, 8, Some("S1"))],
    ]);
    let images = Images {
        loader: vec![seg(0x0000, 10, 1)],
        firmware: vec![seg(0x0000, 10, 2), seg(0x4000, 4, 3)],
    };
    let running = load_board(&bus, &boot, &images, REENUMERATION_TIMEOUT)
        .await
        .expect("load");
    assert_eq!(
        (running.product_id, running.address),
        (PRODUCT_ID_RUNNING, 8)
    );
    assert_eq!(
        summary(&bus.calls.lock().expect("calls lock")),
        [
            "hold",
            "A0@0000+10",
            "release",
            "A3@4000+4",
            "hold",
            "A0@0000+10",
            "release"
        ]
    );
}
