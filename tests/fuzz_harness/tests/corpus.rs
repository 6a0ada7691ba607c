//! Every input kept from fuzzing, run through its target's checks: the corpus
//! (`fuzz/corpus/<target>/`, minimised, what the fuzzer found interesting) and the
//! reproducers of what it once found wrong (`fuzz/regressions/<target>/`).

use std::path::Path;
use vinescan_fuzz_harness::TARGETS;

fn inputs(dir: &Path) -> Vec<std::path::PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut files: Vec<_> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn every_kept_input_passes_its_target() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut total = 0;
    for (name, check) in TARGETS {
        let corpus = inputs(&root.join("corpus").join(name));
        let regressions = inputs(&root.join("regressions").join(name));
        assert!(
            !corpus.is_empty(),
            "fuzz/corpus/{name} is empty: run the target (README, Fuzzing) and minimise"
        );
        for path in corpus.iter().chain(&regressions) {
            let data = std::fs::read(path).unwrap();
            let outcome = std::panic::catch_unwind(|| check(&data));
            assert!(outcome.is_ok(), "{name}: {} fails", path.display());
            total += 1;
        }
    }
    eprintln!("{total} kept fuzz inputs pass");
}

#[test]
fn the_checks_hold_on_known_inputs() {
    // The shipped configs plan inside their envelopes.
    for cfg in ["sim.toml", "lab.toml"] {
        let text = std::fs::read(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../configs")
                .join(cfg),
        )
        .unwrap();
        vinescan_fuzz_harness::config(&text);
    }
    vinescan_fuzz_harness::plan(br#"{"width_mm": 100.0, "height_mm": 50.0}"#);
    // A move (verb index 3) that parses and encodes back.
    vinescan_fuzz_harness::control_request(b"\x03{\"x_mm\": 10, \"y_mm\": 20}");
    vinescan_fuzz_harness::grbl_line(
        b"<Idle|MPos:0.000,0.000,0.000|FS:0,0>\nok\nerror:9\nALARM:1\n",
    );
    vinescan_fuzz_harness::hid_report(&[0x80, 0x80, 0x09, 0xc4, 0x13, 0x88, 0, 0]);
}
