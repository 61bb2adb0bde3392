//! File-descriptor flags.

use std::os::fd::BorrowedFd;

use nix::fcntl::{FcntlArg, FdFlag, fcntl};

/// Sets `FD_CLOEXEC` on `fd` (keeping its other descriptor flags), so a child started later does not
/// inherit it. `posix_openpt` (behind `serialport::TTYPort::pair`) gives no `O_CLOEXEC`: without this a
/// daemon started as a child keeps the PTY master open and never sees the hang-up.
pub fn set_cloexec(fd: BorrowedFd<'_>) -> std::io::Result<()> {
    let flags = FdFlag::from_bits_retain(fcntl(fd, FcntlArg::F_GETFD)?);
    fcntl(fd, FcntlArg::F_SETFD(flags | FdFlag::FD_CLOEXEC))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsFd;

    fn cloexec(fd: BorrowedFd<'_>) -> bool {
        let flags = FdFlag::from_bits_retain(fcntl(fd, FcntlArg::F_GETFD).expect("F_GETFD"));
        flags.contains(FdFlag::FD_CLOEXEC)
    }

    #[test]
    fn sets_the_flag_and_is_idempotent() {
        let (r, _w) = nix::unistd::pipe().expect("pipe");
        // pipe(2) without pipe2 flags: no FD_CLOEXEC.
        fcntl(r.as_fd(), FcntlArg::F_SETFD(FdFlag::empty())).expect("clear");
        assert!(!cloexec(r.as_fd()));
        set_cloexec(r.as_fd()).expect("set");
        assert!(cloexec(r.as_fd()));
        set_cloexec(r.as_fd()).expect("again");
        assert!(cloexec(r.as_fd()));
    }
}
