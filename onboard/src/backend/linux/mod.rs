//! The `linux` backend: IMU from IIO sysfs channels, motors through sysfs PWM. The sysfs root is
//! configurable so tests run against a fake tree in a temporary directory. The IMU returns raw
//! gyro and accelerometer samples; attitude estimation is the node's ([`crate::estimator`]).

pub mod battery;
pub mod conditioned;
pub mod iio;
pub mod iio_buffer;
pub mod iio_scan;
pub mod imu_frame;
pub mod pwm;
pub mod pwm_fs;
pub mod sysfs_file;

pub use iio::{AxisMap, IioConfig, IioImu};
pub use pwm::{PwmConfig, SysfsPwmMotors};
