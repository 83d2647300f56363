//! Helpers shared by the unit tests of every module: a seeded RNG and the
//! location of the authors' reference tables. Test-only; nothing here is
//! compiled into the library.

use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::path::PathBuf;

pub fn rng(seed: u64) -> Pcg64 {
    Pcg64::seed_from_u64(seed)
}

/// The authors' reference tables, shipped in the repository under
/// `reference/authors` (docs/METHOD.md §9). Tests that check against them
/// fail loudly when the folder is missing rather than skip, so a green run
/// means checked.
pub fn reference_dir() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("reference/authors");
    assert!(
        dir.is_dir(),
        "{} not found: the repository is incomplete",
        dir.display()
    );
    dir
}

/// The text of `reference/<rel>` (a missing file fails the test: the
/// repository ships them).
pub fn read_reference(rel: &str) -> String {
    let path = reference_dir().join(rel);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}
