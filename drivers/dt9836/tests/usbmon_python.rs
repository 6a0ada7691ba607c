//! A usbmon trace of a scripted board (firmware download, commands, a timeout, a stall,
//! a halt cleared), read back by the independent `tests/python/read_usbmon.py`.

#![allow(clippy::unwrap_used)]

use async_trait::async_trait;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use vinescan_dt9836::firmware::{self, Images};
use vinescan_dt9836::hex::Segment;
use vinescan_dt9836::transport::{Endpoint, TransportError, UsbDevice, UsbId, VendorRequest};
use vinescan_dt9836::usbmon::{TracedDevice, UsbTrace};

/// Control requests all succeed; bulk transfers answer from a script in order.
struct ScriptedBoard {
    id: UsbId,
    bulk: VecDeque<Result<Vec<u8>, TransportError>>,
}

impl ScriptedBoard {
    fn next(&mut self) -> Result<Vec<u8>, TransportError> {
        self.bulk.pop_front().expect("the script has an answer")
    }
}

#[async_trait]
impl UsbDevice for ScriptedBoard {
    fn id(&self) -> &UsbId {
        &self.id
    }
    async fn control_out(
        &mut self,
        _: VendorRequest,
        _: &[u8],
        _: Duration,
    ) -> Result<(), TransportError> {
        Ok(())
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
        Ok(())
    }
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs the reader on `file` for at most 60 s: (exit code, parsed JSON, stderr).
fn read_usbmon(file: &Path) -> (i32, serde_json::Value, String) {
    let script = workspace_root().join("tests/python/read_usbmon.py");
    let mut child = Command::new("python3")
        .arg(&script)
        .arg(file)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs (the reader needs only its standard library)");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if Instant::now() > deadline {
            child.kill().unwrap();
            panic!("read_usbmon.py did not finish within 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let json = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("reader printed no JSON ({e}): {stdout}\n{stderr}"));
    (out.status.code().unwrap_or(-1), json, stderr)
}

async fn write_trace(path: &Path) {
    let trace = UsbTrace::create(path).unwrap();
    let board = ScriptedBoard {
        id: UsbId {
            bus: 2,
            address: 7,
            vendor_id: 0x0867,
            product_id: 0x9836,
            serial: None,
        },
        bulk: VecDeque::from([
            Ok(vec![]),           // read version id (command 20)
            Ok(vec![0x00, 0x04]), // its answer
            Ok(vec![]),           // write 2 registers (command 23)
            Err(TransportError::Timeout {
                what: "A/D stream".into(),
                timeout: Duration::from_millis(50),
            }),
            Err(TransportError::Stall("command endpoint".into())), // command 21
        ]),
    };
    let mut dev = TracedDevice::new(Box::new(board), trace.clone());
    let images = Images {
        loader: vec![Segment {
            address: 0,
            data: vec![0x02; 1500],
        }],
        firmware: vec![
            Segment {
                address: 0,
                data: vec![0x03; 10],
            },
            Segment {
                address: 0x8000,
                data: vec![0x04; 20],
            },
        ],
    };
    firmware::download(&mut dev, &images).await.unwrap();
    let t = Duration::from_secs(5);
    dev.bulk_out(Endpoint::Command, &[20, 0, 0, 0, 0x00, 0x20], t)
        .await
        .unwrap();
    assert_eq!(dev.bulk_in(Endpoint::Reply, 2, t).await.unwrap(), [0, 4]);
    dev.bulk_out(
        Endpoint::Command,
        &[23, 0, 0, 0, 2, 0, 3, 0x0F, 0xFF, 0, 9, 0, 160],
        t,
    )
    .await
    .unwrap();
    assert!(dev.bulk_in(Endpoint::AdStream, 8192, t).await.is_err());
    assert!(dev
        .bulk_out(Endpoint::Command, &[21, 0, 0, 0, 0, 6, 0xF8, 0], t)
        .await
        .is_err());
    dev.clear_halt(Endpoint::Command).await.unwrap();
    trace.finish().unwrap();
}

#[tokio::test]
async fn the_python_reader_agrees_with_the_trace() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board.pcap");
    write_trace(&path).await;
    let (code, json, stderr) = read_usbmon(&path);
    assert_eq!(code, 0, "{json:#}\n{stderr}");
    assert_eq!(json["ok"], true);
    assert_eq!(json["link_type"], 220);
    assert_eq!(json["byte_order"], "little");
    // Download: hold, 2 loader chunks, release, 1 external write, hold, 1 write,
    // release = 8; clear halt 1; bulk 5.
    assert_eq!(json["submits"], 14, "{json:#}");
    assert_eq!(json["completes"], 14);
    assert_eq!(json["unmatched_submits"], 0);
    assert_eq!(json["command_codes"], serde_json::json!([20, 23, 21]));

    let control = json["control_requests"].as_array().unwrap();
    let seen: Vec<(u64, u64, u64, u64)> = control
        .iter()
        .map(|c| {
            (
                c["bmRequestType"].as_u64().unwrap(),
                c["bRequest"].as_u64().unwrap(),
                c["wValue"].as_u64().unwrap(),
                c["wLength"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        seen,
        [
            (0x40, 0xA0, 0xE600, 1),
            (0x40, 0xA0, 0x0000, 1024),
            (0x40, 0xA0, 0x0400, 476),
            (0x40, 0xA0, 0xE600, 1),
            (0x40, 0xA3, 0x8000, 20),
            (0x40, 0xA0, 0xE600, 1),
            (0x40, 0xA0, 0x0000, 10),
            (0x40, 0xA0, 0xE600, 1),
            (0x02, 0x01, 0x0000, 0), // CLEAR_FEATURE(ENDPOINT_HALT)
        ]
    );
    assert_eq!(control[8]["wIndex"], 0x01);
    assert!(control.iter().all(|c| c["status"] == 0));

    let ep = &json["endpoints"];
    assert_eq!(ep["0x01"]["direction"], "out");
    assert_eq!(ep["0x01"]["transfers"], 3);
    assert_eq!(ep["0x01"]["failed"], 1);
    assert_eq!(ep["0x01"]["statuses"]["-32"], 1);
    assert_eq!(ep["0x01"]["bytes"], 6 + 13);
    assert_eq!(ep["0x81"]["direction"], "in");
    assert_eq!(ep["0x81"]["bytes"], 2);
    assert_eq!(ep["0x82"]["statuses"]["-110"], 1);
    assert_eq!(ep["0x00"]["bytes"], 1024 + 476 + 20 + 10 + 4);
}

#[tokio::test]
async fn the_python_reader_catches_a_broken_trace() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("board.pcap");
    write_trace(&path).await;
    let good = std::fs::read(&path).unwrap();

    // The first record's captured-length field (record header 16 + offset 36) off by one.
    let mut bad = good.clone();
    bad[24 + 16 + 36] ^= 0x01;
    std::fs::write(&path, &bad).unwrap();
    let (code, json, _) = read_usbmon(&path);
    assert_eq!(code, 1, "{json:#}");
    assert_eq!(json["ok"], false);
    let errors = json["errors"].to_string();
    assert!(
        errors.contains("record 1: captured length field"),
        "{errors}"
    );

    // The last record (a completion) cut off: its submit stays unmatched.
    let mut cut = good.clone();
    cut.truncate(good.len() - 80);
    std::fs::write(&path, &cut).unwrap();
    let (code, json, _) = read_usbmon(&path);
    assert_eq!(code, 1, "{json:#}");
    assert_eq!(json["unmatched_submits"], 1);

    // Another link type is refused outright.
    let mut other = good;
    other[20] = 1; // LINKTYPE_ETHERNET
    std::fs::write(&path, &other).unwrap();
    let (code, json, _) = read_usbmon(&path);
    assert_eq!(code, 2);
    assert!(
        json["fatal"].as_str().unwrap().contains("link type 1"),
        "{json}"
    );
}
