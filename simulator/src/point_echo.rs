//! One point scatterer's echo on the thesis's array, alone: the array echo model's own
//! path ([`crate::array`], the model behind `sim.world.echo_model = "array"`) for a
//! single reflector, with no other scatterer, no direct coupling or ringing, no noise and
//! no quantisation. For experiments on the array itself, such as the beam pattern
//! (`vinescan beam-pattern`), so that they measure the model the scans are made with.

use crate::array_echo::ArrayEchoModel;
use crate::echo::Reflector;
use crate::geometry::Vec3;
use vinescan_protocol::waveform::Waveform;

/// Synthesises one point reflector's echo, noiseless, on the array model.
#[derive(Debug)]
pub struct PointEcho {
    model: ArrayEchoModel,
    waveform: Waveform,
    temperature_c: f64,
    samples: usize,
    channels: usize,
}

impl PointEcho {
    /// Echoes recorded at `fs_hz` for `samples` samples on `channels` ring channels (at
    /// most 12), transmitting `waveform` through air at `temperature_c`.
    pub fn new(
        fs_hz: f64,
        samples: usize,
        channels: usize,
        waveform: Waveform,
        temperature_c: f64,
    ) -> Self {
        let model = ArrayEchoModel::new(fs_hz, samples, channels, 0.0, 0);
        let channels = channels.min(vinescan_protocol::acoustics::MIC_RING_RADII_MM.len());
        Self {
            model,
            waveform,
            temperature_c,
            samples,
            channels,
        }
    }

    /// Channels of a recording (the microphone rings recorded).
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// The echo of a reflector at `pos_mm` (rig frame: the array at the origin facing
    /// +z) with `reflectivity` (1 = an 8 mm berry's specular point), counts,
    /// channel-major `channels × samples`.
    pub fn echo_counts(&mut self, pos_mm: Vec3, reflectivity: f64) -> Vec<f32> {
        self.model.prepare(&self.waveform, self.temperature_c);
        let mut out = vec![0.0; self.channels * self.samples];
        self.model.add_reflectors(
            &mut out,
            &[Reflector {
                pos: pos_mm,
                reflectivity,
            }],
            self.temperature_c,
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::acoustics::speed_of_sound_m_s;
    use vinescan_protocol::waveform::Chirp;

    #[test]
    fn an_on_axis_reflector_echoes_at_its_range_with_the_calibrated_level() {
        let fs = 225_000.0;
        let w = Chirp::default().to_waveform(2, 10.0 / 32768.0);
        let mut p = PointEcho::new(fs, 4500, 12, w, 23.0);
        assert_eq!(p.channels(), 12);
        let x = p.echo_counts([0.0, 0.0, 1100.0], 1.0);
        assert_eq!(x.len(), 12 * 4500);
        let ch0 = &x[..4500];
        let (i_peak, peak) =
            ch0.iter().enumerate().fold(
                (0, 0.0f32),
                |a, (i, v)| if v.abs() > a.1 { (i, v.abs()) } else { a },
            );
        // The calibration of the model (array_echo.rs): ≈ 300 counts for this reflector.
        assert!((100.0..900.0).contains(&peak), "peak {peak}");
        // Nothing before the round trip but the band-limited synthesis's leakage (under
        // 1 % of the peak, the model's accuracy): no coupling, no noise.
        let arrival = (2.2 / speed_of_sound_m_s(23.0) * fs) as usize;
        let early = ch0[..arrival - 40]
            .iter()
            .fold(0.0f32, |a, v| a.max(v.abs()));
        assert!(early < 0.01 * peak, "{early} before the echo, peak {peak}");
        assert!(
            i_peak > arrival && i_peak < arrival + 600,
            "{i_peak} vs {arrival}"
        );
        // Off the beam, much weaker.
        let off = p.echo_counts([300.0, 0.0, 1100.0], 1.0);
        let off_peak = off[..4500].iter().fold(0.0f32, |a, v| a.max(v.abs()));
        assert!(off_peak < 0.2 * peak, "{off_peak} vs {peak}");
    }
}
