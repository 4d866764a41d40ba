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
    // cached, cached-exact, cached-plain, cached-full, traced at K = 4 and 16; paper at 4, 16
    // and 200, twice; cached-retess and traced-retess at 4 and 16.
    assert_eq!(rows.len(), 5 * 2 + 3 * 2 + 2 * 2, "{csv}");
    assert!(
        header.ends_with("scatter_ms,raster_ms,scatter_samples_per_s,points_seen,points"),
        "{header}"
    );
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
    // The ratio estimator against the plain one on the same cache, K = 16: measured 0.37x on
    // this bust against a K = 2048 reference (0.085 against 0.231). Against this K = 256
    // reference, whose own noise is about 0.06, expect about 0.45x; 0.7 fails if the
    // normalisation were lost or wrong (a factor of the wrong point or channel adds noise).
    let gain = front("cached", "16") / front("cached-plain", "16");
    println!("ratio estimator, K = 16: front error {gain:.3} of the plain estimator's");
    assert!(gain < 0.7, "ratio / plain front error = {gain}");
    // The cached rows carry their frame phases: positive times, a sample rate, and the points
    // the camera saw, some but not all of the bust's (the demo camera sees one side).
    for r in rows.iter().filter(|r| r[0] == "cached") {
        for v in &r[10..16] {
            let x: f64 = v.parse().unwrap_or(-1.0);
            assert!(x.is_finite() && x > 0.0, "phases of {r:?}");
        }
        let (seen, all): (usize, usize) = (r[16].parse().unwrap(), r[17].parse().unwrap());
        assert!(seen > 0 && seen < all, "points seen of {r:?}");
    }
    // Re-tessellated (subdivided once): the rest cache through its (u,v) is as accurate as
    // tracing the subdivided mesh. At K = 16 both errors are about 0.35 (Monte Carlo, with
    // independent seeds), so the ratio of two such estimates over ~2,000 points is 1 within a
    // few percent; 1.3 leaves room for the reference's own noise (K = 256) and still fails if the
    // mapped samples were wrong (a mis-resolved sample is off by the whole kernel).
    let retess = front("cached-retess", "16") / front("traced-retess", "16");
    println!("re-tessellated, K = 16: cached / traced front error = {retess:.3}");
    assert!(retess < 1.3, "cached-retess / traced-retess = {retess}");
    assert!(front("cached-retess", "16") < 0.75 * front("cached-retess", "4"));
    // And back: measured 1.09 at M = 8 (2.7 while contacts were floored at the frame's finer
    // edges).
    let retess_back = back("cached-retess", "16") / back("traced-retess", "16");
    assert!(
        retess_back < 1.3,
        "cached-retess / traced-retess back = {retess_back}"
    );
    assert!(
        std::fs::metadata(dir.path().join("report.png"))
            .unwrap()
            .len()
            > 1000
    );
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("| K | cached s |"));
    assert!(md.contains("| K | M | job s | sequence frame s |"), "{md}");
    assert!(md.contains("Re-tessellated frame"), "{md}");
}
