//! Writes a recording folder; floats are written in Rust's shortest round-trip form, so a
//! write followed by a read gives back the same numbers.

use std::fs;
use std::io::Write;
use std::path::Path;

use aoifusion_core::Recording;

use crate::reader::{
    ANCHORS_FILE, HEIGHT_FILE, IMU_FILE, META_FILE, TAGS_FILE, TRUTH_FILE, UWB_FILE,
};

/// Writes `rec` into `dir` (created if needed), replacing the five files.
pub fn write_recording(dir: &Path, rec: &Recording) -> std::io::Result<()> {
    fs::create_dir_all(dir)?;
    let meta = toml::to_string_pretty(&rec.meta).map_err(std::io::Error::other)?;
    fs::write(
        dir.join(META_FILE),
        format!("# aoifusion recording, see docs/recording-format.md\n{meta}"),
    )?;

    let mut w = buffered(&dir.join(ANCHORS_FILE))?;
    writeln!(w, "id,x,y,z")?;
    for a in &rec.anchors {
        writeln!(w, "{},{},{},{}", a.id, a.pos_m.x, a.pos_m.y, a.pos_m.z)?;
    }
    w.flush()?;

    let height_path = dir.join(HEIGHT_FILE);
    if rec.height.is_empty() {
        let _ = fs::remove_file(&height_path);
    } else {
        let mut w = buffered(&height_path)?;
        writeln!(w, "t,range_m")?;
        for h in &rec.height {
            writeln!(w, "{},{}", h.t_s, h.range_m)?;
        }
        w.flush()?;
    }

    let tags_path = dir.join(TAGS_FILE);
    if rec.tags.is_empty() {
        let _ = fs::remove_file(&tags_path);
    } else {
        let mut w = buffered(&tags_path)?;
        writeln!(w, "id,lx,ly,lz")?;
        for t in &rec.tags {
            let l = t.lever_arm_b_m;
            writeln!(w, "{},{},{},{}", t.id, l.x, l.y, l.z)?;
        }
        w.flush()?;
    }

    let mut w = buffered(&dir.join(UWB_FILE))?;
    let has_raw = rec.uwb.iter().any(|s| s.raw.is_some());
    let has_tag = rec.uwb.iter().any(|s| s.tag_id.is_some());
    write!(w, "t,anchor_id,range_m")?;
    if has_raw {
        write!(w, ",ra_s,rb_s,da_s,db_s")?;
    }
    if has_tag {
        write!(w, ",tag_id")?;
    }
    writeln!(w)?;
    for s in &rec.uwb {
        write!(w, "{},{},{}", s.t_s, s.anchor_id, s.range_m)?;
        if has_raw {
            match s.raw {
                Some(r) => write!(w, ",{},{},{},{}", r.ra_s, r.rb_s, r.da_s, r.db_s)?,
                None => write!(w, ",,,,")?,
            }
        }
        if has_tag {
            match s.tag_id {
                Some(t) => write!(w, ",{t}")?,
                None => write!(w, ",")?,
            }
        }
        writeln!(w)?;
    }
    w.flush()?;

    if rec.meta.has_imu {
        let mut w = buffered(&dir.join(IMU_FILE))?;
        writeln!(w, "t,ax,ay,az,gx,gy,gz")?;
        for s in &rec.imu {
            let (a, g) = (s.accel_b_mps2, s.gyro_b_radps);
            writeln!(
                w,
                "{},{},{},{},{},{},{}",
                s.t_s, a.x, a.y, a.z, g.x, g.y, g.z
            )?;
        }
        w.flush()?;
    }

    // a recording without a reference has no truth.csv, as it was read
    if rec.truth.is_empty() {
        let _ = std::fs::remove_file(dir.join(TRUTH_FILE));
        return Ok(());
    }
    let mut w = buffered(&dir.join(TRUTH_FILE))?;
    let has_attitude = rec.truth.iter().any(|s| s.attitude_xyzw.is_some());
    writeln!(
        w,
        "t,x,y,z{}",
        if has_attitude { ",qx,qy,qz,qw" } else { "" }
    )?;
    for s in &rec.truth {
        write!(w, "{},{},{},{}", s.t_s, s.pos_m.x, s.pos_m.y, s.pos_m.z)?;
        if has_attitude {
            match s.attitude_xyzw {
                Some([x, y, z, qw]) => write!(w, ",{x},{y},{z},{qw}")?,
                None => write!(w, ",,,,")?,
            }
        }
        writeln!(w)?;
    }
    w.flush()
}

fn buffered(path: &Path) -> std::io::Result<std::io::BufWriter<fs::File>> {
    Ok(std::io::BufWriter::new(fs::File::create(path)?))
}
