//! The attacker options `serve` and `demo` share (`docs/simulator.md`, "An attacker on the link").

use std::path::PathBuf;

use crate::realtime::attack::AttackConfig;

/// Capture what each daemon sends; inject bytes towards either daemon.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct AttackArgs {
    /// Record every byte each daemon wrote (before the radio) into DIR/uplink.bin and
    /// DIR/downlink.bin, as a receiver on the channel would (decode with `linkdump`).
    #[arg(long, value_name = "DIR")]
    pub capture: Option<PathBuf>,
    /// Listen on a Unix datagram socket at PATH for bytes to inject: each datagram is `U` (to the
    /// vehicle) or `D` (to the ground) followed by the bytes, delivered intact between two frames.
    #[arg(long, value_name = "PATH")]
    pub inject: Option<PathBuf>,
}

impl AttackArgs {
    /// The session's attacker settings.
    pub fn config(&self) -> AttackConfig {
        AttackConfig {
            capture_dir: self.capture.clone(),
            inject_socket: self.inject.clone(),
        }
    }
}
