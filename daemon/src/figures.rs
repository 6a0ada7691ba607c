//! PNG depth slices of a scan's volumes (`vinescan process --png`), drawn with plotters'
//! bitmap backend into memory and encoded with `png`.
//!
//! Each cell is one voxel, `step_x × bin` (x–z) or `step_x × step_y` (x–y) pixels at
//! 1 px per mm (at least 2 px). Colour: the mean RMS in dB below the scan's maximum on
//! the ramp of [`crate::volume_ply::colour_db`] (−30 dB and below darkest); a white frame marks
//! an occupied voxel, a magenta one an occupied voxel the variance filter calls moving;
//! grey is a point that was not processed. Orientation: the `vine` frame of
//! `vinescan_processing::voxels`, seen from the array: x (minus the gantry x) grows to
//! the right; in x–z images depth grows downwards from the nearest bin at the top, in
//! x–y images y (minus the gantry y) grows upwards.
//!
//! The figures carry **no text** (no axes, labels or colour bar): plotters' text needs a
//! font, either from the system's font libraries (its `ttf` feature) or one bundled into
//! the binary, and neither is wanted here. What a file shows is in its name:
//! `<phase>_xz_row<j>.png` (grid row `j`, every row) and `<phase>_xy_<depth>mm.png`
//! (the bin of the phase's strongest echo, and four bins spread over the range).

use crate::volume_ply::{colour_db, db_below};
use plotters::prelude::*;
use vinescan_processing::ScanVolume;
use vinescan_protocol::config::ProcessingConfig;

/// A PNG file to write: its name and bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File name (no directory).
    pub name: String,
    /// The encoded PNG.
    pub png: Vec<u8>,
}

/// One cell of a slice: `None` for a point not processed.
type Cell = Option<(f64, f64)>;

/// The bins of the x–y slices of phase `phase`: its strongest bin and four spread over
/// the range, in depth order, without repeats.
pub fn xy_bins(volume: &ScanVolume, phase: usize) -> Vec<usize> {
    let n = volume.depths_mm.len();
    if n == 0 {
        return Vec::new();
    }
    let mut bins: Vec<usize> = (0..4).map(|q| (2 * q + 1) * n / 8).collect();
    let strongest = volume.phases.get(phase).and_then(|ph| {
        ph.points
            .iter()
            .flatten()
            .flat_map(|p| p.profile.mean_rms.iter().enumerate())
            .fold(None, |best: Option<(usize, f64)>, (i, &m)| match best {
                Some((_, b)) if b >= m => best,
                _ => Some((i, m)),
            })
    });
    if let Some((i, _)) = strongest {
        bins.push(i);
    }
    bins.retain(|&b| b < n);
    bins.sort_unstable();
    bins.dedup();
    bins
}

/// Every figure of phase `phase`: an x–z slice per grid row, x–y slices at [`xy_bins`].
pub fn phase_figures(
    volume: &ScanVolume,
    phase: usize,
    cfg: &ProcessingConfig,
    prefix: &str,
) -> Result<Vec<Figure>, String> {
    let Some(ph) = volume.phases.get(phase) else {
        return Ok(Vec::new());
    };
    let rule = volume.occupancy(cfg);
    let max = volume.max_mean();
    let (nx, ny, nz) = (volume.nx, volume.ny, volume.depths_mm.len());
    let cell = |gx: usize, gy: usize, bin: usize| -> Cell {
        ph.points
            .get(gy * nx + gx)
            .and_then(|p| p.as_ref())
            .map(|p| p.profile.bin(bin))
    };
    let px = |mm: f64| (mm.round() as u32).max(2);
    let (cw, ch_z, ch_y) = (
        px(volume.step_x_mm),
        px(volume.bin_mm),
        px(volume.step_y_mm),
    );
    let mut out = Vec::new();
    // One slice of `rows` rows of height `cell_h` over the grid's columns.
    let mut slice = |rows: usize,
                     cell_h: u32,
                     cells: &dyn Fn(usize, usize) -> Cell,
                     name: String|
     -> Result<(), String> {
        let png = slice_png(
            nx,
            rows,
            cw,
            cell_h,
            cells,
            |m| rule.occupied(m),
            |v| rule.moving(v),
            max,
        )?;
        out.push(Figure { name, png });
        Ok(())
    };
    for gy in 0..ny {
        // Columns: vine x grows to the right, so gantry x (grid x) grows to the left.
        let cells = |col: usize, row: usize| cell(nx - 1 - col, gy, row);
        slice(nz, ch_z, &cells, format!("{prefix}_xz_row{gy}.png"))?;
    }
    for bin in xy_bins(volume, phase) {
        // Rows: vine y grows upwards, so grid row 0 (lowest gantry y) is at the top.
        let cells = |col: usize, row: usize| cell(nx - 1 - col, row, bin);
        let name = format!("{prefix}_xy_{:.0}mm.png", volume.depths_mm[bin]);
        slice(ny, ch_y, &cells, name)?;
    }
    Ok(out)
}

