//! The A/D sample stream (endpoint 0x82) into channel-major `i16` counts.
//!
//! Pure: feed the bytes of each bulk transfer to a [`Deinterleaver`] as they come (a
//! transfer may end anywhere, even inside a sample), then [`Deinterleaver::finish`]
//! gives one `Vec<i16>` per channel. The byte order, coding and sample order are the
//! unconfirmed ones of [`crate::assumptions`]: [`SAMPLE_BYTE_ORDER`],
//! [`SAMPLE_CODING`], [`SCAN_ORDER`].

use crate::assumptions::{sample, SAMPLE_BYTE_ORDER, SAMPLE_CODING, SCAN_ORDER};
use crate::error::Dt9836Error;

/// The most A/D channels a DT9836 has.
pub const MAX_CHANNELS: usize = 12;

/// Sorts an interleaved A/D stream into one run of counts per channel.
#[derive(Debug, Clone)]
pub struct Deinterleaver {
    /// One run per channel.
    runs: Vec<Vec<i16>>,
    /// The first byte of a sample split across two pushes.
    half: Option<u8>,
    /// The channel the next sample belongs to.
    next: usize,
}

impl Deinterleaver {
    /// For `channels` enabled A/D channels (1 to [`MAX_CHANNELS`]).
    pub fn new(channels: usize) -> Result<Self, Dt9836Error> {
        if !(1..=MAX_CHANNELS).contains(&channels) {
            return Err(Dt9836Error::ChannelCount {
                given: channels,
                max: MAX_CHANNELS,
            });
        }
        // The only order assumed so far; a match makes a new one a compile error here.
        match SCAN_ORDER {
            crate::assumptions::ScanOrder::InterleavedAscending => {}
        }
        Ok(Self {
            runs: vec![Vec::new(); channels],
            half: None,
            next: 0,
        })
    }

    /// Reserves room for `scans` more scans in every channel.
    pub fn reserve(&mut self, scans: usize) {
        for r in &mut self.runs {
            r.reserve(scans);
        }
    }

    /// Takes the next bytes of the stream, cut anywhere.
    pub fn push(&mut self, mut bytes: &[u8]) {
        if let Some(first) = self.half.take() {
            let Some((&second, rest)) = bytes.split_first() else {
                self.half = Some(first);
                return;
            };
            self.put([first, second]);
            bytes = rest;
        }
        // Finish the scan in progress sample by sample, then take whole scans at once.
        while self.next != 0 && bytes.len() >= 2 {
            self.put([bytes[0], bytes[1]]);
            bytes = &bytes[2..];
        }
        let channels = self.runs.len();
        let mut scans = bytes.chunks_exact(2 * channels);
        for scan in &mut scans {
            for (run, s) in self.runs.iter_mut().zip(scan.chunks_exact(2)) {
                run.push(sample([s[0], s[1]], SAMPLE_BYTE_ORDER, SAMPLE_CODING));
            }
        }
        let mut pairs = scans.remainder().chunks_exact(2);
        for p in &mut pairs {
            self.put([p[0], p[1]]);
        }
        self.half = pairs.remainder().first().copied();
    }

    /// Complete scans so far.
    pub fn scans(&self) -> usize {
        self.runs.last().map_or(0, Vec::len)
    }

    /// The counts, one `Vec` per channel in channel order. The stream must end on a
    /// scan boundary: a partial scan is an error (bytes lost or channels miscounted).
    pub fn finish(self) -> Result<Vec<Vec<i16>>, Dt9836Error> {
        if self.next != 0 || self.half.is_some() {
            let bytes = 2 * self.next + usize::from(self.half.is_some());
            return Err(Dt9836Error::PartialScan {
                channels: self.runs.len(),
                bytes,
            });
        }
        Ok(self.runs)
    }

    fn put(&mut self, bytes: [u8; 2]) {
        let count = sample(bytes, SAMPLE_BYTE_ORDER, SAMPLE_CODING);
        if let Some(run) = self.runs.get_mut(self.next) {
            run.push(count);
        }
        self.next = (self.next + 1) % self.runs.len();
    }
}

/// A whole stream at once: [`Deinterleaver`] in one call.
pub fn deinterleave(bytes: &[u8], channels: usize) -> Result<Vec<Vec<i16>>, Dt9836Error> {
    let mut d = Deinterleaver::new(channels)?;
    d.reserve(bytes.len() / (2 * channels));
    d.push(bytes);
    d.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_drivers::{DriverError, ErrorKind};

    /// 2 scans of 3 channels, each sample little-endian (assumed): channel c of scan s
    /// holds 100·s + c, scan 1 channel 2 holds −2 (0xFFFE → bytes FE FF).
    const STREAM: [u8; 12] = [
        0x00, 0x00, // scan 0, ch 0: 0
        0x01, 0x00, // scan 0, ch 1: 1
        0x02, 0x00, // scan 0, ch 2: 2
        0x64, 0x00, // scan 1, ch 0: 100
        0x65, 0x00, // scan 1, ch 1: 101
        0xFE, 0xFF, // scan 1, ch 2: −2
    ];

    #[test]
    fn interleaved_scans_become_channel_major_runs() {
        let runs = deinterleave(&STREAM, 3).unwrap();
        assert_eq!(runs, vec![vec![0, 100], vec![1, 101], vec![2, -2]]);
    }

    #[test]
    fn transfers_may_end_anywhere() {
        for cut in 0..=STREAM.len() {
            for cut2 in cut..=STREAM.len() {
                let mut d = Deinterleaver::new(3).unwrap();
                d.push(&STREAM[..cut]);
                d.push(&STREAM[cut..cut2]);
                d.push(&[]);
                d.push(&STREAM[cut2..]);
                assert_eq!(d.scans(), 2);
                assert_eq!(
                    d.finish().unwrap(),
                    vec![vec![0, 100], vec![1, 101], vec![2, -2]],
                    "cut at {cut}, {cut2}"
                );
            }
        }
    }

    #[test]
    fn a_partial_scan_is_an_error() {
        // One sample short of two scans: 5 samples, so channels 0 and 1 of scan 1.
        let e = deinterleave(&STREAM[..10], 3).unwrap_err();
        assert_eq!(
            e,
            Dt9836Error::PartialScan {
                channels: 3,
                bytes: 4
            }
        );
        assert_eq!(e.kind(), ErrorKind::Protocol);
        // Half a sample.
        assert!(matches!(
            deinterleave(&STREAM[..11], 3),
            Err(Dt9836Error::PartialScan { bytes: 5, .. })
        ));
    }

    #[test]
    fn channel_counts_outside_one_to_twelve_are_refused() {
        for n in [0, 13] {
            let e = Deinterleaver::new(n).unwrap_err();
            assert_eq!(e, Dt9836Error::ChannelCount { given: n, max: 12 });
            assert_eq!(e.kind(), ErrorKind::InvalidArgument);
        }
        // The same 6 samples read as 6 channels are one scan; no bytes, no scans.
        assert_eq!(deinterleave(&STREAM, 6).unwrap()[5], vec![-2]);
        assert_eq!(deinterleave(&[], 12).unwrap(), vec![Vec::<i16>::new(); 12]);
    }
}
