//! The geometry of the thesis's ultrasonic array (ch. 5 §2, Table 1) and its elements'
//! directivity, for the array echo model ([`crate::array_echo`]).
//!
//! The array lies in the rig frame's plane `z = 0`, centred on the origin, every element
//! facing +z. Ring radii are [`TX_RING_RADII_MM`] (10 transducer rings, 160 Murata
//! MA40H1S-R) and [`MIC_RING_RADII_MM`] (12 microphone rings, 204 MEMS microphones).
//!
//! Assumptions (the thesis places the elements on multi-arm spirals and gives neither
//! the count per ring nor their angles):
//! - Element counts are proportional to the ring radius (even linear density around
//!   every ring), rounded by largest remainder so they sum to 204 microphones and 160
//!   transducers: microphones 6 8 10 12 14 16 18 20 22 24 26 28, transducers 3 10 12 14
//!   16 17 19 21 23 25 ([`MIC_RING_COUNTS`], [`TX_RING_COUNTS`], tested).
//! - Elements are evenly spaced on their ring: element `j` of a ring of `n` sits at the
//!   angle `2π·j/n + φ`, with `φ = 0` for microphone rings and `φ = π/n` (half a step)
//!   for transducer rings, so transducers and microphones sharing a radius interleave.
//! - Transducer directivity: a rigid circular piston in a baffle,
//!   `D(θ) = 2·J₁(ka·sinθ)/(ka·sinθ)` with `k = 2πf/c` and an aperture radius
//!   [`TRANSDUCER_APERTURE_RADIUS_MM`] = 5 mm (the MA40H1S-R's ≈ 10 mm face), the same on
//!   the direct coupling path (θ = 90°).
//! - The MEMS microphones are omnidirectional (their ports are far smaller than the
//!   ≈ 6 mm wavelength) with a flat response over the band: the thesis gives no
//!   microphone response, so only the transducers band-pass the signal (on transmit).

use crate::geometry::Vec3;
pub use vinescan_protocol::acoustics::{MIC_RING_RADII_MM, TX_RING_RADII_MM};

/// Aperture radius of a transducer's piston model, mm (assumption: MA40H1S-R ≈ 10 mm
/// face).
pub const TRANSDUCER_APERTURE_RADIUS_MM: f64 = 5.0;
/// Number of microphones (thesis ch. 5 §2).
pub const MIC_COUNT: usize = 204;
/// Number of transducers (thesis ch. 5 §2).
pub const TX_COUNT: usize = 160;
/// Microphones per ring, rings 1–12 (assumption: proportional to the radius).
pub const MIC_RING_COUNTS: [usize; 12] = [6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28];
/// Transducers per ring, rings 1–10 (assumption: proportional to the radius).
pub const TX_RING_COUNTS: [usize; 10] = [3, 10, 12, 14, 16, 17, 19, 21, 23, 25];

/// Counts proportional to `radii`, summing to `total`, by largest remainder.
pub fn counts_proportional_to_radius(radii: &[f64], total: usize) -> Vec<usize> {
    let sum: f64 = radii.iter().sum();
    let exact: Vec<f64> = radii.iter().map(|r| r / sum * total as f64).collect();
    let mut counts: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
    let mut order: Vec<usize> = (0..radii.len()).collect();
    order.sort_by(|&a, &b| (exact[b] - exact[b].floor()).total_cmp(&(exact[a] - exact[a].floor())));
    let missing = total.saturating_sub(counts.iter().sum());
    for &i in order.iter().take(missing) {
        counts[i] += 1;
    }
    counts
}

/// One element: its position (z = 0) and its ring (0-based).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Element {
    /// Position, rig frame, mm.
    pub pos: Vec3,
    /// Ring index, 0-based.
    pub ring: usize,
}

/// The array's elements.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayGeometry {
    /// The 160 transducers, ring by ring.
    pub tx: Vec<Element>,
    /// The 204 microphones, ring by ring.
    pub mics: Vec<Element>,
}

fn ring_elements(radii: &[f64], counts: &[usize], half_step: bool) -> Vec<Element> {
    let mut out = Vec::new();
    for (ring, (&r, &n)) in radii.iter().zip(counts).enumerate() {
        let step = std::f64::consts::TAU / n.max(1) as f64;
        let phi0 = if half_step { step / 2.0 } else { 0.0 };
        for j in 0..n {
            let a = phi0 + step * j as f64;
            out.push(Element {
                pos: [r * a.cos(), r * a.sin(), 0.0],
                ring,
            });
        }
    }
    out
}

