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
    assert_eq!(bytes.len(), 257);
    let frame = parse_frame(&bytes, NatNetVersion::V41).expect("the fixture parses");
    assert_eq!(frame.frame_number, 48213);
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
        // Cutting after the rigid bodies still yields them; cutting before must fail.
        if cut < 4 + 4 + 8 + 33 + 8 + 8 + 76 {
            assert!(r.is_err(), "cut at {cut} parsed");
        }
    }
}
