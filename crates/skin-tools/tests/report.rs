//! The report at CI size (demo bust, K = 4 and 16, reference K = 256, 96 x 96 images): it runs,
//! writes its three files, and its CSV has the documented columns and sane values. The full run is
//! `cargo run --release --bin skin-report` (docs/report).

use std::process::Command;

#[test]
fn report_runs_small_and_writes_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_skin-report"))
        .args([
            "--demo-only",
            "--ks",
            "4,16",
            "--reference-k",
            "256",
            "--image",
            "96",
            "--deform",
            "squash:0.15",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.path().join("report.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("method,K,mesh,deformation,time_s,front_rel_rmse,back_rel_rmse,image_rel_rmse,p99_rel_err"), "{header}");
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // cached, cached-exact, cached-full, traced at K = 4 and 16; paper at 4, 16 and 200, twice.
    assert_eq!(rows.len(), 4 * 2 + 3 * 2, "{csv}");
    for r in &rows {
        for v in &r[4..9] {
            let x: f64 = v.parse().unwrap();
            assert!(x.is_finite() && x >= 0.0, "{r:?}");
        }
    }
    // Monte Carlo error falls with K (4 -> 16: about halves; allow a wide margin for K = 4 noise).
    let front = |m: &str, k: &str| -> f64 {
        rows.iter().find(|r| r[0] == m && r[1] == k).unwrap()[5]
            .parse()
            .unwrap()
    };
    assert!(front("cached", "16") < 0.75 * front("cached", "4"));
    // Back error falls with M (M = K/2: 2 -> 8 rays), in both irradiance modes.
    let back = |m: &str, k: &str| -> f64 {
        rows.iter().find(|r| r[0] == m && r[1] == k).unwrap()[6]
            .parse()
            .unwrap()
    };
    for m in ["cached", "cached-exact"] {
        println!(
            "{m}: back error {} at M = 2, {} at M = 8",
            back(m, "4"),
            back(m, "16")
        );
        assert!(
            back(m, "16") < 0.8 * back(m, "4"),
            "{m}: back error does not fall with M"
        );
    }
    assert!(front("traced", "16") < 0.75 * front("traced", "4"));
    assert!(
        std::fs::metadata(dir.path().join("report.png"))
            .unwrap()
            .len()
            > 1000
    );
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("| K | cached s |"));
}
