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

/// The pre-flight "gyro still" limit for a simulated vehicle of `profile` [rad/s]: the onboard
/// default (0.1) unless the profile's gyro on the floor (motors off: no vibration) reaches it, then
/// its largest bias plus 6σ of its noise, at most 1 (the key's range).
///
/// The check takes the largest rate on any axis over the last second, 3000 samples: `harsh`'s
/// 0.03 rad/s noise reads 0.105 there (3.5σ), so the default refused every Arm of a still
/// simulated vehicle. 6σ is exceeded by one sample in 10⁹: a still vehicle always passes, a
/// carried one (0.3 rad/s and more) still fails. A real gyro is an order of magnitude quieter
/// (MEMS: ≈ 0.003 rad/s at 1 kHz) and flies the default.
pub fn gyro_still_for(profile: &Profile) -> f64 {
    let default = onboard::preflight::PreflightConfig::default().gyro_still_rad_s;
    let Some(imu) = profile.imu else {
        return default;
    };
    let bias = imu
        .gyro_bias_rad_s
        .iter()
        .fold(0.0f64, |m, b| m.max(b.abs()));
    let floor = bias + 6.0 * imu.gyro_noise_rad_s;
    if floor < default {
        default
    } else {
        floor.min(1.0)
    }
}

/// The onboard TOML for a simulated vehicle under `profile`: the IMU timeout above, the estimator
/// the lockstep flies for that profile (the exact attitude for `ideal`), the loop-health checks
/// off ([`SIM_PREFLIGHT`]), and the gyro-still limit above its noise ([`gyro_still_for`]).
pub fn onboard_sim_toml(profile: &Profile) -> String {
    let kind = match estimator_for(profile).kind {
        EstimatorKind::Ideal => "ideal",
        EstimatorKind::Complementary => "complementary",
        EstimatorKind::Mahony => "mahony",
    };
    let still = gyro_still_for(profile);
    // Written only where it is not the default (a test may add its own).
    let still = if still == onboard::preflight::PreflightConfig::default().gyro_still_rad_s {
        String::new()
    } else {
        format!("gyro_still_rad_s = {still}\n")
    };
    format!(
        "# Written by sim-link for the `{}` profile (sim-link/src/realtime/onboard_config.rs).\n\
         [failsafe]\nimu_timeout_s = {SIM_IMU_TIMEOUT_S}\n\n[estimator]\nkind = \"{kind}\"\n\n\
         {SIM_PREFLIGHT}{still}",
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
            assert_eq!(cfg.preflight.gyro_still_rad_s, gyro_still_for(&p));
        }
    }

    #[test]
    fn the_gyro_still_limit_is_the_default_unless_the_simulated_gyro_is_noisier() {
        // ideal (no IMU) and lab (0.01 rad/s: 6σ = 0.06) keep 0.1; harsh (0.03) gets 0.18.
        assert_eq!(gyro_still_for(&Profile::IDEAL), 0.1);
        assert_eq!(gyro_still_for(&Profile::LAB), 0.1);
        assert!((gyro_still_for(&Profile::HARSH) - 0.18).abs() < 1e-12);
        // A bias adds; the key's range caps it.
        let mut p = Profile::HARSH;
        if let Some(imu) = p.imu.as_mut() {
            imu.gyro_bias_rad_s = [0.0, -0.05, 0.0];
        }
        assert!((gyro_still_for(&p) - 0.23).abs() < 1e-12);
        if let Some(imu) = p.imu.as_mut() {
            imu.gyro_noise_rad_s = 0.5;
        }
        assert_eq!(gyro_still_for(&p), 1.0);
    }
}
