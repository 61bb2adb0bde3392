pub mod fake_pwm;
