//! The NatNet parser against hand-built, byte-exact frame-of-data packets (see `fixtures/README.md`).

use ground::pose::natnet::{AxisMap, NatNetVersion, parse_frame};

fn load_hex(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {path}: {e}"));
    text.lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .flat_map(str::split_whitespace)
        .map(|h| u8::from_str_radix(h, 16).unwrap_or_else(|e| panic!("bad hex {h:?}: {e}")))
        .collect()
}

#[test]
fn natnet_4_1_fixture_gives_the_vehicle_pose_in_ned() {
    let bytes = load_hex("natnet_4_1_frame.hex");
    assert_eq!(bytes.len(), 261);
    let frame = parse_frame(&bytes, NatNetVersion::V41).expect("the fixture parses");
    assert_eq!(frame.frame_number, 48213);
    assert!(frame.has_eod);
    assert_eq!(frame.stamps.timestamp, 402.13);
    assert_eq!(
        (
            frame.stamps.mid_exposure,
            frame.stamps.data_received,
            frame.stamps.transmit
        ),
        (4_021_300_000, 4_021_310_000, 4_021_320_000)
    );
    // 20 000 ticks of a 10 MHz clock.
    let l = frame.stamps.system_latency(10_000_000).expect("stamped");
    assert!((l - 0.002).abs() < 1e-12, "{l}");
    assert_eq!(frame.rigid_bodies.len(), 2);
    assert!(!frame.body(1).expect("body 1").tracking_valid);
    let body = frame.body(3).expect("body 3");
    assert!(body.tracking_valid);
    assert_eq!(body.pos, [0.5, 1.2, -0.3]);
    let (pos, psi) = AxisMap::default().to_ned(body);
    // Motive (x, y up, z) = (0.5, 1.2, -0.3) -> N 0.5, E -0.3, D -1.2 (1.2 m above the floor).
    assert!((pos.x - 0.5).abs() < 1e-6 && (pos.y + 0.3).abs() < 1e-6 && (pos.z + 1.2).abs() < 1e-6);
    assert!((psi - 30f64.to_radians()).abs() < 1e-6, "psi = {psi}");
}

#[test]
fn natnet_3_0_fixture_parses_with_the_3_layout() {
    let bytes = load_hex("natnet_3_0_frame.hex");
    let frame = parse_frame(&bytes, NatNetVersion::V3).expect("the fixture parses");
    assert!(frame.has_eod);
    assert_eq!(frame.stamps.transmit, 4_021_320_000);
    let body = frame.body(3).expect("body 3");
    assert_eq!(body.pos, [0.5, 1.2, -0.3]);
    assert!((body.mean_error - 0.0004).abs() < 1e-9);
}

#[test]
fn the_wrong_layout_does_not_yield_the_vehicle() {
    // Reading a 4.1 packet as 3.x misreads the section sizes as data; it must not produce body 3 at the
    // right place (it errors or finds garbage), which is why the version is configuration.
    let bytes = load_hex("natnet_4_1_frame.hex");
    if let Ok(f) = parse_frame(&bytes, NatNetVersion::V3) {
        assert!(f.body(3).is_none_or(|b| b.pos != [0.5, 1.2, -0.3]));
    }
}

#[test]
fn motive_3_0_streams_4_0_which_reads_like_3_x() {
    // NatNet 4.0 changed only the model definitions: a 3.0 frame is a 4.0 frame.
    let bytes = load_hex("natnet_3_0_frame.hex");
    let v3 = parse_frame(&bytes, NatNetVersion::V3).expect("as 3.0");
    let v40 = parse_frame(&bytes, NatNetVersion::parse("4.0").expect("4.0")).expect("as 4.0");
    assert_eq!(v3, v40);
    assert!(parse_frame(&bytes, NatNetVersion::V41).is_err());
}

#[test]
fn a_frame_without_the_end_of_data_tag_is_accepted_other_tails_are_not() {
    for (name, v) in [
        ("natnet_4_1_frame.hex", NatNetVersion::V41),
        ("natnet_3_0_frame.hex", NatNetVersion::V3),
    ] {
        let bytes = load_hex(name);
        let with = parse_frame(&bytes, v).expect("with the tag");
        for cut in [4usize, 0, 2, 6] {
            // Drop `cut` bytes of the tag (0: add two bytes instead) and keep the header honest.
            let mut b = bytes[..bytes.len() - cut.min(4)].to_vec();
            if cut == 0 {
                b.extend_from_slice(&[0, 0]);
            }
            if cut == 6 {
                b.extend_from_slice(&[0; 6]);
            }
            let len = (b.len() - 4) as u16;
            b[2..4].copy_from_slice(&len.to_le_bytes());
            let r = parse_frame(&b, v);
            if cut == 4 {
                let f = r.expect("without the tag");
                assert!(!f.has_eod);
                assert_eq!(f.rigid_bodies, with.rigid_bodies);
            } else {
                assert!(r.is_err(), "{name}: a tail of {cut} parsed");
            }
        }
    }
}

#[test]
fn every_truncation_is_an_error_not_a_panic() {
    let bytes = load_hex("natnet_4_1_frame.hex");
    for cut in 0..bytes.len() {
        let mut b = bytes[..cut].to_vec();
        // Keep the header honest about the shorter payload so the body parser is what is exercised.
        if cut >= 4 {
            let len = (cut - 4) as u16;
            b[2..4].copy_from_slice(&len.to_le_bytes());
        }
        let r = parse_frame(&b, NatNetVersion::V41);
        // Only the whole frame, or the whole frame without its end-of-data tag, parses.
        assert_eq!(r.is_ok(), cut == bytes.len() - 4, "cut at {cut}");
    }
}