impl ArrayGeometry {
    /// The thesis's array with the assumed counts and angles (module docs).
    pub fn thesis() -> Self {
        Self {
            tx: ring_elements(&TX_RING_RADII_MM, &TX_RING_COUNTS, true),
            mics: ring_elements(&MIC_RING_RADII_MM, &MIC_RING_COUNTS, false),
        }
    }
}

/// The Bessel function `J₁(x)/x` (→ 1/2 at 0), Abramowitz & Stegun 9.4.4 and 9.4.6
/// (absolute error below 1e-7).
pub fn bessel_j1_over_x(x: f64) -> f64 {
    let ax = x.abs();
    if ax <= 3.0 {
        let y = (x / 3.0) * (x / 3.0);
        0.5 + y
            * (-0.562_499_85
                + y * (0.210_935_73
                    + y * (-0.039_542_89
                        + y * (0.004_433_19 + y * (-0.000_317_61 + y * 0.000_011_09)))))
    } else {
        let u = 3.0 / ax;
        let f1 = 0.797_884_56
            + u * (0.000_001_56
                + u * (0.016_596_67
                    + u * (0.000_171_05
                        + u * (-0.002_495_11 + u * (0.001_136_53 - u * 0.000_200_33)))));
        let t1 = ax - 2.356_194_49
            + u * (0.124_996_12
                + u * (0.000_056_50
                    + u * (-0.006_378_79
                        + u * (0.000_743_48 + u * (0.000_798_24 - u * 0.000_291_66)))));
        // J₁ is odd, so J₁(x)/x is even.
        f1 * t1.cos() / (ax * ax.sqrt())
    }
}

/// Circular-piston directivity `2·J₁(ka·sinθ)/(ka·sinθ)` for wavenumber `k_per_mm`,
/// aperture radius `a_mm` and `sin θ`.
pub fn piston_directivity(k_per_mm: f64, a_mm: f64, sin_theta: f64) -> f64 {
    2.0 * bessel_j1_over_x(k_per_mm * a_mm * sin_theta)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn element_counts_follow_the_radii_and_sum_to_the_thesis_totals() {
        assert_eq!(
            counts_proportional_to_radius(&MIC_RING_RADII_MM, MIC_COUNT),
            MIC_RING_COUNTS
        );
        assert_eq!(
            counts_proportional_to_radius(&TX_RING_RADII_MM, TX_COUNT),
            TX_RING_COUNTS
        );
        let g = ArrayGeometry::thesis();
        assert_eq!(g.tx.len(), TX_COUNT);
        assert_eq!(g.mics.len(), MIC_COUNT);
        for e in g.mics.iter().chain(&g.tx) {
            let r = (e.pos[0].powi(2) + e.pos[1].powi(2)).sqrt();
            let want = if g.mics.contains(e) {
                MIC_RING_RADII_MM[e.ring]
            } else {
                TX_RING_RADII_MM[e.ring]
            };
            assert!((r - want).abs() < 1e-9);
        }
        // Neighbouring transducers on a ring are at least one face (10 mm) apart.
        for (r, n) in TX_RING_RADII_MM.iter().zip(TX_RING_COUNTS) {
            let gap = 2.0 * r * (std::f64::consts::PI / n as f64).sin();
            assert!(gap >= 2.0 * TRANSDUCER_APERTURE_RADIUS_MM, "{r} mm: {gap}");
        }
    }

    #[test]
    fn bessel_and_piston_match_known_values() {
        // J₁(1) = 0.4400505857, J₁(5) = −0.3275791376, first zero 3.831706.
        assert!((bessel_j1_over_x(1.0) - 0.440_050_585_7).abs() < 1e-7);
        assert!((bessel_j1_over_x(5.0) * 5.0 + 0.327_579_137_6).abs() < 1e-7);
        assert!((bessel_j1_over_x(-5.0) - bessel_j1_over_x(5.0)).abs() < 1e-15);
        assert!(bessel_j1_over_x(3.831_706).abs() < 1e-6);
        assert!((piston_directivity(1.0, 5.0, 0.0) - 1.0).abs() < 1e-12);
        // −3 dB of a piston at ka·sinθ = 1.616.
        let d = piston_directivity(1.0, 1.0, 1.616);
        assert!((20.0 * d.log10() + 3.0).abs() < 0.05, "{d}");
    }
}
