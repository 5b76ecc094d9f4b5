//! Avatar exports chosen by file name: `.bvh` ([`super::bvh`]) or `.glb` ([`super::gltf`]),
//! written atomically, from 3-D poses or from 2-D poses through the lift
//! ([`crate::body::lift`]).

use std::path::{Path, PathBuf};

use crate::body::lift::{lift_sequence, LiftBody, LiftReport};
use crate::body::rig::Rig;
use crate::body::Pose3;
use crate::io::atomic::{write_atomically, AtomicWriteError};
use crate::skeleton::Pose;

/// A rig format the avatar export writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AvatarFormat {
    /// Biovision Hierarchy, `.bvh`.
    Bvh,
    /// glTF 2.0 binary, `.glb`.
    Glb,
}

impl AvatarFormat {
    /// The format a file name's extension names, `None` for any other extension.
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension().and_then(|e| e.to_str())?;
        match ext.to_ascii_lowercase().as_str() {
            "bvh" => Some(AvatarFormat::Bvh),
            "glb" => Some(AvatarFormat::Glb),
            _ => None,
        }
    }
}

/// Why an avatar export failed.
#[derive(Debug, thiserror::Error)]
pub enum AvatarError {
    /// The file could not be written.
    #[error(transparent)]
    Write(#[from] AtomicWriteError),
    /// There is no pose to take the rest pose from.
    #[error("{path}: no frames to export")]
    Empty {
        /// File that was to be written.
        path: PathBuf,
    },
}

/// Writes 3-D poses to `path` in `format`, the rig's rest pose being `rest`.
pub fn write_avatar(
    path: &Path,
    format: AvatarFormat,
    rest: &Pose3,
    poses: &[Pose3],
) -> Result<(), AvatarError> {
    let rig = Rig::from_rest(rest);
    write_atomically(path, |w| match format {
        AvatarFormat::Bvh => super::bvh::write_bvh(w, &rig, poses),
        AvatarFormat::Glb => super::gltf::write_glb(w, &rig, poses),
    })?;
    Ok(())
}

/// Writes bodies that already have the lift body's bones (a 3-D model's fitted bodies,
/// [`crate::body::fit`]) to `path`; the rig's rest pose is the lift's rest body, as for
/// [`write_avatar_from_2d`].
pub fn write_avatar_bodies(
    path: &Path,
    format: AvatarFormat,
    bodies: &[Pose3],
) -> Result<(), AvatarError> {
    if bodies.is_empty() {
        return Err(AvatarError::Empty {
            path: path.to_owned(),
        });
    }
    write_avatar(path, format, &LiftBody::rest().rest, bodies)
}

/// Lifts 2-D poses in pixels of the authors' image plane to the body and writes them to
/// `path`; the rig's rest pose is the lift's rest body. Returns how far the lifted body's
/// projection is from the input.
pub fn write_avatar_from_2d(
    path: &Path,
    format: AvatarFormat,
    poses_px: &[Pose],
) -> Result<LiftReport, AvatarError> {
    if poses_px.is_empty() {
        return Err(AvatarError::Empty {
            path: path.to_owned(),
        });
    }
    let (poses, report) = lift_sequence(poses_px);
    write_avatar(path, format, &LiftBody::rest().rest, &poses)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_extension_chooses_the_format() {
        assert_eq!(
            AvatarFormat::from_path(Path::new("a/b.BVH")),
            Some(AvatarFormat::Bvh)
        );
        assert_eq!(
            AvatarFormat::from_path(Path::new("x.glb")),
            Some(AvatarFormat::Glb)
        );
        assert_eq!(AvatarFormat::from_path(Path::new("x.json")), None);
        assert_eq!(AvatarFormat::from_path(Path::new("x")), None);
    }

    #[test]
    fn an_empty_sequence_is_an_error_naming_the_file() {
        let err = write_avatar_from_2d(Path::new("out.bvh"), AvatarFormat::Bvh, &[])
            .expect_err("no frames");
        assert_eq!(err.to_string(), "out.bvh: no frames to export");
    }
}
