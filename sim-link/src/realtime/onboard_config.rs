//! The onboard daemon's settings for flying against the simulator, written by `serve` and `demo`
//! and read by every test that starts the daemon against sim-link: one source for both.

use crate::lockstep::estimator_for;
use crate::profile::Profile;
use onboard::estimator::EstimatorKind;

/// IMU timeout for a simulated vehicle [s].
///
/// On real hardware a 50 ms gap in IMU samples means a broken sensor and the vehicle must stop its
/// motors. Here the IMU is a UDP stream from another process, and on a virtual machine the
/// hypervisor now and then stops a vCPU for ~100 ms (steal time; seen as 110 ms gaps with every
/// thread involved at SCHED_FIFO), which would end a flight with a spurious "IMU lost" disarm.
/// 0.3 s rides that out and still disarms if sim-link really dies. The lockstep, which has no such
/// stalls, flies the onboard default (50 ms).
pub const SIM_IMU_TIMEOUT_S: f64 = 0.3;

/// The onboard TOML for a simulated vehicle under `profile`: the IMU timeout above and the
/// estimator the lockstep flies for that profile (the exact attitude for `ideal`).
pub fn onboard_sim_toml(profile: &Profile) -> String {
    let kind = match estimator_for(profile).kind {
        EstimatorKind::Ideal => "ideal",
        EstimatorKind::Complementary => "complementary",
        EstimatorKind::Mahony => "mahony",
    };
    format!(
        "# Written by sim-link for the `{}` profile (sim-link/src/realtime/onboard_config.rs).\n\
         [failsafe]\nimu_timeout_s = {SIM_IMU_TIMEOUT_S}\n\n[estimator]\nkind = \"{kind}\"\n",
        profile.name
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_onboard_daemon_accepts_it_for_every_profile() {
        for p in Profile::ALL {
            let text = onboard_sim_toml(&p);
            let cfg = onboard::config::Config::parse(&text)
                .unwrap_or_else(|e| panic!("{}: {e}\n{text}", p.name));
            assert_eq!(cfg.failsafe.imu_timeout_s, SIM_IMU_TIMEOUT_S);
            assert_eq!(cfg.estimator.kind, estimator_for(&p).kind);
        }
    }
}
