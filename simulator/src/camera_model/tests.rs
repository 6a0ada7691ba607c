use super::*;
use rand::SeedableRng;

fn plane(w: usize, h: usize, z: impl Fn(usize, usize) -> f32, m: Material) -> Buffers {
    let mut b = Buffers {
        w,
        h,
        z: vec![0.0; w * h],
        cos: vec![1.0; w * h],
        material: vec![m; w * h],
        berry: vec![crate::render::NO_BERRY; w * h],
    };
    for v in 0..h {
        for u in 0..w {
            b.z[v * w + u] = z(u, v);
        }
    }
    b
}

fn k(w: usize, h: usize) -> Intrinsics {
    Intrinsics::from_fov(w as u32, h as u32, 58.5, 46.6)
}

fn run(model: CameraModel, lighting: Lighting, b: &Buffers) -> (Vec<u16>, Vec<u8>) {
    let mut rng = SmallRng::seed_from_u64(5);
    apply(
        SimCameraSettings {
            model,
            lighting,
            ir: false,
            painted: false,
        },
        b,
        &k(b.w, b.h),
        &mut rng,
    )
}

#[test]
fn pixel_densities_at_1000_mm_match_table_3() {
    // Table 3 prints two decimals: the model's resolution and FOV must give the same
    // figure to within half a unit of the last digit.
    for (model, published) in [
        (CameraModel::KinectV1, 0.32),
        (CameraModel::KinectV2, 0.13),
        (CameraModel::D415, 0.86),
    ] {
        let o = model.optics().unwrap();
        let pd = o.pixel_density_per_mm2(1000.0);
        assert!((pd - published).abs() <= 0.005, "{model:?}: {pd}");
    }
    assert!(CameraModel::Ideal.optics().is_none());
}

#[test]
fn kinect_v1_depth_step_comes_from_its_disparity_geometry() {
    // The thesis prints ≈ 0.7 mm and ≈ 6.5 mm (one decimal): tolerance ±0.05 mm.
    let s05 = kinect_v1::step_mm(500.0);
    let s15 = kinect_v1::step_mm(1500.0);
    assert!((s05 - 0.7).abs() <= 0.05, "{s05}");
    assert!((s15 - 6.5).abs() <= 0.05, "{s15}");
    // Quantised depths sit on the disparity levels: re-quantising changes nothing.
    for z in [500.0, 777.7, 1234.5, 1500.0] {
        let q = kinect_v1::quantise(z).unwrap();
        assert!(
            (q - z).abs() <= kinect_v1::step_mm(z) / 2.0 + 1e-9,
            "{z} -> {q}"
        );
        assert_eq!(kinect_v1::quantise(q), Some(q));
    }
    assert_eq!(kinect_v1::quantise(300.0), None);
    // A Kinect V1 frame of a slanted plane at 1.5 m only holds values on those levels.
    let b = plane(640, 480, |u, _| 1400.0 + u as f32 * 0.3, Material::Leaf);
    let (d, _) = run(CameraModel::KinectV1, Lighting::Indoor, &b);
    let mut levels: Vec<u16> = d.iter().copied().filter(|&x| x > 0).collect();
    levels.sort_unstable();
    levels.dedup();
    let gaps: Vec<u16> = levels.windows(2).map(|p| p[1] - p[0]).collect();
    assert!(gaps.iter().all(|&g| (5..=8).contains(&g)), "{gaps:?}");
}

#[test]
fn tof_quantisation_is_one_millimetre() {
    for model in [
        CameraModel::KinectV2,
        CameraModel::AzureKinect,
        CameraModel::PhoneTof,
    ] {
        for z in [500.0, 1000.0, 1500.0] {
            assert_eq!(model.depth_step_mm(z), 1.0);
        }
        let b = plane(200, 100, |u, _| 900.0 + u as f32 * 0.5, Material::Leaf);
        let (d, _) = run(model, Lighting::Indoor, &b);
        let mut levels: Vec<u16> = d.iter().copied().filter(|&x| x > 0).collect();
        levels.sort_unstable();
        levels.dedup();
        assert!(levels.windows(2).all(|p| p[1] - p[0] == 1), "{model:?}");
    }
}

#[test]
fn sun_kills_kinect_v1() {
    let b = plane(320, 240, |_, _| 1000.0, Material::Leaf);
    let (d, c) = run(CameraModel::KinectV1, Lighting::Sun, &b);
    assert!(d.iter().all(|&x| x == 0) && c.iter().all(|&x| x == 0));
    let (d, _) = run(CameraModel::KinectV1, Lighting::Shade, &b);
    assert!(d.iter().filter(|&&x| x > 0).count() > d.len() / 2);
}

