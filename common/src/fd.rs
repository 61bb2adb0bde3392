//! File-descriptor flags.

use std::os::fd::{BorrowedFd, RawFd};

use nix::fcntl::{FcntlArg, FdFlag, fcntl};

/// Sets `FD_CLOEXEC` on `fd` (keeping its other descriptor flags), so a child started later does not
/// inherit it. `posix_openpt` (behind `serialport::TTYPort::pair`) gives no `O_CLOEXEC`: without this a
/// daemon started as a child keeps the PTY master open and never sees the hang-up.
pub fn set_cloexec(fd: BorrowedFd<'_>) -> std::io::Result<()> {
    let flags = FdFlag::from_bits_retain(fcntl(fd, FcntlArg::F_GETFD)?);
    fcntl(fd, FcntlArg::F_SETFD(flags | FdFlag::FD_CLOEXEC))?;
    Ok(())
}

/// [`set_cloexec`] for a type that only gives a raw descriptor (`serialport::TTYPort` implements
/// `AsRawFd` but not `AsFd`): `set_cloexec_raw(master.as_raw_fd())`. A number that is not an open
/// descriptor gives `EBADF`.
pub fn set_cloexec_raw(fd: RawFd) -> std::io::Result<()> {
    // SAFETY: fcntl with F_GETFD / F_SETFD takes and returns plain integers, no pointers: any `fd`
    // value is a valid argument (one that is not open fails with EBADF), so no memory is at stake.
    #[allow(unsafe_code)]
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFD) };
    if flags < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: as above.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC) };
    if rc < 0 {
        return Err(std::io::Error::last_os_error());
    }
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

    #[test]
    fn raw_variant_sets_the_flag_and_rejects_a_closed_number() {
        use std::os::fd::AsRawFd;
        let (r, _w) = nix::unistd::pipe().expect("pipe");
        fcntl(r.as_fd(), FcntlArg::F_SETFD(FdFlag::empty())).expect("clear");
        set_cloexec_raw(r.as_raw_fd()).expect("set");
        assert!(cloexec(r.as_fd()));
        let e = set_cloexec_raw(-1).expect_err("-1 is no descriptor");
        assert_eq!(e.raw_os_error(), Some(libc::EBADF));
    }
}
