//! Helpers for this crate's end-to-end tests: locate the built `pneumarm` binary, start it
//! on a free loopback port and stop it when the test ends.

use std::path::PathBuf;

/// Path of the `pneumarm` binary: `$PNEUMARM_BIN` if set, else `target/<profile>/pneumarm` next to
/// this test binary.
pub fn pneumarm_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("PNEUMARM_BIN") {
        return PathBuf::from(p);
    }
    // target/<profile>/deps/<test-binary> → target/<profile>/pneumarm
    let exe = std::env::current_exe().unwrap_or_default();
    let dir = exe
        .parent()
        .and_then(|d| d.parent())
        .map(PathBuf::from)
        .unwrap_or_default();
    dir.join("pneumarm")
}
