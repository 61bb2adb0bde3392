//! Small pieces the daemons share. Sans-IO parts (angles, policies with `now` passed in) sit beside
//! the operating-system plumbing so that each exists exactly once in the workspace.

pub mod angle;
