//! The ground daemon's settings for flying against the simulator, written by `serve` and `demo`
//! next to the onboard ones (`onboard_config.rs`): what the ground must be told about a simulated
//! mocap that a real one never needs.

use crate::lockstep::frozen_run_for;
use crate::profile::Profile;

/// The ground TOML for `profile`: `filter.frozen_run` as the lockstep sets it ([`frozen_run_for`]):
/// 0 for a noise-free mocap, whose poses repeat bit for bit in a converged hover or on the floor
/// without any fault; the default otherwise.
pub fn ground_sim_toml(profile: &Profile) -> String {
    format!(
        "# Written by sim-link for the `{}` profile (sim-link/src/realtime/ground_config.rs).\n\
         [filter]\nfrozen_run = {}\n",
        profile.name,
        frozen_run_for(profile)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ground_daemon_accepts_it_and_the_test_is_off_only_without_noise() {
        for p in Profile::ALL {
            let text = ground_sim_toml(&p);
            let cfg = ground::config::Config::from_toml(&text, std::path::Path::new("g.toml"))
                .unwrap_or_else(|e| panic!("{}: {e}\n{text}", p.name));
            cfg.validate()
                .unwrap_or_else(|e| panic!("{}: {e}\n{text}", p.name));
            let noise_free = p.mocap.pos_noise_m == 0.0 && p.mocap.psi_noise_rad == 0.0;
            assert_eq!(cfg.filter.frozen_run == 0, noise_free, "{}", p.name);
        }
        assert!(Profile::ALL.iter().any(|p| p.mocap.pos_noise_m == 0.0));
    }
}
