//! The motion folders the fit examples read: what `pianist compare --save-a / --save-b` writes.

use std::path::{Path, PathBuf};

/// Every `*.json` below `dir` that is not a raw (`*.raw.json`) file.
pub fn smoothed_motion_files(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            smoothed_motion_files(&path, out)?;
        } else {
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.ends_with(".json") && !name.ends_with(".raw.json") {
                out.push(path);
            }
        }
    }
    Ok(())
}
