//! What the fuzz targets share: a small structure to resolve parsed
//! selections and configs against, and a scratch directory for targets whose
//! parsers read files.

use std::path::PathBuf;

use curvhop_atoms::Structure;

/// A water molecule and a methane molecule (tags 0 and 1, the last H fixed),
/// given as extended XYZ as a user would give it.
pub const REFERENCE_XYZ: &str = "8\n\
Properties=species:S:1:pos:R:3:tags:I:1:move_mask:L:1 pbc=\"F F F\"\n\
O 0.0 0.0 0.0 0 T\n\
H 0.9572 0.0 0.0 0 T\n\
H -0.24 0.9266 0.0 0 T\n\
C 4.0 0.0 0.0 1 T\n\
H 5.09 0.0 0.0 1 T\n\
H 3.64 1.03 0.0 1 T\n\
H 3.64 -0.51 0.89 1 T\n\
H 3.64 -0.51 -0.89 1 F\n";

/// [`REFERENCE_XYZ`] read with the program's reader.
pub fn reference() -> Structure {
    match curvhop_atoms::io::parse(REFERENCE_XYZ, "reference.xyz") {
        Ok(frames) if frames.len() == 1 => {
            frames.into_iter().next().unwrap_or_else(|| unreachable!())
        }
        other => panic!("the fuzz reference structure does not read: {other:?}"),
    }
}

/// A directory of this fuzzing process's own under the system's temporary
/// directory (made on first use and reused: the targets overwrite its files).
pub fn scratch_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("curvhop-fuzz-{}", std::process::id()));
    if let Err(error) = std::fs::create_dir_all(&dir) {
        panic!(
            "cannot make the fuzz scratch directory {}: {error}",
            dir.display()
        );
    }
    dir
}

/// The input as text; fuzz inputs that are not UTF-8 are skipped, as every
/// reader refuses them before parsing (a file's bytes go through
/// `String::from_utf8` or `read_to_string`).
pub fn text(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}
