//! Helpers for the cross-crate tests: where the shared real fixtures are, and copying a clip
//! into a temporary folder so a test can corrupt it.

use std::path::{Path, PathBuf};

/// `../shared/data` relative to the repository root, when present. Under CI (`CI` set) the
/// fixtures must be there: a missing folder fails the test instead of skipping it.
pub fn shared_data() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    if !p.exists() {
        assert!(std::env::var_os("CI").is_none(), "{}: shared fixtures missing under CI", p.display());
        return None;
    }
    Some(p.canonicalize().expect("canonical path"))
}

/// Recursively copy a folder (files made writable).
pub fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).expect("create dst");
    for e in std::fs::read_dir(src).expect("read src") {
        let e = e.expect("entry");
        let to = dst.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), &to).expect("copy");
            let mut perm = std::fs::metadata(&to).expect("meta").permissions();
            #[allow(clippy::permissions_set_readonly_false)]
            perm.set_readonly(false);
            std::fs::set_permissions(&to, perm).expect("chmod");
        }
    }
}

/// A writable copy of the HOT3D Quest 3 sample clip (with the object library beside it).
pub fn quest3_copy(tmp: &Path) -> Option<PathBuf> {
    let shared = shared_data()?;
    copy_dir(&shared.join("hot3d/object_library"), &tmp.join("object_library"));
    let clip = tmp.join("Quest3/P0002_273c2819");
    copy_dir(&shared.join("hot3d/Quest3/P0002_273c2819"), &clip);
    Some(clip)
}
