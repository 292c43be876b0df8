//! What a recording of a dataset run carries besides its frames (`dataset_run`, what
//! `roadfuse record --dataset DIR --run NAME` records): the site, the run's segments and its
//! target reference in the site frame, from a small hand-written dataset.

mod common;

use common::scratch;
use roadfuse_data::csvio::write_records;
use roadfuse_data::manifest::SegmentKind;
use roadfuse_data::records::TargetFix;
use roadfuse_record::dataset_run;

const MANIFEST: &str = r#"
format = "roadfuse-dataset/1"

[site]
name = "test site"
origin_lat_deg = 61.5
origin_lon_deg = 23.75
origin_alt_m = 150.0
boresight_deg = 90.0

[time]
base = "t"
radar_clock = "r"

[[run]]
name = "eval-01"
split = "evaluation"

[[run.segment]]
kind = "depart"
start_ns = 1000
end_ns = 5000
"#;

#[test]
fn a_dataset_run_gives_its_site_segments_and_reference_in_the_site_frame() {
    let dir = scratch("dataset-run");
    std::fs::write(dir.join("dataset.toml"), MANIFEST).expect("manifest");
    // At the origin, then 0.001° north (≈ 111.4 m at 61.5° N) 2 m higher, moving north-east.
    let fixes = [
        TargetFix {
            t_ns: 1000,
            lat_deg: 61.5,
            lon_deg: 23.75,
            alt_m: 150.0,
            vel_east_mps: 0.0,
            vel_north_mps: 0.0,
        },
        TargetFix {
            t_ns: 1020,
            lat_deg: 61.501,
            lon_deg: 23.75,
            alt_m: 152.0,
            vel_east_mps: 3.0,
            vel_north_mps: 4.0,
        },
    ];
    write_records(&dir.join("eval-01/target_gnss.csv"), &fixes).expect("target");
    let d = dataset_run(&dir, "eval-01").expect("reads");
    let site = d.info.site.as_ref().expect("site");
    assert_eq!(site.name.as_deref(), Some("test site"));
    assert_eq!(
        (site.origin_lat_deg, site.origin_lon_deg, site.origin_alt_m),
        (61.5, 23.75, 150.0)
    );
    assert_eq!(site.boresight_deg, Some(90.0));
    assert_eq!(d.info.run.as_deref(), Some("eval-01"));
    assert_eq!(d.info.segments.len(), 1);
    assert_eq!(d.info.segments[0].kind, SegmentKind::Depart);
    assert_eq!(d.reference.len(), 2);
    let (a, b) = (d.reference[0], d.reference[1]);
    assert_eq!((a.stamp_ns, b.stamp_ns), (1000, 1020));
    assert!(a.x_m.abs() < 1e-6 && a.y_m.abs() < 1e-6 && a.up_m.abs() < 1e-6);
    assert!(b.x_m.abs() < 1e-6, "{}", b.x_m);
    assert!((b.y_m - 111.4).abs() < 0.5, "{}", b.y_m);
    // 2 m higher, less the Earth's curvature over 111 m (about 1 mm).
    assert!((b.up_m - 2.0).abs() < 0.01, "{}", b.up_m);
    assert_eq!(b.speed_mps(), Some(5.0));
    assert!(d.reference.iter().all(|p| p.validate().is_ok()));

    let e = dataset_run(&dir, "eval-02").expect_err("no such run");
    assert!(e.to_string().contains("eval-02"), "{e}");
    std::fs::remove_file(dir.join("eval-01/target_gnss.csv")).expect("remove");
    let e = dataset_run(&dir, "eval-01").expect_err("no reference file");
    assert!(e.to_string().contains("target_gnss.csv"), "{e}");
    std::fs::remove_dir_all(&dir).expect("clean up");
}
