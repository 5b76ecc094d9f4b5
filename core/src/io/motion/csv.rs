//! CSV motion (`.csv`): a header of joint columns and one row per frame, out only.

use std::io::{self, Write};

use super::MotionClip;
use crate::body::{JOINT3_COUNT, JOINT3_NAMES};
use crate::skeleton::JOINT_NAMES;

pub(super) fn write_csv(writer: &mut dyn Write, clip: &MotionClip) -> io::Result<()> {
    let mut header = String::from("index,time_s,beat");
    for name in JOINT_NAMES {
        header.push_str(&format!(",{name}_x,{name}_y"));
    }
    let with_body = clip.frames.iter().any(|f| f.body_m.is_some());
    if with_body {
        for name in JOINT3_NAMES {
            header.push_str(&format!(",{name}_x_m,{name}_y_m,{name}_z_m"));
        }
    }
    header.push('\n');
    writer.write_all(header.as_bytes())?;

    let mut row = String::with_capacity(256);
    for frame in &clip.frames {
        use std::fmt::Write as _;
        row.clear();
        // Writing to a String cannot fail.
        let _ = write!(row, "{},{}", frame.index, frame.time_s);
        row.push(',');
        if let Some(beat) = frame.beat {
            let _ = write!(row, "{beat}");
        }
        for (xy, &valid) in frame.pose.joints.iter().zip(&frame.valid) {
            if valid {
                let _ = write!(row, ",{},{}", xy[0], xy[1]);
            } else {
                row.push_str(",,");
            }
        }
        match (&frame.body_m, with_body) {
            (Some(body), _) => {
                for xyz in &body.joints_m {
                    let _ = write!(row, ",{},{},{}", xyz[0], xyz[1], xyz[2]);
                }
            }
            (None, true) => row.push_str(&",,,".repeat(JOINT3_COUNT)),
            (None, false) => {}
        }
        row.push('\n');
        writer.write_all(row.as_bytes())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::tests::sample_clip;
    use super::super::write_motion;
    use crate::skeleton::joint;
    use std::fs;

    #[test]
    fn csv_has_header_and_one_row_per_frame() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("motion.csv");
        let clip = sample_clip(10);
        write_motion(&path, &clip, None).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        assert_eq!(
            rows[0],
            "index,time_s,beat,nose_x,nose_y,neck_x,neck_y,right_shoulder_x,right_shoulder_y,\
             right_elbow_x,right_elbow_y,right_wrist_x,right_wrist_y,left_shoulder_x,\
             left_shoulder_y,left_elbow_x,left_elbow_y,left_wrist_x,left_wrist_y"
        );
        assert_eq!(rows.len(), 11);
        for (row, frame) in rows[1..].iter().zip(&clip.frames) {
            let cells: Vec<&str> = row.split(',').collect();
            assert_eq!(cells.len(), 19);
            assert_eq!(cells[0].parse::<i64>().unwrap(), frame.index);
            assert_eq!(cells[1].parse::<f64>().unwrap(), frame.time_s);
            assert_eq!(cells[2].parse::<f64>().ok(), frame.beat);
            assert_eq!(cells[3].parse::<f32>().unwrap(), frame.pose.joints[0][0]);
            let wrist = &cells[3 + 2 * joint::RIGHT_WRIST..5 + 2 * joint::RIGHT_WRIST];
            assert_eq!(
                wrist.iter().all(|c| c.is_empty()),
                !frame.valid[joint::RIGHT_WRIST]
            );
        }
        assert_eq!(rows[4].split(',').nth(2), Some(""), "frame 3 has no beat");
    }

    #[test]
    fn csv_with_the_3d_body_has_its_36_columns() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("body.csv");
        let mut clip = sample_clip(4);
        let mut body = crate::body::Pose3::default();
        body.joints_m[11] = [0.25, 0.75, -0.5];
        clip.frames[1].body_m = Some(body);
        write_motion(&path, &clip, None).unwrap();
        let text = fs::read_to_string(&path).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        assert!(rows[0].contains(",left_wrist_y,pelvis_x_m,pelvis_y_m,pelvis_z_m,spine_x_m"));
        assert!(rows[0].ends_with(",left_hand_x_m,left_hand_y_m,left_hand_z_m"));
        for row in &rows {
            assert_eq!(row.split(',').count(), 19 + 36, "{row}");
        }
        assert!(rows[2].ends_with(",0.25,0.75,-0.5"));
        assert!(rows[1].ends_with(&",".repeat(36)), "frame 0 has no body");
    }
}
