//! Wire protocol between the ground station and the vehicle.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(unsafe_code)]
