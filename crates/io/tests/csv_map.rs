//! `import csv --map`: a data set in foreign units and column names imports to the recording
//! it was written from; a bad cell, an unknown column and a bad map name file, line and field.

use std::path::Path;

use aoifusion_io::csv_map::import_csv_map;

const MAP: &str = r#"
name = "lab-robot"
tags = [{ id = 7, lever_m = [0.1, 0.0, 0.2] }]

[anchors]
file = "beacons.csv"
id = "beacon"
position = { columns = ["east_cm", "north_cm", "up_cm"], unit = "cm" }

[uwb]
file = "ranges.csv"
time = { column = "stamp_ms", unit = "ms" }
range = { column = "dist_mm", unit = "mm" }
anchor = "beacon"
tag = "tag"

[imu]
file = "imu.csv"
time = { column = "t_us", unit = "us" }
accel = { columns = ["ax_g", "ay_g", "az_g"], unit = "g" }
gyro = { columns = ["wx", "wy", "wz"], unit = "deg/s" }

[truth]
file = "gt.csv"
time = { column = "t", unit = "s" }
position = { columns = ["x", "y", "z"], unit = "m" }
"#;

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

fn data_set(dir: &Path) {
    write(dir, "map.toml", MAP);
    write(
        dir,
        "beacons.csv",
        "beacon,east_cm,north_cm,up_cm\n1,0,0,250\n2,1000,0,30\n3,0,800,180\n",
    );
    write(
        dir,
        "ranges.csv",
        "stamp_ms,beacon,dist_mm,tag\n1000,1,4021.5,7\n1050,2,6180,7\n1100,3,5002,\n",
    );
    write(
        dir,
        "imu.csv",
        "t_us,ax_g,ay_g,az_g,wx,wy,wz\n1000000,0.01,-0.02,1.0,0.5,-1,90\n1005000,0,0,1.001,0,0,180\n",
    );
    write(dir, "gt.csv", "t,x,y,z\n1.0,2.0,3.0,0.5\n1.1,2.1,3.0,0.5\n");
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1.0)
}

#[test]
fn a_mapped_data_set_imports_with_its_units_converted() {
    let dir = tempfile::tempdir().unwrap();
    data_set(dir.path());
    let rec = import_csv_map(&dir.path().join("map.toml")).unwrap();
    assert_eq!(rec.meta.name, "lab-robot");
    assert_eq!(rec.anchors.len(), 3);
    assert!(close(rec.anchors[0].pos_m.z, 2.5) && close(rec.anchors[1].pos_m.x, 10.0));
    assert_eq!(rec.uwb.len(), 3);
    assert!(close(rec.uwb[0].t_s, 1.0) && close(rec.uwb[1].range_m, 6.18));
    assert_eq!(rec.uwb[0].tag_id, Some(7));
    assert_eq!(rec.uwb[2].tag_id, None);
    assert_eq!(rec.tags.len(), 1);
    assert!(rec.meta.has_imu);
    assert!(close(rec.imu[1].t_s, 1.005));
    assert!(close(rec.imu[0].accel_b_mps2.z, 9.80665));
    assert!(close(
        rec.imu[0].gyro_b_radps.z,
        std::f64::consts::FRAC_PI_2
    ));
    assert_eq!(rec.truth.len(), 2);
    assert!(close(rec.truth[1].pos_m.x, 2.1));
    // and it is a valid recording: written and read back unchanged
    let out = dir.path().join("rec");
    aoifusion_io::write_recording(&out, &rec).unwrap();
    let back = aoifusion_io::read_recording(&out).unwrap().recording;
    assert_eq!(back.uwb.len(), rec.uwb.len());
    for (a, b) in back.uwb.iter().zip(&rec.uwb) {
        assert!(close(a.range_m, b.range_m) && a.tag_id == b.tag_id);
    }
}

#[test]
fn mapping_errors_name_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    data_set(dir.path());
    write(
        dir.path(),
        "ranges.csv",
        "stamp_ms,beacon,dist_mm,tag\n1000,1,4021.5,7\n1050,2.5,6180,7\n900,3,5002,\n",
    );
    let err = import_csv_map(&dir.path().join("map.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("ranges.csv:3: column `beacon`"), "{err}");
    assert!(err.contains("ranges.csv:4"), "time going back: {err}");
    // a column the file does not have
    data_set(dir.path());
    write(
        dir.path(),
        "map.toml",
        &MAP.replace("\"dist_mm\"", "\"distance\""),
    );
    let err = import_csv_map(&dir.path().join("map.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("ranges.csv:1: column `distance`"), "{err}");
    // a unit the map does not know, with the map's line
    write(
        dir.path(),
        "map.toml",
        &MAP.replace("unit = \"mm\"", "unit = \"inch\""),
    );
    let err = import_csv_map(&dir.path().join("map.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("map.toml:13") && err.contains("inch"), "{err}");
}
