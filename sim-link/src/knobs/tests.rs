use super::*;

fn set(p: &Profile, s: &str) -> Profile {
    apply_set(p, s).unwrap_or_else(|e| panic!("{s}: {e:#}"))
}

fn err(p: &Profile, s: &str) -> String {
    format!("{:#}", apply_set(p, s).expect_err(s))
}

#[test]
fn every_named_profile_round_trips_through_toml_exactly() {
    for p in Profile::ALL {
        let text = p.to_toml();
        let back = Profile::from_toml_str(&text, "other").expect("reads back");
        assert_eq!(back, p, "{text}");
        assert_eq!(back.name, p.name);
    }
    // Without a name the file stem names it.
    let text = Profile::LAB.to_toml().replace("name = \"lab\"\n", "");
    assert!(!text.contains("name ="), "{text}");
    let p = Profile::from_toml_str(&text, "my-lab").expect("reads");
    assert_eq!(p.name, "my-lab");
    assert_eq!(Profile { name: "lab", ..p }, Profile::LAB);
}

#[test]
fn the_key_list_is_the_serde_structure_plus_the_loss_conveniences() {
    // A profile with every optional part present.
    let full = set(&Profile::LAB, "imu.gyro_noise_rad_s=0.01");
    let mut serde = serde_keys(&full);
    serde.push("imu".into());
    serde.extend(LOSS_KEYS.iter().map(|k| k.to_string()));
    serde.sort();
    let mut listed: Vec<String> = KEYS.iter().map(|(k, _)| k.to_string()).collect();
    listed.sort();
    assert_eq!(listed, serde);
}

#[test]
fn the_docs_show_the_keys_as_they_are() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/simulator.md"))
        .expect("docs/simulator.md");
    let table = markdown_key_table();
    assert!(
        doc.contains(&table),
        "docs/simulator.md does not show the knob keys as knobs.rs lists them; paste:\n{table}"
    );
}

#[test]
fn a_set_changes_exactly_its_field() {
    let p = set(&Profile::LAB, "mocap.latency_s=0.04");
    assert_eq!(p.mocap.latency_s, 0.04);
    assert_eq!(
        Profile {
            mocap: Profile::LAB.mocap,
            ..p
        },
        Profile::LAB
    );
    // Integers where floats are expected, arrays, optional keys.
    assert_eq!(set(&Profile::LAB, "motor_lag_s=0").motor_lag_s, 0.0);
    assert_eq!(
        set(&Profile::LAB, "motors.thrust_scale=[1,1,0.8,1]")
            .motors
            .thrust_scale,
        [1.0, 1.0, 0.8, 1.0]
    );
    assert_eq!(set(&Profile::LAB, "link.baud=none").link.baud, None);
    assert_eq!(set(&Profile::IDEAL, "link.baud=9600").link.baud, Some(9600));
    assert_eq!(set(&Profile::LAB, "imu=none").imu, None);
    let i = set(&Profile::IDEAL, "imu.gyro_bias_rad_s=[0.001, 0, 0]")
        .imu
        .expect("an IMU model now");
    assert_eq!(i.gyro_bias_rad_s, [0.001, 0.0, 0.0]);
    assert_eq!(i.gyro_noise_rad_s, 0.0);
    assert_eq!(set(&Profile::LAB, "name=\"windy\"").name, "windy");
    assert_eq!(
        set(&Profile::LAB, "plant.mass_scale=1.3").plant.mass_scale,
        1.3
    );
    // The name survives a set.
    assert_eq!(set(&Profile::HARSH, "link.latency_s=0.1").name, "harsh");
}

