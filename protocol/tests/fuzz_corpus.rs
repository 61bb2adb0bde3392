//! Replays the checked-in fuzz corpora (`protocol/fuzz/seeds/decoder`, `.../auth_decoder`) through
//! the same oracles the cargo-fuzz targets run, so the normal test suite catches a regression on any
//! input the fuzzer once found interesting.

use std::path::Path;

fn replay(target: &str, check: fn(&[u8]), at_least: usize) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/seeds")
        .join(target);
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).expect("corpus directory is checked in") {
        let path = entry.expect("readable directory entry").path();
        let data = std::fs::read(&path).expect("readable corpus file");
        check(&data);
        n += 1;
    }
    assert!(n >= at_least, "only {n} corpus files in {}", dir.display());
}

#[test]
fn replay_decoder_corpus() {
    replay("decoder", protocol::fuzz_check::check_decoder, 20);
}

#[test]
fn replay_auth_decoder_corpus() {
    replay("auth_decoder", protocol::fuzz_check::check_auth_decoder, 20);
}

/// The sample frames accepted through the oracle: the accept path is exercised, not only refusals.
#[test]
fn auth_oracle_accepts_the_ground_to_vehicle_samples() {
    let s = protocol::samples::AUTH_SAMPLE_FRAMES;
    let mut key_decoder = protocol::AuthDecoder::new(
        &protocol::Key::from_bytes(protocol::samples::AUTH_KEY),
        protocol::Direction::GroundToVehicle,
        Some(protocol::samples::AUTH_COUNTER0 - 1),
    );
    let mut n = 0;
    for i in [0, 2, 5, 6, 10, 12] {
        key_decoder.feed(s[i], |_| n += 1);
    }
    assert_eq!(n, 6);
    protocol::fuzz_check::check_auth_decoder(&s.concat());
}
