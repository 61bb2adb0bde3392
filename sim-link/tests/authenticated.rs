//! The lockstep over an authenticated link: both nodes keyed (HMAC-SHA256 tags, counters), the
//! simulator's taps verifying with the run's key. The frames are 11 bytes longer than version-1
//! frames, so the radio's byte timing (and with it which frames a random loss hits) changes; the
//! flight stays close to the unauthenticated one (the figures below say how close).

use ground::scenario::Scenario;
use sim_link::lockstep::{FlightConfig, fly_paper, test_key};
use sim_link::profile::Profile;

fn pair(
    scenario: &str,
    profile: Profile,
) -> (sim_link::metrics::Metrics, sim_link::metrics::Metrics) {
    // Without the trajectory preview: its upload's chunks (23 B, 36 B keyed) before the arm move
    // the two links' loss realisations apart, which is not what is compared here (with it the
    // keyed flight measured +1.3 %).
    let s = Scenario::load(scenario).expect("built-in scenario");
    let cfg = |s: Scenario| FlightConfig::paper(s, profile, 1, false).with_preview(false);
    let plain = fly_paper(&cfg(s.clone())).metrics;
    let keyed = fly_paper(&cfg(s).with_auth(test_key(1))).metrics;
    (plain, keyed)
}

#[test]
fn ideal_flies_the_same_authenticated() {
    let (plain, keyed) = pair("paper-18", Profile::IDEAL);
    // Nothing random on an ideal link: the same flight to the last bit, tags or not.
    assert_eq!(keyed.mae_xi_m, plain.mae_xi_m);
    assert_eq!(keyed.link.frames_received, plain.link.frames_received);
    assert_eq!(keyed.link.crc_errors, 0);
    // The taps decoded the authenticated setpoints (θd comes from them).
    assert_eq!(keyed.max_abs_theta_d_rad, plain.max_abs_theta_d_rad);
    assert!(keyed.max_abs_theta_d_rad > 0.1);
}

#[test]
fn lab_flies_authenticated_2_percent_worse_for_the_longer_frames() {
    let (plain, keyed) = pair("paper-18", Profile::LAB);
    assert!(!keyed.crashed);
    // A keyed setpoint frame is 27 bytes instead of 16, 1.9 ms more air time at 57 600 baud on
    // top of the 5 ms latency. The ground measures that delay and aims its setpoints at the time
    // they are applied (docs/latency.md): measured 3.710 against 3.634 mm (2.1 %), where it was 7 %
    // worse before the compensation (plain 4.45–4.52 mm, keyed 4.77–4.82 mm, seeds 1–6). Since
    // the known acceleration input (docs/latency.md) the difference is gone: 2.6269 against 2.6258 mm (+0.04 %; the response
    // delay measured on the pose filter takes up the rest). Since the filter adapts its input
    // PSD (docs/paper-to-code.md, "The adapted PSD"): 2.6219 against 2.6274 mm (−0.21 %). On the
    // unpaced ideal link (test above) the flights are identical.
    let ratio = keyed.mae_xi_m / plain.mae_xi_m;
    assert!(
        (0.996..1.0).contains(&ratio),
        "{} vs {}",
        keyed.mae_xi_m,
        plain.mae_xi_m
    );
    assert!(keyed.link.frames_received > 5000, "{:?}", keyed.link);
}
