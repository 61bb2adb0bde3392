//! The ground daemon's settings for flying against the simulator, written by `serve` and `demo`
//! next to the onboard ones (`onboard_config.rs`): what the ground must be told about a simulated
//! mocap that a real one never needs, and a setpoint rate the profile's radio can carry.

use crate::lockstep::frozen_run_for;
use crate::profile::Profile;

/// Setpoint rates [Hz] the ground is offered, fastest first: 50 Hz (the paper's, the ground's
/// default) and its divisors, so that frames stay on whole 20 ms periods, which the vehicle's
/// second-order hold rounds its send spacing to (`onboard/src/setpoint_hold.rs`).
const SETPOINT_RATES_HZ: [f64; 5] = [50.0, 25.0, 50.0 / 3.0, 12.5, 10.0];

/// The ground TOML for `profile` on a `baud` radio, `authenticated` or not:
/// - `filter.frozen_run` as the lockstep sets it ([`frozen_run_for`]): 0 for a noise-free mocap,
///   whose poses repeat bit for bit in a converged hover or on the floor without any fault; the
///   default otherwise;
/// - `link.setpoint_hz` only where the default 50 Hz does not fit the line (the ground refuses
///   that, docs/protocol.md §8): the fastest of [`SETPOINT_RATES_HZ`] that does, by the ground's own
///   check. `harsh`'s 9600 baud carries 50 Hz unauthenticated (86 %) but authenticated 29 Hz at
///   most: 25 Hz, as docs/protocol.md §8 recommends.
pub fn ground_sim_toml(profile: &Profile, baud: u32, authenticated: bool) -> String {
    let mut text = format!(
        "# Written by sim-link for the `{}` profile (sim-link/src/realtime/ground_config.rs).\n\
         [filter]\nfrozen_run = {}\n",
        profile.name,
        frozen_run_for(profile)
    );
    let fits = |hz: f64| {
        let mut cfg = ground::config::Config::default();
        cfg.serial.baud = baud;
        cfg.link.setpoint_hz = hz;
        cfg.check_link_budget(authenticated).is_ok()
    };
    // None fits: leave the default, and the ground's refusal names the baud rate that would.
    if let Some(&hz) = SETPOINT_RATES_HZ.iter().find(|&&hz| fits(hz))
        && hz != SETPOINT_RATES_HZ[0]
    {
        text += &format!(
            "# {baud} baud does not carry {} setpoints at 50 Hz within the 90 % budget.\n\
             [link]\nsetpoint_hz = {hz}\n",
            if authenticated {
                "authenticated"
            } else {
                "unauthenticated"
            }
        );
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> ground::config::Config {
        let cfg = ground::config::Config::from_toml(text, std::path::Path::new("g.toml"))
            .unwrap_or_else(|e| panic!("{e}\n{text}"));
        cfg.validate().unwrap_or_else(|e| panic!("{e}\n{text}"));
        cfg
    }

    #[test]
    fn the_ground_daemon_accepts_it_and_the_test_is_off_only_without_noise() {
        for p in Profile::ALL {
            let cfg = parse(&ground_sim_toml(&p, 57_600, true));
            let noise_free = p.mocap.pos_noise_m == 0.0 && p.mocap.psi_noise_rad == 0.0;
            assert_eq!(cfg.filter.frozen_run == 0, noise_free, "{}", p.name);
            assert_eq!(cfg.link.setpoint_hz, 50.0);
        }
        assert!(Profile::ALL.iter().any(|p| p.mocap.pos_noise_m == 0.0));
    }

    #[test]
    fn a_radio_too_slow_for_50_hz_gets_the_fastest_rate_that_fits_and_the_ground_accepts_it() {
        // 9600 baud: 50 Hz unauthenticated fits (86.4 %), authenticated it does not (147 %),
        // 25 Hz does (76.8 %, docs/protocol.md §8).
        let rate = |baud, auth| {
            let mut cfg = parse(&ground_sim_toml(&Profile::HARSH, baud, auth));
            cfg.serial.baud = baud;
            cfg.check_link_budget(auth)
                .unwrap_or_else(|e| panic!("{baud} {auth}: {e}"));
            cfg.link.setpoint_hz
        };
        assert_eq!(rate(9600, false), 50.0);
        assert_eq!(rate(9600, true), 25.0);
        assert_eq!(rate(57_600, true), 50.0);
        // 4800 baud authenticated: 12.5 Hz (16.7 Hz needs 102 %).
        assert_eq!(rate(4800, true), 12.5);
        // Nothing fits 1200 baud authenticated: the default stays and the ground refuses it.
        let cfg = parse(&ground_sim_toml(&Profile::HARSH, 1200, true));
        assert_eq!(cfg.link.setpoint_hz, 50.0);
    }
}