#[test]
fn missing_fractions_match_the_configured_percentages() {
    // 307200 pixels: the binomial standard deviation is under 0.0008, the tolerance 0.005.
    let b = plane(640, 480, |_, _| 1000.0, Material::Leaf);
    for model in CameraModel::ALL {
        for lighting in [Lighting::Indoor, Lighting::Shade, Lighting::Sun] {
            let (d, c) = run(model, lighting, &b);
            let missing = d.iter().filter(|&&x| x == 0).count() as f64 / d.len() as f64;
            let want = model.missing_fraction(lighting);
            assert!(
                (missing - want).abs() <= 0.005,
                "{model:?} {lighting:?}: {missing} vs {want}"
            );
            assert!(d.iter().zip(&c).all(|(&d, &c)| (d == 0) == (c == 0)));
        }
    }
    assert!((CameraModel::D415.missing_fraction(Lighting::Indoor) - 0.009).abs() < 1e-12);
    assert!((CameraModel::D415.missing_fraction(Lighting::Sun) - 0.14).abs() < 1e-12);
    assert!((CameraModel::L515.missing_fraction(Lighting::Shade) - 0.028).abs() < 1e-12);
}

#[test]
fn flying_pixels_appear_only_at_depth_edges() {
    let (w, h) = (320, 240);
    let b = plane(
        w,
        h,
        |u, _| if u < w / 2 { 800.0 } else { 1000.0 },
        Material::Leaf,
    );
    for model in [
        CameraModel::KinectV2,
        CameraModel::AzureKinect,
        CameraModel::PhoneTof,
    ] {
        let (d, _) = run(model, Lighting::Indoor, &b);
        let mut flying = 0;
        for v in 0..h {
            for u in 0..w {
                let x = d[v * w + u];
                if x == 0 {
                    continue;
                }
                // 1 mm RMS noise: 7 mm is > 6σ, not reached by noise in 76800 pixels.
                if (f64::from(x) - f64::from(b.z[v * w + u])).abs() > 7.0 {
                    assert!(u == w / 2 - 1 || u == w / 2, "{model:?} at ({u}, {v})");
                    flying += 1;
                }
            }
        }
        assert!(flying > h / 2, "{model:?}: {flying}");
    }
    // Neither the structured-light nor the stereo model makes them.
    let (d, _) = run(CameraModel::L515, Lighting::Indoor, &b);
    assert!(d
        .iter()
        .zip(&b.z)
        .all(|(&x, &z)| x == 0 || (f64::from(x) - f64::from(z)).abs() < 4.0));
}

