//! Refusing to write over an input: `--out` naming the file being read (the same file after
//! canonicalization, through a symlink or a hard link) would destroy the user's input.

use std::path::{Path, PathBuf};

/// The output would replace one of the inputs.
#[derive(Debug, thiserror::Error)]
#[error("{out}: the output is the input file {input}; choose another --out")]
pub struct SameFileError {
    /// The output path.
    pub out: PathBuf,
    /// The input it names.
    pub input: PathBuf,
}

/// Fails when `out` is the same file as any of `inputs` (same device and inode on Unix, same
/// file index on Windows). A missing output or input is never the same file.
pub fn refuse_overwriting_inputs<P: AsRef<Path>>(
    out: &Path,
    inputs: &[P],
) -> Result<(), SameFileError> {
    for input in inputs {
        let input = input.as_ref();
        if same_file::is_same_file(out, input).unwrap_or(false) {
            return Err(SameFileError {
                out: out.to_owned(),
                input: input.to_path_buf(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_path_symlink_and_hard_link_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.mid");
        std::fs::write(&input, b"x").unwrap();
        let other = dir.path().join("out.json");
        assert!(refuse_overwriting_inputs(&other, &[&input]).is_ok());
        std::fs::write(&other, b"y").unwrap();
        assert!(refuse_overwriting_inputs(&other, &[&input]).is_ok());
        let dotted = dir.path().join(".").join("in.mid");
        let err = refuse_overwriting_inputs(&dotted, &[&input]).unwrap_err();
        assert!(
            err.to_string().contains("the output is the input file"),
            "{err}"
        );
        let hard = dir.path().join("hard.mid");
        std::fs::hard_link(&input, &hard).unwrap();
        assert!(refuse_overwriting_inputs(&hard, &[&other, &input]).is_err());
        #[cfg(unix)]
        {
            let soft = dir.path().join("soft.mid");
            std::os::unix::fs::symlink(&input, &soft).unwrap();
            assert!(refuse_overwriting_inputs(&soft, &[&input]).is_err());
        }
    }
}
