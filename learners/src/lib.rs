//! # learners
//!
//! Native Rust multi-agent learners for the mobile-sensing world (env-core):
//! ConComm (learned messages plus a mutual-information reward), ConComm
//! without MI, and independent DDPG, with parameters shared across vehicles
//! as in the paper. No Python involved.

pub mod nn;
