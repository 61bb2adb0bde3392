//! The linkdump tool, run as a process.

use std::process::Command;

fn linkdump(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_linkdump"))
        .args(args)
        .output()
        .expect("runs");
    let code = out.status.code().unwrap_or(-1);
    (
        code,
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn decodes_hex_with_garbage() {
    let hex = "FF 00 A0 10 66 06 CD FC 00 04 00 F6 3D 27 00 00 01 1B A2:12:03:FC:49:92:82:C7";
    let (code, out, _) = linkdump(&["--hex", hex]);
    assert_eq!(code, 0);
    assert!(
        out.contains("@2        seq  16  Setpoint theta_d=+0.09998"),
        "{out}"
    );
    assert!(out.contains("Command(Command { kind: Kill })"), "{out}");
    assert!(
        out.contains("frames 2, lost (sequence gaps) 1, crc_errors 0"),
        "{out}"
    );
    assert!(out.contains("bytes_discarded 2"), "{out}");
}

#[test]
fn decodes_a_raw_capture_file() {
    let path = std::env::temp_dir().join(format!("linkdump-test-{}.bin", std::process::id()));
    let mut bytes = Vec::new();
    for f in protocol::samples::SAMPLE_FRAMES {
        bytes.extend_from_slice(f);
    }
    std::fs::write(&path, &bytes).expect("temp file");
    let (code, out, _) = linkdump(&["--quiet", path.to_str().expect("utf-8 path")]);
    std::fs::remove_file(&path).ok();
    assert_eq!(code, 0);
    assert!(out.contains("frames 13, lost (sequence gaps) 0"), "{out}");
}

#[test]
fn bad_input_is_a_clear_error() {
    let (code, _, err) = linkdump(&["--hex", "A0 1G"]);
    assert_eq!(code, 2);
    assert!(err.contains("invalid character 'G'"), "{err}");
    let (code, _, err) = linkdump(&["--hex", "A0 1"]);
    assert_eq!(code, 2);
    assert!(err.contains("odd number of hex digits"), "{err}");
    let (code, _, err) = linkdump(&["/nonexistent/capture.bin"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("cannot read /nonexistent/capture.bin"),
        "{err}"
    );
    let (code, _, err) = linkdump(&[]);
    assert_eq!(code, 2);
    assert!(err.contains("no input given"), "{err}");
    let (code, _, err) = linkdump(&["--frobnicate"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown option --frobnicate"), "{err}");
}

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("linkdump-{}-{name}", std::process::id()))
}

/// The spec's authenticated examples (counters above 2^32: the tool finds the high bits), one
/// replayed, one forged with a valid CRC, decoded with and without the key.
#[test]
fn authenticated_frames_show_counter_and_tag_and_verify_with_the_key() {
    use protocol::samples::{AUTH_KEY, AUTH_SAMPLE_FRAMES};
    use std::os::unix::fs::PermissionsExt;
    let mut bytes = Vec::new();
    for f in AUTH_SAMPLE_FRAMES {
        bytes.extend_from_slice(f);
    }
    // A replay of the first (ground -> vehicle) frame.
    bytes.extend_from_slice(AUTH_SAMPLE_FRAMES[0]);
    // A forgery: the setpoint with a new counter and a guessed tag, its CRC-16 made valid.
    let mut forged = AUTH_SAMPLE_FRAMES[0].to_vec();
    forged[1] = 0x40;
    let body = forged.len() - 2;
    let crc = protocol::checksum::crc16(&forged[..body]);
    forged[body..].copy_from_slice(&crc.to_be_bytes());
    bytes.extend_from_slice(&forged);
    let cap = temp("auth.bin");
    std::fs::write(&cap, &bytes).expect("capture");
    let cap_s = cap.to_str().expect("utf-8");

    let (code, out, _) = linkdump(&[cap_s]);
    assert_eq!(code, 0);
    assert!(
        out.contains(
            "@0        v2 ctr 0x00000010 tag ced613a22879793f not verified (no --key)  Setpoint"
        ),
        "{out}"
    );
    assert!(
        out.contains("authenticated frames 15: tags not verified"),
        "{out}"
    );

    let key = temp("link.key");
    let hex: String = AUTH_KEY.iter().map(|b| format!("{b:02x}")).collect();
    std::fs::write(&key, format!("{hex}\n")).expect("key");
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).expect("chmod");
    let key_s = key.to_str().expect("utf-8");
    let (code, out, _) = linkdump(&["--key", key_s, cap_s]);
    assert_eq!(code, 0, "{out}");
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines[0].contains("ok ground->vehicle counter 4294967312"),
        "{out}"
    );
    assert!(
        lines[4].contains("ok vehicle->ground counter 4294967316")
            && lines[4].contains("Telemetry"),
        "{out}"
    );
    assert!(
        lines[8].contains("ok vehicle->ground counter 4294967320")
            && lines[8].contains("LinkStatus"),
        "{out}"
    );
    assert!(
        lines[9].contains("ok vehicle->ground counter 4294967321")
            && lines[9].contains("VehicleHealth"),
        "{out}"
    );
    assert!(
        lines[10].contains("ok ground->vehicle counter 4294967322")
            && lines[10].contains("PreviewChunk"),
        "{out}"
    );
    assert!(
        lines[11].contains("ok vehicle->ground counter 4294967323")
            && lines[11].contains("PreviewAck"),
        "{out}"
    );
    assert!(
        lines[12].contains("ok ground->vehicle counter 4294967324")
            && lines[12].contains("MissionClock"),
        "{out}"
    );
    assert!(
        lines[13].contains("replay ground->vehicle counter 4294967312"),
        "{out}"
    );
    assert!(lines[14].contains("BAD TAG"), "{out}");
    assert!(
        out.contains("authenticated frames 15: tag verified 14, of them replays 1, bad tags 1"),
        "{out}"
    );
    assert!(!out.contains(&hex), "the key was printed");

    // A key others can read is refused, without showing it.
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let (code, out, err) = linkdump(&["--key", key_s, cap_s]);
    assert_eq!(code, 2);
    assert!(err.contains("chmod 600"), "{err}");
    assert!(!err.contains(&hex) && !out.contains(&hex));
    std::fs::remove_file(&key).ok();
    std::fs::remove_file(&cap).ok();
}
