//! The demo flies authenticated by default: a fresh key per run, both daemons keyed, the flight
//! completes, and the key appears in no log, report or output (checked for its bytes in hex, both
//! cases, and in base64).

use std::path::Path;

use e2e_tests::{flight_lock, out_dir, run_demo};

/// Standard base64 (RFC 4648, with padding): to look for the key in that form too.
fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for c in bytes.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for i in 0..4 {
            if i <= c.len() {
                out.push(char::from(A[((n >> (18 - 6 * i)) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn files(dir: &Path) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(dir)
        .expect("out dir")
        .map(|e| e.expect("entry").path())
        .collect()
}

#[test]
fn the_demo_flies_authenticated_and_never_shows_its_key() {
    let _lock = flight_lock();
    let out = out_dir("demo-auth");
    let (status, output) = run_demo(
        &out,
        &["--scenario", "hover", "--profile", "lab", "--duration", "2"],
    );
    assert!(status.success(), "demo failed: {output}");
    let key_file = out.join("link.key");
    let meta = std::fs::metadata(&key_file).expect("the demo wrote a key");
    assert_eq!(
        std::os::unix::fs::PermissionsExt::mode(&meta.permissions()) & 0o077,
        0,
        "key file readable by others"
    );
    let hex = std::fs::read_to_string(&key_file)
        .expect("key")
        .trim()
        .to_owned();
    assert_eq!(hex.len(), 64, "a 256-bit key in hex");
    let bytes: Vec<u8> = (0..32)
        .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).expect("hex"))
        .collect();
    // Both daemons said they fly authenticated, and the vehicle's decoder accepted frames.
    let ground = std::fs::read_to_string(out.join("ground.log")).expect("ground log");
    let onboard = std::fs::read_to_string(out.join("onboard.log")).expect("onboard log");
    assert!(ground.contains("link authenticated"), "{ground}");
    assert!(onboard.contains("authenticated"), "{onboard}");
    let link: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("link.json")).expect("link.json"))
            .expect("json");
    let received = link["link"]["uplink"]["received"]["frames"]
        .as_u64()
        .expect("frames");
    assert!(
        received > 100,
        "{received} authenticated frames decoded by the tap"
    );
    // The key in no other file and not in the demo's own output.
    let forms = [hex.to_lowercase(), hex.to_uppercase(), base64(&bytes)];
    let mut checked = 0;
    for f in files(&out) {
        if f == key_file {
            continue;
        }
        let Ok(data) = std::fs::read(&f) else {
            continue;
        };
        let text = String::from_utf8_lossy(&data);
        for form in &forms {
            assert!(
                !text.contains(form.as_str()),
                "the key appears in {}",
                f.display()
            );
        }
        assert!(
            !data.windows(bytes.len()).any(|w| w == bytes.as_slice()),
            "the raw key appears in {}",
            f.display()
        );
        checked += 1;
    }
    assert!(checked >= 8, "only {checked} files checked");
    for form in &forms {
        assert!(
            !output.contains(form.as_str()),
            "the key appears in the demo's output"
        );
    }
}

#[test]
fn base64_is_rfc_4648() {
    assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    assert_eq!(base64(b"fooba"), "Zm9vYmE=");
    assert_eq!(base64(b"foob"), "Zm9vYg==");
}