/// A `cols × rows` image of `cw × ch` pixel cells.
#[allow(clippy::too_many_arguments)]
fn slice_png(
    cols: usize,
    rows: usize,
    cw: u32,
    ch: u32,
    cell: &dyn Fn(usize, usize) -> Cell,
    occupied: impl Fn(f64) -> bool,
    moving: impl Fn(f64) -> bool,
    max: f64,
) -> Result<Vec<u8>, String> {
    let (w, h) = (cols as u32 * cw, rows as u32 * ch);
    if w == 0 || h == 0 {
        return Err("an empty grid has no slice".into());
    }
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let draw_err = |e: DrawingAreaErrorKind<_>| format!("drawing a slice: {e}");
        for row in 0..rows {
            for col in 0..cols {
                let (x0, y0) = ((col as u32 * cw) as i32, (row as u32 * ch) as i32);
                let (x1, y1) = (x0 + cw as i32 - 1, y0 + ch as i32 - 1);
                let fill = match cell(col, row) {
                    None => RGBColor(90, 90, 90),
                    Some((m, _)) => {
                        let [r, g, b] = colour_db(db_below(m, max));
                        RGBColor(r, g, b)
                    }
                };
                root.draw(&Rectangle::new([(x0, y0), (x1, y1)], fill.filled()))
                    .map_err(draw_err)?;
                if let Some((m, v)) = cell(col, row) {
                    if occupied(m) {
                        let frame = if moving(v) {
                            RGBColor(255, 0, 255)
                        } else {
                            WHITE
                        };
                        root.draw(&Rectangle::new([(x0, y0), (x1, y1)], frame.stroke_width(1)))
                            .map_err(draw_err)?;
                    }
                }
            }
        }
        root.present().map_err(draw_err)?;
    }
    encode_png(&buf, w, h)
}

/// An RGB buffer as PNG bytes.
fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc
        .write_header()
        .map_err(|e| format!("encoding PNG: {e}"))?;
    writer
        .write_image_data(rgb)
        .map_err(|e| format!("encoding PNG: {e}"))?;
    writer.finish().map_err(|e| format!("encoding PNG: {e}"))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_processing::{PointProfile, PointVoxels};

    #[test]
    fn slices_have_a_cell_per_voxel_and_mark_occupied_and_missing_points() {
        let cfg = ProcessingConfig {
            range_min_mm: 500.0,
            range_max_mm: 600.0,
            ..ProcessingConfig::default()
        };
        let mut v = ScanVolume::new(3, 2, 20.0, 50.0, &cfg, &["static".into()]);
        let n = v.depths_mm.len();
        for gi in 0..5 {
            let mut mean = vec![0.001; n];
            mean[3] = if gi == 0 { 1.0 } else { 0.01 };
            v.phases[0].points[gi] = Some(PointVoxels {
                x_mm: (gi % 3) as f64 * 20.0,
                y_mm: (gi / 3) as f64 * 50.0,
                profile: PointProfile {
                    mean_rms: mean,
                    variance: vec![0.0; n],
                    speed_of_sound_m_s: 345.0,
                },
            });
        }
        let figs = phase_figures(&v, 0, &cfg, "static").expect("draws");
        let names: Vec<_> = figs.iter().map(|f| f.name.as_str()).collect();
        assert!(names.contains(&"static_xz_row0.png") && names.contains(&"static_xz_row1.png"));
        assert!(names.contains(&"static_xy_540mm.png"), "{names:?}");
        let xz = &figs[0];
        let dec = png::Decoder::new(std::io::Cursor::new(xz.png.as_slice()));
        let mut reader = dec.read_info().expect("a PNG");
        let mut img = vec![0u8; reader.output_buffer_size().expect("a size")];
        let info = reader.next_frame(&mut img).expect("a frame");
        assert_eq!((info.width, info.height), (3 * 20, n as u32 * 10));
        let px = |x: u32, y: u32| {
            let i = ((y * info.width + x) * 3) as usize;
            [img[i], img[i + 1], img[i + 2]]
        };
        // Grid x 0 is the rightmost column; its bin 3 is occupied: a white frame and the
        // 0 dB colour inside.
        assert_eq!(px(40, 30), [255, 255, 255]);
        assert_eq!(px(50, 35), colour_db(0.0));
        // Row 1's grid x 2 (leftmost column) was not processed: grey.
        let xz1 = &figs[1];
        let mut reader = png::Decoder::new(std::io::Cursor::new(xz1.png.as_slice()))
            .read_info()
            .expect("a PNG");
        let mut img1 = vec![0u8; reader.output_buffer_size().expect("a size")];
        reader.next_frame(&mut img1).expect("a frame");
        assert_eq!(&img1[..3], &[90, 90, 90]);
        assert!(phase_figures(&v, 1, &cfg, "x").expect("none").is_empty());
    }
}
