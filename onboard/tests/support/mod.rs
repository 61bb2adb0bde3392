pub mod fake_iio_buffer;
pub mod fake_pwm;