#[test]
fn unknown_keys_type_errors_and_ranges_are_errors_naming_the_key() {
    let e = err(&Profile::LAB, "mocap.latncy_s=0.04");
    assert!(
        e.contains("`mocap.latncy_s`") && e.contains("mocap.latency_s"),
        "{e}"
    );
    let e = err(&Profile::LAB, "wings=2");
    assert!(e.contains("`wings`"), "{e}");
    let e = err(&Profile::LAB, "link.baud=fast");
    assert!(
        e.contains("link.baud=fast") && e.contains("invalid type"),
        "{e}"
    );
    let e = err(&Profile::LAB, "link.baud=57600.5");
    assert!(e.contains("link.baud"), "{e}");
    let e = err(&Profile::LAB, "motors.thrust_scale=[1,1,1]");
    assert!(e.contains("motors.thrust_scale"), "{e}");
    for (s, key) in [
        ("mocap.latency_s=-0.01", "mocap.latency_s"),
        ("link.loss.loss_bad=1.5", "link.loss.loss_bad"),
        ("link.baud=0", "link.baud"),
        ("mocap.dropout_prob=1", "mocap.dropout_prob"),
        ("plant.mass_scale=0", "plant.mass_scale"),
        ("motors.thrust_scale=[1,-1,1,1]", "motors.thrust_scale[1]"),
        ("link.loss.mean=1", "link.loss.mean"),
        ("link.loss.burst_len=0.5", "link.loss.burst_len"),
        ("link.loss.independent=2", "link.loss.independent"),
        ("mocap.latency_s=nan", "mocap.latency_s"),
        ("mocap.rate_hz=none", "mocap.rate_hz"),
    ] {
        let e = err(&Profile::LAB, s);
        assert!(e.contains(key), "{s}: {e}");
    }
    assert!(err(&Profile::LAB, "mocap.latency_s").contains("KEY=VALUE"));
}

#[test]
fn loss_conveniences_set_the_gilbert_elliott_parameters() {
    let p = set(&Profile::LAB, "link.loss.burst_len=8");
    let l = p.link.loss;
    assert_eq!(
        (l.loss_good, l.loss_bad, l.p_bad_to_good),
        (0.0, 1.0, 0.125)
    );
    assert!((l.mean_loss() - 0.01).abs() < 1e-15, "{l:?}");
    // Order does not matter.
    let a = resolve(
        "lab",
        &["link.loss.mean=0.1".into(), "link.loss.burst_len=16".into()],
    )
    .expect("a");
    let b = resolve(
        "lab",
        &["link.loss.burst_len=16".into(), "link.loss.mean=0.1".into()],
    )
    .expect("b");
    assert_eq!(a, b);
    assert!((a.link.loss.mean_loss() - 0.1).abs() < 1e-15);
    assert_eq!(a.link.loss.p_bad_to_good, 1.0 / 16.0);
    // harsh's bursts keep their length under a new mean.
    let h = set(&Profile::HARSH, "link.loss.mean=0.2").link.loss;
    assert_eq!(h.p_bad_to_good, 0.25);
    assert!((h.mean_loss() - 0.2).abs() < 1e-15);
    // Independent.
    assert_eq!(
        set(&Profile::HARSH, "link.loss.independent=0.5").link.loss,
        LossProfile::bernoulli(0.5)
    );
    assert_eq!(
        set(&Profile::LAB, "link.loss.mean=0.3").link.loss,
        LossProfile::bernoulli(0.3)
    );
}

#[test]
fn names_files_and_unknown_profiles() {
    assert_eq!(load("harsh").expect("named"), Profile::HARSH);
    let e = format!("{:#}", load("windy").expect_err("unknown"));
    assert!(
        e.contains("windy") && e.contains("ideal, lab, harsh"),
        "{e}"
    );
    let e = format!("{:#}", load("/nonexistent/p.toml").expect_err("missing"));
    assert!(e.contains("/nonexistent/p.toml"), "{e}");
    let dir = std::env::temp_dir().join(format!("knobs-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let path = dir.join("bench-radio.toml");
    let text = Profile::HARSH.to_toml().replace("name = \"harsh\"\n", "");
    std::fs::write(&path, text).expect("write");
    let p = load(path.to_str().expect("utf-8")).expect("file");
    assert_eq!(p.name, "bench-radio");
    assert_eq!(Profile { name: "harsh", ..p }, Profile::HARSH);
    std::fs::write(&path, "name = \"x\"\n[mocap]\nrate_hz = 100\n").expect("write");
    let e = format!(
        "{:#}",
        load(path.to_str().expect("utf-8")).expect_err("incomplete")
    );
    assert!(
        e.contains("bench-radio.toml") && e.contains("missing field"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
