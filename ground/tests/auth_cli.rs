//! The ground daemon's key handling as a process: `ground keygen`, the key-file permission check,
//! the explicit choice between --key and --insecure, the link budget refusal, and that the key is
//! never printed.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_ground");

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ground-auth-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(BIN)
        .args(args)
        .env("NO_COLOR", "1")
        .output()
        .expect("runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!text.contains("panicked"), "{text}");
    (out.status.code(), text)
}

fn keygen(path: &Path) -> String {
    let (code, text) = run(&["keygen", path.to_str().expect("utf8")]);
    assert_eq!(code, Some(0), "{text}");
    let hex = std::fs::read_to_string(path).expect("key written");
    assert!(!text.contains(hex.trim()), "keygen printed the key: {text}");
    hex.trim().to_owned()
}

/// The key in the forms a leak would take: hex (either case), and base64 of the raw bytes.
fn forms(hex: &str) -> Vec<String> {
    let bytes: Vec<u8> = (0..32)
        .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).expect("hex"))
        .collect();
    const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut b64 = String::new();
    for c in bytes.chunks(3) {
        let n = c.iter().fold(0u32, |a, &b| a << 8 | u32::from(b)) << (8 * (3 - c.len()));
        for i in 0..=c.len() {
            b64.push(B64[(n >> (18 - 6 * i) & 63) as usize] as char);
        }
    }
    vec![
        hex.to_owned(),
        hex.to_uppercase(),
        hex[..16].to_owned(),
        b64[..20].to_owned(),
    ]
}

fn assert_no_key(text: &str, hex: &str) {
    for f in forms(hex) {
        assert!(!text.contains(&f), "output contains the key ({f}):\n{text}");
    }
}

#[test]
fn keygen_writes_a_private_256_bit_key_and_never_overwrites() {
    let d = dir("keygen");
    let k = d.join("link.key");
    let hex = keygen(&k);
    assert_eq!(hex.len(), 64);
    assert!(hex.bytes().all(|b| b.is_ascii_hexdigit()));
    let mode = std::fs::metadata(&k).expect("meta").permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    let (code, text) = run(&["keygen", k.to_str().expect("utf8")]);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("exists already"), "{text}");
    assert_eq!(std::fs::read_to_string(&k).expect("read").trim(), hex);
}

#[test]
fn a_key_readable_by_others_is_refused_with_exit_2_and_without_the_key() {
    let d = dir("perm");
    let k = d.join("link.key");
    let hex = keygen(&k);
    std::fs::set_permissions(&k, std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let (code, text) = run(&["--serial", "/dev/null", "--key", k.to_str().expect("utf8")]);
    assert_eq!(code, Some(2), "{text}");
    assert!(
        text.contains("chmod 600") && text.contains("0644"),
        "{text}"
    );
    assert_no_key(&text, &hex);
}

#[test]
fn without_a_key_the_daemon_needs_an_explicit_insecure() {
    let (code, text) = run(&["--serial", "/dev/null"]);
    assert_eq!(code, Some(2), "{text}");
    assert!(
        text.contains("--key") && text.contains("--insecure"),
        "{text}"
    );
    let (code, text) = run(&["--serial", "/dev/null", "--insecure", "--key", "/x"]);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("contradict"), "{text}");
    let (code, text) = run(&["--help"]);
    assert_eq!(code, Some(0));
    assert!(text.contains("--key") && text.contains("--insecure") && text.contains("keygen"));
}

#[test]
fn an_authenticated_link_over_budget_is_refused_with_what_to_change() {
    let d = dir("budget");
    let k = d.join("link.key");
    let hex = keygen(&k);
    let key = k.to_str().expect("utf8");
    let (code, text) = run(&["--serial", "/dev/null", "--baud", "9600", "--key", key]);
    assert_eq!(code, Some(2), "{text}");
    assert!(
        text.contains("link budget") && text.contains("147 %"),
        "{text}"
    );
    assert!(
        text.contains("setpoint_hz to 29") && text.contains("57600"),
        "{text}"
    );
    assert_no_key(&text, &hex);
    // Unauthenticated at 9600 fits (86 %): the error is then about the device, not the budget.
    let (code, text) = run(&["--serial", "/dev/null", "--baud", "9600", "--insecure"]);
    assert!(!text.contains("link budget"), "{text}");
    assert_ne!(code, Some(0));
}
