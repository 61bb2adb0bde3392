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
    assert!(out.contains("frames 8, lost (sequence gaps) 0"), "{out}");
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
