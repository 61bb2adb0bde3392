//! sim-link: the simulated vehicle and the link between the daemons.
