//! The TUM trajectory format that evo and most SLAM tools read: one pose per line,
//! `t x y z qx qy qz qw`, space separated, `#` comments.

use std::io::Write;
use std::path::Path;

/// One pose: time, position (local frame, m) and body-to-local attitude `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TumPose {
    /// Time, s.
    pub t_s: f64,
    /// Position, m.
    pub pos_m: [f64; 3],
    /// Unit quaternion `[x, y, z, w]`; identity where the method estimates no attitude.
    pub quat_xyzw: [f64; 4],
}

/// The identity attitude.
pub const IDENTITY_XYZW: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

/// Writes `poses` with a comment line that says what they are.
pub fn write_tum(path: &Path, comment: &str, poses: &[TumPose]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "# {comment}")?;
    writeln!(w, "# t x y z qx qy qz qw")?;
    for p in poses {
        let [x, y, z] = p.pos_m;
        let [qx, qy, qz, qw] = p.quat_xyzw;
        writeln!(w, "{} {x} {y} {z} {qx} {qy} {qz} {qw}", p.t_s)?;
    }
    w.flush()
}

/// Reads a TUM file; an error names the file, line and field.
pub fn read_tum(path: &Path) -> Result<Vec<TumPose>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 8 {
            return Err(format!(
                "{}:{}: {} fields, a TUM pose has 8 (t x y z qx qy qz qw)",
                path.display(),
                i + 1,
                fields.len()
            ));
        }
        let mut v = [0.0; 8];
        for (j, (f, name)) in fields
            .iter()
            .zip(["t", "x", "y", "z", "qx", "qy", "qz", "qw"])
            .enumerate()
        {
            v[j] = f
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    format!(
                        "{}:{}: field {name}: `{f}` is not a finite number",
                        path.display(),
                        i + 1
                    )
                })?;
        }
        out.push(TumPose {
            t_s: v[0],
            pos_m: [v[1], v[2], v[3]],
            quat_xyzw: [v[4], v[5], v[6], v[7]],
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_round_trip_and_bad_lines_name_file_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.tum");
        let poses = vec![
            TumPose {
                t_s: 0.05,
                pos_m: [1.0, -2.5, 3.25],
                quat_xyzw: IDENTITY_XYZW,
            },
            TumPose {
                t_s: 0.1,
                pos_m: [1e-9, 0.1 + 0.2, -7.0],
                quat_xyzw: [0.5, -0.5, 0.5, 0.5],
            },
        ];
        write_tum(&path, "test", &poses).unwrap();
        assert_eq!(read_tum(&path).unwrap(), poses);
        std::fs::write(&path, "# c\n0 1 2 3 0 0 0 1\n0.1 1 2 x 0 0 0 1\n").unwrap();
        let err = read_tum(&path).unwrap_err();
        assert!(err.contains("t.tum:3: field z: `x`"), "{err}");
        std::fs::write(&path, "0 1 2 3\n").unwrap();
        assert!(read_tum(&path).unwrap_err().contains("t.tum:1: 4 fields"));
    }
}
