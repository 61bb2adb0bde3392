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

/// `[preflight]` for a simulated vehicle: missed loop deadlines neither refuse arming nor land it.
///
/// On the vehicle a loop that misses deadlines is a computer that cannot fly (preflight.rs). Here
/// the daemon shares a PC with the simulator, the ground and whatever else runs (a CI machine
/// running tests in parallel): its missed deadlines are the host's scheduling, and with the checks
/// on a loaded machine turned arms into disarms and could land a demo mid-mission. They are still
/// counted and logged. The other pre-flight checks stay on.
pub const SIM_PREFLIGHT: &str =
    "[preflight]\nmax_missed_ticks = 1000\nflight_max_missed_ticks = 0\n";

/// The onboard TOML for a simulated vehicle under `profile`: the IMU timeout above, the estimator
/// the lockstep flies for that profile (the exact attitude for `ideal`), and the loop-health checks
/// off ([`SIM_PREFLIGHT`]).
pub fn onboard_sim_toml(profile: &Profile) -> String {
    let kind = match estimator_for(profile).kind {
        EstimatorKind::Ideal => "ideal",
        EstimatorKind::Complementary => "complementary",
        EstimatorKind::Mahony => "mahony",
    };
    format!(
        "# Written by sim-link for the `{}` profile (sim-link/src/realtime/onboard_config.rs).\n\
         [failsafe]\nimu_timeout_s = {SIM_IMU_TIMEOUT_S}\n\n[estimator]\nkind = \"{kind}\"\n\n\
         {SIM_PREFLIGHT}",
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
            cfg.validate()
                .unwrap_or_else(|e| panic!("{}: {e}\n{text}", p.name));
            assert_eq!(cfg.preflight.flight_max_missed_ticks, 0);
            assert_eq!(cfg.preflight.max_missed_ticks, 1000);
            assert!(cfg.preflight.enabled, "the other pre-flight checks stay on");
        }
    }
}
