//! Replays the checked-in fuzz corpus (`protocol/fuzz/seeds/decoder`) through the same oracle the
//! cargo-fuzz target runs, so the normal test suite catches a regression on any input the fuzzer
//! once found interesting.

use std::path::Path;

#[test]
fn replay_decoder_corpus() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/decoder");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).expect("corpus directory is checked in") {
        let path = entry.expect("readable directory entry").path();
        let data = std::fs::read(&path).expect("readable corpus file");
        protocol::fuzz_check::check_decoder(&data);
        n += 1;
    }
    assert!(n >= 20, "only {n} corpus files in {}", dir.display());
}