#[test]
fn tof_and_lidar_read_berries_deeper_stereo_does_not() {
    let b = plane(200, 100, |_, _| 1000.0, Material::Berry);
    let mean = |d: &[u16]| {
        let v: Vec<f64> = d
            .iter()
            .filter(|&&x| x > 0)
            .map(|&x| f64::from(x))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    for model in [CameraModel::KinectV2, CameraModel::L515] {
        let m = mean(&run(model, Lighting::Indoor, &b).0);
        assert!((m - 1008.0).abs() < 0.2, "{model:?}: {m}");
    }
    let m = mean(&run(CameraModel::D415, Lighting::Indoor, &b).0);
    assert!((m - 1000.0).abs() < 0.2, "{m}");
}

#[test]
fn tof_confidence_falls_with_range_and_reflectance() {
    assert_eq!(tof_confidence(0.5, 1.0, 1500.0), 255);
    assert!(tof_confidence(0.5, 1.0, 2000.0) < tof_confidence(0.5, 1.0, 1700.0));
    assert!(tof_confidence(0.3, 1.0, 2000.0) < tof_confidence(0.5, 1.0, 2000.0));
    assert!(tof_confidence(0.3, 0.5, 1500.0) < tof_confidence(0.3, 1.0, 1500.0));
    assert_eq!(tof_confidence(0.01, 0.01, 3000.0), 8);
}

#[test]
fn d415_median_fills_a_one_pixel_valley() {
    let (w, h) = (9, 9);
    let b = plane(
        w,
        h,
        |u, v| if (u, v) == (4, 4) { 1100.0 } else { 1000.0 },
        Material::Leaf,
    );
    let mut rng = SmallRng::seed_from_u64(1);
    let (d, _) = apply(
        SimCameraSettings {
            model: CameraModel::D415,
            lighting: Lighting::Indoor,
            ir: false,
            painted: false,
        },
        &b,
        // The noise law needs a real focal length: that of a 640 px wide sensor.
        &k(640, 480),
        &mut rng,
    );
    assert!(d[4 * w + 4] == 0 || d[4 * w + 4] < 1010, "{}", d[4 * w + 4]);
}

#[test]
fn ideal_is_the_ideal_camera() {
    let b = plane(64, 48, |u, v| 900.0 + (u + v) as f32, Material::Berry);
    let mut a = SmallRng::seed_from_u64(3);
    let mut c = SmallRng::seed_from_u64(3);
    let got = apply(SimCameraSettings::default(), &b, &k(64, 48), &mut a);
    assert_eq!(got, render::ideal_depth(&b, &mut c));
}

#[test]
fn settings_parse_kebab_case_and_refuse_unknown_keys() {
    let s: SimCameraSettings = toml::from_str("model = \"kinect-v1\"\nlighting = \"sun\"").unwrap();
    assert_eq!(s.model, CameraModel::KinectV1);
    assert_eq!(s.lighting, Lighting::Sun);
    assert_eq!(
        toml::from_str::<SimCameraSettings>("").unwrap(),
        SimCameraSettings::default()
    );
    for m in CameraModel::ALL {
        let s: SimCameraSettings = toml::from_str(&format!("model = \"{}\"", m.name())).unwrap();
        assert_eq!(s.model, m);
    }
    let e = toml::from_str::<SimCameraSettings>("model = \"kinect\"").unwrap_err();
    assert!(e.to_string().contains("azure-kinect"), "{e}");
    assert!(toml::from_str::<SimCameraSettings>("modle = \"d415\"").is_err());
}

#[test]
fn infrared_is_the_illuminators_return_falling_with_range_and_reflectance() {
    let (w, h) = (4, 1);
    let near = plane(w, h, |_, _| 750.0, Material::Leaf);
    let far = plane(w, h, |_, _| 1500.0, Material::Leaf);
    let berry = plane(w, h, |_, _| 1500.0, Material::Berry);
    let (a_near, a_far, a_berry) = (infrared(&near)[0], infrared(&far)[0], infrared(&berry)[0]);
    // The reference return (a leaf, rho 0.5, facing the camera at 1500 mm) is full scale;
    // at half the range it would be four times brighter, clipped.
    assert_eq!(a_far, 65535);
    assert_eq!(a_near, 65535);
    // A berry (rho 0.3) at the same range returns 0.3 / 0.5 of it.
    assert_eq!(a_berry, (65535.0_f64 * 0.6).round() as u16);
    let twice = plane(w, h, |_, _| 3000.0, Material::Leaf);
    assert_eq!(infrared(&twice)[0], (65535.0_f64 / 4.0).round() as u16);
    let empty = plane(w, h, |_, _| 1000.0, Material::None);
    assert!(infrared(&empty).iter().all(|&v| v == 0));
}

#[test]
fn tof_berries_show_a_pointed_peak_lidar_a_blunter_one_painted_none() {
    // The bias of a berry pixel at 350 mm from its centre (cos 1) to near its rim.
    for (model, tip) in [(CameraModel::KinectV2, 3.0), (CameraModel::L515, 1.5)] {
        let centre = berry_depth_bias_mm(model, false, 1.0, 350.0);
        assert!((centre - 8.0).abs() < 1e-12, "{model:?}");
        let rim = berry_depth_bias_mm(model, false, 0.0, 350.0);
        assert!((rim - (8.0 + tip)).abs() < 1e-12, "{model:?}: {rim}");
        // Stronger closer, weaker farther.
        assert!(
            berry_depth_bias_mm(model, false, 0.5, 250.0)
                > berry_depth_bias_mm(model, false, 0.5, 350.0)
        );
        assert!(
            berry_depth_bias_mm(model, false, 0.5, 700.0)
                < berry_depth_bias_mm(model, false, 0.5, 350.0)
        );
        // Painted berries read their surface.
        assert_eq!(berry_depth_bias_mm(model, true, 0.3, 350.0), 0.0);
    }
    assert_eq!(CameraModel::D415.berry_tip_mm(), 0.0);
    // Through the model: a berry plane seen at a grazing angle reads deeper than one
    // facing the camera, by the tip; painted, both read true.
    let mut grazing = plane(100, 50, |_, _| 350.0, Material::Berry);
    grazing.cos.iter_mut().for_each(|c| *c = 0.6);
    let facing = plane(100, 50, |_, _| 350.0, Material::Berry);
    let mean = |d: &[u16]| {
        let v: Vec<f64> = d
            .iter()
            .filter(|&&x| x > 0)
            .map(|&x| f64::from(x))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let run_painted = |painted: bool, b: &Buffers| {
        let mut rng = SmallRng::seed_from_u64(3);
        apply(
            SimCameraSettings {
                model: CameraModel::KinectV2,
                lighting: Lighting::Indoor,
                ir: false,
                painted,
            },
            b,
            &k(b.w, b.h),
            &mut rng,
        )
        .0
    };
    let (g, f) = (
        mean(&run_painted(false, &grazing)),
        mean(&run_painted(false, &facing)),
    );
    assert!((g - f - 3.0 * 0.8).abs() < 0.3, "grazing {g}, facing {f}");
    let (g, f) = (
        mean(&run_painted(true, &grazing)),
        mean(&run_painted(true, &facing)),
    );
    assert!(
        (g - 350.0).abs() < 0.3 && (f - 350.0).abs() < 0.3,
        "{g} {f}"
    );
}
