//! The fault options `fly`, `serve` and `demo` share: one spelling, one [`FaultPlan`].

use crate::faults::{FaultPlan, Outage, Updraft, Window};

/// Scheduled faults, in mission time.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct FaultArgs {
    /// Link outage START:DURATION[:up|down] in seconds of mission time (repeatable), e.g.
    /// --outage 8:3 (both ways) or --outage 8:3:up (ground → vehicle only).
    #[arg(long, value_name = "START:DURATION[:DIR]")]
    pub outage: Vec<Outage>,
    /// IMU outage START:DURATION in seconds of mission time (repeatable): the sensor delivers
    /// nothing, as if its bus hung.
    #[arg(long, value_name = "START:DURATION")]
    pub imu_outage: Vec<Window>,
    /// Frozen IMU START:DURATION in seconds of mission time (repeatable): the sensor keeps
    /// delivering, on time, the last sample before the window, bit for bit.
    #[arg(long, value_name = "START:DURATION")]
    pub imu_frozen: Vec<Window>,
    /// IMU spikes START:DURATION in seconds of mission time (repeatable): every sample of the
    /// window carries a gyro x glitch of 20 rad/s.
    #[arg(long, value_name = "START:DURATION")]
    pub imu_spike: Vec<Window>,
    /// Frozen mocap START:DURATION in seconds of mission time (repeatable): the pose stream
    /// repeats the last pose before the window, bit for bit, with fresh stamps.
    #[arg(long, value_name = "START:DURATION")]
    pub mocap_frozen: Vec<Window>,
    /// Vertical push START:DURATION:ACCEL (seconds, m/s² upwards; repeatable), e.g.
    /// --updraft 10:60:0.5, added to the scenario's perturbation.
    #[arg(long, value_name = "START:DURATION:ACCEL", allow_hyphen_values = true)]
    pub updraft: Vec<Updraft>,
}

impl FaultArgs {
    /// The plan these options describe.
    pub fn plan(&self) -> FaultPlan {
        FaultPlan {
            link_outages: self.outage.clone(),
            imu_outages: self.imu_outage.clone(),
            imu_frozen: self.imu_frozen.clone(),
            imu_spikes: self.imu_spike.clone(),
            mocap_frozen: self.mocap_frozen.clone(),
            updrafts: self.updraft.clone(),
        }
    }
}
