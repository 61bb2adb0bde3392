//! Ground station: trajectory planner, pose filter and the ground side of the control law.

pub mod config;
pub mod daemon_log;
pub mod delay_predictor;
#[cfg(feature = "foxglove")]
pub mod flight_log;
pub mod gains;
pub mod law;
pub mod mavlink_bridge;
pub mod pid;
pub mod plan;
pub mod pose;
pub mod pose_filter;
pub mod preview_ref;
pub mod preview_upload;
pub mod response_delay;
pub mod scenario;
pub mod serial_link;
pub mod station;
pub mod station_record;
pub mod takeoff_gate;
pub mod telemetry_log;
pub mod trajectory;
pub mod uplink_latency;
pub mod vehicle_link;
pub mod waveform;
