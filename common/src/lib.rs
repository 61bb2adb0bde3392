//! Small pieces the daemons share. Sans-IO parts (angles, policies with `now` passed in) sit beside
//! the operating-system plumbing so that each exists exactly once in the workspace.
//!
//! | module | what | sans-IO |
//! | --- | --- | --- |
//! | [`angle`] | `wrap_pi` | yes (no dependencies) |
//! | [`controller_kind`] | `ControllerKind` (backstepping or pid) and the vehicle's read-only controller parameter id | yes |
//! | [`backoff`] | the reconnect policy of a serial port (`Backoff`), the open error (`OpenError`) | yes |
//! | [`signals`] | SIGINT/SIGTERM/SIGHUP as a shutdown counter (`Shutdown`, via `signal-hook`) | no |
//! | [`realtime`] | SCHED_FIFO, mlockall, CPU pinning, best effort with a logged fallback | no |
//! | [`process`] | `vm_rss_kib(pid)`, `wait_timeout(child, limit)` | no |
//! | [`fd`] | `set_cloexec(fd)`, `set_cloexec_raw(raw_fd)` | no |
//! | [`waveform`] | the per-block arithmetic of the reference signals (const, sin, gate (16)) with derivatives 0..=4, shared by the ground's `Signal` and the vehicle's preview | yes |
//! | [`preview_ref`] | the uploaded analytic reference: a bounded node array, its blob format and evaluator | yes |
//! | [`link_auth`] | key files (keygen, permission check) and persisted link counters (`LinkAuth`) | no |

pub mod angle;
pub mod backoff;
pub mod controller_kind;
pub mod fd;
pub mod link_auth;
pub mod preview_ref;
pub mod process;
pub mod realtime;
pub mod signals;
pub mod waveform;
