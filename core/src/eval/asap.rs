//! Datasets in the ASAP layout (`pianist eval --lopo --asap DIR`): every performance MIDI
//! file, grouped by the directory of its piece, and a spread selection of them.

use std::path::{Path, PathBuf};

use super::lopo::EvalPiece;
use super::EvalError;
use crate::input::piece::{load_piece, PieceOptions};

/// The performances of an ASAP-layout dataset: every `*.mid` under `dir` except
/// `midi_score.mid`, grouped by the directory that holds them (one piece per directory),
/// pieces and performances in path order.
pub fn find_asap_performances(dir: &Path) -> Result<Vec<(String, Vec<PathBuf>)>, EvalError> {
    if !dir.is_dir() {
        return Err(EvalError::NotADirectory(dir.to_owned()));
    }
    let mut pieces = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).map_err(|source| EvalError::ReadDir {
            path: d.clone(),
            source,
        })?;
        let mut midis = Vec::new();
        for entry in entries {
            let path = entry
                .map_err(|source| EvalError::ReadDir {
                    path: d.clone(),
                    source,
                })?
                .path();
            if path.is_dir() {
                stack.push(path);
            } else if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("mid"))
                && path.file_name().is_some_and(|n| n != "midi_score.mid")
            {
                midis.push(path);
            }
        }
        if !midis.is_empty() {
            midis.sort();
            let name = d
                .strip_prefix(dir)
                .ok()
                .filter(|p| !p.as_os_str().is_empty())
                .map_or_else(
                    || d.display().to_string(),
                    |p| p.to_string_lossy().into_owned(),
                );
            pieces.push((name, midis));
        }
    }
    if pieces.is_empty() {
        return Err(EvalError::NoPerformances(dir.to_owned()));
    }
    pieces.sort();
    Ok(pieces)
}

/// `max` of `items` spread evenly over the list (all of them when `max` is `None` or larger),
/// so a bounded run still samples the whole dataset rather than its first directories.
pub fn spread_selection<T: Clone>(items: &[T], max: Option<usize>) -> Vec<T> {
    match max {
        Some(m) if m < items.len() => (0..m).map(|i| items[i * items.len() / m].clone()).collect(),
        _ => items.to_vec(),
    }
}

/// Loads the pieces [`find_asap_performances`] found (beats from each performance's sibling
/// `_annotations.txt`).
pub fn load_asap_pieces(
    found: &[(String, Vec<PathBuf>)],
    options: &PieceOptions,
) -> Result<Vec<EvalPiece>, EvalError> {
    found
        .iter()
        .map(|(name, midis)| {
            Ok(EvalPiece {
                name: name.clone(),
                performances: midis
                    .iter()
                    .map(|m| load_piece(m, options))
                    .collect::<Result<_, _>>()?,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn asap_layout_is_found_and_bad_dirs_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            find_asap_performances(&dir.path().join("missing")),
            Err(EvalError::NotADirectory(_))
        ));
        assert!(matches!(
            find_asap_performances(dir.path()),
            Err(EvalError::NoPerformances(_))
        ));
        for (piece, files) in [
            (
                "Bach/Fugue/1",
                vec!["A.mid", "B.mid", "midi_score.mid", "A_annotations.txt"],
            ),
            ("Chopin/2", vec!["C.mid", "midi_score.mid"]),
        ] {
            let d = dir.path().join(piece);
            std::fs::create_dir_all(&d).unwrap();
            for f in files {
                std::fs::write(d.join(f), b"").unwrap();
            }
        }
        let found = find_asap_performances(dir.path()).unwrap();
        assert_eq!(found.len(), 2);
        assert_eq!(found[0].0, "Bach/Fugue/1");
        assert_eq!(found[0].1.len(), 2);
        assert_eq!(found[1].1.len(), 1);
        assert!(found
            .iter()
            .flat_map(|p| &p.1)
            .all(|m| m.file_name().unwrap() != "midi_score.mid"));
        assert_eq!(
            spread_selection(&[0, 1, 2, 3, 4, 5], Some(3)),
            vec![0, 2, 4]
        );
        assert_eq!(spread_selection(&[0, 1], Some(5)), vec![0, 1]);
    }
}
