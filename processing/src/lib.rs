//! # vinescan-processing
//!
//! Pure signal-processing functions of the thesis's acoustic pipeline (ch. 5 §4 and
//! app. 1 §IV–V): no I/O, no runtime, `f64` in and out. Start small, stay faithful:
//!
//! | step | function | thesis |
//! |---|---|---|
//! | far-field receive (plain mean of the 12 ring channels) | [`far_field_sum`] | ch. 5 §4 |
//! | near-field RX beamforming to a depth z | [`delay_and_sum`] | ch. 5 §4, app. 1 §IV |
//! | transmit reference at the ADC rate | [`resample_reference`] | ch. 5 eq. 1 |
//! | cross-correlation with the reference | [`matched_filter`] | ch. 5 §4 |
//! | echo envelope and range of its peak | [`envelope`], [`envelope_peak_range_mm`] | ch. 5 §4 |
//! | RMS windowing into 10 mm depth bins | [`rms_windows`], [`rms_window_centre_range_mm`] | app. 1 §V |
//! | the whole per-point pipeline (RX/TX beamforming, notch, correlation, mean, variance, RMS bins) | [`PointProcessor`] | ch. 5 §4, app. 1 §IV–V |
//! | the scan's volume, occupancy, variance filter, mL per region | [`ScanVolume`] | app. 1 §V |
//! | the beam pattern of each mode: a reflector swept laterally through the pipeline | [`beam_pattern::sweep`] | ch. 5 Fig. 14 |
//! | a phase's occupied voxels in the vine frame | [`occupied_voxels`] | app. 1 §V |
//! | isosurfaces of a phase (marching tetrahedra) | [`phase_isosurface`] | app. 1 §V |
//! | berry candidates: depth-map peaks with their persistence | [`depth_peaks::depth_peaks`] | ch. 4 §3 |
//! | mask-edge distance, back-projection, sphere growing | [`berry_sizing`] | ch. 4 §3–5 |
//! | the edge filter at the peaks only | [`edge_test::EdgeTest`] | ch. 4 §3 |
//! | the same-surface mean; drops of a peak's surface to a deeper one; a berry's seen outline | [`surface_mean`], [`drop_off`], [`outline`] | — |
//! | berries of a depth frame, the chain assembled | [`berries::BerryDetector`] | ch. 4 §3–5 |
//! | depth points into the colour image (nearest kept) | [`registration`] | ch. 4 eq. 1–4 |
//! | snapping 2-D detections to depth peaks | [`peak_snap`] | ch. 4 eq. 5–8 |
//! | found berries scored against true ones (simulated bunches) | [`berry_score`] | — |
//!
//! ```
//! use vinescan_processing::{matched_filter, resample_reference, envelope_peak_range_mm};
//! use vinescan_protocol::waveform::Chirp;
//! let fs = 225_000.0;
//! let c = 345.0;
//! let h = resample_reference(&Chirp::default(), fs);
//! // An echo from 800 mm: round trip 1.6 m.
//! let delay = (1.6 / c * fs) as usize;
//! let mut s = vec![0.0; 4500];
//! for (k, v) in h.iter().enumerate() { s[delay + k] += 0.5 * v; }
//! let r = matched_filter(&s, &h);
//! let (range, _) = envelope_peak_range_mm(&r, fs, c, 500.0).expect("test value");
//! assert!((range - 800.0).abs() < 2.0);
//! ```

pub mod beam_pattern;
mod beamforming;
pub mod berries;
pub mod berry_score;
pub mod berry_sizing;
mod correlation;
pub mod depth_peaks;
pub mod drop_off;
pub mod edge_test;
pub mod frame_shape;
pub mod isosurface;
pub mod outline;
pub mod peak_snap;
pub mod pipeline;
pub mod quality;
pub mod registration;
pub mod surface_mean;
#[cfg(test)]
mod test_maps;
#[cfg(test)]
mod test_rng;
pub mod volume;
pub mod voxels;
mod windows;

pub use beamforming::{delay_and_sum, far_field_sum, ring_delay_s};
pub use correlation::{envelope, envelope_peak_range_mm, matched_filter, resample_reference};
pub use isosurface::{marching_tetrahedra, phase_isosurface, IsoField, Mesh, ScalarGrid};
pub use pipeline::{
    transmit_reference, Notch, PointProcessor, PointProfile, PointSignals, ProcessError,
};
pub use volume::{Occupancy, PhaseVolume, PointVoxels, RegionVolume, ScanVolume};
pub use voxels::{occupied_voxels, Voxel};
pub use windows::{rms_window_centre_range_mm, rms_windows};
