//! SCHED_FIFO / mlockall / CPU pinning lives in [`common::realtime`] (the ground uses it too);
//! re-exported here for code that reaches it as `onboard::rt::realtime`.

pub use common::realtime::{RealtimeRequest, RealtimeStatus, enter_realtime};
